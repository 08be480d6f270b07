"""A relay node that damages the flow stream on chosen periods (fault-injection tests).

Subscribes `flow_in` (remap the sensor's `flow` to it) and republishes on `flow`, applying the
faults of `schedule` ("period:fault" entries, e.g. ["5:missing", "8:stuck"]) to the samples
whose time falls in that period (period k = floor(t / T)):

  missing       the samples of 30 % of the period are dropped
  late          the period's blocks are held back and sent 1 s (sample time) later
  out_of_order  the period's blocks are sent in reverse order
  stuck         the sensor repeats one value for the whole period
  spike         one sample jumps by +1 l/min

Everything else passes unchanged and in order. Not part of a lab's graph: test tooling.
"""

from __future__ import annotations

import sys

import numpy as np
from rclpy.node import Node

from .. import ros_interface as ri
from ..nodes.common import ParameterGuard, ParamSpec, run_node

FAULTS = ("none", "missing", "late", "out_of_order", "stuck", "spike")

SPECS = [
    ParamSpec("schedule", ["3:missing"], "period:fault entries (faults: " + ", ".join(FAULTS) + ")",
              element_type=str),
    ParamSpec("period_s", 1.0, "period length used to index samples, s", 0.01, 60.0),
]


def parse_schedule(entries: list[str]) -> dict[int, str]:
    """{period: fault} from "period:fault" strings; ValueError naming a bad entry."""
    schedule: dict[int, str] = {}
    for entry in entries:
        period, _, fault = entry.partition(":")
        if not period.strip().isdigit() or fault not in FAULTS:
            raise ValueError(
                f"schedule entry {entry!r} is invalid: allowed 'period:fault', fault one of {FAULTS}"
            )
        schedule[int(period)] = fault
    return schedule


class FlowFaultRelay(Node):
    """flow_in -> (fault) -> flow."""

    def __init__(self) -> None:
        super().__init__("flow_fault_relay")
        self.params = ParameterGuard(self, SPECS)
        self.schedule = parse_schedule(list(self.params["schedule"]))
        self.publisher = self.create_publisher(ri.FLOW_TYPE, ri.FLOW, ri.STREAM_QOS)
        self.create_subscription(ri.FLOW_TYPE, "flow_in", self._on_flow, ri.STREAM_QOS)
        self.rig_clock = ri.node_clock(self)
        self.sample_period_s = 0.0
        self._held: list[tuple[np.ndarray, np.ndarray]] = []
        self._held_period: int | None = None
        self.damaged_blocks = 0

    def _period_of(self, t_s: float) -> int:
        return int(np.floor(t_s / float(self.params["period_s"]) + 1e-9))

    def _send(self, t: np.ndarray, q: np.ndarray) -> None:
        for run in ri.contiguous_runs(t, self.sample_period_s):  # a block with a gap goes out as blocks
            self.publisher.publish(ri.pack_samples(t[run], q[run], self.rig_clock, ri.FLOW_TYPE,
                                                   self.get_name(), self.sample_period_s))

    def _flush_held(self, newest_t: float, period: int) -> None:
        """Release held blocks: reversed once their period is over, or 1 s (sample time) late."""
        if not self._held or self._held_period is None:
            return
        fault = self.schedule.get(self._held_period, "none")
        if fault == "out_of_order" and period != self._held_period:
            for t, q in reversed(self._held):
                self._send(t, q)
            self._held = []
        elif fault == "late" and newest_t - float(self._held[-1][0][-1]) >= 1.0:
            for t, q in self._held:
                self._send(t, q)
            self._held = []

    def _on_flow(self, msg) -> None:
        t, q = ri.unpack_samples(msg)
        self.rig_clock.follow(msg.header.stamp, msg.rig_time_s)
        self.sample_period_s = msg.sample_period_s
        if t.size == 0:
            return
        period = self._period_of(float(t[0]))
        fault = self.schedule.get(period, "none")
        if fault != "none":
            self.damaged_blocks += 1
        if fault in ("out_of_order", "late"):
            self._held.append((t, q))
            self._held_period = period
            self._flush_held(float(t[-1]), period)
            return
        phase = (t / float(self.params["period_s"])) % 1.0
        if fault == "missing":
            keep = ~((phase >= 0.35) & (phase < 0.65))
            t, q = t[keep], q[keep]
        elif fault == "stuck":
            q = np.full_like(q, 0.9 / ri.LPM_PER_M3S)
        elif fault == "spike":
            q = q + (np.abs(phase - 0.6) < 0.5e-3) * (1.0 / ri.LPM_PER_M3S)
        self._flush_held(float(t[-1]) if t.size else float("nan"), period)
        self._send(t, q)


def main(args: list[str] | None = None) -> int:
    return run_node(FlowFaultRelay, args)


if __name__ == "__main__":
    sys.exit(main())

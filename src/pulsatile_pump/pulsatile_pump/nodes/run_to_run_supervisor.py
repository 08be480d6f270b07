"""run_to_run_supervisor: cuts flow into periods, scores each, and publishes the next update.

Periods are cut by sample timestamps, never by arrival order: a `period_start` event names
the rig-clock time of sample 0 of period k, and period k runs to the next period's start,
resampled onto the table's N samples (core.period_cut: on a rig the firmware's clock and the
DAQ's differ); it is learned only when the next start came where this clock's periods end
(PeriodLengths). A rig that waits for the update (ilc.update_delay_periods 0, lockstep
sim_pump) cannot start the next period before it: its periods are N samples of its own clock.
Topics are not ordered with respect to each other, so either may come first. The paper's
metric (core.metrics.period_error) is computed per period and the core controller
(PeriodicController: table(), update(measured_lpm)) learns from it.

What goes out takes effect at the next period boundary (the rig double-buffers):
  offset mode  (controllers with feedforward_duty + offset_duty, e.g. paper mode): the
               unclipped feed-forward as `duty_table` once, then `duty_offset` = c per period;
               the rig applies clip(table + offset) - the same numbers as controller.table().
  table mode   every period the full `duty_table` (e.g. ILC), `duty_offset` 0.
Then `period_metrics` for the period, with the update's sequence numbers, so a lockstep
simulated rig knows when the update it waits for has arrived.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from typing import Any

import numpy as np
from rclpy.node import Node
from std_msgs.msg import Float64, Float64MultiArray, String

from .. import ros_interface as ri
from ..core.metrics import PERIOD_METRIC_FIELDS, period_error
from ..core.period_check import PeriodCheckConfig, check_period, fill_missing
from ..core.period_cut import PeriodLengths, cut_period, transient_periods
from ..core.threads import limit_blas_threads
from .common import ParameterGuard, ParamSpec, run_node
from .diagnostics import DiagnosticsPublisher, Health
from .model_keeping import PARAMETERS as KEEPER_PARAMETERS
from .model_keeping import SPECS as KEEPER_SPECS
from .model_keeping import SupervisorModelKeeper, follow_model
from .reidentify import SPECS as REIDENTIFY_SPECS
from .run_config import control_specs, learning_prior_specs, make_controller, model_specs, waveform_specs

SPECS = [
    ParamSpec(
        "update_mode",
        "auto",
        "auto (offset when the controller has one), offset, or table",
        choices=("auto", "offset", "table"),
    ),
    ParamSpec("follow_model_topic", True, "adopt the model the trajectory generator publishes"),
    ParamSpec("max_buffer_s", 30.0, "flow kept while no period claims it, s (rig clock)", 1.0, 3600.0),
    ParamSpec("late_grace_s", 0.2,
              "how far the rig clock may run past a period's end while its missing samples are awaited, s",
              0.0, 10.0),
    ParamSpec("check.max_missing_fraction", 0.0,
              "missing samples a period may have and still be learned from", 0.0, 0.5),
    ParamSpec("check.max_gap_s", 0.0,
              "longest gap of missing samples a learned period may have, s", 0.0, 1.0),
    ParamSpec("check.stuck_run_s", 0.1,
              "identical consecutive samples that mean a stuck sensor, s", 0.001, 10.0),
    ParamSpec("check.period_length_tolerance_samples", 2.0,
              "how far beyond the spread of the last periods' lengths a learned period's length may be, "
              "DAQ samples (core.period_cut)", 0.5, 50.0),
    ParamSpec("check.spike_threshold_lpm", 0.25, "deviation from the local median that is a spike, l/min",
              0.001, 10.0),
    ParamSpec("report_optimum", True,
              "compute the waveform's constrained optimum on the model (1Q and 4Q) for the status, "
              "in the background after each rebuild"),
    ParamSpec("ilc.update_delay_periods", 0,
              "periods between a period's end and the boundary its update lands at, beyond the next one: "
              "0 when the rig waits for the update (lockstep sim_pump), 1 when it does not "
              "(realtime sim_pump, Arduino); 0 also ends a period after N samples, otherwise it runs to the "
              "next period start", 0, 3),
    *learning_prior_specs(),
]

METRIC_LABELS = tuple(PERIOD_METRIC_FIELDS)


class RunToRunSupervisor(Node):
    """Per-period metrics and run-to-run / ILC updates (see module docstring)."""

    def __init__(self) -> None:
        super().__init__("run_to_run_supervisor")
        self.get_logger().info(limit_blas_threads(1))  # steady update times (core/threads.py)
        self.table_pub = self.create_publisher(ri.DUTY_TABLE_TYPE, ri.DUTY_TABLE, ri.LATCHED_QOS)
        self.offset_pub = self.create_publisher(Float64, ri.DUTY_OFFSET, ri.LATCHED_QOS)
        self.metrics_pub = self.create_publisher(ri.PERIOD_METRICS_TYPE, ri.PERIOD_METRICS, ri.STREAM_QOS)
        self.status_pub = self.create_publisher(String, ri.STATUS, ri.EVENT_QOS)
        self.model_pub = self.create_publisher(String, ri.MODEL, ri.LATCHED_QOS)  # refined models
        self.model_keeper = SupervisorModelKeeper()
        self._adopting = False
        self.rebuild_cold = False  # set by a re-identification (nodes/reidentify.py)
        self._rebuild_after_period: set[str] = set()  # changes waiting for the period in progress
        self.ignore_flow_before_s = -np.inf
        self.state_pub = self.create_publisher(ri.CONTROLLER_STATE_TYPE, ri.CONTROLLER_STATE, ri.EVENT_QOS)
        self.rig_clock = ri.node_clock(self)  # follows the period starts' stamps
        self.table_sequence = 0
        self.offset_sequence = 0
        self.periods_done = 0
        self.periods_learned = 0
        self.incomplete_periods = 0
        self.skipped_periods = 0
        self.clock_restarts = 0
        self.samples_received = 0
        self._last_start: tuple[int, float] | None = None
        self._skip_next = ""  # why the next periods start with a transient (not learned)
        self._skip_left = 0  # how many (core.period_cut.transient_periods)
        self._skip_from: float | None = None  # start of the period the skip came from, rig s
        self._skip_known = False  # the skip is of a restart this node made (not cancelled below)
        self._skip_known_from = -np.inf  # rig s: the restart; periods before it are not counted
        self.last_error = ""
        self._times: list[np.ndarray] = []
        self._flows: list[np.ndarray] = []
        self._newest_time = -np.inf
        self._pending: deque[tuple[int, float]] = deque()
        self._cut: tuple[int, str] | None = None  # (samples, problem) of the first pending period
        self.params = ParameterGuard(
            self,
            SPECS + KEEPER_SPECS + REIDENTIFY_SPECS + waveform_specs() + model_specs() + control_specs(),
            validate=self._check,
            on_change=self._reconfigure,
        )
        self._build_controller()
        self.create_subscription(ri.FLOW_TYPE, ri.FLOW, self._on_flow, ri.STREAM_QOS)
        self.create_subscription(ri.PERIOD_START_TYPE, ri.PERIOD_START, self._on_period_start, ri.EVENT_QOS)
        self.create_subscription(String, ri.MODEL, self._on_model, ri.LATCHED_QOS)
        self.create_timer(1.0, self._publish_status)
        self.diagnostics = DiagnosticsPublisher(self, "learning", self._health)
        from . import reidentify

        self.create_service(reidentify.service_type(), reidentify.REIDENTIFY_SERVICE,
                            lambda request, response: reidentify.serve(self, request, response))
        self._publish_opening(-1)

    # -- configuration --------------------------------------------------------------------

    def _check(self, candidate: dict[str, Any]) -> None:
        controller = make_controller(candidate)
        if candidate["update_mode"] == "offset" and not self._has_offset(controller):
            raise ValueError(
                f"update_mode offset: controller {candidate['controller']} has no separate offset"
            )

    @staticmethod
    def _has_offset(controller: Any) -> bool:
        """True when table() is clip(feedforward_duty + offset_duty): the rig can add the offset."""
        if not (hasattr(controller, "feedforward_duty") and hasattr(controller, "offset_duty")):
            return False
        model = getattr(controller, "model", None)
        if model is None:
            return False
        feedforward = np.asarray(controller.feedforward_duty, dtype=float)
        if np.any(np.abs(feedforward) > 1.0):  # a duty table on the wire stays within -1..1
            return False
        expected = model.actuator.clip(feedforward + controller.offset_duty)
        return bool(np.array_equal(np.asarray(controller.table()), expected))

    def _build_controller(self) -> None:
        previous = None if self.rebuild_cold else getattr(self, "controller", None)
        self.controller = self.model_keeper.controller(  # warm start from the last (model_keeping.py)
            make_controller(self.params.values), previous, self.params.values)
        self.optimum: dict[str, float] = {}
        if self.params["report_optimum"]:
            self._start_optimum(self.controller)
        self.reference_lpm = np.asarray(self.controller.reference_lpm, dtype=float)
        self.rate_hz = float(self.controller.rate_hz)
        self.lengths = PeriodLengths(
            self.reference_lpm.size, float(self.params["check.period_length_tolerance_samples"])
        )
        mode = self.params["update_mode"]
        self.offset_mode = mode == "offset" or (mode == "auto" and self._has_offset(self.controller))

    def _start_optimum(self, controller: Any) -> None:
        """The least error any input within the limits gives on the model (core.control.optimum),
        computed off the executor so the first tables are not held up; status reports it."""
        model, waveform = getattr(controller, "model", None), getattr(controller, "waveform", None)
        if model is None or waveform is None:
            return

        def compute() -> None:
            from ..core.control.optimum import model_optimum

            try:
                result = model_optimum(model, waveform, self.rate_hz).as_dict()
            except Exception as exc:
                result = {"optimum_error": str(exc)}
            if self.controller is controller:
                self.optimum = result

        threading.Thread(target=compute, name="constrained_optimum", daemon=True).start()

    def _reconfigure(self, changed: set[str]) -> None:
        if self._adopting or changed <= {"max_buffer_s", "follow_model_topic", "report_optimum"}:
            return
        if changed <= KEEPER_PARAMETERS:
            self.model_keeper.configure(self.controller, self.params.values)
            return
        if self._last_start is not None and not self.rebuild_cold and self.params["warm_start"]:
            # the rig is playing periods with the old table: the one in progress is learned by
            # the old controller, and the rebuilt one's first table goes out as that period's
            # update (the next boundary, deterministically: a lockstep pump waits for exactly
            # that update; sent at once it landed one boundary early or late by the scheduling)
            self._rebuild_after_period |= changed
            return
        self._rebuild(changed, announce=True)

    def _rebuild(self, changed: set[str], announce: bool) -> None:
        self._build_controller()
        self.get_logger().info(f"controller rebuilt after {sorted(changed)}: new table from the next period")
        self._publish_opening(self.periods_done - 1, announce)

    def _on_model(self, msg: String) -> None:
        if self.params["follow_model_topic"]:
            self.last_error = follow_model(self, self.params.values, msg.data) or self.last_error

    # -- updates --------------------------------------------------------------------------------

    def _publish_opening(self, period_index: int, announce: bool = True) -> None:
        """First table (and offset) of a controller, announced under period_index (or, with
        announce False, by the metrics row of the period being scored)."""
        if self.offset_mode:
            self._publish_table(self.controller.feedforward_duty)
            self._publish_offset(self.controller.offset_duty)
        else:
            self._publish_table(self.controller.table())
            self._publish_offset(0.0)
        if announce:
            self._publish_metrics({"period_index": float(period_index), "complete": 0.0})

    def _publish_table(self, table: np.ndarray) -> None:
        self.table_sequence += 1
        self.table_pub.publish(ri.pack_table(np.asarray(table, dtype=float), self.table_sequence,
                                             self.rate_hz, self.get_clock().now().to_msg()))

    def _publish_offset(self, offset: float) -> None:
        self.offset_pub.publish(Float64(data=float(offset)))
        self.offset_sequence += 1

    def _publish_metrics(self, values: dict[str, float]) -> None:
        row = {label: float("nan") for label in METRIC_LABELS}
        row.update(values)
        row["table_sequence"] = float(self.table_sequence)
        row["offset_sequence"] = float(self.offset_sequence)
        self.metrics_pub.publish(ri.pack_period_metrics(row, self.rig_clock))

    # -- cutting periods ------------------------------------------------------------------------

    def _on_flow(self, msg: Float64MultiArray) -> None:
        t, flow = ri.unpack_samples(msg)
        keep = t > self.ignore_flow_before_s  # a re-identification's programme is not a period
        t, flow = t[keep], flow[keep]
        if t.size == 0:
            return
        self._times.append(t)
        self._flows.append(flow)
        self.samples_received += t.size
        self._newest_time = max(self._newest_time, float(t[-1]))
        self._close_periods()

    def _on_period_start(self, msg: Float64MultiArray) -> None:
        try:
            index, start = ri.unpack_period_start(msg)
            self.rig_clock.follow(msg.header.stamp, start)
        except ValueError as exc:
            self.last_error = str(exc)
            return
        if self._last_start is not None and start < self._last_start[1]:
            self._clock_restarted(index, start)
        self._last_start = (index, start)
        self._pending.append((index, start))
        self._close_periods()

    def _clock_restarted(self, index: int, start: float) -> None:
        """The rig's clock went back (pump restarted, firmware reset): forget the old samples.

        The controller keeps what it learned (same plant); the restarted rig starts from rest, a
        transient, so its periods are scored but not learned from until the loop has settled
        (core.period_cut.transient_periods).
        """
        self.clock_restarts += 1
        self.last_error = (
            f"rig clock restarted (period {index} at {start:.3f} s after {self._last_start}); "
            "old samples dropped, not learned from until the loop has settled"
        )
        self.get_logger().warning(self.last_error)
        old_start = self._last_start[1] if self._last_start is not None else np.inf
        self._pending.clear()  # periods announced on the old clock are gone with it
        self._cut = None
        # buffered samples of the old clock are at or after its last period start; samples of
        # the new clock that came before this event are earlier than that
        t, q = self._samples()
        new = t < old_start - 0.5 / self.rate_hz
        self._times, self._flows = ([t[new]], [q[new]]) if np.any(new) else ([], [])
        self._newest_time = float(t[new].max()) if np.any(new) else -np.inf
        self._skip_after("period after a rig clock restart (start-up transient)")

    def forget_samples(self) -> None:
        """Drop the buffered flow and the periods announced (after a re-identification)."""
        self._pending.clear()
        self._times, self._flows = [], []
        self._newest_time = -np.inf

    def _samples(self) -> tuple[np.ndarray, np.ndarray]:
        if len(self._times) > 1:
            t, q = np.concatenate(self._times), np.concatenate(self._flows)
            if np.any(np.diff(t) < 0):  # blocks out of order: sort by the sample clock
                order = np.argsort(t, kind="stable")
                t, q = t[order], q[order]
            self._times, self._flows = [t], [q]
        return (self._times[0], self._flows[0]) if self._times else (np.zeros(0), np.zeros(0))

    def _keep_from(self, t_min: float) -> None:
        t, q = self._samples()
        keep = t >= t_min
        self._times, self._flows = ([t[keep]], [q[keep]]) if np.any(keep) else ([], [])

    def _period_length(self, start: float) -> tuple[int, str] | None:
        """(DAQ samples to score, why not to learn it) of the first pending period; None while
        neither the next start nor samples past the longest period of this clock have come."""
        n = self.reference_lpm.size
        if int(self.params["ilc.update_delay_periods"]) == 0:
            return n, ""  # the rig waits for this update: no next start before it
        expected = self.lengths.expected()
        if len(self._pending) > 1:
            length = round((self._pending[1][1] - start) * self.rate_hz)
            problem = self.lengths.judge(length)  # (records the length: called once per period)
            return (round(expected), problem) if problem else (length, "")
        longest = (expected + self.lengths.allowed()) / self.rate_hz
        if self._newest_time >= start + longest + float(self.params["late_grace_s"]):
            return round(expected), f"no next period start within {longest * self.rate_hz:.0f} samples"
        return None

    def _close_periods(self) -> None:
        n = self.reference_lpm.size
        half = 0.5 / self.rate_hz
        while self._pending:
            index, start = self._pending[0]
            found = self._cut or self._period_length(start)
            if found is None:
                break
            self._cut = found  # decided once; the samples may still be on their way
            length = found[0]
            end = start + length / self.rate_hz
            last = end + (half if length != n else -half)  # resampling takes the next start's sample
            if self._newest_time < last - 2 * half:  # last sample of the period not here yet
                break
            t, q = self._samples()
            inside = (t >= start - half) & (t < last)
            have = np.unique(np.rint((t[inside] - start) * self.rate_hz)).size
            if have < length and self._newest_time < end + float(self.params["late_grace_s"]):
                break  # blocks out of order or late: wait a little for the rest
            self._pending.popleft()
            self._cut = None
            self._score(index, start, t[inside], q[inside], *found)
            next_start = self._pending[0][1] if self._pending else np.inf
            self._keep_from(min(end, next_start) - half)
        if not self._pending and np.isfinite(self._newest_time):
            self._keep_from(self._newest_time - float(self.params["max_buffer_s"]))

    def _check_config(self) -> PeriodCheckConfig:
        p = self.params
        return PeriodCheckConfig(
            max_missing_fraction=float(p["check.max_missing_fraction"]),
            max_gap_s=float(p["check.max_gap_s"]),
            stuck_run_s=float(p["check.stuck_run_s"]),
            spike_threshold_lpm=float(p["check.spike_threshold_lpm"]),
        )

    def _skip_after(self, reason: str) -> None:
        """Not learn from the periods the restart's transient reaches (core.period_cut.transient_periods;
        one without a model)."""
        model = getattr(self.controller, "model", None)
        count = 1 if model is None else transient_periods(model.transfer_function,
                                                               self.reference_lpm.size / self.rate_hz)
        self._skip_next, self._skip_left = f"{reason} (one of the {count} its transient reaches)", count
        self._skip_from = None

    def restarting_from_rest(self, reason: str, from_s: float) -> None:
        """The pump restarts from rest at this node's request, at rig time from_s or later (a
        re-identification's programme ends with it standing): the periods its transient reaches
        are not learned, counted from the first that starts at from_s (those before it are the
        programme's, not learned either), and a gap that happens to be whole periods long is no
        missed sync edge (the pump did not play on)."""
        self._skip_after(reason)
        self._skip_known, self._skip_known_from = True, float(from_s)

    def _score(self, index: int, start: float, t_s: np.ndarray, flow_m3s: np.ndarray, length: int,
               problem: str) -> None:
        """Score one period (`length` DAQ samples onto the table's N); learn from it only when
        every check passes (core.period_check) and its length is one of this clock (`problem` "")."""
        began = time.perf_counter()
        n = self.reference_lpm.size
        period = check_period(
            cut_period(t_s, flow_m3s * ri.LPM_PER_M3S, start, length, n, self.rate_hz), self._check_config()
        )
        row: dict[str, float] = {
            "period_index": float(index), "start_time_s": start, "samples": float(n - period.missing)
        }
        if self._skip_from is not None:  # the first period after one that ended wrong
            gap = round((start - self._skip_from) * self.rate_hz)
            if not self._skip_known and self.lengths.edges_missed(gap):
                self._skip_left = 0  # whole periods later: its next edge was missed while the
                # pump played on (core.period_cut.PeriodLengths.edges_missed), no restart
            self._skip_from = None
        if self._skip_left > 0:
            period.problems.append(self._skip_next)
            if not (self._skip_known and start < self._skip_known_from):
                self._skip_left -= 1
            self._skip_known = self._skip_known and self._skip_left > 0
        if problem:  # the rig stopped or reset inside it: the next periods start from that
            period.problems.append(problem)
            self._skip_after("period after one that did not end where this clock's periods end")
            self._skip_from = start
        row["complete"] = float(period.missing == 0)
        if period.missing == n:
            self.incomplete_periods += 1
            row["learned"] = 0.0
        else:
            measured_lpm = fill_missing(period)
            row.update(period_error(measured_lpm, self.reference_lpm, self.rate_hz).as_dict())
            if period.ok:
                table = self.controller.update(measured_lpm)
                self._publish_refinement(index, start)
                if self.offset_mode:
                    self._publish_offset(self.controller.offset_duty)
                else:
                    self._publish_table(table)
                row["learned"] = 1.0
                self.periods_learned += 1
            else:
                self._not_learned()
                row["learned"] = 0.0
        if not period.ok or period.missing == n:
            reasons = "; ".join(period.problems) or "no samples"
            self.skipped_periods += 1
            self.last_error = f"period {index} not learned from: {reasons}"
            self.get_logger().warning(self.last_error)
        if self._rebuild_after_period:  # a change that waited for this period (see _reconfigure)
            changed, self._rebuild_after_period = self._rebuild_after_period, set()
            self._rebuild(changed, announce=False)
        row["offset_duty"] = float(getattr(self.controller, "offset_duty", 0.0))
        row["compute_ms"] = 1e3 * (time.perf_counter() - began)
        self.periods_done += 1
        self._publish_metrics(row)

    def _publish_refinement(self, index: int, start: float) -> None:
        """A model the controller refined from this period: into the parameters and on `model`."""
        text = self.model_keeper.new_refinement(self.controller, index, start)
        if text is None:
            return
        from rclpy.parameter import Parameter

        self._adopting = True  # the controller already runs on it: no rebuild
        try:
            values = self.controller.model.to_parameters("model.")
            self.set_parameters_atomically([Parameter(k, value=v) for k, v in values.items()
                                            if k in self.params.specs])
        finally:
            self._adopting = False
        self.model_pub.publish(String(data=text))
        self.get_logger().info(f"model refined after period {index}: {text.splitlines()[0]}")

    def _not_learned(self) -> None:
        """A played period the controller must not learn from: it still moves its plant state on.

        Controllers that track the rig's state (the ILC) get told, and their table for the state
        the rig is now in goes out; the others keep what they have.
        """
        skip = getattr(self.controller, "period_not_learned", None)
        if skip is not None and not self.offset_mode:
            self._publish_table(skip())

    def _controller_status(self) -> dict[str, Any]:
        """What the controller says of itself (ILC: learning gain, detected changes, whether the
        model matches the rig) and the constrained optimum on the model."""
        state = getattr(self.controller, "state", None)
        keys = ("learning_gain", "changes_detected", "model_gain_ratio", "model_mismatch", "noise_rms_lpm")
        found = state() if state is not None else {}
        return {**{k: found[k] for k in keys if k in found}, **self.optimum}

    def _publish_status(self) -> None:
        self.status_pub.publish(
            ri.status_message(
                node="run_to_run_supervisor",
                state="running",
                controller=self.params["controller"],
                update_mode="offset" if self.offset_mode else "table",
                periods_done=self.periods_done,
                incomplete_periods=self.incomplete_periods,
                skipped_periods=self.skipped_periods,
                clock_restarts=self.clock_restarts,
                samples_received=self.samples_received,
                pending_periods=len(self._pending),
                refusals=self.params.refusals,
                last_error=self.last_error or self.params.last_refusal,
                **self._controller_status(),
            )
        )
        self.state_pub.publish(ri.controller_state_message({
            "controller": self.params["controller"], "update_mode": "offset" if self.offset_mode else "table",
            "periods_done": self.periods_done, "periods_learned": self.periods_learned,
            "skipped_periods": self.skipped_periods, **self.optimum, **self.controller.state(),
            "offset_duty": getattr(self.controller, "offset_duty", float("nan")),
        }, self.get_clock().now().to_msg()))

    def _health(self) -> Health:
        """/diagnostics: what the controller has learned (its state()) and the periods it refused.

        A controller whose state() names a `model_advice` (the model does not match the rig)
        turns it into a warning.
        """
        state = self.controller.state()
        return Health(
            values={
                "controller": self.params["controller"],
                "update_mode": "offset" if self.offset_mode else "table",
                "periods_done": self.periods_done, "pending_periods": len(self._pending),
                **{f"controller.{k}": v for k, v in state.items()},
            },
            faults={
                "skipped_periods": self.skipped_periods, "incomplete_periods": self.incomplete_periods,
                "clock_restarts": self.clock_restarts, "refusals": self.params.refusals,
            },
            warning=str(state.get("model_advice", "") or ""),
        )


    def close(self) -> None:
        """On the way out (run_node): stop the model keeper's worker process."""
        self.model_keeper.close()


def main(args: list[str] | None = None) -> int:
    return run_node(RunToRunSupervisor, args)


if __name__ == "__main__":
    raise SystemExit(main())

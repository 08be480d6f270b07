"""`/diagnostics` from every node: one diagnostic_msgs/DiagnosticStatus per node at 1 Hz.

A lab's diagnostic aggregator, `rqt_robot_monitor` and Foxglove's diagnostics panels read the
global `/diagnostics` topic (diagnostic_msgs/DiagnosticArray), as diagnostic_updater publishes
it. Each node supplies a callback that returns its `Health`; this module turns it into a level
by one rule, the same for every node:

- ERROR  the node cannot do its job now (link down, acquisition stopped, recording failed);
         the callback says why in `error`.
- WARN   the job goes on but something is off: a `warning` the node states, or one of its
         fault counters (CRC errors, NACKs, reconnects, gaps, refused periods ...) grew since
         the previous report. On a healthy rig these counters stay still, so growth within a
         report period is the event itself; the warning lasts one period unless it grows again.
- OK     otherwise.

Usage in a node::

    self.diagnostics = DiagnosticsPublisher(self, "serial link", self._health, hardware_id=port)

    def _health(self) -> Health:
        return Health(values={...}, faults={"crc_errors": n}, error="" if connected else "no link")

Nodes whose own thread keeps the executor busy also call `self.diagnostics.tick()` from that
thread; it publishes only when a report is due, so the two paths never double the rate.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

DIAGNOSTICS = "/diagnostics"
"""Global, as diagnostic_updater publishes it: one aggregator sees every namespaced rig."""

DIAGNOSTICS_QOS = QoSProfile(
    reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=10
)

OK = DiagnosticStatus.OK
WARN = DiagnosticStatus.WARN
ERROR = DiagnosticStatus.ERROR

LEVEL_NAMES = {OK: "OK", WARN: "WARN", ERROR: "ERROR"}


@dataclass
class Health:
    """What a node reports: values to show, fault counters to watch, and its own verdict."""

    values: Mapping[str, object] = field(default_factory=dict)
    """Shown as key/values (units in the key names)."""
    faults: Mapping[str, int] = field(default_factory=dict)
    """Counters of things that went wrong; WARN while one grows. Shown with the values."""
    error: str = ""
    """Non-empty: ERROR with this message."""
    warning: str = ""
    """Non-empty: WARN with this message."""


def _text(value: object) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


def grade(health: Health, previous_faults: Mapping[str, int]) -> tuple[bytes, str]:
    """(level, message) of one report by the rule in the module docstring."""
    if health.error:
        return ERROR, health.error
    grown = {
        name: count - previous_faults.get(name, 0)
        for name, count in health.faults.items()
        if count > previous_faults.get(name, 0)
    }
    notes = [health.warning] if health.warning else []
    notes += [f"{name} +{delta}" for name, delta in sorted(grown.items())]
    if notes:
        return WARN, "; ".join(notes)
    return OK, "ok"


class DiagnosticsPublisher:
    """Publishes a node's Health on /diagnostics every period_s (timer, and tick() from a busy thread)."""

    def __init__(
        self,
        node: Node,
        task: str,
        health: Callable[[], Health],
        hardware_id: str = "",
        period_s: float = 1.0,
    ):
        self.node = node
        self.name = f"{node.get_fully_qualified_name().lstrip('/')}: {task}"
        self.hardware_id = hardware_id
        self.period_s = float(period_s)
        self._health = health
        self._faults: dict[str, int] = {}
        self._next_due = 0.0
        self._lock = threading.Lock()
        self.last_level: bytes | None = None
        self.publisher = node.create_publisher(DiagnosticArray, DIAGNOSTICS, DIAGNOSTICS_QOS)
        # wall-clock timer: a node on /clock (use_sim_time) still reports when the simulation stops
        node.create_timer(self.period_s, self.tick, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def tick(self) -> None:
        """Publish when a report is due (call as often as you like)."""
        now = time.monotonic()
        with self._lock:
            if now < self._next_due:
                return
            self._next_due = now + self.period_s
            self.publish()

    def status(self) -> DiagnosticStatus:
        """The node's status now; the fault counters are remembered for the next report."""
        try:
            health = self._health()
        except Exception as exc:  # a report must never take the node down
            health = Health(error=f"diagnostics callback failed: {exc}")
        level, message = grade(health, self._faults)
        self._faults = {name: int(count) for name, count in health.faults.items()}
        values = {**health.values, **health.faults}
        return DiagnosticStatus(
            level=level,
            name=self.name,
            message=message,
            hardware_id=self.hardware_id,
            values=[KeyValue(key=str(k), value=_text(v)) for k, v in values.items()],
        )

    def publish(self) -> None:
        status = self.status()
        self.last_level = status.level
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.node.get_clock().now().to_msg()
        if self.node.context.ok():
            self.publisher.publish(msg)

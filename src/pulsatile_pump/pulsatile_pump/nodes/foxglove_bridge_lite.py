"""foxglove_bridge_lite: watch a run live in Foxglove (flow vs target, duty, per-period error).

A small ROS 2 node: it subscribes to the contract's topics (docs/INTERFACE.md) and serves the
analysis' Foxglove view (analysis/foxglove_view.py) on foxglove-sdk's WebSocket server, behind
a small front (subprotocol_front.py) so clients that speak only `foxglove.websocket.v1` (the
npm @foxglove/ws-protocol client, older Lichtblick) connect as well as those that speak
`foxglove.sdk.v1` (Foxglove). It binds to 127.0.0.1 unless `host` says otherwise, so a rig's
data stays on the machine; connect to ws://127.0.0.1:8765 and load config/foxglove_layout.json.

    python -m pulsatile_pump.nodes.foxglove_bridge_lite --ros-args -p port:=8765 -p decimate:=10
"""

from __future__ import annotations

import json
import sys

import numpy as np
from rclpy.node import Node
from std_msgs.msg import String

from .. import ros_interface as ri
from ..analysis.foxglove_view import FoxgloveView
from ..core.errors import PumpConfigError
from .common import ParameterGuard, ParamSpec, StartupError, run_node
from .diagnostics import DiagnosticsPublisher, Health
from .pressure_channels import pressure_topic
from .subprotocol_front import SubprotocolFront

SPECS = [
    ParamSpec(
        "host", "127.0.0.1", "address the WebSocket server binds to (loopback by default)", read_only=True
    ),
    ParamSpec("port", 8765, "WebSocket port (0 = any free port)", 0, 65535, read_only=True),
    ParamSpec("decimate", 10, "send every n-th flow and duty sample (1 kHz / 10 = 100 Hz)", 1, 1000),
    ParamSpec("table_rate_hz", 1000.0, "table rate of `reference`, Hz", 1.0, 100000.0),
    ParamSpec("pressure_channels", ["downstream"], "pressure channels to show (pressure/<channel>)",
              read_only=True),
]


class FoxgloveBridgeLite(Node):
    """Subscribes to the run's topics and logs them on the Foxglove view's channels."""

    def __init__(self) -> None:
        super().__init__("foxglove_bridge_lite")
        self.params = ParameterGuard(self, SPECS, on_change=self._on_change)
        import foxglove

        self.fox_context = foxglove.Context()
        self.view = FoxgloveView(self.fox_context, self.params["decimate"])
        try:  # the SDK on a free loopback port; clients reach it through the front
            self.server = foxglove.start_server(
                name="pulsatile_pump", host="127.0.0.1", port=0, context=self.fox_context
            )
            self.front = SubprotocolFront(self.params["host"], self.params["port"], self.server.port)
        except Exception as exc:
            raise StartupError(
                f"cannot serve on {self.params['host']}:{self.params['port']}: {exc}"
            ) from None
        self.create_subscription(ri.FLOW_TYPE, ri.FLOW, self._on_flow, ri.STREAM_QOS)
        self.create_subscription(ri.DUTY_APPLIED_TYPE, ri.DUTY_APPLIED, self._on_duty, ri.STREAM_QOS)
        self.create_subscription(ri.PERIOD_START_TYPE, ri.PERIOD_START, self._on_period_start, ri.EVENT_QOS)
        self.create_subscription(ri.REFERENCE_TYPE, ri.REFERENCE, self._on_reference, ri.LATCHED_QOS)
        self.create_subscription(ri.PERIOD_METRICS_TYPE, ri.PERIOD_METRICS, self._on_metrics, ri.STREAM_QOS)
        for channel in [c for c in self.params["pressure_channels"] if c]:
            self.create_subscription(ri.PRESSURE_TYPE, pressure_topic(channel),
                                     lambda m, c=channel: self.view.pressure(c, m.fluid_pressure,
                                                                             self._now_ns()),
                                     ri.STREAM_QOS)
        self.create_subscription(String, ri.STATUS, self._on_status, ri.EVENT_QOS)
        self.diagnostics = DiagnosticsPublisher(
            self, "live view", lambda: Health({"host": self.params["host"], "port": self.port,
                                               "connections": self.front.connections,
                                               "websocket_v1_connections": self.front.translated})
        )
        self.get_logger().info(f"Foxglove WebSocket server on ws://{self.params['host']}:{self.port}")

    @property
    def port(self) -> int:
        """The port clients connect to (the one bound, useful with port 0)."""
        return self.front.port

    def _on_change(self, names: set[str]) -> None:
        if "decimate" in names:
            self.view.decimate = int(self.params["decimate"])

    def _now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    def _on_flow(self, msg) -> None:
        try:
            t, q = ri.unpack_samples(msg)
        except ValueError as exc:
            self.get_logger().warning(f"flow block refused: {exc}", throttle_duration_sec=5.0)
            return
        self.view.flow_block(t, q * ri.LPM_PER_M3S, self._now_ns())

    def _on_duty(self, msg) -> None:
        try:
            t, d = ri.unpack_samples(msg)
        except ValueError:
            return
        self.view.duty_block(t, d, self._now_ns())

    def _on_period_start(self, msg) -> None:
        try:
            _, start = ri.unpack_period_start(msg)
        except ValueError:
            return
        self.view.period_start(start)

    def _on_reference(self, msg) -> None:
        reference = ri.unpack_vector(msg) * ri.LPM_PER_M3S
        if reference.size and np.all(np.isfinite(reference)):
            self.view.set_reference(reference, self.params["table_rate_hz"])

    def _on_metrics(self, msg) -> None:
        try:
            self.view.period_metrics(ri.unpack_labelled(msg), self._now_ns())
        except ValueError:
            return

    def _on_status(self, msg: String) -> None:
        try:
            value = json.loads(msg.data)
        except json.JSONDecodeError:
            value = msg.data
        self.view.status(value if isinstance(value, dict) else {"text": str(value)}, self._now_ns())

    def close(self) -> None:
        """Stop the front and the WebSocket server."""
        self.front.close()
        self.server.stop()


def main(args: list[str] | None = None) -> int:
    """Entry point (python -m pulsatile_pump.nodes.foxglove_bridge_lite)."""
    try:
        return run_node(FoxgloveBridgeLite, args)
    except PumpConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())

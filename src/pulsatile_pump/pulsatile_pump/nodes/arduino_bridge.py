"""arduino_bridge: the ROS 2 side of the Mega 2560 firmware (firmware/PROTOCOL.md).

A managed (lifecycle) node. configure opens the port named by `port` and keeps reconnecting
by itself; activate applies the limits and plays what the topics asked for; deactivate, error,
cleanup and shutdown bring the pump to its safe state (duty 0). Timing belongs to the firmware
(hardware-timed table playback): this node only moves tables, offsets and commands, reports
period starts on the firmware clock, and publishes diagnostics (every NACK, CRC error,
timeout, reconnect and firmware reset) on `status`.

A `duty_command` switches the firmware to streaming (a playing table stops); a new
`duty_table` switches back to periodic playback. On a one-quadrant rig a negative command is
applied as 0 (the paper's "cut at zero"); table values outside [duty_min, duty_max] are clamped
by the firmware. What the topics asked for while inactive is remembered and applied on activate.

Extra service besides the contract's `stop`: `save_standalone` (std_srvs/SetBool, data =
autostart) stores the playing table in the EEPROM for stand-alone use.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import rclpy
from lifecycle_msgs.msg import State as StateMsg
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.publisher import Publisher
from std_msgs.msg import Float64, Float64MultiArray, String
from std_srvs.srv import SetBool, Trigger

from .. import ros_interface as ri
from ..core.errors import PumpConfigError
from ..protocol.messages import Q15_FULL, PeriodEvent, Status, q15_to_duty
from ..protocol.session import Limits, PumpSession
from ..protocol.table import table_to_q15
from .common import LatchedStop, ParameterGuard, ParamSpec, run_node
from .diagnostics import DiagnosticsPublisher, Health

SPECS = [
    ParamSpec("port", "/dev/ttyACM0", "serial device of the Arduino (the harness's pty link in tests)"),
    ParamSpec("baud", 1_000_000, "serial rate, bit/s (firmware: 1000000)", low=9600, high=2_000_000),
    ParamSpec(
        "table_rate_hz", 1000.0, "table sample rate = PWM frequency of the SSR output, Hz (divides 16 MHz)",
        low=250.0, high=4000.0,
    ),
    ParamSpec("duty_min", 0.0, "lowest duty the firmware applies, fraction (>= 0: one quadrant)", -1.0, 1.0),
    ParamSpec("duty_max", 1.0, "highest duty the firmware applies, fraction", low=-1.0, high=1.0),
    ParamSpec(
        "max_duty_slew_per_s", 0.0, "largest duty change the firmware allows, fraction/s (0 = unlimited)",
        low=0.0, high=10000.0,
    ),
    ParamSpec("heartbeat_period_s", 0.1, "status poll period = host heartbeat, s", low=0.01, high=5.0),
    ParamSpec(
        "heartbeat_timeout_s", 0.5, "streaming: the firmware sets duty 0 after this much host silence, s",
        low=0.02, high=60.0,
    ),
    ParamSpec("four_quadrant", False, "H-bridge build (PP_FOUR_QUADRANT=1): negative duty reverses"),
    ParamSpec("status_period_s", 0.5, "period of the status report, s", low=0.05, high=60.0),
    ParamSpec("autostart", True, "configure + activate at start, not by a lifecycle manager", read_only=True),
    ParamSpec("publish_period_start", True, "publish the firmware's period starts (false when flow_sensor "
              "cuts periods on the DAQ clock from the sync pulse: one clock per rig)"),
]
_LINK_PARAMS = {"port", "baud"}
F_CPU_HZ = 16_000_000  # the Mega's crystal: one PWM period per sample, TOP + 1 = F_CPU / rate


def _validate(cfg: dict[str, Any]) -> None:
    """Whole-configuration checks beyond each parameter's range."""
    if not str(cfg["port"]).strip():
        raise PumpConfigError("port", cfg["port"], "a serial device path")
    rate = cfg["table_rate_hz"]
    if rate != round(rate) or F_CPU_HZ % round(rate):
        raise PumpConfigError(
            "table_rate_hz", rate, "a whole number of Hz dividing 16 MHz (250, 400, 500, 800, 1000, 2000...)"
        )
    if cfg["duty_min"] >= cfg["duty_max"]:
        raise PumpConfigError("duty_min", cfg["duty_min"], f"less than duty_max = {cfg['duty_max']}")
    if not cfg["four_quadrant"] and cfg["duty_min"] < 0.0:
        raise PumpConfigError("duty_min", cfg["duty_min"], "[0, 1] unless four_quadrant is true")
    if cfg["heartbeat_timeout_s"] < 2.0 * cfg["heartbeat_period_s"]:
        raise PumpConfigError(
            "heartbeat_timeout_s", cfg["heartbeat_timeout_s"],
            f">= 2 * heartbeat_period_s = {2.0 * cfg['heartbeat_period_s']:g}",
        )


class ArduinoBridge(LifecycleNode):
    """Lifecycle node between the duty topics and the firmware's serial protocol."""

    def __init__(self) -> None:
        super().__init__("arduino_bridge")
        self.params = ParameterGuard(self, SPECS, validate=_validate, on_change=self._on_params)
        self.session: PumpSession | None = None
        self._refusals = 0
        self._last_refusal = ""
        self.latched_stop = LatchedStop()  # latched by the stop service until resume
        self._closing = False
        self.pub_period = self.create_publisher(ri.PERIOD_START_TYPE, ri.PERIOD_START, ri.EVENT_QOS)
        self.rig_clock = ri.node_clock(self)  # firmware timer -> ROS (wall) time, anchored at a status
        self.pub_status = self.create_publisher(String, ri.STATUS, ri.EVENT_QOS)
        self.pub_applied = self.create_publisher(ri.DUTY_APPLIED_TYPE, ri.DUTY_APPLIED, ri.STREAM_QOS)
        self.create_subscription(ri.DUTY_TABLE_TYPE, ri.DUTY_TABLE, self._on_table, ri.LATCHED_QOS)
        self.create_subscription(Float64, ri.DUTY_OFFSET, self._on_offset, ri.LATCHED_QOS)
        self.create_subscription(Float64, ri.DUTY_COMMAND, self._on_duty, ri.COMMAND_QOS)
        self.create_subscription(ri.PLAY_ONCE_TABLE_TYPE, ri.PLAY_ONCE_TABLE, self._on_once, ri.LATCHED_QOS)
        self.create_service(Trigger, ri.STOP_SERVICE, self._on_stop)
        self.create_service(Trigger, ri.RESUME_SERVICE, self._on_resume)
        self.create_service(SetBool, "save_standalone", self._on_save)
        self._status_timer = self.create_timer(self.params["status_period_s"], self._publish_status)
        self.diagnostics = DiagnosticsPublisher(self, "serial link", self._health, self.params["port"])
        if self.params["autostart"]:
            self.trigger_configure()
            if self._state_id() == StateMsg.PRIMARY_STATE_INACTIVE:
                self.trigger_activate()

    # -- helpers --------------------------------------------------------------------------
    def _state_id(self) -> int:
        return self._state_machine.current_state[0]

    def _state_label(self) -> str:
        return self._state_machine.current_state[1]

    def _limits(self) -> Limits:
        p = self.params
        return Limits(
            min_q15=round(p["duty_min"] * Q15_FULL),
            max_q15=round(p["duty_max"] * Q15_FULL),
            slew_q15_per_s=min(round(p["max_duty_slew_per_s"] * Q15_FULL), 2**32 - 1),
            heartbeat_ms=round(p["heartbeat_timeout_s"] * 1000.0),
        )

    def _rate_hz(self) -> int:
        return round(self.params["table_rate_hz"])

    def _duty_range(self) -> tuple[float, float]:
        return (-1.0, 1.0)  # the firmware clamps to [duty_min, duty_max]

    def _refuse(self, what: str, reason: str) -> None:
        self._refusals += 1
        self._last_refusal = f"{what}: {reason}"
        self.get_logger().warning(f"{what} refused: {reason}")

    def _start_session(self) -> None:
        p = self.params
        self.session = PumpSession(
            p["port"], p["baud"], heartbeat_period_s=p["heartbeat_period_s"],
            on_period=self._emit_period, on_status=self._emit_applied, on_diagnostic=self._on_diag,
        )
        self.session.set_limits(self._limits(), self._rate_hz())
        self.session.start()

    def _stop_session(self) -> None:
        session, self.session = self.session, None
        if session is not None:
            session.shutdown(stop_first=True)

    # -- lifecycle ------------------------------------------------------------------------
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._start_session()
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        if self.session is None:
            return TransitionCallbackReturn.FAILURE
        self.session.set_limits(self._limits(), self._rate_hz())
        self.session.set_active(True)
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Duty 0 now; what the topics asked for is kept and played again on activate."""
        if self.session is not None:
            self.session.set_active(False)
            self.session.wait_stopped(wait_s=1.0)
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._stop_session()
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._stop_session()
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        if self.session is not None:
            self.session.set_active(False)
            self.session.wait_stopped(wait_s=1.0)
        return TransitionCallbackReturn.SUCCESS

    def close(self) -> None:
        """On exit: duty 0, port closed; nothing is published after this."""
        self._closing = True
        self._stop_session()  # duty 0 over the serial link; needs no ROS context

    def _publish(self, pub: Publisher, msg: object) -> None:
        """Publish from the session thread; quiet once the context is shutting down."""
        if self._closing:
            return
        try:
            pub.publish(msg)
        except Exception:  # rclpy raises RCLError after shutdown
            if rclpy.ok():
                raise

    def _on_params(self, names: set[str]) -> None:
        if "status_period_s" in names:
            self.destroy_timer(self._status_timer)
            self._status_timer = self.create_timer(self.params["status_period_s"], self._publish_status)
        if self.session is None:
            return
        if names & _LINK_PARAMS:
            active = self.session.active
            self._stop_session()
            self._start_session()
            self.session.set_active(active)
            return
        self.session.heartbeat_period_s = self.params["heartbeat_period_s"]
        self.session.set_limits(self._limits(), self._rate_hz())

    # -- topics and services --------------------------------------------------------------
    def _hold_if_stopped(self, kind: str, msg: Any) -> bool:
        """While a stop is latched nothing on the topics restarts the pump: keep it for resume."""
        if not self.latched_stop.hold(kind, msg):
            return False
        self._refuse(kind, "stop is latched (call the resume service)")
        return True

    def _on_table(self, msg: Float64MultiArray) -> None:
        if not self._hold_if_stopped("duty_table", msg):
            self._table_like(msg, "duty_table", lambda q: self.session.set_table(q))

    def _on_once(self, msg: Float64MultiArray) -> None:
        if not self._hold_if_stopped("play_once_table", msg):
            self._table_like(msg, "play_once_table", lambda q: self.session.play_once(q))

    def _table_like(self, msg: Float64MultiArray, what: str, apply: Callable[[list[int]], None]) -> None:
        data = ri.unpack_vector(msg)
        if data.size == 0:
            return self._refuse(what, "empty table")
        session = self.session
        if session is None:
            return self._refuse(what, f"node is {self._state_label()}, not configured")
        capacity = session.hello.table_capacity if session.hello else None
        # a play-once longer than a table is fed chunk by chunk by firmware 1.1+ (chained play-once)
        chained = what == "play_once_table" and session.hello is not None and session.hello.chained_play_once
        if capacity is not None and data.size > capacity and not chained:
            return self._refuse(
                what, f"{data.size} samples, the firmware holds at most {capacity} (RAM: two buffers)"
            )
        try:
            q = table_to_q15(data.tolist(), *self._duty_range())
        except ValueError as exc:
            return self._refuse(what, str(exc))
        apply(q)

    def _scalar(self, msg: Float64, what: str) -> int | None:
        value = float(msg.data)
        lo, hi = self._duty_range()
        if not math.isfinite(value) or not lo <= value <= hi:
            self._refuse(what, f"{value!r} outside the allowed range [{lo:g}, {hi:g}]")
            return None
        if self.session is None:
            self._refuse(what, f"node is {self._state_label()}, not configured")
            return None
        return round(value * Q15_FULL)

    def _on_offset(self, msg: Float64) -> None:
        if self._hold_if_stopped("duty_offset", msg):
            return
        q = self._scalar(msg, "duty_offset")
        if q is not None:
            self.session.set_offset(q)

    def _on_duty(self, msg: Float64) -> None:
        if self._hold_if_stopped("duty_command", msg):
            return
        q = self._scalar(msg, "duty_command")
        if q is not None:
            if not self.params["four_quadrant"] and q < 0:
                q = 0  # one quadrant: a negative command is the paper's "cut at zero"
            self.session.set_duty(q)

    def _on_stop(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        session = self.session
        if session is None:
            response.success = False
            response.message = "not configured: no port open (the firmware boots at duty 0)"
            return response
        self.latched_stop.latched = True  # before the request: nothing arriving meanwhile restarts the pump
        ok = session.request_stop(wait_s=1.0)
        response.success = ok
        response.message = "duty 0, playback stopped; latched until resume" if ok else (
            "not acknowledged: " + (session.last_error or "firmware not connected")
        )
        return response

    def _on_resume(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        """Clear a latched stop and apply what was asked for meanwhile (offset before table)."""
        handlers = {"duty_offset": self._on_offset, "duty_table": self._on_table,
                    "duty_command": self._on_duty, "play_once_table": self._on_once}
        response.message = self.latched_stop.release(handlers)
        response.success = True
        return response

    def _on_save(self, request: SetBool.Request, response: SetBool.Response) -> SetBool.Response:
        session = self.session
        if session is None or not session.connected:
            response.success, response.message = False, "firmware not connected"
            return response
        session.save(bool(request.data))
        response.success = True
        response.message = f"saving the playing table to EEPROM (autostart={bool(request.data)})"
        return response

    # -- session callbacks (session thread) -----------------------------------------------
    def _emit_period(self, index: int, t_s: float, event: PeriodEvent) -> None:
        if self.params["publish_period_start"]:
            self._publish(self.pub_period, ri.pack_period_start(index, t_s, self.rig_clock, self.get_name()))

    def _emit_applied(self, status: Status, t_s: float) -> None:
        applied = ri.pack_samples([t_s], [q15_to_duty(status.applied_q15)], self.rig_clock,
                                  ri.DUTY_APPLIED_TYPE, self.get_name())
        self._publish(self.pub_applied, applied)

    def _on_diag(self, kind: str, message: str) -> None:
        if self._closing or not self.context.ok():
            return  # shutting down: rosout is gone, and the port closing is expected
        self.get_logger().warning(f"{kind}: {message}", throttle_duration_sec=1.0)

    def _publish_status(self) -> None:
        summary = self.session.summary() if self.session is not None else {"connected": False}
        self.pub_status.publish(
            ri.status_message(
                node=self.get_name(), state=self._state_label(), refusals=self._refusals,
                last_refusal=self._last_refusal, stop_latched=self.latched_stop.latched, **summary,
            )
        )

    def _health(self) -> Health:
        """/diagnostics: the serial link (frames, CRC errors, NACKs, reconnects) and the firmware."""
        s = self.session.summary() if self.session is not None else {"connected": False}
        link = s.get("link", {}).get("current_port", {})
        device = s.get("device", {})
        active = self._state_id() == StateMsg.PRIMARY_STATE_ACTIVE
        return Health(
            values={
                "state": self._state_label(), "connected": s["connected"],
                "firmware_version": s.get("firmware", {}).get("version", "unknown"),
                "tx_frames": link.get("tx_frames", 0), "rx_frames": link.get("rx_frames", 0),
                "stop_latched": self.latched_stop.latched, "last_error": s.get("last_error", ""),
                **play_once_progress(s.get("play_once")),
            },
            faults={
                "host_rx_errors": sum(link.get("rx_errors", {}).values()),
                "device_rx_bad_crc": device.get("rx_bad_crc", 0),
                "device_rx_bad_frame": device.get("rx_bad_frame", 0),
                "nacks": sum(link.get("nacks", {}).values()), "retransmits": link.get("retransmits", 0),
                "timeouts": link.get("timeouts", 0), "reconnects": s.get("reconnects", 0),
                "firmware_resets": s.get("firmware_resets", 0),
                "play_once_underruns": s.get("chain_underruns", 0),
            },
            error="" if s["connected"] or not active else (
                f"no link to the firmware on {self.params['port']} ({s.get('last_error') or 'connecting'})"
            ),
            warning="stopped (latched): call resume" if self.latched_stop.latched else "",
        )


def play_once_progress(chain: dict | None) -> dict[str, object]:
    """/diagnostics values of a chained play-once: chunks committed and started of all, its state."""
    if not chain:
        return {}
    return {
        "play_once_state": chain["state"],
        "play_once_chunks": f"{chain['started']} started, {chain['committed']} committed "
                            f"of {chain['chunks']}",
    }


def main(args: list[str] | None = None) -> int:
    """Console script: spin until Ctrl-C or SIGTERM, then duty 0 and close the port (close())."""
    return run_node(ArduinoBridge, args)


if __name__ == "__main__":
    raise SystemExit(main())

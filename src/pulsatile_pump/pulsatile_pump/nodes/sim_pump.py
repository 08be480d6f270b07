"""sim_pump: the core's SimulatedRig behind the topics of the real bridge and flow sensor.

Other nodes cannot tell it from the rig: it publishes `flow` in blocks stamped from the
sample clock, `period_start` events, `duty_applied` and `status`, and takes `duty_table` /
`duty_offset` (swapped only at a period boundary), `duty_command` (streaming), and
`play_once_table` (identification). The `stop` service sets duty 0 from the next sample.

Modes (`mode` parameter):
  lockstep  time is the rig's sample counter; at each period boundary the rig waits for the
            supervisor's update of that period (its `period_metrics` message and the table and
            offset it announces), with `update_timeout_s`, so a run gives the same samples
            however the OS schedules the processes. It drives `/clock`. Idle time is paused.
  realtime  blocks go out when the wall clock reaches their last sample, like the DAQ.
The simulation runs in its own thread; the executor thread only receives.

Back-pressure from the recorder (lockstep, `wait_for_recorder`): a reliable keep-last reader
or writer with history depth D loses nothing as long as no more than D messages of a topic
are unacknowledged; a lockstep pump that runs far ahead of a loaded recorder breaks that
(measured: 2 200 of 1.8 million samples lost at 16x). So the recorder acknowledges on
`recorded` the sample time up to which it has written `flow`, and the pump publishes a block
ending at t only once every acknowledging recorder is within `recorder_window_s` of t (the
slowest one counts). The window in blocks must stay below the stream depth; the parameter
check refuses a window that would not. A recorder silent for `update_timeout_s` while the
pump waits is counted in `recorder_timeouts` and not waited for again until it acknowledges
again (a killed recorder stalls the pump once, not forever). A real rig cannot wait: in
realtime mode only the recorder's deep reader queue protects the samples.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from dataclasses import replace
from typing import Any

import numpy as np
import rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64, Float64MultiArray, MultiArrayDimension, String
from std_srvs.srv import Trigger

from .. import ros_interface as ri
from ..core.control.scenarios import changed_rig
from ..core.errors import PumpConfigError
from ..core.model import paper_model
from ..core.rig import RigConfig, SimulatedRig
from .common import (
    MODEL_RANGES,
    RIG_RANGES,
    LatchedStop,
    ParameterGuard,
    ParamSpec,
    StartupError,
    run_node,
    specs_from_values,
)
from .diagnostics import DiagnosticsPublisher, Health
from .plant_changes import RUNNING_PREFIXES, PlantChanges, fixed_while_running
from .pressure_channels import SimPressure

SIM_ANALOG_TOPIC = "sim/analog"
SYNC_HIGH_VOLTS = 5.0
CLOCK_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)

SPECS = [
    ParamSpec(
        "mode",
        "lockstep",
        "lockstep (faster than real time, waits for the supervisor) or realtime",
        choices=("lockstep", "realtime"),
    ),
    ParamSpec("block_size", 50, "flow samples per published block", low=1, high=10000),
    ParamSpec(
        "update_timeout_s", 5.0, "lockstep: wall seconds to wait for the supervisor's update", 0.001, 600.0
    ),
    ParamSpec(
        "start_timeout_s",
        30.0,
        "wall seconds to wait for the flow subscribers before the first sample",
        0.0,
        3600.0,
    ),
    ParamSpec("min_flow_subscribers", 1, "flow subscribers to wait for before the first sample", 0, 100),
    ParamSpec("max_periods", 0, "table periods to play before stopping (0 = unlimited)", 0, 10**9),
    ParamSpec(
        "max_speed", 0.0, "lockstep: cap as a multiple of real time (0 = as fast as possible)", 0.0, 1e6
    ),
    ParamSpec("publish_clock", True, "publish /clock from the sample clock (one rig per graph)"),
    ParamSpec("wait_for_supervisor", True, "lockstep: wait at period boundaries when a supervisor is up"),
    ParamSpec("publish_flow", True, "publish flow and period_start (false: flow_sensor source:=sim does)"),
    ParamSpec("analog_output", False, "publish the sensor's analog output and sync pulse on sim/analog"),
    ParamSpec(
        "analog.scale_lpm_per_volt",
        1.0,
        "simulated Transonic output: l/min per V",
        -1000.0,
        1000.0,
        read_only=True,
    ),
    ParamSpec(
        "analog.offset_lpm", 0.0, "simulated Transonic output: l/min at 0 V", -100.0, 100.0, read_only=True
    ),
    ParamSpec(
        "analog.sync_pulse_samples",
        10,
        "period-start pulse length on the sync output, samples",
        1,
        10000,
        read_only=True,
    ),
    ParamSpec(
        "free_run_speed", 10.0, "lockstep: speed of play-once and duty_command, x real time", 0.01, 1e4
    ),
    ParamSpec("wait_for_recorder", True, "lockstep: stay within recorder_window_s of the slowest "
              "recorder acknowledging on `recorded`"),
    ParamSpec("recorder_window_s", 0.5, "lockstep: sample seconds the pump may run ahead of the "
              "recorder's acknowledgement, s", 0.001, 60.0),
    ParamSpec("plant_change_period", 0, "period at whose start a run-time plant.* / rig.* change "
              "(a load step) applies (0, or one already begun: the next period)", 0, 10**9),
    ParamSpec("plant_change_file", "", "rig file (plant.*, rig.*, as sim_rig.yaml) the rig changes to "
              "at the start of plant_change_period: a scheduled load step ('' = none)", read_only=True),
]

RECORDER_WINDOW_MAX_BLOCKS = ri.STREAM_QOS.depth // 2
"""Most blocks the pump may run ahead of the recorder: half the stream depth, the other half
covers the recorder's acknowledgement interval and the messages in flight."""


def plant_and_rig_specs() -> list[ParamSpec]:
    """plant.* (true plant, default the paper's) and rig.* (unmodelled effects). Both may be set
    while running (a load step, nodes/plant_changes.py) except what a running rig cannot change."""
    plant = specs_from_values(paper_model().to_parameters("plant."), "true plant", MODEL_RANGES)
    rig = specs_from_values(RigConfig().to_parameters("rig."), "simulated rig", RIG_RANGES)
    return plant + [replace(spec, read_only=fixed_while_running(spec.name)) for spec in rig]


class SimPump(Node):
    """The simulated rig node (see module docstring)."""

    def __init__(self) -> None:
        super().__init__("sim_pump")
        self.plant_changes = PlantChanges()
        self.rig: SimulatedRig | None = None
        self.params = ParameterGuard(self, SPECS + plant_and_rig_specs(), validate=self._check,
                                     on_change=self._on_parameters)
        self.rig = self._build_rig(self.params.values)
        self._schedule_change_file()
        self.rate_hz = self.rig.config.sample_rate_hz
        self._cond = threading.Condition()
        self._stop_thread = threading.Event()
        # playback state, guarded by _cond
        self.state = "idle"  # idle | table | command | once | finished
        self.table: np.ndarray | None = None
        self.offset = 0.0
        self.pending_table: np.ndarray | None = None
        self.pending_offset: float | None = None
        self.command_duty = 0.0
        self.once: np.ndarray | None = None
        self.position = 0
        self.period_index = -1
        self.periods_played = 0
        self.tables_received = 0
        self.offsets_received = 0
        self.acks: dict[int, tuple[int, int]] = {}
        self.recorder_acks: dict[int, float] = {}  # recorder id -> sample time it has written up to, s
        self.recorder_lost = False  # a recorder went silent while the pump waited: wait on its next ack
        self.recorder_timeouts = 0
        self.first_sample_time_s: float | None = None
        self._flow_sums = np.zeros(3)  # samples, true flow, measured flow (l/min): run means in status
        self.last_table_number = 0  # the sender's number of the newest duty table (ri.pack_table)
        self.numbered_tables = True  # cleared once an unnumbered table comes (counts then)
        self._boundary_wall: dict[int, float] = {}  # period -> wall time its last sample went out
        self.lockstep_timeouts = 0
        self.last_error = ""
        self.latched_stop = LatchedStop()  # latched by the stop service until resume
        self.latencies_s: deque[float] = deque(maxlen=1000)
        self.wall_start = time.monotonic()
        self.wall_end: float | None = None

        self.flow_pub = self.create_publisher(ri.FLOW_TYPE, ri.FLOW, ri.STREAM_QOS)
        self.duty_pub = self.create_publisher(ri.DUTY_APPLIED_TYPE, ri.DUTY_APPLIED, ri.STREAM_QOS)
        self.period_pub = self.create_publisher(ri.PERIOD_START_TYPE, ri.PERIOD_START, ri.EVENT_QOS)
        # the simulated clock starts at the wall time the run began: bags show the real date
        self.rig_clock = ri.RigClock(time.time_ns, epoch_ns=time.time_ns())
        self.pressure = SimPressure(self, self.rig_clock) if self.rig.config.windkessel is not None else None
        self.status_pub = self.create_publisher(String, ri.STATUS, ri.EVENT_QOS)
        self.analog_pub = (
            self.create_publisher(Float64MultiArray, SIM_ANALOG_TOPIC, ri.STREAM_QOS)
            if self.params["analog_output"]
            else None
        )
        self.clock_pub = (
            self.create_publisher(Clock, "/clock", CLOCK_QOS) if self.params["publish_clock"] else None
        )
        self.create_subscription(ri.DUTY_TABLE_TYPE, ri.DUTY_TABLE, self._on_table, ri.LATCHED_QOS)
        self.create_subscription(Float64, ri.DUTY_OFFSET, self._on_offset, ri.LATCHED_QOS)
        self.create_subscription(Float64, ri.DUTY_COMMAND, self._on_command, ri.COMMAND_QOS)
        self.create_subscription(ri.PLAY_ONCE_TABLE_TYPE, ri.PLAY_ONCE_TABLE, self._on_play_once,
                                 ri.LATCHED_QOS)
        self.create_subscription(ri.PERIOD_METRICS_TYPE, ri.PERIOD_METRICS, self._on_metrics, ri.STREAM_QOS)
        self.create_subscription(Float64MultiArray, ri.RECORDED, self._on_recorded, ri.EVENT_QOS)
        self.create_service(Trigger, ri.STOP_SERVICE, self._on_stop)
        self.create_service(Trigger, ri.RESUME_SERVICE, self._on_resume)
        # status goes out from the simulation thread (every wall second): measured here, the
        # events executor does not fire timers while another Python thread is busy
        self._next_status = 0.0
        self.diagnostics = DiagnosticsPublisher(self, "simulated rig", self._health, hardware_id="simulated")
        self._thread = threading.Thread(target=self._run, name="sim_pump", daemon=True)
        self._thread.start()

    # -- parameters -------------------------------------------------------------------------

    @staticmethod
    def _build_rig(values: dict[str, Any]) -> SimulatedRig:
        return SimulatedRig.from_parameters(
            {k: v for k, v in values.items() if k.startswith(("plant.", "rig."))},
            source="sim_pump parameters",
        )

    def _check(self, candidate: dict[str, Any]) -> None:
        target = self._build_rig(candidate)
        running = getattr(self, "rig", None)  # None while the node starts
        if running is not None:
            changed_rig(running, target.plant, target.config)  # refuses another plant order
        self._checked_rig = target  # what an accepted change queues (_on_parameters)
        rate_hz = float(candidate.get("rig.sample_rate_hz", RigConfig().sample_rate_hz))
        blocks = float(candidate["recorder_window_s"]) * rate_hz / int(candidate["block_size"])
        if blocks > RECORDER_WINDOW_MAX_BLOCKS:
            longest = RECORDER_WINDOW_MAX_BLOCKS * int(candidate["block_size"]) / rate_hz
            raise ValueError(
                f"recorder_window_s: {candidate['recorder_window_s']} s is {blocks:.0f} blocks of "
                f"{candidate['block_size']} samples; allowed (0, {longest:g}] s (at most "
                f"{RECORDER_WINDOW_MAX_BLOCKS} blocks, half the stream queue depth)"
            )

    def _schedule_change_file(self) -> None:
        path = str(self.params["plant_change_file"])
        if not path:
            return
        try:
            target = SimulatedRig.load(path, self.get_name())
            changed_rig(self.rig, target.plant, target.config)
        except (OSError, PumpConfigError) as exc:
            raise StartupError(f"sim_pump: plant_change_file {path}: {exc}") from None
        self.plant_changes.request(target, {f"plant_change_file {path}"},
                                   int(self.params["plant_change_period"]))

    def _on_parameters(self, names: set[str]) -> None:
        """A plant.* / rig.* change: queued for the start of period plant_change_period."""
        names = {name for name in names if name.startswith(RUNNING_PREFIXES)}
        if not names:
            return
        with self._cond:
            self.plant_changes.request(self._checked_rig, names, int(self.params["plant_change_period"]))
        self.get_logger().info(f"rig change queued for period {self.params['plant_change_period']} "
                               f"or the next to start: {sorted(names)}")

    # -- subscriptions (executor thread) ------------------------------------------------------

    def _valid_duty(self, values: np.ndarray, what: str) -> bool:
        if values.size == 0 or not np.all(np.isfinite(values)):
            self._error(f"{what} refused: empty or not finite")
            return False
        return True

    def _hold_if_stopped(self, kind: str, msg: Any) -> bool:
        """While a stop is latched nothing on the topics restarts the pump: keep it for resume."""
        if not self.latched_stop.hold(kind, msg):
            return False
        self._error(f"{kind} held: stop is latched (call the resume service)")
        return True

    def _on_table(self, msg: Float64MultiArray) -> None:
        if self._hold_if_stopped("duty_table", msg):
            return
        table = ri.unpack_vector(msg)
        with self._cond:
            self.tables_received += 1
            number = ri.table_number(msg)
            self.numbered_tables &= number is not None
            self.last_table_number = number if number is not None else self.tables_received
            if self._valid_duty(table, "duty_table"):
                if self.state == "table":
                    self.pending_table = table
                else:
                    self.table, self.pending_table = table, None
                    if self.pending_offset is not None:
                        self.offset, self.pending_offset = self.pending_offset, None
                    self.state, self.position = "table", 0
            self._cond.notify_all()

    def _on_offset(self, msg: Float64) -> None:
        if self._hold_if_stopped("duty_offset", msg):
            return
        with self._cond:
            self.offsets_received += 1
            if np.isfinite(msg.data):
                if self.state == "table":
                    self.pending_offset = float(msg.data)
                else:
                    self.offset = float(msg.data)
            else:
                self._error("duty_offset refused: not finite")
            self._cond.notify_all()

    def _on_command(self, msg: Float64) -> None:
        if self._hold_if_stopped("duty_command", msg):
            return
        with self._cond:
            if np.isfinite(msg.data):
                self.command_duty = float(msg.data)
                self.state = "command"
            else:
                self._error("duty_command refused: not finite")
            self._cond.notify_all()

    def _on_play_once(self, msg: Float64MultiArray) -> None:
        if self._hold_if_stopped("play_once_table", msg):
            return
        table = ri.unpack_vector(msg)
        with self._cond:
            if self._valid_duty(table, "play_once_table"):
                self.once, self.position, self.state = table, 0, "once"
            self._cond.notify_all()

    def _on_metrics(self, msg: Float64MultiArray) -> None:
        try:
            metrics = ri.unpack_labelled(msg)
        except ValueError:
            return
        try:  # a foreign or malformed message (NaN counts) must not stop the pump
            index = int(metrics.get("period_index", -1))
            ack = (int(metrics.get("table_sequence", 0)), int(metrics.get("offset_sequence", 0)))
        except (ValueError, TypeError, OverflowError):
            return
        with self._cond:
            self.acks[index] = ack
            for old in [k for k in self.acks if k < index - 100]:  # a days-long run: memory stays flat
                del self.acks[old]
            sent = self._boundary_wall.pop(index, None)
            if sent is not None:  # period end -> its update here, in either mode
                self.latencies_s.append(time.monotonic() - sent)
            self._cond.notify_all()

    def _on_recorded(self, msg: Float64MultiArray) -> None:
        """A recorder's acknowledgement: it has written flow up to `sample_time_s`."""
        try:
            ack = ri.unpack_labelled(msg)
            recorder, written_s = int(ack["recorder_id"]), float(ack["sample_time_s"])
        except (KeyError, ValueError):
            return
        with self._cond:
            self.recorder_acks[recorder] = max(written_s, self.recorder_acks.get(recorder, written_s))
            self.recorder_lost = False
            self._cond.notify_all()

    def _recorder_caught_up(self, block_end_s: float) -> bool:
        """Lock held: may a block ending at block_end_s go out (see module docstring)?"""
        if self.recorder_acks:
            slowest = min(self.recorder_acks.values())
        elif self.recorder_lost or self.count_publishers(ri.RECORDED) == 0:
            return True
        else:  # a recorder is up but has not acknowledged yet: the window counts from the first sample
            slowest = self.first_sample_time_s if self.first_sample_time_s is not None else block_end_s
        return block_end_s - slowest <= float(self.params["recorder_window_s"]) + 0.5 / self.rate_hz

    def _recorder_lag_s(self) -> float | None:
        """Sample seconds between the pump and the slowest recorder (status)."""
        acks = list(self.recorder_acks.values())
        return self.rig.time_s - min(acks) if acks else None

    def _wait_for_recorder(self, block_end_s: float) -> None:
        """Lockstep back-pressure: wait until the slowest recorder is within the window."""
        if not (self._lockstep() and self.params["wait_for_recorder"]):
            return
        with self._cond:
            if self.first_sample_time_s is None:
                self.first_sample_time_s = block_end_s - float(self.params["block_size"]) / self.rate_hz
            ready = self._cond.wait_for(
                lambda: self._stop_thread.is_set() or self._recorder_caught_up(block_end_s),
                float(self.params["update_timeout_s"]),
            )
            if not ready:
                self.recorder_timeouts += 1
                self.recorder_acks.clear()
                self.recorder_lost = True
                self._error(
                    f"lockstep: no recorder acknowledgement within {self.params['update_timeout_s']} s "
                    f"(recorder behind or gone); playing on without waiting until it acknowledges again"
                )

    def _on_stop(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        with self._cond:
            self.state, self.table, self.pending_table, self.once = "idle", None, None, None
            self.pending_offset, self.offset, self.command_duty, self.position = None, 0.0, 0.0, 0
            self.latched_stop.latched = True
            self._cond.notify_all()
        response.success = True
        response.message = "duty 0 from the next sample, table playback stopped; latched until resume"
        self.get_logger().info("stop: " + response.message)
        return response

    def _on_resume(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        """Clear a latched stop and apply what was asked for meanwhile (offset before table)."""
        handlers = {"duty_offset": self._on_offset, "duty_table": self._on_table,
                    "duty_command": self._on_command, "play_once_table": self._on_play_once}
        response.message = self.latched_stop.release(handlers)
        response.success = True
        self.get_logger().info(response.message)
        return response

    def _error(self, text: str) -> None:
        self.last_error = text
        self.get_logger().warning(text)

    # -- simulation thread ----------------------------------------------------------------------

    def _lockstep(self) -> bool:
        return self.params["mode"] == "lockstep"

    def _next_block(self) -> tuple[np.ndarray, bool, bool] | None:
        """Duty for the next block, whether it starts a period, whether it ends one (lock held)."""
        size = int(self.params["block_size"])
        if self.state == "table" and self.table is not None:
            starts = self.position == 0
            n = min(size, self.table.size - self.position)
            duty = self.table[self.position : self.position + n] + self.offset
            return duty, starts, self.position + n >= self.table.size
        if self.state == "once" and self.once is not None:
            n = min(size, self.once.size - self.position)
            return self.once[self.position : self.position + n].copy(), False, False
        if self.state == "command":
            return np.full(size, self.command_duty), False, False
        if not self._lockstep():  # realtime idle: the pump stands still, the sensor still reads
            return np.zeros(size), False, False
        return None  # lockstep idle: time stands still

    def _wait_for_start(self) -> None:
        """Wait for the readers (both modes: unlike a DAQ, a simulated rig can wait for them)."""
        deadline = time.monotonic() + float(self.params["start_timeout_s"])
        need = int(self.params["min_flow_subscribers"])

        def missing() -> bool:
            analog = self.analog_pub is not None and self.analog_pub.get_subscription_count() < 1
            return analog or self.flow_pub.get_subscription_count() < need

        while not self._stop_thread.is_set() and missing():
            if time.monotonic() > deadline:
                self._error(
                    f"start: only {self.flow_pub.get_subscription_count()} of {need} flow subscribers"
                )
                return
            self._stop_thread.wait(0.02)

    def _run(self) -> None:
        try:
            self._wait_for_start()
            self.wall_start = time.monotonic()
            self._anchor = (self.wall_start, 0.0, 1.0)
            while not self._stop_thread.is_set():
                with self._cond:
                    step = self._next_block()
                    if step is None:
                        self._cond.wait(0.1)
                        self._status_tick()
                        continue
                    duty, starts, ends = step
                    if starts and self.period_index == -1 and self._supervised():
                        # the first period waits for the supervisor's opening announcement
                        deadline = time.monotonic() + float(self.params["update_timeout_s"])
                        while not self._stop_thread.is_set() and time.monotonic() < deadline:
                            if self._acked(-1) and self._events_matched():
                                break
                            self._cond.wait(0.02)  # discovery changes come without a notify
                        self._swap_pending()
                        step = self._next_block()
                        if step is None:
                            continue
                        duty, starts, ends = step
                    if starts:
                        self.period_index += 1
                        self.rig = self.plant_changes.apply_if_due(self.rig, self.period_index)
                        if self.params["publish_flow"]:
                            self.period_pub.publish(ri.pack_period_start(self.period_index, self.rig.time_s,
                                                                           self.rig_clock, self.get_name()))
                    block = self.rig.run(duty)
                    self._flow_sums += (block.t_s.size, block.true_flow_lpm.sum(), block.flow_lpm.sum())
                    self.position += duty.size
                    if self.state == "once" and self.once is not None and self.position >= self.once.size:
                        self.state, self.once, self.position = "idle", None, 0
                self._pace(block.t_s[-1] + 1.0 / self.rate_hz)  # out once its last sample is taken
                self._wait_for_recorder(block.t_s[-1] + 1.0 / self.rate_hz)
                self._publish_block(block, starts)
                self._status_tick()
                if ends:
                    self._period_boundary()
        except Exception as exc:
            if self._stop_thread.is_set() or not rclpy.ok():
                return  # shutting down
            self._error(f"simulation stopped: {exc!r}")
            with self._cond:
                self.state = "idle"

    def _publish_block(self, block, starts_period: bool) -> None:
        t = block.t_s
        if self.params["publish_flow"]:
            self.flow_pub.publish(ri.pack_samples(t, block.flow_lpm / ri.LPM_PER_M3S, self.rig_clock,
                                                  ri.FLOW_TYPE, self.get_name(), 1.0 / self.rate_hz))
        if self.analog_pub is not None:
            self.analog_pub.publish(self._analog(block, starts_period))
        self.duty_pub.publish(ri.pack_samples(t, block.duty_applied, self.rig_clock, ri.DUTY_APPLIED_TYPE,
                                              self.get_name(), 1.0 / self.rate_hz))
        if self.pressure is not None and block.pressure_pa is not None:
            self.pressure.publish(t, block.pressure_pa)
        if self.clock_pub is not None:
            self.clock_pub.publish(Clock(clock=self.rig_clock.stamp(t[-1] + 1.0 / self.rate_hz)))

    def _analog(self, block, starts_period: bool) -> Float64MultiArray:
        """What the DAQ would read: (time s, flow output V, sync pulse V) per sample."""
        volts = (block.flow_lpm - self.params["analog.offset_lpm"]) / self.params["analog.scale_lpm_per_volt"]
        sync = np.zeros(volts.size)
        if starts_period:
            sync[: int(self.params["analog.sync_pulse_samples"])] = SYNC_HIGH_VOLTS
        n = volts.size
        msg = Float64MultiArray()
        msg.layout.dim = [
            MultiArrayDimension(label="time_s,flow_volts,sync_volts", size=3, stride=3 * n),
            MultiArrayDimension(label="sample", size=n, stride=n),
        ]
        msg.data = np.concatenate([block.t_s, volts, sync]).tolist()
        return msg

    def _pace(self, sim_time_s: float) -> None:
        """Realtime: wait until the wall clock reaches the block's end; lockstep: the speed cap."""
        if not self._lockstep():
            speed = 1.0
        elif self.state in ("once", "command"):  # nobody waits on these: no faster than consumers
            speed = float(self.params["free_run_speed"])
        else:
            speed = float(self.params["max_speed"])
        if speed <= 0.0:
            return
        now = time.monotonic()
        wall0, sim0, speed0 = self._anchor
        delay = wall0 + (sim_time_s - sim0) / speed - now
        if speed != speed0 or delay < -0.5:  # new regime or after a pause: pace from here
            self._anchor = (now, sim_time_s, speed)
            return
        if delay > 0.0:
            self._stop_thread.wait(delay)

    def _period_boundary(self) -> None:
        """End of a table period: in lockstep wait for its update, then swap table and offset."""
        supervised = self._supervised()
        with self._cond:
            index = self.period_index
            self.periods_played += 1
            self._boundary_wall[index] = time.monotonic()
            if len(self._boundary_wall) > 100:  # nobody answers: forget the oldest
                self._boundary_wall.pop(min(self._boundary_wall))
            if supervised:
                ready = self._cond.wait_for(
                    lambda: self._stop_thread.is_set() or self.state != "table" or self._acked(index),
                    float(self.params["update_timeout_s"]),
                )
                if not ready:
                    self.lockstep_timeouts += 1
                    self._error(
                        f"lockstep: no update for period {index} within {self.params['update_timeout_s']} s"
                    )
            if self.state != "table":
                return
            self._swap_pending()
            self.position = 0
            limit = int(self.params["max_periods"])
            if limit and self.periods_played >= limit:
                self.state, self.table = "finished", None
                self.wall_end = time.monotonic()
                self.get_logger().info(f"played {self.periods_played} periods: finished, duty 0")
        if self.state == "finished":
            self._publish_status()

    def _swap_pending(self) -> None:
        if self.pending_table is not None:
            self.table, self.pending_table = self.pending_table, None
        if self.pending_offset is not None:
            self.offset, self.pending_offset = self.pending_offset, None

    def _events_matched(self) -> bool:
        """Every flow reader also reads period_start (the supervisor and the recorder do)."""
        if not self.params["publish_flow"]:
            return True
        need = min(int(self.params["min_flow_subscribers"]), self.flow_pub.get_subscription_count())
        return self.period_pub.get_subscription_count() >= need

    def _supervised(self) -> bool:
        """Lockstep with a supervisor up: period boundaries wait for its update."""
        return (
            self._lockstep()
            and bool(self.params["wait_for_supervisor"])
            and self.count_publishers(ri.PERIOD_METRICS) > 0
        )

    def _acked(self, index: int) -> bool:
        if index == -1:  # the opening table and offset are latched: both must be here
            return self.tables_received >= 1 and self.offsets_received >= 1
        ack = self.acks.get(index)
        if ack is None:
            return False
        if self.numbered_tables:
            # the update is here when the newest table is the one the supervisor names. A
            # restarted supervisor numbers from 1 again: comparing with the tables received
            # since the pump started would pass before its first table arrived, and every
            # update would then land a period late
            tables_here = self.last_table_number == ack[0]
        else:
            tables_here = self.tables_received >= ack[0]
        return tables_here and self.offsets_received >= ack[1]

    # -- status -----------------------------------------------------------------------------

    def status(self) -> dict[str, Any]:
        lat = np.asarray(self.latencies_s) if self.latencies_s else np.zeros(0)
        wall = (self.wall_end or time.monotonic()) - self.wall_start
        return {
            "node": "sim_pump",
            "state": self.state,
            "mode": self.params["mode"],
            "sample_index": self.rig.sample_index,
            "time_s": self.rig.time_s,
            "period_index": self.period_index,
            "periods_played": self.periods_played,
            "tables_received": self.tables_received,
            "offsets_received": self.offsets_received,
            "lockstep_timeouts": self.lockstep_timeouts,
            "recorder_timeouts": self.recorder_timeouts,
            "true_flow_mean_lpm": self._flow_sums[1] / self._flow_sums[0] if self._flow_sums[0] else None,
            "measured_flow_mean_lpm": self._flow_sums[2] / self._flow_sums[0] if self._flow_sums[0] else None,
            "recorder_lag_s": self._recorder_lag_s(),
            "stop_latched": self.latched_stop.latched,
            "speed_x_real_time": self.rig.time_s / wall if wall > 0 else 0.0,
            "update_latency_mean_ms": float(1e3 * lat.mean()) if lat.size else None,
            "update_latency_max_ms": float(1e3 * lat.max()) if lat.size else None,
            **self.plant_changes.status(),
            "last_error": self.last_error,
        }

    def _status_tick(self) -> None:
        now = time.monotonic()
        if now >= self._next_status:
            self._next_status = now + 1.0
            self._publish_status()

    def _publish_status(self) -> None:
        self.status_pub.publish(ri.status_message(**self.status()))
        self.diagnostics.tick()

    def _health(self) -> Health:
        """/diagnostics: the simulated rig's clock and the lockstep handshake."""
        s = self.status()
        keys = ("state", "mode", "sample_index", "time_s", "periods_played", "speed_x_real_time")
        return Health(
            values={k: s[k] for k in keys},
            faults={"lockstep_timeouts": self.lockstep_timeouts},
            warning="stopped (latched): call resume" if self.latched_stop.latched else "",
        )

    def close(self) -> None:
        """Stop the simulation thread (duty 0 is implied: no more samples)."""
        self._stop_thread.set()
        with self._cond:
            self._cond.notify_all()
        self._thread.join(timeout=2.0)


def main(args: list[str] | None = None) -> int:
    return run_node(SimPump, args)


if __name__ == "__main__":
    raise SystemExit(main())


__all__ = ["SimPump", "StartupError", "main"]

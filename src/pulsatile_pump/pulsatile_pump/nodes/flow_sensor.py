"""flow_sensor: the Transonic's analog output through an NI DAQ, as `flow` blocks (lifecycle node).

The DAQ's sample clock times everything: acquisition is hardware-timed and continuous
(`sample_rate_hz`, 1 kHz by default), read in blocks of `block_size`; sample k of the run is
stamped k / rate on the DAQ clock, so no host jitter reaches the data. Volts become flow by
the calibration Q[l/min] = scale_lpm_per_volt * V + offset_lpm; `flow` carries m³/s (REP 103).
With `sync_channel` set, a second channel reads the firmware's period-start pulse and this
node publishes `period_start` at each rising edge, timed on the same DAQ clock as the flow.

Lifecycle: configure opens the DAQ task (or, without the NI-DAQmx runtime, fails with what to
install), activate starts acquisition, deactivate stops it, cleanup releases the device. With
`autostart` the node configures and activates itself; a failed configure ends the process.

`source: sim` reads the simulated rig's analog output (sim_pump with `analog_output: true`
publishes its sensor volts and sync pulse on `sim/analog`) through the same code path;
`source: twin` the digital twin's simulated DAQ (twin.daq_source, docs/twin.md), likewise.

`sensor.cutoff_hz` is the Transonic's output filter setting (10, 40, 100 or 160 Hz, nothing
else: core.sensor.TRANSONIC_FILTER_SETTINGS_HZ), `sensor.order` its order and `sensor.delay_s`
the delay from the flow to a DAQ sample: the known sensor dynamics the identification takes
out and the controller allows for; the status reports them. With `source: sim` and
`sensor.simulate: true` this node is the simulated meter: it applies them to `sim/analog`
(then turn the sim rig's own sensor off, rig.sensor_filter_order 0 and rig.sensor_delay_s 0,
or the signal is filtered twice).
"""

from __future__ import annotations

import threading
import time
from typing import Any

import numpy as np
from rclpy.lifecycle import LifecycleNode, State, TransitionCallbackReturn
from std_msgs.msg import Float64MultiArray, String

from .. import ros_interface as ri
from ..core.sensor import MAX_SENSOR_DELAY_S, TRANSONIC_FILTER_SETTINGS_HZ, SensorDynamics, SensorLine
from .common import ParameterGuard, ParamSpec, run_node
from .diagnostics import DiagnosticsPublisher, Health
from .pressure_channels import PRESSURE_SPECS, PressureInputs, check_pressure_specs, pressure_daq_channels

NI_DAQMX_HELP = (
    "the NI-DAQmx driver runtime is not installed. Install NI-DAQmx (Linux: the ni-daqmx "
    "package from NI's Linux driver repository; Windows: the NI-DAQmx runtime), or run "
    "`python -m nidaqmx installdriver`; then check the device with NI MAX / `nidaqmxconfig`. "
    "For the simulated rig set the parameter source:=sim."
)
SIM_ANALOG_TOPIC = "sim/analog"

SPECS = [
    ParamSpec(
        "source",
        "daq",
        "daq (NI-DAQmx), sim (sim_pump's analog output) or twin (the twin's DAQ, docs/twin.md)",
        choices=("daq", "sim", "twin"),
        read_only=True,
    ),
    ParamSpec("twin_socket", "", "source twin: the twin's DAQ socket (<workdir>/daq.sock)", read_only=True),
    ParamSpec("device_channel", "Dev1/ai0", "DAQ analog input of the Transonic flow output", read_only=True),
    ParamSpec(
        "sync_channel",
        "",
        "DAQ analog input of the firmware's period-start pulse (empty = none)",
        read_only=True,
    ),
    ParamSpec(
        "terminal_config",
        "RSE",
        "analog input terminal configuration",
        choices=("RSE", "NRSE", "DIFF", "PSEUDO_DIFF", "DEFAULT"),
        read_only=True,
    ),
    ParamSpec("sample_rate_hz", 1000.0, "hardware sample clock, Hz", 1.0, 250000.0, read_only=True),
    ParamSpec("block_size", 50, "samples per read and per flow message", 1, 100000, read_only=True),
    ParamSpec("min_volts", -10.0, "input range low, V", -10.0, 10.0, read_only=True),
    ParamSpec("max_volts", 10.0, "input range high, V", -10.0, 10.0, read_only=True),
    ParamSpec("scale_lpm_per_volt", 1.0, "calibration: flow per volt, l/min per V", -1000.0, 1000.0),
    ParamSpec("offset_lpm", 0.0, "calibration: flow at 0 V, l/min", -100.0, 100.0),
    ParamSpec("sync_threshold_volts", 2.5, "rising edge of the sync pulse, V", -10.0, 10.0),
    ParamSpec("autostart", True, "configure and activate at start"),
    ParamSpec("min_flow_subscribers", 0,
              "flow readers (with a sync channel: as many period_start readers) matched before the "
              "acquisition starts, so the recorder gets the DAQ's first sample (0 = start at once)", 0, 100),
    ParamSpec("start_timeout_s", 30.0, "wall seconds to wait for those readers; then start anyway",
              0.0, 3600.0),
    ParamSpec("sensor.cutoff_hz", 160.0, "Transonic output filter setting: 10, 40, 100 or 160 Hz",
              10.0, 160.0, read_only=True),
    ParamSpec("sensor.order", 2, "order of that (Butterworth) filter; 0 = none", 0, 8, read_only=True),
    ParamSpec("sensor.delay_s", 0.0, "delay from the flow to a DAQ sample, s", 0.0, MAX_SENSOR_DELAY_S,
              read_only=True),
    ParamSpec("sensor.simulate", False, "source sim: apply the filter and delay to sim/analog",
              read_only=True),
    *PRESSURE_SPECS,
]


def sensor_of(params: dict[str, Any]) -> SensorDynamics:
    """The known sensor dynamics from the parameters (refused unless a Transonic filter setting)."""
    if float(params["sensor.cutoff_hz"]) not in TRANSONIC_FILTER_SETTINGS_HZ:
        allowed = ", ".join(f"{v:g}" for v in TRANSONIC_FILTER_SETTINGS_HZ)
        raise ValueError(f"sensor.cutoff_hz = {params['sensor.cutoff_hz']} is not a Transonic filter "
                         f"setting: allowed {allowed} Hz")
    return SensorDynamics.from_parameters(
        {k: params[k] for k in ("sensor.cutoff_hz", "sensor.order", "sensor.delay_s")}
    )


def volts_to_lpm(volts: np.ndarray, scale_lpm_per_volt: float, offset_lpm: float) -> np.ndarray:
    """The Transonic's calibration: Q = scale V + offset (l/min)."""
    return scale_lpm_per_volt * np.asarray(volts, dtype=float) + offset_lpm


def rising_edges(sync_volts: np.ndarray, threshold: float, previous_high: bool) -> tuple[np.ndarray, bool]:
    """Indices where the sync signal crosses the threshold upwards; and whether it ends high."""
    high = np.asarray(sync_volts) >= threshold
    before = np.concatenate([[previous_high], high[:-1]])
    return np.flatnonzero(high & ~before), bool(high[-1]) if high.size else previous_high


class DaqSource:
    """Hardware-timed continuous acquisition with nidaqmx, read in blocks."""

    def __init__(self, params: dict[str, Any]):
        import nidaqmx
        from nidaqmx.constants import AcquisitionType, TerminalConfiguration
        from nidaqmx.stream_readers import AnalogMultiChannelReader

        self.block = int(params["block_size"])
        self.with_sync = bool(params["sync_channel"])
        pressure = pressure_daq_channels(params)
        self.channels = 1 + self.with_sync + len(pressure)
        self.task = nidaqmx.Task()  # DaqNotFoundError without the runtime
        try:
            terminal = getattr(TerminalConfiguration, params["terminal_config"])
            for channel in [params["device_channel"]] + (
                [params["sync_channel"]] if params["sync_channel"] else []
            ) + pressure:
                self.task.ai_channels.add_ai_voltage_chan(
                    channel,
                    terminal_config=terminal,
                    min_val=params["min_volts"],
                    max_val=params["max_volts"],
                )
            rate = float(params["sample_rate_hz"])
            self.task.timing.cfg_samp_clk_timing(
                rate, sample_mode=AcquisitionType.CONTINUOUS, samps_per_chan=max(10 * self.block, int(rate))
            )
            self.reader = AnalogMultiChannelReader(self.task.in_stream)
        except Exception:
            self.task.close()
            raise
        self.buffer = np.zeros((self.channels, self.block))

    def start(self) -> None:
        self.task.start()

    def read(self, stop: threading.Event):
        """The next block (blocks until the DAQ has it): (flow volts, sync volts or None,
        pressure volts per channel)."""
        self.reader.read_many_sample(self.buffer, number_of_samples_per_channel=self.block, timeout=10.0)
        sync = self.buffer[1].copy() if self.with_sync else None
        return self.buffer[0].copy(), sync, self.buffer[1 + self.with_sync :].copy()

    def stop(self) -> None:
        self.task.stop()

    def close(self) -> None:
        self.task.close()


class SimSource:
    """The simulated rig's analog output (sim/analog: time, flow volts, sync volts)."""

    def __init__(self, node: LifecycleNode, params: dict[str, Any]):
        self.node = node
        self.queue: list[tuple[np.ndarray, np.ndarray]] = []
        self.cond = threading.Condition()
        self.running = False  # like a stopped DAQ task: nothing is acquired while inactive
        self.sensor = sensor_of(params) if params["sensor.simulate"] else None
        self.line: SensorLine | None = None  # built at the first block, settled at its level
        self.sub = node.create_subscription(
            Float64MultiArray, SIM_ANALOG_TOPIC, self._on_block, ri.STREAM_QOS
        )

    def _on_block(self, msg: Float64MultiArray) -> None:
        data = np.asarray(msg.data, dtype=float)
        n = msg.layout.dim[1].size if len(msg.layout.dim) == 2 else 0
        rows = msg.layout.dim[0].size if n else 0
        if n == 0 or rows < 3 or data.size != rows * n:
            return
        with self.cond:
            if not self.running:
                return
            volts = data[n : 2 * n]
            if self.sensor is not None:
                if self.line is None:
                    self.line = SensorLine(self.sensor, float(self.node.params["sample_rate_hz"]), volts[0])
                volts = self.line.run(volts)
            self.queue.append((volts, data[2 * n : 3 * n], data[3 * n :].reshape(rows - 3, n)))
            self.cond.notify_all()

    def start(self) -> None:
        with self.cond:
            self.queue.clear()
            self.running = True

    def read(self, stop: threading.Event):
        with self.cond:
            while not self.queue:
                if stop.is_set():
                    return None
                self.cond.wait(0.1)
            return self.queue.pop(0)

    def stop(self) -> None:
        with self.cond:
            self.running = False
            self.cond.notify_all()

    def close(self) -> None:
        self.node.destroy_subscription(self.sub)


class FlowSensor(LifecycleNode):
    """The flow sensor node (see module docstring)."""

    def __init__(self) -> None:
        super().__init__("flow_sensor")
        self.params = ParameterGuard(self, SPECS, validate=self._check)
        self.source: DaqSource | SimSource | None = None
        self.samples = 0
        self.periods = 0
        self.last_error = ""
        self._sync_high = False
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.flow_pub = self.create_lifecycle_publisher(ri.FLOW_TYPE, ri.FLOW, ri.STREAM_QOS)
        self.period_pub = self.create_lifecycle_publisher(ri.PERIOD_START_TYPE, ri.PERIOD_START, ri.EVENT_QOS)
        self.rig_clock = ri.node_clock(self)  # DAQ clock -> ROS time, anchored at the first block's end
        self.pressure = PressureInputs(self, self.rig_clock, self.params.values) \
            if pressure_daq_channels(self.params.values) else None
        self.status_pub = self.create_publisher(String, ri.STATUS, ri.EVENT_QOS)
        self.create_timer(1.0, self._publish_status)
        self._rate_window = (time.monotonic(), 0)  # (wall s, samples) at the previous report
        hardware = self.params["device_channel"] if self.params["source"] == "daq" else "sim/analog"
        self.diagnostics = DiagnosticsPublisher(self, "acquisition", self._health, hardware)
        self.failed_to_start = False
        if self.params["autostart"]:
            if self.trigger_configure() != TransitionCallbackReturn.SUCCESS:
                self.failed_to_start = True
            else:
                self.trigger_activate()

    def _check(self, candidate: dict[str, Any]) -> None:
        if candidate["max_volts"] <= candidate["min_volts"]:
            raise ValueError(
                f"max_volts = {candidate['max_volts']} must exceed min_volts = {candidate['min_volts']}"
            )
        if candidate["scale_lpm_per_volt"] == 0.0:
            raise ValueError("scale_lpm_per_volt = 0 is invalid: allowed a non-zero calibration")
        sensor_of(candidate).discrete_sos(candidate["sample_rate_hz"])  # a cutoff below the Nyquist rate
        check_pressure_specs(candidate)

    # -- lifecycle ------------------------------------------------------------------------------

    def on_configure(self, state: State) -> TransitionCallbackReturn:
        values = self.params.values
        if values["source"] == "sim":
            self.source = SimSource(self, values)
            return TransitionCallbackReturn.SUCCESS
        if values["source"] == "twin":
            from ..twin.daq_source import TwinDaqSource

            try:
                self.source = TwinDaqSource(values)
            except OSError as exc:
                self.last_error = f"twin DAQ at {values['twin_socket']!r}: {exc} (start the twin first)"
                self.get_logger().error(self.last_error)
                return TransitionCallbackReturn.FAILURE
            return TransitionCallbackReturn.SUCCESS
        try:
            import nidaqmx.errors
        except ImportError:
            self.last_error = (
                "the nidaqmx Python package is missing: pip install nidaqmx; then " + NI_DAQMX_HELP
            )
            self.get_logger().error(self.last_error)
            return TransitionCallbackReturn.FAILURE
        try:
            self.source = DaqSource(values)
        except nidaqmx.errors.DaqNotFoundError:
            self.last_error = "cannot read the flow sensor: " + NI_DAQMX_HELP
            self.get_logger().error(self.last_error)
            return TransitionCallbackReturn.FAILURE
        except nidaqmx.errors.Error as exc:
            self.last_error = f"DAQ channel {values['device_channel']}: {exc}"
            self.get_logger().error(self.last_error)
            return TransitionCallbackReturn.FAILURE
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: State) -> TransitionCallbackReturn:
        self._stop.clear()
        self._thread = threading.Thread(target=self._acquire, name="flow_sensor", daemon=True)
        self._thread.start()
        return super().on_activate(state)

    def on_deactivate(self, state: State) -> TransitionCallbackReturn:
        self._halt()
        return super().on_deactivate(state)

    def on_cleanup(self, state: State) -> TransitionCallbackReturn:
        self._release()
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: State) -> TransitionCallbackReturn:
        self._halt()
        self._release()
        return TransitionCallbackReturn.SUCCESS

    def _halt(self) -> None:
        self._stop.set()
        if self.source is not None:
            self.source.stop()
        if self._thread is not None:
            self._thread.join(timeout=12.0)
            self._thread = None

    def _release(self) -> None:
        if self.source is not None:
            self.source.close()
            self.source = None

    # -- acquisition ----------------------------------------------------------------------------

    def _wait_for_readers(self) -> None:
        """Until min_flow_subscribers readers matched flow (and period_start): a sample published
        before a reader matched never reaches it, and the DAQ's clock starts with the task."""
        need = int(self.params["min_flow_subscribers"])
        events = bool(self.params["sync_channel"])
        deadline = time.monotonic() + float(self.params["start_timeout_s"])
        while not self._stop.is_set() and (
            self.flow_pub.get_subscription_count() < need
            or (events and self.period_pub.get_subscription_count() < need)
        ):
            if time.monotonic() > deadline:
                self.last_error = (f"started with {self.flow_pub.get_subscription_count()} of {need} flow "
                                   f"readers after {self.params['start_timeout_s']} s")
                self.get_logger().warning(self.last_error)
                return
            self._stop.wait(0.02)

    def _acquire(self) -> None:
        rate = float(self.params["sample_rate_hz"])
        next_status = 0.0
        try:
            self._wait_for_readers()
            if self._stop.is_set():
                return
            self.source.start()
            while not self._stop.is_set():
                block = self.source.read(self._stop)
                if block is None:
                    continue
                volts, sync, *more = block  # more: pressure volts per channel (DAQ, sim rows 3..)
                self.samples = getattr(self.source, "first_sample", self.samples)  # after an overrun
                times = (self.samples + np.arange(volts.size)) / rate  # the DAQ sample clock
                self.rig_clock.anchor(float(times[-1]) + 1.0 / rate)  # ROS time of the block's end
                flow_lpm = volts_to_lpm(volts, self.params["scale_lpm_per_volt"], self.params["offset_lpm"])
                if sync is not None:
                    edges, self._sync_high = rising_edges(
                        sync, self.params["sync_threshold_volts"], self._sync_high
                    )
                    for edge in edges:
                        self.period_pub.publish(
                            ri.pack_period_start(self.periods, float(times[edge]), self.rig_clock,
                                                 self.get_name())
                        )
                        self.periods += 1
                self.flow_pub.publish(ri.pack_samples(times, flow_lpm / ri.LPM_PER_M3S, self.rig_clock,
                                                      ri.FLOW_TYPE, self.get_name(), 1.0 / rate))
                if more and self.pressure is not None:
                    self.pressure.publish(times, more[0])
                self.samples += volts.size
                if time.monotonic() >= next_status:  # timers do not fire while this thread is busy
                    next_status = time.monotonic() + 1.0
                    self._publish_status()
        except Exception as exc:
            if not self._stop.is_set():
                self.last_error = f"acquisition stopped: {exc}"
                self.get_logger().error(self.last_error)

    def _publish_status(self) -> None:
        self.status_pub.publish(
            ri.status_message(
                node="flow_sensor",
                state="active" if self._thread else "inactive",
                source=self.params["source"],
                samples=self.samples,
                periods=self.periods,
                sensor={**sensor_of(self.params.values).to_parameters(""),
                        "simulated": bool(self.params["sensor.simulate"]) and self.params["source"] == "sim"},
                last_error=self.last_error,
            )
        )
        self.diagnostics.tick()

    def _health(self) -> Health:
        """/diagnostics: the DAQ's delivered rate against its clock; an overrun ends the read (ERROR).

        Reads come in whole blocks, so over W wall seconds a DAQ at rate r delivers r W samples
        to within a block at each end of the window; fewer means the acquisition falls behind.
        """
        now, samples = time.monotonic(), self.samples
        (then, before), self._rate_window = self._rate_window, (now, samples)
        rate, block = float(self.params["sample_rate_hz"]), int(self.params["block_size"])
        measured = (samples - before) / (now - then) if now > then else 0.0
        behind = (
            self.params["source"] == "daq" and self._thread is not None and now - then >= 0.5
            and samples - before < rate * (now - then) - 2 * block
        )
        return Health(
            values={
                "source": self.params["source"], "samples": samples, "periods": self.periods,
                "sample_rate_hz": rate, "delivered_rate_hz": measured,
                "state": "active" if self._thread else "inactive",
            },
            error=self.last_error,
            warning=f"DAQ delivers {measured:.0f} of {rate:.0f} samples/s" if behind else "",
        )

    def close(self) -> None:
        self._halt()
        self._release()


def _factory() -> FlowSensor:
    from .common import StartupError

    node = FlowSensor()
    if node.failed_to_start:
        message = node.last_error
        node.destroy_node()
        raise StartupError(f"flow_sensor: {message}")
    return node


def main(args: list[str] | None = None) -> int:
    return run_node(_factory, args)


if __name__ == "__main__":
    raise SystemExit(main())

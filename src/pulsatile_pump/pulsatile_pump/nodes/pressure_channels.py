"""Pressure channels on `pressure/<channel>` (sensor_msgs/FluidPressure, Pa), for flow_sensor
(DAQ pressure transducers) and sim_pump (the downstream windkessel).

FluidPressure holds one value, so each channel goes out decimated to `rate_hz` (boxcar means
on the rig's sample grid, core/decimation.py), stamped at each window's centre on the rig
clock mapped to ROS time (ros_interface.RigClock), like the flow it lines up with.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .. import ros_interface as ri
from ..core.decimation import BoxcarDecimator
from .common import ParamSpec

DEFAULT_RATE_HZ = 100.0
"""Pressure messages per second and channel (a mock loop's pressure lies below tens of Hz)."""
SIM_CHANNEL = "downstream"
"""sim_pump's channel: the windkessel's inlet pressure (core/windkessel.py)."""


PRESSURE_SPECS = [
    ParamSpec("pressure.channels", [""], "DAQ analog inputs of pressure transducers (empty = none); "
              "source sim: rows 3.. of sim/analog, in this order", read_only=True, element_type=str),
    ParamSpec("pressure.names", [""], "channel names, one per input: topic pressure/<name>",
              read_only=True, element_type=str),
    ParamSpec("pressure.pa_per_volt", [0.0], "transducer calibration, Pa per V, one per input",
              -1e9, 1e9, read_only=True),
    ParamSpec("pressure.offset_pa", [0.0], "transducer calibration, Pa at 0 V, one per input",
              -1e9, 1e9, read_only=True),
    ParamSpec("pressure.rate_hz", DEFAULT_RATE_HZ, "pressure messages per second and channel "
              "(boxcar means on the sample grid), Hz", 1.0, 10000.0, read_only=True),
]
"""flow_sensor's pressure inputs: p [Pa] = pa_per_volt * V + offset_pa per channel."""


def pressure_daq_channels(params: dict[str, Any]) -> list[str]:
    """The configured pressure inputs (empty entries dropped)."""
    return [c for c in params["pressure.channels"] if c]


def check_pressure_specs(params: dict[str, Any]) -> None:
    """One name and calibration per input, a non-zero gain, a rate the sample clock can give."""
    channels = pressure_daq_channels(params)
    if not channels:
        return
    for key in ("pressure.names", "pressure.pa_per_volt", "pressure.offset_pa"):
        if len(params[key]) != len(channels):
            raise ValueError(f"{key} has {len(params[key])} entries for {len(channels)} pressure.channels: "
                             f"allowed one per channel")
    if not all(params["pressure.names"]) or len(set(params["pressure.names"])) != len(channels):
        names = list(params["pressure.names"])
        raise ValueError(f"pressure.names = {names}: allowed distinct, non-empty names")
    if any(g == 0.0 for g in params["pressure.pa_per_volt"]):
        raise ValueError("pressure.pa_per_volt = 0 is invalid: allowed a non-zero calibration")
    if params["pressure.rate_hz"] > params["sample_rate_hz"]:
        raise ValueError(f"pressure.rate_hz = {params['pressure.rate_hz']} exceeds sample_rate_hz = "
                         f"{params['sample_rate_hz']}: allowed up to the sample rate")


def pressure_topic(channel: str) -> str:
    """Relative topic of a pressure channel."""
    return f"{ri.PRESSURE_PREFIX}/{channel}"


class PressureChannel:
    """One channel's publisher and decimator."""

    def __init__(self, node, channel: str, clock: ri.RigClock, rate_hz: float = DEFAULT_RATE_HZ,
                 lifecycle: bool = False):
        create = node.create_lifecycle_publisher if lifecycle else node.create_publisher
        self.publisher = create(ri.PRESSURE_TYPE, pressure_topic(channel), ri.STREAM_QOS)
        self.clock = clock
        self.frame_id = f"{node.get_name()}/{channel}"
        self.decimator = BoxcarDecimator(rate_hz, "pressure.rate_hz")
        self.published = 0

    def publish(self, time_s: np.ndarray, pressure_pa: np.ndarray) -> None:
        """A block of samples (rig clock s, Pa): the windows it completes go out."""
        for centre_s, mean_pa in self.decimator.push(time_s, pressure_pa):
            self.publisher.publish(ri.pack_pressure(centre_s, mean_pa, self.clock, self.frame_id))
            self.published += 1


class SimPressure(PressureChannel):
    """sim_pump's downstream windkessel pressure on `pressure/downstream`."""

    def __init__(self, node, clock: ri.RigClock):
        super().__init__(node, SIM_CHANNEL, clock)


class PressureInputs:
    """flow_sensor's pressure transducers: volts per channel -> Pa -> pressure/<name>."""

    def __init__(self, node, clock: ri.RigClock, params: dict[str, Any]):
        self.gain = np.asarray(params["pressure.pa_per_volt"], dtype=float)
        self.offset = np.asarray(params["pressure.offset_pa"], dtype=float)
        self.channels = [PressureChannel(node, name, clock, float(params["pressure.rate_hz"]), lifecycle=True)
                         for name in params["pressure.names"]]

    def publish(self, time_s: np.ndarray, volts: np.ndarray) -> None:
        """A block: volts[k] is channel k's samples at time_s (rows beyond the configured ignored)."""
        for k, channel in enumerate(self.channels[: len(volts)]):
            channel.publish(time_s, self.gain[k] * np.asarray(volts[k], dtype=float) + self.offset[k])

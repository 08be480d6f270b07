"""Pressure channels on `pressure/<channel>` (sensor_msgs/FluidPressure, Pa), for flow_sensor
(DAQ pressure transducers) and sim_pump (the downstream windkessel).

FluidPressure holds one value, so each channel goes out decimated to `rate_hz` (boxcar means
on the rig's sample grid, core/decimation.py), stamped at each window's centre on the rig
clock mapped to ROS time (ros_interface.RigClock), like the flow it lines up with.
"""

from __future__ import annotations

import numpy as np

from .. import ros_interface as ri
from ..core.decimation import BoxcarDecimator

DEFAULT_RATE_HZ = 100.0
"""Pressure messages per second and channel (a mock loop's pressure lies below tens of Hz)."""
SIM_CHANNEL = "downstream"
"""sim_pump's channel: the windkessel's inlet pressure (core/windkessel.py)."""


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

"""The twin's settings (config/twin.yaml): which firmware build, which simulated plant, the DAQ.

A ROS 2 parameters file like the others, read without rclpy:
  twin.firmware    1q or 4q: the ELF (firmware/build/fw-1q or fw-4q) run in simavr
  twin.rig_file    the true plant and the rig's unmodelled effects (core.rig, sim_rig.yaml)
  twin.speed       simavr's cap as a multiple of real time (1: at most real time, as a board)
  clock.*          the DAQ's clock against the firmware's (daq_clock.DaqClock)
  daq.*            calibration, sync level, noise, buffer of the DAQ (daq.DaqWiring)
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..core.errors import PumpConfigError, require_range
from ..core.paths import config_dir, config_file
from ..core.rig import SimulatedRig
from ..core.yaml_io import dataclass_from_parameters, read_ros_parameters
from .daq import DaqWiring
from .daq_clock import DaqClock


@dataclass(frozen=True)
class TwinConfig:
    """Everything the twin process needs (see module docstring)."""

    firmware: str = "1q"
    rig_file: str = "sim_rig.yaml"
    speed: float = 1.0
    clock: DaqClock = field(default_factory=DaqClock)
    daq: DaqWiring = field(default_factory=DaqWiring)

    def __post_init__(self) -> None:
        if self.firmware not in ("1q", "4q"):
            raise PumpConfigError("twin.firmware", self.firmware, "1q or 4q")
        require_range("twin.speed", self.speed, 0.0, 100.0)

    @property
    def rig_path(self) -> Path:
        path = Path(self.rig_file)
        return path if path.is_absolute() else config_dir() / path

    def rig(self) -> SimulatedRig:
        """The true plant and rig effects (their noise is the DAQ's here: daq.noise_rms_lpm)."""
        return SimulatedRig.load(self.rig_path)

    @classmethod
    def from_parameters(cls, params: dict[str, Any], source: str | None = None) -> TwinConfig:
        known = {"twin.firmware", "twin.rig_file", "twin.speed"}
        for key in params:
            if key.startswith("twin.") and key not in known:
                raise PumpConfigError(key, params[key], f"one of {sorted(known)}", source)
        return cls(
            firmware=str(params.get("twin.firmware", "1q")),
            rig_file=str(params.get("twin.rig_file", "sim_rig.yaml")),
            speed=float(params.get("twin.speed", 1.0)),
            clock=dataclass_from_parameters(DaqClock, params, "clock.", source),
            daq=dataclass_from_parameters(DaqWiring, params, "daq.", source),
        )

    @classmethod
    def load(cls, path: str | Path | None = None) -> TwinConfig:
        path = Path(path) if path else config_file("twin.yaml")
        return cls.from_parameters(read_ros_parameters(path), str(path))

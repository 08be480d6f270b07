"""The simulated rig: a true plant plus what a real rig has and the controller's model lacks.

Signal path per 1 kHz sample (duty held over the sample, ZOH):
  duty -> firmware quantisation and limits -> motor dead band -> slow gain drift (the fluid
  warming up) -> P(s) -> pump flow map (log, mirrored for reverse rotation) -> Transonic
  output filter (Butterworth, 160 Hz) -> sensor delay (core.sensor) -> sensor noise (white,
  l/min rms) -> measured flow.
Everything is vectorised over blocks with persistent filter states, so a period of 1000
samples costs tens of microseconds; seeded, so a run is reproducible sample by sample
whatever block sizes it is played in.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
from scipy import signal

from .errors import PumpConfigError, require_range
from .model import PumpModel
from .sensor import MAX_SENSOR_DELAY_S, SensorDynamics, SensorLine
from .units import LPM_PER_M3S
from .windkessel import Windkessel, WindkesselLine
from .yaml_io import dataclass_from_parameters, read_ros_parameters, write_ros_parameters


@dataclass(frozen=True)
class RigConfig:
    """Unmodelled effects of the simulated rig (units in the names)."""

    sample_rate_hz: float = 1000.0
    sensor_cutoff_hz: float = 160.0
    sensor_filter_order: int = 2
    sensor_delay_s: float = 0.0
    noise_rms_lpm: float = 0.01
    dead_band_duty: float = 0.01
    gain_drift_fraction: float = 0.0
    gain_drift_time_constant_s: float = 600.0
    seed: int = 0
    windkessel_resistance_pa_s_per_m3: float = 0.0
    """Downstream load (core/windkessel.py): peripheral resistance; 0 = no pressure output."""
    windkessel_compliance_m3_per_pa: float = 0.0
    windkessel_characteristic_impedance_pa_s_per_m3: float = 0.0
    """0 = the two-element windkessel."""
    windkessel_outflow_pressure_pa: float = 0.0

    def __post_init__(self) -> None:
        require_range("rig.sample_rate_hz", self.sample_rate_hz, 10.0, 100000.0)
        nyquist = self.sample_rate_hz / 2
        require_range("rig.sensor_cutoff_hz", self.sensor_cutoff_hz, 0.0, nyquist, high_open=True)
        order = self.sensor_filter_order
        if int(order) != order or not 0 <= order <= 8:
            raise PumpConfigError("rig.sensor_filter_order", order, "an integer 0..8 (0 = off)")
        require_range("rig.sensor_delay_s", self.sensor_delay_s, 0.0, MAX_SENSOR_DELAY_S)
        require_range("rig.noise_rms_lpm", self.noise_rms_lpm, 0.0, 1.0)
        require_range("rig.dead_band_duty", self.dead_band_duty, 0.0, 0.5, high_open=True)
        require_range("rig.gain_drift_fraction", self.gain_drift_fraction, -0.5, 0.5)
        require_range(
            "rig.gain_drift_time_constant_s", self.gain_drift_time_constant_s, 0.0, low_open=True
        )
        if int(self.seed) != self.seed or self.seed < 0:
            raise PumpConfigError("rig.seed", self.seed, "an integer >= 0")
        try:
            self.windkessel  # noqa: B018 - built to check its fields
        except PumpConfigError as exc:
            raise PumpConfigError(f"rig.windkessel_{exc.field}", exc.value, exc.allowed) from None

    @property
    def windkessel(self) -> Windkessel | None:
        """The downstream windkessel, or None when every windkessel_* field is 0 (the default)."""
        names = ("resistance_pa_s_per_m3", "compliance_m3_per_pa",
                 "characteristic_impedance_pa_s_per_m3", "outflow_pressure_pa")
        values = {name: getattr(self, f"windkessel_{name}") for name in names}
        return None if not any(values.values()) else Windkessel(**values)

    @property
    def sensor(self) -> SensorDynamics:
        """The flowmeter's output filter and delay as a SensorDynamics (what a lab knows of it)."""
        return SensorDynamics(self.sensor_cutoff_hz, int(self.sensor_filter_order), self.sensor_delay_s)

    def without_unmodelled_effects(self) -> RigConfig:
        """Same rig with sensor filter and delay, dead band and drift off (noise kept)."""
        return replace(
            self, sensor_filter_order=0, sensor_delay_s=0.0, dead_band_duty=0.0, gain_drift_fraction=0.0
        )

    def to_parameters(self, prefix: str = "rig.") -> dict[str, Any]:
        """Dotted ROS parameter names and values."""
        return {f"{prefix}{f.name}": getattr(self, f.name) for f in fields(self)}

    @classmethod
    def from_parameters(
        cls, params: dict[str, Any], prefix: str = "rig.", source: str | None = None
    ) -> RigConfig:
        """Build from dotted parameters (missing ones take the defaults)."""
        return dataclass_from_parameters(cls, params, prefix, source)


@dataclass(frozen=True)
class RigBlock:
    """One block of samples from the rig."""

    t_s: np.ndarray
    flow_lpm: np.ndarray  # what the flow sensor reports
    true_flow_lpm: np.ndarray  # the flow before the sensor (for benchmarks)
    duty_applied: np.ndarray  # duty after the firmware's limits and quantisation
    pressure_pa: np.ndarray | None = None  # the windkessel's inlet pressure, when the rig has one


class SimulatedRig:
    """Stateful simulated pump + flow loop + flow sensor, sampled at rig.sample_rate_hz."""

    def __init__(self, plant: PumpModel, config: RigConfig | None = None):
        self.plant = plant
        self.config = config or RigConfig()
        self.dt_s = 1.0 / self.config.sample_rate_hz
        b, a, _ = signal.cont2discrete((plant.numerator, plant.denominator), self.dt_s, method="zoh")
        self._plant_b = np.atleast_1d(np.squeeze(b))
        self._plant_a = np.atleast_1d(np.squeeze(a))
        self._sensor = SensorLine(self.config.sensor, self.config.sample_rate_hz)
        load = self.config.windkessel
        self._load = WindkesselLine(load, self.config.sample_rate_hz) if load is not None else None
        self.reset()

    def reset(self, seed: int | None = None) -> None:
        """Back to rest (pump stopped, filters settled at zero flow), time 0."""
        self._rng = np.random.default_rng(self.config.seed if seed is None else seed)
        self._plant_state = np.zeros(max(self._plant_a.size, self._plant_b.size) - 1)
        q_rest = float(self.plant.nonlinearity.physical_flow(np.zeros(1))[0])
        self._sensor.reset(q_rest)
        if self._load is not None:
            self._load.reset(q_rest / LPM_PER_M3S)
        self._samples = 0

    @property
    def time_s(self) -> float:
        """Time of the next sample (s)."""
        return self._samples * self.dt_s

    @property
    def sample_index(self) -> int:
        """Index of the next sample."""
        return self._samples

    def gain(self, t_s: np.ndarray) -> np.ndarray:
        """Pump gain over time: 1 + drift (1 - exp(-t/tau))."""
        cfg = self.config
        if cfg.gain_drift_fraction == 0.0:
            return np.ones_like(t_s)
        return 1.0 + cfg.gain_drift_fraction * (1.0 - np.exp(-t_s / cfg.gain_drift_time_constant_s))

    def _effective_counts(self, duty: np.ndarray, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(duty as applied by the firmware, motor input in counts after dead band and drift)."""
        applied = self.plant.actuator.quantise(duty)
        band = self.config.dead_band_duty
        if band > 0.0:
            magnitude = np.maximum(np.abs(applied) - band, 0.0) / (1.0 - band)
            effective = np.sign(applied) * magnitude
        else:
            effective = applied
        return applied, self.plant.counts_from_duty(effective) * self.gain(t_s)

    def run(self, duty: np.ndarray | float, samples: int | None = None) -> RigBlock:
        """Play duty (one value per sample, or a constant for `samples` samples)."""
        duty = np.asarray(duty, dtype=float)
        if duty.ndim == 0:
            if samples is None:
                raise PumpConfigError("samples", None, "a count when duty is a constant")
            duty = np.full(int(samples), float(duty))
        if duty.ndim != 1:
            raise PumpConfigError("duty", duty.shape, "a 1-D array of duty fractions")
        if not np.all(np.isfinite(duty)):
            raise PumpConfigError("duty", "NaN or inf", "finite duty fractions")
        t = (self._samples + np.arange(duty.size)) * self.dt_s
        applied, counts = self._effective_counts(duty, t)
        x, self._plant_state = signal.lfilter(self._plant_b, self._plant_a, counts, zi=self._plant_state)
        true_flow = self.plant.nonlinearity.physical_flow(x)
        measured = self._sensor.run(true_flow)
        if self.config.noise_rms_lpm > 0.0:
            measured = measured + self.config.noise_rms_lpm * self._rng.standard_normal(duty.size)
        self._samples += duty.size
        pressure = self._load.run(true_flow / LPM_PER_M3S) if self._load is not None else None
        return RigBlock(t, measured, true_flow, applied, pressure)

    # -- files ----------------------------------------------------------------------------

    def save(self, path: str | Path, header: str = "") -> Path:
        """Write plant and rig config as one ROS 2 parameters file (sim_pump takes it)."""
        params = {**self.plant.to_parameters("plant."), **self.config.to_parameters("rig.")}
        note = (header + "\n" if header else "") + (
            "Simulated rig: `plant` is the TRUE plant (not the controller's model), `rig` the\n"
            "effects a real rig has and the model lacks. Units in the names; see model.py."
        )
        return write_ros_parameters(path, params, note)

    @classmethod
    def from_parameters(cls, params: dict[str, Any], source: str | None = None) -> SimulatedRig:
        """Build from dotted `plant.*` and `rig.*` parameters."""
        return cls(
            PumpModel.from_parameters(params, "plant.", source),
            RigConfig.from_parameters(params, "rig.", source),
        )

    @classmethod
    def load(cls, path: str | Path, node_name: str | None = None) -> SimulatedRig:
        """Read a rig file (default config/sim_rig.yaml)."""
        return cls.from_parameters(read_ros_parameters(path, node_name), source=str(path))

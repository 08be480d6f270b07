"""Rigs the controllers are tried on: the default, gain drift, and plants away from the model.

The controller's model is identified once on the default rig; these rigs then differ from it
the way a real loop does when the fluid warms up or the tubing is changed.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..errors import PumpConfigError, require_range
from ..model import PumpModel
from ..rig import RigConfig, SimulatedRig


def mismatched_plant(plant: PumpModel, slow_pole_factor: float = 1.0, gain_factor: float = 1.0) -> PumpModel:
    """The plant with its slowest real pole scaled (DC gain kept) and its gain scaled.

    slow_pole_factor 0.9 makes the slow pole 10 % slower (tau 10 % longer), so the flow
    responds less at the heart rate and needs more duty near the peak.
    """
    require_range("slow_pole_factor", slow_pole_factor, 0.2, 5.0)
    require_range("gain_factor", gain_factor, 0.2, 5.0)
    poles = plant.poles
    real = [i for i, p in enumerate(poles) if abs(p.imag) < 1e-9]
    if not real:
        raise PumpConfigError("plant.denominator", list(plant.denominator), "a real (slow) pole")
    slow = min(real, key=lambda i: abs(poles[i]))
    poles = poles.copy()
    poles[slow] = poles[slow] * slow_pole_factor
    denominator = np.real(np.poly(poles)) * plant.denominator[0]
    dc_scale = gain_factor * plant.dc_gain * denominator[-1] / np.polyval(plant.numerator, 0.0)
    numerator = tuple(float(v) * dc_scale for v in plant.numerator)
    label = f"{plant.name}_pole{slow_pole_factor:g}_gain{gain_factor:g}"
    return replace(plant, numerator=numerator, denominator=tuple(float(v) for v in denominator), name=label)


def moved_resonance(plant: PumpModel, frequency_factor: float = 1.0,
                    damping_factor: float = 1.0) -> PumpModel:
    """The plant with its resonance (every complex pole pair) moved: natural frequency times
    frequency_factor, damping ratio times damping_factor (capped below 1); DC gain, zeros and
    real poles kept. The ways a model misplaces a rig's resonance (issue 12: +-30 %, x0.3-3)."""
    require_range("frequency_factor", frequency_factor, 0.2, 5.0)
    require_range("damping_factor", damping_factor, 0.05, 20.0)
    poles = plant.poles.copy()
    pairs = np.abs(poles.imag) > 1e-9
    if not np.any(pairs):
        raise PumpConfigError("plant.denominator", list(plant.denominator),
                              "a complex pole pair (a resonance)")
    natural = np.abs(poles[pairs]) * frequency_factor
    damping = np.clip(-poles[pairs].real / np.abs(poles[pairs]) * damping_factor, 1e-4, 0.999)
    poles[pairs] = natural * (-damping + 1j * np.sign(poles[pairs].imag) * np.sqrt(1.0 - damping**2))
    denominator = np.real(np.poly(poles)) * plant.denominator[0]
    numerator = np.asarray(plant.numerator) * denominator[-1] / plant.denominator[-1]
    label = f"{plant.name}_resonance{frequency_factor:g}_damping{damping_factor:g}"
    return replace(plant, numerator=tuple(float(v) for v in numerator),
                   denominator=tuple(float(v) for v in denominator), name=label)


@dataclass(frozen=True)
class RigScenario:
    """A named simulated rig."""

    name: str
    description: str
    plant: PumpModel
    config: RigConfig

    def rig(self, quadrants: int = 1, noise_rms_lpm: float | None = None) -> SimulatedRig:
        """A fresh rig (at rest, seeded), driven one or four quadrants."""
        plant = self.plant
        if quadrants == 4:
            plant = plant.with_actuator(quadrants=4, duty_min=-plant.actuator.duty_max)
        config = self.config if noise_rms_lpm is None else replace(self.config, noise_rms_lpm=noise_rms_lpm)
        return SimulatedRig(plant, config)


def standard_scenarios(
    plant: PumpModel, config: RigConfig, drift_fraction: float = 0.1, drift_time_constant_s: float = 120.0
) -> list[RigScenario]:
    """Default rig, slow gain drift on, slow pole and gain 10 % away either way."""
    drift = replace(
        config, gain_drift_fraction=drift_fraction, gain_drift_time_constant_s=drift_time_constant_s
    )
    return [
        RigScenario("default", "the simulated rig the model was identified on", plant, config),
        RigScenario("drift", f"gain drifting +{100 * drift_fraction:g} % (tau {drift_time_constant_s:g} s)",
                    plant, drift),
        RigScenario("pole-10", "slow pole 10 % slower", mismatched_plant(plant, 0.9), config),
        RigScenario("pole+10", "slow pole 10 % faster", mismatched_plant(plant, 1.1), config),
        RigScenario("gain-10", "gain 10 % lower", mismatched_plant(plant, gain_factor=0.9), config),
        RigScenario("gain+10", "gain 10 % higher", mismatched_plant(plant, gain_factor=1.1), config),
    ]


def perturbed_model(model: PumpModel) -> PumpModel:
    """A deliberately wrong copy of a model (poles and gain a few % off): a stand-in for an
    identified model where identification cannot run."""
    poles = model.poles * np.array([1.03 if abs(p.imag) < 1e-9 else 1.01 for p in model.poles])
    denominator = np.real(np.poly(poles))
    numerator = tuple(0.97 * float(v) * denominator[-1] / model.denominator[-1] for v in model.numerator)
    denominator_tuple = tuple(float(v) for v in denominator)
    return replace(model, numerator=numerator, denominator=denominator_tuple, name="perturbed")


def changed_rig(rig: SimulatedRig, plant: PumpModel, config: RigConfig | None = None) -> SimulatedRig:
    """The same rig, running, after a load step: a new plant (same order) from the next sample.

    The plant's filter state, the sensor's line, the downstream load's state, the clock and the
    noise stream carry over, so the change happens mid-run as a clamp or a swapped test section
    would make it (the state is the discrete filter's, reused with the new coefficients: the
    step's own transient). What a running rig cannot change (its sample rate, the sensor's
    dynamics, the downstream load, the seed) is refused, naming the field.
    """
    config = config or rig.config
    for name in RIG_FIXED_WHILE_RUNNING:
        if getattr(config, name) != getattr(rig.config, name):
            raise PumpConfigError(f"rig.{name}", getattr(config, name),
                                  f"the running rig's {getattr(rig.config, name)!r} (fixed while it runs)")
    changed = SimulatedRig(plant, config)
    if changed._plant_state.shape != rig._plant_state.shape:
        raise PumpConfigError("plant.denominator", list(plant.denominator),
                              f"the running plant's order ({rig._plant_state.size})")
    changed._plant_state = rig._plant_state.copy()
    changed._sensor = rig._sensor
    changed._load = rig._load
    changed._samples = rig._samples
    changed._rng = rig._rng
    return changed


RIG_FIXED_WHILE_RUNNING = (
    "sample_rate_hz", "sensor_cutoff_hz", "sensor_filter_order", "sensor_delay_s", "seed",
    "windkessel_resistance_pa_s_per_m3", "windkessel_compliance_m3_per_pa",
    "windkessel_characteristic_impedance_pa_s_per_m3", "windkessel_outflow_pressure_pa",
)
"""RigConfig fields a load step cannot change (the rest, noise, dead band, drift, can)."""

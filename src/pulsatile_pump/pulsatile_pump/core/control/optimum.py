"""The constrained optimum: the least error any input within the actuator's limits can give.

Computed on the TRUE plant of a simulated rig (the benchmark's yardstick, never available to a
controller): the periodic steady state over one period, the rig's sensor filter included
(the metric sees measured flow), the rig's gain drift at a given time folded into the gain,
noise and PWM quantisation left out. The input is free on a fine piecewise-linear grid
(default 4 ms, far finer than anything the 10 Hz metric can see) and bounded by the
actuator's duty range; the squared relative error of the zero-phase-filtered flow (the
paper's metric) is minimised by Gauss-Newton with a bounded least-squares step. Its mean and
max error are the floor no controller can beat in least squares; the dead band is no limit
(the effective drive still spans the full range).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..metrics import PeriodError, period_error
from ..rig import SimulatedRig
from ..waveform import FourierWaveform
from .inversion import periodic_inversion_duty
from .lifted import LiftedWiener
from .periodic import apply_periodic, fit_to_basis, hat_basis


@dataclass(frozen=True)
class ConstrainedOptimum:
    """Best periodic input within the limits and what it gives (duty fractions, l/min)."""

    duty: np.ndarray
    measured_flow_lpm: np.ndarray
    error: PeriodError
    quadrants: int
    gain: float

    def played_error(self, rig: SimulatedRig, reference_lpm: np.ndarray, periods: int = 12) -> PeriodError:
        """Its error when the rig plays it (8-bit PWM, dead band, from rest to steady state).

        Call with a fresh rig, its noise off: this is the floor with the firmware's
        quantisation, which the optimum itself leaves out.
        """
        if rig.config.gain_drift_fraction != 0.0:
            plant = replace(rig.plant, numerator=tuple(self.gain * v for v in rig.plant.numerator))
            rig = SimulatedRig(plant, replace(rig.config, gain_drift_fraction=0.0))
        band = rig.config.dead_band_duty
        # the duty that gives the optimum's effective drive through the dead band (off below
        # half a PWM step, where the firmware would round it to zero anyway)
        half_step = 0.5 / rig.plant.actuator.levels
        magnitude = np.where(np.abs(self.duty) < half_step, 0.0, band + (1 - band) * np.abs(self.duty))
        duty = np.sign(self.duty) * magnitude
        block = None
        for _ in range(periods):
            block = rig.run(duty)
        return period_error(block.flow_lpm, reference_lpm, rig.config.sample_rate_hz)


def constrained_optimum(
    rig: SimulatedRig,
    waveform: FourierWaveform,
    time_s: float = 0.0,
    spacing_s: float = 0.004,
    row_step: int = 2,
    iterations: int = 25,
) -> ConstrainedOptimum:
    """Least-squares-optimal periodic duty on the rig's true plant (see module doc)."""
    rate = rig.config.sample_rate_hz
    gain = float(rig.gain(np.array([time_s]))[0])
    plant = rig.plant
    plant = replace(plant, numerator=tuple(gain * v for v in plant.numerator))
    cfg = rig.config
    sensor = cfg.sensor.response(rate)
    _, reference = waveform.sample(rate)
    basis = hat_basis(reference.size, max(8, round(waveform.period_s / spacing_s)))
    lifted = LiftedWiener(plant, rate, basis, row_step=row_step, output_response=sensor)
    start = periodic_inversion_duty(plant, reference, rate)
    z0 = fit_to_basis(start, basis, plant.actuator.duty_min, plant.actuator.duty_max)
    z = lifted.optimise(reference, z0, iterations, regularisation=1e-6, method="trf")
    duty = lifted.duty(z)
    measured = apply_periodic(lifted.flow(z), rate, sensor).real
    return ConstrainedOptimum(
        duty, measured, period_error(measured, reference, rate), plant.actuator.quadrants, gain
    )


@dataclass(frozen=True)
class ModelOptimum:
    """The least error any input within the limits gives on a model, one and four quadrants (%)."""

    one_quadrant: PeriodError
    four_quadrant: PeriodError

    def line(self) -> str:
        """Human-readable summary (the limit told to the user)."""
        one, four = self.one_quadrant, self.four_quadrant
        return (f"constrained optimum on the model (least error any input within the limits gives): "
                f"one quadrant {one.mean_pct:.3f} % mean / {one.max_pct:.3f} % max, "
                f"four quadrants {four.mean_pct:.3f} % / {four.max_pct:.3f} %")

    def as_dict(self) -> dict[str, float]:
        one, four = self.one_quadrant, self.four_quadrant
        return {"optimum_1q_mean_pct": one.mean_pct, "optimum_1q_max_pct": one.max_pct,
                "optimum_4q_mean_pct": four.mean_pct, "optimum_4q_max_pct": four.max_pct}


def model_optimum(model, waveform: FourierWaveform, rate_hz: float = 1000.0, spacing_s: float = 0.01,
                  iterations: int = 10) -> ModelOptimum:
    """constrained_optimum with `model` as the plant (no sensor, dead band, noise or drift).

    What `waveform_tool check` and the supervisor's status report beside the ILC's result, so a
    user knows whether the pump or the controller is short. Coarser than the benchmark's
    yardstick (10 ms grid, 10 iterations: a second or so) — the 10 Hz metric cannot tell.
    """
    from ..rig import RigConfig
    from .modes import with_quadrants

    config = RigConfig(sample_rate_hz=rate_hz, sensor_filter_order=0, noise_rms_lpm=0.0, dead_band_duty=0.0)
    errors = []
    for quadrants in (1, 4):
        rig = SimulatedRig(with_quadrants(model, quadrants), config)
        errors.append(constrained_optimum(rig, waveform, spacing_s=spacing_s, row_step=4,
                                          iterations=iterations).error)
    return ModelOptimum(*errors)

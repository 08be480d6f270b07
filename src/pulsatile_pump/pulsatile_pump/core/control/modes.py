"""Controllers of the core by name, and the four-quadrant (H-bridge) drive option.

Every controller has the closed-loop protocol: name, reference_lpm, rate_hz, table(),
update(measured_lpm), plus offset_duty and state(). Modes:
  paper      the paper's (P F)^-1 feed-forward, clipped, plus run-to-run (holds the mean);
  inversion  periodic (harmonic-by-harmonic) inversion, clipped, plus run-to-run;
  ilc        bounded, model-based iterative learning control (the learning holds the mean).
"""

from __future__ import annotations

from typing import Any

from ..errors import PumpConfigError
from ..model import PumpModel
from ..sensor import SensorDynamics
from ..waveform import FourierWaveform
from .feedforward import PaperFilter
from .ilc import IlcSettings, IterativeLearningController
from .inversion import DEFAULT_BANDWIDTH_HZ, PeriodicInversionController
from .paper_mode import PaperModeController
from .run_to_run import PAPER_GAMMA_COUNTS_PER_LPM

MODES = ("paper", "inversion", "ilc")


def with_quadrants(model: PumpModel, quadrants: int) -> PumpModel:
    """The model driven one quadrant (SSR, duty 0..1) or four (H-bridge, duty -1..1)."""
    if quadrants == 1:
        return model.with_actuator(quadrants=1, duty_min=max(model.actuator.duty_min, 0.0))
    if quadrants == 4:
        return model.with_actuator(quadrants=4, duty_min=-model.actuator.duty_max)
    raise PumpConfigError("actuator.quadrants", quadrants, "1 or 4")


def make_controller(
    mode: str,
    model: PumpModel,
    waveform: FourierWaveform,
    rate_hz: float = 1000.0,
    *,
    gamma_counts_per_lpm: float = PAPER_GAMMA_COUNTS_PER_LPM,
    lowpass: PaperFilter | None = None,
    bandwidth_hz: float = DEFAULT_BANDWIDTH_HZ,
    ilc: IlcSettings | None = None,
    sensor: SensorDynamics | None = None,
) -> Any:
    """Build the controller `mode` names (the closed-loop runner and the supervisor use this).

    sensor: the flowmeter's known filter and delay; the ILC then makes the flow before the
    sensor follow the reference (paper mode and inversion ignore it).
    """
    if mode == "paper":
        return PaperModeController(model, waveform, rate_hz, gamma_counts_per_lpm, lowpass)
    if mode == "inversion":
        return PeriodicInversionController(model, waveform, rate_hz, bandwidth_hz, gamma_counts_per_lpm)
    if mode == "ilc":
        return IterativeLearningController(model, waveform, rate_hz, ilc, sensor)
    raise PumpConfigError("controller", mode, "one of " + ", ".join(MODES))

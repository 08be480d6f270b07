"""The lining-up's error fitted with the model (dynamic_fit.OutputErrorProblem, free_timing): a
flow read tau_j = eps + delta j samples late (the start's fraction, the clock rate a few ppm
off, what cross-correlation leaves) is fitted as x(j) + tau_j x'(j), so the structure and the
parameters are those of the exact alignment and eps, delta come out as what was put in."""

from __future__ import annotations

import numpy as np
import pytest
from pulsatile_pump.core.identification import IdentificationConfig, fit_from_data, programme_table
from pulsatile_pump.core.identification.alignment import Alignment, on_programme_grid, predicted_flow
from pulsatile_pump.core.identification.programme import trim_idle
from pulsatile_pump.core.model import PumpModel
from pulsatile_pump.core.paths import config_file
from pulsatile_pump.testing.short_programme import write_short_programme

RATE_HZ, LEAD_IN, NOISE_LPM = 1000.0, 1000, 0.003
LATE_SAMPLES, RATE_ERROR_PPM = 0.4, 40.0
"""What the reading puts in: the start 0.4 of a sample late, the rate 40 ppm off."""


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """(config, table, t s, flow l/min): the paper's plant on the programme's own grid, noisy."""
    config = IdentificationConfig.load(write_short_programme(tmp_path_factory.mktemp("timing") / "id.yaml"))
    table, _ = programme_table(config, RATE_HZ)
    played = np.concatenate([np.zeros(LEAD_IN), table, np.zeros(LEAD_IN)])
    flow = predicted_flow(PumpModel.load(config_file("model.yaml")), played, RATE_HZ)
    flow = flow + np.random.default_rng(3).normal(0.0, NOISE_LPM, flow.size)
    return config, table, np.arange(flow.size) / RATE_HZ, flow


def fitted(recording, late: float, rate_error_ppm: float, free_timing: bool):
    config, table, t, flow = recording
    lined = Alignment(np.zeros(0), LEAD_IN + late, 1.0 + 1e-6 * rate_error_ppm, 1.0)
    grid = on_programme_grid(lined, table, RATE_HZ, t, flow)
    return fit_from_data(*trim_idle(*grid), config, free_timing=free_timing), grid[0][0]


def test_the_timing_fitted_with_the_model_is_what_the_reading_put_in(recording):
    """Against the exact reading's fit with the timing free too (the same noise: over the 10 s of
    step data the rate alone is known to about 15 ppm, and the noise's share cancels)."""
    exact, _ = fitted(recording, 0.0, 0.0, True)
    late, programme_t0 = fitted(recording, LATE_SAMPLES, RATE_ERROR_PPM, True)
    assert late.report["structure"] == exact.report["structure"] == "3 poles, 0 zeros"
    middle = RATE_HZ * (0.5 * (late.steps.t_s[0] + late.steps.t_s[-1]) - programme_t0)  # programme sample
    found = {k: late.report["timing"][k] - exact.report["timing"][k] for k in exact.report["timing"]}
    assert abs(found["rate_error_ppm"] - RATE_ERROR_PPM) < 15.0, found
    assert abs(found["late_samples_mid"] - (LATE_SAMPLES + 1e-6 * RATE_ERROR_PPM * middle)) < 0.1, found
    for name in ("slow_pole_rad_s", "resonance_hz", "damping"):
        reference = exact.dynamics.parameters[name]
        error = abs(late.dynamics.parameters[name] - reference)
        assert error < 0.3 * late.dynamics.std_errors[name], (name, error, late.dynamics.std_errors[name])


def test_without_the_timing_free_the_same_reading_moves_the_fit(recording):
    """The contrast: the same misread flow fitted as if lined up exactly is further from the
    exact alignment's fit (a zero, or the slow pole and resonance moved)."""
    exact, _ = fitted(recording, 0.0, 0.0, False)
    fixed, _ = fitted(recording, LATE_SAMPLES, RATE_ERROR_PPM, False)
    free, _ = fitted(recording, LATE_SAMPLES, RATE_ERROR_PPM, True)
    def distance(fit):
        return sum(abs(fit.dynamics.parameters[k] / exact.dynamics.parameters[k] - 1.0)
                   for k in ("slow_pole_rad_s", "resonance_hz"))
    assert fixed.report["structure"] != exact.report["structure"] or distance(fixed) > 2.0 * distance(free)

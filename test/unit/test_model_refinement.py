"""The model refinement (core/control/model_refinement.py) and the warm start (model_keeper.py)."""

from __future__ import annotations

import numpy as np
import pytest
from pulsatile_pump.core.closed_loop import run_closed_loop
from pulsatile_pump.core.control.model_keeper import ModelKeepingController, run_rate_changes, warm_start
from pulsatile_pump.core.control.model_refinement import (
    PoleParameters,
    RefinementSettings,
    mean_gain_factor,
    moved_model,
    refine_model,
)
from pulsatile_pump.core.control.modes import make_controller
from pulsatile_pump.core.errors import PumpConfigError
from pulsatile_pump.core.metrics import period_error
from pulsatile_pump.core.model import paper_model
from pulsatile_pump.core.paths import config_file
from pulsatile_pump.core.rig import SimulatedRig
from pulsatile_pump.core.waveform import FourierWaveform

HARMONICS_HZ = np.arange(11) / 1.0  # 1 s period, up to the metric's 10 Hz
WAVEFORM = FourierWaveform.from_yaml(config_file("waveforms", "fistula_paper.yaml"))


def noisy_ratios(truth: np.ndarray, variance: float, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    noise = rng.standard_normal(truth.size) + 1j * rng.standard_normal(truth.size)
    return truth + np.sqrt(variance / 2) * noise


def test_a_changed_rig_is_found_with_errors_that_cover_it():
    model = paper_model()
    rig = moved_model(model, np.log([0.9, 1.2, 1.1, 1.5]))
    truth = rig.frequency_response(HARMONICS_HZ) / model.frequency_response(HARMONICS_HZ)
    variance = np.full(HARMONICS_HZ.size, 1e-3)
    result = refine_model(model, HARMONICS_HZ, noisy_ratios(truth, 1e-3, 1), variance)
    assert result.adopted and result.statistic > result.threshold
    true_values = PoleParameters.of(rig).values()
    deviation = (np.asarray(result.after) - true_values) / np.asarray(result.standard_errors)
    assert np.all(np.abs(deviation) < 4.0), dict(zip(result.names, deviation, strict=True))
    assert "resonance_0_hz 6.326 ->" in result.changes()
    # the refined model's response uncertainty is what the parameters' covariance says, and small
    spread = result.ratio_variance(np.array([1.0, 5.0, 7.0]))
    assert np.all(spread > 0.0) and np.all(spread < 0.05)


def test_pure_noise_is_not_taken_for_a_change():
    """Under the model the test adopts at most at its significance (1e-3 here)."""
    model = paper_model()
    variance = np.full(HARMONICS_HZ.size, 1e-2)
    adopted = sum(refine_model(model, HARMONICS_HZ, noisy_ratios(np.ones(HARMONICS_HZ.size), 1e-2, seed),
                               variance).adopted for seed in range(40))
    assert adopted <= 1


def test_ratios_the_family_cannot_explain_are_not_adopted():
    model = paper_model()
    wild = np.where(np.arange(HARMONICS_HZ.size) % 2 == 0, 1.5, 0.6).astype(complex)  # no P(s) does this
    result = refine_model(model, HARMONICS_HZ, wild, np.full(HARMONICS_HZ.size, 1e-3))
    assert result.statistic > result.threshold and not result.adopted and result.misfit > 2.0


def test_the_gain_from_the_mean_flow():
    model = paper_model()
    x = 100.0 + 30.0 * np.sin(np.linspace(0, 2 * np.pi, 200, endpoint=False))
    rig_mean = float(np.mean(model.nonlinearity.physical_flow(0.9 * x)))
    assert mean_gain_factor(model, x, rig_mean) == pytest.approx(0.9, rel=1e-8)
    result = refine_model(model, HARMONICS_HZ, np.full(HARMONICS_HZ.size, 0.9 + 0j),
                          np.full(HARMONICS_HZ.size, 1e-4), gain_factor=0.9)
    assert result.after[0] == pytest.approx(0.9 * model.dc_gain) and result.standard_errors[0] == 0.0


def test_bad_input_is_refused_naming_the_field():
    with pytest.raises(PumpConfigError, match="ratio"):
        refine_model(paper_model(), HARMONICS_HZ, np.ones(3), np.ones(3))
    with pytest.raises(PumpConfigError, match="model_refinement.significance"):
        RefinementSettings(significance=0.9)


def _build(sensor):
    return lambda model, waveform: make_controller("ilc", model, waveform, 1000.0, sensor=sensor)


def test_warm_start_on_the_same_model_and_waveform_changes_nothing():
    """Carrying state, table and law over to a rebuilt ILC gives the very same periods."""
    series = []
    for retarget in (False, True):
        rig = SimulatedRig.load(config_file("sim_rig.yaml"))
        build = _build(rig.config.sensor)
        controller = ModelKeepingController(build(paper_model(), WAVEFORM), build,
                                            RefinementSettings(significance=1e-12))
        results = run_closed_loop(rig, controller, 4)
        if retarget:
            controller.inner = warm_start(controller.inner, build(paper_model(), WAVEFORM), None, 0)
        results += run_closed_loop(rig, controller, 3)
        series.append([r.error.mean_pct for r in results])
    assert series[0] == series[1]


def test_a_heart_rate_change_keeps_the_plant():
    """75 -> 90 beats/min: the warm start's first period at the new rate is far better than a
    rebuild from rest, and it reaches the level the cold start ends at no later."""
    runs = {}
    for warm in (False, True):
        rig = SimulatedRig.load(config_file("sim_rig.yaml"))
        build = _build(rig.config.sensor)
        waveforms = [WAVEFORM.scaled(period_s=0.8), WAVEFORM.scaled(period_s=60 / 90)]
        controller = ModelKeepingController(build(paper_model(), waveforms[0]), build,
                                            RefinementSettings(significance=1e-12))
        results = run_rate_changes(rig, controller, waveforms, 5, warm)
        reference = waveforms[1].sample(1000.0)[1]
        runs[warm] = [period_error(r.true_flow_lpm, reference, 1000.0).mean_pct for r in results[1]]
    assert runs[True][0] < 0.5 * runs[False][0], runs
    level = 1.15 * min(runs[False])
    first = {warm: next(k for k, e in enumerate(series) if e <= level) for warm, series in runs.items()}
    assert first[True] <= first[False], runs


def test_after_a_load_step_the_kept_model_moves_to_the_rig():
    """Learned on the default rig, then the gain drops 10 % and the resonance rises 10 %: the
    keeper adopts a model whose gain is the rig's (from the mean flow) and learns on as well
    as without it."""
    from pulsatile_pump.core.control.scenarios import changed_rig

    runs = {}
    for refining in (False, True):
        rig = SimulatedRig.load(config_file("sim_rig.yaml"))
        build = _build(rig.config.sensor)
        controller = ModelKeepingController(build(paper_model(), WAVEFORM), build, refining=refining)
        run_closed_loop(rig, controller, 8)
        stepped = moved_model(rig.plant, np.log([0.9, 1.0, 1.1, 1.0]))
        results = run_closed_loop(changed_rig(rig, stepped), controller, 12)
        runs[refining] = (controller, [r.error.mean_pct for r in results], stepped)
    keeper, refined_errors, stepped = runs[True]
    assert keeper.history, keeper.last_refinement.changes()
    assert keeper.model.dc_gain == pytest.approx(stepped.dc_gain, rel=0.05)
    assert "adopted" in keeper.history[0]["changes"] and keeper.state()["model_refinements"] >= 1
    plain = runs[False][1]
    assert np.mean(refined_errors[-4:]) <= 1.2 * np.mean(plain[-4:]) + 0.05, (refined_errors, plain)

"""Waveform tools: CSV fit and rescaling recover known answers; the library plays on the default pump."""

from __future__ import annotations

import matplotlib.image as mpimg
import numpy as np
import pytest
from pulsatile_pump.analysis.waveform_library import LIBRARY
from pulsatile_pump.analysis.waveform_tools import check_against_pump, fit_csv, fit_to_range, rescale
from pulsatile_pump.cli import waveform_tool
from pulsatile_pump.core.closed_loop import run_closed_loop
from pulsatile_pump.core.control.ilc import IterativeLearningController
from pulsatile_pump.core.errors import PumpConfigError
from pulsatile_pump.core.model import PumpModel
from pulsatile_pump.core.paths import config_file
from pulsatile_pump.core.rig import SimulatedRig
from pulsatile_pump.core.waveform import FourierWaveform

KNOWN = FourierWaveform(0.8, 0.9, np.array([-0.02 - 0.11j, 0.03 + 0.015j, -0.008 + 0.004j]), name="known")
ML_PER_S_PER_LPM = 1000.0 / 60.0


def _write_csv(path, t, q, header="time_s,flow"):
    np.savetxt(path, np.column_stack([t, q]), delimiter=",", header=header, comments="")
    return path


def test_csv_fit_recovers_the_coefficients_in_another_unit(tmp_path):
    t, q = KNOWN.sample(250.0)  # one period, uniform: the period is inferred from the span
    csv = _write_csv(tmp_path / "patient.csv", t, q * ML_PER_S_PER_LPM)
    fitted, _, q_read = fit_csv(csv, 3, flow_unit="ml/s")
    assert fitted.period_s == pytest.approx(0.8, abs=1e-12)
    assert fitted.mean_lpm == pytest.approx(0.9, abs=1e-12)
    np.testing.assert_allclose(fitted.harmonics_lpm, KNOWN.harmonics_lpm, atol=1e-12)
    np.testing.assert_allclose(q_read, q, atol=1e-12)


def test_csv_fit_of_noisy_nonuniform_periods_is_close(tmp_path):
    rng = np.random.default_rng(3)
    # four periods, jittered sampling; the first sample is the time origin of the fit
    t = np.concatenate([[0.0], np.sort(rng.uniform(0.0, 4 * 0.8, 1200))])
    q = KNOWN.evaluate(t) + rng.normal(0.0, 0.01, t.size)
    fitted, *_ = fit_csv(_write_csv(tmp_path / "noisy.csv", t, q), 3, period_s=0.8)
    np.testing.assert_allclose(fitted.harmonics_lpm, KNOWN.harmonics_lpm, atol=2e-3)
    assert fitted.mean_lpm == pytest.approx(0.9, abs=2e-3)


def test_rescaling_hits_mean_heart_rate_and_pulsatility_index():
    base_pi = KNOWN.pulsatility_index()
    by_mean = rescale(KNOWN, mean_lpm=1.2)
    assert by_mean.mean_lpm == pytest.approx(1.2)
    assert by_mean.pulsatility_index() == pytest.approx(base_pi, rel=1e-9)  # the shape is kept
    by_rate = rescale(KNOWN, heart_rate_bpm=90.0)
    assert by_rate.period_s == pytest.approx(60.0 / 90.0)
    t = np.linspace(0.0, 1.0, 50, endpoint=False)
    np.testing.assert_allclose(
        by_rate.evaluate(t * by_rate.period_s), KNOWN.evaluate(t * KNOWN.period_s), atol=1e-12
    )
    by_pi = rescale(KNOWN, pulsatility_index=0.3)
    assert by_pi.pulsatility_index() == pytest.approx(0.3, rel=1e-6)
    assert by_pi.mean_lpm == pytest.approx(KNOWN.mean_lpm)
    both = rescale(KNOWN, mean_lpm=0.7, heart_rate_bpm=70.0, pulsatility_index=0.45)
    assert (both.mean_lpm, both.period_s) == pytest.approx((0.7, 60.0 / 70.0))
    assert both.pulsatility_index() == pytest.approx(0.45, rel=1e-6)


def test_affine_range_map_hits_both_ends():
    mapped = fit_to_range(KNOWN, 0.8, 1.3)
    _, q_min, _, q_max = mapped.extrema()
    assert (q_min, q_max) == pytest.approx((0.8, 1.3), abs=1e-9)


def test_bad_scaling_input_names_the_field():
    with pytest.raises(PumpConfigError, match="heart_rate_bpm"):
        rescale(KNOWN, heart_rate_bpm=0.0)
    with pytest.raises(PumpConfigError, match="mean_lpm"):
        rescale(KNOWN, mean_lpm=-1.0)


def test_check_refuses_what_the_pump_cannot_give(tmp_path, capsys):
    model = PumpModel.load(config_file("model.yaml"))
    too_much = rescale(KNOWN, mean_lpm=1.5)
    check = check_against_pump(too_much, model)
    assert not check.feasible and "above the pump's maximum" in check.message
    path = too_much.to_yaml(tmp_path / "too_much.yaml")
    assert waveform_tool.main(["check", str(path)]) == waveform_tool.INFEASIBLE
    assert "NOT feasible" in capsys.readouterr().out
    out = tmp_path / "written.yaml"
    assert waveform_tool.main(["scale", str(path), "--mean-lpm", "1.5", "--out", str(out)]) == 1
    assert not out.exists()
    assert waveform_tool.main(["scale", str(path), "--mean-lpm", "0.9", "--out", str(out)]) == 0
    assert FourierWaveform.from_yaml(out).mean_lpm == pytest.approx(0.9)


def test_fit_command_writes_yaml_and_plot(tmp_path, capsys):
    t, q = KNOWN.sample(250.0)
    csv = _write_csv(tmp_path / "p.csv", t, q)
    out, png = tmp_path / "p.yaml", tmp_path / "p.png"
    code = waveform_tool.main(
        ["fit", str(csv), "--harmonics", "3", "--heart-rate-bpm", "60", "--out", str(out), "--plot", str(png)]
    )
    assert code == 0
    written = FourierWaveform.from_yaml(out)
    assert written.period_s == pytest.approx(1.0) and written.n_harmonics == 3
    np.testing.assert_allclose(written.harmonics_lpm, KNOWN.harmonics_lpm, atol=1e-9)
    assert mpimg.imread(png).shape[0] > 200
    assert "feasible" in capsys.readouterr().out


def test_malformed_csv_row_is_named(tmp_path, capsys):
    path = tmp_path / "bad.csv"
    path.write_text("time_s,flow\n0,1\n0.1,oops\n0.2,1\n")
    assert waveform_tool.main(["fit", str(path), "--harmonics", "1"]) == waveform_tool.BAD_INPUT
    assert "bad.csv line 3" in capsys.readouterr().err


@pytest.mark.parametrize("name", sorted(LIBRARY))
def test_library_file_is_what_its_cited_source_gives(name):
    path = config_file("waveforms", f"{name}.yaml")
    entry = LIBRARY[name]()
    assert FourierWaveform.from_yaml(path) == entry.waveform, "regenerate: waveform_tool library --write"
    text = path.read_text()
    assert "Source:" in text and "FLAGGED - SCALED TO THIS PUMP" in text
    assert entry.waveform.source and "SCALED" in entry.waveform.description


@pytest.mark.parametrize("name", ["fistula_paper", *sorted(LIBRARY)])
def test_library_waveform_plays_on_the_default_simulated_pump(name):
    waveform = FourierWaveform.from_yaml(config_file("waveforms", f"{name}.yaml"))
    rig = SimulatedRig.load(config_file("sim_rig.yaml"))
    check = check_against_pump(waveform, rig.plant)
    assert check.feasible, check.message
    assert check.flow_min_lpm >= 0.3 and check.flow_max_lpm <= 1.5
    model = PumpModel.load(config_file("model.yaml"))
    results = run_closed_loop(rig, IterativeLearningController(model, waveform, 1000.0), 6)
    last = results[-1].error
    assert last.mean_pct < 2.5, f"{name}: mean error {last.mean_pct:.2f} % after 6 periods"
    assert last.max_pct < 10.0, f"{name}: max error {last.max_pct:.2f} % after 6 periods"


def test_check_tells_the_constrained_optimum_beside_the_simulated_ilc(capsys):
    """The limit told to the user: the least error any input within the limits gives on the
    model, one and four quadrants, printed by `check`; the simulated ILC cannot beat it."""
    from pulsatile_pump.core.control.optimum import model_optimum

    path = config_file("waveforms", "carotid_scaled.yaml")
    assert waveform_tool.main(["check", str(path), "--simulate", "4"]) == 0
    out = capsys.readouterr().out
    assert "constrained optimum on the model" in out and "four quadrants" in out
    model = PumpModel.load(config_file("model.yaml"))
    optimum = model_optimum(model, FourierWaveform.from_yaml(path))
    assert optimum.four_quadrant.mean_pct <= optimum.one_quadrant.mean_pct + 1e-6
    simulated = float(out.split("last period mean error ")[1].split(" %")[0])
    assert simulated >= optimum.one_quadrant.mean_pct - 0.01

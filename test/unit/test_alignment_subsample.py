"""The programme's start between two flow samples: a DAQ that samples a fraction of a pump sample
after each input sample starts (the twin: 0.37 ms into each PWM period) sees every input that
much early. line_up finds the fraction (the correlation's peak between samples) and
on_programme_grid reads the flow where the zero-order-hold model takes it."""

from __future__ import annotations

import numpy as np
import pytest
from pulsatile_pump.core.identification import IdentificationConfig, fit_from_data, programme_table
from pulsatile_pump.core.identification.alignment import line_up, on_programme_grid
from pulsatile_pump.core.identification.discretisation import zoh_discretise
from pulsatile_pump.core.identification.programme import trim_idle
from pulsatile_pump.core.model import PumpModel
from pulsatile_pump.core.paths import config_file
from pulsatile_pump.testing.short_programme import write_short_programme
from scipy import signal

RATE_HZ = 1000.0
FINE = 20
"""Sub-steps per pump sample of the simulated continuous flow (a 0.05-sample phase grid)."""
LEAD_IN = 1000
NOISE_LPM = 0.003


@pytest.fixture(scope="module")
def experiment(tmp_path_factory):
    """(config, model, table, flow on the fine grid): the paper's plant, a 27 s programme."""
    path = write_short_programme(tmp_path_factory.mktemp("subsample") / "identification.yaml")
    config = IdentificationConfig.load(path)
    model = PumpModel.load(config_file("model.yaml"))
    table, _ = programme_table(config, RATE_HZ)
    played = np.concatenate([np.zeros(LEAD_IN), table, np.zeros(LEAD_IN)])
    b, a = zoh_discretise(np.array(model.numerator), np.array(model.denominator), 1.0 / (RATE_HZ * FINE))
    counts = model.counts_from_duty(model.actuator.quantise(np.repeat(played, FINE)))
    fine = model.nonlinearity.physical_flow(signal.lfilter(b, a, counts))
    return config, model, table, fine


def sampled(fine: np.ndarray, phase: float, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(t s, flow l/min): the DAQ's samples `phase` of a pump sample after each input sample."""
    flow = fine[round(phase * FINE)::FINE][: fine.size // FINE - 1]
    flow = flow + np.random.default_rng(seed).normal(0.0, NOISE_LPM, flow.size)
    return np.arange(flow.size) / RATE_HZ, flow


@pytest.mark.parametrize("phase", [0.25, 0.75])
def test_the_start_is_found_between_samples_within_the_sync_marks_sample(experiment, phase):
    _, model, table, fine = experiment
    _, flow = sampled(fine, phase)
    aligned = line_up(table, RATE_HZ, flow, model, marks=[LEAD_IN])
    assert LEAD_IN - 1.0 <= aligned.start <= LEAD_IN
    assert abs((LEAD_IN - aligned.start) - phase) < 0.15, aligned.start


def test_a_whole_sample_start_on_agreeing_clocks_keeps_the_samples_themselves(experiment):
    _, model, table, fine = experiment
    t, flow = sampled(fine, 0.0)
    aligned = line_up(table, RATE_HZ, flow, model)
    exact = type(aligned)(aligned.duty, float(LEAD_IN), 1.0, aligned.correlation)
    grid_t, duty, grid_flow = on_programme_grid(exact, table, RATE_HZ, t, flow)
    np.testing.assert_array_equal(grid_flow, flow)
    np.testing.assert_allclose(grid_t, t, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(duty[LEAD_IN:LEAD_IN + table.size], table)


def test_the_flow_on_the_programmes_grid_fits_the_model_of_an_exact_alignment(experiment):
    """A 0.75-sample phase moves the slow pole and the resonance by several 0.1 % when the flow
    is taken as it came; read on the programme's grid they land on the exact alignment's fit."""
    config, model, table, fine = experiment
    t, flow = sampled(fine, 0.0)
    exact = fit_from_data(*trim_idle(t, line_up(table, RATE_HZ, flow, model, [LEAD_IN]).duty, flow), config)
    t, flow = sampled(fine, 0.75)
    aligned = line_up(table, RATE_HZ, flow, model, [LEAD_IN])
    as_came = fit_from_data(*trim_idle(t, aligned.duty, flow), config)
    on_grid = fit_from_data(*trim_idle(*on_programme_grid(aligned, table, RATE_HZ, t, flow)), config)
    assert on_grid.report["structure"] == exact.report["structure"]
    for name in ("slow_pole_rad_s", "resonance_hz"):
        reference = exact.dynamics.parameters[name]
        error_as_came = abs(as_came.dynamics.parameters[name] / reference - 1.0)
        error_on_grid = abs(on_grid.dynamics.parameters[name] / reference - 1.0)
        assert error_on_grid < 0.5 * error_as_came, (name, error_on_grid, error_as_came)


REST = 5000
"""The supervisor's re-identification: 5 s at duty 0 before the programme (nodes/reidentify)."""


@pytest.fixture(scope="module")
def after_a_waveform(experiment):
    """(table with the rest in front, flow on the fine grid): the pump plays a 1 Hz waveform, then
    the table from its rest (the flow decays through it, which the prediction from rest lacks)."""
    _, model, table, _ = experiment
    waveform = 0.45 + 0.25 * np.sin(2 * np.pi * np.arange(3 * int(RATE_HZ)) / RATE_HZ) ** 3
    rested = np.concatenate([np.zeros(REST), table])
    played = np.concatenate([waveform, rested, np.zeros(LEAD_IN)])
    b, a = zoh_discretise(np.array(model.numerator), np.array(model.denominator), 1.0 / (RATE_HZ * FINE))
    counts = model.counts_from_duty(model.actuator.quantise(np.repeat(played, FINE)))
    return rested, model.nonlinearity.physical_flow(signal.lfilter(b, a, counts))


@pytest.mark.parametrize("phase", [0.25, 0.75])
def test_a_programme_after_a_waveform_is_lined_up_from_its_rest(experiment, after_a_waveform, phase):
    """The table's leading rest is left out of the comparison: compared over it, the waveform's
    decay (not in the prediction from rest) cuts the correlation to 0.69 here and, through the
    twin graph (0.57), moved the start a whole sample, onto the bound of the mark's sample."""
    _, model, _, _ = experiment
    rested, fine = after_a_waveform
    _, flow = sampled(fine, phase)
    start = 3 * int(RATE_HZ)  # the first flow sample at or after the table's start: the mark
    aligned = line_up(rested, RATE_HZ, flow, model, marks=[start - 1000, start, start + 1000])
    assert aligned.mark == start
    assert abs((start - aligned.start) - phase) < 0.15, aligned.start
    assert aligned.correlation > 0.9

"""line_up: the programme found in a flow recording on another clock (a DAQ against the Mega's)."""

import numpy as np
import pytest
from pulsatile_pump.core.identification import IdentificationConfig, programme_table
from pulsatile_pump.core.identification.alignment import line_up, predicted_flow
from pulsatile_pump.core.model import PumpModel
from pulsatile_pump.core.paths import config_file

RATE_HZ = 1000.0


def recording(table: np.ndarray, model: PumpModel, start: int, pump_clock_ppm: float, seed: int = 0):
    """Flow sampled on the DAQ's clock while the pump plays the table on its own, plus noise:
    DAQ sample k sees table sample floor((k - start) * (1 + e)), e the pump's clock error."""
    k = np.arange(table.size + start + 3000)
    index = np.floor((k - start) * (1.0 + 1e-6 * pump_clock_ppm)).astype(int)
    played = np.where((index >= 0) & (index < table.size), table[np.clip(index, 0, table.size - 1)], 0.0)
    flow = predicted_flow(model, played, RATE_HZ) + np.random.default_rng(seed).normal(0, 0.01, k.size)
    return flow, played


@pytest.fixture(scope="module")
def programme():
    config = IdentificationConfig.load(config_file("identification.yaml"))
    return programme_table(config, RATE_HZ)[0], PumpModel.load(config_file("model.yaml"))


@pytest.mark.parametrize("ppm", [-5000.0, 0.0, 5000.0])
def test_start_and_clock_rate_recovered(programme, ppm):
    table, model = programme
    flow, played = recording(table, model, start=1234, pump_clock_ppm=ppm)
    aligned = line_up(table, RATE_HZ, flow, model)
    assert abs(aligned.start - 1234) <= 2
    assert -aligned.clock_error_ppm == pytest.approx(ppm, abs=100.0)
    wrong = np.mean(aligned.duty != played)
    assert wrong < 0.01  # only samples at edges, a sample off (PRBS: an edge every 20 samples)


def test_a_sync_mark_near_the_correlation_bounds_the_start_others_are_ignored(programme):
    """The mark is the first flow sample at or after the start: the start lies in the sample
    before it, between samples where the correlation peaks (here a whole sample: the mark)."""
    table, model = programme
    flow, played = recording(table, model, start=800, pump_clock_ppm=0.0, seed=1)
    aligned = line_up(table, RATE_HZ, flow, model, marks=[100, 800, 1800])
    assert 799.0 <= aligned.start <= 800.0 and 800.0 - aligned.start < 0.25
    assert np.array_equal(aligned.duty, played)

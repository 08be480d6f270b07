"""Closed-loop runner: deterministic, period k plays the table produced after period k-1."""

import numpy as np
import pytest
from pulsatile_pump.core.closed_loop import error_series, error_table, own_error_series, run_closed_loop
from pulsatile_pump.core.control.modes import make_controller
from pulsatile_pump.core.errors import PumpConfigError
from pulsatile_pump.core.model import paper_model
from pulsatile_pump.core.paths import config_file
from pulsatile_pump.core.rig import RigConfig, SimulatedRig
from pulsatile_pump.core.waveform import FourierWaveform

WAVEFORM = FourierWaveform.from_yaml(config_file("waveforms", "fistula_paper.yaml"))


class CountingController:
    """Plays a constant table that encodes how many updates it has seen."""

    name = "counting"
    rate_hz = 1000.0

    def __init__(self):
        _, self.reference_lpm = WAVEFORM.sample(self.rate_hz)
        self.updates = 0

    def table(self):
        return np.full(self.reference_lpm.size, 0.2 + 0.01 * self.updates)

    def update(self, measured_lpm):
        self.updates += 1
        return self.table()


def test_period_k_plays_the_table_produced_after_period_k_minus_1():
    results = run_closed_loop(SimulatedRig(paper_model()), CountingController(), 4)
    for result in results:
        np.testing.assert_allclose(result.commanded_duty, 0.2 + 0.01 * result.index)
        assert result.duty[0] == pytest.approx(round((0.2 + 0.01 * result.index) * 255) / 255)


@pytest.mark.parametrize("delay", [1, 2])
def test_a_delayed_rig_plays_the_update_of_period_k_from_period_k_plus_1_plus_delay(delay):
    results = run_closed_loop(SimulatedRig(paper_model()), CountingController(), 6, delay_periods=delay)
    for result in results:
        updates_landed = max(0, result.index - delay)  # the rig repeats the opening until then
        np.testing.assert_allclose(result.commanded_duty, 0.2 + 0.01 * updates_landed)
    with pytest.raises(PumpConfigError, match="delay_periods"):
        run_closed_loop(SimulatedRig(paper_model()), CountingController(), 2, delay_periods=-1)


@pytest.mark.parametrize("mode", ["paper", "inversion", "ilc"])
def test_same_rig_and_controller_give_identical_numbers(mode):
    def run():
        controller = make_controller(mode, paper_model(), WAVEFORM)
        return run_closed_loop(SimulatedRig.load(config_file("sim_rig.yaml")), controller, 4)

    first, second = run(), run()
    for a, b in zip(first, second, strict=True):
        np.testing.assert_array_equal(a.flow_lpm, b.flow_lpm)
        np.testing.assert_array_equal(a.duty, b.duty)
        assert a.error == b.error
    assert "mean %" in error_table(first)
    assert error_series(first)[0].shape == (4,)


def test_four_quadrant_controller_on_a_one_quadrant_pump_is_refused():
    from pulsatile_pump.core.control.modes import with_quadrants

    controller = make_controller("paper", with_quadrants(paper_model(), 4), WAVEFORM)
    with pytest.raises(PumpConfigError, match=r"actuator.duty_min.*1 quadrant"):
        run_closed_loop(SimulatedRig(paper_model()), controller, 1)


def test_rate_mismatch_is_refused_naming_both_rates():
    rig = SimulatedRig(paper_model(), RigConfig(sample_rate_hz=500.0))
    with pytest.raises(PumpConfigError, match="rig.sample_rate_hz.*1000"):
        run_closed_loop(rig, CountingController(), 1)


def test_own_error_takes_out_exactly_the_sensor_noise():
    """Replaying the applied duty without noise gives the noisy run's flow minus its noise."""
    config = RigConfig(noise_rms_lpm=0.01, seed=3)
    controller = make_controller("paper", paper_model(), WAVEFORM)
    results = run_closed_loop(SimulatedRig(paper_model(), config), controller, 3)
    quiet = RigConfig(noise_rms_lpm=0.0, seed=3)
    reference = controller.reference_lpm
    own_mean, own_max = own_error_series(results, SimulatedRig(paper_model(), quiet), reference)
    noise = 0.01 * np.random.default_rng(3).standard_normal(3 * controller.reference_lpm.size)
    clean = np.concatenate([r.flow_lpm for r in results]) - noise
    from pulsatile_pump.core.metrics import period_error

    for k in range(3):
        expected = period_error(clean[k * 1000:(k + 1) * 1000], controller.reference_lpm, 1000.0)
        assert own_mean[k] == pytest.approx(expected.mean_pct, rel=1e-9)
        assert own_max[k] == pytest.approx(expected.max_pct, rel=1e-9)
    # a noiseless run's own error is its measured error
    fresh = make_controller("paper", paper_model(), WAVEFORM)
    results = run_closed_loop(SimulatedRig(paper_model(), quiet), fresh, 2)
    own_mean, _ = own_error_series(results, SimulatedRig(paper_model(), quiet), reference)
    np.testing.assert_allclose(own_mean, error_series(results)[0], rtol=1e-12)

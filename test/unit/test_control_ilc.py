"""Iterative learning control on the simulated rig, with the model identification finds there.

Short runs: convergence within the issue's period budgets, the actuator's limits never left,
no wind-up where the reference is out of reach, bad settings refused naming the range.
"""

import numpy as np
import pytest
from pulsatile_pump.core.closed_loop import error_series, own_error_series, run_closed_loop
from pulsatile_pump.core.control.ilc import IlcSettings, IterativeLearningController
from pulsatile_pump.core.control.modes import with_quadrants
from pulsatile_pump.core.control.optimum import constrained_optimum
from pulsatile_pump.core.control.scenarios import mismatched_plant
from pulsatile_pump.core.errors import InfeasibleWaveformError, PumpConfigError
from pulsatile_pump.core.identification import identify_rig
from pulsatile_pump.core.paths import config_file
from pulsatile_pump.core.rig import SimulatedRig
from pulsatile_pump.core.waveform import FourierWaveform

WAVEFORM = FourierWaveform.from_yaml(config_file("waveforms", "fistula_paper.yaml"))
# The rig's sensor noise in the paper's metric is about 0.12 % mean and 0.4 % max (0.55 % at its
# 95th percentile); with what the learning takes in, a converged ILC sits near 0.15 % / 0.6 %.
NOISE_FLOOR_MEAN_PCT = 0.2
NOISE_FLOOR_MAX_PCT = 0.6


def default_rig(quadrants=1, **changes):
    rig = SimulatedRig.load(config_file("sim_rig.yaml"))
    plant = with_quadrants(rig.plant, quadrants)
    if changes:
        from dataclasses import replace

        return SimulatedRig(plant, replace(rig.config, **changes))
    return SimulatedRig(plant, rig.config)


def optimum_reference():
    return WAVEFORM.sample(1000.0)[1]


@pytest.fixture(scope="module")
def model():
    """What identification finds on the default simulated rig (not the rig's parameters)."""
    return identify_rig(SimulatedRig.load(config_file("sim_rig.yaml"))).model


def test_one_quadrant_reaches_the_targets_within_3_periods_and_stays_for_100(model):
    controller = IterativeLearningController(model, WAVEFORM)
    results = run_closed_loop(default_rig(), controller, 100)
    mean, peak = error_series(results)
    assert np.all(mean[3:] <= 0.3), mean
    assert np.all(peak[3:] <= 1.0), peak
    for r in results:
        assert r.commanded_duty.min() >= 0.0 and r.commanded_duty.max() <= 1.0
    assert controller.state()["periods_learned"] == 99  # the start-up period is not learned
    assert mean[-20:].mean() <= mean[3:23].mean() + 0.03  # no slow divergence


def test_four_quadrants_brakes_and_reaches_the_targets(model):
    controller = IterativeLearningController(with_quadrants(model, 4), WAVEFORM)
    results = run_closed_loop(default_rig(4), controller, 14)
    mean, peak = error_series(results)
    duty = np.concatenate([r.commanded_duty for r in results])
    assert duty.min() < 0.0 and duty.min() >= -1.0 and duty.max() <= 1.0
    # the sensor noise alone gives about 0.12 % mean and 0.4 % max (0.57 % at its 95th percentile)
    assert np.median(mean[4:]) <= 0.2 and np.median(peak[4:]) <= 0.6, (mean, peak)


def test_noise_off_it_gets_to_the_constrained_optimum(model):
    """Mean within 0.05 pp of the optimum after 4 periods; the max down to the 8-bit PWM floor.

    The optimum leaves the firmware's 8-bit quantisation out; played through the rig it gives
    about 0.01 % mean / 0.04 % max, and the learned table's max error settles at 0.04-0.12 %.
    """
    rig = default_rig(noise_rms_lpm=0.0)
    optimum = constrained_optimum(rig, WAVEFORM, spacing_s=0.01, row_step=4, iterations=10)
    played = optimum.played_error(default_rig(noise_rms_lpm=0.0), optimum_reference())
    controller = IterativeLearningController(model, WAVEFORM)
    results = run_closed_loop(default_rig(noise_rms_lpm=0.0), controller, 10)
    mean, peak = error_series(results)
    allowed_mean = max(1.1 * optimum.error.mean_pct, optimum.error.mean_pct + 0.05)
    # the law takes the table's 8-bit rounding for noise and averages it: a period later than
    # full steps every period, and settled below it
    assert np.all(mean[4:] <= allowed_mean), (mean, optimum.error)
    assert played.max_pct < 0.1
    assert np.all(peak[4:] <= played.max_pct + 0.15), (peak, played)
    assert np.median(peak[4:]) <= optimum.error.max_pct + 0.1, peak


@pytest.mark.parametrize(("pole", "gain"), [(0.9, 1.0), (1.1, 1.0), (1.0, 0.9), (1.0, 1.1)])
def test_rigs_away_from_the_model_within_6_periods(model, pole, gain):
    base = SimulatedRig.load(config_file("sim_rig.yaml"))
    rig = SimulatedRig(mismatched_plant(base.plant, pole, gain), base.config)
    optimum = constrained_optimum(rig, WAVEFORM, spacing_s=0.01, row_step=4, iterations=10)
    fresh = SimulatedRig(rig.plant, rig.config)
    results = run_closed_loop(fresh, IterativeLearningController(model, WAVEFORM), 14)
    mean, peak = error_series(results)
    # where the rig cannot reach the target within the limits: its optimum plus the noise floor
    mean_target = max(0.3, optimum.error.mean_pct + NOISE_FLOOR_MEAN_PCT)
    max_target = max(1.0, optimum.error.max_pct + NOISE_FLOOR_MAX_PCT)
    # where the limits bind (slow pole 10 % slower: optimum 0.15 %) the law gets there more
    # slowly than where they do not (about 0.36 % at periods 6-13, 0.27 % by period 25)
    assert np.median(mean[6:]) <= mean_target + 0.05, (mean, optimum.error)
    assert np.all(mean[6:] <= mean_target + 0.1), (mean, optimum.error)
    assert np.all(peak[6:] <= max_target), (peak, optimum.error)


def test_gain_drift_is_followed_without_divergence_over_100_periods(model):
    rig = default_rig(gain_drift_fraction=0.1, gain_drift_time_constant_s=120.0)
    controller = IterativeLearningController(model, WAVEFORM)
    results = run_closed_loop(rig, controller, 100)
    mean, peak = error_series(results)
    assert np.all(mean[6:] <= 0.3) and np.all(peak[6:] <= 1.0), (mean.max(), peak.max())
    assert mean[-20:].mean() <= mean[6:26].mean() + 0.05  # no slow divergence
    assert controller.offset_duty < 0.0  # the gain rose, so the learned mean duty fell


def test_unreachable_stretch_does_not_wind_up(model):
    """A 10 % slower pole needs more than full duty near the peak: the input stays bounded."""
    base = SimulatedRig.load(config_file("sim_rig.yaml"))
    rig = SimulatedRig(mismatched_plant(base.plant, 0.9), base.config)
    controller = IterativeLearningController(model, WAVEFORM)
    results = run_closed_loop(rig, controller, 40)
    mean, _ = error_series(results)
    assert controller.coefficients.max() <= 1.0 and controller.coefficients.min() >= 0.0
    assert controller.state()["active_bounds"] > 0
    assert mean[-10:].mean() <= mean[6:16].mean() + 0.05


@pytest.mark.parametrize(("field", "value"), [
    ("false_alarm_per_period", 0.0), ("false_alarm_per_period", 0.9), ("model_uncertainty", 0.0),
    ("mean_drift_per_period", -1e-3), ("resonance_uncertainty", 2.0)])
def test_law_settings_outside_what_the_model_allows_are_refused(field, value):
    with pytest.raises(PumpConfigError, match=rf"ilc.{field}"):
        IlcSettings(**{field: value})


def test_learning_gain_is_full_far_above_the_noise_and_falls_as_the_noise_is_averaged(model):
    def gains(rig):
        controller = IterativeLearningController(model, WAVEFORM)
        seen = []
        run_closed_loop(rig, controller, 16,
                        on_period=lambda _: seen.append(controller.state()["learning_gain"]))
        return np.array(seen)

    noisy = gains(default_rig())
    # period 0 (start-up) is not learned; period 1's error (about 0.2 %) is mostly model error
    assert noisy[1] > 0.5
    assert noisy[-1] < 0.5 * noisy[3] and noisy[-1] < 0.2, noisy  # falling as 1/k: averaging
    quiet = gains(default_rig(noise_rms_lpm=0.0))
    # without the sensor noise only PWM rounding is left: larger steps for longer
    assert np.median(quiet[6:]) > np.median(noisy[6:]) + 0.1, (quiet, noisy)


def test_reference_the_pump_cannot_produce_is_refused(model):
    with pytest.raises(InfeasibleWaveformError, match="above the pump's maximum"):
        IterativeLearningController(model, WAVEFORM.scaled(mean_lpm=1.7))
    literal_table = FourierWaveform(1.0, 0.9, np.array([-0.015 - 1j, -0.036 - 0.03j, -0.006 + 0.0012j,
                                                        -0.012 + 0.0006j]))
    with pytest.raises(InfeasibleWaveformError, match="below the pump's minimum"):
        IterativeLearningController(model, literal_table)


def resonance_shifted(plant, factor):
    """The plant with its 6.3 Hz resonance moved by `factor` (DC gain kept): a rig the model has not seen."""
    from dataclasses import replace

    poles = plant.poles.copy()
    complex_pair = np.abs(poles.imag) > 1e-9
    poles[complex_pair] *= factor
    denominator = np.real(np.poly(poles))
    numerator = (plant.dc_gain * denominator[-1],)
    return replace(plant, numerator=numerator, denominator=tuple(float(v) for v in denominator))


@pytest.mark.parametrize("factor", [0.95, 1.05])
def test_resonance_5_percent_away_still_converges(model, factor):
    base = SimulatedRig.load(config_file("sim_rig.yaml"))
    rig = SimulatedRig(resonance_shifted(base.plant, factor), base.config)
    mean, peak = error_series(run_closed_loop(rig, IterativeLearningController(model, WAVEFORM), 40))
    # slower and noisier than on the rig it was identified on (the learning above 4.5 Hz backs
    # off first), but converging
    assert mean[-10:].mean() <= 0.3 and np.all(mean[20:] <= 0.5) and np.all(peak[20:] <= 1.5), (mean, peak)


@pytest.mark.parametrize("factor", [0.9, 1.1])
def test_resonance_10_percent_away_does_not_diverge(model, factor):
    """Where the model's phase near the resonance is wrong, the law measures the rig's response
    there (the ratio per harmonic) and learns with it: the error stays bounded near the best."""
    base = SimulatedRig.load(config_file("sim_rig.yaml"))
    rig = SimulatedRig(resonance_shifted(base.plant, factor), base.config)
    controller = IterativeLearningController(model, WAVEFORM)
    mean, _ = error_series(run_closed_loop(rig, controller, 60))
    assert mean[-20:].max() < 3.0, mean
    assert mean[-20:].mean() <= 1.5 * mean[10:30].mean() + 0.1, mean


@pytest.mark.parametrize("resonance, gain", [(1.1, 1.0), (0.9, 1.0), (1.0, 0.8), (1.0, 1.2)])
def test_a_late_update_on_a_rig_the_model_has_not_seen_is_never_worse_than_the_start(model, resonance, gain):
    """Issue 12 with update_delay_periods = 1 (the Arduino, the realtime sim_pump, the twin):
    the period measured was played with the table of two updates ago. Paired with that table's
    step (not the last one taken) and the steps in flight taken on the corrected model, the
    rig's resonance 10 % off or its gain 20 % off leaves no period above twice the first's
    (before: resonance x1.1 diverged, 10 % mean error by period 35)."""
    base = SimulatedRig.load(config_file("sim_rig.yaml"))
    plant = mismatched_plant(resonance_shifted(base.plant, resonance), gain_factor=gain)
    controller = IterativeLearningController(model, WAVEFORM, settings=IlcSettings(update_delay_periods=1))
    mean, _ = error_series(run_closed_loop(SimulatedRig(plant, base.config), controller, 40, delay_periods=1))
    assert np.all(mean[2:] <= 2.0 * mean[1]), mean


@pytest.mark.parametrize("seed", [0, 101, 102])
def test_four_quadrants_own_error_within_target_from_period_3(model, seed):
    """The controller's own error (the sensor's noise taken out by replaying the duty) meets the
    four-quadrant target 0.2 % / 0.6 % from period 3; the measured one adds the noise."""
    controller = IterativeLearningController(with_quadrants(model, 4), WAVEFORM)
    results = run_closed_loop(default_rig(4, seed=seed), controller, 12)
    own_mean, own_max = own_error_series(results, default_rig(4, seed=seed, noise_rms_lpm=0.0),
                                         optimum_reference())
    assert np.all(own_mean[3:] <= 0.2) and np.all(own_max[3:] <= 0.6), (own_mean, own_max)


def test_dead_band_is_read_from_the_identified_map_and_inverted_in_the_table(model):
    band = model.zero_flow_duty
    assert 0.008 < band < 0.012  # the default rig's dead band is 0.01 duty
    assert float(model.steady_flow(band)) == pytest.approx(0.0, abs=1e-9)
    duty = np.array([-0.5, -band - 0.001, -band / 2, 0.0, band / 2, band + 0.001, 0.5])
    effective = model.effective_duty(duty)
    expected = [-0.5 + 2 * band, band - 0.001, band, band, band, band + 0.001, 0.5]
    np.testing.assert_allclose(effective, expected)
    back = model.duty_for_effective(effective)
    np.testing.assert_allclose(back[[0, 1, 5, 6]], duty[[0, 1, 5, 6]])
    assert np.all(back[2:5] == 0.0)  # inside the band the pump is off
    # the ILC's four-quadrant table steps across the band rather than sitting in it
    controller = IterativeLearningController(with_quadrants(model, 4), WAVEFORM)
    run_closed_loop(default_rig(4), controller, 4)
    table = controller.table()
    assert not np.any((np.abs(table) > 1e-9) & (np.abs(table) < band - 1e-9))


def test_a_true_plant_without_offset_has_no_dead_band():
    plant = SimulatedRig.load(config_file("sim_rig.yaml")).plant
    assert plant.zero_flow_duty == 0.0
    np.testing.assert_array_equal(plant.effective_duty([-0.3, 0.0, 0.2]), [-0.3, 0.0, 0.2])


@pytest.mark.parametrize("quadrants", [1, 4])
def test_an_update_that_lands_a_period_late_is_planned_for(model, quadrants):
    """A realtime rig (the Arduino) plays period k's update from period k + 2. Planned for
    (update_delay_periods = 1), the ILC reaches the targets one period later than in lockstep;
    not planned for, it chases a table it is not playing and stays far off."""
    target = {1: (0.3, 1.0), 4: (0.2, 0.6)}[quadrants]
    planned = IterativeLearningController(with_quadrants(model, quadrants), WAVEFORM,
                                          settings=IlcSettings(update_delay_periods=1))
    results = run_closed_loop(default_rig(quadrants), planned, 30, delay_periods=1)
    own_mean, own_max = own_error_series(results, default_rig(quadrants, noise_rms_lpm=0.0),
                                         optimum_reference())
    assert np.all(own_mean[4:] <= target[0]) and np.all(own_max[4:] <= target[1]), (own_mean, own_max)
    unplanned = IterativeLearningController(with_quadrants(model, quadrants), WAVEFORM)
    mean, _ = error_series(run_closed_loop(default_rig(quadrants), unplanned, 12, delay_periods=1))
    assert mean[-4:].min() > 1.0, mean


def test_a_period_not_learned_moves_the_plant_state_on(model):
    """Periods the supervisor refuses (a spike, missing samples) are played all the same: the
    ILC's model of the plant moves on with them and learning continues unharmed."""
    from pulsatile_pump.core.metrics import period_error

    controller = IterativeLearningController(model, WAVEFORM)
    rig = default_rig()
    reference = optimum_reference()
    table, means = controller.table(), []
    for k in range(16):
        block = rig.run(table)
        means.append(period_error(block.flow_lpm, reference, 1000.0).mean_pct)
        table = controller.period_not_learned() if k % 3 == 2 else controller.update(block.flow_lpm)
    assert np.all(np.array(means[4:]) <= 0.3), means
    assert controller.state()["periods_learned"] == 16 - 5 - 1  # five refused, the start-up


def test_periods_not_learned_under_a_late_update_keep_the_ratio_measured(model):
    """Delay 1, the rig's resonance 10 % above the model's, every third period refused: the
    period after a refused one shows the two steps played since the last measured, and the
    law regresses g on their sum. (Skipping those innovations instead left g unmeasured: the
    error crept from 0.3 % to 3 % over 90 periods.)"""
    from pulsatile_pump.core.metrics import period_error

    controller = IterativeLearningController(model, WAVEFORM, settings=IlcSettings(update_delay_periods=1))
    base = SimulatedRig.load(config_file("sim_rig.yaml"))
    rig = SimulatedRig(resonance_shifted(base.plant, 1.1), base.config)
    reference = optimum_reference()
    table = controller.table()
    on_the_way, means = [table], []  # the rig plays each update from the period after next
    for k in range(45):
        block = rig.run(table)
        means.append(period_error(block.flow_lpm, reference, 1000.0).mean_pct)
        refused = k % 3 == 2
        on_the_way.append(controller.period_not_learned() if refused else controller.update(block.flow_lpm))
        table = on_the_way.pop(0)
    assert np.all(np.array(means[2:]) <= 2.0 * means[1]), means
    assert np.mean(means[-10:]) <= NOISE_FLOOR_MEAN_PCT + 0.1, means


def test_noise_in_the_loop_is_the_learned_band_of_the_noise_taken_back_through_the_sensor(model):
    """What a gain-1 step would take of one period's sensor noise into the flow in the loop:
    nothing above the learned band, less than the raw noise (the metric's 10 Hz filter), and
    more behind a slow flowmeter filter (its inverse lifts the band's upper harmonics)."""
    from pulsatile_pump.core.sensor import SensorDynamics

    noise = 0.01 * np.random.default_rng(4).standard_normal(optimum_reference().size)
    spread = {}
    for cutoff in (160.0, 10.0):
        controller = IterativeLearningController(model, WAVEFORM, sensor=SensorDynamics(cutoff, 2, 0.0))
        in_loop = controller.noise_in_loop_lpm(noise)
        bins = np.fft.rfftfreq(noise.size, d=1e-3)
        assert np.allclose(np.fft.rfft(in_loop)[bins > 2 * controller.settings.metric_cutoff_hz], 0.0)
        spread[cutoff] = float(np.std(in_loop))
    assert 0.0 < spread[160.0] < np.std(noise)
    assert spread[10.0] > 1.03 * spread[160.0], spread  # about 6 % more: the metric's filter is at 10 Hz too


@pytest.fixture(scope="module")
def first_order_model():
    """identify_rig restricted to one pole on the default (third-order) rig: what it picked on
    noisy data (issue 12)."""
    from dataclasses import replace

    from pulsatile_pump.core.identification.config import IdentificationConfig

    config = replace(IdentificationConfig.load(), candidate_poles=(1,), candidate_zeros=(0,))
    return identify_rig(SimulatedRig.load(config_file("sim_rig.yaml")), config).model


def test_a_first_order_model_is_reported_where_it_misses_the_resonance(first_order_model):
    """The rig's 6.3 Hz resonance missing from the model: by period 5 model_mismatch says the model
    is off near it, with the gain the rig has there over the model (x1.66 at 4 Hz from the two
    transfer functions; the law's g^ said x1.29 at 1 Hz, where it is 1.03, or x7.8 at 5 Hz,
    where it is 2.6), and advises re-identifying."""
    controller = IterativeLearningController(first_order_model, WAVEFORM)
    rig = default_rig()
    run_closed_loop(rig, controller, 6)
    report = controller.state()["model_mismatch"]
    assert "re-identify" in report, report
    worst_hz = float(report.split("worst at ")[1].split(" Hz")[0])
    worst_gain = float(report.split("gain x")[-1].split(",")[0])
    true_gain = abs(rig.plant.frequency_response(worst_hz) / first_order_model.frequency_response(worst_hz))
    assert 3.0 <= worst_hz <= 8.0 and abs(worst_gain / true_gain - 1.0) < 0.15, (report, true_gain)


def test_the_right_model_is_not_reported_in_30_periods(model):
    """The identified model on its rig: no period's status says the model is off."""
    controller = IterativeLearningController(model, WAVEFORM)
    reports = []
    run_closed_loop(default_rig(seed=7), controller, 30,
                    on_period=lambda _result: reports.append(controller.model_mismatch()))
    assert not any(reports), [r for r in reports if r][:1]

"""The ILC's learning law: its derivation (Kalman gains, detector's false-alarm rate, ratio
estimate) on synthetic data, and what it does on the simulated rig (load steps, wrong models)."""

from dataclasses import replace

import numpy as np
import pytest
from pulsatile_pump.core.closed_loop import run_closed_loop
from pulsatile_pump.core.control.ilc import IterativeLearningController
from pulsatile_pump.core.control.learning_law import (
    HarmonicLearningLaw,
    LawSettings,
    identified_uncertainty,
    steady_state_gain,
)
from pulsatile_pump.core.control.scenarios import changed_rig, mismatched_plant
from pulsatile_pump.core.identification import identify_rig
from pulsatile_pump.core.metrics import period_error
from pulsatile_pump.core.model import LogNonlinearity
from pulsatile_pump.core.paths import config_file
from pulsatile_pump.core.rig import SimulatedRig
from pulsatile_pump.core.waveform import FourierWaveform

WAVEFORM = FourierWaveform.from_yaml(config_file("waveforms", "fistula_paper.yaml"))


def complex_noise(rng, variance, size):
    return np.sqrt(variance / 2) * (rng.standard_normal(size) + 1j * rng.standard_normal(size))


def test_steady_state_gain_solves_the_riccati_equation_and_keeps_k_r_of_the_noise():
    q, r = 0.01, 1.0
    gain, kept = steady_state_gain(q, r)
    prior = kept + q  # P^- = P + Q in the steady state
    assert gain == pytest.approx(prior / (prior + r))
    assert kept == pytest.approx(gain * r)
    # simulated: a random walk seen in noise, learned with the law's steps, keeps K_inf R
    rng = np.random.default_rng(3)
    law = HarmonicLearningLaw(1, 1, LawSettings(mean_drift_per_period=0.1, model_uncertainty=0.01),
                              ratio_prior_variance=np.zeros(1))
    law.process[:] = q
    theta, left = 5.0 + 0j, []
    for k in range(6000):
        step = law.step(np.array([theta + complex_noise(rng, r, 1)[0]]), np.array([r]))
        law.taken(step, step)  # the whole estimate removed, g = 1 known
        theta = theta - step[0] + complex_noise(rng, q, 1)[0]
        if k > 500:
            left.append(abs(theta) ** 2)
    assert law.last_gain[0] == pytest.approx(gain, rel=0.1)
    # what is left before each measurement is P^- = K R + Q in the mean
    assert np.mean(left) == pytest.approx(kept + q, rel=0.15)


def test_gain_falls_as_one_over_k_when_nothing_drifts():
    """A constant error seen in noise is averaged: K_k = 1/k after a diffuse start (P0 >> R)."""
    law = HarmonicLearningLaw(1, 1, LawSettings(mean_drift_per_period=0.0, model_uncertainty=0.01),
                              ratio_prior_variance=np.zeros(1))
    rng = np.random.default_rng(0)
    theta, gains = 100.0 + 0j, []
    for _ in range(12):
        step = law.step(np.array([theta + complex_noise(rng, 1.0, 1)[0]]), np.array([1.0]))
        law.taken(step, step)
        theta -= step[0]
        gains.append(law.last_gain[0])
    np.testing.assert_allclose(gains[2:], 1.0 / np.arange(3, 13), rtol=0.05)


def test_detector_false_alarm_rate_on_pure_noise_is_what_it_is_set_to():
    bins, periods, alpha = 21, 4000, 0.01
    law = HarmonicLearningLaw(bins, 1, LawSettings(false_alarm_per_period=alpha))
    variance = np.full(bins, 2.0)
    rng = np.random.default_rng(1)
    alarms = sum(law.detect_change(complex_noise(rng, 2.0, bins), variance) for _ in range(periods))
    # two tests at alpha/2 each: at most alpha (Bonferroni), and not far below it
    assert 0.4 * alpha * periods <= alarms <= 1.3 * alpha * periods, alarms


def test_ratio_of_rig_to_model_is_estimated_without_bias_from_the_innovations():
    """A harmonic whose rig response is 0.6 at -50 deg of the model's: the law measures it from
    its own steps and converges anyway (the step is c = conj(g)/(|g|^2 + var g) of the estimate)."""
    true_ratio = 0.6 * np.exp(-1j * np.radians(50))
    law = HarmonicLearningLaw(1, 1, LawSettings(mean_drift_per_period=1e-3),
                              ratio_prior_variance=np.array([0.5]))
    rng = np.random.default_rng(2)
    theta = 50.0 + 0j
    for _ in range(40):
        estimate = law.step(np.array([theta + complex_noise(rng, 1.0, 1)[0]]), np.array([1.0]))
        step = law.step_factor() * estimate  # what the penalised step does, harmonic by harmonic
        law.taken(law.ratio * step, step)
        theta = theta - true_ratio * step[0]
    assert abs(law.ratio[0] - true_ratio) < 0.1, law.ratio
    assert abs(theta) < 3.0


def test_with_a_late_update_the_ratio_is_paired_with_the_step_that_was_played():
    """Delay 1: the period measured was played with the table of two updates ago, the one the
    law steps from is a step ahead. The ILC's measurement is the played error moved on by the
    step in flight on the model (g = 1). A harmonic at 0.6, -50 deg of the model's (|g - 1| >
    |g|: full steps with g = 1 for the step in flight diverge even with g^ = g): the law
    measures g from the steps played and the error falls to the noise in a few periods (the
    law without the delay, pairing with the step taken last: g^ 0.71-0.34j, 35 of 50 left
    after 5 periods)."""
    true_ratio = 0.6 * np.exp(-1j * np.radians(50))
    law = HarmonicLearningLaw(1, 1, LawSettings(mean_drift_per_period=1e-3),
                              ratio_prior_variance=np.array([0.5]), delay_periods=1)
    rng = np.random.default_rng(2)
    reference, table = 50.0 + 0j, 0j
    played = [table, table]  # the rig repeats the opening table until the first update lands
    errors = []
    for k in range(60):
        error = reference - true_ratio * played[k]  # what the period measured shows
        errors.append(abs(error))
        measured = error - (table - played[k]) + complex_noise(rng, 1.0, 1)[0]
        estimate = law.step(np.array([measured]), np.array([1.0]))
        step = law.step_factor() * estimate
        law.taken(law.ratio * step, step)
        table = table + step[0]
        played.append(table)  # played from the period after next
    assert abs(law.ratio[0] - true_ratio) < 0.1, law.ratio
    assert max(errors[2:]) <= 2.0 * errors[1], errors
    assert max(errors[-10:]) < 4.0, errors


@pytest.fixture(scope="module")
def model():
    return identify_rig(SimulatedRig.load(config_file("sim_rig.yaml"))).model


@pytest.mark.parametrize("gain", [0.9, 1.1])
def test_a_load_step_is_relearned_within_5_periods(model, gain):
    """The rig's gain changes 10 % after 8 periods: the innovation test sees it and the law
    relearns it (a safeguard that held the old table froze here for good before)."""
    base = SimulatedRig.load(config_file("sim_rig.yaml"))
    rig = SimulatedRig(base.plant, base.config)
    controller = IterativeLearningController(model, WAVEFORM, sensor=base.config.sensor)
    before = run_closed_loop(rig, controller, 8)
    after = run_closed_loop(changed_rig(rig, mismatched_plant(base.plant, gain_factor=gain)), controller, 8)
    reference = controller.reference_lpm
    true_mean = [period_error(r.true_flow_lpm, reference, 1000.0).mean_pct for r in after]
    assert controller.state()["changes_detected"] >= 1
    assert true_mean[0] > 2.0  # the step is seen
    assert max(true_mean[5:]) < 0.3, true_mean
    assert before[-1].error.mean_pct < 0.3


def test_known_sensor_lag_is_taken_out_of_the_flow_in_the_loop(model):
    """40 Hz filter and 8 ms delay: the flow before the sensor follows the reference (within
    0.1 pp of a 160 Hz sensor without delay), while the sensor's picture of it lags."""
    base = SimulatedRig.load(config_file("sim_rig.yaml"))
    true_error = {}
    for name, config in (("fast", base.config), ("slow", replace(base.config, sensor_cutoff_hz=40.0,
                                                                  sensor_delay_s=0.008))):
        controller = IterativeLearningController(model, WAVEFORM, sensor=config.sensor)
        results = run_closed_loop(SimulatedRig(base.plant, config), controller, 12)
        true_error[name] = np.mean([period_error(r.true_flow_lpm, controller.reference_lpm, 1000.0).mean_pct
                                    for r in results[4:]])
        if name == "slow":
            assert np.mean([r.error.mean_pct for r in results[4:]]) > 1.0  # the sensor's picture lags
    assert abs(true_error["slow"] - true_error["fast"]) < 0.1, true_error
    assert true_error["slow"] < 0.15, true_error


def test_after_a_change_the_ratio_is_as_uncertain_as_the_change_is_large():
    """A rig whose response jumps 30 % under a table that stayed: var g after the alarm is the
    change's moment estimate (|nu|^2 - what the model allowed)/|X|^2, about 0.3^2, not the
    prior of what a change may do (here 4, which would keep each step at a fifth of the error)."""
    noise, table = 1.0, 100.0
    law = HarmonicLearningLaw(1, 1, LawSettings(mean_drift_per_period=1e-3),
                              ratio_prior_variance=np.array([1e-4]), change_prior_variance=np.array([4.0]))
    rng = np.random.default_rng(4)
    theta, ratio = 20.0 + 0j, 1.0
    errors = []
    for k in range(30):
        if k == 15:  # the rig moves: the whole table now gives 30 % more
            ratio = 1.3
            theta = theta - (ratio - 1.0) * table
        estimate = law.step(np.array([theta + complex_noise(rng, noise, 1)[0]]), np.array([noise]),
                            table_virtual=np.array([table + 0j]))
        if k == 15:
            assert law.changes_detected == 1
            assert 0.3**2 / 2 < law.ratio_variance[0] < 0.3**2 * 2, law.ratio_variance
        step = law.step_factor() * estimate
        law.taken(law.ratio * step, step)
        theta = theta - ratio * step[0]
        errors.append(abs(theta))
    assert max(errors[18:]) < 4.0 * np.sqrt(noise), errors  # relearned in 3 periods


def test_identified_uncertainty_is_three_standard_errors_within_the_settings_ranges():
    parameters = {"dc_gain": 1.0, "resonance_hz": 6.0, "damping": 0.05}
    errors = {"dc_gain": 0.01, "resonance_hz": 0.06, "damping": 0.005}
    got = identified_uncertainty(parameters, errors)
    assert got["model_uncertainty"] == pytest.approx(0.03)
    assert got["resonance_uncertainty"] == pytest.approx(0.03)
    assert got["damping_uncertainty"] == pytest.approx(np.exp(0.3))
    tiny = identified_uncertainty(parameters, {k: 0.0 for k in errors})
    assert tiny["model_uncertainty"] == 0.01 and tiny["damping_uncertainty"] == 1.0  # the ranges' floor
    first_order = identified_uncertainty({"dc_gain": 1.0, "slow_pole_rad_s": 3.0}, {"dc_gain": 0.01})
    assert first_order["resonance_uncertainty"] == 0.9  # no resonance identified: the widest
    LawSettings(**first_order)  # within the ranges the settings accept


def test_the_sensor_transient_at_a_period_boundary_is_not_learned_as_error():
    """A 10 Hz flowmeter filter with 2 ms delay: the first tens of ms of the sensor's picture of
    a period are the end of the last one. Taken as periodic, the difference of the two ends came
    back through the sensor's inverse and period 2 was 4 times period 1 on this rig (0.37 ->
    1.49 %); predicted from the period before, no learned period is above twice period 1 (noise
    off)."""
    base = SimulatedRig.load(config_file("sim_rig.yaml"))
    wn, damping, slow = 2 * np.pi * 7.73, 0.195, 7.44
    denominator = np.polymul([1.0, slow], [1.0, 2 * damping * wn, wn * wn])
    plant = replace(base.plant, numerator=(1.026 * base.plant.dc_gain * denominator[-1],),
                    denominator=tuple(float(v) for v in denominator),
                    nonlinearity=LogNonlinearity(0.833, 0.0914, 1.0, 0.0))
    config = replace(base.config, sensor_cutoff_hz=10.0, sensor_delay_s=0.002, dead_band_duty=0.045,
                     noise_rms_lpm=0.03, seed=20315)
    identified = identify_rig(SimulatedRig(plant, config), sensor=config.sensor)
    quiet = replace(config, noise_rms_lpm=0.0)
    controller = IterativeLearningController(identified.model, WAVEFORM, sensor=quiet.sensor)
    results = run_closed_loop(SimulatedRig(plant, quiet), controller, 8)
    true_mean = [period_error(r.true_flow_lpm, controller.reference_lpm, 1000.0).mean_pct for r in results]
    assert max(true_mean[2:]) <= 2.0 * true_mean[1], true_mean


def test_the_whole_tables_prediction_error_measures_g_where_the_steps_are_small():
    """d = (g - 1) X + v: one observation of the whole table measures g at full size under a
    wide prior, and an error that does not scale with X is taken as noise (covariance matching)."""
    rng = np.random.default_rng(4)
    law = HarmonicLearningLaw(3, 1000, ratio_prior_variance=np.full(3, 14.0**2))
    truth = np.array([1.2, 7.1 * np.exp(2.5j), 0.7])
    table = np.array([50.0, 8.0 + 3.0j, 20.0])
    variance = np.full(3, 0.04)
    law.observe_table((truth - 1.0) * table + complex_noise(rng, variance, 3), table, variance)
    sd = np.sqrt(law.ratio_variance)
    assert np.all(np.abs(law.ratio - truth) < 4.0 * sd) and np.all(sd < 0.05), (law.ratio, sd)
    # a second period whose error at harmonic 2 holds something else, 30 times the noise: not
    # taken as certain evidence of g (the regression widens rather than jumping there)
    before = law.ratio.copy()
    odd = (truth - 1.0) * table + np.array([0.0, 0.0, 6.0])
    law.observe_table(odd, table, variance)
    assert abs(law.ratio[2] - before[2]) < 0.5 * 6.0 / abs(table[2])


def test_a_wrong_gain_model_is_corrected_at_the_harmonics_above_its_resonance():
    """A model of 1/1.2 the rig's gain with the settings' prior (sd g 14 at 8 Hz): regressed on
    the steps alone g^ there wandered to x3-8 at -140 deg (seed 3) and the error climbed from
    0.26 % to 2.8 % at periods 8-19; measured from the whole table it is right at once."""
    base = SimulatedRig.load(config_file("sim_rig.yaml"))
    rig = SimulatedRig(base.plant, replace(base.config, seed=3))
    controller = IterativeLearningController(mismatched_plant(base.plant, gain_factor=1.0 / 1.2), WAVEFORM,
                                             sensor=base.config.sensor)
    results = run_closed_loop(rig, controller, 12)
    true_mean = [period_error(r.true_flow_lpm, controller.reference_lpm, 1000.0).mean_pct for r in results]
    ratio = controller.law.ratio[1:9]  # 1-8 Hz: the rig's is 1.2 at every harmonic
    assert np.all(np.abs(np.angle(ratio, deg=True)) < 30.0), ratio
    assert np.all(np.abs(np.abs(ratio) - 1.2) < 0.4), ratio
    assert max(true_mean[2:]) <= 2.0 * true_mean[1] and max(true_mean[8:]) < 0.2, true_mean

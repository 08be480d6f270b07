"""The model check (core/control/model_check.py): a test of g_h = 1 on the model's prediction
errors, calibrated on pure noise, and the ratio it estimates when the model is off."""

import numpy as np
from pulsatile_pump.core.control.model_check import ModelCheck


def complex_noise(rng, variance, size):
    return np.sqrt(variance / 2.0) * (rng.standard_normal(size) + 1j * rng.standard_normal(size))


def make_check(harmonics=8, noise_gain=1.0):
    return ModelCheck(np.arange(harmonics, dtype=float), np.ones(harmonics, dtype=bool),
                      np.full(harmonics, noise_gain), np.zeros(harmonics), tolerance=0.15)


def test_on_a_right_model_the_statistic_is_exp1_and_nothing_is_reported():
    rng = np.random.default_rng(3)
    statistics, reported = [], 0
    for _ in range(400):
        check = make_check()
        for _ in range(10):
            table = complex_noise(rng, 4.0, 8)  # tables of any size, noise of variance 1
            check.add(complex_noise(rng, 1.0, 8), table, noise_variance=1.0)
        statistics.append(check.statistic)
        reported += bool(check.report())
    statistics = np.concatenate(statistics)
    assert abs(statistics.mean() - 1.0) < 0.05  # Exp(1): mean 1
    assert abs(np.mean(statistics > np.log(100.0)) - 0.01) < 0.004  # its tail
    assert reported <= 1  # at most 1e-3 per check, and the tolerance on top


def test_a_rig_off_the_model_is_measured_from_the_whole_table_and_reported():
    rng = np.random.default_rng(4)
    true_ratio = np.ones(8, dtype=complex)
    true_ratio[5] = 1.8 * np.exp(-1j * np.radians(40))
    true_ratio[0] = 0.75
    check = make_check()
    for _ in range(3):
        table = 30.0 * np.exp(2j * np.pi * rng.random(8))
        check.add((true_ratio - 1.0) * table + complex_noise(rng, 1.0, 8), table, noise_variance=1.0)
    assert np.allclose(check.ratio, true_ratio, atol=0.05)  # sd 1/30/sqrt(3) per part
    assert [item[0] for item in check.off()] == [0, 5]
    report = check.report()
    assert "mean gain x0.7" in report and "worst at 5.0 Hz: gain x1.7" in report and "-4" in report, report
    check.reset(3)  # the rig changed: the evidence is about another rig
    assert not check.report() and check.periods == 0

"""Continuous-time transfer-function fit (output error, ZOH) on synthetic data with known answers."""

from dataclasses import replace

import numpy as np
import pytest
from pulsatile_pump.core.identification import InsufficientExcitationError, UnstableFitError
from pulsatile_pump.core.identification.cramer_rao import dynamic_bound
from pulsatile_pump.core.identification.dynamic_fit import (
    Structure,
    block_means,
    check_fit,
    fit_structure,
    zoh_discretise,
)
from pulsatile_pump.core.identification.order_selection import select_order
from scipy import signal

RATE = 1000.0
PAPER_DEN = np.polymul([1.0, 2.932], [1.0, 2.6, 1580.0])
PAPER_NUM = np.array([4617.0])
TRUE = {"dc_gain": 4617.0 / (2.932 * 1580.0), "slow_pole_rad_s": 2.932,
        "resonance_hz": np.sqrt(1580.0) / (2 * np.pi), "damping": 2.6 / (2 * np.sqrt(1580.0))}


def step_input(base=76.0, amplitudes=(10.0, 20.0, 40.0), hold_s=1.5, lead_s=0.5):
    levels = [base]
    for a in amplitudes:
        levels += [base + a, base, base - a, base]
    holds = [lead_s] + [hold_s] * (len(levels) - 1)
    return np.concatenate([np.full(int(h * RATE), v) for v, h in zip(levels, holds, strict=True)])


def simulate(num, den, u, x0_counts=None):
    b, a, _ = signal.cont2discrete((num, den), 1.0 / RATE, method="zoh")
    b = np.squeeze(b)
    start = u[0] if x0_counts is None else x0_counts
    zi = signal.lfilter_zi(b, a) * start
    return signal.lfilter(b, a, u, zi=zi)[0]


def test_zoh_discretisation_matches_scipy_and_block_means_are_exact():
    b, a = zoh_discretise(PAPER_NUM, PAPER_DEN, 1.0 / RATE)
    b_ref, a_ref, _ = signal.cont2discrete((PAPER_NUM, PAPER_DEN), 1.0 / RATE, method="zoh")
    np.testing.assert_allclose(b, np.squeeze(b_ref), rtol=1e-7, atol=1e-18)
    np.testing.assert_allclose(a, a_ref, rtol=1e-12)
    u = np.repeat(np.random.default_rng(0).uniform(0, 100, 200), 25)
    x = signal.lfilter(b, a, u)
    b5, a5 = zoh_discretise(PAPER_NUM, PAPER_DEN, 1.0 / RATE, block=5)
    block_model = signal.lfilter(b5, a5, u[::5])
    np.testing.assert_allclose(block_model, block_means(x, 5), atol=1e-9 * np.max(np.abs(x)))


def test_third_order_fit_recovers_the_paper_plant_within_its_standard_errors():
    u = step_input()
    x_true = simulate(PAPER_NUM, PAPER_DEN, u)
    rng = np.random.default_rng(1)
    sigma = 0.8 + 0.01 * x_true  # heteroscedastic, as after the log inversion
    x = x_true + sigma * rng.standard_normal(u.size)
    fit = fit_structure(u, x, 1.0 / sigma, RATE, Structure(3, 0))
    for name, truth in TRUE.items():
        assert abs(fit.parameters[name] - truth) < 4.0 * fit.std_errors[name], name
    assert fit.residual_sum_squares / fit.samples == pytest.approx(1.0, abs=0.1)
    assert np.all(fit.poles.real < 0)


def test_naive_start_alone_converges_and_unknown_initial_conditions_are_handled():
    u = step_input()
    # the record starts in the middle of a transient from 20 counts below
    x_true = simulate(PAPER_NUM, PAPER_DEN, u, x0_counts=u[0] - 20.0)
    x = x_true + 0.5 * np.random.default_rng(2).standard_normal(u.size)
    fit = fit_structure(u, x, np.full(u.size, 2.0), RATE, Structure(3, 0), starts=("naive",))
    assert fit.parameters["slow_pole_rad_s"] == pytest.approx(TRUE["slow_pole_rad_s"], rel=0.02)
    assert fit.parameters["resonance_hz"] == pytest.approx(TRUE["resonance_hz"], rel=0.005)
    assert fit.parameters["damping"] == pytest.approx(TRUE["damping"], rel=0.1)


def test_order_selection_picks_the_true_orders():
    u = step_input()
    rng = np.random.default_rng(4)
    candidates = [(1, 0), (2, 0), (3, 0), (3, 1), (4, 0)]
    x3 = simulate(PAPER_NUM, PAPER_DEN, u) + 1.0 * rng.standard_normal(u.size)
    chosen3 = select_order(u, x3, np.ones(u.size), RATE, candidates).chosen
    assert chosen3.structure == Structure(3, 0)
    x1 = simulate([3.0], [1.0, 3.0], u) + 1.0 * rng.standard_normal(u.size)
    chosen1 = select_order(u, x1, np.ones(u.size), RATE, candidates).chosen
    assert chosen1.structure == Structure(1, 0)
    assert chosen1.parameters["slow_pole_rad_s"] == pytest.approx(3.0, rel=0.02)


def test_fit_with_a_zero_recovers_it():
    num = np.array([0.05, 1.0]) * 1580.0 * 2.932  # zero at -20 rad/s, DC gain 1
    u = step_input()
    x = simulate(num, PAPER_DEN, u) + 0.5 * np.random.default_rng(5).standard_normal(u.size)
    fit = fit_structure(u, x, np.full(u.size, 2.0), RATE, Structure(3, 1))
    zeros = np.roots(fit.numerator)
    assert zeros[0].real == pytest.approx(-20.0, rel=0.1)


def test_cramer_rao_bound_matches_the_fit_and_scales_with_the_noise():
    u = step_input()
    x_true = simulate(PAPER_NUM, PAPER_DEN, u) / TRUE["dc_gain"]
    sigma = 1.5
    x = x_true + sigma * np.random.default_rng(6).standard_normal(u.size)
    fit = fit_structure(u, x, np.full(u.size, 1.0 / sigma), RATE, Structure(3, 0))

    def slope(x_counts):  # a map with dQ/dx = 0.01 l/min per count everywhere
        return np.full_like(x_counts, 0.01)

    bound = dynamic_bound(u, RATE, PAPER_NUM, PAPER_DEN, slope, 0.01 * sigma)
    for name in TRUE:
        assert bound[name] == pytest.approx(fit.std_errors[name], rel=0.3), name
    doubled = dynamic_bound(u, RATE, PAPER_NUM, PAPER_DEN, slope, 0.02 * sigma)
    assert doubled["damping"] == pytest.approx(2.0 * bound["damping"], rel=1e-3)


def test_check_fit_refuses_unstable_and_poorly_determined_fits():
    u = step_input()
    x = simulate(PAPER_NUM, PAPER_DEN, u) + 0.5 * np.random.default_rng(7).standard_normal(u.size)
    fit = fit_structure(u, x, np.full(u.size, 2.0), RATE, Structure(3, 0))
    check_fit(fit, RATE, 0.25)  # a good fit passes
    unstable = replace(fit, denominator=np.polymul([1.0, -0.5], [1.0, 2.6, 1580.0]))
    with pytest.raises(UnstableFitError, match="unstable"):
        check_fit(unstable, RATE, 0.25)
    too_fast = replace(fit, denominator=np.polymul([1.0, 2.9], [1.0, 2 * 0.5 * 1e4, 1e8]))
    with pytest.raises(UnstableFitError, match="Nyquist"):
        check_fit(too_fast, RATE, 0.25)
    vague = replace(fit, std_errors={**fit.std_errors, "damping": 10 * fit.parameters["damping"]})
    with pytest.raises(InsufficientExcitationError, match="damping"):
        check_fit(vague, RATE, 0.25)


def test_whole_experiment_bound_adds_the_map_uncertainty_to_the_dc_gain_only():
    from pulsatile_pump.core.identification.cramer_rao import experiment_bound
    from pulsatile_pump.core.model import LogNonlinearity

    u = step_input()
    true_map = LogNonlinearity(0.6, 0.05, 1.0, 0.0)
    levels = np.array([12.75, 25.5, 38.25, 51.0, 76.5, 102.0, 140.25, 191.25, 255.0])
    samples = np.full(levels.size, 1000)
    whole = experiment_bound(levels, samples, u, RATE, PAPER_NUM, PAPER_DEN, true_map, 0.01)
    steps_only = dynamic_bound(u, RATE, PAPER_NUM, PAPER_DEN, true_map.slope, 0.01)
    assert whole["dc_gain"] > 1.02 * steps_only["dc_gain"]
    for name in ("slow_pole_rad_s", "resonance_hz", "damping"):
        assert whole[name] == pytest.approx(steps_only[name], rel=0.05)


def test_a_resonance_that_is_a_small_share_of_the_residual_is_still_chosen_by_bic():
    """At high noise the resonance explains well under 1 % of the residual, yet a likelihood gain
    far above BIC's penalty: a share-of-residual rule picks one pole, the criterion three."""
    u = step_input(amplitudes=(10.0, 20.0, 40.0) * 3)  # 40 s of steps
    rng = np.random.default_rng(11)
    x = simulate(PAPER_NUM, PAPER_DEN, u) + 20.0 * rng.standard_normal(u.size)
    selection = select_order(u, x, np.full(u.size, 1.0 / 20.0), RATE, [(1, 0), (3, 0)])
    one, three = sorted(selection.fits, key=lambda f: f.structure.poles)
    assert (one.residual_sum_squares - three.residual_sum_squares) < 0.01 * three.residual_sum_squares
    assert selection.chosen.structure == Structure(3, 0)
    assert selection.value(one) - selection.value(three) > selection.strong_evidence
    assert selection.f_test_p_value(one, three) < 1e-6
    assert "strong evidence" in selection.verdict()


def test_candidates_within_the_evidence_threshold_are_reported_as_not_told_apart():
    u = step_input()
    x = simulate(PAPER_NUM, PAPER_DEN, u) + 1.0 * np.random.default_rng(12).standard_normal(u.size)
    clear = select_order(u, x, np.ones(u.size), RATE, [(1, 0), (3, 0), (3, 1)])
    assert clear.chosen.structure == Structure(3, 0)
    assert all(f.structure == Structure(3, 1) for f in clear.not_told_apart)  # one zero more: BIC +~8
    vague = select_order(u, x, np.ones(u.size), RATE, [(1, 0), (3, 0), (3, 1)], strong_evidence=1e9)
    assert {f.structure for f in vague.not_told_apart} == {Structure(1, 0), Structure(3, 1)}
    assert "cannot tell it apart" in vague.verdict()
    rows = {row["structure"]: row for row in vague.table()}
    assert rows["3 poles, 0 zeros"]["difference"] == 0.0
    assert 0.0 <= rows["3 poles, 1 zeros"]["f_test_p_value"] <= 1.0


def test_correlation_time_is_one_for_white_residuals_and_counts_coloured_ones():
    from pulsatile_pump.core.identification.order_selection import correlation_time

    rng = np.random.default_rng(13)
    white = rng.standard_normal(20000)
    assert correlation_time(white) == pytest.approx(1.0, abs=0.05)
    rho = 0.5  # AR(1): integrated autocorrelation time (1 + rho) / (1 - rho) = 3
    coloured = signal.lfilter([1.0], [1.0, -rho], white)
    assert correlation_time(coloured) == pytest.approx(3.0, rel=0.1)


def test_a_known_sensor_filter_is_taken_out_of_the_fit():
    from pulsatile_pump.core.identification.sensor_model import sensor_filter
    from pulsatile_pump.core.sensor import SensorDynamics, SensorLine

    u = step_input()
    x_plant = simulate(PAPER_NUM, PAPER_DEN, u)
    sensor = SensorDynamics(cutoff_hz=10.0, order=2)  # the slowest Transonic setting
    line = SensorLine(sensor, RATE, x_plant[0])
    x = line.run(x_plant) + 0.5 * np.random.default_rng(14).standard_normal(u.size)
    seen = sensor_filter(sensor, RATE)
    known = fit_structure(u, x, np.full(u.size, 2.0), RATE, Structure(3, 0), sensor=seen)
    for name, truth in TRUE.items():
        assert abs(known.parameters[name] - truth) < 4.0 * known.std_errors[name], name
    unknown = fit_structure(u, x, np.full(u.size, 2.0), RATE, Structure(3, 0))
    assert abs(unknown.parameters["damping"] - TRUE["damping"]) > 10.0 * unknown.std_errors["damping"]

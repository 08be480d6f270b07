"""The warm-started bounded least squares gives BVLS's optimum (core/control/boxqp.py)."""

from __future__ import annotations

import numpy as np
import pytest
from pulsatile_pump.core.control.boxqp import box_least_squares
from scipy import linalg
from scipy.optimize import lsq_linear


def problem(seed: int, n: int = 50):
    """An upper-triangular factor as the learning step makes (Cholesky of J^T J + lam I)."""
    rng = np.random.default_rng(seed)
    jacobian = rng.standard_normal((4 * n, n)) @ np.diag(np.logspace(0, -3, n))
    normal = jacobian.T @ jacobian + 1e-6 * np.eye(n)
    factor = linalg.cholesky(normal, lower=False)
    rhs = rng.standard_normal(n) * 3.0
    low = -rng.uniform(0.0, 0.5, n)
    high = rng.uniform(0.0, 0.5, n)
    return factor, rhs, low, high


def cost(factor, rhs, x):
    residual = factor @ x - rhs
    return float(residual @ residual)


@pytest.mark.parametrize("seed", range(20))
def test_same_optimum_as_bvls_from_cold_and_from_a_wrong_warm_start(seed):
    factor, rhs, low, high = problem(seed)
    reference = lsq_linear(factor, rhs, bounds=(low, high), method="bvls", tol=1e-12).x
    cold = box_least_squares(factor, rhs, low, high)
    assert cold is not None
    assert np.all(cold >= low) and np.all(cold <= high)
    assert cost(factor, rhs, cold) <= cost(factor, rhs, reference) * (1 + 1e-9) + 1e-12
    np.testing.assert_allclose(cold, reference, atol=1e-6)
    rng = np.random.default_rng(seed + 100)
    wrong_low = rng.random(low.size) < 0.3
    wrong_high = ~wrong_low & (rng.random(low.size) < 0.3)
    warm = box_least_squares(factor, rhs, low, high, wrong_low, wrong_high)
    assert warm is not None
    np.testing.assert_allclose(warm, reference, atol=1e-6)


def test_unconstrained_optimum_inside_the_box_is_returned_as_is():
    factor, rhs, _, _ = problem(3, 12)
    free = linalg.solve_triangular(factor, rhs)
    wide = np.full(12, 10.0 * np.max(np.abs(free)) + 1.0)
    np.testing.assert_allclose(box_least_squares(factor, rhs, -wide, wide), free, rtol=1e-9, atol=1e-12)


def test_gives_up_after_max_changes_so_the_caller_can_fall_back():
    factor, rhs, low, high = problem(5)
    assert box_least_squares(factor, rhs, low, high, max_changes=1) is None

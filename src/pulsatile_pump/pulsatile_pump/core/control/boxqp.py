"""Bounded least squares on a small dense problem, warm-started from the last active set.

    minimise || R x - r ||^2   subject to   low <= x <= high

The learning step solves a few of these per period (50 coefficients). scipy's BVLS
(lsq_linear) is the reference and the fallback, but it solves each active-set change with an
SVD least squares on the free columns and restarts its active set from scratch: on a rig far
from the model, where 20-30 coefficients press against a limit, one solve took up to 20 ms
of the 10 ms an update may take. This is the same primal active-set method (Lawson-Hanson /
Stark-Parker, on the normal equations H = R^T R, g = R^T r) with one dense solve per change
and the previous period's active set as the start; the optimum is the same (the tests check
it against lsq_linear).
"""

from __future__ import annotations

import numpy as np


def box_least_squares(
    factor: np.ndarray,
    rhs: np.ndarray,
    low: np.ndarray,
    high: np.ndarray,
    at_low: np.ndarray | None = None,
    at_high: np.ndarray | None = None,
    max_changes: int | None = None,
) -> np.ndarray | None:
    """x minimising ||factor x - rhs|| within [low, high], or None if it did not finish.

    at_low / at_high: coefficients to start at a bound (the last solve's active set). None
    after max_changes active-set changes (default 4 n): the caller falls back to BVLS.
    """
    hessian = factor.T @ factor
    gradient_at_zero = factor.T @ rhs
    n = hessian.shape[0]
    lower_set = np.zeros(n, bool) if at_low is None else at_low.copy()
    upper_set = np.zeros(n, bool) if at_high is None else (at_high & ~lower_set)
    x = np.clip(np.zeros(n), low, high)
    x[lower_set], x[upper_set] = low[lower_set], high[upper_set]
    scale = 1.0 + float(np.max(np.abs(gradient_at_zero), initial=0.0))
    tolerance = 1e-10 * scale
    for _ in range(4 * n if max_changes is None else max_changes):
        free = ~(lower_set | upper_set)
        target = x.copy()
        if free.any():
            # the free rows' equations with the bound coefficients held (boolean indexing and
            # numpy's LAPACK solve: a third of the time of np.ix_ and scipy's Cholesky wrappers
            # at this size, where the call overhead is most of the cost; H_ff is a principal
            # block of a positive definite matrix, so the LU needs no pivoting care)
            rows = hessian[free]
            reduced = gradient_at_zero[free] - rows[:, ~free] @ x[~free]
            try:
                target[free] = np.linalg.solve(rows[:, free], reduced)
            except np.linalg.LinAlgError:
                return None
        inside = (target >= low - 1e-12) & (target <= high + 1e-12)
        if inside[free].all():
            x = np.clip(target, low, high)
            gradient = hessian @ x - gradient_at_zero  # of 0.5 x^T H x - g^T x
            release_low = lower_set & (gradient < -tolerance)
            release_high = upper_set & (gradient > tolerance)
            if not (release_low.any() or release_high.any()):
                return x
            # free the bound coefficient whose multiplier is most wrong (one at a time: keeps
            # the method finite; usually one release is all a warm start needs)
            violation = np.where(release_low, -gradient, 0.0) + np.where(release_high, gradient, 0.0)
            worst = int(np.argmax(violation))
            lower_set[worst] = upper_set[worst] = False
            continue
        # move from x towards the target until the first free coefficient meets a bound
        direction = target - x
        falling, rising = free & (direction < 0.0), free & (direction > 0.0)
        to_low = np.divide(low - x, direction, out=np.full(n, np.inf), where=falling)
        to_high = np.divide(high - x, direction, out=np.full(n, np.inf), where=rising)
        step = min(float(to_low.min()), float(to_high.min()), 1.0)
        x = np.clip(x + max(step, 0.0) * direction, low, high)
        lower_set |= free & (x <= low + 1e-12)
        upper_set |= free & (x >= high - 1e-12) & ~lower_set
    return None

"""Choice of the transfer function's structure by a statistical criterion.

Model of the data: the weighted residual of the right structure is zero-mean Gaussian noise of
one unknown variance (the weights 1/sigma_x make the log inversion's heteroscedastic noise
homoscedastic), possibly correlated over a few samples (a coloured sensor output, unmodelled
fast dynamics). Every candidate (poles, zeros) is fitted from several starts; the noise's
correlation is estimated once, from the residuals of the best-fitting candidate (the one
whose residual is closest to the noise alone), as an integrated autocorrelation time tau
(samples per independent one, 1 for white). Each candidate's BIC (or AIC) is computed for
n / tau independent samples, and the smallest wins. Nothing is decided by a share of the
residual: at a high noise level the resonance is a small share of the residual and yet a
large, significant likelihood gain.

What the data cannot decide is said: candidates whose criterion lies within
`strong_evidence` (6 for BIC: posterior odds below about 20:1, "strong" on Kass and
Raftery's scale) of the chosen one are listed as not told apart, and every nested pair gets
the F-test of the smaller against the larger (the residual variance of the larger,
n / tau - p degrees of freedom), whose p-value says how likely the larger one's gain is
from noise alone.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import stats

from .dynamic_fit import DynamicFit, Structure, fit_structure
from .errors import UnstableFitError
from .sensor_model import SensorFilter

MAX_CORRELATION_LAG = 50
"""Lags (fitted samples) over which the residual's autocorrelation is summed."""


def correlation_time(residuals: np.ndarray, max_lag: int = MAX_CORRELATION_LAG) -> float:
    """Integrated autocorrelation time 1 + 2 sum rho_k (samples), summed up to the first lag whose
    autocorrelation is not positive (Geyer's initial positive sequence, simplified); >= 1."""
    r = np.asarray(residuals, dtype=float) - float(np.mean(residuals))
    variance = float(r @ r)
    if r.size < 4 or variance <= 0.0:
        return 1.0
    total = 1.0
    for k in range(1, min(max_lag, r.size // 4) + 1):
        rho = float(r[k:] @ r[:-k]) / variance
        if rho <= 0.0:
            break
        total += 2.0 * rho
    return total


def nested(small: Structure, large: Structure) -> bool:
    """Whether `small` is a special case of `large` (fewer or equal poles and zeros, not equal)."""
    return small != large and small.poles <= large.poles and small.zeros <= large.zeros


@dataclass(frozen=True, eq=False)
class OrderSelection:
    """All candidate fits, the chosen one, and what the data can and cannot tell apart."""

    fits: tuple[DynamicFit, ...]
    failures: dict[str, str]
    chosen: DynamicFit
    criterion: str
    strong_evidence: float
    correlation_time: float

    def value(self, fit: DynamicFit) -> float:
        """The criterion of a candidate under the common noise model."""
        return fit.criterion(self.criterion, self.correlation_time)

    def f_test_p_value(self, small: DynamicFit, large: DynamicFit) -> float:
        """p-value of the F-test of `small` against the nested `large` (small: the larger is not needed)."""
        n = small.samples / self.correlation_time
        extra = large.n_free - small.n_free
        dof = n - large.n_free
        if extra <= 0 or dof <= 0:
            return float("nan")
        gain = max(small.residual_sum_squares - large.residual_sum_squares, 0.0)
        variance = large.residual_sum_squares / large.samples  # per fitted sample
        statistic = gain / extra / variance / self.correlation_time
        return float(stats.f.sf(statistic, extra, dof))

    @property
    def not_told_apart(self) -> list[DynamicFit]:
        """Other candidates whose criterion is within `strong_evidence` of the chosen one's."""
        best = self.value(self.chosen)
        return [f for f in self.fits if f is not self.chosen and self.value(f) - best < self.strong_evidence]

    def verdict(self) -> str:
        """One sentence for the report: chosen, and what the data cannot tell apart from it."""
        close = self.not_told_apart
        label = self.chosen.structure.label
        if not close:
            return (f"{label}: every other candidate's {self.criterion.upper()} is at least "
                    f"{self.strong_evidence:g} higher (strong evidence)")
        others = ", ".join(
            f"{f.structure.label} ({self.criterion.upper()} +{self.value(f) - self.value(self.chosen):.1f})"
            for f in close
        )
        return (f"{label}, but the data cannot tell it apart from {others}: "
                f"difference below {self.strong_evidence:g}; a longer or larger-step experiment decides")

    def table(self) -> list[dict[str, float | str]]:
        """One row per candidate, for reports: criterion difference to the chosen one and the
        F-test p-value of the smaller of the pair (chosen, candidate) when they are nested."""
        rows = []
        best = self.value(self.chosen)
        for fit in self.fits:
            if nested(fit.structure, self.chosen.structure):
                p_value = self.f_test_p_value(fit, self.chosen)
            elif nested(self.chosen.structure, fit.structure):
                p_value = self.f_test_p_value(self.chosen, fit)
            else:
                p_value = float("nan")
            rows.append({
                "structure": fit.structure.label,
                "parameters": fit.n_free,
                "rss": fit.residual_sum_squares,
                "rms_weighted": float(np.sqrt(fit.residual_sum_squares / fit.samples)),
                self.criterion: self.value(fit),
                "difference": self.value(fit) - best,
                "f_test_p_value": p_value,
                "fit_percent": fit.fit_percent,
                "chosen": "yes" if fit is self.chosen else "",
            })
        return rows


def select_order(
    u_counts: np.ndarray,
    x_counts: np.ndarray,
    weights: np.ndarray,
    rate_hz: float,
    candidates: list[tuple[int, int]],
    criterion: str = "bic",
    strong_evidence: float = 6.0,
    max_evaluations: int = 200,
    sensor: SensorFilter | None = None,
    free_timing: bool = False,
) -> OrderSelection:
    """Fit every candidate and choose by the criterion under a common noise model (module docstring);
    `free_timing`: each with the lining-up's start and rate (dynamic_fit.OutputErrorProblem)."""
    fits: list[DynamicFit] = []
    failures: dict[str, str] = {}
    for poles, zeros in sorted(set(candidates)):
        structure = Structure(poles, zeros)
        smaller = [f for f in fits if nested(f.structure, structure)]
        warm = min(smaller, key=lambda f: f.residual_sum_squares) if smaller else None
        try:
            fit = fit_structure(u_counts, x_counts, weights, rate_hz, structure, max_evaluations, warm=warm,
                                sensor=sensor, free_timing=free_timing)
        except (ValueError, np.linalg.LinAlgError) as exc:
            failures[structure.label] = str(exc)
            continue
        if not np.all(np.isfinite(fit.theta)) or not np.isfinite(fit.residual_sum_squares):
            failures[structure.label] = "non-finite parameters"
            continue
        fits.append(fit)
    if not fits:
        raise UnstableFitError(f"no candidate transfer function could be fitted: {failures}")
    closest_to_noise = min(fits, key=lambda f: f.residual_sum_squares)
    tau = correlation_time(closest_to_noise.weighted_residuals)
    chosen = min(fits, key=lambda f: (f.criterion(criterion, tau), f.n_free))
    return OrderSelection(tuple(fits), failures, chosen, criterion, strong_evidence, tau)

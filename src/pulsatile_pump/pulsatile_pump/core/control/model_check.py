"""Does the model predict the rig? A test on the model's own prediction errors (issue 12).

Statistical model, per harmonic h of the virtual flow x (the plant's output before the map, the
rfft bins of one period's metric-filtered rows): the model predicts each period it plays, from
the plant state it starts in. What it missed, taken back through the sensor's inverse and the
map's slope (x units), is

    d_h(k) = (g_h - 1) X_h(k) + v_h(k),   v ~ CN(0, R_h)  independent from period to period,

X_h(k) the played table's virtual flow as the model predicts it, g_h the rig's response over
the model's, R_h the sensor noise carried through the same chain plus the PWM rounding carried
through P. The model's hypothesis is g_h = 1 (d is noise). Over the n periods learned (one
controller's life: a refined or re-identified model starts a new check), the least-squares
estimate is delta^_h = sum conj(X) d / R / S_h with S_h = sum |X|^2 / R, complex
Gaussian around delta_h with variance 1/S_h. A real rig is never exactly its model, so the
hypothesis tested is the model within `mismatch_tolerance`, |delta_h| <= tol, against a model off
by more than that: on the boundary the radial error of delta^ is a real Gaussian of variance
1/(2 S_h), so a harmonic is reported where (|delta^_h| - tol) sqrt(2 S_h / s^2) exceeds the
quantile at significance / H (one-sided, Bonferroni over the H harmonics tested): the chance
that any is reported on a model within the tolerance is at most `significance` per period.
s^2 is the noise's scale from the fit's own residuals, pooled over the harmonics (the shape of
R from the chain, its level from the data; not below the chain's, s^2 >= 1):
s^2 = sum_h sum_k |d - delta^ X|^2 / R / (H (n - 1)) over n periods, so the quantile is
Student's t with 2 H (n - 1) degrees of freedom and nothing is reported from one period alone.
What the chain does not hold (a noise estimate biased low behind a slow flowmeter filter, the
dead band's crossings, a transient the model rings differently) then widens the test instead
of reading as a mismatch; so does a load step (a constant g no longer fits both sides of it),
where the evidence is not thrown away: resetting at the law's alarms left a wrong model, which
alarms nearly every period, with one or two periods of evidence and no report (resonance x0.7).
Only harmonics where the table stands above the noise are reported (`resolved`). Beside it,
the generalised likelihood ratio of g_h = 1, T_h = |delta^_h|^2 S_h (Exp(1)
under an exact model) and the joint 2 sum T_h (chi-square with 2H degrees of freedom).

Why not the law's g^: the law measures g from the steps it takes (u, the change of the table),
and where its prior is wide (a resonance the model misplaces, or none at all in a first-order
model) those steps are small, so g^'s Wald test against its posterior stayed silent for 30
periods on models 30 % and more off. The prediction error of the whole table X (not of its
changes) carries the mismatch at full size from the first learned period, whatever the prior.
"""

from __future__ import annotations

import numpy as np
from scipy import stats


class ModelCheck:
    """Accumulates the model's prediction errors per harmonic and tests g_h = 1 (module doc)."""

    def __init__(self, frequency_hz: np.ndarray, tested: np.ndarray, noise_gain: np.ndarray,
                 rounding_variance: np.ndarray, tolerance: float, significance: float = 1e-3):
        self.frequency_hz = np.asarray(frequency_hz, dtype=float)
        self.tested = np.asarray(tested, dtype=bool)  # the harmonics a user can act on
        self.noise_gain = np.asarray(noise_gain, dtype=float)  # R_h per unit sensor noise variance
        self.rounding_variance = np.asarray(rounding_variance, dtype=float)  # R_h of the PWM rounding
        self.tolerance = float(tolerance)
        self.significance = float(significance)
        self._harmonics = max(int(self.tested.sum()), 1)
        self.reset(0)

    def reset(self, period: int) -> None:
        """Forget the evidence (from `period` on the check is about another model or rig)."""
        size = self.frequency_hz.size
        self._cross = np.zeros(size, dtype=complex)  # sum conj(X) d / R
        self._power = np.zeros(size)  # sum |X|^2 / R
        self._table_power = np.zeros(size)  # sum |X|^2
        self._missed_power = np.zeros(size)  # sum |d|^2 / R
        self.since_period = int(period)
        self.periods = 0

    def variance(self, noise_variance: float) -> np.ndarray:
        """R_h of what the model missed (x bins) at this sensor noise variance per sample
        ((l/min)^2): the noise through the chain and the PWM rounding."""
        return np.maximum(noise_variance * self.noise_gain + self.rounding_variance, 1e-30)

    def add(self, missed_x: np.ndarray, table_x: np.ndarray, noise_variance: float) -> None:
        """One period: what the model missed and the played table's virtual flow (x bins), and
        the sensor noise variance per sample the period showed ((l/min)^2)."""
        variance = self.variance(noise_variance)
        table = np.asarray(table_x, dtype=complex)
        self._cross += np.conj(table) * np.asarray(missed_x, dtype=complex) / variance
        self._power += np.abs(table) ** 2 / variance
        self._table_power += np.abs(table) ** 2
        self._missed_power += np.abs(np.asarray(missed_x, dtype=complex)) ** 2 / variance
        self.periods += 1

    @property
    def ratio(self) -> np.ndarray:
        """g^_h = 1 + delta^_h: the rig's response over the model's from its prediction errors."""
        return 1.0 + self._cross / np.maximum(self._power, 1e-300)

    @property
    def statistic(self) -> np.ndarray:
        """T_h, Exp(1) per harmonic under the model."""
        return np.abs(self._cross) ** 2 / np.maximum(self._power, 1e-300)

    @property
    def resolved(self) -> np.ndarray:
        """Harmonics where the table stands above the noise (|X|^2 >= R on average over the
        periods). Below it the table has next to nothing there, the ratio says nothing a user
        can act on, and what the prediction error holds is mostly the map's error leaking from
        the large harmonics (a static nonlinearity of x spreads over its harmonics), not a
        response ratio: on a population rig whose table at 7 Hz stood at 1/7 of the noise, an
        identified model's 7 Hz error read as gain x8."""
        return self._power >= self.periods

    @property
    def noise_scale(self) -> float:
        """s^2: the noise's level over the chain's, from the fit's residuals (module doc)."""
        if self.periods < 2:
            return np.inf
        residual = (self._missed_power - self.statistic)[self.tested].sum()
        return max(1.0, float(residual) / (self._harmonics * (self.periods - 1)))

    @property
    def chi2(self) -> float:
        """2 sum T_h over the tested harmonics: chi-square with 2H degrees of freedom under the model."""
        return float(2.0 * self.statistic[self.tested].sum())

    def off(self) -> list[tuple[int, float, float]]:
        """Harmonics where the model is off the rig by more than the tolerance, significantly
        (module doc): (harmonic, gain ratio |g^|, phase deg)."""
        if self.periods < 2:
            return []
        ratio = self.ratio
        excess = (np.abs(ratio - 1.0) - self.tolerance) * np.sqrt(2.0 * self._power / self.noise_scale)
        quantile = stats.t.isf(self.significance / self._harmonics, 2 * self._harmonics * (self.periods - 1))
        flagged = self.tested & (excess > quantile) & self.resolved
        return [(int(h), float(np.abs(ratio[h])), float(np.degrees(np.angle(ratio[h]))))
                for h in np.flatnonzero(flagged)]

    @property
    def missed_power(self) -> np.ndarray:
        """sum over the periods of |(g^_h - 1) X_h|^2: how much of the flow (x units) the model's
        error at each harmonic missed, the size that matters to the user."""
        return np.abs(self.ratio - 1.0) ** 2 * self._table_power

    def report(self) -> str:
        """'' while the model predicts the rig; else what is off and the advice: the mean gain
        where it is off, and the harmonic where the model misses the most flow (not the largest
        ratio: where the table has next to nothing, a large ratio misses little)."""
        off = self.off()
        if not off:
            return ""
        missed = self.missed_power
        worst = max(off, key=lambda item: missed[item[0]])
        mean = next((item for item in off if item[0] == 0), None)
        parts = [f"model does not match the rig at {len(off)} harmonic(s) (its prediction errors over "
                 f"{self.periods} period(s))"]
        if mean is not None:
            parts.append(f"mean gain x{mean[1]:.2f}")
        if worst[0] != 0 or mean is None:
            parts.append(f"worst at {self.frequency_hz[worst[0]]:.1f} Hz: gain x{worst[1]:.2f}, "
                         f"phase {worst[2]:+.0f} deg")
        parts.append("learning uses the corrected response, re-identify the rig")
        return "; ".join(parts)

"""The ILC's learning law: a Kalman filter per harmonic of the period, with a change detector.

Statistical model, per harmonic h of the period (rfft bin of one period's relative error rows):

    theta_h(k+1) = theta_h(k) - (what the step removes on the rig)_h + w_h,  w ~ CN(0, Q_h)
    m_h(k)       = theta_h(k) + v_h,                                       v ~ CN(0, R_h)

theta is the error the table still has to remove, m this period's measurement of it (what the
model's full least-squares step would remove), v the sensor noise carried into the metric's
band (R from the 40-400 Hz band, where the pump passes nothing, through the exact chain of the
step), w a slow random walk (Q from `mean_drift_per_period` at the mean and
`shape_drift_per_period` elsewhere, relative). The Kalman gain K = P/(P + R) (P the prior
variance of theta) is ~1 while the error stands far above the noise and falls as 1/k while it
does not (the noise is averaged out); in steady state K_inf = P/(P + R) with
P = (Q + sqrt(Q^2 + 4 Q R))/2, and the noise left in the table is K_inf R (`steady_state_gain`).
P starts from the first learned period's moment estimate max(|m|^2 - R, 0) (empirical Bayes).

The rig's response over the model's, g_h, is a second state per harmonic of the virtual flow
(the plant's output before the map, where it acts harmonic by harmonic): prior CN(1, var) with
var the largest |g - 1|^2 over the model's stated parameter errors (`ratio_prior_variance`),
updated from the innovation nu = e - (g - g^) u + v, u the virtual-flow change of the step the
measured period played (`taken`; the last one taken unless the update lands late, below):
unbiased, as u was decided before e and v; an innovation larger than the uncertainty
explains is taken as noise of this regression (covariance matching). The caller
steps on the model corrected by g^ with var g |u|^2 in the cost; the law carries var g |u|^2
into the next prior of theta.

g has a second measurement each learned period, at full size (`observe_table`): what the model
missed of the whole played table, d = (g - 1) X + v (model_check.py; X the table's virtual flow as
the model predicts it from the state the period started in, v the sensor noise and the PWM
rounding through the same chain), taken before the period's innovation. The steps u are what
the law decides to remove, small where g is uncertain (a resonance the model misplaces, or
none at all in a first-order model), and g regressed on them alone wandered where the prior is
wide (x3-8 at -140 deg for a true x1.2 at 8 Hz, confidently: sd 1.2); X is the table itself.
Covariance matching there too: what the model misses that does not scale with X (the map's error
leaking over harmonics, the dead band, a transient it rings differently) widens this regression
instead of moving g^.

A change of the rig (a load step, a clamp, a swapped test section) shows as an innovation the
model does not expect: under it |nu_h|^2/(P_h + R_h) is Exp(1) per harmonic, so the detector
tests (a) their sum over the H harmonics, chi-square with 2H degrees of freedom, and (b) their
maximum (Bonferroni over H), each at half `false_alarm_per_period`. On detection every
harmonic's P is raised to its moment estimate max(|nu|^2 - R, P): harmonics the change moved
are relearned at a gain near 1, the others keep averaging, and nothing of the table from before
the change is held. The ratio's variance is raised the same way, to the moment estimate of the
change's size: the rig moved under a table that stayed, nu = -(g_new - g^) X + r with X the
whole table's virtual flow and r what the model allowed (P + R before the alarm), so
E|g_new - g^|^2 = (|nu|^2 - var r)/|X|^2 per harmonic (empirical Bayes, as for P), capped by
`change_prior_variance` (what a change may do: the default parameter errors, gain and resonance
+-30 %, damping x3). g^ stays where it was and the steps after the alarm measure it; its
uncertainty is as large as the change is, not the whole prior (which near a resonance kept the
steps at half the error or less for several periods) and not zero (a g^ re-measured from X and
held as certain could not be corrected: the per-harmonic model does not hold a change of the
map exactly).

A late update (D = update_delay_periods: the rig does not wait at the boundary, period k's
update lands D periods after k + 1): the period measured at update k was played with the table
decided D + 1 updates earlier, and the table the law steps from is the D steps taken since
ahead of it. The filter runs on the played table's error a (the caller's m is it moved on by
the steps in flight on the model, g = 1: a = m + I, I their sum), whose change from the last
measured period is the one step played in between:

    a(k+1) = a(k) - g u(k-D) + w,   nu = e - (g - g^) u(k-D) + v,

so the ratio is regressed on the step that was played (the step taken last is not in the
measurement yet: regressed on it, a period that repeated the table read as g = 1 for certain),
var g |u(k-D)|^2 enters
the next prior, and the change detector tests the same innovation. The error left to remove is
theta^ = a^ - g^ I: the steps in flight on the corrected model. Per harmonic, with full steps,
x(k+1) = (1 - rho) x(k-D) + r/g^, the recursion without a delay over D + 1 updates, which
contracts where |1 - rho| < 1 as it does without one; with the model's g = 1 for the steps in
flight (before) g^ x(k+1) + (1 - g^) x(k) + (g - 1) x(k-1) = r for D = 1, whose roots multiply
to (g - 1)/g: divergent wherever |g - 1| > |g| (near a resonance the model misplaces) even with
g^ = g. A period played and not learned from (`not_learned`) moves the tables on by a step of
zero; the innovation after it holds the two steps played since the last measured period,
regressed on their sum.

The prior of g: for a model a user wrote down, the settings' parameter errors (above); for an
identified one, what the identification knows (`identified_uncertainty`: three standard errors
of its estimates), which is 100-1000 times tighter near the resonance, so the law takes full
steps there from the start instead of measuring g on steps a few % of the error wide.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy import stats

from ..errors import require_range


def steady_state_gain(process_variance: float, noise_variance: float) -> tuple[float, float]:
    """(K_inf, P_inf): steady Kalman gain of a random walk seen in noise, and the variance left.

    P^- = (Q + sqrt(Q^2 + 4 Q R))/2 solves P^- = (1 - K) P^- + Q with K = P^-/(P^- + R);
    the posterior variance K R is the share of the noise the table keeps.
    """
    q, r = float(process_variance), float(noise_variance)
    prior = 0.5 * (q + np.sqrt(q * q + 4.0 * q * r))
    gain = prior / (prior + r) if prior + r > 0.0 else 1.0
    return gain, gain * r


PRIOR_RANGES: dict[str, tuple[float, float]] = {
    "model_uncertainty": (0.01, 2.0),
    "resonance_uncertainty": (0.0, 0.9),
    "damping_uncertainty": (1.0, 10.0),
}
"""The model's parameter errors the law's ratio prior is built from, and the range each may take
(the settings' check, identified_uncertainty's clip and the supervisor's ilc.* parameters)."""


@dataclass(frozen=True)
class LawSettings:
    """Tuning of the law (see module doc); every value is a property of the rig or a test level."""

    mean_drift_per_period: float = 2e-5  # rms change of the mean relative error per period
    shape_drift_per_period: float = 2e-5  # the same for each harmonic's amplitude
    false_alarm_per_period: float = 1e-3  # detector's chance to fire on pure noise
    model_uncertainty: float = 0.3  # prior rms error of the model's gain (relative)
    resonance_uncertainty: float = 0.3  # prior error of its resonance frequency (relative)
    damping_uncertainty: float = 3.0  # prior error of its damping (factor)
    mismatch_tolerance: float = 0.15  # |g - 1| reported as a model that does not match the rig

    def __post_init__(self) -> None:
        require_range("ilc.mean_drift_per_period", self.mean_drift_per_period, 0.0, 0.1)
        require_range("ilc.shape_drift_per_period", self.shape_drift_per_period, 0.0, 0.1)
        require_range("ilc.false_alarm_per_period", self.false_alarm_per_period, 1e-9, 0.5,
                      low_open=False)
        for name, (low, high) in PRIOR_RANGES.items():
            require_range(f"ilc.{name}", getattr(self, name), low, high)
        require_range("ilc.mismatch_tolerance", self.mismatch_tolerance, 0.01, 1.0)


IDENTIFIED_STANDARD_ERRORS = 3.0  # an identified parameter's prior error: this many standard errors


def identified_uncertainty(parameters: dict[str, float], std_errors: dict[str, float]) -> dict[str, float]:
    """The law's parameter errors (model_uncertainty, resonance_uncertainty, damping_uncertainty)
    from an identification's estimates and standard errors (`identify_rig(...).report`).

    The defaults (gain +-30 %, resonance +-30 %, damping x3) stand for a model a user wrote
    down; an identified model is known to its standard errors, and a prior 1000 times wider
    than that kept the steps near its resonance at a few % of the error for dozens of periods
    (c = conj(g^)/(|g^|^2 + var g) with var g up to 1300 on an 11 Hz, damping 0.03 rig whose
    identified shape was right to 0.1 %) and let g^ wander there on tiny steps. Each error is
    IDENTIFIED_STANDARD_ERRORS of the estimate's (relative; damping as a factor), within the
    settings' ranges. A structure without a resonance keeps the prior that
    holds any resonance (`ratio_prior_variance`).
    """
    k = IDENTIFIED_STANDARD_ERRORS

    def relative(name: str) -> float:
        value, error = abs(parameters.get(name, 0.0)), std_errors.get(name, np.inf)
        return float(k * error / value) if value > 0.0 and np.isfinite(error) else np.inf

    estimate = {"model_uncertainty": relative("dc_gain"), "resonance_uncertainty": relative("resonance_hz"),
                "damping_uncertainty": np.exp(relative("damping"))}
    return {name: float(np.clip(estimate[name], *PRIOR_RANGES[name])) for name in PRIOR_RANGES}


UNMODELLED_RESONANCE_HZ = (3.0, 15.0)  # where a rig's resonance may be (issue 12's range)
UNMODELLED_DAMPING = (0.02, 0.1, 0.3)


def ratio_prior_variance(model, frequency_hz: np.ndarray, settings: LawSettings) -> np.ndarray:
    """Prior variance of g_h = rig/model response per harmonic, from the model's parameter errors.

    The largest |g - 1|^2 over the rigs the model may stand for: the gain off by
    +-model_uncertainty, the resonance frequency by +-resonance_uncertainty and its damping by a
    factor up to damping_uncertainty (a grid over the three, each pole pair moved, the DC gain
    kept by the resonance's moves). The largest, not the mean: the step c = conj(g^)/(|g^|^2 +
    var g) contracts for every rig within about one prior deviation, so the prior must reach
    the farthest rig the ranges allow. Near the resonance it is large (a 30 % shift turns the
    phase there), so the law takes small steps there until it has measured the rig's response.
    """
    frequency = np.asarray(frequency_hz, dtype=float)
    s = 2j * np.pi * frequency
    base = np.polyval(model.numerator, s) / np.polyval(model.denominator, s)
    poles = model.poles
    pairs = np.abs(poles.imag) > 1e-9
    if not np.any(pairs):
        # a model without a resonance (a first-order fit) may miss one anywhere in the rigs'
        # range: the prior holds the model times every such resonance
        deviations = []
        for resonance_hz in np.geomspace(*UNMODELLED_RESONANCE_HZ, 9):
            wn = 2 * np.pi * resonance_hz
            for damping in UNMODELLED_DAMPING:
                extra = wn * wn / (s * s + 2 * damping * wn * s + wn * wn)
                for gain in (1.0 - settings.model_uncertainty, 1.0 + settings.model_uncertainty):
                    deviations.append(np.abs(gain * extra - 1.0) ** 2)
        return np.max(deviations, axis=0)
    dc = np.real(np.poly(poles))[-1]
    deviations = []
    r, d = settings.resonance_uncertainty, settings.damping_uncertainty
    for gain in (1.0 - settings.model_uncertainty, 1.0 + settings.model_uncertainty):
        for shift in (1.0 - r, 1.0, 1.0 + r):
            for damping in (1.0 / d, 1.0, d):
                moved = poles.copy()
                wn = np.abs(moved[pairs])
                zeta = np.clip(-moved[pairs].real / wn * damping, 1e-4, 0.999)
                wn = wn * shift
                moved[pairs] = -zeta * wn + 1j * np.sign(moved[pairs].imag) * wn * np.sqrt(1 - zeta**2)
                denominator = np.real(np.poly(moved))
                numerator = gain * np.asarray(model.numerator) * denominator[-1] / dc
                response = np.polyval(numerator, s) / np.polyval(denominator, s)
                deviations.append(np.abs(response / base - 1.0) ** 2)
    return np.max(deviations, axis=0)


def _same_bins(bins: np.ndarray) -> np.ndarray:
    """x and flow bins alike (no map between them): the default of `step`'s maps."""
    return bins


class HarmonicLearningLaw:
    """Per-harmonic Kalman filter on the removable error and on the rig/model ratio, change detector."""

    def __init__(self, bins: int, samples: int, settings: LawSettings | None = None,
                 ratio_prior_variance: np.ndarray | None = None, counts_per_relative: float = 1.0,
                 change_prior_variance: np.ndarray | None = None, delay_periods: int = 0):
        self.settings = s = settings or LawSettings()
        self.bins = int(bins)
        self.samples = int(samples)
        self.process = np.full(self.bins, (0.5 * samples * s.shape_drift_per_period) ** 2)
        self.process[0] = (samples * s.mean_drift_per_period) ** 2
        self.process *= counts_per_relative**2  # drift given as relative error, the state in counts
        self.prior: np.ndarray | None = None  # P^- per harmonic (None: nothing seen yet)
        self.prior_mean = np.zeros(self.bins, dtype=complex)  # theta^- (what the model expects)
        alpha = 0.5 * s.false_alarm_per_period
        self._sum_threshold = float(stats.chi2.isf(alpha, 2 * self.bins))
        self._max_threshold = float(np.log(self.bins / alpha))  # Exp(1) tail, Bonferroni
        self.changes_detected = 0
        self.last_statistic = 0.0
        self.last_gain = np.ones(self.bins)
        self.last_measured = np.zeros(self.bins, dtype=complex)
        self.ratio = np.ones(self.bins, dtype=complex)  # g^: the rig's response over the model's
        if ratio_prior_variance is None:
            ratio_prior_variance = np.full(self.bins, s.model_uncertainty**2)
        self.ratio_prior_variance = np.asarray(ratio_prior_variance, dtype=float)
        self.ratio_variance = self.ratio_prior_variance.copy()
        # how far a change of the rig may move g (the cap of its moment estimate after an alarm)
        self.change_prior_variance = (self.ratio_prior_variance.copy() if change_prior_variance is None
                                      else np.asarray(change_prior_variance, dtype=float))
        # the x-steps taken, oldest first: with the update landing D periods late the period
        # measured next was played with the table of D + 1 updates ago, so the step it shows
        # (the one paired with its innovation) is the oldest of D + 1, the D after it in flight
        self.delay_periods = int(delay_periods)
        self._steps: deque[np.ndarray] = deque(maxlen=self.delay_periods + 1)
        self._to_flow: Callable[[np.ndarray], np.ndarray] = _same_bins
        # the x-steps played between the last measured period and the next (summed: after a
        # period not learned, two), the u the next innovation is regressed on; None: none yet
        self._played: np.ndarray | None = None

    @property
    def _last_step(self) -> np.ndarray | None:
        """u: the x-step the next measured period shows (played with it, not the one before), or
        None while no table the law decided has been played."""
        return self._steps[0] if len(self._steps) == self._steps.maxlen else None

    def _in_flight(self) -> np.ndarray:
        """The x-steps taken after the table of the measured period was played (summed): the
        table the law steps from is that much ahead of the one measured."""
        flight = list(self._steps)[-self.delay_periods:] if self.delay_periods else []
        return np.sum(flight, axis=0) if flight else np.zeros(self.bins, dtype=complex)

    def rescale_steps(self, factor: np.ndarray) -> None:
        """The same coefficients' x-steps on another model (x bins times new/old response)."""
        self._steps = deque((step * factor for step in self._steps), maxlen=self._steps.maxlen)
        if self._played is not None:
            self._played = self._played * factor

    def detect_change(self, innovation: np.ndarray, variance: np.ndarray) -> bool:
        """Chi-square and max test on the normalised innovation; True: the rig changed."""
        normalised = np.abs(innovation) ** 2 / variance
        self.last_statistic = float(2.0 * normalised.sum())
        return bool(self.last_statistic > self._sum_threshold or normalised.max() > self._max_threshold)

    def step(
        self,
        measured: np.ndarray,
        noise: np.ndarray,
        to_virtual: Callable[[np.ndarray], np.ndarray] | None = None,
        to_flow: Callable[[np.ndarray], np.ndarray] | None = None,
        virtual_scale: float = 1.0,
        table_virtual: np.ndarray | None = None,
    ) -> np.ndarray:
        """This period's removable error m and noise R_h (rfft bins) -> theta^, the error to remove.

        theta lives where the cost does (the relative flow error), g where the plant acts
        harmonic by harmonic (the virtual flow x, before the map): to_virtual / to_flow map
        band bins between the two (identity by default), virtual_scale^2 is the mean square of
        the map's slope over the reference (relative error per count). The caller takes the
        step that removes theta^ on the corrected model under the uncertainty of g
        (`ratio`, `ratio_variance`) and reports it with `taken`. table_virtual: the x bins of
        the table whose error m is; on an alarm var g is the change's moment estimate through it
        (`_change_variance`).
        """
        to_virtual = to_virtual or _same_bins
        to_flow = to_flow or _same_bins
        self._to_flow = to_flow
        # with a late update the caller's m is the played table's error moved on by the steps in
        # flight on the model (g = 1); the filter runs on the played table's error a = m + I,
        # whose change from the period before is the one step played in between
        in_flight = self._in_flight()
        m = np.asarray(measured, dtype=complex) + (to_flow(in_flight) if self.delay_periods else 0.0)
        if table_virtual is not None:
            table_virtual = np.asarray(table_virtual, dtype=complex) - in_flight
        noise = np.maximum(np.asarray(noise, dtype=float), 1e-30)
        if self.prior is None:
            self.prior = np.maximum(np.abs(m) ** 2 - noise, 0.0)
        innovation = m - self.prior_mean
        played, self._played = self._played, None
        if played is not None:
            change = self._update_ratio(to_virtual(innovation), noise / virtual_scale**2, played)
            self.prior_mean = self.prior_mean - to_flow(change)
            self.prior = (self._posterior + self.process
                          + virtual_scale**2 * self.ratio_variance * np.abs(played) ** 2)
            innovation = m - self.prior_mean
        if self.detect_change(innovation, self.prior + noise):
            self.changes_detected += 1
            explained = self.prior + noise  # theta's uncertainty and the noise, before the change
            self.prior = np.maximum(self.prior, np.abs(innovation) ** 2 - noise)
            self.ratio_variance = np.maximum(self.ratio_variance, self._change_variance(
                to_virtual(innovation), explained / virtual_scale**2, table_virtual))
        gain = self.prior / (self.prior + noise)
        estimate = self.prior_mean + gain * innovation  # posterior a^ (theta^ without a delay)
        self._estimate, self._posterior = estimate, (1.0 - gain) * self.prior
        self._virtual_scale = virtual_scale
        self.last_gain = gain
        self.last_measured = m
        if not self.delay_periods:
            return estimate
        # theta^: the table stepped from is the played one plus the steps in flight, on the
        # corrected model (the g^ just measured, not the model's g = 1)
        return estimate - to_flow(self.ratio * in_flight)

    def taken(self, removed: np.ndarray, virtual_step: np.ndarray) -> None:
        """The step the table took: what the corrected model says it removes (flow bins) and
        its change of the virtual flow (x bins, the part g multiplies).

        Next period: theta - (what the rig removes) + w; the model expects theta^ - removed,
        with var g |x step|^2 more (in flow units); the innovation then measures only what the
        model does not know. With a late update (delay_periods D) the next measured period
        plays the step of D updates ago, not this one: it is that step the prediction takes
        off, on the corrected model (g^ u in flow bins).
        """
        self._steps.append(np.asarray(virtual_step, dtype=complex))
        self.prior_mean, self.prior = self._estimate, self._posterior
        self._advance(np.asarray(removed, dtype=complex) if not self.delay_periods else None)

    def not_learned(self) -> None:
        """A period was played and not learned from: the table moved on by a step of zero, and
        the next measured period shows the two steps played since the last one measured (one
        g per harmonic: regressed on their sum). Without a delay the next period plays the
        same table as the skipped one: nothing to do."""
        if self.prior is None or not self.delay_periods:
            return
        self._steps.append(np.zeros(self.bins, dtype=complex))
        self._advance(None)

    def _advance(self, removed: np.ndarray | None) -> None:
        """Predict the next measured period's error: minus what its played step removes on the
        corrected model (removed, else g^ u in flow bins), var g |u|^2 more."""
        u = self._last_step
        if u is None:
            self.prior = self.prior + self.process
            return
        self._played = u if self._played is None else self._played + u
        self.prior_mean = self.prior_mean - (removed if removed is not None
                                             else self._to_flow(self.ratio * u))
        self.prior = (self.prior + self.process
                      + self._virtual_scale**2 * self.ratio_variance * np.abs(u) ** 2)

    def observe_table(self, missed: np.ndarray, table: np.ndarray, variance: np.ndarray) -> None:
        """Kalman update of g from what the model missed of the whole played table (x bins).

        d_h = (g_h - 1) X_h + v_h (model_check.py: the model's prediction of the period from the
        state it started in against the measurement through the sensor's inverse and the map's
        slope; X_h the played table's virtual flow as the model predicts it, v the sensor noise
        and the PWM rounding through the same chain, `variance`). X is the whole table, not its
        change: where the prior is wide (a resonance the model misplaces) the steps are small
        and g regressed on them alone wandered far (x3-8 at -140 deg for a true x1.2 at 8 Hz,
        and a sd of 1.2 that held it there), while X measures g at full size from the first
        learned period. What the model misses that does not scale with X (the map's error
        leaking over harmonics, the dead band, a transient it rings differently) is taken as
        noise of this regression where it exceeds what g's uncertainty and v explain
        (covariance matching, as for the steps). The prediction of the next measured period is
        moved by what the new g^ says the step played did (as `_update_ratio` does).
        """
        table = np.asarray(table, dtype=complex)
        residual = np.asarray(missed, dtype=complex) - (self.ratio - 1.0) * table
        old_ratio, old_variance = self.ratio, self.ratio_variance
        power = np.abs(table) ** 2
        noise = np.maximum(np.maximum(np.asarray(variance, dtype=float), 1e-30),
                           np.abs(residual) ** 2 - power * old_variance)
        gain = old_variance * np.conj(table) / (power * old_variance + noise)
        self.ratio = old_ratio + gain * residual
        self.ratio_variance = old_variance * noise / (power * old_variance + noise)
        if self._played is not None and self.prior is not None:
            self.prior_mean = self.prior_mean - self._to_flow((self.ratio - old_ratio) * self._played)

    def step_factor(self) -> np.ndarray:
        """c_h = conj(g^)/(|g^|^2 + var g): per harmonic, the step that minimises the expected
        squared error left over the uncertainty of g (what the penalised step does jointly)."""
        return np.conj(self.ratio) / (np.abs(self.ratio) ** 2 + self.ratio_variance)

    def _update_ratio(self, innovation: np.ndarray, noise: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Kalman update of g from the innovation (in x): nu = e - (g - g^) u + v.

        e (the last estimate's error, variance its posterior) and v (noise) are independent of
        u, which was decided before either: an unbiased regression of nu on -u. Returns
        (g^new - g^old) u: what the new g^ says the step played did beyond the old prediction.
        """
        old_ratio, old_variance = self.ratio, self.ratio_variance
        residual = (self._posterior + self.process) / self._virtual_scale**2 + noise
        power = np.abs(u) ** 2
        # an innovation larger than g's uncertainty and the noise can explain holds something
        # the per-harmonic model does not (saturation, the map, another harmonic's step): its
        # excess is taken as noise of this regression (covariance matching), so one odd
        # period does not make g^ certain of a wrong value
        residual = np.maximum(residual, np.abs(innovation) ** 2 - power * old_variance)
        gain = old_variance * np.conj(-u) / (power * old_variance + residual)
        self.ratio = old_ratio + gain * innovation
        self.ratio_variance = old_variance * residual / (power * old_variance + residual)
        return (self.ratio - old_ratio) * u

    def _change_variance(self, innovation: np.ndarray, explained: np.ndarray,
                         table: np.ndarray | None) -> np.ndarray:
        """After an alarm: var g from the change's size, its moment estimate (empirical Bayes).

        The rig moved under the table: nu = -(g_new - g^) X + r, X the whole table's virtual
        flow (x bins), r what the model already allowed (theta's variance and the noise). So
        E|g_new - g^|^2 = (E|nu|^2 - var r)/|X|^2: the change of the ratio is as large as the
        innovation says, not as the model's whole prior (which near a resonance stands for a
        30 % shift and kept the steps at half the error or less for several periods), and not
        zero (a re-measured g^ held as certain could not be corrected by the steps that follow:
        the per-harmonic model does not hold the map's change exactly). g^ itself is left where
        it was; the steps after the alarm measure it (`_update_ratio`). Capped at
        change_prior_variance, what a change may do (where X is small the moment says nothing).
        Without X: that cap.
        """
        if table is None:
            return self.change_prior_variance
        power = np.maximum(np.abs(np.asarray(table, dtype=complex)) ** 2, 1e-30)
        moment = np.maximum(np.abs(innovation) ** 2 - explained, 0.0) / power
        return np.minimum(moment, self.change_prior_variance)

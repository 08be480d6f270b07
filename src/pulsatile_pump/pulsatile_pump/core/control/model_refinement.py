"""The model kept current from the learning's own data: the rig/model ratios -> a refined P(s).

What the learning law measures (learning_law.HarmonicLearningLaw): per harmonic h of the
period, at f_h = h / T, the rig's response over the model's, g_h (the virtual flow, before the
map), as a posterior CN(g^_h, v_h). Taken as independent complex Gaussians, that is data for a
stated model of the rig:

    g_h = P_theta(f_h) / P(f_h) + e_h,   e_h ~ CN(0, v_h)

P_theta is the model's P(s) with its poles moved and its gain scaled, theta = (ln gain factor;
per real pole ln of its rate; per complex pair ln of its natural frequency and ln of its
damping); zeros and structure are kept. theta = 0 is the model as it is. The gain factor is
P's DC gain times the map's mean slope over the model's (to periodic data they are one number:
every harmonic of the flow passes both), and goes into P's numerator; the map's shape is kept.

Fit: weighted least squares, S(theta) = 2 sum_h |g^_h - P_theta/P|^2 / v_h, which is
chi-square with 2H - p degrees of freedom at the true theta. Adopted only when the likelihood
ratio D = S(0) - S(theta^) exceeds the chi-square(p) quantile at `significance` (1e-3 by
default): the data say the rig is not the model, beyond the learning's noise; and only when
the refined model explains them, S(theta^) within its chi-square(2H - p) quantile at the same
level (ratios the family cannot explain are not a model of the rig). The parameters'
covariance is (J'J)^-1 of the whitened residuals, inflated by S(theta^)/(2H - p) when that
exceeds 1 (the family does not hold the rig exactly: the misfit counts as noise), so the
stated standard errors cover a rig that is not of the model's structure.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from scipy import optimize, stats

from ..errors import PumpConfigError, require_range
from ..model import PumpModel

MIN_RATIO_VARIANCE = 1e-12  # a ratio the law is certain of still weighs finitely


@dataclass(frozen=True)
class RefinementSettings:
    """significance: false-adoption chance per test when the model is right (a test per period)."""

    significance: float = 1e-3
    max_log_change: float = 1.5  # |ln factor| of any parameter (x4.5): beyond, the data lie

    def __post_init__(self) -> None:
        require_range("model_refinement.significance", self.significance, 1e-12, 0.5)
        require_range("model_refinement.max_log_change", self.max_log_change, 0.01, 5.0)


@dataclass(frozen=True)
class PoleParameters:
    """The physical parameters of P the refinement moves: DC gain, poles as rate or (wn, zeta)."""

    dc_gain: float
    real_poles_rad_s: tuple[float, ...]
    resonances_hz: tuple[float, ...]
    dampings: tuple[float, ...]

    @classmethod
    def of(cls, model: PumpModel) -> PoleParameters:
        poles = model.poles
        real = tuple(sorted(float(-p.real) for p in poles if abs(p.imag) <= 1e-9))
        upper = sorted((p for p in poles if p.imag > 1e-9), key=lambda p: abs(p))
        return cls(model.dc_gain, real, tuple(float(abs(p) / (2 * np.pi)) for p in upper),
                   tuple(float(-p.real / abs(p)) for p in upper))

    def names(self) -> list[str]:
        names = ["gain"]
        names += [f"pole_{i}_rad_s" for i in range(len(self.real_poles_rad_s))]
        for i in range(len(self.resonances_hz)):
            names += [f"resonance_{i}_hz", f"damping_{i}"]
        return names

    def values(self) -> np.ndarray:
        values = [self.dc_gain, *self.real_poles_rad_s]
        for wn, zeta in zip(self.resonances_hz, self.dampings, strict=True):
            values += [wn, zeta]
        return np.asarray(values, dtype=float)

    def moved(self, log_factors: np.ndarray) -> PoleParameters:
        """These parameters with each multiplied by exp(log factor) (theta's order of names())."""
        factors = np.exp(np.asarray(log_factors, dtype=float))
        real_count = len(self.real_poles_rad_s)
        real = tuple(p * f for p, f in zip(self.real_poles_rad_s, factors[1:1 + real_count], strict=True))
        pairs = factors[1 + real_count:].reshape(-1, 2)
        return PoleParameters(
            self.dc_gain * factors[0], real,
            tuple(w * f[0] for w, f in zip(self.resonances_hz, pairs, strict=True)),
            tuple(min(z * f[1], 0.999) for z, f in zip(self.dampings, pairs, strict=True)),
        )

    def denominator(self) -> np.ndarray:
        poly = np.array([1.0])
        for rate in self.real_poles_rad_s:
            poly = np.polymul(poly, [1.0, rate])
        for hz, zeta in zip(self.resonances_hz, self.dampings, strict=True):
            wn = 2 * np.pi * hz
            poly = np.polymul(poly, [1.0, 2 * zeta * wn, wn * wn])
        return poly


def moved_model(model: PumpModel, log_factors: np.ndarray, name: str | None = None) -> PumpModel:
    """The model with P's poles and gain moved by theta (zeros kept, DC gain set by theta[0])."""
    base = PoleParameters.of(model)
    target = base.moved(log_factors)
    denominator = target.denominator() * model.denominator[0]
    numerator = np.asarray(model.numerator, dtype=float)
    scale = target.dc_gain * np.polyval(denominator, 0.0) / np.polyval(numerator, 0.0)
    return replace(model, numerator=tuple(float(v) for v in numerator * scale),
                   denominator=tuple(float(v) for v in denominator), name=name or model.name)


def model_ratio(model: PumpModel, log_factors: np.ndarray, frequency_hz: np.ndarray) -> np.ndarray:
    """P_theta(f) / P(f): the ratio the law would measure if the rig were the moved model.

    The zeros are shared, so it is exp(theta_0) (D(s)/D(0)) / (D_theta(s)/D_theta(0)) (no model
    is built: the fit evaluates it a few hundred times per test).
    """
    return _ratio(PoleParameters.of(model), log_factors, 2j * np.pi * np.asarray(frequency_hz, dtype=float))


def _ratio(base: PoleParameters, log_factors: np.ndarray, s: np.ndarray) -> np.ndarray:
    target = base.moved(log_factors)
    old, new = base.denominator(), target.denominator()
    return (target.dc_gain / base.dc_gain) * (np.polyval(old, s) / old[-1]) / (np.polyval(new, s) / new[-1])


@dataclass(frozen=True)
class Refinement:
    """One test of the model against the ratios: the fit, its uncertainty, and the decision."""

    model: PumpModel  # the refined model (the given one when not adopted)
    adopted: bool
    statistic: float  # D = S(0) - S(theta^), chi-square(p) under "the model is right"
    threshold: float  # its quantile at the significance
    misfit: float  # S(theta^) / (2H - p): 1 when the family holds the rig
    names: tuple[str, ...]
    before: tuple[float, ...]
    after: tuple[float, ...]
    standard_errors: tuple[float, ...]  # of `after`, same units
    log_factors: np.ndarray = field(repr=False)
    log_covariance: np.ndarray = field(repr=False)

    def changes(self) -> str:
        """What moved, with its standard error (what the `model` topic says)."""
        parts = []
        rows = zip(self.names, self.before, self.after, self.standard_errors, strict=True)
        for name, old, new, error in rows:
            parts.append(f"{name} {old:.4g} -> {new:.4g} +- {error:.2g}")
        verdict = "adopted" if self.adopted else "kept"
        return (f"{verdict} (likelihood ratio {self.statistic:.1f}, threshold {self.threshold:.1f}, "
                f"misfit {self.misfit:.2f}): " + ", ".join(parts))

    def ratio_variance(self, frequency_hz: np.ndarray) -> np.ndarray:
        """E|P_true/P_refined - 1|^2 at any frequency, from the parameters' covariance.

        What a controller built on the refined model may take as the prior variance of its
        rig/model ratio at harmonics it has not measured (another heart rate, another waveform).
        """
        frequency = np.asarray(frequency_hz, dtype=float)
        base = self.model
        zero = np.zeros(self.log_factors.size)
        jac = _ratio_jacobian(base, zero, frequency)  # d(P_theta/P_refined)/d theta at theta^
        return np.real(np.einsum("fi,ij,fj->f", jac, self.log_covariance, np.conj(jac)))

    def as_dict(self) -> dict[str, object]:
        return {
            "adopted": self.adopted, "likelihood_ratio": self.statistic, "threshold": self.threshold,
            "misfit": self.misfit,
            **{f"{n}.before": b for n, b in zip(self.names, self.before, strict=True)},
            **{f"{n}.after": a for n, a in zip(self.names, self.after, strict=True)},
            **{f"{n}.stderr": e for n, e in zip(self.names, self.standard_errors, strict=True)},
        }


def _ratio_jacobian(model: PumpModel, log_factors: np.ndarray, frequency_hz: np.ndarray) -> np.ndarray:
    """d (P_theta / P) / d theta, complex (frequencies x parameters), central differences."""
    step = 1e-6
    columns = []
    for i in range(log_factors.size):
        delta = np.zeros(log_factors.size)
        delta[i] = step
        columns.append((model_ratio(model, log_factors + delta, frequency_hz)
                        - model_ratio(model, log_factors - delta, frequency_hz)) / (2 * step))
    return np.stack(columns, axis=1)


def refine_model(
    model: PumpModel,
    frequency_hz: np.ndarray,
    ratio: np.ndarray,
    ratio_variance: np.ndarray,
    settings: RefinementSettings | None = None,
    gain_factor: float | None = None,
) -> Refinement:
    """Fit P_theta to the measured ratios and test it against the model (see module doc).

    gain_factor: the gain measured otherwise (the mean flow the learned table gives on the rig
    over the model's, `mean_gain_factor`); then theta_0 is fixed to its log and only the poles
    are fitted to the ratios (p one fewer).
    """
    settings = settings or RefinementSettings()
    frequency = np.asarray(frequency_hz, dtype=float)
    g = np.asarray(ratio, dtype=complex)
    variance = np.maximum(np.asarray(ratio_variance, dtype=float), MIN_RATIO_VARIANCE)
    if not (frequency.shape == g.shape == variance.shape) or frequency.ndim != 1:
        raise PumpConfigError("ratio", f"shapes {frequency.shape}, {g.shape}, {variance.shape}",
                              "one frequency, ratio and variance per harmonic")
    base = PoleParameters.of(model)
    count = len(base.names())
    if 2 * frequency.size <= count:
        raise PumpConfigError("ratio", f"{frequency.size} harmonics", f"more than {count // 2 + 1}")
    weight = np.sqrt(2.0 / variance)
    s = 2j * np.pi * frequency

    fixed = gain_factor is not None
    if fixed:
        require_range("gain_factor", gain_factor, 0.0, low_open=True)
    first = 1 if fixed else 0
    theta = np.zeros(count)
    if fixed:
        theta[0] = np.log(gain_factor)

    def full(free: np.ndarray) -> np.ndarray:
        return np.concatenate([theta[:first], free])

    def residual(free: np.ndarray) -> np.ndarray:
        difference = (g - _ratio(base, full(free), s)) * weight
        return np.concatenate([difference.real, difference.imag])

    bound = settings.max_log_change
    fit = optimize.least_squares(residual, np.zeros(count - first), bounds=(-bound, bound), x_scale=0.1)
    theta = full(fit.x)
    s0 = float(np.sum(residual(np.zeros(count - first)) ** 2)) if not fixed else float(
        np.sum(((g - 1.0) * weight).real ** 2 + ((g - 1.0) * weight).imag ** 2))
    s1 = float(np.sum(fit.fun**2))
    dof = 2 * frequency.size - (count - first)
    count -= first
    misfit = s1 / dof
    statistic = s0 - s1
    threshold = float(stats.chi2.isf(settings.significance, count))
    jac = fit.jac
    covariance = np.zeros((theta.size, theta.size))
    covariance[first:, first:] = np.linalg.pinv(jac.T @ jac) * max(1.0, misfit)
    consistent = float(stats.chi2.sf(s1, dof))  # the refined model explains the ratios
    adopted = bool(statistic > threshold and consistent > settings.significance)
    refined = moved_model(model, theta) if adopted else model
    before = base.values()
    after = PoleParameters.of(refined).values() if adopted else before
    # d value / d ln factor = value, so a parameter's standard error is value * sd(ln factor)
    errors = np.abs(base.moved(theta).values()) * np.sqrt(np.maximum(np.diag(covariance), 0.0))
    return Refinement(
        refined, adopted, statistic, threshold, misfit, tuple(base.names()),
        tuple(float(v) for v in before), tuple(float(v) for v in after), tuple(float(v) for v in errors),
        theta, covariance,
    )


def mean_gain_factor(model: PumpModel, virtual_counts: np.ndarray, mean_flow_lpm: float) -> float:
    """The gain k for which the model's periodic virtual flow x (counts, of the table the rig
    plays) gives the measured mean flow through the map: mean f(k x) = mean Q.

    The mean flow is measured with next to no noise (every sample of the period averages in),
    so P's DC gain times the map's mean slope is taken from it, not from the ratios.
    """
    x = np.asarray(virtual_counts, dtype=float)
    target = float(mean_flow_lpm)

    def excess(log_k: float) -> float:
        return float(np.mean(model.nonlinearity.physical_flow(np.exp(log_k) * x))) - target

    low, high = -1.5, 1.5
    if excess(low) > 0.0 or excess(high) < 0.0:
        raise PumpConfigError("mean flow", target, "within what the model's map gives for x4.5 of its gain")
    return float(np.exp(optimize.brentq(excess, low, high, xtol=1e-10)))


def rereferenced_ratio(old: PumpModel, new: PumpModel, frequency_hz: np.ndarray,
                       ratio: np.ndarray, variance: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The same knowledge of the rig against another model: g' = g P_old/P_new, var scaled alike."""
    factor = old.frequency_response(frequency_hz) / new.frequency_response(frequency_hz)
    return np.asarray(ratio) * factor, np.asarray(variance) * np.abs(factor) ** 2

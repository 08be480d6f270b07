"""Continuous-time transfer-function fit of step data (virtual flow x from input u, counts).

What Matlab's `tfest` does, written on scipy because no kept library fits a continuous-time
model at 1 kHz without biasing the damping:
  1. initial estimates (starts.py): naive, ARX on decimated data with its poles mapped to
     s = fs ln z, or warm from a smaller candidate's fit;
  2. output-error (prediction-error) refinement with `least_squares`, simulating the model
     exactly for the piecewise-constant input (ZOH + `lfilter`, discretisation.py), residuals
     weighted by 1/sigma_x(t) (the noise on x is heteroscedastic after the log inversion);
  3. unknown initial conditions: an output offset and the n initial filter states enter
     the output linearly and are eliminated at every evaluation (variable projection);
  4. a known sensor filter (sensor_model.py) is cascaded with the model when it is simulated,
     so the fitted P(s) is the plant before the sensor;
  5. with `free_timing` (a flow lined up with the programme by alignment.line_up, not recorded
     on the input's clock) the lining-up's residual error is fitted too: the flow at programme
     sample j was read tau_j = eps + delta (j - j_c) samples late (eps: the start's fraction,
     delta: the clock rate's error, j_c the record's middle), so the data are
     x(j + tau_j) = x(j) + tau_j x'(j) to first order (|tau| of a sample or two, x smooth over
     it: the plant's and the sensor's low-pass). x' is the response of s G(s) to the same
     input, exact for the ZOH input like x itself; eps and delta enter linearly and are
     eliminated with the offset and the initial states. A zero b1 s is to first order the same
     shift as eps: with the timing free a zero is kept only where it does more than shift.
Stability is enforced by the parametrisation (structure.py): every parameter vector is a
stable model; `check_fit` refuses what is still untrustworthy.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import signal
from scipy.optimize import least_squares

from .discretisation import block_means, choose_block, zoh_discretise
from .errors import InsufficientExcitationError, UnstableFitError
from .sensor_model import SensorFilter
from .starts import arx_start, embed, naive_start, project_poles, resonance_scan_start
from .structure import Structure, derived_jacobian, describe, polynomials

__all__ = [
    "DynamicFit", "OutputErrorProblem", "Structure", "block_means", "check_fit", "describe", "fit_structure",
    "polynomials", "project_poles", "zoh_discretise",
]


DIFF_STEP = 1e-6
"""Finite-difference step of the Jacobian, absolute (the parameters are logarithms or zero
coefficients, of order 1). The simulated response carries rounding of about 1e-12 relative
(the ZOH polynomial of a model with the sensor's fast poles cascaded is ill-conditioned);
MINPACK's default relative step (1.5e-8 |theta|, smaller still for a log gain near 0) turns
that into Jacobian noise of percents, stalls the optimiser and shrinks the standard errors;
at 1e-6 the rounding costs 1e-6 and the truncation about 1e-6 too."""


class OutputErrorProblem:
    """Weighted output-error residuals of a structure on one record (u, x at rate_hz).

    The record is averaged over blocks (5 samples at 1 kHz) when the input allows, which makes
    every evaluation 5x cheaper at no loss of information about dynamics below 100 Hz.
    """

    def __init__(self, u_counts: np.ndarray, x_counts: np.ndarray, weights: np.ndarray, rate_hz: float,
                 structure: Structure, block: int | None = None, sensor: SensorFilter | None = None,
                 free_timing: bool = False):
        u = np.asarray(u_counts, dtype=float)
        x = np.asarray(x_counts, dtype=float)
        w = np.asarray(weights, dtype=float)
        self.block = choose_block(u, rate_hz) if block is None else int(block)
        if self.block > 1:
            u = block_means(u, self.block)
            x = block_means(x, self.block)
            w = 1.0 / np.sqrt(block_means(1.0 / w**2, self.block) / self.block)
        self.u, self.x, self.w = u, x, w
        self.dt = 1.0 / rate_hz
        self.structure = structure
        self.sensor = sensor
        self.u_ref = float(self.u[0])
        self.evaluations = 0
        self.free_timing = free_timing
        centre = (np.arange(self.u.size) * self.block + 0.5 * (self.block - 1))  # full-rate sample
        self.programme_index = centre - 0.5 * (self.u.size * self.block - 1)  # j - j_c

    @property
    def timing_parameters(self) -> int:
        """Linear nuisance parameters of the lining-up (eps, delta) in the fit: 2 or 0."""
        return 2 if self.free_timing else 0

    def continuous(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(numerator, denominator) in s of what is simulated: the model, the known sensor after it."""
        numerator, denominator = polynomials(self.structure, theta)
        if self.sensor is not None:
            numerator, denominator = self.sensor.cascade(numerator, denominator)
        return numerator, denominator

    def discrete(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return zoh_discretise(*self.continuous(theta), self.dt, self.block)

    def simulate(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(forced response to u - u(0) from rest, basis of offset and initial-state responses).

        Every free response of the filter lies in the span of n shifted copies of the impulse
        response of 1/A(q), so one filter run gives the whole initial-condition basis.
        """
        b, a = self.discrete(theta)
        forced = signal.lfilter(b, a, self.u - self.u_ref)
        order = a.size - 1
        impulse = np.zeros(self.u.size + order)
        impulse[0] = 1.0
        modes = signal.lfilter([1.0], a, impulse)
        basis = np.empty((self.u.size, order + 1 + self.timing_parameters))
        basis[:, 0] = 1.0
        for j in range(order):
            basis[:, j + 1] = modes[order - j:order - j + self.u.size]
        if self.free_timing:  # x'(j) per sample: s G(s) for the same input; then (j - j_c) x'(j)
            numerator, denominator = self.continuous(theta)
            b_slope, a_slope = zoh_discretise(np.append(numerator, 0.0) * self.dt, denominator, self.dt,
                                              self.block)
            slope = signal.lfilter(b_slope, a_slope, self.u - self.u_ref)
            basis[:, order + 1] = slope
            basis[:, order + 2] = slope * self.programme_index
        return forced, basis

    def solve(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(weighted residuals, fitted model output) with offset and initial state eliminated."""
        residual, model, _ = self.project(theta)
        return residual, model

    def timing(self, theta: np.ndarray) -> dict[str, float]:
        """The lining-up's error the fit found: the flow read eps samples late at the record's middle,
        delta_ppm more per million samples (the programme's clock against the flow's), and their
        standard errors given the transfer function; {} when not free."""
        if not self.free_timing:
            return {}
        residual, _, coef = self.project(theta)
        # standard errors given the transfer function (the linear least squares' covariance)
        weighted = self.simulate(theta)[1] * self.w[:, None]
        scale = np.linalg.norm(weighted, axis=0)
        scale[scale == 0.0] = 1.0
        try:
            inverse = np.linalg.inv((weighted / scale).T @ (weighted / scale))
        except np.linalg.LinAlgError:
            inverse = np.full((scale.size, scale.size), np.inf)
        variance = float(residual @ residual) / max(residual.size - scale.size, 1)
        std = np.sqrt(np.abs(np.diag(inverse)) * variance) / scale
        return {"late_samples_mid": float(coef[-2]), "rate_error_ppm": float(1e6 * coef[-1]),
                "late_std_samples": float(std[-2]), "rate_std_ppm": float(1e6 * std[-1])}

    def project(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(weighted residuals, model output, linear coefficients: offset, initial states, eps, delta)."""
        self.evaluations += 1
        forced, basis = self.simulate(theta)
        target = (self.x - forced) * self.w
        weighted_basis = basis * self.w[:, None]
        scale = np.linalg.norm(weighted_basis, axis=0)
        scale[scale == 0.0] = 1.0
        weighted_basis /= scale
        gram = weighted_basis.T @ weighted_basis
        gram[np.diag_indices_from(gram)] += 1e-12
        coef = np.linalg.solve(gram, weighted_basis.T @ target)
        model = forced + basis @ (coef / scale)
        return (self.x - model) * self.w, model, coef / scale

    def profile_cost(self, theta: np.ndarray) -> tuple[float, float]:
        """(weighted residual sum of squares, DC gain) with the gain eliminated too: for start scans."""
        with np.errstate(all="ignore"):
            forced, basis = self.simulate(np.concatenate([[0.0], theta[1:]]))
            columns = np.column_stack([forced, basis]) * self.w[:, None]
            target = self.x * self.w
            scale = np.linalg.norm(columns, axis=0)
        if not np.all(np.isfinite(columns)) or not np.all(scale > 0.0):
            return float("inf"), 1.0
        columns /= scale
        gram = columns.T @ columns
        gram[np.diag_indices_from(gram)] += 1e-12
        projection = columns.T @ target
        try:
            coef = np.linalg.solve(gram, projection)
        except np.linalg.LinAlgError:
            return float("inf"), 1.0
        cost = float(target @ target - projection @ coef)
        return cost, float(coef[0] / scale[0])

    def jacobian(self, theta: np.ndarray) -> np.ndarray:
        """Forward-difference Jacobian of the residuals with the absolute step DIFF_STEP."""
        base = self.residuals(theta)
        columns = np.empty((base.size, theta.size))
        for i in range(theta.size):
            shifted = np.array(theta, dtype=float)
            shifted[i] += DIFF_STEP
            columns[:, i] = (self.residuals(shifted) - base) / DIFF_STEP
        return columns

    def residuals(self, theta: np.ndarray) -> np.ndarray:
        """Weighted residuals; a large constant where the parameters leave the meaningful range
        (poles beyond e^20 rad/s or below e^-20) or the simulation overflows, so the optimiser backs off."""
        penalty = np.full(self.x.size, 1e6)
        if not np.all(np.isfinite(theta)) or np.max(np.abs(theta[: 1 + self.structure.poles])) > 20.0:
            return penalty
        try:
            with np.errstate(all="ignore"):
                residual = self.solve(theta)[0]
        except (ValueError, np.linalg.LinAlgError, FloatingPointError):
            return penalty
        return residual if np.all(np.isfinite(residual)) else penalty


@dataclass(frozen=True, eq=False)
class DynamicFit:
    """A fitted transfer function with its uncertainty and fit metrics."""

    structure: Structure
    theta: np.ndarray
    numerator: np.ndarray
    denominator: np.ndarray
    parameters: dict[str, float]
    std_errors: dict[str, float]
    residual_sum_squares: float  # weighted
    samples: int  # fitted (block-mean) samples
    model_x_counts: np.ndarray
    nfev: int
    fit_percent: float  # tfest's NRMSE fit, 100 (1 - |x - x_model| / |x - mean x|)
    success: bool
    message: str = ""
    start: str = ""
    covariance_theta: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    weighted_residuals: np.ndarray = field(default_factory=lambda: np.zeros(0))  # of the fitted samples
    timing: dict[str, float] = field(default_factory=dict)
    """The lining-up's error fitted with the model (OutputErrorProblem.timing; {}: not free)."""

    @property
    def poles(self) -> np.ndarray:
        return np.roots(self.denominator)

    @property
    def n_free(self) -> int:
        """All estimated numbers: transfer function plus offset and initial states (and the
        lining-up's start and rate when they were free)."""
        return self.structure.n_parameters + 1 + self.structure.poles + (2 if self.timing else 0)

    def criterion(self, name: str, correlation_time: float = 1.0) -> float:
        """AIC or BIC for Gaussian errors of unknown variance, with `correlation_time` samples per
        independent one (1 for white residuals): the log-likelihood and the sample count that
        BIC's penalty uses are those of n / correlation_time independent samples."""
        n = self.samples
        effective = n / max(correlation_time, 1.0)
        base = effective * np.log(self.residual_sum_squares / n)
        penalty = 2.0 if name == "aic" else np.log(effective)
        return float(base + penalty * self.n_free)


def fit_structure(
    u_counts: np.ndarray,
    x_counts: np.ndarray,
    weights: np.ndarray,
    rate_hz: float,
    structure: Structure,
    max_evaluations: int = 200,
    starts: tuple[str, ...] = ("scan", "arx", "naive"),
    warm: DynamicFit | None = None,
    sensor: SensorFilter | None = None,
    free_timing: bool = False,
) -> DynamicFit:
    """Output-error fit of one structure from each start; keeps the best (`free_timing`: the
    lining-up's start and rate fitted too, OutputErrorProblem).

    Starts: the smaller candidate's fit (`warm`) when given; the resonance scan when the
    structure has a pair the warm start lacks; 'arx' and 'naive' only when neither applies.
    Every start is refined unless two have already converged to the same cost. No start is
    skipped because a fit looks "good enough": at a high noise level a model without the
    resonance explains all but a small share of the residual, and only the comparison of
    the starts' costs finds the one that has it.
    """
    problem = OutputErrorProblem(u_counts, x_counts, weights, rate_hz, structure, sensor=sensor,
                                 free_timing=free_timing)
    initial: list[tuple[str, np.ndarray]] = []
    if warm is not None:
        initial.append((f"warm from {warm.structure.label}", embed(warm, structure)))
    if "scan" in starts and structure.pairs and not has_shape(warm, structure):
        initial.append(("scan", resonance_scan_start(problem, structure, warm)))
    for name in starts:
        if name not in ("scan", "arx", "naive"):
            raise ValueError(f"start {name!r}: allowed 'scan', 'arx', 'naive'")
    if not initial:
        if "arx" in starts:
            initial.append(("arx", arx_start(structure, problem.u, problem.x, rate_hz)))
        if "naive" in starts:
            initial.append(("naive", naive_start(structure)))
    best = None
    costs: list[float] = []
    for name, theta0 in initial:
        solution = least_squares(
            problem.residuals, np.clip(theta0, -12.0, 12.0), method="lm", max_nfev=max_evaluations,
            jac=problem.jacobian,
        )
        cost = float(np.sum(solution.fun**2))
        if best is None or cost < best[0]:
            best = (cost, solution, name)
        if any(abs(cost - c) <= 1e-6 * cost for c in costs):
            break
        costs.append(cost)
    assert best is not None
    cost, solution, start_name = best
    theta = solution.x
    full_rate = OutputErrorProblem(u_counts, x_counts, weights, rate_hz, structure, block=1, sensor=sensor,
                                   free_timing=free_timing)
    _, model = full_rate.solve(theta)
    n = problem.x.size
    jac = solution.jac
    dof = max(n - structure.n_parameters - 1 - structure.poles - problem.timing_parameters, 1)
    scale = cost / dof
    try:
        covariance = np.linalg.inv(jac.T @ jac) * scale
    except np.linalg.LinAlgError:
        covariance = np.full((theta.size, theta.size), np.inf)
    names, derived = derived_jacobian(structure, theta)
    derived_cov = derived @ covariance @ derived.T
    std = {k: float(np.sqrt(max(derived_cov[i, i], 0.0))) for i, k in enumerate(names)}
    numerator, denominator = polynomials(structure, theta)
    x = full_rate.x
    fit_percent = float(100.0 * (1.0 - np.linalg.norm(x - model) / max(np.linalg.norm(x - x.mean()), 1e-12)))
    return DynamicFit(
        structure, theta, numerator, denominator, describe(structure, theta), std, cost, n, model,
        problem.evaluations, fit_percent, bool(solution.success), str(solution.message), start_name,
        covariance, np.asarray(solution.fun, dtype=float), problem.timing(theta),
    )


def has_shape(fit: DynamicFit | None, structure: Structure) -> bool:
    """Whether a smaller fit already has the structure's kind of poles (a real one when the structure
    has one, and an underdamped pair): then its warm start sits at the resonance, no scan needed."""
    if fit is None:
        return False
    poles = fit.poles
    has_pair = bool(np.any(poles.imag > 1e-9))
    has_real = bool(np.any(np.abs(poles.imag) <= 1e-9))
    return has_pair and (has_real or not structure.real_poles)


def check_fit(fit: DynamicFit, rate_hz: float, max_relative_std: float) -> None:
    """UnstableFitError / InsufficientExcitationError when the fit cannot be trusted."""
    poles = fit.poles
    nyquist = np.pi * rate_hz
    if not np.all(np.isfinite(poles)) or np.any(poles.real >= -1e-3):
        raise UnstableFitError(
            f"{fit.structure.label}: the fit ended (marginally) unstable, "
            f"poles {np.round(poles, 4).tolist()} rad/s"
        )
    if np.any(np.abs(poles) > nyquist):
        raise UnstableFitError(
            f"{fit.structure.label}: a pole at {float(np.max(np.abs(poles))):.4g} rad/s is beyond the "
            f"Nyquist frequency {nyquist:.4g} rad/s: the data cannot support it"
        )
    if not fit.success and fit.nfev < 10:
        raise UnstableFitError(f"{fit.structure.label}: the optimiser failed: {fit.message}")
    for name, value in fit.parameters.items():
        std = fit.std_errors.get(name, 0.0)
        if not np.isfinite(std) or std > max_relative_std * abs(value):
            raise InsufficientExcitationError(
                f"{fit.structure.label}: {name} = {value:.4g} with standard error {std:.3g} "
                f"(> {100 * max_relative_std:.0f} %): the steps are too small for the noise or too short. "
                f"Raise steps.amplitudes_duty or steps.hold_s."
            )

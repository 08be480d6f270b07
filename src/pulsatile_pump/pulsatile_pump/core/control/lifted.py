"""One period of the Wiener pump as a lifted model, and the bounded least-squares step on it.

Input u = B z over the period, the effective duty (PumpModel.effective_duty: the dead band
taken out, so P is linear in it; B a basis whose rows are convex combinations, so bounds on z
are bounds on u); virtual flow x in PWM counts; flow Q = f(x); the cost is the paper's
metric: relative error of the zero-phase-filtered flow on a subset of rows.

Two lifts of the linear part P (ZOH-discretised exactly as the rig plays it):
- periodic: x = C z, the periodic steady state the learning aims at (and the yardstick);
- trial: x = O s + G z, the period as played from the plant state s at its start. The rig
  is not reset between periods and P's resonance (6.3 Hz, damping 0.03) rings for several
  periods after the table changes; a learning law that took a ringing period for the
  steady state would chase its own transients and oscillate. The trial lift lets it
  subtract the transient the model predicts and learn the steady-state error.

Linearised around a flow trajectory, L diag(f'(x)) G ~ diag(f'(x)) L G (f' varies slowly
next to the 10 Hz filter), so the Jacobian is a row scaling of a matrix computed once, and
one bounded step costs a Cholesky of an M x M matrix plus a bounded least-squares solve
(boxqp.py, warm-started from the last period's active set; scipy's BVLS as the fallback).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import linalg, signal
from scipy.optimize import lsq_linear

from ..errors import PumpConfigError
from ..model import PumpModel
from .boxqp import box_least_squares
from .periodic import (
    FrequencyResponse,
    apply_periodic,
    decimation_rows,
    metric_filter_response,
    zoh_plant_response,
)


@dataclass(frozen=True)
class BoundedStep:
    """Result of one bounded least-squares step (coefficients in duty fractions)."""

    coefficients: np.ndarray
    predicted_cost: float
    active_bounds: int


class LiftedWiener:
    """A PumpModel over one period of `samples` samples at rate_hz, input on a basis."""

    def __init__(
        self,
        model: PumpModel,
        rate_hz: float,
        basis: np.ndarray,
        row_step: int = 4,
        metric_cutoff_hz: float = 10.0,
        output_response: FrequencyResponse | None = None,
    ):
        self.model = model
        self.rate_hz = float(rate_hz)
        self.basis = np.asarray(basis, dtype=float)
        self.samples, self.size = self.basis.shape
        self.rows = decimation_rows(self.samples, row_step)
        self.metric_response = metric_filter_response(rate_hz, metric_cutoff_hz)
        self.output_response = output_response
        self._build_plant(model, rate_hz)
        bins = np.fft.rfftfreq(self.samples, d=1.0 / rate_hz)
        self._filter_gain = self._filter_response(bins)  # cached: filtered() runs many times a period
        power = np.abs(self._filter_gain) ** 2
        full = power[0] + 2.0 * power[1:].sum() - (power[-1] if self.samples % 2 == 0 else 0.0)
        self.filtered_noise_factor = float(full / self.samples)  # filtered/raw variance, white noise
        self._noise_bins = (bins >= 40.0) & (bins <= min(400.0, 0.45 * rate_hz))
        counts_basis = model.counts_from_duty(self.basis)
        self.virtual_from_coefficients = apply_periodic(counts_basis, rate_hz, self.plant_response)
        self.trial_virtual_from_coefficients = signal.lfilter(
            self.impulse_response, [1.0], counts_basis, axis=0
        )
        self.state_from_coefficients = self.input_to_final_state @ counts_basis
        filtered = apply_periodic(self.virtual_from_coefficients, rate_hz, self._filter_response)
        self.filtered_virtual_rows = filtered[self.rows]
        trial = apply_periodic(self.trial_virtual_from_coefficients, rate_hz, self._filter_response)
        self.filtered_trial_rows = trial[self.rows]
        free = apply_periodic(self.free_response, rate_hz, self._filter_response)
        self.filtered_free_rows = free[self.rows]
        # bounds on the effective duty (dead band taken out, see PumpModel.effective_duty)
        self.lower = np.full(self.size, float(model.effective_duty(model.actuator.duty_min)))
        self.upper = np.full(self.size, float(model.effective_duty(model.actuator.duty_max)))
        self._last_active: dict[str, tuple[np.ndarray, np.ndarray]] = {}  # warm starts of BVLS by use

    def _build_plant(self, model: PumpModel, rate_hz: float) -> None:
        """Discrete state space of P (ZOH), its impulse response and one-period maps."""
        a, b, c, d = signal.tf2ss(model.numerator, model.denominator)
        ad, bd, cd, dd, _ = signal.cont2discrete((a, b, c, d), 1.0 / rate_hz, method="zoh")
        n = self.samples
        powers = np.empty((n + 1, *ad.shape))
        powers[0] = np.eye(ad.shape[0])
        for k in range(1, n + 1):
            powers[k] = powers[k - 1] @ ad
        self.free_response = np.einsum("ij,kjl->kl", cd, powers[:n])  # (n, states): C A^k
        self.period_transition = powers[n]  # A^N
        self.input_to_final_state = np.einsum("kij,j->ik", powers[n - 1 :: -1][:n], bd[:, 0])  # (states, n)
        impulse = np.concatenate([[dd[0, 0]], (self.free_response[: n - 1] @ bd)[:, 0]])
        self.impulse_response = impulse
        self.plant_response = zoh_plant_response(model, rate_hz)

    def _filter_response(self, frequency_hz: np.ndarray) -> np.ndarray:
        response = self.metric_response(frequency_hz)
        if self.output_response is not None:
            response = response * self.output_response(frequency_hz)
        return response

    # -- evaluation -----------------------------------------------------------------------

    def duty(self, coefficients: np.ndarray) -> np.ndarray:
        """Duty over the period (fractions) for basis coefficients."""
        return self.basis @ coefficients

    def virtual_flow(self, coefficients: np.ndarray, start_state: np.ndarray | None = None) -> np.ndarray:
        """x over the period (counts): periodic steady state, or played from start_state."""
        if start_state is None:
            return self.virtual_from_coefficients @ coefficients
        return self.trial_virtual_from_coefficients @ coefficients + self.free_response @ start_state

    def flow(self, coefficients: np.ndarray, start_state: np.ndarray | None = None) -> np.ndarray:
        """Flow over the period (l/min), periodic or from start_state; reverse rotation mirrored."""
        return self.model.nonlinearity.physical_flow(self.virtual_flow(coefficients, start_state))

    def next_state(self, start_state: np.ndarray, duty: np.ndarray) -> np.ndarray:
        """Plant state at the end of a period played with `duty` (as commanded) from `start_state`."""
        counts = self.model.counts_from_duty(self.model.effective_duty(duty))
        return self.period_transition @ start_state + self.input_to_final_state @ counts

    def noise_variance(self, measured_lpm: np.ndarray) -> float:
        """Variance of the sensor noise per sample ((l/min)^2), from the 40-400 Hz band.

        The pump and loop pass next to nothing there (|P| is below 1e-3 of its DC gain), so
        the band holds the sensor's noise; taken as white it sets the noise in the metric band.
        """
        spectrum = np.fft.rfft(np.asarray(measured_lpm, dtype=float))
        if not np.any(self._noise_bins):
            return 0.0
        return float(np.mean(np.abs(spectrum[self._noise_bins]) ** 2) / self.samples)

    def periodic_start_state(self, coefficients: np.ndarray) -> np.ndarray:
        """Plant state at each period boundary in the periodic steady state of coefficients."""
        eye = np.eye(self.period_transition.shape[0])
        return np.linalg.solve(eye - self.period_transition, self.state_from_coefficients @ coefficients)

    def filtered(self, flow_lpm: np.ndarray) -> np.ndarray:
        """The flow as the metric sees it (zero-phase 10 Hz filter, plus output filter if any)."""
        return np.fft.irfft(np.fft.rfft(flow_lpm) * self._filter_gain, n=self.samples)

    def slope_at_flow(self, flow_lpm: np.ndarray) -> np.ndarray:
        """dQ/dx (l/min per count) at a flow: p1 p2 exp(-(Q - p4)/p1)."""
        p1, p2, _, p4 = self.model.nonlinearity.params
        return p1 * p2 * np.exp(-(np.asarray(flow_lpm, dtype=float) - p4) / p1)

    def relative_error_rows(self, filtered_flow_lpm: np.ndarray, reference_lpm: np.ndarray) -> np.ndarray:
        """(Q_ref - Q_f)/Q_ref on the cost rows."""
        rows = self.rows
        return (reference_lpm[rows] - filtered_flow_lpm[rows]) / reference_lpm[rows]

    # -- the bounded step -----------------------------------------------------------------

    def jacobian(self, filtered_flow_lpm: np.ndarray, reference_lpm: np.ndarray) -> np.ndarray:
        """d(relative filtered error rows)/dz around the flow trajectory (1/duty)."""
        rows = self.rows
        scale = self.slope_at_flow(filtered_flow_lpm[rows]) / reference_lpm[rows]
        return scale[:, None] * self.filtered_virtual_rows

    def normal_factor(
        self, jacobian: np.ndarray, regularisation: float, extra: np.ndarray | None = None
    ) -> np.ndarray:
        """Upper Cholesky factor of J'J + extra + lam I, lam = regularisation * trace(J'J)/size.

        extra: a further (symmetric, positive semi-definite) quadratic cost on dz, e.g. the
        expected error from an uncertain plant response.
        """
        normal = jacobian.T @ jacobian
        lam = regularisation * float(np.trace(normal)) / self.size
        if extra is not None:
            normal = normal + extra
        normal[np.diag_indices_from(normal)] += lam
        try:
            return linalg.cholesky(normal, lower=False, check_finite=False)
        except linalg.LinAlgError as exc:  # pragma: no cover - lam > 0 keeps it definite
            raise PumpConfigError("ilc.regularisation", regularisation, "> 0 (singular matrix)") from exc

    def bounded_step(
        self,
        coefficients: np.ndarray,
        relative_error_rows: np.ndarray,
        jacobian: np.ndarray,
        regularisation: float,
        method: str = "bvls",
        lower: np.ndarray | None = None,
        warm: str | None = None,
        factor: np.ndarray | None = None,
    ) -> BoundedStep:
        """argmin ||e - J dz||^2 + lam ||dz||^2 with lower <= z + dz <= upper.

        factor: normal_factor(jacobian, regularisation) when the caller has it already.

        The regulariser only damps directions the cost barely sees; it vanishes at a fixed
        point (dz = 0), so it does not bias where the learning converges.
        """
        factor = self.normal_factor(jacobian, regularisation) if factor is None else factor
        rhs = linalg.solve_triangular(factor, jacobian.T @ relative_error_rows, trans="T", check_finite=False)
        floor = self.lower if lower is None else np.maximum(lower, self.lower)
        low = np.minimum(floor - coefficients, 0.0)
        high = np.maximum(self.upper - coefficients, low + 1e-12)  # BVLS needs low < high
        step = None
        if method == "bvls":  # the same optimum as BVLS, warm-started, in a fraction of the time
            previous = self._last_active.get(warm) if warm is not None else None
            step = box_least_squares(factor, rhs, low, high, *(previous or (None, None)))
        if step is None:
            result = lsq_linear(factor, rhs, bounds=(low, high), method=method)
            step = np.clip(result.x, low, high)
        new = coefficients + step
        at_low, at_high = new <= floor + 1e-9, new >= self.upper - 1e-9
        if warm is not None:
            self._last_active[warm] = (at_low, at_high)
        residual = factor @ step - rhs
        return BoundedStep(step, float(0.5 * residual @ residual), int(np.sum(at_low | at_high)))

    def transient_correction(
        self,
        coefficients: np.ndarray,
        start_state: np.ndarray,
        reference_lpm: np.ndarray,
        regularisation: float,
        iterations: int = 1,
        trial_weight: float = 1.0,
        skip_below: float = 5e-4,
        lower_duty: float | None = None,
    ) -> np.ndarray:
        """Input change d for the next period only, cancelling the transient from start_state.

        Aims the played period (z + d from start_state) at the periodic steady state of z
        (weight trial_weight) and the state it leaves at the periodic one (weighted by the
        free response that deviation would cause in the period after), within the
        actuator's limits. From rest the period itself cannot be tracked (the flow starts
        at zero), so the start-up uses a small trial_weight: it spends the first period
        reaching the periodic state and leaves no transient to the next. No solve when the
        transient stays below skip_below (relative flow error). lower_duty, if given, raises
        the floor for z + d (the start-up does not brake: braking hard against a model that
        is least accurate at low flow leaves a larger transient than it removes).
        """
        floor = None if lower_duty is None else np.full(self.size, lower_duty)
        periodic_flow = self.filtered(self.flow(coefficients))
        rows = self.rows
        ref = reference_lpm[rows]
        target_state = self.periodic_start_state(coefficients)
        tail_scale = self.slope_at_flow(periodic_flow[rows]) / ref
        tail_matrix = tail_scale[:, None] * (self.filtered_free_rows @ self.state_from_coefficients)
        correction = np.zeros(self.size)
        for _ in range(max(1, iterations)):
            trial_flow = self.filtered(self.flow(coefficients + correction, start_state))
            if np.max(np.abs(trial_flow - periodic_flow)[rows] / ref) < skip_below:
                break  # no transient worth a solve (the usual case once learning has settled)
            played = coefficients + correction
            end_state = self.period_transition @ start_state + self.state_from_coefficients @ played
            error = np.concatenate(
                [
                    trial_weight * (periodic_flow[rows] - trial_flow[rows]) / ref,
                    -tail_scale * (self.filtered_free_rows @ (end_state - target_state)),
                ]
            )
            scale = self.slope_at_flow(trial_flow[rows]) / ref
            jacobian = np.vstack([trial_weight * scale[:, None] * self.filtered_trial_rows, tail_matrix])
            step = self.bounded_step(
                coefficients + correction, error, jacobian, regularisation, lower=floor,
                warm="transient" if lower_duty is None else "start_up",
            ).coefficients
            correction = correction + step
        return correction

    def optimise(
        self,
        reference_lpm: np.ndarray,
        coefficients: np.ndarray,
        iterations: int,
        regularisation: float,
        start_state: np.ndarray | None = None,
        method: str = "bvls",
        filtered_offset_lpm: np.ndarray | None = None,
        warm: str | None = None,
    ) -> np.ndarray:
        """Gauss-Newton with bounds on this model's response plus a fixed filtered offset.

        The offset is what the model missed in the last measured period (learning), or
        nothing (the model's own optimum). A step is accepted only when it lowers the
        nonlinear cost, halved otherwise, so the result is never worse than the start.
        """
        offset = 0.0 if filtered_offset_lpm is None else filtered_offset_lpm
        z = np.clip(np.asarray(coefficients, dtype=float), self.lower, self.upper)

        def cost(z_try: np.ndarray) -> tuple[float, np.ndarray]:
            filtered = self.filtered(self.flow(z_try, start_state)) + offset
            residual = self.relative_error_rows(filtered, reference_lpm)
            return float(residual @ residual), filtered

        current, filtered = cost(z)
        for _ in range(iterations):
            residual = self.relative_error_rows(filtered, reference_lpm)
            jacobian = self.jacobian(filtered, reference_lpm)
            step = self.bounded_step(z, residual, jacobian, regularisation, method, warm=warm).coefficients
            for _ in range(6):
                trial, trial_filtered = cost(z + step)
                if trial < current:
                    z, current, filtered = z + step, trial, trial_filtered
                    break
                step = 0.5 * step
            else:
                break
        return z

"""Iterative learning control: the input learned period by period, within the actuator's limits.

Each period k (duty table u_k = B z_k + B d_k played from plant state s_k):
1. Steady-state estimate: the measured flow, minus the transient the model predicts for that
   period (played from s_k) relative to the periodic steady state of z_k. The rig is never
   reset, and P's 6.3 Hz resonance (damping 0.03) rings for periods after a table change;
   learning from ringing periods as if they were steady would chase its own transients.
2. Learning step on the periodic table z: a bounded least-squares problem over the whole
   period on the lifted, periodic, linearised model (scipy.optimize.lsq_linear, BVLS),

       t_k = z_k + argmin_dz || e_k - J_k dz ||^2 + lam ||dz||^2,  u_min <= z_k + dz <= u_max,

   e_k the relative error of the steady-state estimate after the paper's 10 Hz zero-phase
   filter (the metric), J_k the model's lifted Jacobian around it (one Gauss-Newton step,
   accepted only if it lowers the model's cost); then z_k+1 = z_k + alpha Q (t_k - z_k),
   which stays within the limits (a convex combination) for alpha <= 1.
3. Transient correction d_{k+1} for the next period only (from the model's state s_{k+1}):
   it cancels what the change of table would ring, and at start-up (pump at rest) spends
   the first period reaching the periodic state so no transient is left to the next.

- Learning filter: the model (Gauss-Newton on the lifted Wiener model), scaled per harmonic
  of the period by a learning gain alpha in (0, 2): a Kalman gain on that harmonic's
  removable error (what the full step would remove on the model) seen through the sensor
  noise: full where the error stands clearly above the noise, learning_gain (0.2) where it
  is the noise (the noise learned into the table is alpha/(2 - alpha) of it), never below
  one gain for the whole period that is near 1 while the whole error is far above the noise
  (start-up, a new rig). After the first periods the error left sits in a few harmonics
  while the noise is spread over all; one gain for the period learned every harmonic's noise
  at the gain those few needed.
- Robustness (Q) filter: the input lives on a periodic cubic B-spline basis (knots every
  knot_spacing_s; nothing above about 1/(2 spacing) is learned, 25 Hz by default), the
  error is filtered at 10 Hz (noise above it is not learned), and lam damps directions the
  cost barely sees (it vanishes at the fixed point, so it does not bias it). Q passes the
  change below learning_bandwidth_hz (4.5 Hz, above the reference's 4 Hz); above it, near
  the resonance where a model's phase may be wrong, the change is learned only while it
  lowers the error there (undone and its gain halved otherwise). A last safeguard returns
  to the best table seen when the error doubles. Without them a rig whose resonance is 5 %
  off the model made the learning diverge.
- Limits: B-spline rows are convex combinations, so bounded coefficients give a duty within
  the actuator's range (one quadrant: u >= 0; four: -1..1); nothing is clipped after the
  fact and nothing winds up. The learning works on the effective duty, the pump's dead
  band (the identified map's zero-flow point, PumpModel.zero_flow_duty) taken out, and the
  table is its inverse: a braking pulse steps across the dead band instead of being
  learned slowly against a plant that does not move inside it. Where the reference is out
  of reach the fixed point is the constrained least-squares optimum of the period on the model.
- The mean is held by the learning itself: the constant is one direction of the basis and
  the cost includes the mean error, so there is no separate run-to-run loop. The mean part
  of each step gets its own gain (mean_learning_gain; a period's mean is measured with
  little noise), so slow gain drift is followed without lag; offset_duty reports the learned
  change of the mean duty, the role of the paper's c.
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass

import numpy as np

from ..errors import PumpConfigError, require_range
from ..model import PumpModel
from ..waveform import FourierWaveform
from .inversion import periodic_inversion_duty
from .lifted import LiftedWiener
from .periodic import butterworth_magnitude, cubic_bspline_basis, fit_to_basis

LEARNING_GAIN_RANGE = (0.0, 2.0)
FORGET_PER_PERIOD = 1.02  # growth of the remembered best error per period (safeguard)
CHANGE_THRESHOLD = 9.0  # a harmonic's error power this far above what is expected starts it again


@dataclass(frozen=True)
class IlcSettings:
    """Tuning of the learning (units in the names)."""

    learning_gain: float = 0.2
    initial_learning_gain: float = 1.0
    mean_learning_gain: float = 0.8
    noise_margin: float = 1.5
    period_noise_margin: float = 4.5
    learning_bandwidth_hz: float = 4.5
    knot_spacing_s: float = 0.02
    regularisation: float = 1e-4
    row_step: int = 4
    metric_cutoff_hz: float = 10.0
    initial_iterations: int = 8
    transient_weight: float = 1.0
    transient_iterations: int = 1
    start_up_trial_weight: float = 0.05
    start_up_regularisation: float = 1e-2
    skip_periods: int = 1
    learning_iterations: int = 1
    update_delay_periods: int = 0

    def __post_init__(self) -> None:
        low, high = LEARNING_GAIN_RANGE
        for field, value in (("ilc.learning_gain", self.learning_gain),
                             ("ilc.initial_learning_gain", self.initial_learning_gain),
                             ("ilc.mean_learning_gain", self.mean_learning_gain)):
            if not (isinstance(value, (int, float)) and np.isfinite(value) and low < value < high):
                raise PumpConfigError(
                    field,
                    value,
                    "(0, 2): the error contracts by |1 - gain| per period on the model; "
                    "with the plant's gain r times the model's the limit is 2/r",
                )
        if self.learning_gain > self.initial_learning_gain:
            raise PumpConfigError(
                "ilc.learning_gain", self.learning_gain,
                f"<= ilc.initial_learning_gain = {self.initial_learning_gain}",
            )
        require_range("ilc.knot_spacing_s", self.knot_spacing_s, 0.002, 0.1)
        require_range("ilc.regularisation", self.regularisation, 0.0, 1.0, low_open=True)
        require_range("ilc.row_step", self.row_step, 1, 50)
        require_range("ilc.metric_cutoff_hz", self.metric_cutoff_hz, 1.0, 100.0)
        require_range("ilc.initial_iterations", self.initial_iterations, 0, 50)
        require_range("ilc.noise_margin", self.noise_margin, 0.0, 10.0)
        require_range("ilc.period_noise_margin", self.period_noise_margin, 0.0, 30.0)
        require_range("ilc.learning_bandwidth_hz", self.learning_bandwidth_hz, 0.5, 100.0)
        require_range("ilc.transient_weight", self.transient_weight, 0.0, 10.0)
        require_range("ilc.transient_iterations", self.transient_iterations, 1, 10)
        require_range("ilc.skip_periods", self.skip_periods, 0, 100)
        require_range("ilc.learning_iterations", self.learning_iterations, 1, 10)
        if int(self.update_delay_periods) != self.update_delay_periods:
            raise PumpConfigError("ilc.update_delay_periods", self.update_delay_periods, "an integer 0..3")
        require_range("ilc.update_delay_periods", self.update_delay_periods, 0, 3)


class IterativeLearningController:
    """Model-based, bounded ILC with the table()/update(measured_lpm) protocol."""

    name = "ilc"

    def __init__(
        self,
        model: PumpModel,
        waveform: FourierWaveform,
        rate_hz: float = 1000.0,
        settings: IlcSettings | None = None,
    ):
        self.model = model
        self.settings = settings or IlcSettings()
        self.rate_hz = float(rate_hz)
        low_flow, high_flow = model.flow_range_lpm()
        waveform.check_feasible(high_flow, low_flow)
        _, self.reference_lpm = waveform.sample(rate_hz)
        samples = self.reference_lpm.size
        count = round(waveform.period_s / self.settings.knot_spacing_s)
        count = max(4, min(count, samples))
        self.lifted = LiftedWiener(
            model, rate_hz, cubic_bspline_basis(samples, count), self.settings.row_step,
            self.settings.metric_cutoff_hz,
        )
        # robustness (Q) filter: below learning_bandwidth_hz the table's change is always
        # learned; above it (P's resonance, where a model's phase may be wrong) only as long
        # as each step there lowers the error there (high_band_gain, halved when it does not)
        bins = np.fft.rfftfreq(samples, d=1.0 / rate_hz)
        band = self.settings.learning_bandwidth_hz
        self._low_band = butterworth_magnitude(band)(bins)  # Q filter: always learned below it
        self._basis_pinv = np.linalg.pinv(self.lifted.basis)
        self._gain_bins = bins <= 2.0 * self.settings.metric_cutoff_hz  # beyond: noise only
        self._error_variance: np.ndarray | None = None  # per harmonic: what is left to learn
        self._high_bins = (bins > band) & (bins <= 2.0 * self.settings.metric_cutoff_hz)
        gain_power = np.abs(self.lifted._filter_gain[self._high_bins]) ** 2
        self._high_noise_factor = float(2.0 * gain_power.sum() / samples)
        self.high_band_gain = 1.0
        self._high_energy_before: float | None = None
        self._last_high_step = np.zeros(self.lifted.size)
        self.high_band_backoffs = 0
        self.trust = 1.0  # scale of the shape part of each step, halved on each revert
        self.reverts = 0
        self._best: tuple[float, np.ndarray] | None = None
        actuator = model.actuator
        start = periodic_inversion_duty(model, self.reference_lpm, rate_hz)
        z0 = fit_to_basis(start, self.lifted.basis, self.lifted.lower[0], self.lifted.upper[0])
        self.start_state = np.zeros(self.lifted.period_transition.shape[0])  # the pump starts at rest
        self.coefficients = self.lifted.optimise(
            self.reference_lpm, z0, self.settings.initial_iterations, self.settings.regularisation
        )
        start_up = self.lifted.transient_correction(
            self.coefficients, self.start_state, self.reference_lpm, self.settings.start_up_regularisation,
            iterations=4, trial_weight=self.settings.start_up_trial_weight,
            lower_duty=float(model.effective_duty(max(0.0, actuator.duty_min))),
        )
        # what the rig plays in the periods ahead, oldest first (coefficients incl. the transient
        # correction): with update_delay_periods D an update lands D periods after the next
        # boundary, and until a new table lands the rig repeats the one it has
        # The start-up correction is for one period from rest; a rig that repeats the opening
        # table until the first update lands (D > 0) would replay it on a moving pump (7 % mean
        # error in period 1 instead of 1 %), so then the opening table is the periodic one.
        delay = int(self.settings.update_delay_periods)
        opening = self.coefficients + (start_up if delay == 0 else 0.0)
        self._committed: deque[np.ndarray] = deque([opening] * (1 + delay))
        self.initial_mean_duty = float(self.lifted.duty(self.coefficients).mean())
        self.periods_learned = 0
        self.periods_seen = 0
        self.last_update_s = 0.0
        self.last_learning_gain = 0.0
        self.last_update_cpu_s = 0.0
        self.last_active_bounds = 0

    @property
    def offset_duty(self) -> float:
        """Mean duty learned since the start (the role run-to-run's c has in paper mode)."""
        return float(self.lifted.duty(self.coefficients).mean()) - self.initial_mean_duty

    def removable_error(self, expected_lpm: np.ndarray, full_change: np.ndarray) -> np.ndarray:
        """The part of the period's relative error the full step would remove, on the model.

        What the gains weigh against the noise: where the reference is out of reach (a rig at
        its limits) the error that is left cannot be learned away, and judging the gain by it
        would keep large steps that only learn the noise.
        """
        lifted = self.lifted
        virtual_change = lifted.virtual_from_coefficients @ full_change
        flow_change = lifted.filtered(lifted.slope_at_flow(expected_lpm) * virtual_change)
        return flow_change / self.reference_lpm

    def period_gain(self, removable: np.ndarray, measured_lpm: np.ndarray) -> float:
        """One gain for the whole period: the share of its removable error the noise does not explain.

        Near 1 while the error is far above the noise (start, a new rig, a step in the load),
        down to learning_gain well before the noise floor (period_noise_margin: three times
        the harmonics' margin). It is the floor of every harmonic's gain, so a large error is
        learned in full everywhere, whatever moved it between harmonics (a rig whose gain is
        10 % off saturates at full duty and moves error into harmonics that showed none).
        """
        s = self.settings
        lifted = self.lifted
        noise = lifted.noise_variance(measured_lpm) * lifted.filtered_noise_factor
        inverse_square = float(np.mean(1.0 / self.reference_lpm**2))
        relative_noise = s.period_noise_margin * noise * inverse_square
        energy = float(np.mean(removable**2))
        share = relative_noise / energy if energy > 0.0 else 1.0
        return float(np.clip(1.0 - share, s.learning_gain, s.initial_learning_gain))

    def harmonic_gains(
        self, removable: np.ndarray, measured_lpm: np.ndarray, floor: float
    ) -> np.ndarray:
        """Learning gain per harmonic of the period (rfft bins), a Kalman gain on its error.

        Each harmonic's removable error is a constant the table should remove, seen each
        period through fresh sensor noise (variance R, from the measured flow's 40-400 Hz
        band, where the pump passes nothing). Its variance P starts at what the first learned
        period shows above the noise (|E|^2 - R) and shrinks as periods are averaged; the gain
        is P/(P + R), between `floor` (the period's gain) and initial_learning_gain. A harmonic
        with a clear error (the reference's) is learned in one or two periods; one that only
        holds noise is learned at the floor and takes in little of it (gain/(2 - gain) of its
        variance). Above learning_bandwidth_hz no harmonic is raised above the floor (P's
        resonance, where a clear error may be one the model's phase gets wrong). An error far
        above what P expects (a new rig, a step in the load) starts that harmonic again.
        """
        s = self.settings
        lifted = self.lifted
        power = np.abs(np.fft.rfft(removable)) ** 2
        noise = (lifted.noise_variance(measured_lpm) * removable.size
                 * float(np.mean(1.0 / self.reference_lpm**2)) * np.abs(lifted._filter_gain) ** 2)
        noise = np.maximum(s.noise_margin * noise, 1e-30)
        fresh = np.maximum(power - noise, 0.0)
        variance = self._error_variance
        if variance is None:
            variance = fresh
        else:
            surprise = power > CHANGE_THRESHOLD * (variance + noise)  # innovation test
            variance = np.where(surprise, np.maximum(fresh, variance), variance)
        gains = np.clip(variance / (variance + noise), floor, s.initial_learning_gain)
        gains[~self._gain_bins] = floor
        # above the learning band (P's resonance) a clear error may be one the model's phase
        # gets wrong: no boost there, the high-band safeguard and the period's gain rule it
        gains = floor + (gains - floor) * self._low_band
        self._error_variance = (1.0 - gains) * variance + gains**2 * noise / s.noise_margin
        band = self._gain_bins.copy()
        band[0] = False
        weight = float(power[band].sum())
        reported = float(gains[band] @ power[band] / weight) if weight > 0.0 else floor
        self.last_learning_gain = float(np.clip(reported, floor, s.initial_learning_gain))
        return gains

    def _filter_step(self, change: np.ndarray, magnitude: np.ndarray) -> np.ndarray:
        """A change of the coefficients filtered periodically (zero phase) and refit to the basis."""
        duty = self.lifted.basis @ change
        filtered = np.fft.irfft(np.fft.rfft(duty) * magnitude, n=duty.size)
        return self._basis_pinv @ filtered

    def _revert_if_worse(self, error_rows: np.ndarray, measured_lpm: np.ndarray) -> bool:
        """Global safeguard: back to the best table seen when the error is clearly worse.

        Clearly worse: more than twice the best period's mean-square error plus three times
        what the noise explains. Then the table goes back to that best one and `trust` (the
        scale of every shape step; the mean is still learned) is halved, so a model wrong
        enough to make the learning diverge somewhere stays within a factor of about two of
        the best error seen instead. The best is slowly forgotten (2 % a period), so a rig
        that changes is followed; trust recovers x1.25 a period while nothing gets worse.
        """
        lifted = self.lifted
        energy = float(np.mean(error_rows**2))
        noise = lifted.noise_variance(measured_lpm) * lifted.filtered_noise_factor
        noise *= float(np.mean(1.0 / self.reference_lpm[lifted.rows] ** 2))
        if self._best is not None:
            best_energy, best_coefficients = self._best
            if energy > 2.0 * best_energy + 3.0 * noise:
                # the best table's shape at the mean learned since (the mean is not in doubt)
                shift = float(np.mean(self.coefficients) - np.mean(best_coefficients))
                self.coefficients = np.clip(best_coefficients + shift, lifted.lower, lifted.upper)
                self.trust *= 0.5
                self.reverts += 1
                self._best = (best_energy * FORGET_PER_PERIOD, best_coefficients)
                return True
            self.trust = min(1.0, 1.25 * self.trust)
            if energy <= best_energy:
                self._best = (energy, self.coefficients.copy())
            else:
                self._best = (best_energy * FORGET_PER_PERIOD, best_coefficients)
        else:
            self._best = (energy, self.coefficients.copy())
        return False

    def _check_high_band(self, expected_lpm: np.ndarray, measured_lpm: np.ndarray) -> bool:
        """Safeguard of the learning above learning_bandwidth_hz; False: skip it this period.

        If the error above the band grew since the last step there (by more than its noise
        can explain), that step is undone and high_band_gain halved: a model whose phase is
        wrong near the resonance then stops learning there instead of diverging. Each step
        that does not make it worse lets the gain recover (x1.25, up to 1).
        """
        relative = (self.reference_lpm - expected_lpm) / self.reference_lpm
        spectrum = np.fft.rfft(relative)[self._high_bins]
        energy = float(2.0 * np.sum(np.abs(spectrum) ** 2) / relative.size**2)
        noise = (self.lifted.noise_variance(measured_lpm) * self._high_noise_factor
                 * float(np.mean(1.0 / self.reference_lpm**2)))
        before = self._high_energy_before
        if before is not None and energy > 1.3 * before + 2.0 * noise:
            lifted = self.lifted
            self.coefficients = np.clip(self.coefficients - self._last_high_step, lifted.lower, lifted.upper)
            self.high_band_gain = max(self.high_band_gain * 0.5, 1e-3)
            self.high_band_backoffs += 1
            self._last_high_step = np.zeros(lifted.size)
            # the error was measured on the step just undone: the next period (played without
            # it) sets the level the next step is judged by
            return False
        if before is not None:
            self.high_band_gain = min(1.0, 1.25 * self.high_band_gain)
        self._high_energy_before = energy
        return True

    def table(self) -> np.ndarray:
        """Duty table to publish now (within the actuator's limits by construction).

        Played from the next boundary when update_delay_periods is 0 (the rig waits for the
        update, as the lockstep simulation does), D periods later otherwise.

        The learning works on the effective duty (the dead band taken out); the table is its
        inverse, so the commanded duty steps across the dead band where the effective one
        passes the zero-flow point.
        """
        return self._duty_of(self._committed[-1])

    def _duty_of(self, coefficients: np.ndarray) -> np.ndarray:
        effective = self.lifted.duty(coefficients)
        return self.model.actuator.clip(self.model.duty_for_effective(effective))

    def update(self, measured_lpm: np.ndarray) -> np.ndarray:
        """One learning step from one measured period (l/min); returns the next table."""
        started, started_cpu = time.perf_counter(), time.thread_time()
        measured = np.asarray(measured_lpm, dtype=float)
        if measured.shape != self.reference_lpm.shape or not np.all(np.isfinite(measured)):
            raise PumpConfigError(
                "measured_lpm", f"shape {measured.shape}", f"{self.reference_lpm.size} finite samples"
            )
        lifted = self.lifted
        played_coefficients = self._committed.popleft()
        # steady-state estimate for z: the model's periodic flow plus what the model missed
        # in the period just played (measured minus its trial prediction from the start state;
        # with a delayed update the table played is an older one than z, which is why the
        # estimate is built for z rather than taken from the measured error as it is)
        predicted = lifted.flow(played_coefficients, self.start_state)
        missed = lifted.filtered(measured - predicted)
        expected = lifted.filtered(lifted.flow(self.coefficients)) + missed
        error = lifted.relative_error_rows(expected, self.reference_lpm)
        self.last_error_rows = error
        learn = self.periods_seen >= self.settings.skip_periods
        if learn and self._revert_if_worse(error, measured):
            learn = False
        if learn:
            target = lifted.optimise(
                self.reference_lpm, self.coefficients, self.settings.learning_iterations,
                self.settings.regularisation, filtered_offset_lpm=missed, warm="learning",
            )
            full_change = target - self.coefficients
            removable = self.removable_error(expected, full_change)
            gains = self.harmonic_gains(removable, measured, self.period_gain(removable, measured))
            high_allowed = self._check_high_band(expected, measured)
            low_gain = gains * self._low_band
            low_gain[0] = 0.0  # the mean is learned on its own below
            low = self._filter_step(full_change, low_gain)
            if high_allowed:
                high = self._filter_step(full_change, gains * self.high_band_gain * (1.0 - self._low_band))
            else:
                high = np.zeros_like(full_change)
            # the mean of a period is measured with little noise (1000 samples), so it is
            # learned with its own, larger gain and not scaled by trust: slow drift is followed
            mean_gain = max(float(gains[0]), self.settings.mean_learning_gain)
            step = self.trust * (low + high) + mean_gain * float(np.mean(full_change))
            self._last_high_step = self.trust * high
            self.coefficients = np.clip(self.coefficients + step, lifted.lower, lifted.upper)
            self.periods_learned += 1
            # limits the period's optimum presses against (where the reference is out of reach)
            pressed = (target <= lifted.lower + 1e-6) | (target >= lifted.upper - 1e-6)
            self.last_active_bounds = int(np.sum(pressed))
        self._played(played_coefficients)
        self.last_update_s = time.perf_counter() - started
        self.last_update_cpu_s = time.thread_time() - started_cpu
        return self.table()

    def _commit_next(self) -> None:
        """The next table: z plus the transient correction from the state it will start in."""
        lifted = self.lifted
        state = self.start_state
        for ahead in self._committed:  # tables already on their way play first
            state = lifted.next_state(state, self.model.actuator.quantise(self._duty_of(ahead)))
        correction = lifted.transient_correction(
            self.coefficients, state, self.reference_lpm, self.settings.regularisation,
            trial_weight=self.settings.transient_weight, iterations=self.settings.transient_iterations,
        )
        self._committed.append(self.coefficients + correction)

    def period_not_learned(self) -> np.ndarray:
        """A period was played but not measured well enough to learn from (the supervisor's
        checks refused it): the rig repeated what it had, so the plant state moves on with it.

        Without this the model's state would lag the rig by a period after every skipped one,
        and the next transient correction would be aimed at the wrong state. Returns the table
        to publish (the same learned table, corrected for the state it will start in).
        """
        self._played(self._committed.popleft())
        return self.table()

    def _played(self, played_coefficients: np.ndarray) -> None:
        """A period played with these coefficients is over: move the plant state on, commit the next."""
        played = self.model.actuator.quantise(self._duty_of(played_coefficients))
        self.start_state = self.lifted.next_state(self.start_state, played)
        self.periods_seen += 1
        self._commit_next()

    def state(self) -> dict[str, float | int | str]:
        """Plain-data state for status topics."""
        return {
            "mode": self.name,
            "periods_learned": self.periods_learned,
            "offset_duty": self.offset_duty,
            "active_bounds": self.last_active_bounds,
            "learning_gain": self.last_learning_gain,
            "high_band_gain": self.high_band_gain,
            "high_band_backoffs": self.high_band_backoffs,
            "trust": self.trust,
            "reverts": self.reverts,
            "basis_size": self.lifted.size,
            "last_update_ms": 1e3 * self.last_update_s,
        }


def make_ilc_controller(
    model: PumpModel, waveform: FourierWaveform, rate_hz: float = 1000.0, settings: IlcSettings | None = None
) -> IterativeLearningController:
    """The ILC with default settings (the name the node graph looks up)."""
    return IterativeLearningController(model, waveform, rate_hz, settings)

"""Iterative learning control: the input learned period by period, within the actuator's limits.

Each period k (duty table u_k = B z_k + B d_k played from plant state s_k):
1. Steady-state estimate: the measured flow, minus the transient the model predicts for that
   period (played from s_k) relative to the periodic steady state of z_k. The rig is never
   reset, and P's 6.3 Hz resonance (damping 0.03) rings for periods after a table change;
   learning from ringing periods as if they were steady would chase its own transients.
   With a known sensor (SensorDynamics: the flowmeter's output filter and delay) the model
   predicts the flow in the loop, the prediction is compared with the measurement through
   the sensor as it ran (its filter and delay over the model's flow of the period before and
   this one: the sensor is causal, its picture of a period starts with the end of the last),
   and what the model missed is taken back through its inverse (in the metric's band): the
   flow before the sensor is what follows the reference.
2. Full step on the periodic table z: the least-squares step over the whole period on the
   lifted, periodic, linearised model corrected by the rig's measured response,

       dz = argmin_dz || e_k - J_k dz ||^2 + lam ||dz||^2   (no limits: linear in e_k),

   e_k the relative error of the steady-state estimate after the paper's 10 Hz zero-phase
   filter (the metric); what it would remove, J_k dz, per harmonic, is the law's measurement.
3. Learning law (learning_law.py): per harmonic of the period a Kalman filter on the error the
   table still has to remove, seen through the sensor noise (gain ~1 while the error stands
   above the noise, falling as 1/k as the noise is averaged out), a second one on the rig's
   response over the model's at each harmonic of the virtual flow, and a chi-square test on
   the innovation that restarts fast learning when the rig changes. The table takes the
   bounded least-squares step that removes the law's estimate on the corrected model, with
   the expected error from the response's uncertainty in the cost; z stays within the limits.
4. Transient correction d_{k+1} for the next period only (from the model's state s_{k+1}):
   it cancels what the change of table would ring, and at start-up (pump at rest) spends
   the first period reaching the periodic state so no transient is left to the next.

- Robustness (Q) filter: the input lives on a periodic cubic B-spline basis (knots_per_period
  knots over the period: 50, every 20 ms at 60 beats/min; nothing above about half the knot
  rate is learned, 25 Hz there). The count is per period, not per second: the waveform's
  harmonics scale with the heart rate, and 20 ms knots at 75 beats/min (40 knots) could not go
  below 0.343 % on the fistula waveform, 9 % above the plant's optimum, 50 knots 0.335 %; the
  update costs what it does at 60 beats/min at every rate (50 coefficients). The
  error is filtered at 10 Hz, nothing above twice the metric's cutoff is learned, and lam
  damps directions the cost barely sees (it vanishes at the fixed point).
- Limits: B-spline rows are convex combinations, so bounded coefficients give a duty within
  the actuator's range (one quadrant: u >= 0; four: -1..1); nothing winds up. The learning
  works on the effective duty, the pump's dead band (PumpModel.zero_flow_duty) taken out,
  and the table is its inverse. Where the reference is out of reach the fixed point is the
  constrained least-squares optimum of the period on the model.
- The mean is one direction of the basis and one harmonic (bin 0) of the law, so there is no
  separate run-to-run loop; offset_duty reports the learned change of the mean duty.
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass, fields

import numpy as np
from scipy import linalg

from ..errors import PumpConfigError, require_range
from ..model import PumpModel
from ..sensor import SensorDynamics, SensorLine
from ..waveform import FourierWaveform
from .inversion import periodic_inversion_duty
from .learning_law import HarmonicLearningLaw, LawSettings, ratio_prior_variance
from .lifted import LiftedWiener
from .model_check import ModelCheck
from .periodic import cubic_bspline_basis, fit_to_basis

MIN_SENSOR_GAIN = 1e-3  # the sensor's response is inverted only in the metric's band, floored here


@dataclass(frozen=True)
class BandRows:
    """Band bins of the cost rows' rfft and back; with the map's slope over the reference
    (scale, per row) between the virtual flow x and the relative flow error. A plain object,
    not a closure: the law keeps to_flow, and the controller goes through pickle whole."""

    rows: int
    band: int
    scale: np.ndarray | None = None

    def rows_of(self, bins: np.ndarray) -> np.ndarray:
        padded = np.zeros((self.rows // 2 + 1, *bins.shape[1:]), dtype=complex)
        padded[: self.band] = bins
        return np.fft.irfft(padded, n=self.rows, axis=0)

    def to_virtual(self, bins: np.ndarray) -> np.ndarray:
        return np.fft.rfft(self.rows_of(bins) / self.scale)[: self.band]

    def to_flow(self, bins: np.ndarray) -> np.ndarray:
        return np.fft.rfft(self.rows_of(bins) * self.scale)[: self.band]


@dataclass(frozen=True)
class IlcSettings:
    """Tuning of the learning (units in the names); the law's fields are LawSettings'."""

    mean_drift_per_period: float = LawSettings.mean_drift_per_period
    shape_drift_per_period: float = LawSettings.shape_drift_per_period
    false_alarm_per_period: float = LawSettings.false_alarm_per_period
    model_uncertainty: float = LawSettings.model_uncertainty
    resonance_uncertainty: float = LawSettings.resonance_uncertainty
    damping_uncertainty: float = LawSettings.damping_uncertainty
    mismatch_tolerance: float = LawSettings.mismatch_tolerance
    knots_per_period: int = 50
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
        self.law()  # refuses the law's fields out of range, naming them
        if int(self.knots_per_period) != self.knots_per_period:
            raise PumpConfigError("ilc.knots_per_period", self.knots_per_period, "an integer 4..500")
        require_range("ilc.knots_per_period", self.knots_per_period, 4, 500)
        require_range("ilc.regularisation", self.regularisation, 0.0, 1.0, low_open=True)
        require_range("ilc.row_step", self.row_step, 1, 50)
        require_range("ilc.metric_cutoff_hz", self.metric_cutoff_hz, 1.0, 100.0)
        require_range("ilc.initial_iterations", self.initial_iterations, 0, 50)
        require_range("ilc.transient_weight", self.transient_weight, 0.0, 10.0)
        require_range("ilc.transient_iterations", self.transient_iterations, 1, 10)
        require_range("ilc.skip_periods", self.skip_periods, 0, 100)
        require_range("ilc.learning_iterations", self.learning_iterations, 1, 10)
        if int(self.update_delay_periods) != self.update_delay_periods:
            raise PumpConfigError("ilc.update_delay_periods", self.update_delay_periods, "an integer 0..3")
        require_range("ilc.update_delay_periods", self.update_delay_periods, 0, 3)

    def law(self) -> LawSettings:
        """The learning law's settings (learning_law.LawSettings)."""
        names = {f.name for f in fields(LawSettings)}
        return LawSettings(**{name: getattr(self, name) for name in names})


class IterativeLearningController:
    """Model-based, bounded ILC with the table()/update(measured_lpm) protocol."""

    name = "ilc"

    def __init__(
        self,
        model: PumpModel,
        waveform: FourierWaveform,
        rate_hz: float = 1000.0,
        settings: IlcSettings | None = None,
        sensor: SensorDynamics | None = None,
    ):
        self.model = model
        self.settings = settings or IlcSettings()
        self.rate_hz = float(rate_hz)
        self.waveform = waveform
        self.sensor = sensor
        low_flow, high_flow = model.flow_range_lpm()
        waveform.check_feasible(high_flow, low_flow)
        _, self.reference_lpm = waveform.sample(rate_hz)
        samples = self.reference_lpm.size
        count = min(int(self.settings.knots_per_period), samples)
        self.lifted = LiftedWiener(
            model, rate_hz, cubic_bspline_basis(samples, count), self.settings.row_step,
            self.settings.metric_cutoff_hz,
        )
        bins = np.fft.rfftfreq(samples, d=1.0 / rate_hz)
        self._band = bins <= 2.0 * self.settings.metric_cutoff_hz  # beyond: nothing is learned
        self._rows = self.lifted.rows.size
        self._row_band = int(self._band.sum())  # the same harmonics of the cost rows' series
        self._sensor_response = (
            np.ones(bins.size, dtype=complex) if sensor is None else sensor.response(rate_hz)(bins)
        )
        gain = np.abs(self._sensor_response)
        safe = np.where(gain > MIN_SENSOR_GAIN, self._sensor_response, 1.0)
        self._sensor_inverse = np.where(gain > MIN_SENSOR_GAIN, 1.0 / safe, 0.0)
        law = self.settings.law()
        harmonics_hz = np.arange(self._row_band) / waveform.period_s
        self.law = HarmonicLearningLaw(
            self._row_band, self._rows, law,
            ratio_prior_variance(model, harmonics_hz, law),
            change_prior_variance=np.maximum(ratio_prior_variance(model, harmonics_hz, law),
                                             ratio_prior_variance(model, harmonics_hz, LawSettings())),
            delay_periods=self.settings.update_delay_periods,
        )
        self.harmonic_hz = bins[self._band]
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
        # boundary, and until a new table lands the rig repeats the one it has.
        # The start-up correction is for one period from rest; a rig that repeats the opening
        # table until the first update lands (D > 0) would replay it on a moving pump (7 % mean
        # error in period 1 instead of 1 %), so then the opening table is the periodic one.
        delay = int(self.settings.update_delay_periods)
        opening = self.coefficients + (start_up if delay == 0 else 0.0)
        self._committed: deque[np.ndarray] = deque([opening] * (1 + delay))
        self.removable_noise_gain = self._removable_noise_gain()
        self._virtual_spectrum = np.fft.rfft(self.lifted.filtered_virtual_rows, axis=0)[: self._row_band]
        self._quantisation_floor = self._quantisation_noise()
        self.model_check = ModelCheck(
            self.harmonic_hz, self.harmonic_hz <= self.settings.metric_cutoff_hz, *self._missed_noise(),
            tolerance=law.mismatch_tolerance,
        )
        self.initial_mean_duty = float(self.lifted.duty(self.coefficients).mean())
        self.periods_learned = 0
        self.periods_seen = 0
        self.last_update_s = 0.0
        self.last_update_cpu_s = 0.0
        self.last_active_bounds = 0
        self.last_noise_rms_lpm = 0.0
        # the model's flow in the loop over the period played last (l/min): the sensor's picture
        # of a period starts with the end of the one before (None: taken as periodic)
        self._previous_predicted: np.ndarray | None = model.nonlinearity.physical_flow(
            np.zeros(samples)) if sensor is not None else None
        self._sensor_line = None if sensor is None else SensorLine(sensor, rate_hz)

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

    def noise_bins(self, noise_variance_lpm2: float, relative: bool) -> np.ndarray:
        """R_h: variance of one period's rfft bin in the band, for white sensor noise sigma^2.

        relative=False: the metric-filtered measured flow (N sigma^2 |L_h|^2). relative=True:
        the removable error, whose noise is the sensor's carried through the whole chain (metric
        filter, the sensor's inverse, the division by the reference, the least-squares step and
        the model's response): sigma^2 times `removable_noise_gain` (computed once, exactly, on
        the linearised step), which is not the bin's share of white noise: the step spreads
        noise into the mean and takes little of it above the metric's cutoff.
        """
        if relative:
            return noise_variance_lpm2 * self.removable_noise_gain + self._quantisation_floor
        filter_gain = np.abs(self.lifted._filter_gain[self._band]) ** 2
        return noise_variance_lpm2 * self.reference_lpm.size * filter_gain

    def _removable_noise_gain(self) -> np.ndarray:
        """Per band bin: variance of the removable error per unit variance of white sensor noise.

        The chain noise -> metric filter and sensor inverse -> relative error rows -> what the
        unbounded step removes, J (J'J + lam I)^-1 J' -> rfft bin of the rows, linearised at the
        model's periodic flow of the opening table, as a (bins x N) matrix T; the gain is
        sum_t |T_ht|^2.
        """
        lifted = self.lifted
        reference = self.reference_lpm
        samples = reference.size
        flow = lifted.filtered(lifted.flow(self.coefficients))
        jacobian = lifted.jacobian(flow, reference)
        factor = lifted.normal_factor(jacobian, self.settings.regularisation)
        step = linalg.cho_solve((factor, False), jacobian.T)  # (size, rows)
        kernel = np.fft.irfft(lifted._filter_gain * self._sensor_inverse, n=samples)
        rows = lifted.rows
        noise_rows = kernel[(rows[:, None] - np.arange(samples)[None, :]) % samples] / reference[rows, None]
        response = np.fft.rfft(jacobian, axis=0)[: self._row_band]  # (bins, size)
        chain = (response @ step) @ noise_rows  # (bins, N)
        return np.sum(np.abs(chain) ** 2, axis=1)

    def _quantisation_noise(self) -> np.ndarray:
        """Per band bin: the table's PWM rounding (uniform, step 1/levels) as a removable-error variance.

        Its variance (1/levels)^2/12 per sample, in counts, through P at each harmonic and the
        map's slope, taken as a flow noise of that spectrum through the same chain as the
        sensor's (the floor of R when the sensor is quiet: without it a noise-free rig would
        take the rounding of each new table for a change of the rig).
        """
        lifted = self.lifted
        model = self.model
        step_counts = float(model.counts_from_duty(1.0 / model.actuator.levels))
        flow = lifted.filtered(lifted.flow(self.coefficients))
        slope = float(np.mean(lifted.slope_at_flow(flow) ** 2))
        frequency = np.arange(self._row_band) / self.waveform.period_s
        plant = np.abs(lifted.plant_response(frequency)) ** 2
        return step_counts**2 / 12.0 * slope * plant * self.removable_noise_gain

    def _missed_noise(self) -> tuple[np.ndarray, np.ndarray]:
        """Per band bin of what the model missed (x units, ModelCheck): its variance per unit
        variance of white sensor noise, and the PWM rounding's variance.

        Sensor noise: through the metric filter and the sensor's inverse to the cost rows, over
        the map's slope there (at the model's periodic flow of the opening table), rfft of the
        rows: a (bins x N) matrix T, gain sum_t |T_ht|^2. The rounding (uniform, step 1/levels,
        variance step^2/12 per sample in counts) through P and the metric filter the same way.
        """
        lifted = self.lifted
        samples = self.reference_lpm.size
        rows = lifted.rows
        slope = lifted.slope_at_flow(lifted.filtered(lifted.flow(self.coefficients))[rows])
        frequency = np.fft.rfftfreq(samples, d=1.0 / self.rate_hz)

        def gain(response: np.ndarray, per_row: np.ndarray) -> np.ndarray:
            kernel = np.fft.irfft(response, n=samples)
            chain = kernel[(rows[:, None] - np.arange(samples)[None, :]) % samples] * per_row[:, None]
            return np.sum(np.abs(np.fft.rfft(chain, axis=0)[: self._row_band]) ** 2, axis=1)

        sensor = gain(lifted._filter_gain * self._sensor_inverse, 1.0 / slope)
        step_counts = float(self.model.counts_from_duty(1.0 / self.model.actuator.levels))
        rounding = step_counts**2 / 12.0 * gain(lifted._filter_gain * lifted.plant_response(frequency),
                                                np.ones(rows.size))
        return sensor, rounding

    def _prediction_error(self, missed: np.ndarray, expected: np.ndarray,
                          predicted_virtual: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """What the model missed of the played period and the played table's virtual flow as it
        predicted it, in x bins (model_check.py; the law measures g from them as well)."""
        lifted, band, rows = self.lifted, self._row_band, self.lifted.rows
        missed_x = np.fft.rfft(missed[rows] / lifted.slope_at_flow(expected[rows]))[:band]
        played = lifted.filtered(predicted_virtual)
        return missed_x, np.fft.rfft(played[rows])[:band]

    def _transient_uncertainty(self, played_coefficients: np.ndarray,
                               played_virtual: np.ndarray) -> np.ndarray:
        """Variance (x bins) of the model's error on the transient of the played period.

        The period started where the model's state said, not on the table's periodic orbit: x
        = X_periodic + T, T = the free response of the start state's offset from the orbit. T is
        no periodic signal, so the rig's response over the model's at the harmonics (g) does not
        scale it, and the model's start state is its own estimate; its error is taken as large as
        the model's stated response errors allow (ratio prior variance |T_h|^2). After a start
        from rest, with a late update, a resonance misplaced by 10 % had read as g^ 166 deg off
        at 7 Hz from the first period alone (sd 0.24) and rung for 10 periods.
        """
        lifted, band, rows = self.lifted, self._row_band, self.lifted.rows
        # played_virtual: the table played from the model's start state (update() has it)
        transient = played_virtual - lifted.virtual_flow(played_coefficients)
        spectrum = np.fft.rfft(lifted.filtered(transient)[rows])[:band]
        return self.law.ratio_prior_variance * np.abs(spectrum) ** 2

    def _through_sensor(self, flow_lpm: np.ndarray, previous_lpm: np.ndarray | None = None) -> np.ndarray:
        """The flow as the sensor shows it (l/min).

        previous_lpm: the flow over the period before. The sensor (filter and delay) is causal,
        so the first tens of ms of its picture of a period are the end of the last one; when
        the table or the transient changes from one period to the next, taking the period as
        periodic (its own end standing for the last's) puts the difference of the two ends,
        blown up by the sensor's inverse, into what the model missed (with a 10 Hz filter and
        a few ms of delay, period 2's step was 3-7 times period 1's error). Without it (None):
        periodic.
        """
        if self.sensor is None:
            return flow_lpm
        if previous_lpm is None:
            return np.fft.irfft(np.fft.rfft(flow_lpm) * self._sensor_response, n=flow_lpm.size)
        line = self._sensor_line
        line.reset(float(previous_lpm[0]))
        line.run(previous_lpm)
        return line.run(flow_lpm)

    def carry_sensor_history(self, old: IterativeLearningController) -> None:
        """A rebuilt ILC on the running rig: the flow the sensor last saw is the old one's (the
        same period length), else the periodic picture (None)."""
        previous = old._previous_predicted
        same = previous is not None and previous.size == self.reference_lpm.size and self.sensor is not None
        self._previous_predicted = previous.copy() if same else None

    def _before_sensor(self, filtered_lpm: np.ndarray) -> np.ndarray:
        """A metric-filtered difference of measured flows taken back to the flow in the loop."""
        if self.sensor is None:
            return filtered_lpm
        return np.fft.irfft(np.fft.rfft(filtered_lpm) * self._sensor_inverse, n=filtered_lpm.size)

    def noise_in_loop_lpm(self, noise_lpm: np.ndarray) -> np.ndarray:
        """One period of sensor noise as a table learned at gain 1 would put it into the flow in
        the loop: metric-filtered, taken back through the sensor's inverse, within the band
        that is learned (l/min, periodic)."""
        noise = np.asarray(noise_lpm, dtype=float)
        bins = np.fft.rfft(noise) * self.lifted._filter_gain * self._sensor_inverse
        bins[~self._band] = 0.0
        return np.fft.irfft(bins, n=noise.size)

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
        # in the period just played (measured minus its trial prediction from the start state,
        # seen through the sensor; with a delayed update the table played is an older one than
        # z, which is why the estimate is built for z rather than taken as measured)
        predicted_virtual = lifted.virtual_flow(played_coefficients, self.start_state)
        predicted = self.model.nonlinearity.physical_flow(predicted_virtual)
        # the model's prediction is compared with the measurement through the sensor as it
        # ran (from the period before); what it missed, err, repeats from period to period
        # (what changes between periods is the model's: the table and its transient), so
        # measured - S(previous, predicted) = S(err) and err comes back through the inverse
        predicted_measured = lifted.filtered(self._through_sensor(predicted, self._previous_predicted))
        if self.sensor is not None:
            self._previous_predicted = predicted
        measured_filtered = lifted.filtered(measured)
        missed = self._before_sensor(measured_filtered - predicted_measured)
        expected = lifted.filtered(lifted.flow(self.coefficients)) + missed
        error = lifted.relative_error_rows(expected, self.reference_lpm)
        self.last_error_rows = error
        noise = lifted.noise_variance(measured)
        self.last_noise_rms_lpm = float(np.sqrt(noise))
        if self.periods_seen >= self.settings.skip_periods:
            missed_x, table_x = self._prediction_error(missed, expected, predicted_virtual)
            self.law.observe_table(missed_x, table_x, self.model_check.variance(noise)
                                   + self._transient_uncertainty(played_coefficients, predicted_virtual))
            step = self._learning_step(expected, error, noise)
            self.coefficients = np.clip(self.coefficients + step, lifted.lower, lifted.upper)
            self.periods_learned += 1
            self.model_check.add(missed_x, table_x, noise)
        self._played(played_coefficients)
        self.last_update_s = time.perf_counter() - started
        self.last_update_cpu_s = time.thread_time() - started_cpu
        return self.table()

    def _learning_step(self, expected: np.ndarray, error: np.ndarray, noise: np.ndarray) -> np.ndarray:
        """The law's step on the model corrected by the rig's measured response (see module doc).

        The plant acts harmonic by harmonic on the virtual flow x (before the map), so the
        rig's response over the model's, g, is one number per harmonic of x: the corrected
        lifted model is F_c = F + irfft((g^ - 1) rfft(F)), J_c = diag(slope/ref) F_c. The full
        step on it gives the removable error m (relative error rows, per harmonic); the law
        says how much of it to remove (theta^); the step taken is the bounded least-squares
        one that removes theta^ with the expected error from the uncertainty of g added to the
        cost, E|(g - g^) x_h|^2 = var g_h |x_h|^2 (weighted by the map's slope over the
        reference): where the rig's response is uncertain (near a resonance the model may
        misplace) the step is small until the response has been measured.
        """
        lifted, law, band, rows = self.lifted, self.law, self._row_band, self._rows
        virtual = lifted.filtered_virtual_rows
        spectrum = self._virtual_spectrum  # rfft over the cost rows, band bins (bins, size)
        scale = lifted.slope_at_flow(expected[lifted.rows]) / self.reference_lpm[lifted.rows]

        rows_of = BandRows(rows, band).rows_of
        between = BandRows(rows, band, scale)  # x bins <-> relative flow bins (the law keeps it)
        corrected = virtual + rows_of((law.ratio - 1.0)[:, None] * spectrum)
        jacobian = scale[:, None] * corrected
        reg = self.settings.regularisation
        # the full step without the limits: what the model could remove is linear in the error,
        # so the law's prediction (m - what the step took) holds where the limits bind too;
        # the limits act on the step the table takes
        full = linalg.cho_solve((lifted.normal_factor(jacobian, reg), False), jacobian.T @ error)
        target = self.coefficients + full
        pressed = (target <= lifted.lower + 1e-6) | (target >= lifted.upper - 1e-6)
        self.last_active_bounds = int(np.sum(pressed))  # where the reference is out of reach
        removable = np.fft.rfft(jacobian @ full)[:band]
        virtual_scale = float(np.sqrt(np.mean(scale**2)))
        theta = law.step(
            removable, self.noise_bins(noise, relative=True),
            to_virtual=between.to_virtual, to_flow=between.to_flow,
            virtual_scale=virtual_scale, table_virtual=spectrum @ self.coefficients,
        )
        weight = np.full(band, 2.0)
        weight[0] = 1.0  # Parseval over the rows' rfft
        uncertainty = (virtual_scale**2 / rows) * np.real(
            spectrum.conj().T @ ((weight * law.ratio_variance)[:, None] * spectrum))
        step = lifted.bounded_step(
            self.coefficients, rows_of(theta), jacobian, reg, warm="law",
            factor=lifted.normal_factor(jacobian, reg, extra=uncertainty),
        ).coefficients
        law.taken(np.fft.rfft(jacobian @ step)[:band], np.fft.rfft(virtual @ step)[:band])
        return step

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
        played = self._committed.popleft()
        self.law.not_learned()
        if self.sensor is not None:
            self._previous_predicted = self.lifted.flow(played, self.start_state)
        self._played(played)
        return self.table()

    def _played(self, played_coefficients: np.ndarray) -> None:
        """A period played with these coefficients is over: move the plant state on, commit the next."""
        played = self.model.actuator.quantise(self._duty_of(played_coefficients))
        self.start_state = self.lifted.next_state(self.start_state, played)
        self.periods_seen += 1
        self._commit_next()

    def _weighted_gain(self) -> float:
        """The share of this period's removable error the law learned: its gains weighted by
        the error's power per harmonic (near 1 far above the noise, falling as it averages)."""
        gains, power = self.law.last_gain, np.abs(self.law.last_measured) ** 2
        total = float(power.sum())
        return float(gains @ power / total) if total > 0.0 else float(np.mean(gains))

    def model_mismatch(self) -> str:
        """What the model's prediction errors say of it ('' if it predicts the rig): the test of
        model_check.py over the harmonics up to the metric's cutoff (above it a ratio says
        nothing a user can act on), over the periods this controller learned."""
        return self.model_check.report()

    def state(self) -> dict[str, float | int | str]:
        """Plain-data state for status topics."""
        gains = self.law.last_gain
        return {
            "mode": self.name,
            "periods_learned": self.periods_learned,
            "offset_duty": self.offset_duty,
            "active_bounds": self.last_active_bounds,
            "learning_gain": self._weighted_gain(),
            "mean_learning_gain": float(gains[0]),
            "changes_detected": self.law.changes_detected,
            "innovation_chi2": self.law.last_statistic,
            "noise_rms_lpm": self.last_noise_rms_lpm,
            "model_gain_ratio": float(np.abs(self.law.ratio[0])),
            "model_mismatch": self.model_mismatch(),
            "basis_size": self.lifted.size,
            "last_update_ms": 1e3 * self.last_update_s,
        }


def make_ilc_controller(
    model: PumpModel, waveform: FourierWaveform, rate_hz: float = 1000.0, settings: IlcSettings | None = None,
    sensor: SensorDynamics | None = None,
) -> IterativeLearningController:
    """The ILC with default settings (the name the node graph looks up)."""
    return IterativeLearningController(model, waveform, rate_hz, settings, sensor)

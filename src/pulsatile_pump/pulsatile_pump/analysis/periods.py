"""Cut a recorded periodic run at its period-start events and score every period.

Each period gets the paper's metric (core.metrics.period_error: relative error after the
10 Hz zero-phase Butterworth, mean, max and time of max), RMS and normalised RMS error, the
mean-flow error, the pulsatility index measured vs target, the signed errors at peak systole,
end systole and end diastole, and how much of the period the duty spent at its limits.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from ..core.metrics import period_error, periodic_zero_phase_lowpass
from ..core.model import Actuator, PumpModel
from ..core.period_check import assemble_period, fill_missing
from .bag_reader import BagFormatError, PeriodStart, RunRecord

if TYPE_CHECKING:
    from .period_log import ErrorTrace, PeriodLog

PERIOD_LENGTH_TOLERANCE = 0.01
"""A period missing up to 1 % of its samples (dropped blocks) is filled periodically for the
metrics; one missing more (a gap, the cut of a crash) is left out and noted."""


@dataclass(frozen=True)
class Landmarks:
    """Instants of the target waveform within a period (s from the period start).

    peak_systole: maximum of the target. end_systole: the dicrotic notch (first local minimum
    after the peak) when the waveform has one, else the steepest point of its falling limb.
    end_diastole: the foot of the systolic upstroke (last local minimum before the peak).
    """

    peak_systole_s: float
    end_systole_s: float
    end_diastole_s: float


def _local_minima(values: np.ndarray) -> np.ndarray:
    previous, following = np.roll(values, 1), np.roll(values, -1)
    return np.flatnonzero((values < previous) & (values <= following))


def reference_landmarks(reference_lpm: np.ndarray, rate_hz: float) -> Landmarks:
    """Peak systole, end systole and end diastole of one period of the target (cyclic)."""
    ref = np.asarray(reference_lpm, dtype=float)
    n = ref.size
    peak = int(np.argmax(ref))
    minima = _local_minima(ref)
    after = (minima - peak) % n
    before = (peak - minima) % n
    if minima.size >= 2:
        end_systole = int(minima[np.argmin(after)])
    else:
        slope = np.gradient(np.roll(ref, -peak))
        falling = slope[: max(int(((minima[0] - peak) % n) if minima.size else n), 2)]
        end_systole = (peak + int(np.argmin(falling))) % n
    end_diastole = int(minima[np.argmin(before)]) if minima.size else int(np.argmin(ref))
    return Landmarks(peak / rate_hz, end_systole / rate_hz, end_diastole / rate_hz)


@dataclass(frozen=True)
class Period:
    """One recorded period on the nominal grid (time from its start, s)."""

    index: int
    start_time_s: float
    rate_hz: float
    flow_lpm: np.ndarray
    reference_lpm: np.ndarray
    duty: np.ndarray | None
    duty_table: np.ndarray | None
    duty_offset: float | None
    feedforward: np.ndarray | None
    filled_samples: int = 0

    @property
    def t_s(self) -> np.ndarray:
        """Sample times from the period start (s)."""
        return np.arange(self.flow_lpm.size) / self.rate_hz

    @property
    def filtered_lpm(self) -> np.ndarray:
        """Measured flow after the paper's 10 Hz zero-phase filter (periodic)."""
        return periodic_zero_phase_lowpass(self.flow_lpm, self.rate_hz)


@dataclass(frozen=True)
class PeriodMetrics:
    """Scores of one period; percentages relative to the target, flows in l/min."""

    period_index: int
    start_time_s: float
    mean_pct: float
    max_pct: float
    t_max_s: float
    rms_lpm: float
    nrms_pct: float
    mean_flow_error_lpm: float
    mean_flow_lpm: float
    target_mean_flow_lpm: float
    pi_measured: float
    pi_target: float
    peak_systole_error_pct: float
    end_systole_error_pct: float
    end_diastole_error_pct: float
    duty_min: float
    duty_max: float
    clipped_low_pct: float
    clipped_high_pct: float

    def as_dict(self) -> dict[str, float]:
        """Plain dict (CSV rows, comparison with the live metrics)."""
        return asdict(self)


METRIC_UNITS: dict[str, str] = {
    "mean_pct": "%",
    "max_pct": "%",
    "t_max_s": "s",
    "rms_lpm": "l/min",
    "nrms_pct": "%",
    "mean_flow_error_lpm": "l/min",
    "mean_flow_lpm": "l/min",
    "target_mean_flow_lpm": "l/min",
    "pi_measured": "",
    "pi_target": "",
    "peak_systole_error_pct": "%",
    "end_systole_error_pct": "%",
    "end_diastole_error_pct": "%",
    "duty_min": "duty",
    "duty_max": "duty",
    "clipped_low_pct": "% of period",
    "clipped_high_pct": "% of period",
}


def score_period(period: Period, landmarks: Landmarks, actuator: Actuator) -> PeriodMetrics:
    """All metrics of one period."""
    error = period_error(period.flow_lpm, period.reference_lpm, period.rate_hz)
    filtered = period.filtered_lpm
    ref = period.reference_lpm
    relative = 100.0 * (filtered - ref) / ref

    def at(t_s: float) -> float:
        return float(relative[round(t_s * period.rate_hz) % ref.size])

    mean_flow = float(period.flow_lpm.mean())
    if period.duty is not None and period.duty.size:
        half_step = 0.5 / actuator.levels
        duty_min, duty_max = float(period.duty.min()), float(period.duty.max())
        low = 100.0 * float(np.mean(period.duty <= actuator.duty_min + half_step))
        high = 100.0 * float(np.mean(period.duty >= actuator.duty_max - half_step))
    else:
        duty_min = duty_max = low = high = float("nan")
    return PeriodMetrics(
        period_index=period.index,
        start_time_s=period.start_time_s,
        mean_pct=error.mean_pct,
        max_pct=error.max_pct,
        t_max_s=error.t_max_s,
        rms_lpm=error.rms_lpm,
        nrms_pct=100.0 * error.rms_lpm / float(ref.mean()),
        mean_flow_error_lpm=error.mean_flow_error_lpm,
        mean_flow_lpm=mean_flow,
        target_mean_flow_lpm=float(ref.mean()),
        pi_measured=float((filtered.max() - filtered.min()) / mean_flow),
        pi_target=float((ref.max() - ref.min()) / ref.mean()),
        peak_systole_error_pct=at(landmarks.peak_systole_s),
        end_systole_error_pct=at(landmarks.end_systole_s),
        end_diastole_error_pct=at(landmarks.end_diastole_s),
        duty_min=duty_min,
        duty_max=duty_max,
        clipped_low_pct=low,
        clipped_high_pct=high,
    )


def _periodic_resample(values: np.ndarray, count: int) -> np.ndarray:
    """One period of samples onto `count` equally spaced phases (linear, cyclic)."""
    if values.size == count:
        return values
    phase = np.arange(values.size + 1) / values.size
    return np.interp(np.arange(count) / count, phase, np.append(values, values[0]))


def table_rate_hz(record: RunRecord, table_length: int) -> float:
    for key, value in record.parameters.items():
        if str(key).endswith("table_rate_hz"):
            try:
                return float(value)
            except (TypeError, ValueError):
                break
    starts = np.array([p.start_time_s for p in record.period_starts])
    if starts.size < 2:
        raise BagFormatError(
            f"{record.path}: one period-start event and no `table_rate_hz` parameter: the period is unknown"
        )
    return table_length / float(np.median(np.diff(starts)))


def _window(t: np.ndarray, start: float, stop: float, half_dt: float) -> slice:
    return slice(int(np.searchsorted(t, start - half_dt)), int(np.searchsorted(t, stop - half_dt)))


@dataclass(frozen=True)
class InForce:
    """What the rig was given for a period: the values recorded up to its start event."""

    reference_lpm: np.ndarray
    duty_table: np.ndarray | None
    duty_offset: float | None
    feedforward: np.ndarray | None


@dataclass(frozen=True)
class PeriodGrid:
    """The sample grid of a run's periods: flow rate (Hz), period (s) and samples per period."""

    rate_hz: float
    period_s: float
    samples: int


def period_grid(record: RunRecord, rate_hz: float) -> PeriodGrid:
    """The grid from the first reference and the table rate (parameters, else the event spacing)."""
    first_reference = record.references_lpm[0].value
    period_s = first_reference.size / table_rate_hz(record, first_reference.size)
    return PeriodGrid(rate_hz, period_s, round(period_s * rate_hz))


def cut_period(
    event: PeriodStart,
    stop_s: float,
    flow: tuple[np.ndarray, np.ndarray],
    duty: tuple[np.ndarray, np.ndarray],
    grid: PeriodGrid,
    in_force: InForce,
    last: bool = False,
) -> Period | str | None:
    """One period from sorted flow and duty samples: a Period, a note why it is left out, or
    None for the closing event of a run (`last`, no samples after it)."""
    fs, expected = grid.rate_hz, grid.samples
    half_dt = 0.5 / fs
    window = _window(flow[0], event.start_time_s, stop_s, half_dt)
    if window.stop == window.start and last:
        return None
    assembled = assemble_period(flow[0][window], flow[1][window], event.start_time_s, expected, fs)
    if assembled.missing > PERIOD_LENGTH_TOLERANCE * expected:
        return f"period {event.index}: {assembled.missing} of {expected} flow samples missing, left out"
    applied_duty = None
    if duty[0].size:
        duty_window = _window(duty[0], event.start_time_s, stop_s, half_dt)
        applied = assemble_period(
            duty[0][duty_window], duty[1][duty_window], event.start_time_s, expected, fs
        )
        if applied.missing <= PERIOD_LENGTH_TOLERANCE * expected:
            applied_duty = fill_missing(applied)
    table, feedforward = in_force.duty_table, in_force.feedforward
    return Period(
        index=event.index,
        start_time_s=event.start_time_s,
        rate_hz=fs,
        flow_lpm=fill_missing(assembled),
        reference_lpm=_periodic_resample(in_force.reference_lpm, expected),
        duty=applied_duty,
        duty_table=None if table is None else _periodic_resample(table, expected),
        duty_offset=in_force.duty_offset,
        feedforward=None if feedforward is None else _periodic_resample(feedforward, expected),
        filled_samples=assembled.missing,
    )


def in_force_at(record: RunRecord, log_time_ns: int) -> InForce:
    """The reference, table, offset and feed-forward recorded up to log_time_ns."""
    return InForce(
        record.latest_before(record.references_lpm, log_time_ns),
        record.latest_before(record.duty_tables, log_time_ns),
        record.latest_before(record.duty_offsets, log_time_ns),
        record.latest_before(record.feedforward_tables, log_time_ns),
    )


def unique_starts(starts: list[PeriodStart]) -> list[PeriodStart]:
    """Period-start events, the first of each index (a restarted pump repeats none here)."""
    seen: set[int] = set()
    return [p for p in starts if not (p.index in seen or seen.add(p.index))]


def cut_periods(record: RunRecord) -> tuple[list[Period], list[str]]:
    """The complete periods of a run on the flow sample grid, and notes on those left out."""
    if record.kind != "periodic":
        raise BagFormatError(f"{record.path}: no period-start events and reference: not a periodic run")
    notes: list[str] = []
    grid = period_grid(record, record.flow_rate_hz)
    starts = unique_starts(record.period_starts)
    periods: list[Period] = []
    flow, duty = (record.flow_t_s, record.flow_lpm), (record.duty_t_s, record.duty)
    for number, event in enumerate(starts):
        last = number + 1 == len(starts)
        stop = event.start_time_s + grid.period_s if last else starts[number + 1].start_time_s
        cut = cut_period(event, stop, flow, duty, grid, in_force_at(record, event.log_time_ns), last)
        if isinstance(cut, str):
            notes.append(cut)
        elif cut is not None:
            periods.append(cut)
    if not periods:
        raise BagFormatError(
            f"{record.path}: no complete period recorded ({'; '.join(notes) or 'no samples'})"
        )
    return periods, notes


@dataclass(frozen=True)
class LiveComparison:
    """The analysis against the per-period metrics the supervisor published during the run."""

    matched_periods: int
    max_abs_difference: dict[str, float]
    unmatched_labels: list[str]


class LiveMatch:
    """Largest |offline - live| per label over the periods scored both ways, fed in any order.

    Unmatched entries wait (bounded by `prune`), so a days-long run is compared as it streams.
    """

    def __init__(self) -> None:
        self.matched = 0
        self.differences: dict[str, float] = {}
        self.unmatched: set[str] = set()
        self.any_live = False
        self._ours: dict[int, dict[str, float]] = {}
        self._live: dict[int, dict[str, float]] = {}

    def ours(self, mine: dict[str, float]) -> None:
        index = round(mine["period_index"])
        if index in self._live:
            self._compare(mine, self._live.pop(index))
        else:
            self._ours[index] = mine

    def live(self, values: dict[str, float]) -> None:
        self.any_live = True
        if "period_index" not in values:
            return
        index = round(values["period_index"])
        if index in self._ours:
            self._compare(self._ours.pop(index), values)
        else:
            self._live[index] = values

    def prune(self, below_index: int) -> None:
        """Forget what waits for a period before below_index (its match will not come)."""
        for pending in (self._ours, self._live):
            for index in [i for i in pending if i < below_index]:
                del pending[index]

    def _compare(self, mine: dict[str, float], values: dict[str, float]) -> None:
        self.matched += 1
        for label, value in values.items():
            if label == "period_index":
                continue
            if label not in mine:
                self.unmatched.add(label)
                continue
            diff = abs(float(value) - float(mine[label]))
            self.differences[label] = max(self.differences.get(label, 0.0), diff)

    def result(self) -> LiveComparison | None:
        if not self.any_live:
            return None
        return LiveComparison(self.matched, dict(self.differences), sorted(self.unmatched))


METRIC_FIELDS = tuple(PeriodMetrics.__dataclass_fields__)


@dataclass
class RunAnalysis:
    """A scored periodic run."""

    record: RunRecord
    periods: list[Period]
    metrics: Sequence[PeriodMetrics]
    landmarks: Landmarks
    actuator: Actuator
    model: PumpModel | None
    last_n: int
    notes: list[str] = field(default_factory=list)
    live: LiveMatch | None = None
    """Filled while streaming (analysis.run_stream); else computed from the record on demand."""
    log: PeriodLog | None = None
    """A streamed run: `metrics` is then only its last rows; the count, the binned error trace
    and the CSV of every row are here (analysis.period_log)."""

    @property
    def period_count(self) -> int:
        """Periods scored in the whole run."""
        return self.log.count if self.log is not None else len(self.metrics)

    def error_trace(self) -> ErrorTrace:
        """Mean and max error per period, binned (a bin per period up to period_log.MAX_BINS)."""
        if self.log is not None:
            return self.log.trace
        from .period_log import ErrorTrace

        return ErrorTrace.of(self.metrics)

    @property
    def last_metrics(self) -> list[PeriodMetrics]:
        """The last N scored periods."""
        return list(self.metrics[-self.last_n :])

    def summary(self) -> dict[str, float]:
        """Means over the last N periods (and the worst max error among them)."""
        rows = [m.as_dict() for m in self.last_metrics]
        keys = [k for k in rows[0] if k not in ("period_index", "start_time_s")]
        summary = {k: float(np.nanmean([r[k] for r in rows])) for k in keys}
        summary["worst_max_pct"] = float(max(r["max_pct"] for r in rows))
        summary["periods"] = float(len(rows))
        return summary

    def compare_with_live(self) -> LiveComparison | None:
        """Per label, the largest difference between this analysis and the live `period_metrics`."""
        if self.live is None:
            self.live = LiveMatch()
            for m in self.metrics:
                self.live.ours(m.as_dict())
            for stamped in self.record.period_metrics:
                self.live.live(stamped.value)
        return self.live.result()


class Scorer:
    """Scores periods one by one: the landmarks of each target (cached) and the actuator's limits."""

    def __init__(self, actuator: Actuator):
        self.actuator = actuator
        self._landmarks: dict[bytes, Landmarks] = {}

    def landmarks(self, period: Period) -> Landmarks:
        key = period.reference_lpm.tobytes()
        if key not in self._landmarks:
            if len(self._landmarks) > 100:  # a run that keeps changing its target
                self._landmarks.clear()
            self._landmarks[key] = reference_landmarks(period.reference_lpm, period.rate_hz)
        return self._landmarks[key]

    def __call__(self, period: Period) -> PeriodMetrics:
        return score_period(period, self.landmarks(period), self.actuator)


def analyse_run(record: RunRecord, last_n: int = 10) -> RunAnalysis:
    """Cut and score a periodic run held in memory; last_n periods form the summary."""
    check_last_n(last_n)
    periods, notes = cut_periods(record)
    model = record.model()
    actuator = model.actuator if model is not None else Actuator()
    if model is None:
        notes.append(NO_MODEL_NOTE)
    scorer = Scorer(actuator)  # landmarks of the target in force in each period (a run may switch)
    metrics = [scorer(period) for period in periods]
    landmarks = scorer.landmarks(periods[-1])
    return RunAnalysis(record, periods, metrics, landmarks, actuator, model, min(last_n, len(metrics)), notes)


NO_MODEL_NOTE = "no `model` topic: duty limits taken as 0..1 (one quadrant)"


def check_last_n(last_n: int) -> None:
    if last_n < 1:
        from ..core.errors import PumpConfigError

        raise PumpConfigError("last_n", last_n, "an integer >= 1")

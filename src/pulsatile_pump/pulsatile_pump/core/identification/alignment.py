"""Where the programme lies in a flow recording: the played table lined up with the measured
flow, on the flow's clock (a rig's DAQ), not on the pump's (the firmware's, up to 0.5 % off).

The flow a model predicts for the table (the default model is good enough: the staircase's
shape dominates) is cross-correlated with the measured flow; the best lag is the start, and
the lags of the programme's first and last thirds give the pump's clock rate against the flow's.
A sync mark (the firmware's pulse at the programme's first sample, seen on the flow's clock)
near that start bounds it: the start lies within the sample before the mark. Between samples the
start comes from the correlation's peak (a parabola through the best lag and its neighbours);
the flow, smooth, is then read on the programme's own sample grid (`on_programme_grid`,
band-limited interpolation), so each flow value is taken where the zero-order-hold model puts
it: a DAQ sampling a fraction of a sample into each pump sample no longer looks like a lead (a
zero) to the fit. The match must be close (correlation >= MIN_CORRELATION), else the recording
is refused.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import signal

from ..model import PumpModel
from ..sensor import SensorDynamics, SensorLine
from .discretisation import zoh_discretise
from .errors import IdentificationError

MIN_CORRELATION = 0.4
"""Of the flow's rate of change with the predicted one: 0.88 at the default noise, 0.53 at 3x it,
about 0.2 for a recording of something else."""


def predicted_flow(
    model: PumpModel, duty: np.ndarray, rate_hz: float, sensor: SensorDynamics | None = None,
) -> np.ndarray:
    """Flow (l/min) the model gives for a duty table played from rest (as a known sensor reads it:
    its filter's 1.4 ms at 160 Hz would otherwise bias the start found between samples)."""
    b, a = zoh_discretise(np.array(model.numerator), np.array(model.denominator), 1.0 / rate_hz)
    x = signal.lfilter(b, a, model.counts_from_duty(model.actuator.quantise(duty)))
    flow = model.nonlinearity.physical_flow(x)
    return flow if sensor is None else SensorLine(sensor, rate_hz, float(flow[0])).run(flow)


MAX_CLOCK_ERROR = 0.006
"""Largest rate difference between the pump's clock and the flow's looked for: the Mega's
ceramic resonator is within +-0.5 %, a crystal within tens of ppm (docs/twin.md)."""


@dataclass(frozen=True)
class Alignment:
    """The programme on the flow's samples: table sample j plays from flow sample
    start + j * samples_per_table_sample (the pump's clock against the flow's, a straight line)."""

    duty: np.ndarray
    start: float
    samples_per_table_sample: float
    correlation: float
    mark: int | None = None
    """The sync mark (flow sample) that bounds the start, None when none was near it."""

    @property
    def clock_error_ppm(self) -> float:
        """The pump's clock against the flow's: > 0 when the pump runs slow (a table sample lasts
        more than one flow sample)."""
        return 1e6 * (self.samples_per_table_sample - 1.0)


MAX_ITERATIONS = 6
"""Stretch-and-correlate rounds: each window's lag is biased by the drift inside it, which each
round shrinks (about tenfold), so two or three rounds reach half a sample at 0.5 %."""


def _stretched(values: np.ndarray, rate: float) -> np.ndarray:
    """values (one per table sample) on flow samples, rate flow samples per table sample."""
    k = np.arange(int(np.floor((values.size - 1) * rate)) + 1)
    return np.interp(k / rate, np.arange(values.size), values)


def _coefficients(measured: np.ndarray, template: np.ndarray, lo: int, hi: int) -> tuple[int, np.ndarray]:
    """(lo clipped, correlation coefficients of measured[lag:] with template for lag in lo..hi)."""
    lo, hi = max(lo, 0), min(hi, measured.size - template.size)
    if hi < lo:
        raise IdentificationError("the flow recording ends inside the programme: it was cut short")
    window = measured[lo:hi + template.size]
    scores = signal.correlate(window, template, mode="valid", method="fft")
    cumulative = np.concatenate([[0.0], np.cumsum(window**2)])
    energy = cumulative[template.size:] - cumulative[:-template.size]
    return lo, scores / np.sqrt(np.maximum(energy, 1e-300) * np.sum(template**2))


def _best_lag(measured: np.ndarray, template: np.ndarray, lo: int, hi: int) -> tuple[int, float]:
    """(lag in lo..hi with the largest correlation coefficient of measured[lag:] with template, it)."""
    lo, coefficient = _coefficients(measured, template, lo, hi)
    best = int(np.argmax(coefficient))
    return lo + best, float(coefficient[best])


def _peak_between_samples(measured: np.ndarray, template: np.ndarray, lag: int) -> float:
    """The correlation's peak near an integer lag, between samples: the vertex of the parabola
    through lag - 1, lag, lag + 1 (the peak is tens of samples wide: the 20 Hz low-pass)."""
    lo, c = _coefficients(measured, template, lag - 1, lag + 1)
    if c.size < 3:
        return float(lag)
    curvature = c[0] - 2.0 * c[1] + c[2]
    step = 0.5 * (c[0] - c[2]) / curvature if curvature < 0 else 0.0
    return lo + 1 + float(np.clip(step, -1.0, 1.0))


LEAD_MARGIN_S = 0.2
"""Idle table samples kept before the first driven one in the comparison: the 20 Hz low-pass
(run forwards and backwards) spreads the first edge over about 50 ms before it."""


def driven_from(table: np.ndarray, rate_hz: float) -> int:
    """First table sample the comparison uses: the table's leading idle (duty 0) samples, but
    LEAD_MARGIN_S, are left out. What the pump did before the table is not known (a rig that was
    playing a waveform: its flow decays through the lead-in rest), so the flow the model
    predicts from rest is right only once that rest has let it die out. Compared over the rest,
    the decay (absent from the prediction) moved the correlation's start through the twin graph
    by a whole sample (onto the bound of the mark's sample) and its peak from 0.94 to 0.57."""
    driven = np.flatnonzero(np.asarray(table) != 0.0)
    if driven.size == 0:
        raise IdentificationError("the programme table never drives the pump (all duty 0)")
    return max(int(driven[0]) - round(LEAD_MARGIN_S * rate_hz), 0)


MARK_WITHIN_S = 0.05
"""A sync mark this close to the correlation's start is the programme's start (the correlation
is good to a few ms; marks of other periods are a period away)."""


def line_up(
    table: np.ndarray, rate_hz: float, flow_lpm: np.ndarray, model: PumpModel, marks: Sequence[int] = (),
    sensor: SensorDynamics | None = None,
) -> Alignment:
    """Where the programme lies in the flow, with the pump's clock rate against the flow's.

    Model: table sample j plays from flow sample s + j * r (r = 1 when the clocks agree,
    1 +- 0.005 for a Mega's resonator against a DAQ's crystal). The rate of change of the flow
    the model predicts is cross-correlated with the measured one's: the whole programme gives
    a first start; its first and its last third, each searched within MAX_CLOCK_ERROR of where
    that start puts it, give two points of the straight line (s, r); the template is stretched
    by r and the search repeated until r changes by less than half a sample over the programme
    (the drift inside a window biases its lag). A sync mark (flow sample
    index of the first sample after a sync edge) within MARK_WITHIN_S of s bounds s to the
    sample before it; s itself is the correlation's peak between samples (the template as the
    known `sensor` reads the flow, so its filter's lag does not move the peak).
    """
    flow = np.asarray(flow_lpm, dtype=float)
    table = np.asarray(table, dtype=float)
    if flow.size < table.size:
        raise IdentificationError(
            f"the flow recording has {flow.size} samples, fewer than the {table.size} of the programme: "
            f"it was cut short"
        )
    # edges locate the start best: compare rates of change, both low-passed to 20 Hz
    sos = signal.butter(2, min(20.0, 0.4 * rate_hz), fs=rate_hz, output="sos")
    measured = np.diff(signal.sosfiltfilt(sos, flow))
    skip = driven_from(table, rate_hz)  # the template's first sample is table sample `skip`
    template = np.diff(signal.sosfiltfilt(sos, predicted_flow(model, table, rate_hz, sensor)))[skip:]
    rate = 1.0
    for _ in range(MAX_ITERATIONS):
        stretched = _stretched(template, rate)
        start, correlation = _best_lag(measured, stretched, 0, measured.size)
        if correlation < MIN_CORRELATION:
            raise IdentificationError(
                f"cannot find the identification programme in the flow (best correlation "
                f"{correlation:.2f} < {MIN_CORRELATION}): is this a recording of it?"
            )
        third = stretched.size // 3
        reach = int(np.ceil(MAX_CLOCK_ERROR * stretched.size)) + 2
        # each third's lag holds at its energy centroid (its edges), not at its first sample
        points = []
        for a in (0, stretched.size - third):
            piece = stretched[a:a + third]
            centre = float(np.sum(np.arange(third) * piece**2) / max(np.sum(piece**2), 1e-300))
            lag = _best_lag(measured, piece, start + a - reach, start + a + reach)[0]
            points.append((a + centre, lag + centre))  # (stretched template sample, flow sample)
        (x0, y0), (x1, y1) = points
        residual = (y1 - y0) / (x1 - x0)
        rate *= residual
        offset = y0 - x0 * residual - skip * rate  # flow sample of the programme's first sample
        if abs(residual - 1.0) * stretched.size < 0.5:  # the last third within half a sample
            break
    if abs(rate - 1.0) > MAX_CLOCK_ERROR:
        raise IdentificationError(
            f"the programme in the flow runs {1e6 * (rate - 1.0):+.0f} ppm against the flow's clock, "
            f"beyond the +-{1e6 * MAX_CLOCK_ERROR:.0f} ppm a Mega's resonator may be off"
        )
    near = [m for m in marks if abs(m - offset) <= MARK_WITHIN_S * rate_hz]
    mark = None
    if near:  # the mark is the first flow sample at or after the start: the start is in the sample before
        mark = int(min(near, key=lambda m: abs(m - offset)))
        stretched = _stretched(template, rate)
        lead = skip * rate  # flow samples from the programme's first sample to the template's
        lag = _best_lag(measured, stretched, int(np.floor(mark - 1 + lead)), int(np.ceil(mark + lead)))[0]
        between = _peak_between_samples(measured, stretched, lag) - lead
        offset = float(np.clip(between, mark - 1.0, mark))
    index = np.floor((np.arange(flow.size) - offset) / rate + 1e-9).astype(int)  # in force
    inside = (index >= 0) & (index < table.size)
    duty = np.zeros(flow.size)
    duty[inside] = table[index[inside]]
    return Alignment(duty, float(offset), float(rate), correlation, mark)


SINC_HALF_WIDTH = 16
"""Taps on each side of the band-limited interpolation (Kaiser-windowed sinc)."""
SINC_KAISER_BETA = 8.0
"""The window's shape: flat to about 0.4 of the sample rate, where the flow (the plant's and the
sensor's low-pass) has next to nothing left; white noise stays white."""


def band_limited_at(values: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """values (uniform samples) at fractional sample positions (Kaiser-windowed sinc; exact at
    whole positions; the ends held beyond the record)."""
    values = np.asarray(values, dtype=float)
    positions = np.asarray(positions, dtype=float)
    base = np.floor(positions + 1e-9).astype(int)
    taps = np.arange(-SINC_HALF_WIDTH + 1, SINC_HALF_WIDTH + 1)
    out = np.empty(positions.size)
    for a in range(0, positions.size, 8192):  # bounded memory on an hour's recording
        index = base[a:a + 8192, None] + taps
        distance = positions[a:a + 8192, None] - index
        window = np.i0(SINC_KAISER_BETA * np.sqrt(np.clip(1.0 - (distance / SINC_HALF_WIDTH) ** 2, 0.0, 1.0)))
        kernel = np.sinc(distance) * window
        near = values[np.clip(index, 0, values.size - 1)]
        out[a:a + 8192] = np.sum(kernel * near, axis=1) / np.sum(kernel, axis=1)
    return out


def on_programme_grid(
    aligned: Alignment, table: np.ndarray, table_rate_hz: float, flow_t_s: np.ndarray, flow_lpm: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t s, duty, flow l/min) on the programme's sample grid: sample j at the start of table
    sample j (flow sample start + j * rate, interpolated), over the whole flow recording.

    The zero-order-hold model (and the fit) takes the flow at the instant an input sample
    begins; a DAQ sampling a fraction of a sample later, or on a clock 0.5 % off, sees each
    input sample that much early. Read on the pump's grid, the time axis is the pump's clock
    (t from the flow's time at the start, 1 / table_rate_hz apart). Exact (the samples
    themselves) when the start is a whole sample and the clocks agree.
    """
    flow_t_s = np.asarray(flow_t_s, dtype=float)
    table = np.asarray(table, dtype=float)
    rate = aligned.samples_per_table_sample
    first = int(np.ceil(-aligned.start / rate - 1e-9))
    last = int(np.floor((flow_t_s.size - 1 - aligned.start) / rate + 1e-9))
    j = np.arange(first, last + 1)
    positions = aligned.start + j * rate
    if np.all(np.abs(positions - np.round(positions)) < 1e-9):
        flow = np.asarray(flow_lpm, dtype=float)[np.round(positions).astype(int)]
    else:
        flow = band_limited_at(flow_lpm, positions)
    inside = (j >= 0) & (j < table.size)
    duty = np.zeros(j.size)
    duty[inside] = table[j[inside]]
    start_t = float(np.interp(aligned.start, np.arange(flow_t_s.size), flow_t_s))
    return start_t + j / table_rate_hz, duty, flow


def duty_from_table(
    table: np.ndarray, rate_hz: float, flow_lpm: np.ndarray, model: PumpModel,
) -> tuple[np.ndarray, float]:
    """(duty in force at each flow sample: the table from its detected start, 0 elsewhere; correlation)."""
    aligned = line_up(table, rate_hz, flow_lpm, model)
    return aligned.duty, aligned.correlation

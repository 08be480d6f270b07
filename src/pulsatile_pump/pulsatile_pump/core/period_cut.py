"""Cut a period edge to edge on the DAQ clock and resample it onto the table's N samples.

The firmware plays an N-sample table on its own clock and marks each period's start (the sync
edge); the DAQ samples on another clock. With the two clocks off by a ratio r (a Mega's
resonator: up to 0.5 %), a period lasts L = N r DAQ samples (995 or 1005 at 0.5 %), so the
first N DAQ samples after an edge are not the period. Period k runs from its start sample to
the next period's start sample (length l samples) and is resampled onto the table's grid:
table sample j at l j / N DAQ samples after the start (the measured period on the firmware's
time base). Each cut lands on the first DAQ sample after its edge (up to one sample late), so
the resampled period is off the firmware's grid by less than one DAQ sample all along it.

Which lengths may be learned (PeriodLengths): l = L + q with |q| < 1 (each edge quantised to
the DAQ's grid) and L moving slowly (clock wander, ppm). L is estimated by the median of the
last periods' lengths (robust: a reset or a missing edge is one outlier among many) and its
spread by their median absolute deviation. A period whose length is more than
`tolerance_samples` plus three spreads from the estimate ended where no period of this clock
ends (a reset, a stop or a missing edge inside it): it is scored on the estimated length, not
learned. Before any length is known the estimate is N, with the whole clock range allowed.
"""

from __future__ import annotations

from collections import deque

import control
import numpy as np

from .errors import require_range
from .period_check import AssembledPeriod, assemble_period

MAX_CLOCK_ERROR = 0.005
"""The firmware's clock against the DAQ's, fraction: a Mega's ceramic resonator (a crystal: 50 ppm)."""
MAD_TO_SIGMA = 1.4826
"""Median absolute deviation to standard deviation (normal spread)."""


class PeriodLengths:
    """Estimate of a period's length in DAQ samples from the last periods (model: module docstring)."""

    def __init__(self, table_samples: int, tolerance_samples: float = 2.0, history: int = 16,
                 max_clock_error: float = MAX_CLOCK_ERROR):
        self.table_samples = int(require_range("period.table_samples", table_samples, 2))
        self.tolerance_samples = require_range("period.length_tolerance_samples", tolerance_samples,
                                               0.5, 0.1 * table_samples)
        require_range("period.history", history, 3, 10_000)
        self.max_clock_error = require_range("period.max_clock_error", max_clock_error, 0.0, 0.05)
        self._lengths: deque[int] = deque(maxlen=int(history))

    def expected(self) -> float:
        """The length a period of this clock has, DAQ samples (N until a length is known)."""
        return float(np.median(self._lengths)) if self._lengths else float(self.table_samples)

    def allowed(self) -> float:
        """How far a learned period's length may be from expected(), samples."""
        if not self._lengths:
            return self.table_samples * self.max_clock_error + self.tolerance_samples
        lengths = np.asarray(self._lengths, dtype=float)
        spread = MAD_TO_SIGMA * float(np.median(np.abs(lengths - np.median(lengths))))
        return self.tolerance_samples + 3.0 * spread

    def judge(self, length_samples: int) -> str:
        """Why a period of this length must not be learned ("" when it may); records the length.

        Only lengths a period can have at all (N within the clock range) enter the estimate.
        """
        expected, allowed = self.expected(), self.allowed()
        band = self.table_samples * self.max_clock_error + self.tolerance_samples
        if abs(length_samples - self.table_samples) <= band:
            self._lengths.append(int(length_samples))
        if abs(length_samples - expected) <= allowed:
            return ""
        return (f"next period start after {length_samples} samples, where this clock's periods end "
                f"after {expected:.1f} +- {allowed:.1f} (a reset, stop or missing edge inside the period)")

    def edges_missed(self, length_samples: int) -> int:
        """Sync edges missed when a gap of this length is m + 1 whole periods of this clock (m >= 1).

        The firmware plays period after period on its clock; an edge the DAQ did not see (a
        glitch on the sync line) makes the gap (m + 1) L, each of the m + 1 edges quantised
        (|q| < 1 per edge) and L known to `allowed()`: within (m + 1) allowed() of (m + 1)
        expected(). A stop or reset restarts the period at a moment unrelated to the grid, so it
        lands there by chance only (about (m + 1) 2 allowed() / L: ~0.5 % for one missed edge at
        N = 1000). 0 when the gap is no whole number of periods, or before a length is known.
        """
        if not self._lengths:
            return 0
        expected, allowed = self.expected(), self.allowed()
        periods = round(length_samples / expected)
        if periods < 2 or abs(length_samples - periods * expected) > periods * allowed:
            return 0
        return periods - 1


RESTART_RESIDUAL = 0.01
"""Mean error a restart's transient may leave in a learned period, as a share of the flow's
step (the faults' 1 % spike limit)."""
TRANSIENT_HORIZON_PERIODS = 50
"""At most this many periods are not learned after a restart (a plant slower than that is no
rig this ILC runs)."""


def transient_periods(plant: control.TransferFunction, period_s: float,
                      residual: float = RESTART_RESIDUAL) -> int:
    """Periods after a reset, stop or clock restart that start inside its transient (not learned).

    Model: the pump restarts from rest, a step through P(s) (the model's linear part, counts to
    counts); period k after the restart carries the mean of |1 - y(t) / y(inf)| over
    [k T, (k + 1) T] of the step response as error. Learned from the first k where that is below
    `residual`; at least 1 (the period the restart falls in). On model.yaml's plant (T = 1 s):
    2, the second period after the restart carries 1.7 % (1.8 % measured in the twin).
    """
    require_range("period.restart_residual", residual, 1e-6, 0.5)
    require_range("period.period_s", period_s, 1e-3, 3600.0)
    steps = 200  # points per period: the mean error to a few 0.01 %
    t_s = np.arange(TRANSIENT_HORIZON_PERIODS * steps) * (period_s / steps)
    _, y = control.step_response(plant, t_s)
    final = float(control.dcgain(plant))
    if not np.isfinite(final) or final == 0.0:
        return 1
    error = np.abs(1.0 - np.asarray(y, dtype=float).ravel() / final).reshape(TRANSIENT_HORIZON_PERIODS, steps)
    settled = np.flatnonzero(error.mean(axis=1) < residual)
    return max(1, int(settled[0]) if settled.size else TRANSIENT_HORIZON_PERIODS)


def resample_to_table(grid: np.ndarray, length_samples: int, table_samples: int) -> np.ndarray:
    """Samples at DAQ positions 0..length (NaN where missing) at the table's j length / N, j < N.

    Linear between neighbours; a position on a sample takes that sample alone, so a missing
    neighbour does not spread and length == N gives the samples themselves.
    """
    position = np.arange(table_samples) * length_samples / table_samples
    below = np.floor(position).astype(np.int64)
    weight = position - below
    above = np.minimum(below + 1, grid.size - 1)
    out = grid[below].copy()
    between = weight > 0.0
    out[between] = (1.0 - weight[between]) * grid[below[between]] + weight[between] * grid[above[between]]
    return out


def cut_period(t_s: np.ndarray, flow_lpm: np.ndarray, start_s: float, length_samples: int,
               table_samples: int, rate_hz: float) -> AssembledPeriod:
    """The period of `length_samples` DAQ samples from start_s on the table's grid (N samples).

    With length == N the samples themselves (assemble_period); otherwise the DAQ samples from
    the start up to and including the next start's (the period's end lies between the last two)
    resampled onto the table's grid (resample_to_table).
    """
    require_range("period.length_samples", length_samples, 2)
    if length_samples == table_samples:
        return assemble_period(t_s, flow_lpm, start_s, table_samples, rate_hz)
    period = assemble_period(t_s, flow_lpm, start_s, int(length_samples) + 1, rate_hz)
    period.flow_lpm = resample_to_table(period.flow_lpm, int(length_samples), table_samples)
    return period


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


TRANSIENT_FRACTION = 0.01
"""How far the loop's transient after a stop or restart must have decayed before a period is
learned: 1 % of its size at the disturbance (a full stroke then leaves less than the 1 % mean
error a learned period may carry, docs/twin.md)."""


def settling_periods(poles_rad_s: np.ndarray, period_s: float, fraction: float = TRANSIENT_FRACTION) -> int:
    """Periods after one the rig stopped or restarted in, before the loop has settled (>= 1).

    Model: a stop or a restart from rest excites the loop's modes, and the slowest decays as
    exp(-sigma t), sigma = -max Re(pole) of P(s). The period the restart begins is followed by
    n = ceil(ln(1 / fraction) / (sigma T)) periods whose start still carries more than
    `fraction` of that transient; those are scored, not learned (the table does not hold the
    transient, it is gone a few periods later). The slowest mode may be the resonance: the
    paper's model rings at 6.3 Hz with damping 0.033 (Re = -1.3 1/s), so at T = 1 s: 4 periods.
    """
    require_range("period_s", period_s, 1e-3, 60.0)
    require_range("fraction", fraction, 1e-6, 0.5)
    poles = np.asarray(poles_rad_s, dtype=complex)
    sigma = float(-np.max(poles.real)) if poles.size else np.inf
    if not sigma > 0.0:
        raise ValueError(f"poles_rad_s: stable poles (Re < 0) needed, got {poles}")
    return max(1, int(np.ceil(np.log(1.0 / fraction) / (sigma * period_s))))

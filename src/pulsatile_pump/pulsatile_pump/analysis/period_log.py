"""What a streamed run keeps of its scored periods: bounded, whatever the run's length.

A day of one-second periods is 86 400 rows of metrics. Kept whole they grow the analysis with
the run (a float64 table, the per-period figure's point lists). Here each row goes to the CSV
the moment it is scored, and only three things stay in memory:

- the last `tail` rows (the summary over the last N periods and the report's table);
- ErrorTrace, the mean and max error per period on at most MAX_BINS bins (min, mean and max
  of each bin): one bin per period while the run has fewer than MAX_BINS periods (the figure
  is then exactly today's), then bins of 2, 4, 8 ... periods (adjacent bins merge in pairs);
- the count of scored periods.
"""

from __future__ import annotations

import csv
import math
from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

import numpy as np

from .periods import METRIC_FIELDS, PeriodMetrics

MAX_BINS = 1024
"""Bins of the per-period error figure: more than the 768 pixels of its width."""
TRACED = ("max_pct", "mean_pct")
"""The metrics ErrorTrace follows (the convergence figure's two lines)."""


@dataclass(frozen=True)
class TraceBins:
    """The binned trace as arrays (one entry per bin): period index (bin centre), and per traced
    metric its minimum, mean and maximum over the bin."""

    period_index: np.ndarray
    width: int
    low: dict[str, np.ndarray]
    mean: dict[str, np.ndarray]
    high: dict[str, np.ndarray]


class ErrorTrace:
    """Min, mean and max of the traced metrics per bin of consecutive periods (MAX_BINS at most)."""

    def __init__(self, max_bins: int = MAX_BINS):
        if max_bins < 2 or max_bins % 2:
            raise ValueError(f"max_bins = {max_bins}: an even number >= 2")
        self.max_bins = max_bins
        self.width = 1  # periods per bin
        # per bin: count, sum of period indices, then per traced metric: count, sum, min, max
        self._bins = np.zeros((max_bins, 2 + 4 * len(TRACED)))
        self._used = 0  # bins holding at least one period

    def __len__(self) -> int:
        return self._used

    def add(self, metrics: PeriodMetrics) -> None:
        if self._used == 0 or self._bins[self._used - 1, 0] >= self.width:
            if self._used == self.max_bins:
                self._merge_pairs()
            self._bins[self._used] = 0.0
            self._bins[self._used, 4::4] = np.inf
            self._bins[self._used, 5::4] = -np.inf
            self._used += 1
        row = self._bins[self._used - 1]
        row[0] += 1
        row[1] += metrics.period_index
        for number, name in enumerate(TRACED):
            value = float(getattr(metrics, name))
            if math.isnan(value):
                continue
            base = 2 + 4 * number
            row[base] += 1
            row[base + 1] += value
            row[base + 2] = min(row[base + 2], value)
            row[base + 3] = max(row[base + 3], value)

    def _merge_pairs(self) -> None:
        """Adjacent bins into one: half the bins, twice the periods per bin."""
        even, odd = self._bins[0::2], self._bins[1::2]
        merged = even + odd
        merged[:, 4::4] = np.minimum(even[:, 4::4], odd[:, 4::4])
        merged[:, 5::4] = np.maximum(even[:, 5::4], odd[:, 5::4])
        half = self.max_bins // 2
        self._bins[:half] = merged
        self._used = half
        self.width *= 2

    def bins(self) -> TraceBins:
        used = self._bins[: self._used]
        low, mean, high = {}, {}, {}
        with np.errstate(invalid="ignore", divide="ignore"):
            for number, name in enumerate(TRACED):
                base = 2 + 4 * number
                empty = used[:, base] == 0
                mean[name] = np.where(empty, np.nan, used[:, base + 1] / used[:, base])
                low[name] = np.where(empty, np.nan, used[:, base + 2])
                high[name] = np.where(empty, np.nan, used[:, base + 3])
            centre = used[:, 1] / used[:, 0]
        return TraceBins(centre, self.width, low, mean, high)

    @classmethod
    def of(cls, metrics: Iterable[PeriodMetrics], max_bins: int = MAX_BINS) -> ErrorTrace:
        """The trace of rows held in memory (an analysis that is not streamed)."""
        trace = cls(max_bins)
        for row in metrics:
            trace.add(row)
        return trace


def csv_row(metrics: PeriodMetrics) -> list[float]:
    """A CSV row in METRIC_FIELDS order: the index an integer, every other value a plain float."""
    return [int(metrics.period_index), *(float(getattr(metrics, f)) for f in METRIC_FIELDS[1:])]


class MetricsCsv:
    """period_metrics.csv written row by row; it takes its name only when the run was read to
    its end (a bag refused half way leaves no half table behind)."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._partial = self.path.with_name(self.path.name + ".partial")
        self._handle: TextIO | None = self._partial.open("w", newline="")
        self._writer = csv.writer(self._handle)
        self._writer.writerow(METRIC_FIELDS)

    def write(self, metrics: PeriodMetrics) -> None:
        self._writer.writerow(csv_row(metrics))

    def close(self) -> Path:
        if self._handle is not None:
            self._handle.close()
            self._handle = None
            self._partial.replace(self.path)
        return self.path

    def abandon(self) -> None:
        if self._handle is not None:
            self._handle.close()
            self._handle = None
            self._partial.unlink(missing_ok=True)


class PeriodLog:
    """Scored periods of a streamed run: CSV rows out as they come, bounded state in (module doc)."""

    def __init__(self, tail: int, csv_path: Path | None = None):
        self.recent: deque[PeriodMetrics] = deque(maxlen=max(int(tail), 1))
        self.trace = ErrorTrace()
        self.count = 0
        self.csv = MetricsCsv(csv_path) if csv_path is not None else None

    def add(self, metrics: PeriodMetrics) -> None:
        self.recent.append(metrics)
        self.trace.add(metrics)
        self.count += 1
        if self.csv is not None:
            self.csv.write(metrics)

    def close(self) -> Path | None:
        return self.csv.close() if self.csv is not None else None

    def abandon(self) -> None:
        if self.csv is not None:
            self.csv.abandon()

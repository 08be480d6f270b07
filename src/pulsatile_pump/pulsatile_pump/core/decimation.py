"""Boxcar decimation of an evenly sampled signal onto a coarser, fixed grid.

Why: sensor_msgs/FluidPressure carries one value, so a 1 kHz pressure channel goes out at a
lower rate. Each output is the mean of the samples in one window of the rig's sample grid
(windows k/rate .. (k+1)/rate, counted from rig time 0), so the output does not depend on how
the samples were cut into blocks. Model: the boxcar's first spectral zero is at the output
rate, which is the anti-alias filter for a signal with nothing near it (a mock loop's pressure
has its content below a few tens of Hz; 100 Hz out is the default); the mean is stamped at
the window's centre, the boxcar's group delay, so it lines up with the samples by time.
"""

from __future__ import annotations

import numpy as np

from .errors import require_range


class BoxcarDecimator:
    """Means over fixed windows of `output_rate_hz`, fed block by block (see module docstring)."""

    def __init__(self, output_rate_hz: float, field: str = "output_rate_hz"):
        require_range(field, output_rate_hz, 1e-3, 1e6, low_open=False)
        self.output_rate_hz = float(output_rate_hz)
        self._window: int | None = None
        self._times: list[np.ndarray] = []
        self._values: list[np.ndarray] = []

    def push(self, time_s: np.ndarray, values: np.ndarray) -> list[tuple[float, float]]:
        """(centre time s, mean) of every window this block completes (a window is complete once a
        sample of a later window arrives)."""
        time_s = np.asarray(time_s, dtype=float)
        values = np.asarray(values, dtype=float)
        out: list[tuple[float, float]] = []
        if time_s.size == 0:
            return out
        windows = np.floor(time_s * self.output_rate_hz + 1e-9).astype(np.int64)
        cuts = np.flatnonzero(np.diff(windows)) + 1
        for part_t, part_v, window in zip(np.split(time_s, cuts), np.split(values, cuts),
                                          windows[np.r_[0, cuts]], strict=True):
            if self._window is not None and window != self._window:
                out.append(self._close())
            self._window = int(window)
            self._times.append(part_t)
            self._values.append(part_v)
        return out

    def _close(self) -> tuple[float, float]:
        times, values = np.concatenate(self._times), np.concatenate(self._values)
        self._times, self._values = [], []
        return float(times.mean()), float(values.mean())

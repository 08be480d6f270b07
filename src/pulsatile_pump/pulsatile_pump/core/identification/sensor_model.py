"""The known sensor as the dynamic fit uses it: its filter cascaded with the plant, its delay shifted.

The measured flow is S(f(x)) with S the flowmeter's filter and delay (core.sensor) and f the
pump's static map. A pure delay commutes with f, so it is taken out exactly by shifting the
flow record back by the delay (whole samples, as the rig samples it). The filter does not
commute with f, but x = P u is smooth (P has relative degree >= 1 and the filter's window is a
few ms), so f^-1(S f(x)) = S x to second order in the change of x over the filter's window;
the fit therefore simulates S(s) P(s) u in the virtual-flow domain, with S(s) the analog
Butterworth whose bilinear transform (prewarped at the cutoff) the rig and the meter sample.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import signal

from ..sensor import SensorDynamics


@dataclass(frozen=True, eq=False)
class SensorFilter:
    """The analog filter of a known sensor: numerator, denominator in s (rad/s), unit DC gain."""

    numerator: np.ndarray
    denominator: np.ndarray

    def cascade(self, numerator: np.ndarray, denominator: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(numerator, denominator) of S(s) P(s)."""
        return np.convolve(self.numerator, numerator), np.convolve(self.denominator, denominator)


def sensor_filter(sensor: SensorDynamics | None, rate_hz: float) -> SensorFilter | None:
    """The filter to cascade for a known sensor (None: no sensor known or no filter)."""
    if sensor is None or sensor.order == 0:
        return None
    sensor.discrete_sos(rate_hz)  # refuses a cutoff at or beyond the Nyquist frequency, naming it
    warped_hz = rate_hz / np.pi * np.tan(np.pi * sensor.cutoff_hz / rate_hz)
    b, a = signal.butter(int(sensor.order), 2.0 * np.pi * warped_hz, analog=True)
    return SensorFilter(np.atleast_1d(b), np.atleast_1d(a))


def delay_samples(sensor: SensorDynamics | None, rate_hz: float) -> int:
    """The known delay in whole samples at rate_hz (0 without a known sensor)."""
    return 0 if sensor is None else sensor.delay_samples(rate_hz)

"""Lifted periodic models: one period of N samples as vectors, linear systems as matrices.

The reference repeats, so in steady state a linear filter acts on one period as a circulant
matrix (its frequency response applied bin by bin in the DFT). Learning and the constrained
optimum work on these matrices: x = C z maps basis coefficients z of the input to virtual
flow over the period, and the paper's metric filter L acts on the flow.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy import signal

from ..errors import PumpConfigError, require_range
from ..model import PumpModel

FrequencyResponse = Callable[[np.ndarray], np.ndarray]


def apply_periodic(columns: np.ndarray, rate_hz: float, response: FrequencyResponse) -> np.ndarray:
    """Periodic steady state of a filter `response(f_hz)` on each column (axis 0 = time)."""
    columns = np.asarray(columns, dtype=float)
    n = columns.shape[0]
    frequency = np.fft.rfftfreq(n, d=1.0 / rate_hz)
    gain = response(frequency)
    if columns.ndim == 2:
        gain = gain[:, None]
    return np.fft.irfft(np.fft.rfft(columns, axis=0) * gain, n=n, axis=0)


@dataclass(frozen=True, eq=False)
class DigitalResponse:
    """H(f) of a digital filter b/a at rate_hz (|H|^2 when `power`): a plain object, not a
    closure, so a controller holding it can be pickled (built in another process)."""

    b: np.ndarray
    a: np.ndarray
    rate_hz: float
    power: bool = False

    def __call__(self, frequency_hz: np.ndarray) -> np.ndarray:
        _, h = signal.freqz(self.b, self.a, worN=np.asarray(frequency_hz, dtype=float), fs=self.rate_hz)
        return np.abs(h) ** 2 if self.power else h


def metric_filter_response(rate_hz: float, cutoff_hz: float = 10.0, order: int = 5) -> FrequencyResponse:
    """|H|^2 of the paper's zero-phase Butterworth (what metrics.period_error applies)."""
    b, a = signal.butter(order, cutoff_hz, fs=rate_hz)
    return DigitalResponse(b, a, rate_hz, power=True)


def zoh_plant_response(model: PumpModel, rate_hz: float) -> FrequencyResponse:
    """P as the rig plays it: zero-order hold at rate_hz, discretised exactly (counts/count)."""
    b, a, _ = signal.cont2discrete((model.numerator, model.denominator), 1.0 / rate_hz, method="zoh")
    return DigitalResponse(np.atleast_1d(np.squeeze(b)), np.asarray(a), rate_hz)


def cubic_bspline_basis(samples: int, coefficients: int) -> np.ndarray:
    """Periodic uniform cubic B-spline basis, shape (samples, coefficients).

    Each row is a convex combination (non-negative, sums to 1), so coefficients within the
    actuator's limits give a signal within them: bounds on z are bounds on u. The smooth
    basis is also the learning's robustness filter: nothing above about half the knot
    rate can be learned.
    """
    if not 4 <= coefficients <= samples:
        raise PumpConfigError("basis coefficients", coefficients, f"an integer in [4, {samples}]")
    position = np.arange(samples) * coefficients / samples  # in knot spacings
    distance = position[:, None] - np.arange(coefficients)[None, :]
    distance = np.abs((distance + coefficients / 2.0) % coefficients - coefficients / 2.0)
    basis = np.where(
        distance < 1.0,
        2.0 / 3.0 - distance**2 + 0.5 * distance**3,
        np.where(distance < 2.0, (2.0 - distance) ** 3 / 6.0, 0.0),
    )
    return basis


def hat_basis(samples: int, coefficients: int) -> np.ndarray:
    """Periodic piecewise-linear basis (samples, coefficients), rows convex combinations."""
    if not 2 <= coefficients <= samples:
        raise PumpConfigError("basis coefficients", coefficients, f"an integer in [2, {samples}]")
    position = np.arange(samples) * coefficients / samples
    distance = position[:, None] - np.arange(coefficients)[None, :]
    distance = np.abs((distance + coefficients / 2.0) % coefficients - coefficients / 2.0)
    return np.maximum(1.0 - distance, 0.0)


def butterworth_magnitude(cutoff_hz: float, order: int = 4) -> FrequencyResponse:
    """|H| of a Butterworth low-pass, applied zero-phase (a periodic Q filter)."""

    def response(frequency_hz: np.ndarray) -> np.ndarray:
        ratio = np.asarray(frequency_hz, dtype=float) / cutoff_hz
        return 1.0 / np.sqrt(1.0 + ratio ** (2 * order))

    return response


def basis_filter_matrix(basis: np.ndarray, rate_hz: float, response: FrequencyResponse) -> np.ndarray:
    """Matrix Q on basis coefficients: filter the signal B z periodically, refit to the basis."""
    filtered = apply_periodic(basis, rate_hz, response)
    solution, *_ = np.linalg.lstsq(basis, filtered, rcond=None)
    return solution


def fit_to_basis(values: np.ndarray, basis: np.ndarray, low: float, high: float) -> np.ndarray:
    """Basis coefficients (least squares) of a signal, kept within [low, high]."""
    coefficients, *_ = np.linalg.lstsq(basis, np.asarray(values, dtype=float), rcond=None)
    return np.clip(coefficients, low, high)


def decimation_rows(samples: int, step: int) -> np.ndarray:
    """Indices of every `step`-th sample of the period (rows kept in the lifted cost)."""
    require_range("decimation step", step, 1, samples)
    return np.arange(0, samples, int(step))

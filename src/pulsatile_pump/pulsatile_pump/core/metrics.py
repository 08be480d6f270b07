"""The paper's error metric and related per-period figures.

The paper filters the 1 kHz flow with a 5th-order Butterworth at 10 Hz, zero phase, and
reports e(t) = |Q_f - Q_ref| / Q_ref over one period (mean 1.3 %, max 3.6 % at 0.47 s).
One period of a periodic run is filtered as periodic (|H|^2 applied in the DFT, exactly what
forward-backward filtering converges to on an endless repetition), so there are no edge
transients; no time shift is ever applied.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from functools import lru_cache

import numpy as np
from scipy import signal

from .errors import PumpConfigError, require_range

PAPER_MEAN_ERROR_PCT = 1.3
PAPER_MAX_ERROR_PCT = 3.6
PAPER_MAX_ERROR_TIME_S = 0.47


@dataclass(frozen=True)
class PeriodError:
    """The paper's relative error over one period, in percent."""

    mean_pct: float
    max_pct: float
    t_max_s: float
    rms_lpm: float
    mean_flow_error_lpm: float

    def as_dict(self) -> dict[str, float]:
        """Plain dict (for tables, JSON and topics)."""
        return asdict(self)


def periodic_zero_phase_lowpass(
    q: np.ndarray, rate_hz: float, cutoff_hz: float = 10.0, order: int = 5
) -> np.ndarray:
    """Zero-phase Butterworth low-pass of one period of a periodic signal.

    Multiplies each DFT bin by |H(e^jw)|^2 (forward-backward filtering of the periodic
    extension), so a period is filtered without edge effects.
    """
    q = np.asarray(q, dtype=float)
    require_range("rate_hz", rate_hz, 0.0, low_open=True)
    require_range("cutoff_hz", cutoff_hz, 0.0, rate_hz / 2.0, low_open=True, high_open=True)
    return np.fft.irfft(np.fft.rfft(q) * _squared_response(q.size, rate_hz, cutoff_hz, order), n=q.size)


@lru_cache(maxsize=64)
def _squared_response(samples: int, rate_hz: float, cutoff_hz: float, order: int) -> np.ndarray:
    """|H|^2 of the Butterworth at the DFT bins of a period (designed once per period length:
    the design cost more than the filtering, every period of a days-long analysis)."""
    b, a = signal.butter(order, cutoff_hz, fs=rate_hz)
    bins = np.fft.rfftfreq(samples, d=1.0 / rate_hz)
    _, response = signal.freqz(b, a, worN=bins, fs=rate_hz)
    squared = np.abs(response) ** 2
    squared.flags.writeable = False
    return squared


def period_error(
    q_measured_lpm: np.ndarray,
    q_reference_lpm: np.ndarray,
    rate_hz: float,
    cutoff_hz: float = 10.0,
    filter_order: int = 5,
) -> PeriodError:
    """The paper's metric for one period of measured and reference flow (l/min)."""
    measured = np.asarray(q_measured_lpm, dtype=float)
    reference = np.asarray(q_reference_lpm, dtype=float)
    if measured.shape != reference.shape or measured.ndim != 1 or measured.size < 8:
        raise PumpConfigError(
            "period samples", f"{measured.shape} vs {reference.shape}", "equal 1-D lengths >= 8"
        )
    if np.any(reference <= 0.0):
        raise PumpConfigError("reference flow", float(reference.min()), "> 0 l/min everywhere")
    if not np.all(np.isfinite(measured)):
        raise PumpConfigError("measured flow", "NaN or inf", "finite samples")
    filtered = periodic_zero_phase_lowpass(measured, rate_hz, cutoff_hz, filter_order)
    relative = np.abs(filtered - reference) / reference
    i_max = int(np.argmax(relative))
    return PeriodError(
        mean_pct=float(100.0 * relative.mean()),
        max_pct=float(100.0 * relative[i_max]),
        t_max_s=float(i_max / rate_hz),
        rms_lpm=float(np.sqrt(np.mean((filtered - reference) ** 2))),
        mean_flow_error_lpm=float(measured.mean() - reference.mean()),
    )


PERIOD_METRIC_FIELDS: dict[str, str] = {
    "period_index": "period counted by the rig; -1 announces a controller's opening table",
    "start_time_s": "start of the period on the rig's clock, s",
    "mean_pct": "mean |error| over the period, % of the reference (the paper's metric)",
    "max_pct": "largest |error| over the period, % of the reference",
    "t_max_s": "time of the largest error within the period, s",
    "rms_lpm": "root-mean-square error, l/min",
    "mean_flow_error_lpm": "mean flow minus mean reference, l/min",
    "offset_duty": "run-to-run offset the controller holds after the period, duty fraction",
    "samples": "samples of the period that arrived",
    "complete": "1 when every sample of the period arrived",
    "learned": "1 when the controller learned from the period (every check passed)",
    "compute_ms": "time to score the period and compute the update, ms",
    "table_sequence": "duty_table messages sent once this period's update is out",
    "offset_sequence": "duty_offset messages sent once this period's update is out",
}
"""What the supervisor publishes per period on `period_metrics`, in order, with units: one list
for the supervisor, the live view's schema and pulsatile_pump_interfaces/PeriodMetrics."""


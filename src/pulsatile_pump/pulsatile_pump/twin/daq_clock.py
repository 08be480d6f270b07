"""The DAQ's sample clock against the firmware's: two crystals (or a resonator) that disagree.

Model. Firmware time t_fw (simavr's, CPU cycles / 16 MHz) runs at (1 + e_fw) of the DAQ's
nominal time, e_fw = firmware_clock_error_ppm: a Mega with a ceramic resonator is off by up
to ±0.5 % (±5000 ppm), one with a crystal by tens of ppm. On top, the DAQ's rate wanders
slowly, a sinusoid of wander_ppm amplitude and wander_period_s (temperature). DAQ sample n is
taken at DAQ time n / rate, which is firmware time

    t_fw(n) = t_start + (1 + e_fw) (n / rate + start_offset_s + phi(n / rate)),
    phi(t)  = wander_ppm 1e-6 P / (2 pi) (1 - cos(2 pi t / P))     (the integrated wander)

with t_start the firmware time at which acquisition was started, start_offset_s the DAQ's
first sample after it (its own phase against the firmware's PWM grid). At -0.5 % a 1000-sample
firmware period (1 s on the firmware clock) lasts 1005 DAQ samples.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.errors import require_range

MAX_CLOCK_ERROR_PPM = 5000.0
"""±0.5 %: a ceramic resonator's tolerance, the worst a Mega board has."""


@dataclass(frozen=True)
class DaqClock:
    """Sample times of the DAQ on the firmware's clock (units in the names)."""

    rate_hz: float = 1000.0
    firmware_clock_error_ppm: float = 0.0
    start_offset_s: float = 0.0
    wander_ppm: float = 0.0
    wander_period_s: float = 600.0

    def __post_init__(self) -> None:
        require_range("clock.rate_hz", self.rate_hz, 1.0, 250000.0)
        limit = MAX_CLOCK_ERROR_PPM
        require_range("clock.firmware_clock_error_ppm", self.firmware_clock_error_ppm, -limit, limit)
        require_range("clock.start_offset_s", self.start_offset_s, 0.0, 10.0)
        require_range("clock.wander_ppm", self.wander_ppm, 0.0, 500.0)
        require_range("clock.wander_period_s", self.wander_period_s, 1.0, 1e6)

    @property
    def ratio(self) -> float:
        """Firmware seconds per DAQ second (1 + e_fw)."""
        return 1.0 + 1e-6 * self.firmware_clock_error_ppm

    def wander_s(self, daq_t_s: np.ndarray) -> np.ndarray:
        """Integrated wander phi(t), s."""
        p = self.wander_period_s
        return 1e-6 * self.wander_ppm * p / (2 * np.pi) * (1.0 - np.cos(2 * np.pi * np.asarray(daq_t_s) / p))

    def firmware_time_s(self, sample_index: np.ndarray, start_fw_s: float) -> np.ndarray:
        """Firmware time of DAQ samples (index from the start of acquisition), s."""
        t = np.asarray(sample_index, dtype=float) / self.rate_hz
        return start_fw_s + self.ratio * (t + self.start_offset_s + self.wander_s(t))

    def daq_time_s(self, firmware_t_s: np.ndarray, start_fw_s: float) -> np.ndarray:
        """DAQ time of firmware instants (inverse of firmware_time_s by fixed point; wander is tiny)."""
        base = (np.asarray(firmware_t_s, dtype=float) - start_fw_s) / self.ratio - self.start_offset_s
        t = base
        for _ in range(3):
            t = base - self.wander_s(t)
        return t

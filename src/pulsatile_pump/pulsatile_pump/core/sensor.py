"""The flow sensor's known dynamics: the flowmeter's output filter and a pure delay.

A Transonic flowmeter low-pass filters its analog output (front-panel setting 10, 40, 100 or
160 Hz; the paper used 160 Hz), and the path from the flow in the tube to a DAQ sample adds
a delay (the transit to the probe, the meter's processing, the DAQ's own buffering). Both are
known to the lab, not identified: they are a setting on the meter and a number on its data
sheet. Modelled as

    measured(f) = H_filter(f) * exp(-2j pi f delay_s) * flow(f)

with H_filter a Butterworth of `order` at `cutoff_hz` (order 0: no filter), the same one the
simulated rig applies (discretised by the bilinear transform with the cutoff prewarped, as
scipy.signal.butter(fs=...) does). Identification takes it out of the measured flow's model,
the controller aims the flow *before* the sensor at the reference, and the rig simulates it.
The simulated delay is a whole number of samples (delay_s rounded at the rig's rate).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
from scipy import signal

from .errors import PumpConfigError, require_range
from .yaml_io import dataclass_from_parameters

TRANSONIC_FILTER_SETTINGS_HZ = (10.0, 40.0, 100.0, 160.0)
"""Output filter settings of a Transonic flowmeter's front panel (Hz)."""

MAX_SENSOR_DELAY_S = 0.05

FrequencyResponse = Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True)
class SensorDynamics:
    """Known flowmeter output filter (Butterworth, cutoff_hz, order; 0 = none) and delay (s)."""

    cutoff_hz: float = 160.0
    order: int = 2
    delay_s: float = 0.0

    def __post_init__(self) -> None:
        if int(self.order) != self.order or not 0 <= self.order <= 8:
            raise PumpConfigError("sensor.order", self.order, "an integer 0..8 (0 = no filter)")
        if self.order > 0:
            require_range("sensor.cutoff_hz", self.cutoff_hz, 0.0, low_open=True)
        require_range("sensor.delay_s", self.delay_s, 0.0, MAX_SENSOR_DELAY_S)

    def to_parameters(self, prefix: str = "sensor.") -> dict[str, Any]:
        """Dotted ROS parameter names and values (sensor.cutoff_hz, sensor.order, sensor.delay_s)."""
        return {f"{prefix}{f.name}": getattr(self, f.name) for f in fields(self)}

    @classmethod
    def from_parameters(
        cls, params: dict[str, Any], prefix: str = "sensor.", source: str | None = None
    ) -> SensorDynamics:
        """Build from dotted parameters (missing ones take the defaults: 160 Hz, order 2, no delay)."""
        return dataclass_from_parameters(cls, params, prefix, source)

    def delay_samples(self, rate_hz: float) -> int:
        """The delay as the rig simulates it: whole samples at rate_hz."""
        return round(self.delay_s * rate_hz)

    def discrete_sos(self, rate_hz: float) -> np.ndarray | None:
        """The filter at rate_hz as second-order sections (None: no filter)."""
        if self.order == 0:
            return None
        if not 0.0 < self.cutoff_hz < rate_hz / 2:
            raise PumpConfigError(
                "sensor.cutoff_hz", self.cutoff_hz, f"(0, {rate_hz / 2:g}) Hz at a {rate_hz:g} Hz rate"
            )
        return signal.butter(int(self.order), self.cutoff_hz, fs=rate_hz, output="sos")

    def response(self, rate_hz: float) -> FrequencyResponse:
        """Complex response measured/flow at frequencies (Hz), as sampled at rate_hz."""
        sos = self.discrete_sos(rate_hz)
        delay = self.delay_samples(rate_hz) / rate_hz

        def evaluate(frequency_hz: np.ndarray) -> np.ndarray:
            f = np.asarray(frequency_hz, dtype=float)
            h = np.ones_like(f, dtype=complex)
            if sos is not None:
                _, h = signal.sosfreqz(sos, worN=f, fs=rate_hz)
            return h * np.exp(-2j * np.pi * f * delay)

        return evaluate

    def group_delay_s(self, frequency_hz: float = 1.0, rate_hz: float = 1000.0) -> float:
        """Total lag of the sensor at a frequency (s): filter group delay plus the delay."""
        h = self.response(rate_hz)
        df = 1e-3
        phase = np.unwrap(np.angle(h(np.array([frequency_hz - df, frequency_hz + df]))))
        return float(-(phase[1] - phase[0]) / (2.0 * np.pi * 2.0 * df))


class SensorLine:
    """Stateful simulation of SensorDynamics on a sample stream (filter, then delay)."""

    def __init__(self, sensor: SensorDynamics, rate_hz: float, rest_lpm: float = 0.0):
        self.sensor = sensor
        self._sos = sensor.discrete_sos(rate_hz)
        self._delay = sensor.delay_samples(rate_hz)
        self._unit_state = None if self._sos is None else signal.sosfilt_zi(self._sos)
        self.reset(rest_lpm)

    def reset(self, rest_lpm: float = 0.0) -> None:
        """Settled at a constant flow (l/min)."""
        self._state = None if self._unit_state is None else self._unit_state * rest_lpm
        self._line = np.full(self._delay, float(rest_lpm))

    def run(self, flow_lpm: np.ndarray) -> np.ndarray:
        """The sensor's output for a block of flow samples (l/min), before noise."""
        out = np.asarray(flow_lpm, dtype=float)
        if self._sos is not None:
            out, self._state = signal.sosfilt(self._sos, out, zi=self._state)
        if self._delay:
            joined = np.concatenate([self._line, out])
            out, self._line = joined[: out.size], joined[out.size :]
        return out

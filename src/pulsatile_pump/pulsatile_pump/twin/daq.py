"""The simulated DAQ: two analog inputs (the flowmeter's voltage, the sync pin) on its own clock.

Acquisition is continuous from `start()`: sample n is taken at the firmware time the DAQ clock
gives (daq_clock.DaqClock), the flowmeter's output there is the sensor's filtered flow plus
white noise (noise_rms_lpm, seeded), turned into volts by the Transonic's calibration
(V = (Q - offset_lpm) / scale_lpm_per_volt), the sync input is sync_high_volts while the
firmware's sync pin is high. A sample is produced once the plant has computed the flow at its
time. What the reader does not take stays in the DAQ's buffer (buffer_samples); beyond it the
oldest samples are lost, as in a DAQ's overrun, and the next block says where it starts.

Fault hooks (the fault suite): `drop(samples)` loses the next samples (a buffer overrun),
`mask_sync_pulses(n)` hides the next n sync pulses (a missed pulse on the wire).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from ..core.errors import require_range
from .daq_clock import DaqClock
from .pin_stream import F_CPU_HZ, PinIntegrator
from .plant import TwinPlant


@dataclass(frozen=True)
class DaqWiring:
    """The flowmeter's calibration and the sync input (units in the names)."""

    scale_lpm_per_volt: float = 1.0
    offset_lpm: float = 0.0
    sync_high_volts: float = 5.0
    noise_rms_lpm: float = 0.01
    seed: int = 0
    buffer_samples: int = 10000

    def __post_init__(self) -> None:
        require_range("daq.noise_rms_lpm", self.noise_rms_lpm, 0.0, 1.0)
        require_range("daq.sync_high_volts", self.sync_high_volts, 0.5, 10.0)
        require_range("daq.buffer_samples", self.buffer_samples, 100, 10_000_000)
        if self.scale_lpm_per_volt == 0.0:
            require_range("daq.scale_lpm_per_volt", self.scale_lpm_per_volt, 1e-9)


@dataclass
class DaqSamples:
    """Consecutive samples from `first` (index since the start of acquisition)."""

    first: int
    volts: np.ndarray
    sync_volts: np.ndarray
    firmware_t_s: np.ndarray
    true_flow_lpm: np.ndarray
    sensor_lpm: np.ndarray
    duty: np.ndarray
    """The SSR pin's duty at each sample (truth, for benchmarks: a DAQ does not see it)."""


class SimulatedDaq:
    """Hardware-timed acquisition of the twin's two wires (see module docstring)."""

    def __init__(self, clock: DaqClock, wiring: DaqWiring):
        self.clock = clock
        self.wiring = wiring
        self.rng = np.random.default_rng(wiring.seed)
        self.start_fw_s: float | None = None
        self.next_index = 0
        self.buffer: deque[DaqSamples] = deque()
        self.buffered = 0
        self.lost = 0
        self._drop = 0
        self._mask_pulses = 0
        self._masking = False

    def start(self, firmware_now_s: float) -> None:
        """Acquisition starts: sample 0 at firmware_now_s plus the clock's start offset."""
        self.start_fw_s = firmware_now_s
        self.next_index = 0
        self.buffer.clear()
        self.buffered = 0

    def stop(self) -> None:
        self.start_fw_s = None

    def drop(self, samples: int) -> None:
        self._drop += int(samples)

    def mask_sync_pulses(self, pulses: int) -> None:
        self._mask_pulses += int(pulses)

    def acquire(self, plant: TwinPlant, pins: PinIntegrator) -> int:
        """Take every sample whose time the plant has reached; returns how many."""
        if self.start_fw_s is None:
            return 0
        known_s = min(plant.known_cycles, pins.known_cycle) / F_CPU_HZ
        last_t = self.clock.daq_time_s(np.array([known_s]), self.start_fw_s)[0]
        end = int(np.floor(last_t * self.clock.rate_hz))  # samples 0..end-1 are due
        if end <= self.next_index:
            return 0
        index = np.arange(self.next_index, end)
        t_fw = self.clock.firmware_time_s(index, self.start_fw_s)
        cycles = t_fw * F_CPU_HZ
        true_flow, sensor = plant.at_cycles(cycles)
        measured = sensor + self.wiring.noise_rms_lpm * self.rng.standard_normal(index.size)
        volts = (measured - self.wiring.offset_lpm) / self.wiring.scale_lpm_per_volt
        sync = self._sync(pins.sync_level(cycles.astype(np.int64))) * self.wiring.sync_high_volts
        self.next_index = end
        samples = DaqSamples(int(index[0]), volts, sync, t_fw, true_flow, sensor, plant.duty_at(cycles))
        if self._drop:
            lost = min(self._drop, index.size)
            self._drop -= lost
            self.lost += lost
            if lost == index.size:
                return 0
            samples = _tail(samples, lost)
        self.buffer.append(samples)
        self.buffered += samples.volts.size
        while self.buffered > self.wiring.buffer_samples:  # overrun: the oldest are overwritten
            excess = self.buffered - self.wiring.buffer_samples
            old = self.buffer[0]
            gone = min(excess, old.volts.size)
            if gone == old.volts.size:
                self.buffer.popleft()
            else:
                self.buffer[0] = _tail(old, gone)
            self.buffered -= gone
            self.lost += gone
        pins.forget_sync_before(int(cycles[-1]))
        plant.forget_before(int(cycles[-1]))
        return index.size

    def _sync(self, level: np.ndarray) -> np.ndarray:
        """The sync pin as the DAQ sees it, with masked pulses held low."""
        if not self._mask_pulses and not self._masking:
            return level
        out = level.copy()
        previous = 0.0
        for k, value in enumerate(level):
            if value and not previous and self._mask_pulses and not self._masking:
                self._masking = True
                self._mask_pulses -= 1
            if not value and self._masking:
                self._masking = False
            if self._masking:
                out[k] = 0.0
            previous = value
        return out

    def take(self, samples: int) -> DaqSamples | None:
        """The next `samples` consecutive samples (or None until they are there)."""
        if samples < 1 or self.buffered < samples:
            return None
        parts: list[DaqSamples] = []
        need = samples
        while need:
            head = self.buffer[0]
            if parts and head.first != parts[-1].first + parts[-1].volts.size:
                break  # samples were lost in between: this block ends at the gap
            n = min(need, head.volts.size)
            parts.append(_head(head, n))
            if n == head.volts.size:
                self.buffer.popleft()
            else:
                self.buffer[0] = _tail(head, n)
            self.buffered -= n
            need -= n
        return DaqSamples(
            parts[0].first,
            *(np.concatenate([getattr(p, name) for p in parts])
              for name in FIELDS),
        )


FIELDS = ("volts", "sync_volts", "firmware_t_s", "true_flow_lpm", "sensor_lpm", "duty")


def _head(s: DaqSamples, n: int) -> DaqSamples:
    return DaqSamples(s.first, *(getattr(s, name)[:n] for name in FIELDS))


def _tail(s: DaqSamples, n: int) -> DaqSamples:
    return DaqSamples(s.first + n, *(getattr(s, name)[n:] for name in FIELDS))

"""The pump, the flow loop and the flowmeter of the twin, stepped by the firmware's pin.

The core's simulated rig (core.rig.SimulatedRig: dead band, gain drift, P(s), the pump's flow
map, the Transonic's output filter and delay) is stepped once per cell of firmware time
(pin_stream.CELL_CYCLES, 1 ms) with the duty the SSR pin actually had in that cell, so the
firmware's quantisation, limits, slew, stop and reset reach the plant as they are. The
firmware's PWM resolution is the firmware's business: the rig's own quantisation is turned
off (16 bits). The plant runs on physical time: a cell of 1 ms firmware time lasts
1 ms / (1 + e_fw) (daq_clock), the rig's sample rate is the firmware's cell rate on the DAQ's
time base. Sensor noise is added by the DAQ per sample, not here.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..core.model import PumpModel
from ..core.rig import RigConfig, SimulatedRig
from .pin_stream import CELL_CYCLES, F_CPU_HZ


class TwinPlant:
    """Flow before and after the sensor at the start of every cell of firmware time."""

    def __init__(self, plant: PumpModel, rig: RigConfig, firmware_clock_ratio: float = 1.0):
        floor = -1.0 if plant.actuator.quadrants == 4 else 0.0
        unquantised = replace(plant.actuator, resolution_bits=16, duty_min=floor, duty_max=1.0)
        cell_rate_hz = F_CPU_HZ / CELL_CYCLES * firmware_clock_ratio  # cells per DAQ (physical) second
        config = replace(rig, sample_rate_hz=cell_rate_hz, noise_rms_lpm=0.0)
        self.rig = SimulatedRig(replace(plant, actuator=unquantised), config)
        self.cells = 0
        self.true_lpm = np.zeros(0)
        self.sensor_lpm = np.zeros(0)
        self.duty = np.zeros(0)
        self.first_kept = 0
        q_rest = float(plant.nonlinearity.physical_flow(np.zeros(1))[0])
        self._rest = q_rest

    def step(self, duty: np.ndarray) -> None:
        """Play one duty per cell (signed fraction: the pin's duty, the H-bridge's sign)."""
        if duty.size == 0:
            return
        block = self.rig.run(duty)
        self.true_lpm = np.concatenate([self.true_lpm, block.true_flow_lpm])
        self.sensor_lpm = np.concatenate([self.sensor_lpm, block.flow_lpm])
        self.duty = np.concatenate([self.duty, block.duty_applied])
        self.cells += duty.size

    def at_cycles(self, cycles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(true flow, sensor output) in l/min at firmware cycles, linear between cell starts.

        Output k of the discretised plant is the flow at the start of cell k (ZOH: it depends
        on the duty of cells before k only).
        """
        position = np.asarray(cycles, dtype=float) / CELL_CYCLES - self.first_kept
        grid = np.arange(self.true_lpm.size)
        return (np.interp(position, grid, self.true_lpm, left=self._rest),
                np.interp(position, grid, self.sensor_lpm, left=self._rest))

    def duty_at(self, cycles: np.ndarray) -> np.ndarray:
        """The pin's duty (signed fraction) in the cell each firmware cycle falls in."""
        index = (np.asarray(cycles) // CELL_CYCLES).astype(np.int64) - self.first_kept
        inside = (index >= 0) & (index < self.duty.size)
        out = np.zeros(index.shape)
        out[inside] = self.duty[index[inside]]
        return out

    @property
    def known_cycles(self) -> int:
        """Flow is known up to (the start of) the last computed cell."""
        return (self.cells - 1) * CELL_CYCLES if self.cells else 0

    def forget_before(self, cycle: int) -> None:
        """Drop cells no DAQ sample will ask about again (the run can last hours)."""
        drop = int(cycle // CELL_CYCLES) - 2 - self.first_kept
        if drop > 1000:
            self.true_lpm = self.true_lpm[drop:]
            self.sensor_lpm = self.sensor_lpm[drop:]
            self.duty = self.duty[drop:]
            self.first_kept += drop

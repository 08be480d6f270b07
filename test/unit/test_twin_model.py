"""The twin's ROS-free parts: the pin integrator, the DAQ clock, the DAQ, the settings."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from pulsatile_pump.core.errors import PumpConfigError
from pulsatile_pump.core.model import PumpModel
from pulsatile_pump.core.paths import config_file
from pulsatile_pump.core.rig import RigConfig
from pulsatile_pump.twin.config import TwinConfig
from pulsatile_pump.twin.daq import DaqWiring, SimulatedDaq
from pulsatile_pump.twin.daq_clock import DaqClock
from pulsatile_pump.twin.pin_stream import CELL_CYCLES, PinIntegrator
from pulsatile_pump.twin.plant import TwinPlant


def _pwm(pins: PinIntegrator, start: int, periods: int, high: int, period: int = 16_000, direction: int = 0):
    for k in range(periods):
        pins.feed(f"W {start + k * period} {period} {high} {direction}")


def test_pin_integrator_sums_the_high_time_into_firmware_cells():
    pins = PinIntegrator()
    _pwm(pins, 8_000, 3, 4_000)  # PWM periods straddle the cells: [8000, 12000) high in each
    first, duty = pins.take_cells()
    assert first == 0
    assert duty.size == 3  # cells complete up to cycle 56000
    np.testing.assert_allclose(duty, [4_000 / CELL_CYCLES] * 3)
    pins.feed("I 80000")  # the timer stopped: the pin was low
    first, duty = pins.take_cells()
    assert (first, duty.tolist()) == (3, [0.0, 0.0])


def test_pin_integrator_four_quadrants_reverse_with_dir_and_one_quadrant_ignores_it():
    for four, sign in ((True, -1.0), (False, 1.0)):
        pins = PinIntegrator(four_quadrant=four)
        _pwm(pins, 0, 2, 8_000, direction=1)
        np.testing.assert_allclose(pins.take_cells()[1], [0.5 * sign] * 2)


def test_pin_integrator_sync_level_from_edges():
    pins = PinIntegrator()
    for line in ("S 100 1", "S 500 0", "S 900 1"):
        pins.feed(line)
    assert pins.sync_level(np.array([50, 100, 499, 500, 901])).tolist() == [0, 1, 1, 0, 1]


@pytest.mark.parametrize("ppm,samples", [(-5000.0, 1005), (5000.0, 995), (-50.0, 1000), (0.0, 1000)])
def test_daq_clock_counts_the_firmware_period_in_its_own_samples(ppm, samples):
    clock = DaqClock(firmware_clock_error_ppm=ppm)
    t0 = 3.25
    daq_s = clock.daq_time_s(np.array([t0 + 1.0, t0 + 2.0]), t0)
    assert round((daq_s[1] - daq_s[0]) * clock.rate_hz) == samples  # one 1 s firmware period


def test_daq_clock_inverse_with_offset_and_wander():
    clock = DaqClock(firmware_clock_error_ppm=-5000.0, start_offset_s=0.00037, wander_ppm=50.0,
                     wander_period_s=20.0)
    n = np.arange(0, 60_000, 997)
    t_fw = clock.firmware_time_s(n, 1.5)
    np.testing.assert_allclose(clock.daq_time_s(t_fw, 1.5) * clock.rate_hz, n, atol=1e-6)


def test_daq_clock_refuses_more_than_half_a_percent():
    with pytest.raises(PumpConfigError, match="clock.firmware_clock_error_ppm"):
        DaqClock(firmware_clock_error_ppm=6000.0)


def _daq_and_plant(buffer_samples: int = 10_000, noise: float = 0.0):
    plant = TwinPlant(PumpModel.load(config_file("model.yaml")), RigConfig())
    return SimulatedDaq(DaqClock(), DaqWiring(noise_rms_lpm=noise, buffer_samples=buffer_samples)), plant


def test_daq_samples_the_plant_in_blocks_and_a_gap_moves_the_index_on():
    daq, plant = _daq_and_plant()
    pins = PinIntegrator()
    daq.start(0.0)
    _pwm(pins, 0, 2000, 8_000)
    plant.step(pins.take_cells()[1])
    assert daq.acquire(plant, pins) > 1900
    first = daq.take(500)
    assert first.first == 0 and first.volts.size == 500
    assert np.all(np.diff(first.firmware_t_s) > 0)
    daq.drop(300)
    _pwm(pins, 2000 * 16_000, 2000, 8_000)
    plant.step(pins.take_cells()[1])
    daq.acquire(plant, pins)
    blocks = [daq.take(500) for _ in range(4)]
    starts = [b.first for b in blocks if b is not None]
    assert starts[0] == 500
    jump = [b.first for b in blocks if b is not None and b.first % 500 != 0]
    assert daq.lost == 300 and jump, starts  # the block after the gap starts 300 samples on


def test_daq_overrun_loses_the_oldest_and_masked_sync_pulse_reads_low():
    daq, plant = _daq_and_plant(buffer_samples=1000)
    pins = PinIntegrator()
    for edge in range(0, 3000 * 16_000, 1000 * 16_000):
        pins.feed(f"S {edge + 50} 1")
        pins.feed(f"S {edge + 5 * 16_000} 0")
    daq.start(0.0)
    daq.mask_sync_pulses(1)
    _pwm(pins, 0, 3000, 8_000)
    plant.step(pins.take_cells()[1])
    daq.acquire(plant, pins)
    assert daq.lost >= 1900 and daq.buffered <= 1000
    block = daq.take(daq.buffered)
    rising = np.flatnonzero(np.diff(block.sync_volts) > 2.5)
    assert rising.size == 1  # of the pulses at 1 s and 2 s, the first was masked


def test_twin_config_ships_valid_and_refuses_a_wrong_build():
    config = TwinConfig.load()
    assert config.firmware in ("1q", "4q") and config.rig_path.exists()
    with pytest.raises(PumpConfigError, match="twin.firmware"):
        TwinConfig(firmware="2q")
    with pytest.raises(PumpConfigError, match="twin.speeed"):
        TwinConfig.from_parameters({"twin.speeed": 1.0})


def test_twin_package_loads_no_rclpy():
    code = ("import sys, pulsatile_pump.twin.server, pulsatile_pump.twin.analysis, "
            "pulsatile_pump.twin.daq_source, pulsatile_pump.twin.control; print('rclpy' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_rig_files_cut_periods_on_the_daq_clock_only(tmp_path):
    from pulsatile_pump.cli.run_graph import period_clock_problem

    shipped = config_file("graph_rig.yaml")
    assert period_clock_problem(shipped) == ""
    text = shipped.read_text()
    firmware_clock = tmp_path / "firmware_clock.yaml"
    firmware_clock.write_text(text.replace("sync_channel: Dev1/ai1", 'sync_channel: ""')
                              .replace("publish_period_start: false", "publish_period_start: true"))
    assert "flow_sensor.sync_channel is empty" in period_clock_problem(firmware_clock)
    both = tmp_path / "both.yaml"
    both.write_text(text.replace("publish_period_start: false", "publish_period_start: true"))
    assert "two clocks announce periods" in period_clock_problem(both)

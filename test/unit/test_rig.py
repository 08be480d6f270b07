"""Simulated rig: determinism, block independence, unmodelled effects present."""

import numpy as np
import pytest
from pulsatile_pump.core.errors import PumpConfigError
from pulsatile_pump.core.model import paper_model
from pulsatile_pump.core.paths import config_file
from pulsatile_pump.core.rig import RigConfig, SimulatedRig


def _staircase(samples=3000):
    return np.repeat([0.2, 0.6, 0.4], samples // 3)


def test_same_seed_same_output_whatever_the_block_sizes():
    a = SimulatedRig(paper_model(), RigConfig(seed=7))
    b = SimulatedRig(paper_model(), RigConfig(seed=7))
    duty = _staircase()
    whole = a.run(duty).flow_lpm
    parts = np.concatenate([b.run(chunk).flow_lpm for chunk in np.array_split(duty, [1, 50, 777, 2000])])
    np.testing.assert_array_equal(whole, parts)
    c = SimulatedRig(paper_model(), RigConfig(seed=8))
    assert not np.allclose(c.run(duty).flow_lpm, whole)


def test_steady_state_matches_the_plant_within_noise():
    rig = SimulatedRig(paper_model(), RigConfig(dead_band_duty=0.0))
    block = rig.run(0.6, samples=8000)
    expected = paper_model().steady_flow(rig.plant.actuator.quantise(0.6))
    assert block.flow_lpm[-3000:].mean() == pytest.approx(float(expected), abs=0.002)
    assert block.flow_lpm[-3000:].std() == pytest.approx(0.01, rel=0.15)


def test_dead_band_stops_the_motor_at_small_duty():
    rig = SimulatedRig(paper_model(), RigConfig(noise_rms_lpm=0.0, dead_band_duty=0.02))
    assert np.max(np.abs(rig.run(0.015, samples=2000).true_flow_lpm)) < 1e-12


def test_sensor_filter_smooths_the_step_but_keeps_the_level():
    ideal = SimulatedRig(paper_model(), RigConfig(noise_rms_lpm=0.0).without_unmodelled_effects())
    real = SimulatedRig(paper_model(), RigConfig(noise_rms_lpm=0.0, dead_band_duty=0.0))
    a = ideal.run(0.5, samples=6000).flow_lpm
    b = real.run(0.5, samples=6000).flow_lpm
    assert b[-1] == pytest.approx(a[-1], rel=1e-6)
    assert np.max(np.abs(a - b)) > 1e-3  # the 160 Hz filter delays the resonance


def test_gain_drift_raises_the_flow_over_time():
    rig = SimulatedRig(
        paper_model(), RigConfig(noise_rms_lpm=0.0, gain_drift_fraction=0.05, gain_drift_time_constant_s=20)
    )
    q = rig.run(0.5, samples=60000).flow_lpm
    gain_end = 1 + 0.05 * (1 - np.exp(-60 / 20))
    counts = rig.plant.counts_from_duty((rig.plant.actuator.quantise(0.5) - 0.01) / 0.99) * gain_end
    assert q[-1] == pytest.approx(float(rig.plant.nonlinearity.flow(rig.plant.dc_gain * counts)), rel=2e-3)
    assert q[-1000:].mean() > q[4000:5000].mean() * 1.01


def test_quantisation_to_8_bits():
    rig = SimulatedRig(paper_model())
    applied = rig.run(np.full(10, 0.50001)).duty_applied
    np.testing.assert_allclose(applied, 128 / 255)


def test_four_quadrant_rig_pumps_backwards_on_negative_duty():
    plant = paper_model().with_actuator(quadrants=4, duty_min=-1.0)
    rig = SimulatedRig(plant, RigConfig(noise_rms_lpm=0.0))
    assert rig.run(-0.5, samples=6000).flow_lpm[-1] < -0.5


def test_shipped_rig_file_and_round_trip(tmp_path):
    rig = SimulatedRig.load(config_file("sim_rig.yaml"))
    assert rig.config.sensor_cutoff_hz == 160.0
    assert rig.config.noise_rms_lpm == 0.01
    again = SimulatedRig.load(rig.save(tmp_path / "rig.yaml"))
    assert again.config == rig.config and again.plant == rig.plant


def test_rig_rejects_bad_config_and_input():
    with pytest.raises(PumpConfigError, match="rig.noise_rms_lpm"):
        RigConfig(noise_rms_lpm=-1)
    with pytest.raises(PumpConfigError, match="rig.sensor_cutoff_hz"):
        RigConfig(sensor_cutoff_hz=600.0)
    with pytest.raises(PumpConfigError, match="rig.bogus"):
        RigConfig.from_parameters({"rig.bogus": 1})
    with pytest.raises(PumpConfigError, match="duty"):
        SimulatedRig(paper_model()).run(np.array([0.1, np.nan]))


def test_a_load_step_carries_the_running_state_and_refuses_what_a_running_rig_cannot_change():
    """changed_rig: the same samples as one rig until the step, the windkessel's pressure goes on
    without a jump, and the sensor's dynamics or the seed cannot change while it runs."""
    from dataclasses import replace

    from pulsatile_pump.core.control.scenarios import changed_rig, mismatched_plant

    config = RigConfig(seed=3, windkessel_resistance_pa_s_per_m3=8.9e8,
                       windkessel_compliance_m3_per_pa=1.7e-9)
    duty = 0.4 + 0.2 * np.sin(2 * np.pi * np.arange(2000) / 1000)
    whole, stepped = SimulatedRig(paper_model(), config), SimulatedRig(paper_model(), config)
    reference = whole.run(duty)
    first = stepped.run(duty[:1000])
    same = changed_rig(stepped, paper_model())  # a "step" to the same plant changes nothing
    second = same.run(duty[1000:])
    assert np.array_equal(np.concatenate([first.flow_lpm, second.flow_lpm]), reference.flow_lpm)
    assert np.array_equal(np.concatenate([first.pressure_pa, second.pressure_pa]), reference.pressure_pa)

    lower = changed_rig(SimulatedRig(paper_model(), config), mismatched_plant(paper_model(), gain_factor=0.9))
    assert lower.time_s == 0.0 and lower.config == config
    for field, value in [("sensor_cutoff_hz", 40.0), ("sensor_delay_s", 0.005), ("seed", 4),
                         ("windkessel_compliance_m3_per_pa", 2e-9)]:
        with pytest.raises(PumpConfigError, match=f"rig.{field}"):
            changed_rig(stepped, paper_model(), replace(config, **{field: value}))
    noisier = changed_rig(stepped, paper_model(), replace(config, noise_rms_lpm=0.05, dead_band_duty=0.03))
    assert noisier.config.noise_rms_lpm == 0.05

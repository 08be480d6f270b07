"""The whole identification on the simulated rig: programme, settling, accuracy, files, errors."""

from dataclasses import replace

import numpy as np
import pytest
from pulsatile_pump.core.errors import PumpConfigError
from pulsatile_pump.core.identification import (
    ExperimentData,
    IdentificationConfig,
    InsufficientExcitationError,
    NotSettledError,
    fit_from_data,
    identify_rig,
    programme_table,
)
from pulsatile_pump.core.identification.programme import plan, run_on_rig
from pulsatile_pump.core.identification.settling import settled_index
from pulsatile_pump.core.model import LogNonlinearity, PumpModel
from pulsatile_pump.core.paths import config_file
from pulsatile_pump.core.rig import SimulatedRig

PLANT = {"slow_pole_rad_s": 2.932, "resonance_hz": np.sqrt(1580.0) / (2 * np.pi),
         "damping": 2.6 / (2 * np.sqrt(1580.0)), "dc_gain": 1.0}  # DC gain in the staircase's scale


def default_rig(seed: int = 0) -> SimulatedRig:
    rig = SimulatedRig.load(config_file("sim_rig.yaml"))
    return SimulatedRig(rig.plant, replace(rig.config, seed=seed))


PROGRESS = []


@pytest.fixture(scope="module")
def result():
    PROGRESS.clear()
    return identify_rig(default_rig(), progress=PROGRESS.append)


def true_steady_flow(rig: SimulatedRig, counts: np.ndarray) -> np.ndarray:
    _, effective = rig._effective_counts(counts / 255.0, np.zeros(counts.size))
    return rig.plant.nonlinearity.physical_flow(rig.plant.dc_gain * effective)


def test_default_rig_meets_the_accuracy_goals(result):
    p = result.dynamics.parameters
    assert result.dynamics.structure.poles == 3 and result.dynamics.structure.zeros == 0
    assert p["slow_pole_rad_s"] == pytest.approx(PLANT["slow_pole_rad_s"], rel=0.03)
    assert p["resonance_hz"] == pytest.approx(PLANT["resonance_hz"], rel=0.01)
    assert p["damping"] == pytest.approx(PLANT["damping"], rel=0.15)
    assert p["dc_gain"] == pytest.approx(PLANT["dc_gain"], rel=0.02)
    rig = default_rig()
    counts = np.arange(256.0)
    q_true = true_steady_flow(rig, counts)
    inside = (q_true >= 0.5) & (q_true <= 1.4)
    error = np.abs(result.model.steady_flow(counts[inside] / 255.0) - q_true[inside])
    assert np.max(error) < 0.005 * 1.5


def test_model_report_and_raw_data(result, tmp_path):
    assert result.model.actuator == default_rig().plant.actuator
    report = result.report
    for key in ("poles_rad_s", "dc_gain", "parameters", "std_errors", "nonlinearity", "time_fit",
                "frequency_fit", "order_selection", "experiment_duration_s"):
        assert key in report
    assert report["parameters"]["resonance_hz"] > 0 and report["std_errors"]["resonance_hz"] > 0
    assert report["time_fit"]["weighted_rms"] == pytest.approx(1.0, abs=0.1)
    assert report["frequency_fit"]["magnitude_rms_db"] < 2.0
    assert report["experiment_duration_s"] < 70.0  # a lab waits through it
    saved = PumpModel.load(result.model.save(tmp_path / "model.yaml"))
    np.testing.assert_allclose(saved.denominator, result.model.denominator)
    npz, csv = result.data.save(tmp_path)
    again = ExperimentData.load(npz)
    np.testing.assert_array_equal(again.flow_lpm, result.data.flow_lpm)
    assert again.segments == result.data.segments
    assert csv.read_text().splitlines()[0] == "t_s,duty,flow_lpm,segment"


def test_progress_counts_every_programme_step(result):
    seen = PROGRESS
    n = len(plan(IdentificationConfig()))
    assert [p.step for p in seen[:n]] == list(range(1, n + 1))
    assert seen[-1].remaining_s == 0.0 and seen[0].remaining_s > 30.0


def test_fit_from_a_recording_of_the_fixed_table(result):
    config = IdentificationConfig()
    rig = default_rig(seed=5)
    table, _ = programme_table(config, rig.config.sample_rate_hz)
    block = rig.run(table)
    fitted = fit_from_data(block.t_s, block.duty_applied, block.flow_lpm, config)
    p = fitted.dynamics.parameters
    assert p["resonance_hz"] == pytest.approx(PLANT["resonance_hz"], rel=0.01)
    assert p["slow_pole_rad_s"] == pytest.approx(PLANT["slow_pole_rad_s"], rel=0.03)
    assert len(fitted.data.segments) == len(plan(config))


def test_settling_detection_on_a_decay_and_a_ramp():
    rate = 1000.0
    t = np.arange(8000) / rate
    noise = 0.01 * np.random.default_rng(0).standard_normal(t.size)
    decay = 1.0 - 0.2 * np.exp(-3.0 * t) + noise
    index = settled_index(decay, rate, 0.5, 0.001, 3.0)
    assert index is not None and 0.2 * np.exp(-3.0 * index / rate) < 0.01
    ramp = 0.01 * t + noise  # 5 ml/min more every window: never settles
    assert settled_index(ramp, rate, 0.5, 0.001, 3.0) is None


def test_a_level_that_never_settles_is_an_error():
    slow = PumpModel((0.1,), (1.0, 0.1), LogNonlinearity(0.6, 0.05, 1.0, 0.0))  # 10 s time constant
    rig = SimulatedRig(slow, default_rig().config)
    config = IdentificationConfig(max_hold_s=4.0)
    with pytest.raises(NotSettledError, match="did not settle within its hold of 4.0 s"):
        run_on_rig(rig, config)


def test_steps_too_small_for_the_noise_are_an_error():
    config = IdentificationConfig(step_amplitudes_duty=(0.004,), min_hold_s=1.0, max_hold_s=6.0)
    rig = SimulatedRig(default_rig().plant, replace(default_rig().config, noise_rms_lpm=0.05))
    with pytest.raises(InsufficientExcitationError, match="too small for the noise"):
        identify_rig(rig, config)


def test_config_file_and_bad_values():
    assert IdentificationConfig.load(config_file("identification.yaml")) == IdentificationConfig(prbs_s=8.0)
    with pytest.raises(PumpConfigError, match="staircase.weights"):
        IdentificationConfig(weights=(1.0,) * 8)
    with pytest.raises(PumpConfigError, match="staircase.levels_duty"):
        IdentificationConfig(levels_duty=(0.1, 0.3, 0.2, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0))
    with pytest.raises(PumpConfigError, match=r"steps.amplitudes_duty\[0\]"):
        IdentificationConfig(step_amplitudes_duty=(0.5,))
    with pytest.raises(PumpConfigError, match="identification.steps.hold"):
        IdentificationConfig.from_parameters({"identification.steps.hold": 1.0})
    with pytest.raises(PumpConfigError, match="dynamics.criterion"):
        IdentificationConfig(order_criterion="r2")


def test_a_recording_whose_levels_were_held_too_short_is_an_error():
    slow = PumpModel((0.3,), (1.0, 0.3), LogNonlinearity(0.6, 0.05, 1.0, 0.0))  # 3.3 s time constant
    rig = SimulatedRig(slow, default_rig().config)
    config = IdentificationConfig(table_hold_s=2.5)
    table, _ = programme_table(config, rig.config.sample_rate_hz)
    block = rig.run(table)
    expected = r"level at duty 0.05\d: the flow did not settle within its hold of 2.5 s"
    with pytest.raises(NotSettledError, match=expected):
        fit_from_data(block.t_s, block.duty_applied, block.flow_lpm, config)


def test_idle_samples_around_a_recording_are_ignored():
    config = IdentificationConfig()
    rig = default_rig(seed=6)
    table, planned = programme_table(config, rig.config.sample_rate_hz)
    block = rig.run(np.concatenate([np.zeros(2000), table, np.zeros(1000)]))
    fitted = fit_from_data(block.t_s, block.duty_applied, block.flow_lpm, config)
    assert len(fitted.data.segments) == len(planned)
    assert fitted.data.segments[0].duty == pytest.approx(0.05, abs=0.5 / 255)


def test_a_known_slow_sensor_is_taken_out_of_the_model(tmp_path):
    """40 Hz filter and 8 ms delay: with the sensor known the plant comes out as on a 160 Hz,
    no-delay rig (within the accuracy goals), and the model file carries the sensor beside it."""
    from pulsatile_pump.core.identification.check import compare
    from pulsatile_pump.core.sensor import SensorDynamics
    from pulsatile_pump.core.yaml_io import read_ros_parameters

    slow = SimulatedRig(default_rig().plant, replace(default_rig(seed=2).config, sensor_cutoff_hz=40.0,
                                                     sensor_delay_s=0.008))
    fitted = identify_rig(slow, sensor=slow.config.sensor)
    check = compare(fitted, slow.plant)
    assert check.right_order, check.verdict
    for name, goal in (("slow_pole_rad_s", 3.0), ("resonance_hz", 1.0), ("damping", 15.0), ("dc_gain", 2.0)):
        assert abs(check.errors_percent[name]) < goal, name
    assert fitted.report["sensor"] == {"cutoff_hz": 40.0, "order": 2, "delay_s": 0.008}
    path = fitted.save_model(tmp_path / "model.yaml", "test")
    model = PumpModel.load(path)  # sensor.* beside model.* do not disturb the model
    np.testing.assert_allclose(model.denominator, fitted.model.denominator)
    assert SensorDynamics.from_parameters(read_ros_parameters(path)) == slow.config.sensor


def test_the_report_gives_standard_errors_and_the_verdict(result):
    from pulsatile_pump.core.identification.check import IdentificationCheck, compare, right_order_share

    selection = result.report["order_selection"]
    assert selection["verdict"].startswith("3 poles, 0 zeros")
    assert selection["residual_correlation_time"] >= 1.0
    assert {row["structure"] for row in selection["candidates"]} >= {"1 poles, 0 zeros", "3 poles, 0 zeros"}
    check = compare(result, default_rig().plant)
    assert check.right_order
    assert all(check.std_errors[name] > 0 for name in PLANT)
    refused = IdentificationCheck("failed", False, check.truth, error="refused")
    assert right_order_share([check, refused]) == 0.5
    no_sensor = result.sensor_parameters()  # none known: nothing to take out of the model
    assert no_sensor["sensor.order"] == 0 and no_sensor["sensor.delay_s"] == 0.0


def test_a_recording_with_the_prbs_is_segmented_and_fitted():
    from pulsatile_pump.core.identification.data import PRBS
    from pulsatile_pump.core.identification.programme import prbs_duty

    config = IdentificationConfig(prbs_s=4.0)
    rig = default_rig(seed=9)
    table, planned = programme_table(config, rig.config.sample_rate_hz)
    assert table.size == round(sum(p.samples for p in planned))
    pattern = prbs_duty(config, 1000.0)
    assert set(np.round(pattern, 6)) == {0.14, 0.46}  # base 0.30 +- the largest amplitude 0.16
    block = rig.run(table)
    fitted = fit_from_data(block.t_s, block.duty_applied, block.flow_lpm, config, sensor=rig.config.sensor)
    kinds = [s.kind for s in fitted.data.segments]
    assert len(kinds) == len(plan(config)) and kinds[-1] == PRBS and kinds.count(PRBS) == 1
    assert fitted.steps.t_s[-1] >= block.t_s[-1] - 0.01  # the PRBS is in the fitted record
    assert fitted.dynamics.structure.label == "3 poles, 0 zeros"

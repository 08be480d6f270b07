"""The `identify` command: --sim (no ROS process) and --from-bag, files written, clear errors."""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from pulsatile_pump.cli.identify import held_values_at, main, trim_to_programme
from pulsatile_pump.core.identification import IdentificationError
from pulsatile_pump.core.model import PumpModel
from pulsatile_pump.core.paths import repo_root

SAMPLE_BAG = (repo_root() or Path.cwd()) / "bags" / "samples" / "identification"


def test_sim_writes_model_data_report_and_figures(tmp_path, capsys):
    out = tmp_path / "model.yaml"
    code = main(["--sim", "--seed", "3", "--output", str(out), "--folder", str(tmp_path / "run")])
    assert code == 0
    shown = capsys.readouterr()
    assert "step 1/23" in shown.err and "step 23/23" in shown.err and "s left" in shown.err  # PRBS last
    assert "resonance_hz" in shown.out
    model = PumpModel.load(out)
    assert abs(np.sqrt(model.denominator[2]) / (2 * np.pi) - 6.326) < 0.06
    assert "Identified by `identify` from simulated rig" in out.read_text()
    run = tmp_path / "run"
    for name in ("identification_data.npz", "identification_data.csv", "report.json",
                 "steady_state.png", "step_response.png", "bode.png"):
        assert (run / name).stat().st_size > 0, name
    report = json.loads((run / "report.json").read_text())
    assert report["structure"] == "3 poles, 0 zeros"


@pytest.mark.skipif(not SAMPLE_BAG.exists(), reason="sample identification bag not in this checkout")
def test_from_bag_fits_the_sample_recording(tmp_path):
    out = tmp_path / "model.yaml"
    code = main(["--from-bag", str(SAMPLE_BAG), "--output", str(out), "--folder", str(tmp_path),
                 "--no-figures"])
    assert code == 0
    model = PumpModel.load(out)
    slow = min(-p.real for p in model.poles if abs(p.imag) < 1e-9)
    assert slow == pytest.approx(2.932, rel=0.03)


def test_bad_bag_and_bad_config_are_clear_errors(tmp_path, capsys):
    assert main(["--from-bag", str(tmp_path / "missing"), "--output", str(tmp_path / "m.yaml")]) == 2
    assert "identify: error:" in capsys.readouterr().err
    bad = tmp_path / "identification.yaml"
    bad.write_text("/**:\n  ros__parameters:\n    identification:\n      steps:\n        hold_s: -1\n")
    assert main(["--sim", "--config", str(bad), "--output", str(tmp_path / "m.yaml")]) == 2
    assert "identification.steps.hold_s" in capsys.readouterr().err
    assert not (tmp_path / "m.yaml").exists()


@pytest.mark.skipif(not SAMPLE_BAG.exists(), reason="sample identification bag not in this checkout")
def test_bag_without_duty_is_refused(tmp_path, capsys):
    copy = tmp_path / "bag"
    shutil.copytree(SAMPLE_BAG, copy)
    (copy / "metadata.yaml").unlink()
    for mcap in copy.glob("*.mcap"):
        mcap.write_bytes(b"not an mcap file")
    assert main(["--from-bag", str(copy), "--output", str(tmp_path / "m.yaml")]) == 2
    assert "identify: error:" in capsys.readouterr().err


def test_duty_is_held_between_its_samples_and_idle_is_trimmed():
    duty_t = np.array([0.0, 1.0, 2.0])
    duty = np.array([0.0, 0.3, 0.0])
    t = np.arange(0.0, 3.0, 0.5)
    held = held_values_at(t, duty_t, duty)
    np.testing.assert_array_equal(held, [0.0, 0.0, 0.3, 0.3, 0.0, 0.0])
    tt, dd, qq = trim_to_programme(t, held, t * 2)
    np.testing.assert_array_equal(tt, [1.0, 1.5])
    np.testing.assert_array_equal(dd, [0.3, 0.3])
    np.testing.assert_array_equal(qq, [2.0, 3.0])
    with pytest.raises(IdentificationError, match="no sample with the pump driven"):
        trim_to_programme(t, np.zeros(t.size), t)


def write_bag_without_duty(path: Path, seed: int = 8) -> None:
    """flow blocks and the played table only (a rig that does not report its duty), via rosbags."""
    from dataclasses import replace

    from pulsatile_pump.core.identification import IdentificationConfig, programme_table
    from pulsatile_pump.core.paths import config_file
    from pulsatile_pump.core.rig import SimulatedRig
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    base = SimulatedRig.load(config_file("sim_rig.yaml"))
    rig = SimulatedRig(base.plant, replace(base.config, seed=seed))
    table, _ = programme_table(IdentificationConfig(), 1000.0)
    played = rig.run(np.concatenate([np.zeros(1500), table, np.zeros(1500)]))
    store = get_typestore(Stores.ROS2_JAZZY)
    array, layout, dim = (store.types[n] for n in ("std_msgs/msg/Float64MultiArray",
                                                     "std_msgs/msg/MultiArrayLayout",
                                                     "std_msgs/msg/MultiArrayDimension"))
    msgtype = "std_msgs/msg/Float64MultiArray"
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        flow = writer.add_connection("/flow", msgtype, typestore=store)
        once = writer.add_connection("/play_once_table", msgtype, typestore=store)
        table_layout = layout(dim=[dim(label="sample", size=table.size, stride=table.size)], data_offset=0)
        message = array(layout=table_layout, data=table)
        writer.write(once, 1, store.serialize_cdr(message, msgtype))
        for start in range(0, played.t_s.size, 50):
            t = played.t_s[start:start + 50]
            q = played.flow_lpm[start:start + 50] / 60000.0
            n = t.size
            block = array(layout=layout(dim=[dim(label="field", size=2, stride=2 * n),
                                             dim(label="sample", size=n, stride=n)], data_offset=0),
                          data=np.concatenate([t, q]))
            writer.write(flow, 2 + round(t[-1] * 1e9), store.serialize_cdr(block, msgtype))


def test_bag_without_duty_applied_is_lined_up_with_its_play_once_table(tmp_path, capsys):
    bag = tmp_path / "no_duty"
    write_bag_without_duty(bag)
    out = tmp_path / "model.yaml"
    code = main(["--from-bag", str(bag), "--output", str(out), "--folder", str(tmp_path / "run"),
                 "--no-figures"])
    assert code == 0, capsys.readouterr().err
    assert "lined up with the flow" in capsys.readouterr().err
    model = PumpModel.load(out)
    pair = next(p for p in model.poles if p.imag > 0)
    assert abs(pair) / (2 * np.pi) == pytest.approx(6.326, rel=0.01)


def test_playback_watch_follows_duty_applied_or_else_the_flow_clock():
    from pulsatile_pump.cli.identify import PlaybackWatch

    t = np.arange(0.0, 1.0, 0.001)
    reported = PlaybackWatch(table_samples=500, rate_hz=1000.0)
    duty = np.where(t >= 0.2, 0.3, 0.0)
    reported.update([(t, t)], [(t[:600], duty[:600])])
    assert reported.played() == 400 and not reported.finished()
    reported.update([(t, t)], [(t[:600], duty[:600]), (t[600:], duty[600:])])
    assert reported.played() == 800 and reported.finished()
    silent = PlaybackWatch(table_samples=500, rate_hz=1000.0)  # a rig without duty_applied
    silent.update([(t, t)], [])
    assert silent.played() == 1000 and not silent.finished()  # waits 2 s past the table's length
    later = t + 2.0
    silent.update([(t, t), (later, later)], [])
    assert silent.finished()


def test_sim_takes_the_rigs_sensor_and_writes_it_beside_the_model(tmp_path, capsys):
    from dataclasses import replace

    from pulsatile_pump.core.paths import config_file
    from pulsatile_pump.core.rig import SimulatedRig
    from pulsatile_pump.core.sensor import SensorDynamics
    from pulsatile_pump.core.yaml_io import read_ros_parameters

    base = SimulatedRig.load(config_file("sim_rig.yaml"))
    slow = replace(base.config, sensor_cutoff_hz=40.0, sensor_delay_s=0.008)
    rig_file = SimulatedRig(base.plant, slow).save(tmp_path / "rig.yaml")
    out = tmp_path / "model.yaml"
    code = main(["--sim", "--rig", str(rig_file), "--output", str(out), "--folder", str(tmp_path / "run"),
                 "--no-figures", "--quiet"])
    assert code == 0, capsys.readouterr().err
    assert "filter 40 Hz order 2, delay 8 ms" in capsys.readouterr().out
    assert SensorDynamics.from_parameters(read_ros_parameters(out)) == SensorDynamics(40.0, 2, 0.008)
    pair = next(p for p in PumpModel.load(out).poles if p.imag > 0)
    assert abs(pair) / (2 * np.pi) == pytest.approx(6.326, rel=0.01)  # the plant, not plant + sensor
    assert main(["--sim", "--sensor-order", "9", "--output", str(tmp_path / "m.yaml")]) == 2
    assert "sensor.order" in capsys.readouterr().err
    assert not (tmp_path / "m.yaml").exists()


def test_the_model_file_holds_the_learning_prior_the_supervisor_builds_its_ilc_with(tmp_path):
    """identify writes ilc.*_uncertainty (3 standard errors of its fit) beside the model; the
    supervisor's configuration builds the ILC with them, and a hand-written model file without
    them keeps the settings' defaults."""
    from pulsatile_pump.core.control.learning_law import LawSettings, identified_uncertainty
    from pulsatile_pump.core.identification import identify_rig
    from pulsatile_pump.core.paths import config_file
    from pulsatile_pump.core.rig import SimulatedRig
    from pulsatile_pump.core.yaml_io import read_ros_parameters
    from pulsatile_pump.nodes.run_config import LEARNING_PRIOR, make_controller

    result = identify_rig(SimulatedRig.load(config_file("sim_rig.yaml")))
    written = read_ros_parameters(result.save_model(tmp_path / "model.yaml"))
    expected = identified_uncertainty(result.report["parameters"], result.report["std_errors"])
    assert {name: written[f"ilc.{name}"] for name in LEARNING_PRIOR} == expected
    assert expected["resonance_uncertainty"] < LawSettings.resonance_uncertainty / 10  # known far better

    base = {"controller": "ilc", "table_rate_hz": 1000.0, "run_to_run.gamma_counts_per_lpm": 5.0,
            "feedforward.cutoff_hz": 10.0, "feedforward.damping": 0.7, "inversion.bandwidth_hz": 20.0,
            "waveform_file": str(config_file("waveforms", "fistula_paper.yaml"))}
    identified = make_controller({**base, **written})
    hand_written = make_controller({**base, **read_ros_parameters(config_file("model.yaml"))})
    for name in LEARNING_PRIOR:
        assert getattr(identified.settings, name) == expected[name]
        assert getattr(hand_written.settings, name) == getattr(LawSettings, name)

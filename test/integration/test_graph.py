"""The whole simulated graph as separate processes: same numbers as the core, a readable bag.

run_graph's Graph starts bag_recorder, trajectory_generator, run_to_run_supervisor and
sim_pump (lockstep) on this module's domain; the per-period errors must equal the core's
run_closed_loop for the same seed and settings, and the bag must hold every flow sample.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
import yaml

pytestmark = [pytest.mark.ros, pytest.mark.timeout(300)]
ROS_DOMAIN_ID = 80
PERIODS = 6
SEED = 7


@pytest.fixture(scope="module")
def graph_run(ros_env, rclpy_context, tmp_path_factory):
    from pulsatile_pump.cli.run_graph import GraphOptions, run

    bag = tmp_path_factory.mktemp("graph") / "run"
    options = GraphOptions(periods=PERIODS, seed=SEED, bag_path=str(bag))
    started_ns = time.time_ns()
    rows, graph = run(options, timeout_s=180.0, quiet=True)
    graph.started_ns, graph.ended_ns = started_ns, time.time_ns()
    return rows, graph, bag


def core_errors(seed: int, periods: int, **rig_changes):
    from pulsatile_pump.core.closed_loop import run_closed_loop
    from pulsatile_pump.core.control.paper_mode import PaperModeController
    from pulsatile_pump.core.model import PumpModel
    from pulsatile_pump.core.paths import config_file
    from pulsatile_pump.core.rig import SimulatedRig
    from pulsatile_pump.core.waveform import FourierWaveform

    params = yaml.safe_load(config_file("sim_rig.yaml").read_text())["/**"]["ros__parameters"]
    from pulsatile_pump.core.yaml_io import flatten

    flat = flatten(params)
    flat["rig.seed"] = seed
    flat.update(rig_changes)
    rig = SimulatedRig.from_parameters(flat)
    controller = PaperModeController(
        PumpModel.load(config_file("model.yaml")),
        FourierWaveform.from_yaml(config_file("waveforms", "fistula_paper.yaml")),
    )
    return run_closed_loop(rig, controller, periods)


def test_graph_errors_equal_core_closed_loop(graph_run):
    rows, graph, _ = graph_run
    assert len(rows) >= PERIODS, f"only {len(rows)} periods; sim_pump log:\n{graph.log('sim_pump')}"
    expected = core_errors(SEED, PERIODS)
    for row, result in zip(rows[:PERIODS], expected, strict=True):
        assert int(row["period_index"]) == result.index
        assert row["complete"] == 1.0
        assert row["samples"] == 1000
        assert row["mean_pct"] == pytest.approx(result.error.mean_pct, rel=1e-9, abs=1e-12)
        assert row["max_pct"] == pytest.approx(result.error.max_pct, rel=1e-9, abs=1e-12)
        assert row["t_max_s"] == pytest.approx(result.error.t_max_s, abs=1e-12)
        assert row["mean_flow_error_lpm"] == pytest.approx(
            result.error.mean_flow_error_lpm, rel=1e-9, abs=1e-12
        )


def test_every_node_stops_cleanly_without_traceback(graph_run):
    _, graph, _ = graph_run
    assert set(graph.exit_codes) == set(graph.node_names())
    for node, code in graph.exit_codes.items():
        log = graph.log(node)
        assert code == 0, f"{node} exit code {code}:\n{log[-3000:]}"
        assert "Traceback (most recent call last)" not in log, f"{node} printed a traceback:\n{log[-3000:]}"


def _flow_times_rosbags(bag: Path) -> np.ndarray:
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    times = []
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        connections = [c for c in reader.connections if c.topic == "/flow"]
        assert connections, [c.topic for c in reader.connections]
        for connection, _, raw in reader.messages(connections):
            msg = reader.deserialize(raw, connection.msgtype)  # types from the bag's own definitions
            times.append(msg.rig_time_s + np.arange(len(msg.flow_m3_per_s)) * msg.sample_period_s)
    return np.concatenate(times)


def _flow_times_mcap(bag: Path) -> np.ndarray:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    times = []
    with (bag / meta["relative_file_paths"][0]).open("rb") as handle:
        reader = make_reader(handle, decoder_factories=[DecoderFactory()])
        for _, _, _, msg in reader.iter_decoded_messages(topics=["/flow"]):
            times.append(msg.rig_time_s + np.arange(len(msg.flow_m3_per_s)) * msg.sample_period_s)
    return np.concatenate(times)


def test_bag_holds_every_flow_sample_in_order(graph_run):
    _, _, bag = graph_run
    expected = np.arange(PERIODS * 1000) / 1000.0
    for reader in (_flow_times_rosbags, _flow_times_mcap):
        times = reader(bag)
        assert times.size >= expected.size, reader.__name__
        assert np.all(np.diff(times) > 0), f"{reader.__name__}: samples out of order"
        np.testing.assert_allclose(times[: expected.size], expected, atol=1e-9, err_msg=reader.__name__)
        np.testing.assert_allclose(np.diff(times), 1e-3, atol=1e-9, err_msg=f"{reader.__name__}: a gap")


def test_bag_metadata_carries_run_parameters_and_version(graph_run):
    _, _, bag = graph_run
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["storage_identifier"] == "mcap"
    assert info["version"] == 9
    custom = info["custom_data"]
    assert custom["pulsatile_pump.version"]
    assert "model:" in custom["file:model.yaml"]
    assert "plant:" in custom["file:sim_rig.yaml"]
    assert "harmonics_lpm" in custom["file:fistula_paper.yaml"]
    topics = {t["topic_metadata"]["name"]: t for t in info["topics_with_message_count"]}
    for name in (
        "/flow",
        "/period_start",
        "/duty_table",
        "/duty_offset",
        "/period_metrics",
        "/model",
        "/reference",
    ):
        assert topics[name]["message_count"] > 0, name
        assert topics[name]["topic_metadata"]["type_description_hash"].startswith("RIHS01_")
    assert topics["/flow"]["message_count"] == sum(
        1
        for _ in __import__("pulsatile_pump.bag.mcap_bag", fromlist=["read_messages"]).read_messages(
            bag, "/flow"
        )
    )


def core_ilc_results(periods: int, delay_periods: int = 0):
    """The core's runner with the ILC on the default rig (seed SEED), the graph's model file."""
    from pulsatile_pump.core import closed_loop
    from pulsatile_pump.core.control.ilc import IlcSettings
    from pulsatile_pump.core.model import PumpModel
    from pulsatile_pump.core.paths import config_file
    from pulsatile_pump.core.rig import SimulatedRig
    from pulsatile_pump.core.sensor import SensorDynamics
    from pulsatile_pump.core.waveform import FourierWaveform

    modes = pytest.importorskip("pulsatile_pump.core.control.modes")
    if "ilc" not in modes.MODES:
        pytest.skip("no ILC in this core")
    rig = SimulatedRig.load(config_file("sim_rig.yaml"))
    rig.reset(SEED)
    controller = modes.make_controller(
        "ilc",
        PumpModel.load(config_file("model.yaml")),
        FourierWaveform.from_yaml(config_file("waveforms", "fistula_paper.yaml")),
        ilc=IlcSettings(update_delay_periods=delay_periods),
        sensor=SensorDynamics(),  # the supervisor's sensor.* defaults (160 Hz, order 2, no delay)
    )
    return closed_loop.run_closed_loop(rig, controller, periods, delay_periods=delay_periods)


def test_graph_with_ilc_equals_core_closed_loop(ros_env, rclpy_context, tmp_path):
    """ILC (table mode: a new duty_table every period) through the graph gives the core's numbers."""
    from pulsatile_pump.cli.run_graph import GraphOptions, run

    periods = 4
    expected = core_ilc_results(periods)
    rows, graph = run(
        GraphOptions(
            periods=periods, seed=SEED, controller="ilc", record=False, bag_path=str(tmp_path / "ilc")
        ),
        timeout_s=180.0,
        quiet=True,
    )
    assert len(rows) >= periods, graph.log("run_to_run_supervisor")
    for row, result in zip(rows[:periods], expected, strict=True):
        assert row["mean_pct"] == pytest.approx(result.error.mean_pct, rel=1e-9)
        assert row["max_pct"] == pytest.approx(result.error.max_pct, rel=1e-9)
    assert all(code == 0 for code in graph.exit_codes.values()), graph.exit_codes


def test_run_graph_stops_when_a_node_cannot_start(ros_env, rclpy_context, tmp_path):
    from pulsatile_pump.cli.run_graph import GraphOptions, run
    from pulsatile_pump.core.errors import PumpConfigError

    bad_model = tmp_path / "model.yaml"
    bad_model.write_text("/**:\n  ros__parameters:\n    model:\n      denominator: [1.0, -1.0]\n")
    with pytest.raises(PumpConfigError, match="model.yaml"):  # a bad file: refused before any node starts
        run(GraphOptions(periods=3, model_file=str(bad_model), record=False, log_dir=str(tmp_path / "l0")))
    assert not (tmp_path / "l0").exists()

    unstable = {"model.denominator": [1.0, -1.0]}  # given past the file checks: the node itself refuses it
    started = __import__("time").monotonic()
    rows, graph = run(
        GraphOptions(periods=3, record=False, bag_path=str(tmp_path / "bad"),
                     node_parameters={"trajectory_generator": unstable, "run_to_run_supervisor": unstable}),
        timeout_s=120.0,
        quiet=True,
    )
    assert not rows
    assert __import__("time").monotonic() - started < 60.0
    refused = [n for n in ("trajectory_generator", "run_to_run_supervisor") if graph.exit_codes[n] == 2]
    assert refused, graph.exit_codes  # at least the first to read the model refused it, with the reason
    for node in refused:
        assert "stable" in graph.log(node), graph.log(node)
    for node in graph.exit_codes:
        assert "Traceback" not in graph.log(node), graph.log(node)


def _processes_mentioning(text: str) -> list[int]:
    pids = []
    for proc in Path("/proc").iterdir():
        if proc.name.isdigit():
            try:
                if text in (proc / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace"):
                    pids.append(int(proc.name))
            except OSError:
                continue
    return pids


def test_run_graph_command_stops_cleanly_on_ctrl_c(ros_env, probe, tmp_path):
    """`run_graph --periods 0` runs until Ctrl-C; then every node is down and the bag is readable."""
    import signal
    import subprocess
    import sys
    import threading

    bag = tmp_path / "ctrl_c"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "pulsatile_pump.cli.run_graph",
            "--periods",
            "0",
            "--mode",
            "realtime",
            "--bag",
            str(bag),
        ],
        env=ros_env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    lines: list[str] = []
    scored = threading.Event()  # run_graph printed the row of period 2: 3 s of flow went by

    def read_output() -> None:
        for line in proc.stdout:
            lines.append(line)
            fields = line.split()
            if fields and fields[0].isdigit() and int(fields[0]) >= 2:
                scored.set()

    reader = threading.Thread(target=read_output, daemon=True)
    reader.start()
    try:
        assert scored.wait(240.0), "".join(lines)  # a guard only: the rows come a second apart
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=120)
        reader.join(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    output = "".join(lines)
    assert "all nodes down (clean)" in output, output
    assert "Traceback" not in output, output
    assert not _processes_mentioning(str(bag)), "a node outlived run_graph"
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    flow = next(t for t in info["topics_with_message_count"] if t["topic_metadata"]["name"] == "/flow")
    assert flow["message_count"] > 20
    times = _flow_times_rosbags(bag)
    np.testing.assert_allclose(np.diff(times), 1e-3, atol=1e-9)


def test_realtime_graph_with_ilc_plans_for_the_late_update(ros_env, rclpy_context, tmp_path):
    """A realtime rig does not wait for the update: period k's update lands at boundary k + 2.

    run_graph tells the supervisor (ilc.update_delay_periods = 1); the ILC plans for it and the
    graph's per-period errors equal the core's runner with the same delay. Without the delay in
    the plan the ILC chased a table it was not playing (8.7 % mean error after 30 periods).
    """
    from pulsatile_pump.cli.run_graph import GraphOptions, run

    periods = 7
    expected = core_ilc_results(periods, delay_periods=1)
    rows, graph = run(
        GraphOptions(periods=periods, seed=SEED, controller="ilc", mode="realtime", record=False,
                     bag_path=str(tmp_path / "ilc_rt")),
        timeout_s=180.0,
        quiet=True,
    )
    assert len(rows) >= periods, graph.log("run_to_run_supervisor")
    measured = np.array([row["mean_pct"] for row in rows[:periods]])
    core = np.array([result.error.mean_pct for result in expected])
    print("realtime graph mean %:", measured.round(3), "core, delay 1:", core.round(3))
    # not equal to the digit: a realtime sim_pump idles 0.1 s before period 0 (other noise, state)
    assert np.all(measured[3:] < 0.35), measured
    assert np.all(np.abs(measured[3:] - core[3:]) < 0.15), (measured, core)
    assert all(code == 0 for code in graph.exit_codes.values()), graph.exit_codes


def _decoded(bag: Path, topics: list[str]) -> dict[str, list[tuple[int, object]]]:
    """(log time ns, message) per topic, decoded by mcap_ros2 from the bag's own schemas."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    found: dict[str, list[tuple[int, object]]] = {t: [] for t in topics}
    with (bag / meta["relative_file_paths"][0]).open("rb") as handle:
        reader = make_reader(handle, decoder_factories=[DecoderFactory()])
        for _, channel, message, msg in reader.iter_decoded_messages(topics=topics):
            found[channel.topic].append((message.log_time, msg))
    return found


def _ns(stamp) -> int:
    return stamp.sec * 10**9 + stamp.nanosec


def test_stamps_are_ros_time_from_the_wall_time_the_run_began(graph_run):
    """Every header is the rig clock mapped to ROS time: one offset (epoch) for flow, duty,
    period starts and metrics, the epoch within the run's wall time (a bag shows the real date),
    stamps increasing, and the bag's log time (/clock) on the same mapping."""
    _, graph, bag = graph_run
    topics = ["/flow", "/duty_applied", "/period_start", "/period_metrics", "/pressure/downstream"]
    found = _decoded(bag, topics)
    flow = [m for _, m in found["/flow"]]
    epoch_ns = _ns(flow[0].header.stamp) - round(flow[0].rig_time_s * 1e9)
    assert graph.started_ns <= epoch_ns <= graph.ended_ns
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert int(info["custom_data"]["pulsatile_pump.rig_clock_epoch_ns"]) == epoch_ns  # mapping in the bag
    assert flow[0].rig_time_s == 0.0 and flow[0].first_sample_index == 0
    for name, rig_field in [("/flow", "rig_time_s"), ("/duty_applied", "rig_time_s"),
                            ("/period_start", "start_time_s"), ("/period_metrics", "start_time_s")]:
        messages = [m for _, m in found[name] if not (name == "/period_metrics" and m.period_index < 0)]
        assert messages, name
        offsets = [_ns(m.header.stamp) - round(getattr(m, rig_field) * 1e9) for m in messages]
        assert max(abs(o - epoch_ns) for o in offsets) <= 1, name  # the same mapping, to rounding
        assert np.all(np.diff([_ns(m.header.stamp) for m in messages]) > 0), f"{name}: stamps go back"
    logged = np.array([log_ns for log_ns, _ in found["/flow"]])
    stamps = np.array([_ns(m.header.stamp) for m in flow])
    ends = stamps + np.array([round(len(m.flow_m3_per_s) * m.sample_period_s * 1e9) for m in flow])
    # bag time is /clock on the same mapping: never before a block's stamp, never past the rig's
    # own time (the end of the last block recorded, plus a period the pump may have played on);
    # not the wall clock: lockstep runs the rig faster or slower than real time with the load
    assert np.all(logged >= stamps) and logged[-1] <= ends[-1] + 1_000_000_000
    assert np.all(np.abs(ends[:-1] - stamps[1:]) <= 1)  # block after block, no gap
    metrics = [m for _, m in found["/period_metrics"] if m.period_index >= 0]
    assert [m.period_index for m in metrics][:PERIODS] == list(range(PERIODS))
    assert all(m.complete and m.samples == 1000 for m in metrics[:PERIODS])


def test_windkessel_pressure_is_published_and_recorded(graph_run):
    """pressure/downstream: FluidPressure at 100 Hz (means over 10 ms on the sample grid),
    stamped at each window's centre on the flow's mapping, a physical waveform (Pa, positive,
    rising from rest toward the mock loop's ~100 mmHg)."""
    _, _, bag = graph_run
    found = _decoded(bag, ["/flow", "/pressure/downstream"])
    flow = found["/flow"][0][1]
    epoch_ns = _ns(flow.header.stamp) - round(flow.rig_time_s * 1e9)
    pressure = [m for _, m in found["/pressure/downstream"]]
    assert len(pressure) >= PERIODS * 100 - 1
    rig_s = np.array([(_ns(m.header.stamp) - epoch_ns) / 1e9 for m in pressure])
    np.testing.assert_allclose(rig_s[:50], 0.0045 + np.arange(50) * 0.01, atol=2e-9)  # window centres
    pa = np.array([m.fluid_pressure for m in pressure])
    assert np.all(pa[1:] > 0) and np.all(np.isfinite(pa))
    assert pa[-100:].mean() > pa[:100].mean()  # charging the compliance from rest (R C = 1.5 s)
    assert pressure[0].header.frame_id == "sim_pump/downstream"

"""bag_play: a recorded run replayed into a fresh supervisor gives back the recorded period_metrics.

The graph records a lockstep run (split into files of 2 s, so the replay reads a split bag);
everything is stopped; a new run_to_run_supervisor with the same parameters gets the bag's
`flow`, `period_start` and `model` from bag_play (at 4x the recorded timing) and must publish,
period by period, the same decoded metrics as the recorded ones (all but its compute time).
Also: topics, remap and QoS come from the bag (the latched model reaches a late subscriber).
"""

from __future__ import annotations

import subprocess
import sys

import pytest
from pulsatile_pump.analysis.bag_reader import read_run
from pulsatile_pump.bag.mcap_bag import bag_files
from pulsatile_pump.cli.run_graph import Graph, GraphMonitor, GraphOptions

ROS_DOMAIN_ID = 78
PERIODS = 6
WALL_CLOCK_FIELDS = {"compute_ms"}
"""period_metrics fields measured on the wall clock (not a function of the data)."""

pytestmark = [pytest.mark.ros, pytest.mark.timeout(300)]


def _play(env, bag, *options) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "pulsatile_pump.cli.bag_play", str(bag), *options],
                          env=env, capture_output=True, text=True, timeout=180)


def test_replay_into_a_fresh_supervisor_gives_the_recorded_period_metrics(tmp_path, ros_domain,
                                                                         rclpy_context):
    options = GraphOptions(periods=PERIODS, controller="ilc", bag_path=str(tmp_path / "recorded"),
                           log_dir=str(tmp_path / "logs"),
                           node_parameters={"bag_recorder": {"max_bagfile_duration_s": 2.0}})
    graph = Graph(options)
    monitor = GraphMonitor(node_name="play_monitor")
    try:
        graph.start(before_rig=lambda: monitor.wait_for_publishers(["duty_table", "reference"], 60.0))
        assert monitor.wait_for_periods(PERIODS, 120.0)
        monitor.wait_for_recorder(60.0)
    finally:
        graph.stop()
    assert len(bag_files(graph.bag_path)) >= 3
    recorded = {int(s.value["period_index"]): s.value for s in read_run(graph.bag_path).period_metrics
                if s.value.get("period_index", -1) >= 0}
    assert sorted(recorded) == list(range(PERIODS))

    monitor.metrics.clear()
    log = (tmp_path / "replay_supervisor.log").open("wb")
    supervisor = subprocess.Popen(graph.command("run_to_run_supervisor"), env=graph.env, stdout=log,
                                  stderr=subprocess.STDOUT, start_new_session=True)
    try:
        assert monitor.wait_for_publishers(["period_metrics"], 60.0)
        played = _play(graph.env, graph.bag_path, "--topics", "/flow", "/period_start", "/model",
                       "--rate", "4", "--wait-for-subscribers", "30")
        assert played.returncode == 0, played.stderr
        assert monitor.wait_for_periods(PERIODS, 60.0), f"{len(monitor.metrics)} periods replayed"
    finally:
        supervisor.terminate()
        supervisor.wait(20)
        monitor.close()
    replayed = {int(m["period_index"]): m for m in monitor.metrics}
    assert sorted(replayed) == sorted(recorded)
    for index, values in recorded.items():
        expected = {k: v for k, v in values.items() if k not in WALL_CLOCK_FIELDS}
        got = {k: v for k, v in replayed[index].items() if k not in WALL_CLOCK_FIELDS}
        assert got == expected, f"period {index}"


def test_remap_topics_and_recorded_qos(tmp_path, ros_domain, rclpy_context, probe):
    """A latched topic is offered latched (its recorded QoS) under its new name; a bad option is
    refused by name."""
    import os

    from pulsatile_pump.bag.mcap_bag import BagWriter, qos_profile_dict
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from rclpy.serialization import serialize_message
    from std_msgs.msg import String

    bag = tmp_path / "latched"
    writer = BagWriter(bag)
    topic = writer.add_topic("/model", "std_msgs/msg/String", qos_profile_dict(True, True, 1))
    writer.write(topic, 10, serialize_message(String(data="model text")))
    writer.close()
    env = dict(os.environ)
    player = subprocess.Popen([sys.executable, "-m", "pulsatile_pump.cli.bag_play", str(bag),
                               "--remap", "/model:=/replayed/model", "--delay", "3"], env=env)
    try:
        got: list[str] = []
        qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
        probe.node.create_subscription(String, "/replayed/model", lambda m: got.append(m.data), qos)

        def offered():
            return probe.node.get_publishers_info_by_topic("/replayed/model")

        assert probe.spin_until(lambda: offered(), 30.0), "bag_play did not offer the remapped topic"
        (publisher,) = offered()
        assert publisher.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL  # as recorded
        assert publisher.qos_profile.reliability == ReliabilityPolicy.RELIABLE  # (depth is not discovered)
        assert probe.spin_until(lambda: got, 30.0), "the message did not arrive under the new name"
        assert got == ["model text"]
    finally:
        player.wait(30)
    bad = _play(env, bag, "--rate", "0")
    assert bad.returncode == 2 and "--rate 0.0: allowed (0, 1e6]" in bad.stderr
    missing = _play(env, bag, "--topics", "/flow")
    assert missing.returncode == 2 and "['/flow'] not in" in missing.stderr

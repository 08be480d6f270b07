"""Fault suite, recorder: 10x the flow rate on a spare topic for 60 s, and the disk filling up.

Load: the full simulated graph paced like a real rig plus a publisher of 10 000 samples/s on
a spare topic; the bag must hold every message of both. Disk full: the recorder runs under a
file-size limit (RLIMIT_FSIZE, so the write fails as on a full disk); it must stop with a
clear error and exit code 2, the pump must go on, and the bag written so far must read back.
"""

from __future__ import annotations

import os
import resource
import subprocess
import sys
import time

import numpy as np
import pytest
from pulsatile_pump.analysis.bag_reader import read_run
from pulsatile_pump.cli.run_graph import Graph, GraphMonitor, GraphOptions

ROS_DOMAIN_ID = 86
pytestmark = [pytest.mark.ros, pytest.mark.slow]

SPARE_PUBLISHER = r"""
import sys, time
import numpy as np
import rclpy
from rclpy.node import Node
from pulsatile_pump import ros_interface as ri
from std_msgs.msg import Float64MultiArray
seconds, rate, block = float(sys.argv[1]), 10000, 500
rclpy.init()
node = Node("spare_load")
pub = node.create_publisher(Float64MultiArray, "flow_spare", ri.STREAM_QOS)
deadline = time.monotonic() + 30
while pub.get_subscription_count() < 1 and time.monotonic() < deadline:
    rclpy.spin_once(node, timeout_sec=0.05)
time.sleep(0.5)
start, sent = time.monotonic(), 0
while sent < seconds * rate:
    t = (sent + np.arange(block)) / rate
    pub.publish(ri.pack_legacy_samples(t, np.sin(t)))
    sent += block
    ahead = start + sent / rate - time.monotonic()
    if ahead > 0:
        time.sleep(ahead)
time.sleep(1.0)
print("sent", sent, flush=True)
node.destroy_node()
rclpy.shutdown()
"""


def _spare_samples(bag) -> np.ndarray:
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    times = []
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        connections = [c for c in reader.connections if c.topic.endswith("flow_spare")]
        for connection, _, raw in reader.messages(connections=connections):
            msg = reader.deserialize(raw, connection.msgtype)
            n = msg.layout.dim[1].size
            times.append(np.asarray(msg.data[:n]))
    return np.concatenate(times) if times else np.zeros(0)


def test_recorder_under_ten_times_the_flow_rate_loses_nothing(tmp_path, ros_domain, rclpy_context):
    seconds = float(os.environ.get("RECORDER_LOAD_S", "60"))
    options = GraphOptions(
        periods=int(seconds) + 2, controller="ilc", mode="realtime",
        bag_path=str(tmp_path / "load_bag"), log_dir=str(tmp_path / "load_logs"),
        node_parameters={"bag_recorder": {"extra_topics": ["flow_spare"]}},
    )
    graph = Graph(options)
    monitor = GraphMonitor(node_name="load_monitor")
    load = None
    try:
        graph.start(before_rig=lambda: monitor.wait_for_publishers(["duty_table", "reference"], 60.0))
        load = subprocess.run([sys.executable, "-c", SPARE_PUBLISHER, str(seconds)], env=graph.env,
                              capture_output=True, text=True, timeout=seconds + 120)
        assert load.returncode == 0, load.stderr[-2000:]
        assert monitor.wait_for_periods(int(seconds), seconds + 60)
        monitor.wait_for_recorder(30.0)
    finally:
        graph.stop()
        monitor.close()
    sent = int(load.stdout.split()[-1])
    spare = _spare_samples(graph.bag_path)
    record = read_run(graph.bag_path)
    print(f"\nFAULT recorder load 10x ({sent} spare samples in {seconds:.0f} s): injected yes, "
          f"detected -, recovered -, data lost {sent - spare.size} spare / "
          f"{int(record.flow_t_s[-1] * 1000) + 1 - record.flow_t_s.size} flow samples")
    assert spare.size == sent, f"spare topic: {sent - spare.size} of {sent} samples lost"
    assert np.all(np.diff(spare) > 0)
    assert np.allclose(np.diff(record.flow_t_s), 1e-3, atol=1e-6), "flow samples lost under load"


def _limit_file_size(limit_bytes: int):
    def apply() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit_bytes, limit_bytes))
        os.setsid()
    return apply


def test_disk_full_stops_the_recorder_cleanly_and_keeps_the_bag(tmp_path, ros_domain, rclpy_context):
    options = GraphOptions(
        periods=0, controller="ilc", bag_path=str(tmp_path / "full_bag"), log_dir=str(tmp_path / "full_logs"),
        node_parameters={"sim_pump": {"max_speed": 5.0}},
    )
    graph = Graph(options)
    monitor = GraphMonitor(node_name="full_monitor")
    graph.log_dir.mkdir(parents=True, exist_ok=True)
    log_path = graph.log_dir / "bag_recorder.log"
    try:
        with log_path.open("wb") as log:
            recorder = subprocess.Popen(graph.command("bag_recorder"), env=graph.env, stdout=log,
                                        stderr=subprocess.STDOUT, preexec_fn=_limit_file_size(1_000_000))
        for node in ("trajectory_generator", "run_to_run_supervisor"):
            graph._start_node(node)
        assert monitor.wait_for_publishers(["duty_table", "reference"], 60.0)
        graph._start_node("sim_pump")
        started = time.monotonic()
        code = recorder.wait(120)
        stopped_after = time.monotonic() - started
        count = len(monitor.metrics)
        assert monitor.wait_for_periods(count + 3, 60.0), "the pump must go on without the recorder"
    finally:
        graph.stop()
        monitor.close()
    text = log_path.read_text()
    assert code == 2, text[-3000:]
    assert "File too large" in text or "No space" in text, text[-3000:]
    assert "recording stopped" in text and "Traceback" not in text, text[-3000:]
    record = read_run(graph.bag_path)
    assert record.flow_t_s.size > 1000
    assert np.allclose(np.diff(record.flow_t_s), 1e-3, atol=1e-6)
    print(f"\nFAULT disk full (1 MB limit): injected yes, detected yes (write error after "
          f"{stopped_after:.1f} s), recovered yes (pump went on, {record.flow_t_s.size} samples readable), "
          f"data lost 0 before the cut, time to safe state - (recorder stopped cleanly, exit 2)")

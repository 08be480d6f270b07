"""bag_recorder alone: a clean stop loses nothing, a SIGKILL loses at most the last second."""

from __future__ import annotations

import signal
import time

import numpy as np
import pytest
from pulsatile_pump.bag.mcap_bag import read_messages, recover

from pulsatile_pump import ros_interface as ri

pytestmark = [pytest.mark.ros, pytest.mark.timeout(180)]
ROS_DOMAIN_ID = 84
BLOCK = 50
RATE_HZ = 1000.0
CLOCK = ri.RigClock(time.time_ns)


def _publish_blocks(probe, publisher, count: int, start_block: int = 0) -> list[float]:
    """Publish `count` flow blocks at the real rate (20 per second); returns the wall time of each."""
    sent = []
    for k in range(start_block, start_block + count):
        t = (k * BLOCK + np.arange(BLOCK)) / RATE_HZ
        publisher.publish(ri.pack_samples(t, np.full(BLOCK, 1.5e-5), CLOCK, sample_period_s=1.0 / RATE_HZ))
        sent.append(time.monotonic())
        probe.spin_for(BLOCK / RATE_HZ)
    return sent


def _recorded_flow_times(bag) -> np.ndarray:
    from rclpy.serialization import deserialize_message

    times = [
        ri.unpack_samples(deserialize_message(data, ri.FLOW_TYPE))[0]
        for _, _, data in read_messages(bag, "/flow")
    ]
    return np.concatenate(times) if times else np.zeros(0)


def _start_recorder(ros_processes, probe, bag):
    proc = ros_processes.start("bag_recorder", ["-p", f"bag_path:={bag}", "-p", "flush_period_s:=0.25"])
    publisher = probe.node.create_publisher(ri.FLOW_TYPE, ri.FLOW, ri.STREAM_QOS)
    assert probe.spin_until(lambda: publisher.get_subscription_count() > 0, 60.0), ros_processes.log(
        "bag_recorder"
    )
    probe.spin_for(0.3)
    return proc, publisher


def test_clean_stop_keeps_every_sample(ros_processes, probe, tmp_path):
    bag = tmp_path / "clean"
    proc, publisher = _start_recorder(ros_processes, probe, bag)
    _publish_blocks(probe, publisher, 40)
    probe.spin_for(0.5)
    assert ros_processes.stop(proc, signal.SIGINT) == 0
    times = _recorded_flow_times(bag)
    np.testing.assert_allclose(times, np.arange(40 * BLOCK) / RATE_HZ, rtol=0, atol=1e-9)
    assert "0 gaps" in ros_processes.log("bag_recorder")


def test_sigkill_loses_at_most_the_last_second(ros_processes, probe, tmp_path):
    bag = tmp_path / "killed"
    proc, publisher = _start_recorder(ros_processes, probe, bag)
    sent = _publish_blocks(probe, publisher, 80)  # 4 s of flow at the real rate
    proc.kill()
    killed_at = time.monotonic()
    proc.wait()
    ros_processes.killed = True  # teardown cleans its Fast DDS files
    kept = recover(bag)
    assert kept > 0
    times = _recorded_flow_times(bag)
    must_have = sum(1 for s in sent if s < killed_at - 1.0) * BLOCK
    assert times.size >= must_have, (
        f"{times.size} samples kept, {must_have} sent more than 1 s before the kill"
    )
    np.testing.assert_allclose(times, np.arange(times.size) / RATE_HZ, rtol=0, atol=1e-9)  # in order, no hole
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        assert sum(c.msgcount for c in reader.connections if c.topic == "/flow") == times.size // BLOCK

"""Parts of the graph without processes: parameter specs, the bag writer and its recovery, DAQ helpers."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pulsatile_pump.bag.mcap_bag import BagWriter, qos_profile_dict, read_messages, recover
from pulsatile_pump.core.errors import PumpConfigError
from pulsatile_pump.nodes.common import ParamSpec
from pulsatile_pump.nodes.flow_sensor import rising_edges, volts_to_lpm


def test_param_spec_checks_type_range_finite_and_choices():
    spec = ParamSpec("gain", 1.0, "a gain", 0.0, 10.0)
    assert spec.check(3) == 3.0  # an int is widened for a double parameter
    for bad in (math.nan, math.inf, -1.0, 11.0, "x", True):
        with pytest.raises(PumpConfigError):
            spec.check(bad)
    assert spec.descriptor().floating_point_range[0].to_value == 10.0
    choice = ParamSpec("mode", "a", "mode", choices=("a", "b"))
    assert choice.check("b") == "b"
    with pytest.raises(PumpConfigError, match="one of a, b"):
        choice.check("c")
    array = ParamSpec("v", [0.0], "values", -1.0, 1.0)
    assert array.check([0.5, -0.5]) == [0.5, -0.5]
    with pytest.raises(PumpConfigError):
        array.check([0.5, 2.0])
    assert "[-1, 1]" in array.descriptor().additional_constraints


def _cdr_float64(value: float) -> bytes:
    from rclpy.serialization import serialize_message
    from std_msgs.msg import Float64

    return serialize_message(Float64(data=value))


def test_bag_writer_round_trip_and_recovery_of_a_killed_file(tmp_path):
    bag = tmp_path / "bag"
    writer = BagWriter(bag, chunk_size_bytes=1024, custom_data={"k": "v"})
    topic = writer.add_topic("/duty_offset", "std_msgs/msg/Float64", qos_profile_dict(True, True, 1))
    for i in range(200):
        writer.write(topic, 1_000 + i, _cdr_float64(float(i)))
        if i == 149:
            writer.flush()
    # simulate a SIGKILL: the file is left as it is on disk, without summary or final metadata
    writer._stream.flush()
    kept = recover(bag)
    assert kept >= 150  # everything up to the last flush survives
    from rclpy.serialization import deserialize_message
    from std_msgs.msg import Float64

    values = [deserialize_message(d, Float64).data for _, _, d in read_messages(bag)]
    assert values == [float(i) for i in range(len(values))]
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        assert sum(c.msgcount for c in reader.connections) == len(values)


def test_bag_writer_refuses_an_existing_bag(tmp_path):
    (tmp_path / "bag").mkdir()
    (tmp_path / "bag" / "x").write_text("x")
    with pytest.raises(FileExistsError):
        BagWriter(tmp_path / "bag")


def test_daq_helpers():
    np.testing.assert_allclose(volts_to_lpm([0.0, 2.0], 0.5, 0.1), [0.1, 1.1])
    edges, high = rising_edges(np.array([0, 5, 5, 0, 0, 5.0]), 2.5, previous_high=False)
    assert list(edges) == [1, 5] and high
    edges, _ = rising_edges(np.array([5, 5, 0.0]), 2.5, previous_high=True)
    assert list(edges) == []  # a pulse continuing from the previous block is not a new edge


def test_sim_pump_refuses_a_recorder_window_beyond_half_the_stream_depth():
    """The back-pressure window must stay below the queues' depth (sim_pump docstring)."""
    from types import SimpleNamespace

    from pulsatile_pump.nodes.sim_pump import RECORDER_WINDOW_MAX_BLOCKS, SPECS, SimPump, plant_and_rig_specs

    values = {spec.name: spec.default for spec in SPECS + plant_and_rig_specs()}
    node = SimpleNamespace(_build_rig=SimPump._build_rig)
    longest_s = RECORDER_WINDOW_MAX_BLOCKS * values["block_size"] / values["rig.sample_rate_hz"]
    SimPump._check(node, {**values, "recorder_window_s": longest_s})  # 50 blocks of 50 at 1 kHz: 2.5 s
    with pytest.raises(ValueError, match=r"recorder_window_s: 2.6 s is 52 blocks .* allowed \(0, 2.5\] s"):
        SimPump._check(node, {**values, "recorder_window_s": 2.6})
    SimPump._check(node, {**values, "recorder_window_s": 2.6, "block_size": 100})  # 26 blocks of 100

"""ros_interface's typed messages and rig clock, and the analysis reading typed and old bags alike.

The pack/unpack pairs give back what went in; the rig clock maps rig time to ROS time with one
offset (anchored, re-anchored when the rig clock goes back, or followed from upstream stamps);
the reader's fast CDR path equals rclpy's serialisation; and a run converted from the std_msgs
layout to the typed messages analyses to the same numbers.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pulsatile_pump_interfaces.msg", reason="make build builds pulsatile_pump_interfaces")

from pulsatile_pump.core.decimation import BoxcarDecimator
from pulsatile_pump.core.metrics import PERIOD_METRIC_FIELDS

from pulsatile_pump import ros_interface as ri

EPOCH_NS = 1_797_000_000_123_456_789


class FakeNow:
    """A ROS clock the test sets (ns)."""

    def __init__(self, ns: int):
        self.ns = ns

    def __call__(self) -> int:
        return self.ns


def test_flow_block_round_trip_with_stamp_on_the_mapping():
    clock = ri.RigClock(FakeNow(0), epoch_ns=EPOCH_NS)
    t = (1000 + np.arange(50)) / 1000.0
    q = np.linspace(1e-5, 2e-5, 50)
    msg = ri.pack_samples(t, q, clock, ri.FLOW_TYPE, "flowmeter", 1e-3)
    assert isinstance(msg, ri.FlowSamples)
    assert msg.header.frame_id == "flowmeter" and msg.first_sample_index == 1000
    assert ri.ns_from_time(msg.header.stamp) == EPOCH_NS + 1_000_000_000
    back_t, back_q = ri.unpack_samples(msg)
    np.testing.assert_allclose(back_t, t, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(back_q, q)
    duty = ri.pack_samples(t, np.full(50, 0.3), clock, ri.DUTY_APPLIED_TYPE)
    assert isinstance(duty, ri.DutySamples) and ri.unpack_samples(duty)[1][0] == 0.3


def test_uneven_or_empty_blocks_are_refused_and_gaps_split():
    clock = ri.RigClock(FakeNow(EPOCH_NS))
    t = np.r_[np.arange(10), np.arange(20, 30)] / 1000.0
    with pytest.raises(ValueError, match="not evenly spaced"):
        ri.pack_samples(t, np.zeros(t.size), clock)
    with pytest.raises(ValueError, match="non-empty"):
        ri.pack_samples([], [], clock)
    runs = ri.contiguous_runs(t, 1e-3)
    assert [(r.start, r.stop) for r in runs] == [(0, 10), (10, 20)]


def test_rig_clock_anchors_at_the_block_end_and_again_when_the_rig_clock_goes_back():
    now = FakeNow(EPOCH_NS + 5 * 10**9)
    clock = ri.RigClock(now)
    stamp = clock.stamp(0.0, now_rig_s=0.05)  # a block 0..0.05 s just ended "now"
    assert ri.ns_from_time(stamp) == now.ns - 50_000_000
    now.ns += 10**9  # later blocks keep the first mapping (no jitter from delivery)
    assert ri.ns_from_time(clock.stamp(0.05, now_rig_s=0.1)) == EPOCH_NS + 5 * 10**9
    now.ns = EPOCH_NS + 20 * 10**9  # firmware reset: rig time back to 0
    assert ri.ns_from_time(clock.stamp(0.0, now_rig_s=0.05)) == now.ns - 50_000_000
    assert clock.rig_time_s(ri.time_from_ns(now.ns)) == pytest.approx(0.05)
    assert ri.ns_from_time(clock.stamp(math.nan)) == now.ns  # nothing to map: the node's now


def test_a_following_clock_keeps_the_upstream_mapping():
    upstream = ri.RigClock(FakeNow(0), epoch_ns=EPOCH_NS)
    start = ri.pack_period_start(7, 7.0, upstream, "sim_pump")
    assert ri.unpack_period_start(start) == (7, 7.0)
    follower = ri.RigClock(FakeNow(1))  # its own clock is far off
    follower.follow(start.header.stamp, start.start_time_s)
    row = {name: 0.5 for name in PERIOD_METRIC_FIELDS} | {"period_index": 7.0, "start_time_s": 7.0}
    metrics = ri.pack_period_metrics(row, follower)
    assert ri.ns_from_time(metrics.header.stamp) == ri.ns_from_time(start.header.stamp)
    follower.stamp(0.0, now_rig_s=9.0)  # anchoring never overrides the followed mapping
    assert follower.epoch_ns == EPOCH_NS


def test_period_metrics_by_name_counters_whole_flags_and_nan():
    clock = ri.RigClock(FakeNow(EPOCH_NS))
    row = {name: math.nan for name in PERIOD_METRIC_FIELDS} | {
        "period_index": 3.0, "start_time_s": 3.0, "mean_pct": 4.5, "samples": 1000.0, "complete": 1.0,
        "learned": 0.0, "table_sequence": 4.0, "offset_sequence": 5.0}
    msg = ri.pack_period_metrics(row, clock)
    assert (msg.period_index, msg.samples, msg.complete, msg.learned) == (3, 1000, True, False)
    back = ri.unpack_labelled(msg)
    assert list(back) == list(PERIOD_METRIC_FIELDS)
    assert back["mean_pct"] == 4.5 and back["table_sequence"] == 4.0 and math.isnan(back["max_pct"])
    opening = ri.pack_period_metrics({"period_index": -1.0, "complete": 0.0}, clock)
    assert opening.period_index == -1 and math.isnan(opening.start_time_s)


def test_tables_numbered_and_the_old_label_still_read():
    table = ri.pack_table(np.linspace(0, 1, 5), 12, 1000.0)
    assert ri.table_number(table) == 12 and ri.unpack_vector(table).tolist() == np.linspace(0, 1, 5).tolist()
    assert ri.table_number(ri.pack_table([0.2])) is None  # 0 = unnumbered
    old = ri.pack_vector([0.1, 0.2], "sample;update=3")
    assert ri.table_number(old) == 3 and ri.unpack_vector(old).tolist() == [0.1, 0.2]
    legacy = ri.pack_legacy_samples([0.0, 0.001], [1.0, 2.0])
    assert [a.tolist() for a in ri.unpack_samples(legacy)] == [[0.0, 0.001], [1.0, 2.0]]


def test_controller_state_from_the_supervisor_status():
    state = ri.controller_state_message(
        {"controller": "ilc", "update_mode": "table", "periods_done": 9, "periods_learned": 8,
         "skipped_periods": 1, "offset_duty": 0.0, "learning_gain": 0.5, "model_mismatch": False,
         "node": "run_to_run_supervisor", "model_advice": ""}, ri.time_from_ns(EPOCH_NS))
    assert (state.controller, state.periods_done, state.periods_learned, state.periods_skipped) == (
        "ilc", 9, 8, 1)
    assert list(state.detail_names) == ["learning_gain"] and list(state.detail_values) == [0.5]
    assert state.model_match == state.MODEL_MATCH_OK
    off = ri.controller_state_message({"model_advice": "gain 2x the model's"}, ri.time_from_ns(0))
    assert off.model_match == off.MODEL_MATCH_OFF and off.model_advice.startswith("gain")


def test_boxcar_decimation_does_not_depend_on_the_block_cut():
    t = np.arange(1000) / 1000.0
    p = 1e4 + 100.0 * np.sin(2 * np.pi * t)
    whole = BoxcarDecimator(100.0).push(t, p)
    pieces = BoxcarDecimator(100.0)
    cut = [pieces.push(t[a:b], p[a:b]) for a, b in [(0, 7), (7, 333), (333, 1000)]]
    np.testing.assert_allclose(np.array([x for part in cut for x in part]), np.array(whole), atol=1e-9)
    assert len(whole) == 99  # the last window closes with the next sample
    assert whole[0][0] == pytest.approx(0.0045) and whole[1][0] == pytest.approx(0.0145)
    with pytest.raises(Exception, match="pressure.rate_hz"):
        BoxcarDecimator(0.0, "pressure.rate_hz")


def test_fast_typed_block_decoder_equals_rclpy():
    from pulsatile_pump.analysis.bag_reader import typed_block_from_cdr
    from rclpy.serialization import serialize_message

    clock = ri.RigClock(FakeNow(0), epoch_ns=EPOCH_NS)
    for frame, n in [("", 1), ("flow_sensor", 50), ("a/b", 7)]:
        t = (123 + np.arange(n)) / 1000.0
        msg = ri.pack_samples(t, np.random.default_rng(n).normal(size=n), clock, ri.FLOW_TYPE, frame, 1e-3)
        (bt, bv), stamp = typed_block_from_cdr(serialize_message(msg))
        np.testing.assert_array_equal(bv, msg.flow_m3_per_s)
        np.testing.assert_array_equal(bt, ri.unpack_samples(msg)[0])
        assert stamp == ri.ns_from_time(msg.header.stamp)


def _typed_copy(source: Path, target: Path) -> Path:
    """The std_msgs-layout run rewritten in the typed messages (what a recorder writes now)."""
    from pulsatile_pump.bag.mcap_bag import BagWriter, message_definition, qos_profile_dict
    from rclpy.serialization import deserialize_message, serialize_message
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore
    from std_msgs.msg import Float64MultiArray

    clock = ri.RigClock(FakeNow(0), epoch_ns=EPOCH_NS)
    writer = BagWriter(target)
    topics = {}
    with AnyReader([source], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        for connection, stamp, raw in reader.messages():
            name = connection.topic.rsplit("/", 1)[-1]
            out_type = ri.TOPIC_TYPES.get(name)
            if connection.msgtype == "std_msgs/msg/Float64MultiArray" and out_type is not Float64MultiArray:
                old = deserialize_message(bytes(raw), Float64MultiArray)
                if name in (ri.FLOW, ri.DUTY_APPLIED):
                    t, v = ri.unpack_samples(old)
                    msg = ri.pack_samples(t, v, clock, out_type, "", 1e-3)
                elif name == ri.PERIOD_START:
                    msg = ri.pack_period_start(*ri.unpack_period_start(old), clock)
                elif name == ri.PERIOD_METRICS:
                    msg = ri.pack_period_metrics(ri.unpack_labelled(old), clock)
                else:
                    msg = ri.pack_table(ri.unpack_vector(old), ri.table_number(old) or 0, 1000.0)
                msgtype, raw = ri.type_name(out_type), serialize_message(msg)
            else:
                msgtype = connection.msgtype
            if connection.topic not in topics:
                assert message_definition(msgtype)[1].startswith("RIHS01_")
                topics[connection.topic] = writer.add_topic(connection.topic, msgtype,
                                                            qos_profile_dict(True, False, 100))
            writer.write(topics[connection.topic], EPOCH_NS + stamp, bytes(raw))
    writer.close()
    return target


def test_typed_and_std_msgs_layout_bags_of_one_run_analyse_alike(tmp_path):
    from pulsatile_pump.analysis.bag_reader import read_run
    from pulsatile_pump.analysis.periods import METRIC_FIELDS, analyse_run
    from pulsatile_pump.analysis.sample_bags import write_paper_mode_run

    old = write_paper_mode_run(tmp_path / "old", periods=4)
    new = _typed_copy(old, tmp_path / "typed")
    a, b = read_run(old), read_run(new)
    assert b.topics["flow"] == "pulsatile_pump_interfaces/msg/FlowSamples"
    assert a.topics["flow"] == "std_msgs/msg/Float64MultiArray"
    assert a.rig_clock_epoch_ns is None and b.rig_clock_epoch_ns == EPOCH_NS
    np.testing.assert_allclose(b.flow_t_s, a.flow_t_s, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(b.flow_lpm, a.flow_lpm)
    starts = [[(p.index, p.start_time_s) for p in r.period_starts] for r in (a, b)]
    assert starts[0] == starts[1]
    old_rows = [[getattr(m, f) for f in METRIC_FIELDS] for m in analyse_run(a).metrics]
    new_rows = [[getattr(m, f) for f in METRIC_FIELDS] for m in analyse_run(b).metrics]
    np.testing.assert_allclose(new_rows, old_rows, rtol=1e-12, atol=1e-12)

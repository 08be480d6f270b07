"""Streaming analysis: the same scores as in memory, a split bag read whole, memory flat in length."""

from __future__ import annotations

import tracemalloc
from pathlib import Path

import numpy as np
import pytest
from pulsatile_pump.analysis.bag_reader import read_run
from pulsatile_pump.analysis.periods import METRIC_FIELDS, analyse_run
from pulsatile_pump.analysis.run_stream import stream_run
from pulsatile_pump.analysis.sample_bags import write_paper_mode_run
from pulsatile_pump.bag.mcap_bag import BagWriter, bag_files, qos_profile_dict
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore


def _table(metrics) -> np.ndarray:
    return np.array([[getattr(m, f) for f in METRIC_FIELDS] for m in metrics])


def _split_copy(source: Path, target: Path, seconds: float = 0.0) -> Path:
    """The same messages rewritten by the recorder's writer (32 KiB chunks) into files of
    `seconds` bag time (0: one file)."""
    writer = BagWriter(target, max_bagfile_duration_s=seconds)
    with AnyReader([source], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        topics = {c.topic: writer.add_topic(c.topic, c.msgtype, qos_profile_dict(True, False, 100))
                  for c in reader.connections}
        for connection, stamp, raw in reader.messages():
            writer.write(topics[connection.topic], stamp, raw)
    writer.close()
    return target


@pytest.fixture(scope="module")
def paper_bag(tmp_path_factory) -> Path:
    return write_paper_mode_run(tmp_path_factory.mktemp("stream") / "paper", periods=12)


def test_streaming_scores_equal_the_in_memory_analysis_also_on_a_split_bag(paper_bag, tmp_path):
    whole = analyse_run(read_run(paper_bag))
    split = _split_copy(paper_bag, tmp_path / "split", seconds=2.5)
    assert len(bag_files(split)) >= 4
    for bag in (paper_bag, split):
        streamed = stream_run(bag)
        np.testing.assert_array_equal(_table(streamed.metrics), _table(whole.metrics))
        assert streamed.summary() == whole.summary()
        assert streamed.compare_with_live() == whole.compare_with_live()
        assert streamed.record.controller() == whole.record.controller()
        for kept, same in zip(streamed.periods, whole.periods[-len(streamed.periods):], strict=True):
            # the tables in force at each period, also those recorded at the same stamp as its event
            assert kept.index == same.index and kept.duty_offset == same.duty_offset
            np.testing.assert_array_equal(kept.duty_table, same.duty_table)
            np.testing.assert_array_equal(kept.flow_lpm, same.flow_lpm)
    # the in-memory reader reads every file too
    assert read_run(split).flow_t_s.size == read_run(paper_bag).flow_t_s.size


def _peak_bytes(function, *args) -> int:
    tracemalloc.start()
    try:
        function(*args)
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def test_streaming_peak_memory_does_not_grow_with_the_run(tmp_path):
    # as the recorder writes them (32 KiB chunks): the reader holds one chunk at a time
    short = _split_copy(write_paper_mode_run(tmp_path / "short", periods=15), tmp_path / "short_rec")
    long = _split_copy(write_paper_mode_run(tmp_path / "long", periods=120), tmp_path / "long_rec")
    streamed = (_peak_bytes(stream_run, short), _peak_bytes(stream_run, long))
    in_memory = (_peak_bytes(read_run, short), _peak_bytes(read_run, long))
    print(f"\npeak traced MiB, 15 -> 120 periods: streaming {streamed[0] / 2**20:.1f} -> "
          f"{streamed[1] / 2**20:.1f}, in memory {in_memory[0] / 2**20:.1f} -> {in_memory[1] / 2**20:.1f}")
    assert in_memory[1] > 4 * in_memory[0]  # the measurement sees a bag held whole
    # 105 more periods: their metrics rows (152 bytes each) and nothing that scales with samples
    assert streamed[1] - streamed[0] < 1 * 2**20


def test_sample_blocks_decoded_from_cdr_equal_the_generic_deserializer(paper_bag):
    from pulsatile_pump.analysis.bag_reader import sample_block_from_cdr

    typestore = get_typestore(Stores.ROS2_JAZZY)
    checked = 0
    for bag in (paper_bag, Path("bags/samples/identification")):  # rosbags' and rclpy's CDR
        with AnyReader([bag], default_typestore=typestore) as reader:
            blocks = [c for c in reader.connections if c.topic.endswith(("/flow", "/duty_applied"))]
            for connection, _, raw in reader.messages(connections=blocks):
                msg = typestore.deserialize_cdr(raw, connection.msgtype)
                n = msg.layout.dim[1].size
                t, v = sample_block_from_cdr(bytes(raw))
                np.testing.assert_array_equal(t, msg.data[:n])
                np.testing.assert_array_equal(v, msg.data[n:])
                checked += 1
    assert checked > 100
    period_start = typestore.serialize_cdr(
        typestore.types["std_msgs/msg/Float64MultiArray"](
            layout=typestore.types["std_msgs/msg/MultiArrayLayout"](
                dim=[typestore.types["std_msgs/msg/MultiArrayDimension"](label="period_index,start_time_s",
                                                                        size=2, stride=2)], data_offset=0),
            data=np.array([3.0, 3.0])),
        "std_msgs/msg/Float64MultiArray")
    assert sample_block_from_cdr(bytes(period_start)) is None  # not a block: the generic way

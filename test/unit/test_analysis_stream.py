"""Streaming analysis: the same scores as in memory, a split bag read whole, memory flat in length."""

from __future__ import annotations

import tracemalloc
from pathlib import Path

import numpy as np
import pytest
from pulsatile_pump.analysis.bag_reader import read_run
from pulsatile_pump.analysis.period_log import MAX_BINS, TRACED, ErrorTrace
from pulsatile_pump.analysis.periods import METRIC_FIELDS, PeriodMetrics, analyse_run
from pulsatile_pump.analysis.report import write_metrics_csv
from pulsatile_pump.analysis.run_stream import RECENT_ROWS, stream_run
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
    # 105 more periods: nothing kept per period (the rows go out, period_log) nor per sample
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


def _rows(path: Path) -> np.ndarray:
    return np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)


def test_streamed_rows_go_to_the_csv_and_the_kept_state_does_not_grow_with_the_periods(tmp_path):
    short = write_paper_mode_run(tmp_path / "short", periods=RECENT_ROWS // 2)
    long = write_paper_mode_run(tmp_path / "long", periods=RECENT_ROWS + 25)
    kept = {}
    for bag in (short, long):
        csv_path = tmp_path / f"{bag.name}.csv"
        streamed = stream_run(bag, last_n=5, metrics_csv=csv_path)
        whole = analyse_run(read_run(bag), last_n=5)
        # every period's row is in the file, as the in-memory analysis writes it
        write_metrics_csv(whole, tmp_path / f"{bag.name}_whole.csv")
        np.testing.assert_array_equal(_rows(csv_path), _rows(tmp_path / f"{bag.name}_whole.csv"))
        assert streamed.period_count == len(whole.metrics) == _rows(csv_path).shape[0]
        assert streamed.summary() == whole.summary()
        kept[bag.name] = (len(streamed.metrics), len(streamed.error_trace()), len(streamed.periods))
    # the rows kept in memory stop at RECENT_ROWS; the trace holds a bin per period (< MAX_BINS)
    assert kept["short"] == (RECENT_ROWS // 2, RECENT_ROWS // 2, 3)
    assert kept["long"] == (RECENT_ROWS, RECENT_ROWS + 25, 3)


def _metrics(index: int, rng: np.random.Generator) -> PeriodMetrics:
    values = dict.fromkeys(METRIC_FIELDS, 0.0)
    values.update(period_index=index, start_time_s=float(index), max_pct=rng.uniform(1, 9),
                  mean_pct=rng.uniform(0, 2))
    return PeriodMetrics(**values)


def test_error_trace_has_at_most_max_bins_whatever_the_number_of_periods():
    rng = np.random.default_rng(3)
    for periods in (MAX_BINS // 2, MAX_BINS, 5 * MAX_BINS + 7):
        trace = ErrorTrace.of(_metrics(i, rng) for i in range(periods))
        bins = trace.bins()
        assert len(trace) <= MAX_BINS and bins.period_index.size == len(trace)
        assert trace.width * len(trace) >= periods > trace.width * (len(trace) - 1)
    assert ErrorTrace.of(_metrics(i, rng) for i in range(MAX_BINS)).width == 1  # a point per period


def test_error_trace_bins_are_the_min_mean_and_max_of_their_periods():
    rng = np.random.default_rng(4)
    rows = [_metrics(i, rng) for i in range(37)]
    trace = ErrorTrace.of(rows, max_bins=8)
    bins = trace.bins()
    assert trace.width == 8 and len(trace) == 5  # 37 periods: 4 full bins of 8 and one of 5
    for name in TRACED:
        values = np.array([getattr(r, name) for r in rows])
        for number in range(len(trace)):
            chunk = values[number * 8 : (number + 1) * 8]
            assert bins.low[name][number] == chunk.min() and bins.high[name][number] == chunk.max()
            assert bins.mean[name][number] == pytest.approx(chunk.mean(), rel=1e-12)
    np.testing.assert_allclose(bins.period_index[:4], [3.5, 11.5, 19.5, 27.5])
    assert bins.period_index[4] == 34.0


def test_a_bag_read_record_by_record_is_put_in_log_order_holding_one_window():
    from pulsatile_pump.analysis.bag_reader import REORDER_WINDOW_NS, _in_log_order, _RawMessage

    step_ns = 1_000_000  # a message per ms, each written up to 3 ms away from its stamp
    jitter = np.random.default_rng(5).integers(-3, 4, 20_000) * step_ns
    pulled = []

    def written():
        for number, offset in enumerate(jitter):
            pulled.append(number)
            yield _RawMessage("/flow", "std_msgs/msg/Float64MultiArray", number * step_ns + int(offset), b"")

    stream = _in_log_order(written())
    first = next(stream)
    held = len(pulled) - 1
    times = [first.log_time_ns, *(m.log_time_ns for m in stream)]
    assert times == sorted(times) and len(times) == jitter.size
    # the first message came out once one window of later ones was read, not the whole file
    assert held <= REORDER_WINDOW_NS // step_ns + 10 < jitter.size

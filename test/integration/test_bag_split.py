"""The bag writer's rosbag2 fine points and split files, without node processes.

Split as rosbag2 does (a new file once the current one spans more than max_bagfile_duration
or holds more than max_bagfile_size), every file read back whole by the writer's own reader,
rosbags' AnyReader and the analysis; each channel carries the type hash the ROS type support
has and the QoS; each file ends with the `rosbag2` metadata record, which keeps a bag's
version and custom data when metadata.yaml is gone, and a crash-recovered file keeps it.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import yaml
from mcap.reader import make_reader
from pulsatile_pump.bag.mcap_bag import (
    BagWriter,
    bag_files,
    qos_profile_dict,
    read_info,
    read_messages,
    recover,
)
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
FLOAT64 = "std_msgs/msg/Float64"


def _cdr(value: float) -> bytes:
    return bytes(TYPESTORE.serialize_cdr(TYPESTORE.types[FLOAT64](data=value), FLOAT64))


def _write(bag: Path, count: int, step_ns: int, **split) -> BagWriter:
    writer = BagWriter(bag, chunk_size_bytes=1024, custom_data={"run": "split test"}, **split)
    writer.add_metadata("pulsatile_pump", {"run": "split test"})
    latched = writer.add_topic("/duty_offset", FLOAT64, qos_profile_dict(True, True, 1))
    stream = writer.add_topic("/value", FLOAT64, qos_profile_dict(True, False, 100))
    writer.write(latched, 0, _cdr(-1.0))
    for i in range(count):
        writer.write(stream, (i + 1) * step_ns, _cdr(float(i)))
    return writer


def _values(bag: Path, topic: str = "/value") -> list[float]:
    return [TYPESTORE.deserialize_cdr(d, FLOAT64).data for _, _, d in read_messages(bag, topic)]


def _rosidl_hash(msgtype: str) -> str:
    """The RIHS01 hash rosidl generated for the type (share/<pkg>/msg/<Type>.json)."""
    import os
    import sys

    package, _, name = msgtype.split("/")
    prefixes = [sys.prefix, *os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep)]
    found = [Path(p, "share", package, "msg", f"{name}.json") for p in prefixes if p]
    text = next(path for path in found if path.exists()).read_text()
    return next(h["hash_string"] for h in json.loads(text)["type_hashes"] if h["type_name"] == msgtype)


def test_split_by_duration_lists_every_file_and_every_reader_reads_them_all(tmp_path):
    bag = tmp_path / "by_time"
    writer = _write(bag, 1000, 10_000_000, max_bagfile_duration_s=2.0)  # 10 s of bag time
    writer.close()
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    files = info["relative_file_paths"]
    assert files == [f"by_time_{n}.mcap" for n in range(len(files))]
    # a new file once the current one spans more than 2 s: 10 s -> 0-2.01, 2.02-4.03, ...
    assert 4 <= len(files) <= 5
    for entry in info["files"]:
        assert entry["duration"]["nanoseconds"] <= 2_000_000_000 + 10_000_000
    assert sum(f["message_count"] for f in info["files"]) == info["message_count"] == 1001
    assert _values(bag) == [float(i) for i in range(1000)]
    with AnyReader([bag], default_typestore=TYPESTORE) as reader:
        stream = [c for c in reader.connections if c.topic == "/value"]
        messages = reader.messages(connections=stream)
        values = [reader.deserialize(raw, c.msgtype).data for c, _, raw in messages]
    assert values == [float(i) for i in range(1000)]


def test_split_by_size_starts_a_file_once_the_current_one_passed_the_limit(tmp_path):
    bag = tmp_path / "by_size"
    writer = _write(bag, 5000, 1_000_000, max_bagfile_size_bytes=20_000)
    writer.close()
    paths = bag_files(bag)
    assert len(paths) >= 3
    for path in paths[:-1]:
        # it passed the limit by at most one chunk (1 KiB here) plus the summary
        assert 20_000 < path.stat().st_size < 20_000 + 16_000
    assert _values(bag) == [float(i) for i in range(5000)]


def test_channels_carry_qos_and_the_type_support_hash_and_files_the_rosbag2_record(tmp_path):
    bag = tmp_path / "fine"
    writer = _write(bag, 300, 10_000_000, max_bagfile_duration_s=1.0)
    writer.close()
    expected_hash = _rosidl_hash(FLOAT64)
    for path in bag_files(bag):
        with path.open("rb") as handle:
            reader = make_reader(handle)
            channels = reader.get_summary().channels.values()
            records = {r.name: r.metadata for r in reader.iter_metadata()}
        for channel in channels:
            assert channel.metadata["topic_type_hash"] == expected_hash
            (qos,) = yaml.safe_load(channel.metadata["offered_qos_profiles"])
            transient = "transient_local" if channel.topic == "/duty_offset" else "volatile"
            assert qos["durability"] == transient and qos["reliability"] == "reliable"
        assert records["pulsatile_pump"] == {"run": "split test"}
        stored = yaml.safe_load(records["rosbag2"]["serialized_metadata"])
        assert stored["version"] == 9 and stored["custom_data"] == {"run": "split test"}
        assert records["rosbag2"]["ROS_DISTRO"] == "jazzy"
    # without metadata.yaml the bag keeps its version, files and custom data (the last file's record)
    (bag / "metadata.yaml").unlink()
    info = read_info(bag)
    assert info["version"] == 9 and info["custom_data"] == {"run": "split test"}
    assert len(info["relative_file_paths"]) == len(bag_files(bag))
    assert info["message_count"] == 301


def test_a_recording_killed_in_its_second_file_is_recovered_whole_with_its_records(tmp_path):
    bag = tmp_path / "killed"
    writer = _write(bag, 450, 10_000_000, max_bagfile_duration_s=2.0)  # 4.5 s: the third file is open
    writer.flush()
    writer._stream.flush()  # SIGKILL: no summary, no footer, metadata.yaml from the last split
    assert len(bag_files(bag)) == 2 + 1
    kept = recover(bag)
    assert kept == 451  # everything was flushed
    assert _values(bag) == [float(i) for i in range(450)]
    last = bag_files(bag)[-1]
    with last.open("rb") as handle:
        records = {r.name: r.metadata for r in make_reader(handle).iter_metadata()}
    assert records["pulsatile_pump"] == {"run": "split test"}
    assert yaml.safe_load(records["rosbag2"]["serialized_metadata"])["message_count"] == 451
    with AnyReader([bag], default_typestore=TYPESTORE) as reader:
        assert sum(c.msgcount for c in reader.connections) == 451
    times = [t for _, t, _ in read_messages(bag)]
    assert np.all(np.diff(times) >= 0)

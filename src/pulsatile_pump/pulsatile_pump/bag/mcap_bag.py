"""rosbag2 directories with MCAP storage, written crash-tolerantly, without rclpy.

Why not the rosbags Writer: its MCAP storage buffers 1 MiB chunks in memory (about 20 s of
this rig's data) and never flushes before close, so a SIGKILL loses them. Here the `mcap`
writer closes a chunk at `chunk_size_bytes` or whenever `flush()` is called (the recorder
calls it on a timer), and writes it to the file at once: a killed recorder loses at most the
last flush period. The message definitions (ros2msg, with dependencies) and RIHS01 type
hashes come from the rosbags type store, so Foxglove and `ros2 bag` decode the bag.

`metadata.yaml` is rosbag2's version 9 format (Jazzy); it is written at open (so even a killed
recording is a bag directory), at each new file and with the counts at close. `recover()`
rebuilds readable files and metadata from a killed recording.

What rosbag2 Jazzy's MCAP storage also writes, and so does this writer:
- each channel's metadata holds `offered_qos_profiles` (YAML) and `topic_type_hash` (RIHS01),
- each file ends with a metadata record `rosbag2` {serialized_metadata: the bag's metadata as
  YAML (without the `rosbag2_bagfile_information` key), ROS_DISTRO}, so a file read without
  metadata.yaml keeps its version and custom_data (`bag_info_from_mcap`),
- split files: `max_bagfile_duration_s` / `max_bagfile_size_bytes` mean what rosbag2's
  options do: before a message is written, a new file `<bag>_<n>.mcap` starts when the current
  one already spans more than the duration (by log time) or holds more than the size (bytes on
  disk). Each file repeats the schemas, channels and metadata records; metadata.yaml lists them
  all (relative_file_paths, files). The writer's memory is that of one file's index.
"""

from __future__ import annotations

import heapq
import os
import re
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from mcap.reader import make_reader
from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer
from rosbags.typesys import Stores, get_typestore

from .interface_types import register_interfaces

_TYPESTORE = register_interfaces(get_typestore(Stores.ROS2_JAZZY))
_INFINITE = {"sec": 9223372036, "nsec": 854775807}
_ZERO = {"sec": 0, "nsec": 0}
ROSBAG2_RECORD = "rosbag2"
"""Name of the MCAP metadata record rosbag2 writes with the bag's serialized metadata."""
ROS_DISTRO = "jazzy"


def message_definition(msgtype: str) -> tuple[str, str]:
    """(ros2msg text with dependencies, RIHS01 hash) of e.g. 'std_msgs/msg/Float64MultiArray'."""
    text, _ = _TYPESTORE.generate_msgdef(msgtype, ros_version=2)
    return text, _TYPESTORE.hash_rihs01(msgtype)


def channel_metadata(qos: dict[str, Any], type_hash: str) -> dict[str, str]:
    """An MCAP channel's metadata as rosbag2 Jazzy writes it."""
    return {"offered_qos_profiles": yaml.safe_dump([qos], sort_keys=False), "topic_type_hash": type_hash}


def qos_profile_dict(reliable: bool, transient_local: bool, depth: int) -> dict[str, Any]:
    """One offered QoS profile in rosbag2's v9 form."""
    return {
        "history": "keep_last",
        "depth": int(depth),
        "reliability": "reliable" if reliable else "best_effort",
        "durability": "transient_local" if transient_local else "volatile",
        "deadline": dict(_INFINITE),
        "lifespan": dict(_INFINITE),
        "liveliness": "automatic",
        "liveliness_lease_duration": dict(_INFINITE),
        "avoid_ros_namespace_conventions": False,
    }


@dataclass
class TopicInfo:
    """A recorded topic: absolute name, ROS type, QoS, channel id and message count."""

    name: str
    msgtype: str
    qos: dict[str, Any]
    channel_id: int = 0
    type_hash: str = ""
    count: int = 0


@dataclass
class FileInfo:
    """One file of a bag: name, first and last log time (ns), messages."""

    path: str
    start_ns: int | None = None
    end_ns: int = 0
    count: int = 0

    def add(self, log_time_ns: int) -> None:
        self.start_ns = log_time_ns if self.start_ns is None else min(self.start_ns, log_time_ns)
        self.end_ns = max(self.end_ns, log_time_ns)
        self.count += 1


@dataclass
class BagWriter:
    """A rosbag2 directory of MCAP files (split by duration and size); messages are raw CDR."""

    directory: Path
    chunk_size_bytes: int = 32768
    compression: str = "zstd"
    custom_data: dict[str, str] = field(default_factory=dict)
    max_bagfile_duration_s: float = 0.0
    """A new file starts when the current one spans more than this (log time, s); 0 = never."""
    max_bagfile_size_bytes: int = 0
    """A new file starts when the current one holds more than this (bytes); 0 = never."""

    def __post_init__(self) -> None:
        self.directory = Path(self.directory)
        if self.directory.exists() and any(self.directory.iterdir()):
            raise FileExistsError(f"bag directory {self.directory} exists and is not empty")
        self.directory.mkdir(parents=True, exist_ok=True)
        self.topics: dict[str, TopicInfo] = {}
        self.files: list[FileInfo] = []
        self._records: dict[str, dict[str, str]] = {}
        self.start_ns: int | None = None
        self.end_ns = 0
        self.closed = False
        self._open_file()

    # -- files --------------------------------------------------------------------------------

    @property
    def file_name(self) -> str:
        """The file being written."""
        return self.files[-1].path

    def _open_file(self) -> None:
        self.files.append(FileInfo(f"{self.directory.name}_{len(self.files)}.mcap"))
        self._stream = (self.directory / self.file_name).open("wb")
        kind = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}
        self._writer = Writer(
            self._stream, chunk_size=self.chunk_size_bytes, compression=kind[self.compression]
        )
        self._writer.start(profile="ros2", library=f"pulsatile_pump {_version()}")
        self._schemas: dict[str, int] = {}
        for info in self.topics.values():
            info.channel_id = self._register(info)
        for name, data in self._records.items():
            self._writer.add_metadata(name, data)
        self._write_metadata()

    def _register(self, info: TopicInfo) -> int:
        if info.msgtype not in self._schemas:
            text, _ = message_definition(info.msgtype)
            self._schemas[info.msgtype] = self._writer.register_schema(info.msgtype, "ros2msg", text.encode())
        return self._writer.register_channel(
            info.name, "cdr", self._schemas[info.msgtype], channel_metadata(info.qos, info.type_hash)
        )

    def _finish_file(self) -> None:
        """The file's rosbag2 record (the bag so far), summary and footer."""
        self._writer.add_metadata(
            ROSBAG2_RECORD,
            {"serialized_metadata": yaml.safe_dump(self._info(), sort_keys=False), "ROS_DISTRO": ROS_DISTRO},
        )
        self._writer.finish()
        self._stream.close()

    def _should_split(self, log_time_ns: int) -> bool:
        current = self.files[-1]
        if current.start_ns is None:
            return False
        too_long = self.max_bagfile_duration_s > 0 and (
            log_time_ns - current.start_ns > self.max_bagfile_duration_s * 1e9
        )
        too_big = self.max_bagfile_size_bytes > 0 and self._stream.tell() > self.max_bagfile_size_bytes
        return too_long or too_big

    def split(self) -> None:
        """Finish the current file and go on in a new one."""
        self._finish_file()
        self._open_file()

    # -- writing ------------------------------------------------------------------------------

    def add_topic(self, name: str, msgtype: str, qos: dict[str, Any], type_hash: str = "") -> TopicInfo:
        """Register a topic (once); returns its info. type_hash: RIHS01 of the type as the
        middleware reports it (rclpy endpoint info); empty = computed from the definition."""
        if name in self.topics:
            return self.topics[name]
        info = TopicInfo(name, msgtype, qos, 0, type_hash or message_definition(msgtype)[1])
        info.channel_id = self._register(info)
        self.topics[name] = info
        self._write_metadata()
        return info

    def write(self, topic: TopicInfo, log_time_ns: int, data: bytes) -> None:
        """Append one serialized message (into a new file first when the current one is full)."""
        if self._should_split(log_time_ns):
            self.split()
        self._writer.add_message(topic.channel_id, log_time_ns, bytes(data), log_time_ns, topic.count)
        topic.count += 1
        self.files[-1].add(log_time_ns)
        self.start_ns = log_time_ns if self.start_ns is None else min(self.start_ns, log_time_ns)
        self.end_ns = max(self.end_ns, log_time_ns)

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """A named MCAP metadata record (run parameters, software version), in every file."""
        self._records[name] = {k: str(v) for k, v in data.items()}
        self._writer.add_metadata(name, self._records[name])

    def flush(self) -> None:
        """Close the open chunk and hand it to the OS (survives the process being killed)."""
        self._writer.flush()

    def close(self) -> None:
        """Write the last file's summary and the final metadata.yaml."""
        if self.closed:
            return
        self.closed = True
        self._finish_file()
        self._write_metadata()

    @property
    def message_count(self) -> int:
        return sum(t.count for t in self.topics.values())

    def _info(self) -> dict[str, Any]:
        return bag_info(list(self.topics.values()), self.files, self.custom_data)

    def _write_metadata(self) -> None:
        write_metadata_info(self.directory, self._info())


def bag_info(
    topics: list[TopicInfo], files: list[FileInfo], custom_data: dict[str, str] | None = None
) -> dict[str, Any]:
    """rosbag2 version 9 bag information (the body of metadata.yaml) of these topics and files."""
    starts = [f.start_ns for f in files if f.start_ns is not None]
    start_ns = min(starts) if starts else 0
    end_ns = max([f.end_ns for f in files] or [0])
    return {
        "version": 9,
        "storage_identifier": "mcap",
        "duration": {"nanoseconds": max(0, end_ns - start_ns)},
        "starting_time": {"nanoseconds_since_epoch": start_ns},
        "message_count": sum(t.count for t in topics),
        "topics_with_message_count": [
            {
                "topic_metadata": {
                    "name": t.name,
                    "type": t.msgtype,
                    "serialization_format": "cdr",
                    "offered_qos_profiles": [t.qos] if t.qos else [],
                    "type_description_hash": t.type_hash,
                },
                "message_count": t.count,
            }
            for t in topics
        ],
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": [f.path for f in files],
        "files": [
            {
                "path": f.path,
                "starting_time": {"nanoseconds_since_epoch": f.start_ns or 0},
                "duration": {"nanoseconds": max(0, f.end_ns - (f.start_ns or 0))},
                "message_count": f.count,
            }
            for f in files
        ],
        "custom_data": dict(custom_data or {}),
        "ros_distro": ROS_DISTRO,
    }


def write_metadata_info(directory: Path, info: dict[str, Any]) -> Path:
    """metadata.yaml from bag information, written atomically."""
    path = Path(directory) / "metadata.yaml"
    tmp = path.with_suffix(".yaml.tmp")
    tmp.write_text(yaml.safe_dump({"rosbag2_bagfile_information": info}, sort_keys=False))
    os.replace(tmp, path)
    return path


def bag_files(directory: str | Path) -> list[Path]:
    """The MCAP files of a bag in order: metadata.yaml's list, then files it does not name yet
    (a recording killed right after it began a new file), by their split index."""
    directory = Path(directory)
    listed: list[str] = []
    meta = directory / "metadata.yaml"
    if meta.exists():
        info = yaml.safe_load(meta.read_text()).get("rosbag2_bagfile_information", {})
        listed = [Path(p).name for p in info.get("relative_file_paths") or []]

    def index(path: Path) -> tuple[int, str]:
        found = re.search(r"_(\d+)\.mcap$", path.name)
        return (int(found.group(1)) if found else -1, path.name)

    extra = sorted((p for p in directory.glob("*.mcap") if p.name not in listed), key=index)
    return [directory / name for name in listed if (directory / name).exists()] + extra


def read_info(directory: str | Path) -> dict[str, Any]:
    """The bag information of metadata.yaml, else from the MCAP files' `rosbag2` record."""
    directory = Path(directory)
    meta = directory / "metadata.yaml"
    if meta.exists():
        return yaml.safe_load(meta.read_text())["rosbag2_bagfile_information"]
    for path in reversed(bag_files(directory)):
        info = bag_info_from_mcap(path)
        if info is not None:
            return info
    raise FileNotFoundError(f"{directory}: no metadata.yaml and no MCAP file with a `rosbag2` record")


def bag_info_from_mcap(path: str | Path) -> dict[str, Any] | None:
    """The bag information an MCAP file carries in its `rosbag2` metadata record (None: none)."""
    with Path(path).open("rb") as handle:
        try:
            for record in make_reader(handle).iter_metadata():
                if record.name == ROSBAG2_RECORD and "serialized_metadata" in record.metadata:
                    return yaml.safe_load(record.metadata["serialized_metadata"])
        except Exception:  # a file cut short has no summary: its records are read in order
            handle.seek(0)
            return _salvage(handle).rosbag2_info
    return None


@dataclass
class _Salvaged:
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    messages: list[Message] = field(default_factory=list)
    records: list[Metadata] = field(default_factory=list)

    @property
    def rosbag2_info(self) -> dict[str, Any] | None:
        for record in self.records:
            if record.name == ROSBAG2_RECORD and "serialized_metadata" in record.metadata:
                return yaml.safe_load(record.metadata["serialized_metadata"])
        return None


def _salvage(handle) -> _Salvaged:
    """Every complete record of an MCAP file, up to where a crash cut it."""
    found = _Salvaged()
    try:
        for record in StreamReader(handle, skip_magic=False, record_size_limit=1 << 30).records:
            if isinstance(record, Schema):
                found.schemas[record.id] = record
            elif isinstance(record, Channel):
                found.channels[record.id] = record
            elif isinstance(record, Message):
                found.messages.append(record)
            elif isinstance(record, Metadata):
                found.records.append(record)
    except Exception:
        pass
    return found


def _is_complete(path: Path) -> bool:
    """Has the file its summary and footer (a clean finish)?"""
    try:
        with path.open("rb") as handle:
            return make_reader(handle).get_summary() is not None
    except Exception:
        return False


def recover(directory: str | Path) -> int:
    """Make a killed recording readable: keep every complete record, rewrite files and metadata.

    Files finished before the kill (every file but the last of a split bag) are kept as they
    are; the file being written is rebuilt from its complete chunks, with its metadata records
    (`pulsatile_pump`) and a new `rosbag2` record. Returns the number of messages in the bag.
    The partial last chunk (at most one flush period) is what a SIGKILL loses.
    """
    directory = Path(directory)
    known = read_info(directory)
    listed = known.get("topics_with_message_count") or []
    by_name = {t["topic_metadata"]["name"]: t["topic_metadata"] for t in listed}
    topics: dict[str, TopicInfo] = {}
    files: list[FileInfo] = []
    rebuilt: list[tuple[Path, _Salvaged]] = []
    for path in bag_files(directory):
        if _is_complete(path):  # finished before the kill: counted from its summary, kept as it is
            files.append(_count_complete(path, topics, by_name))
            continue
        with path.open("rb") as handle:
            found = _salvage(handle)
        file_info = FileInfo(path.name)
        for message in found.messages:
            channel = found.channels.get(message.channel_id)
            if channel is None:
                continue
            info = topics.get(channel.topic)
            if info is None:
                info = topics[channel.topic] = _topic(channel, found.schemas[channel.schema_id].name, by_name)
            info.count += 1
            file_info.add(message.log_time)
        files.append(file_info)
        rebuilt.append((path, found))
    info = bag_info(list(topics.values()), files, known.get("custom_data") or {})
    for path, found in rebuilt:
        _rewrite(path, found, info)
    write_metadata_info(directory, info)
    return sum(f.count for f in files)


def _topic(channel: Channel, schema_name: str, by_name: dict[str, dict[str, Any]]) -> TopicInfo:
    """A recovered topic: QoS and hash from metadata.yaml, else from the channel's metadata."""
    meta = by_name.get(channel.topic, {})
    qos_list = meta.get("offered_qos_profiles") or yaml.safe_load(
        channel.metadata.get("offered_qos_profiles", "[]")
    )
    type_hash = meta.get("type_description_hash") or channel.metadata.get("topic_type_hash", "")
    return TopicInfo(channel.topic, schema_name, (qos_list or [{}])[0], 0, type_hash)


def _count_complete(path: Path, topics: dict[str, TopicInfo], by_name: dict[str, dict[str, Any]]) -> FileInfo:
    """A finished file's counts and times from its summary (nothing is read or rewritten)."""
    with path.open("rb") as handle:
        summary = make_reader(handle).get_summary()
    stats = summary.statistics
    info = FileInfo(path.name)
    for channel in summary.channels.values():
        schema = summary.schemas.get(channel.schema_id)
        topic = topics.get(channel.topic)
        if topic is None:
            topic = topics[channel.topic] = _topic(channel, schema.name if schema else "", by_name)
        topic.count += stats.channel_message_counts.get(channel.id, 0) if stats else 0
    if stats is not None and stats.message_count:
        info.start_ns, info.end_ns = stats.message_start_time, stats.message_end_time
        info.count = stats.message_count
    return info


def _rewrite(path: Path, found: _Salvaged, info: dict[str, Any]) -> None:
    broken = path.with_suffix(".mcap.broken")
    os.replace(path, broken)
    with path.open("wb") as stream:
        writer = Writer(stream, compression=CompressionType.ZSTD)
        writer.start(profile="ros2", library=f"pulsatile_pump {_version()} recover")
        schema_ids = {
            sid: writer.register_schema(s.name, s.encoding, s.data) for sid, s in found.schemas.items()
        }
        channel_ids = {
            cid: writer.register_channel(c.topic, c.message_encoding, schema_ids[c.schema_id], c.metadata)
            for cid, c in found.channels.items()
        }
        for message in found.messages:
            if message.channel_id in channel_ids:
                writer.add_message(
                    channel_ids[message.channel_id],
                    message.log_time,
                    message.data,
                    message.publish_time,
                    message.sequence,
                )
        for record in found.records:
            if record.name != ROSBAG2_RECORD:
                writer.add_metadata(record.name, record.metadata)
        writer.add_metadata(
            ROSBAG2_RECORD,
            {"serialized_metadata": yaml.safe_dump(info, sort_keys=False), "ROS_DISTRO": ROS_DISTRO},
        )
        writer.finish()
    broken.unlink()


def read_messages(directory: str | Path, topic: str | None = None):
    """(topic, log_time_ns, raw CDR bytes) of a finished bag, every file, in log-time order."""
    handles = [path.open("rb") for path in bag_files(directory)]
    try:
        streams = [
            ((m.log_time, n, c.topic, m.data) for _s, c, m in make_reader(h).iter_messages(
                topics=[topic] if topic else None))
            for n, h in enumerate(handles)
        ]
        for log_time, _n, name, data in heapq.merge(*streams):
            yield name, log_time, data
    finally:
        for handle in handles:
            handle.close()


def default_bag_name(prefix: str = "run") -> str:
    """run_YYYYmmdd_HHMMSS (UTC), the directory name of a new recording."""
    return time.strftime(f"{prefix}_%Y%m%d_%H%M%S", time.gmtime())


def _version() -> str:
    try:
        from importlib.metadata import version

        return version("pulsatile_pump")
    except Exception:
        return "0.1.0"


def main(argv: list[str] | None = None) -> int:
    """`python -m pulsatile_pump.bag.mcap_bag recover BAG`: make a killed recording readable."""
    import argparse

    parser = argparse.ArgumentParser(prog="python -m pulsatile_pump.bag.mcap_bag")
    parser.add_argument("command", choices=("recover",))
    parser.add_argument("bag", help="rosbag2 directory written by bag_recorder")
    args = parser.parse_args(argv)
    kept = recover(args.bag)
    print(f"{args.bag}: {kept} messages kept, index and metadata.yaml rewritten")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Read a recorded run from a rosbag2 bag (MCAP or sqlite3) by the topic contract alone.

MCAP bags are read with the `mcap` reader one chunk at a time (a split bag: every file, merged
by log time), others with rosbags' AnyReader; messages are decoded with the rosbags ROS 2
Jazzy typestore. Nothing from the nodes is imported, only the rosbag2 layout helpers of
pulsatile_pump.bag (file order, the `rosbag2` metadata record). A bag cut short by a crash
(an MCAP file without its summary and footer, a directory without metadata.yaml) is read record
by record with the `mcap` stream reader up to its last complete chunk, and the record says so;
its custom data then comes from the files' `rosbag2` record.
"""

from __future__ import annotations

import heapq
import itertools
import json
import struct
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Message, Schema
from mcap.stream_reader import StreamReader, get_chunk_data_stream
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.rosbag2 import ReaderError
from rosbags.typesys import Stores, get_typestore

from ..bag.interface_types import register_definition, register_interfaces
from ..bag.mcap_bag import bag_files, bag_info_from_mcap
from ..core.metrics import PERIOD_METRIC_FIELDS
from ..core.model import PumpModel
from ..core.yaml_io import flatten
from . import bag_format as bf

ProgressCallback = Callable[[float], None]
"""Called with the fraction read (0..1) while a bag is read."""


class BagFormatError(ValueError):
    """The bag is not a run of this project, or lacks a topic the analysis needs (names it)."""


@dataclass(frozen=True)
class Stamped:
    """A value with the bag (receive) time it was recorded at, ns since the epoch."""

    log_time_ns: int
    value: Any


@dataclass(frozen=True)
class PeriodStart:
    """A period-start event: index and start time on the rig clock (s)."""

    index: int
    start_time_s: float
    log_time_ns: int


def bag_name(path: Path) -> str:
    """A bag's name for reports: the directory's name, or the .mcap file's stem."""
    return path.stem if path.is_file() else path.name


@dataclass
class RunRecord:
    """Everything the analysis uses from one bag, flow in l/min, duty as a fraction."""

    path: Path
    namespace: str
    topics: dict[str, str]
    flow_t_s: np.ndarray
    flow_lpm: np.ndarray
    duty_t_s: np.ndarray
    duty: np.ndarray
    period_starts: list[PeriodStart] = field(default_factory=list)
    references_lpm: list[Stamped] = field(default_factory=list)
    feedforward_tables: list[Stamped] = field(default_factory=list)
    duty_tables: list[Stamped] = field(default_factory=list)
    duty_offsets: list[Stamped] = field(default_factory=list)
    period_metrics: list[Stamped] = field(default_factory=list)
    models: list[Stamped] = field(default_factory=list)
    status: list[Stamped] = field(default_factory=list)
    parameters: dict[str, Any] = field(default_factory=dict)
    custom_data: dict[str, str] = field(default_factory=dict)
    controller_states: list[Stamped] = field(default_factory=list)
    pressure: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    """Pressure channel -> (rig time s, Pa): FluidPressure stamps mapped to the rig clock."""
    rig_clock_epoch_ns: int | None = None
    """ROS time (ns) of rig time 0: a typed flow block's header stamp less its rig_time_s;
    None for a bag in the std_msgs layout (no ROS stamps in its messages)."""
    truncated: bool = False
    notes: list[str] = field(default_factory=list)

    @property
    def kind(self) -> str:
        """'periodic' (period events and a reference) or 'identification'."""
        return "periodic" if self.period_starts and self.references_lpm else "identification"

    @property
    def name(self) -> str:
        """Bag name for reports (directory or file stem)."""
        return bag_name(self.path)

    @property
    def flow_rate_hz(self) -> float:
        """Flow sample rate from the recorded sample times (Hz), to 9 significant digits.

        Rounded so that float noise in the time stamps does not move the 10 Hz filter design.
        """
        if self.flow_t_s.size < 2:
            raise BagFormatError(f"{self.path}: fewer than 2 flow samples")
        return float(f"{1.0 / np.median(np.diff(self.flow_t_s)):.9g}")

    def model(self) -> PumpModel | None:
        """The controller's model: the last one on `model`, else a model file stored in the bag."""
        texts = [s.value for s in reversed(self.models)]
        stored = self.custom_data.items()
        texts += [text for key, text in stored if key.startswith("file:") and "model" in key]
        for text in texts:
            model = parse_model_yaml(text)
            if model is not None:
                return model
        return None

    def controller(self) -> str:
        """The controller that ran: from the supervisor's own status reports, else the files."""
        for stamped in reversed(self.status):
            value = stamped.value
            supervisor = isinstance(value, dict) and value.get("node") == "run_to_run_supervisor"
            if supervisor and "controller" in value:
                return str(value["controller"])
        return str(self.parameter("controller", "not recorded"))

    def parameter(self, name: str, default: Any = None) -> Any:
        """A run parameter by name, also when stored under a node (`node.name`)."""
        if name in self.parameters:
            return self.parameters[name]
        for key, value in self.parameters.items():
            if str(key).endswith(f".{name}"):
                return value
        return default

    def latest_before(self, series: list[Stamped], log_time_ns: int) -> Any:
        """The value in force at log_time_ns (the last one recorded up to then, else the first)."""
        if not series:
            return None
        chosen = series[0].value
        for stamped in series:
            if stamped.log_time_ns <= log_time_ns:
                chosen = stamped.value
            else:
                break
        return chosen


def parse_model_yaml(text: str) -> PumpModel | None:
    """A PumpModel from ROS 2 parameters YAML (prefix model., plant. or none); None if not one."""
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError:
        return None
    if not isinstance(data, dict):
        return None
    sections = [v["ros__parameters"] for v in data.values() if isinstance(v, dict) and "ros__parameters" in v]
    params = flatten(sections[0]) if sections else flatten(data)
    for prefix in ("model.", "plant.", ""):
        if f"{prefix}numerator" in params:
            try:
                return PumpModel.from_parameters(params, prefix)
            except ValueError:
                return None
    return None


# -- raw message sources ------------------------------------------------------------------


@dataclass(frozen=True)
class _RawMessage:
    topic: str
    msgtype: str
    log_time_ns: int
    data: bytes


class _Source:
    """Raw messages of a bag: topics (name -> type), counts, and an iterator with progress."""

    def __init__(self, topics: dict[str, str], counts: dict[str, int]):
        self.topics = topics
        self.counts = counts
        self.truncated = False
        self.notes: list[str] = []
        self.definitions: dict[str, str] = {}
        """Message type -> its ros2msg definition as the bag stores it (registered before decoding)."""

    def messages(self, wanted: set[str], progress: ProgressCallback | None) -> Iterator[_RawMessage]:
        raise NotImplementedError


class _AnyReaderSource(_Source):
    """A complete bag through rosbags' AnyReader."""

    def __init__(self, path: Path):
        self.reader = AnyReader([path], default_typestore=get_typestore(Stores.ROS2_JAZZY))
        self.reader.open()
        topics = {c.topic: c.msgtype for c in self.reader.connections}
        counts: dict[str, int] = {}
        for c in self.reader.connections:
            counts[c.topic] = counts.get(c.topic, 0) + c.msgcount
        super().__init__(topics, counts)
        for c in self.reader.connections:
            definition = getattr(getattr(c, "msgdef", None), "data", None)
            if isinstance(definition, str) and definition:
                self.definitions[c.msgtype] = definition

    def messages(self, wanted: set[str], progress: ProgressCallback | None) -> Iterator[_RawMessage]:
        connections = [c for c in self.reader.connections if c.topic in wanted]
        total = max(sum(c.msgcount for c in connections), 1)
        step = max(total // 100, 1)  # a report per percent
        try:
            for done, (conn, timestamp, raw) in enumerate(self.reader.messages(connections=connections), 1):
                if progress is not None and done % step == 0:
                    progress(done / total)
                yield _RawMessage(conn.topic, conn.msgtype, timestamp, bytes(raw))
        finally:
            self.reader.close()


class _McapSource(_Source):
    """A complete MCAP bag (every file) through the `mcap` reader, one chunk at a time.

    rosbags' reader indexes every message of a file when it opens it (about 170 bytes each:
    600 MB for a day of this rig); the `mcap` reader keeps only the chunk index.
    """

    def __init__(self, files: list[Path]):
        self.files = files
        topics: dict[str, str] = {}
        counts: dict[str, int] = {}
        spans: list[tuple[int, int]] = []
        definitions: dict[str, str] = {}
        for path in files:
            with path.open("rb") as handle:
                summary = make_reader(handle).get_summary()
            if summary is None:
                raise ValueError(f"{path.name} has no summary (the recording did not close)")
            if summary.statistics is not None and summary.statistics.message_count:
                spans.append((summary.statistics.message_start_time, summary.statistics.message_end_time))
            for channel in summary.channels.values():
                schema = summary.schemas.get(channel.schema_id)
                topics[channel.topic] = schema.name if schema is not None else ""
                if schema is not None and schema.encoding == "ros2msg":
                    definitions[schema.name] = schema.data.decode()
                per_channel = summary.statistics.channel_message_counts if summary.statistics else {}
                counts[channel.topic] = counts.get(channel.topic, 0) + per_channel.get(channel.id, 0)
        super().__init__(topics, counts)
        self.definitions = definitions
        # split files follow one another in time: read them one after the other (one index in
        # memory); files that overlap (written by hand) are merged by log time
        self.sequential = all(a[1] <= b[0] for a, b in itertools.pairwise(spans))

    def messages(self, wanted: set[str], progress: ProgressCallback | None) -> Iterator[_RawMessage]:
        total = max(sum(n for t, n in self.counts.items() if t in wanted), 1)
        step = max(total // 100, 1)
        streams = [self._file_messages(path, n, wanted) for n, path in enumerate(self.files)]
        merged = itertools.chain(*streams) if self.sequential else heapq.merge(*streams)
        for done, (log_time, _n, topic, data) in enumerate(merged, 1):
            if progress is not None and done % step == 0:
                progress(min(done / total, 1.0))
            yield _RawMessage(topic, self.topics[topic], log_time, data)

    @staticmethod
    def _file_messages(path: Path, number: int, wanted: set[str]) -> Iterator[tuple[int, int, str, bytes]]:
        with path.open("rb") as handle:
            reader = make_reader(handle)
            if not reader.get_header().library.startswith("pulsatile_pump"):
                for _schema, channel, message in reader.iter_messages(topics=wanted):
                    yield message.log_time, number, channel.topic, message.data
                return
            # pulsatile_pump's writer stamps each message with the recorder's clock as it writes
            # it: file order is log-time order. Chunk after chunk then, one in memory (the mcap
            # reader sorts every message through a heap, or unsorted decompresses all chunks first)
            summary = reader.get_summary()
            topics = {cid: c.topic for cid, c in summary.channels.items() if c.topic in wanted}
            for index in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
                handle.seek(index.chunk_start_offset + 1 + 8)  # past the opcode and the record length
                records, length = get_chunk_data_stream(Chunk.read(ReadDataStream(handle)))
                yield from _chunk_messages(records.read(length), number, topics)


MESSAGE_OPCODE = 0x05
_MESSAGE_HEAD = struct.Struct("<BQHIQQ")
"""An MCAP message record's head: opcode, record length, channel id, sequence, log and publish time."""


def _chunk_messages(
    records: bytes, number: int, topics: dict[int, str]
) -> Iterator[tuple[int, int, str, bytes]]:
    """The wanted messages of a decompressed chunk, in file order (struct, no record objects)."""
    pos, end = 0, len(records)
    while pos < end:
        opcode, length = records[pos], int.from_bytes(records[pos + 1 : pos + 9], "little")
        if opcode == MESSAGE_OPCODE:
            _, _, channel, _, log_time, _ = _MESSAGE_HEAD.unpack_from(records, pos)
            if channel in topics:
                yield log_time, number, topics[channel], records[pos + 31 : pos + 9 + length]
        pos += 9 + length


REORDER_WINDOW_NS = 1_000_000_000
"""How far (log time) a message may come after a later-stamped one in a file: writers write a
message about when it is stamped (the recorder in log-time order; a generator may put a table
a few ms before the metrics it wrote first). A bag read record by record is put back in
log-time order through a heap of this window, not by holding it whole."""


class _SalvageSource(_Source):
    """MCAP files read record by record; stops cleanly at a record cut short by a crash.

    Two passes, neither holding the messages: the first finds the topics, counts and where each
    file is cut; the second yields the messages (each file in log-time order within
    REORDER_WINDOW_NS, the files merged by log time)."""

    def __init__(self, files: list[Path], reason: str):
        self.files = files
        topics: dict[str, str] = {}
        counts: dict[str, int] = {}
        notes = [f"read record by record ({reason})"]
        definitions: dict[str, str] = {}
        truncated = False
        for path in files:
            kept, cut = 0, []
            for message in self._file_messages(path, None, topics, cut, definitions):
                counts[message.topic] = counts.get(message.topic, 0) + 1
                kept += 1
            if cut:
                truncated = True
                notes.append(f"{path.name} ends inside a record ({cut[0]}): kept the {kept} messages "
                             f"of its complete chunks, up to byte {cut[1]}")
        super().__init__(topics, counts)
        self.definitions = definitions
        self.truncated = truncated
        self.notes = notes

    @staticmethod
    def _file_messages(
        path: Path, wanted: set[str] | None, topics: dict[str, str], cut: list | None = None,
        definitions: dict[str, str] | None = None,
    ) -> Iterator[_RawMessage]:
        """The file's complete messages in file order; a cut fills `cut` with (error, byte),
        `definitions` gets each ros2msg schema's text (the bag's own types)."""
        schemas: dict[int, str] = {}
        channels: dict[int, tuple[str, str]] = {}
        with path.open("rb") as handle:
            reader = StreamReader(handle, record_size_limit=1 << 30)
            try:
                for record in reader.records:
                    if isinstance(record, Schema):
                        schemas[record.id] = record.name
                        if definitions is not None and record.encoding == "ros2msg":
                            definitions[record.name] = record.data.decode()
                    elif isinstance(record, Channel):
                        msgtype = schemas.get(record.schema_id, "")
                        channels[record.id] = (record.topic, msgtype)
                        topics[record.topic] = msgtype
                    elif isinstance(record, Message) and record.channel_id in channels:
                        topic, msgtype = channels[record.channel_id]
                        if wanted is None or topic in wanted:
                            yield _RawMessage(topic, msgtype, record.log_time, record.data)
            except (McapError, struct.error, EOFError, ValueError) as exc:
                if cut is not None:
                    cut[:] = [type(exc).__name__, handle.tell()]

    def messages(self, wanted: set[str], progress: ProgressCallback | None) -> Iterator[_RawMessage]:
        total = max(sum(n for t, n in self.counts.items() if t in wanted), 1)
        step = max(total // 100, 1)
        streams = [_in_log_order(self._file_messages(p, wanted, {})) for p in self.files]
        merged = heapq.merge(*streams, key=lambda m: m.log_time_ns)
        for done, message in enumerate(merged, 1):
            if progress is not None and done % step == 0:
                progress(min(done / total, 1.0))
            yield message


def _in_log_order(
    messages: Iterator[_RawMessage], window_ns: int = REORDER_WINDOW_NS
) -> Iterator[_RawMessage]:
    """Messages sorted by log time (stable), holding those of the last window_ns only."""
    heap: list[tuple[int, int, _RawMessage]] = []
    newest = None
    for number, message in enumerate(messages):
        heapq.heappush(heap, (message.log_time_ns, number, message))
        newest = message.log_time_ns if newest is None else max(newest, message.log_time_ns)
        while heap[0][0] < newest - window_ns:
            yield heapq.heappop(heap)[2]
    while heap:
        yield heapq.heappop(heap)[2]


def _open_source(path: Path) -> _Source:
    if not path.exists():
        raise BagFormatError(f"{path}: no such bag (a rosbag2 directory or an .mcap file)")
    mcap_files = bag_files(path) if path.is_dir() else ([path] if path.suffix == ".mcap" else [])
    if path.is_dir() and not (path / "metadata.yaml").exists():
        if not mcap_files:
            raise BagFormatError(f"{path}: not a rosbag2 bag (no metadata.yaml and no .mcap file)")
        return _SalvageSource(mcap_files, "no metadata.yaml: the recording did not close")
    if mcap_files and (path.is_file() or _storage(path) == "mcap"):
        try:
            return _McapSource(mcap_files)
        except (McapError, ValueError, struct.error, EOFError):
            pass  # not closed cleanly: rosbags, else record by record
    try:
        return _AnyReaderSource(path)
    except (ReaderError, AnyReaderError, FileNotFoundError, KeyError, ValueError) as exc:
        if mcap_files:
            return _SalvageSource(mcap_files, f"rosbags could not open it: {exc}")
        raise BagFormatError(f"{path}: not a readable rosbag2 bag ({exc})") from exc


def _storage(path: Path) -> str:
    """metadata.yaml's storage_identifier ('mcap', 'sqlite3'; '' when unreadable)."""
    try:
        info = yaml.safe_load((path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
        return str(info.get("storage_identifier", ""))
    except (OSError, yaml.YAMLError, KeyError, TypeError):
        return ""


# -- decoding -----------------------------------------------------------------------------


def _split_topic(topic: str) -> tuple[str, str]:
    """('/pump1/flow') -> ('pump1', 'flow')."""
    namespace, _, name = topic.strip("/").rpartition("/")
    return namespace, name


def _choose_namespace(topics: dict[str, str], path: Path, namespace: str | None) -> str:
    flows = sorted({_split_topic(t)[0] for t in topics if _split_topic(t)[1] == bf.FLOW})
    if namespace is not None:
        namespace = namespace.strip("/")
        if namespace not in flows:
            raise BagFormatError(
                f"{path}: no `flow` topic in namespace '{namespace}'; namespaces with one: {flows or 'none'}"
            )
        return namespace
    if not flows:
        found = ", ".join(f"{t} ({ty})" for t, ty in sorted(topics.items())) or "no topics at all"
        raise BagFormatError(
            f"{path}: not a pulsatile_pump run: it has no `flow` topic ({bf.FLOAT64_MULTI_ARRAY}, "
            f"docs/INTERFACE.md). Topics found: {found}"
        )
    if len(flows) > 1:
        raise BagFormatError(f"{path}: several rigs recorded ({flows}); choose one with --namespace")
    return flows[0]


def _sample_block(msg: Any, topic: str, number: int) -> tuple[np.ndarray, np.ndarray]:
    dims = msg.layout.dim
    data = np.asarray(msg.data, dtype=float)
    if len(dims) != 2 or dims[0].size != 2:
        raise BagFormatError(
            f"`{topic}` message {number}: layout {[(d.label, d.size) for d in dims]} is not the "
            f"contract's [field=2 (time_s, value), sample=n]"
        )
    n = int(dims[1].size)
    if data.size != 2 * n:
        raise BagFormatError(
            f"`{topic}` message {number}: layout says {2 * n} values, message has {data.size}"
        )
    return data[:n], data[n:]


def _labelled(msg: Any) -> dict[str, float]:
    labels = msg.layout.dim[0].label.split(",") if msg.layout.dim else []
    values = np.asarray(msg.data, dtype=float).tolist()
    if len(labels) != len(values):
        raise BagFormatError(f"`period_metrics`: {len(labels)} labels for {len(values)} values")
    return dict(zip(labels, values, strict=True))


def pressure_series(
    stamped: Iterable[tuple[int, float]], epoch_ns: int | None
) -> tuple[np.ndarray, np.ndarray]:
    """(rig time s, Pa) of (stamp ns, Pa) pressure messages: stamps through the flow's mapping
    (RunRecord.rig_clock_epoch_ns); without one, seconds from the first stamp."""
    pairs = list(stamped)
    stamps = np.array([s for s, _ in pairs], dtype=np.int64)
    values = np.array([v for _, v in pairs], dtype=float)
    zero = epoch_ns if epoch_ns is not None else (int(stamps[0]) if stamps.size else 0)
    return _concatenate([(stamps - zero) / 1e9], [values])


def _concatenate(times: list[np.ndarray], values: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    if not times:
        return np.zeros(0), np.zeros(0)
    t = np.concatenate(times)
    v = np.concatenate(values)
    if t.size > 1 and np.any(np.diff(t) < 0):
        order = np.argsort(t, kind="stable")
        t, v = t[order], v[order]
    return t, v


def _custom_data(path: Path) -> dict[str, str]:
    """custom_data of a bag: metadata.yaml's, else the `rosbag2` record of its MCAP files."""
    meta = (path / "metadata.yaml") if path.is_dir() else path.with_name("metadata.yaml")
    try:
        if meta.exists():
            info = yaml.safe_load(meta.read_text()).get("rosbag2_bagfile_information", {})
        else:
            files = bag_files(path) if path.is_dir() else [path]
            info = next((i for i in map(bag_info_from_mcap, reversed(files)) if i), {})
    except (yaml.YAMLError, AttributeError, OSError):
        return {}
    custom = info.get("custom_data") or {}
    return {str(k): str(v) for k, v in custom.items()} if isinstance(custom, dict) else {}


def _parameters_from_custom_data(custom: dict[str, str]) -> dict[str, Any]:
    """The run's parameters: a YAML mapping under CUSTOM_DATA_PARAMETERS_KEY, and the parameter
    files a recorder stores as `file:<name>` (ROS 2 parameter files, flattened to node.name)."""
    params: dict[str, Any] = {}
    for key, text in custom.items():
        if key == bf.CUSTOM_DATA_PARAMETERS_KEY or key.startswith("file:"):
            try:
                loaded = yaml.safe_load(text)
            except yaml.YAMLError:
                continue
            if not isinstance(loaded, dict):
                continue
            if key == bf.CUSTOM_DATA_PARAMETERS_KEY:
                params.update(loaded)
                continue
            sections = {k: v for k, v in loaded.items() if isinstance(v, dict) and "ros__parameters" in v}
            if not sections:
                params[key] = loaded
            for section, body in sections.items():
                node = str(section).strip("/").split("/")[-1]
                prefix = "" if node in ("**", "*") else f"{node}."
                for name, value in flatten(body["ros__parameters"] or {}).items():
                    params.setdefault(f"{prefix}{name}", value)
        else:
            params[key] = text
    return params


@dataclass
class RunStream:
    """A bag opened for reading in log-time order: what is known before the messages (topics,
    namespace, custom data and the parameters stored in it) and the decoded messages one by one.

    `messages()` yields (relative topic, log time ns, value): `flow` (time s, l/min), and
    `duty_applied` (time s, duty) as arrays; `period_start` a PeriodStart; `reference` in
    l/min; tables as arrays; `duty_offset` a float; `period_metrics` a dict; `status` the
    parsed JSON; `model` the text; `parameters` a dict. A consumer keeps what it needs, so a
    days-long bag is read with the memory of the consumer, not of the bag.
    """

    record: RunRecord
    source: _Source
    wanted: dict[str, str]

    def messages(self, progress: ProgressCallback | None = None) -> Iterator[tuple[str, int, Any]]:
        typestore = register_interfaces(get_typestore(Stores.ROS2_JAZZY))
        for msgtype, definition in self.source.definitions.items():
            register_definition(typestore, msgtype, definition)
        counters: dict[str, int] = {}
        for raw in self.source.messages(set(self.wanted), progress):
            name = self.wanted[raw.topic]
            number = counters[name] = counters.get(name, 0) + 1
            if name in (bf.FLOW, bf.DUTY_APPLIED):
                if raw.msgtype == bf.FLOAT64_MULTI_ARRAY:
                    block = sample_block_from_cdr(raw.data)
                else:
                    block, stamp_ns = typed_block_from_cdr(raw.data)
                    if block is not None and name == bf.FLOW and self.record.rig_clock_epoch_ns is None:
                        self.record.rig_clock_epoch_ns = stamp_ns - round(float(block[0][0]) * 1e9)
                if block is not None:
                    flow = name == bf.FLOW
                    yield name, raw.log_time_ns, (block[0], block[1] * bf.LPM_PER_M3S) if flow else block
                    continue
            value = _decode(name, typestore.deserialize_cdr(raw.data, raw.msgtype), number, raw.log_time_ns)
            if value is not None:
                yield name, raw.log_time_ns, value
        if progress is not None:
            progress(1.0)


def sample_block_from_cdr(data: bytes) -> tuple[np.ndarray, np.ndarray] | None:
    """(time, value) of a contract sample block straight from its little-endian CDR bytes.

    A day holds 3.5 million blocks; the generic deserializer spends most of the reading time on
    them. The layout (std_msgs/Float64MultiArray: dims [label, size, stride], data_offset,
    float64 data aligned to 8 from the payload start) is read with struct and numpy; anything
    that is not exactly a [field=2, sample=n] block returns None and goes the generic way.
    """
    try:
        if data[:2] != b"\x00\x01":  # CDR little endian
            return None
        base, pos = 4, 4
        (dims,) = struct.unpack_from("<I", data, pos)
        pos += 4
        sizes = []
        for _ in range(dims):
            (length,) = struct.unpack_from("<I", data, pos)
            pos += 4 + length
            pos += -(pos - base) % 4
            size, _stride = struct.unpack_from("<II", data, pos)
            sizes.append(size)
            pos += 8
        pos += 4  # data_offset
        (count,) = struct.unpack_from("<I", data, pos)
        pos += 4
        pos += -(pos - base) % 8
        if dims != 2 or sizes[0] != 2 or count != 2 * sizes[1] or pos + 8 * count > len(data):
            return None
        values = np.frombuffer(data, dtype="<f8", count=count, offset=pos)
    except struct.error:
        return None
    n = sizes[1]
    return values[:n], values[n:]


def typed_block_from_cdr(data: bytes) -> tuple[tuple[np.ndarray, np.ndarray] | None, int]:
    """((rig time s, value), header stamp ns) of a FlowSamples / DutySamples block from its
    little-endian CDR bytes (Header, rig_time_s, sample_period_s, first_sample_index, float64[]),
    read with struct and numpy as sample_block_from_cdr; (None, 0) sends it the generic way."""
    try:
        if data[:2] != b"\x00\x01":
            return None, 0
        base = 4
        sec, nanosec, length = struct.unpack_from("<iII", data, base)
        pos = base + 12 + length
        pos += -(pos - base) % 8
        rig_time_s, period_s, _first = struct.unpack_from("<ddQ", data, pos)
        pos += 24
        (count,) = struct.unpack_from("<I", data, pos)
        pos += 4
        pos += -(pos - base) % 8
        if pos + 8 * count > len(data):
            return None, 0
        values = np.frombuffer(data, dtype="<f8", count=count, offset=pos)
    except struct.error:
        return None, 0
    return (rig_time_s + np.arange(count) * period_s, values), sec * 10**9 + nanosec


def _stamp_ns(msg: Any) -> int:
    return int(msg.header.stamp.sec) * 10**9 + int(msg.header.stamp.nanosec)


def _typed_metrics(msg: Any) -> dict[str, float]:
    return {name: float(getattr(msg, name)) for name in PERIOD_METRIC_FIELDS}


def _decode(name: str, msg: Any, number: int, stamp: int) -> Any:
    """One message's value by the contract (RunStream.messages), typed or in the std_msgs layout."""
    if name.startswith(bf.PRESSURE_PREFIX + "/"):
        return _stamp_ns(msg), float(msg.fluid_pressure)
    if name == bf.CONTROLLER_STATE:
        return {"controller": msg.controller, "update_mode": msg.update_mode,
                "periods_done": msg.periods_done, "periods_learned": msg.periods_learned,
                "periods_skipped": msg.periods_skipped, "offset_duty": msg.offset_duty,
                **dict(zip(msg.detail_names, np.asarray(msg.detail_values, float).tolist(), strict=True)),
                "model_match": int(msg.model_match), "model_advice": msg.model_advice}
    if hasattr(msg, "header"):
        return _decode_typed(name, msg, stamp)
    if name == bf.FLOW:
        t, q = _sample_block(msg, name, number)
        return t, q * bf.LPM_PER_M3S
    if name == bf.DUTY_APPLIED:
        return _sample_block(msg, name, number)
    if name == bf.PERIOD_START:
        data = np.asarray(msg.data, dtype=float)
        if data.size != 2:
            raise BagFormatError(f"`period_start` message {number}: {data.size} values, expected 2")
        return PeriodStart(round(data[0]), float(data[1]), stamp)
    if name == bf.REFERENCE:
        return np.asarray(msg.data, float) * bf.LPM_PER_M3S
    if name in (bf.FEEDFORWARD_TABLE, bf.DUTY_TABLE):
        return np.asarray(msg.data, float).copy()
    if name == bf.DUTY_OFFSET:
        return float(msg.data)
    if name == bf.PERIOD_METRICS:
        return _labelled(msg)
    if name == bf.MODEL:
        return msg.data
    if name == bf.STATUS:
        try:
            return json.loads(msg.data)
        except json.JSONDecodeError:
            return msg.data
    if name == bf.PARAMETERS:
        loaded = yaml.safe_load(msg.data)
        return loaded if isinstance(loaded, dict) else None
    return None


def _decode_typed(name: str, msg: Any, stamp: int) -> Any:
    """A pulsatile_pump_interfaces message's value, the same as its std_msgs layout's."""
    if name in (bf.FLOW, bf.DUTY_APPLIED):
        values = np.asarray(msg.flow_m3_per_s if name == bf.FLOW else msg.duty, dtype=float)
        t = msg.rig_time_s + np.arange(values.size) * msg.sample_period_s
        return (t, values * bf.LPM_PER_M3S) if name == bf.FLOW else (t, values)
    if name == bf.PERIOD_START:
        return PeriodStart(int(msg.period_index), float(msg.start_time_s), stamp)
    if name in (bf.FEEDFORWARD_TABLE, bf.DUTY_TABLE):
        return np.asarray(msg.duty, float).copy()
    if name == bf.PERIOD_METRICS:
        return _typed_metrics(msg)
    return None


def open_run(path: str | Path, namespace: str | None = None) -> RunStream:
    """Open a recorded run for reading; raises BagFormatError naming what is missing or malformed."""
    path = Path(path)
    source = _open_source(path)
    if source.truncated and not source.topics:
        raise BagFormatError(
            f"{path}: cut short before its first complete chunk (a crash early in the recording?): "
            f"nothing to analyse. {'; '.join(source.notes)}"
        )
    ns = _choose_namespace(source.topics, path, namespace)
    wanted: dict[str, str] = {}
    pressure_prefix = "/" + "/".join(filter(None, [ns, bf.PRESSURE_PREFIX])) + "/"
    for topic, msgtype in source.topics.items():
        if topic.startswith(pressure_prefix) and msgtype == bf.FLUID_PRESSURE:
            wanted[topic] = f"{bf.PRESSURE_PREFIX}/{topic[len(pressure_prefix):]}"
            continue
        topic_ns, name = _split_topic(topic)
        if topic_ns != ns or name not in bf.ACCEPTED_TYPES:
            continue
        if msgtype not in bf.ACCEPTED_TYPES[name]:
            raise BagFormatError(
                f"{path}: topic {topic} has type {msgtype}; the contract says one of "
                f"{bf.ACCEPTED_TYPES[name]}"
            )
        wanted[topic] = name
    present = set(wanted.values())
    if bf.PERIOD_START in present and bf.REFERENCE not in present:
        raise BagFormatError(f"{path}: has `period_start` but no `reference` topic: cannot compute errors")
    if bf.PERIOD_START not in present and bf.DUTY_APPLIED not in present:
        raise BagFormatError(
            f"{path}: neither a periodic run (missing `period_start` and `reference`) nor an "
            f"identification run (missing `duty_applied`); found: {sorted(present)}"
        )
    record = RunRecord(path, ns, {wanted[t]: source.topics[t] for t in wanted}, *(np.zeros(0),) * 4)
    record.custom_data = _custom_data(path)
    record.parameters.update(_parameters_from_custom_data(record.custom_data))
    record.truncated = source.truncated
    record.notes = list(source.notes)
    return RunStream(record, source, wanted)


_SERIES = {
    bf.REFERENCE: "references_lpm",
    bf.FEEDFORWARD_TABLE: "feedforward_tables",
    bf.DUTY_TABLE: "duty_tables",
    bf.DUTY_OFFSET: "duty_offsets",
    bf.PERIOD_METRICS: "period_metrics",
    bf.MODEL: "models",
    bf.STATUS: "status",
    bf.CONTROLLER_STATE: "controller_states",
}
"""Topics kept as time series of stamped values in a RunRecord (attribute names)."""


def read_run(
    path: str | Path, progress: ProgressCallback | None = None, namespace: str | None = None
) -> RunRecord:
    """Read a whole recorded run into memory (for a days-long one see analysis.run_stream)."""
    stream = open_run(path, namespace)
    record = stream.record
    stored = dict(record.parameters)
    record.parameters = {}
    samples: dict[str, tuple[list[np.ndarray], list[np.ndarray]]] = {
        bf.FLOW: ([], []),
        bf.DUTY_APPLIED: ([], []),
    }
    pressure: dict[str, list[tuple[int, float]]] = {}
    for name, stamp, value in stream.messages(progress):
        if name.startswith(bf.PRESSURE_PREFIX + "/"):
            pressure.setdefault(name.split("/", 1)[1], []).append(value)
        elif name in samples:
            samples[name][0].append(value[0])
            samples[name][1].append(value[1])
        elif name == bf.PERIOD_START:
            record.period_starts.append(value)
        elif name == bf.PARAMETERS:
            record.parameters.update(value)
        else:
            getattr(record, _SERIES[name]).append(Stamped(stamp, value))
    record.flow_t_s, record.flow_lpm = _concatenate(*samples[bf.FLOW])
    record.duty_t_s, record.duty = _concatenate(*samples[bf.DUTY_APPLIED])
    record.period_starts.sort(key=lambda p: (p.start_time_s, p.index))
    record.pressure = {c: pressure_series(v, record.rig_clock_epoch_ns) for c, v in pressure.items()}
    for key, value in stored.items():
        record.parameters.setdefault(key, value)
    if record.flow_t_s.size == 0:
        raise BagFormatError(
            f"{path}: the `flow` topic has no samples" + (" before the cut" if record.truncated else "")
        )
    return record

"""bag_recorder: every topic of the run into a rosbag2 directory (MCAP) under bags/.

Subscribes to each topic of the contract with its own QoS (reliable; transient local where the
publisher latches, so the tables and the model are in the bag even when published before the
recorder started), takes the serialized bytes as they come (no decode, except for `flow`,
whose sample clock it checks for gaps), and writes them with pulsatile_pump.bag.BagWriter:
small chunks, flushed every `flush_period_s`, so a SIGKILL loses at most that much; a clean
stop (SIGINT/SIGTERM, or the node's close()) finishes the file and the metadata.yaml. Runs
that last days split into files (`max_bagfile_duration_s`, `max_bagfile_size_bytes`, as
rosbag2's options), so the writer's index, and the node's memory, stay those of one file.
The run's parameters (the files in `run_files`: model, waveform, rig) and the software
version go into the bag's custom_data and an MCAP metadata record `pulsatile_pump`.

Nothing lost under load: a lockstep sim_pump runs as fast as the CPU allows, and a reliable
keep-last queue of depth D drops the oldest message once D are waiting. So after writing
`flow` the recorder acknowledges on `recorded` (at most every `ack_interval_s` of sample time,
and on every flush) the sample time it has written up to, with its own random `recorder_id`;
the lockstep pump stays within its `recorder_window_s` of the slowest acknowledgement (see
sim_pump), so never more than that window is waiting in any queue. A real rig does not wait:
there the reader queue (`reader_depth` messages per topic) is what absorbs a slow disk.
"""

from __future__ import annotations

import contextlib
import random
import shutil
import time
from pathlib import Path
from typing import Any

import numpy as np
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from std_msgs.msg import Float64MultiArray, String

from .. import ros_interface as ri
from ..bag.mcap_bag import BagWriter, _version, default_bag_name, qos_profile_dict
from ..core.paths import bags_dir
from .common import ParameterGuard, ParamSpec, StartupError, run_node
from .diagnostics import DiagnosticsPublisher, Health
from .pressure_channels import pressure_topic

TOPIC_QOS: dict[str, QoSProfile] = {
    ri.FLOW: ri.STREAM_QOS,
    ri.DUTY_APPLIED: ri.STREAM_QOS,
    ri.PERIOD_START: ri.EVENT_QOS,
    ri.REFERENCE: ri.LATCHED_QOS,
    ri.FEEDFORWARD_TABLE: ri.LATCHED_QOS,
    ri.DUTY_TABLE: ri.LATCHED_QOS,
    ri.DUTY_OFFSET: ri.LATCHED_QOS,
    ri.DUTY_COMMAND: ri.COMMAND_QOS,
    ri.PLAY_ONCE_TABLE: ri.LATCHED_QOS,
    ri.PERIOD_METRICS: ri.STREAM_QOS,
    ri.CONTROLLER_STATE: ri.EVENT_QOS,
    ri.MODEL: ri.LATCHED_QOS,
    ri.STATUS: ri.EVENT_QOS,
}
TOPICS: dict[str, tuple[type, QoSProfile]] = {name: (ri.TOPIC_TYPES[name], qos)
                                              for name, qos in TOPIC_QOS.items()}
"""Relative topic -> (type, QoS): every topic in docs/INTERFACE.md."""

class RecordingFailed(StartupError):
    """Writing the bag failed (disk full): the node ends with this reason, exit code 2."""


RIG_CLOCK_KEY = "pulsatile_pump.rig_clock_epoch_ns"
"""custom_data: ROS time (ns) of rig time 0, from the first flow block (stamp - rig_time_s)."""

DISK_WARN_S = 3600.0
"""/diagnostics warns when the disk fills within this time at the current write rate, s:
an hour for someone to free space before recording stops."""

SPECS = [
    ParamSpec(
        "bag_path", "", "bag directory; empty = bags/run_<UTC time> (core.paths.bags_dir())", read_only=True
    ),
    ParamSpec("topics", list(TOPICS), "relative topics to record (subset of the contract)", read_only=True),
    ParamSpec("pressure_channels", ["downstream"], "pressure channels to record, on pressure/<channel> "
              "(sensor_msgs/FluidPressure; sim_pump's is downstream, flow_sensor's its pressure.names)",
              read_only=True),
    ParamSpec("extra_topics", [""], "further std_msgs/Float64MultiArray topics to record (e.g. a lab's own "
              "sensor), reliable, deep queue", read_only=True),
    ParamSpec(
        "chunk_size_bytes",
        32768,
        "MCAP chunk size before it is written, bytes",
        1024,
        16 * 2**20,
        read_only=True,
    ),
    ParamSpec("flush_period_s", 0.25, "the open chunk is written at least this often, s", 0.01, 10.0),
    ParamSpec("compression", "zstd", "chunk compression", choices=("zstd", "lz4", "none"), read_only=True),
    ParamSpec(
        "run_files", [""], "files stored in the bag (model, waveform, rig parameter files)", read_only=True
    ),
    ParamSpec("max_bagfile_duration_s", 0.0, "a new file starts once the current one spans more than this "
              "(bag time, s; rosbag2's max_bagfile_duration); 0 = one file", 0.0, 1e9, read_only=True),
    ParamSpec("max_bagfile_size_bytes", 0, "a new file starts once the current one holds more than this "
              "(bytes; rosbag2's max_bagfile_size); 0 = no limit", 0, 2**62, read_only=True),
    ParamSpec("reader_depth", 10000, "messages the reader queue holds per topic (10 000 = 8 min of flow "
              "blocks at real time)", 10, 1_000_000, read_only=True),
    ParamSpec("ack_interval_s", 0.05, "sample seconds of flow between acknowledgements on `recorded`, s",
              0.001, 10.0, read_only=True),
]


def _reader_qos(offered: QoSProfile, depth: int) -> QoSProfile:
    """The recorder's reader QoS: reliable and deep, so a burst (lockstep runs many times faster
    than real time) waits in the reader's queue instead of pushing out older samples.

    Keep-last with a deep queue rather than keep-all: measured here, a keep-all reader received
    nothing from flow_sensor's (lifecycle) publisher while a second, silent writer was on the topic.
    """
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=offered.durability,
        depth=max(int(offered.depth), depth)
        if offered.durability != DurabilityPolicy.TRANSIENT_LOCAL
        else offered.depth,
    )


class BagRecorder(Node):
    """Records the run (see module docstring)."""

    def __init__(self) -> None:
        super().__init__("bag_recorder")
        self.params = ParameterGuard(self, SPECS, validate=self._check)
        path = self.params["bag_path"] or str(bags_dir() / default_bag_name())
        self.bag_path = Path(path)
        custom = {"pulsatile_pump.version": _version(), "pulsatile_pump.namespace": self.get_namespace()}
        for name in self.params["run_files"]:
            if name:
                try:
                    custom[f"file:{Path(name).name}"] = Path(name).read_text()
                except OSError as exc:
                    raise StartupError(f"bag_recorder: run_files entry {name!r} unreadable: {exc}") from None
        try:
            self.writer = BagWriter(
                self.bag_path,
                int(self.params["chunk_size_bytes"]),
                self.params["compression"],
                custom,
                max_bagfile_duration_s=float(self.params["max_bagfile_duration_s"]),
                max_bagfile_size_bytes=int(self.params["max_bagfile_size_bytes"]),
            )
        except (FileExistsError, OSError) as exc:
            raise StartupError(f"bag_recorder: {exc}") from None
        self.writer.add_metadata("pulsatile_pump", custom)
        self.flow_samples = 0
        self.flow_gaps = 0
        self.flow_missing_samples = 0
        self._last_flow_t: float | None = None
        self.recorder_id = random.getrandbits(48)  # exact in a float64 on the wire
        self._written_until_s: float | None = None
        self._acked_until_s: float | None = None
        self._last_log_ns = 0
        self.status_pub = self.create_publisher(String, ri.STATUS, ri.EVENT_QOS)
        # only a recorder of `flow` acknowledges (a lockstep pump waits for every acknowledger)
        records_flow = ri.FLOW in self.params["topics"]
        self.ack_pub = (
            self.create_publisher(Float64MultiArray, ri.RECORDED, ri.EVENT_QOS) if records_flow else None
        )
        for relative in self.params["topics"]:
            msg_type, qos = TOPICS[relative]
            self._subscribe(relative, msg_type, qos)
        for channel in [c for c in self.params["pressure_channels"] if c]:
            self._subscribe(pressure_topic(channel), ri.PRESSURE_TYPE, ri.STREAM_QOS)
        for relative in [t for t in self.params["extra_topics"] if t]:
            self._subscribe(relative, Float64MultiArray, ri.STREAM_QOS)
        self.fatal = ""
        self._flush_period_s = float(self.params["flush_period_s"])
        self._last_flush = time.monotonic()
        self.create_timer(self._flush_period_s, self._flush)
        self.create_timer(1.0, self._publish_status)
        self._written = (time.monotonic(), 0)  # (wall s, bytes on disk) at the previous report
        self.diagnostics = DiagnosticsPublisher(self, "recording", self._health, str(self.bag_path))
        self.get_logger().info(f"recording {len(self.params['topics'])} topics into {self.bag_path}")

    def _check(self, candidate: dict[str, Any]) -> None:
        unknown = [t for t in candidate["topics"] if t not in TOPICS]
        if unknown:
            raise ValueError(f"topics: {unknown} not in the contract ({', '.join(TOPICS)})")

    def _subscribe(self, relative: str, msg_type: type, qos: QoSProfile) -> None:
        holder: dict[str, Any] = {}

        def on_message(data: bytes) -> None:
            self._record(holder["info"], relative, msg_type, data)

        reader_qos = _reader_qos(qos, int(self.params["reader_depth"]))
        sub = self.create_subscription(msg_type, relative, on_message, reader_qos, raw=True)
        offered = qos_profile_dict(
            qos.reliability == ReliabilityPolicy.RELIABLE,
            qos.durability == DurabilityPolicy.TRANSIENT_LOCAL,
            qos.depth,
        )
        # the type's RIHS01 hash as the middleware has it (what rosbag2 records): our own endpoint's
        own = self.get_subscriptions_info_by_topic(sub.topic_name)
        hashes = [str(e.topic_type_hash) for e in own]
        type_hash = next((h for h in hashes if h.startswith("RIHS01_")), "")
        holder["info"] = self.writer.add_topic(sub.topic_name, ri.type_name(msg_type), offered, type_hash)

    def _record(self, info, relative: str, msg_type: type, data: bytes) -> None:
        if self.writer.closed or self.fatal:
            return
        try:
            self.writer.write(info, self._log_time_ns(), data)
        except OSError as exc:
            self._fail(exc)
        if time.monotonic() - self._last_flush > self._flush_period_s:  # also when timers are late
            self._flush()
        if relative == ri.FLOW:
            self._check_flow(deserialize_message(data, msg_type))
            interval = float(self.params["ack_interval_s"])
            if self._acked_until_s is None or self._written_until_s - self._acked_until_s >= interval:
                self._acknowledge()

    def _log_time_ns(self) -> int:
        """Bag time: the node's ROS clock (/clock on the simulated rig, which starts at the wall
        time the run began), the wall clock while a /clock has not been heard (it reads 0), and
        never back: the files stay in log-time order."""
        now = self.get_clock().now().nanoseconds or time.time_ns()
        self._last_log_ns = max(now, self._last_log_ns)
        return self._last_log_ns

    def _acknowledge(self) -> None:
        """Tell a lockstep pump how far the flow is written (its back-pressure, module docstring)."""
        written = self._written_until_s
        if self.ack_pub is None or written is None or written == self._acked_until_s:
            return
        self._acked_until_s = self._written_until_s
        self.ack_pub.publish(ri.pack_labelled({
            "recorder_id": float(self.recorder_id),
            "sample_time_s": self._written_until_s,
            "flow_samples": float(self.flow_samples),
        }))

    def _check_flow(self, msg: ri.FlowSamples) -> None:
        """Count samples and gaps on the sample clock (a gap = a step over 1.5 sample intervals)."""
        try:
            t, _ = ri.unpack_samples(msg)
        except ValueError:
            return
        if t.size == 0:
            return
        if RIG_CLOCK_KEY not in self.writer.custom_data and isinstance(msg, ri.FlowSamples):
            # the rig clock's mapping to ROS time, also in metadata.yaml (every block carries it)
            epoch = ri.ns_from_time(msg.header.stamp) - round(msg.rig_time_s * 1e9)
            self.writer.custom_data[RIG_CLOCK_KEY] = str(epoch)
        self.flow_samples += t.size
        steps = np.diff(t)
        dt = float(np.median(steps)) if steps.size else None
        if self._last_flow_t is not None and dt:
            jump = float(t[0]) - self._last_flow_t
            if jump > 1.5 * dt:
                self.flow_gaps += 1
                self.flow_missing_samples += round(jump / dt) - 1
        self._last_flow_t = float(t[-1])
        self._written_until_s = float(t[-1]) + (dt or 0.0)  # the block covers up to its next sample

    def _flush(self) -> None:
        self._last_flush = time.monotonic()
        if not self.writer.closed and not self.fatal:
            try:
                self.writer.flush()
            except OSError as exc:
                self._fail(exc)
            self._acknowledge()  # also what came since the last interval

    def _fail(self, exc: OSError) -> None:
        """Disk full (or any write error): stop recording cleanly and end the node with a reason.

        What was flushed before stays readable (`analyze` salvages up to the last complete
        chunk; `python -m pulsatile_pump.bag.mcap_bag recover BAG` repairs the footer).
        """
        s = self.status()
        self.fatal = (
            f"bag_recorder: writing {self.bag_path} failed ({exc.strerror or exc}); recording "
            f"stopped after {s['messages']} messages and {s['flow_samples']} flow samples; the bag up "
            f"to the last flushed chunk stays readable (python -m pulsatile_pump.bag.mcap_bag recover "
            f"{self.bag_path})"
        )
        self.get_logger().error(self.fatal)
        self.status_pub.publish(ri.status_message(**self.status()))
        with contextlib.suppress(OSError):  # no room for the summary: the chunks so far remain
            self.writer.close()
        raise RecordingFailed(self.fatal)

    def status(self) -> dict[str, Any]:
        return {
            "node": "bag_recorder",
            "state": "closed" if self.writer.closed else "recording",
            "bag": str(self.bag_path),
            "messages": self.writer.message_count,
            "bag_files": len(self.writer.files),
            "flow_samples": self.flow_samples,
            "flow_gaps": self.flow_gaps,
            "flow_missing_samples": self.flow_missing_samples,
            **({"state": "failed", "last_error": self.fatal} if getattr(self, "fatal", "") else {}),
        }

    def _publish_status(self) -> None:
        self.status_pub.publish(ri.status_message(**self.status()))

    def _health(self) -> Health:
        """/diagnostics: messages, bytes, drops and disk left; WARN when the disk fills within DISK_WARN_S."""
        s = self.status()
        now = time.monotonic()
        size = sum(p.stat().st_size for p in self.bag_path.glob("*.mcap") if p.is_file())
        (then, before), self._written = self._written, (now, size)
        rate = (size - before) / (now - then) if now > then else 0.0
        free = shutil.disk_usage(self.bag_path if self.bag_path.exists() else self.bag_path.parent).free
        left_s = free / rate if rate > 0 else float("inf")
        return Health(
            values={
                "state": s["state"], "messages": s["messages"], "flow_samples": s["flow_samples"],
                "bytes": size, "write_rate_bytes_per_s": rate, "disk_free_bytes": free, "disk_left_s": left_s,
            },
            faults={"flow_gaps": s["flow_gaps"], "flow_missing_samples": s["flow_missing_samples"]},
            error=self.fatal,
            warning=f"disk full in {left_s / 60:.0f} min at {rate:.0f} B/s" if left_s < DISK_WARN_S else "",
        )

    def close(self) -> None:
        """Finish the bag (summary, metadata.yaml); prints where it is and what it holds."""
        if self.fatal:
            return  # already reported; closing again would only fail the same way
        if not self.writer.closed:
            self.writer.close()
            s = self.status()
            print(
                f"bag_recorder: closed {s['bag']}: {s['messages']} messages, "
                f"{s['flow_samples']} flow samples, "
                f"{s['flow_gaps']} gaps ({s['flow_missing_samples']} samples missing)",
                flush=True,
            )


def main(args: list[str] | None = None) -> int:
    return run_node(BagRecorder, args)


if __name__ == "__main__":
    raise SystemExit(main())

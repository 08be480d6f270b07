"""Topic names, QoS profiles and message packing shared by every node (docs/INTERFACE.md).

One place decides how a block of flow samples or a duty table looks on the wire, so the
publishers, the supervisor and the recorder cannot disagree.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence

import numpy as np
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray, MultiArrayDimension, String

from .core.units import LPM_PER_M3S  # noqa: F401

# Relative topic names (REP 144), so a rig can be namespaced.
FLOW = "flow"
PERIOD_START = "period_start"
REFERENCE = "reference"
FEEDFORWARD_TABLE = "feedforward_table"
DUTY_TABLE = "duty_table"
DUTY_OFFSET = "duty_offset"
DUTY_COMMAND = "duty_command"
PLAY_ONCE_TABLE = "play_once_table"
DUTY_APPLIED = "duty_applied"
PERIOD_METRICS = "period_metrics"
MODEL = "model"
STATUS = "status"
RECORDED = "recorded"
"""The recorder's acknowledgement: the sample time it has written the flow up to (back-pressure)."""
STOP_SERVICE = "stop"
RESUME_SERVICE = "resume"
"""Clears a latched stop (std_srvs/Trigger): after `stop` nothing on the topics restarts the pump."""

STREAM_QOS = QoSProfile(
    reliability=ReliabilityPolicy.RELIABLE,
    history=HistoryPolicy.KEEP_LAST,
    depth=100,
    durability=DurabilityPolicy.VOLATILE,
)
"""Sample blocks and metrics: reliable, deep enough that nothing is dropped at 20 blocks/s."""

EVENT_QOS = QoSProfile(
    reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=50
)
"""Period-start events and status."""

LATCHED_QOS = QoSProfile(
    reliability=ReliabilityPolicy.RELIABLE,
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
"""Tables, offsets and the model: late joiners get the last value."""

COMMAND_QOS = QoSProfile(
    reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=10
)
"""Direct duty commands."""

SAMPLE_BLOCK_FIELDS = "field"


def pack_samples(time_s: np.ndarray, values: np.ndarray) -> Float64MultiArray:
    """A block of time-stamped samples: row 0 time (s, acquisition clock), row 1 value (SI)."""
    time_s = np.asarray(time_s, dtype=float)
    values = np.asarray(values, dtype=float)
    if time_s.shape != values.shape or time_s.ndim != 1:
        raise ValueError(
            f"pack_samples: time_s and values must be 1-D of equal length, got "
            f"{time_s.shape} and {values.shape}"
        )
    n = time_s.size
    msg = Float64MultiArray()
    msg.layout.dim = [
        MultiArrayDimension(label=SAMPLE_BLOCK_FIELDS, size=2, stride=2 * n),
        MultiArrayDimension(label="sample", size=n, stride=n),
    ]
    msg.data = np.concatenate([time_s, values]).tolist()
    return msg


def unpack_samples(msg: Float64MultiArray) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of pack_samples: (time_s, values)."""
    data = np.asarray(msg.data, dtype=float)
    if len(msg.layout.dim) != 2 or msg.layout.dim[0].size != 2:
        raise ValueError("sample block: expected layout [field=2, sample=n]")
    n = msg.layout.dim[1].size
    if data.size != 2 * n:
        raise ValueError(f"sample block: layout says {2 * n} values, message has {data.size}")
    return data[:n], data[n:]


def pack_vector(values: Sequence[float] | np.ndarray, label: str = "sample") -> Float64MultiArray:
    """A 1-D array (duty table, reference, event) with a labelled dimension."""
    arr = np.asarray(values, dtype=float).ravel()
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=label, size=arr.size, stride=arr.size)]
    msg.data = arr.tolist()
    return msg


def unpack_vector(msg: Float64MultiArray) -> np.ndarray:
    """The data of a 1-D Float64MultiArray as a float array."""
    return np.asarray(msg.data, dtype=float)


def pack_table(values: Sequence[float] | np.ndarray, update_number: int) -> Float64MultiArray:
    """A duty table numbered by its sender: dimension label "sample;update=N".

    N counts the tables the sender has published (1, 2, ...). A lockstep rig compares it with
    the number the supervisor's period_metrics name, so an update is known to be here even
    after a supervisor restart (which counts from 1 again). Readers that only want the
    samples use unpack_vector and never see the label.
    """
    return pack_vector(values, f"sample;update={int(update_number)}")


def table_number(msg: Float64MultiArray) -> int | None:
    """The sender's number of a duty table (pack_table), or None for an unnumbered one."""
    if not msg.layout.dim:
        return None
    for part in msg.layout.dim[0].label.split(";")[1:]:
        key, _, value = part.partition("=")
        if key == "update" and value.isdigit():
            return int(value)
    return None


def pack_period_start(period_index: int, start_time_s: float) -> Float64MultiArray:
    """A period-start event: index and start time on the rig clock (s)."""
    return pack_vector([float(period_index), float(start_time_s)], "period_index,start_time_s")


def unpack_period_start(msg: Float64MultiArray) -> tuple[int, float]:
    """Inverse of pack_period_start."""
    data = unpack_vector(msg)
    if data.size != 2:
        raise ValueError(f"period_start: expected [period_index, start_time_s], got {data.size}")
    return round(data[0]), float(data[1])


def pack_labelled(values: Mapping[str, float]) -> Float64MultiArray:
    """Named numbers (per-period metrics): labels comma separated in dim[0].label."""
    return pack_vector(list(values.values()), ",".join(values.keys()))


def unpack_labelled(msg: Float64MultiArray) -> dict[str, float]:
    """Inverse of pack_labelled."""
    labels = msg.layout.dim[0].label.split(",") if msg.layout.dim else []
    return dict(zip(labels, unpack_vector(msg).tolist(), strict=True))


def status_message(**fields: object) -> String:
    """A status report as a JSON object in a std_msgs/String."""
    return String(data=json.dumps(fields, default=str, sort_keys=True))


def default_to_loopback() -> None:
    """Keep DDS on this machine unless the lab chose otherwise.

    A node started without ROS_AUTOMATIC_DISCOVERY_RANGE gets LOCALHOST, so a rig never
    announces itself on a shared network by accident; an explicit setting (SUBNET for a lab
    that spans machines) is respected.
    """
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

"""Topic names, message types, QoS profiles and message packing shared by every node
(docs/INTERFACE.md).

One place decides how a block of flow samples or a duty table looks on the wire and how the
rig's clock maps to ROS time, so the publishers, the supervisor and the recorder cannot
disagree. The unpack functions also read the std_msgs layouts of earlier releases (bags
recorded before the typed messages).
"""

from __future__ import annotations

import itertools
import json
import math
import os
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
from builtin_interfaces.msg import Time
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import FluidPressure
from std_msgs.msg import Float64, Float64MultiArray, MultiArrayDimension, String

from pulsatile_pump_interfaces.msg import (
    ControllerState,
    DutySamples,
    DutyTable,
    FlowSamples,
    PeriodMetrics,
    PeriodStart,
)

from .core.metrics import PERIOD_METRIC_FIELDS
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
CONTROLLER_STATE = "controller_state"
"""The supervisor's controller state (ControllerState), beside its JSON `status`."""
PRESSURE_PREFIX = "pressure"
"""Pressure channels publish sensor_msgs/FluidPressure on `pressure/<channel>`."""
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

FLOW_TYPE = FlowSamples
DUTY_APPLIED_TYPE = DutySamples
PERIOD_START_TYPE = PeriodStart
DUTY_TABLE_TYPE = DutyTable
FEEDFORWARD_TABLE_TYPE = DutyTable
PLAY_ONCE_TABLE_TYPE = DutyTable
PERIOD_METRICS_TYPE = PeriodMetrics
CONTROLLER_STATE_TYPE = ControllerState
PRESSURE_TYPE = FluidPressure
REFERENCE_TYPE = Float64MultiArray
DUTY_OFFSET_TYPE = Float64
DUTY_COMMAND_TYPE = Float64
MODEL_TYPE = String
STATUS_TYPE = String
RECORDED_TYPE = Float64MultiArray

TOPIC_TYPES: dict[str, type] = {
    FLOW: FLOW_TYPE,
    DUTY_APPLIED: DUTY_APPLIED_TYPE,
    PERIOD_START: PERIOD_START_TYPE,
    REFERENCE: REFERENCE_TYPE,
    FEEDFORWARD_TABLE: FEEDFORWARD_TABLE_TYPE,
    DUTY_TABLE: DUTY_TABLE_TYPE,
    DUTY_OFFSET: DUTY_OFFSET_TYPE,
    DUTY_COMMAND: DUTY_COMMAND_TYPE,
    PLAY_ONCE_TABLE: PLAY_ONCE_TABLE_TYPE,
    PERIOD_METRICS: PERIOD_METRICS_TYPE,
    CONTROLLER_STATE: CONTROLLER_STATE_TYPE,
    MODEL: MODEL_TYPE,
    STATUS: STATUS_TYPE,
    RECORDED: RECORDED_TYPE,
}
"""Relative topic -> message type: the one table every publisher and subscriber uses."""


def type_name(msg_type: type) -> str:
    """ROS name of a message class, e.g. 'pulsatile_pump_interfaces/msg/FlowSamples'."""
    return f"{msg_type.__module__.split('.')[0]}/msg/{msg_type.__name__}"


# -- ROS time ------------------------------------------------------------------------------------


def time_from_ns(ns: int) -> Time:
    """builtin_interfaces/Time of nanoseconds since the epoch."""
    ns = int(ns)
    return Time(sec=ns // 10**9, nanosec=ns % 10**9)


def ns_from_time(stamp: Time) -> int:
    """Nanoseconds since the epoch of a builtin_interfaces/Time."""
    return int(stamp.sec) * 10**9 + int(stamp.nanosec)


class RigClock:
    """The rig's sample clock mapped to ROS time: ros_ns = epoch_ns + rig_time_s * 1e9.

    Model: the rig's clock (DAQ sample counter, firmware timer, simulated sample counter) runs
    at ROS time's rate with one offset, epoch_ns. The simulated rig fixes it (the wall time the
    run began, where its /clock starts too); a real rig's node anchors it at the first block
    it publishes, whose last sample was taken "now" on the node's ROS clock (the wall clock),
    so the offset is off by the acquisition's transfer latency. A rig clock that goes back
    (firmware reset, restarted acquisition) anchors again. Drift between the rig's crystal and
    the wall clock (tens of ppm) is not corrected: the rig clock is the one periods are cut on,
    and every message keeps it (rig_time_s / start_time_s) beside its stamp, so the mapping is
    in each message and in the bag.
    """

    def __init__(self, now_ns: Callable[[], int], epoch_ns: int | None = None):
        self._now_ns = now_ns
        self.epoch_ns = epoch_ns
        self._last_now_rig_s = -math.inf
        self._following = False

    def anchor(self, now_rig_s: float) -> None:
        """`now_rig_s` is the rig's "now": anchor if no mapping is known or the rig clock went back."""
        if self._following:
            return
        if self.epoch_ns is None or now_rig_s < self._last_now_rig_s:
            now = int(self._now_ns()) or time.time_ns()  # a /clock not heard yet reads 0
            self.epoch_ns = now - round(now_rig_s * 1e9)
        self._last_now_rig_s = now_rig_s

    def follow(self, stamp: Time, rig_time_s: float) -> None:
        """Adopt an upstream message's mapping (its header stamp beside its rig time); from then on
        the mapping is the upstream's, never anchored here."""
        if math.isfinite(rig_time_s):
            self.epoch_ns = ns_from_time(stamp) - round(rig_time_s * 1e9)
            self._following = True

    def stamp(self, rig_time_s: float, now_rig_s: float | None = None) -> Time:
        """ROS time of `rig_time_s` (anchored at `now_rig_s`, e.g. a block's end, when given or
        when no mapping is known yet); a time that cannot be mapped (NaN) gets the node's now."""
        if not math.isfinite(rig_time_s):
            return time_from_ns(int(self._now_ns()) or time.time_ns())
        if now_rig_s is not None or self.epoch_ns is None:
            self.anchor(rig_time_s if now_rig_s is None else now_rig_s)
        return time_from_ns(self.epoch_ns + round(rig_time_s * 1e9))

    def rig_time_s(self, stamp: Time) -> float:
        """Inverse of stamp: the rig time of a ROS time (NaN while no mapping is known)."""
        if self.epoch_ns is None:
            return math.nan
        return (ns_from_time(stamp) - self.epoch_ns) / 1e9


def node_clock(node) -> RigClock:
    """A RigClock anchored on the node's ROS clock (wall time, or /clock with use_sim_time)."""
    return RigClock(lambda: node.get_clock().now().nanoseconds)


def _stamped(msg_type: type, clock: RigClock, rig_time_s: float, frame_id: str,
             now_rig_s: float | None = None) -> Any:
    """A new message whose header is `rig_time_s` in ROS time (RigClock.stamp) and `frame_id`."""
    msg = msg_type()
    msg.header.stamp = clock.stamp(rig_time_s, now_rig_s)
    msg.header.frame_id = frame_id
    return msg


# -- sample blocks -------------------------------------------------------------------------------


def _block_timing(time_s: np.ndarray, values: np.ndarray, sample_period_s: float | None) -> float:
    if time_s.shape != values.shape or time_s.ndim != 1 or time_s.size == 0:
        raise ValueError(
            f"sample block: time_s and values must be 1-D, non-empty, of equal length, got "
            f"{time_s.shape} and {values.shape}"
        )
    if sample_period_s is None:
        sample_period_s = float((time_s[-1] - time_s[0]) / (time_s.size - 1)) if time_s.size > 1 else 0.0
    if time_s.size > 1:
        uniform = time_s[0] + np.arange(time_s.size) * sample_period_s
        if not np.allclose(time_s, uniform, rtol=0.0, atol=1e-3 * sample_period_s):
            raise ValueError(
                "sample block: samples are not evenly spaced (a block has one sample period; "
                "split a block with a gap into blocks, see contiguous_runs)"
            )
    return sample_period_s


def pack_samples(
    time_s: Sequence[float] | np.ndarray,
    values: Sequence[float] | np.ndarray,
    clock: RigClock,
    msg_type: type = FlowSamples,
    frame_id: str = "",
    sample_period_s: float | None = None,
) -> FlowSamples | DutySamples:
    """A block of evenly spaced samples (rig clock time s, value SI) as FlowSamples or DutySamples.

    header.stamp = the first sample in ROS time (clock), rig_time_s the same instant on the
    rig clock; the clock is anchored at the block's end (its last sample was just taken).
    """
    time_s = np.asarray(time_s, dtype=float)
    values = np.asarray(values, dtype=float)
    period = _block_timing(time_s, values, sample_period_s)
    first = float(time_s[0])
    msg = _stamped(msg_type, clock, first, frame_id, float(time_s[-1]) + period)
    msg.rig_time_s = first
    msg.sample_period_s = period
    msg.first_sample_index = max(round(first / period), 0) if period > 0 else 0
    if msg_type is FlowSamples:
        msg.flow_m3_per_s = values
    else:
        msg.duty = values
    return msg


def unpack_samples(msg: Any) -> tuple[np.ndarray, np.ndarray]:
    """(time_s on the rig clock, values SI) of a FlowSamples / DutySamples block, or of a
    block in the std_msgs layout of earlier releases (Float64MultiArray [time; value] x n)."""
    if isinstance(msg, Float64MultiArray):
        return _unpack_legacy_samples(msg)
    values = np.asarray(msg.flow_m3_per_s if isinstance(msg, FlowSamples) else msg.duty, dtype=float)
    return msg.rig_time_s + np.arange(values.size) * msg.sample_period_s, values


def pack_legacy_samples(time_s: Sequence[float] | np.ndarray, values: Sequence[float] | np.ndarray
                        ) -> Float64MultiArray:
    """A block in the std_msgs layout of earlier releases: Float64MultiArray, dim[0] `field`
    size 2 (row 0 time s, row 1 value), dim[1] `sample` size n. What the recorder's
    extra_topics (a lab's own Float64MultiArray sensor) and bags recorded before the typed
    messages hold; unpack_samples reads it."""
    time_s = np.asarray(time_s, dtype=float)
    values = np.asarray(values, dtype=float)
    if time_s.shape != values.shape or time_s.ndim != 1:
        raise ValueError(f"sample block: time_s {time_s.shape} and values {values.shape} must be 1-D, equal")
    n = time_s.size
    msg = Float64MultiArray()
    msg.layout.dim = [
        MultiArrayDimension(label=SAMPLE_BLOCK_FIELDS, size=2, stride=2 * n),
        MultiArrayDimension(label="sample", size=n, stride=n),
    ]
    msg.data = np.concatenate([time_s, values]).tolist()
    return msg


def _unpack_legacy_samples(msg: Float64MultiArray) -> tuple[np.ndarray, np.ndarray]:
    data = np.asarray(msg.data, dtype=float)
    if len(msg.layout.dim) != 2 or msg.layout.dim[0].size != 2:
        raise ValueError("sample block: expected layout [field=2, sample=n]")
    n = msg.layout.dim[1].size
    if data.size != 2 * n:
        raise ValueError(f"sample block: layout says {2 * n} values, message has {data.size}")
    return data[:n], data[n:]


def contiguous_runs(time_s: np.ndarray, sample_period_s: float) -> list[slice]:
    """Slices of `time_s` without a gap (a step over 1.5 sample periods): one block each."""
    if time_s.size == 0:
        return []
    cuts = np.flatnonzero(np.diff(time_s) > 1.5 * sample_period_s) + 1
    edges = [0, *cuts.tolist(), time_s.size]
    return [slice(a, b) for a, b in itertools.pairwise(edges)]


# -- vectors and tables --------------------------------------------------------------------------


def pack_vector(values: Sequence[float] | np.ndarray, label: str = "sample") -> Float64MultiArray:
    """A 1-D array (the reference) with a labelled dimension."""
    arr = np.asarray(values, dtype=float).ravel()
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=label, size=arr.size, stride=arr.size)]
    msg.data = arr.tolist()
    return msg


def unpack_vector(msg: Any) -> np.ndarray:
    """The samples of a DutyTable, or the data of a 1-D Float64MultiArray, as a float array."""
    return np.asarray(msg.duty if isinstance(msg, DutyTable) else msg.data, dtype=float)


def pack_table(
    values: Sequence[float] | np.ndarray,
    update_number: int = 0,
    sample_rate_hz: float = 0.0,
    stamp: Time | None = None,
) -> DutyTable:
    """A duty table (DutyTable), numbered by its sender (1, 2, ...; 0 = unnumbered).

    A lockstep rig compares update_number with the table_sequence the supervisor's
    period_metrics name, so an update is known to be here even after a supervisor restart
    (which counts from 1 again). header.stamp: when it was sent (the sender's ROS clock).
    """
    msg = DutyTable()
    if stamp is not None:
        msg.header.stamp = stamp
    msg.update_number = int(update_number)
    msg.sample_rate_hz = float(sample_rate_hz)
    msg.duty = np.asarray(values, dtype=float).ravel()
    return msg


def table_number(msg: Any) -> int | None:
    """The sender's number of a duty table (pack_table), or None for an unnumbered one.

    Also reads the `sample;update=N` label of earlier releases' Float64MultiArray tables."""
    if isinstance(msg, DutyTable):
        return int(msg.update_number) or None
    if not msg.layout.dim:
        return None
    for part in msg.layout.dim[0].label.split(";")[1:]:
        key, _, value = part.partition("=")
        if key == "update" and value.isdigit():
            return int(value)
    return None


# -- events and metrics --------------------------------------------------------------------------


def pack_period_start(period_index: int, start_time_s: float, clock: RigClock,
                      frame_id: str = "") -> PeriodStart:
    """A period start: index, start on the rig clock (s) and in ROS time (header.stamp)."""
    msg = _stamped(PeriodStart, clock, float(start_time_s), frame_id)
    msg.period_index = int(period_index)
    msg.start_time_s = float(start_time_s)
    return msg


def unpack_period_start(msg: Any) -> tuple[int, float]:
    """(period_index, start_time_s) of a PeriodStart (or an earlier release's [index, start])."""
    if isinstance(msg, PeriodStart):
        return int(msg.period_index), float(msg.start_time_s)
    data = unpack_vector(msg)
    if data.size != 2:
        raise ValueError(f"period_start: expected [period_index, start_time_s], got {data.size}")
    return round(data[0]), float(data[1])


_METRIC_INTS = ("period_index", "samples", "table_sequence", "offset_sequence")
_METRIC_BOOLS = ("complete", "learned")


def pack_period_metrics(values: Mapping[str, float], clock: RigClock) -> PeriodMetrics:
    """One period's metrics (PERIOD_METRIC_FIELDS, NaN where a period gives none) as
    PeriodMetrics, stamped with the period's start in ROS time (the node's now for the opening
    announcement, period_index -1, which has no start)."""
    msg = PeriodMetrics()
    for name in PERIOD_METRIC_FIELDS:
        value = float(values.get(name, math.nan))
        if name in _METRIC_INTS:
            missing = -1 if name == "period_index" else 0
            setattr(msg, name, round(value) if math.isfinite(value) else missing)
        elif name in _METRIC_BOOLS:
            setattr(msg, name, bool(math.isfinite(value) and value != 0.0))
        else:
            setattr(msg, name, value)
    msg.header.stamp = clock.stamp(msg.start_time_s)
    return msg


def unpack_labelled(msg: Any) -> dict[str, float]:
    """Named numbers: a PeriodMetrics' fields (PERIOD_METRIC_FIELDS order, as floats), or the
    labels of a labelled Float64MultiArray (`recorded`, earlier releases' period_metrics)."""
    if isinstance(msg, PeriodMetrics):
        return {name: float(getattr(msg, name)) for name in PERIOD_METRIC_FIELDS}
    labels = msg.layout.dim[0].label.split(",") if msg.layout.dim else []
    return dict(zip(labels, unpack_vector(msg).tolist(), strict=True))


def pack_labelled(values: Mapping[str, float]) -> Float64MultiArray:
    """Named numbers (the recorder's acknowledgement): labels comma separated in dim[0].label."""
    return pack_vector(list(values.values()), ",".join(values.keys()))


def controller_state_message(status: Mapping[str, Any], stamp: Time) -> ControllerState:
    """The supervisor's status (the dict it also sends as JSON on `status`) as ControllerState.

    Numbers that are not the named fields go to detail_names/detail_values (the controller's
    state(), the optimum); a `model_advice` text means the model does not match the rig
    (MODEL_MATCH_OFF), a controller that judges the match without advice is OK, else UNKNOWN.
    """
    named = {"controller", "update_mode", "periods_done", "periods_learned", "skipped_periods",
             "offset_duty", "model_advice", "model_mismatch"}
    msg = ControllerState()
    msg.header.stamp = stamp
    msg.controller = str(status.get("controller", ""))
    msg.update_mode = str(status.get("update_mode", ""))
    msg.periods_done = int(status.get("periods_done", 0))
    msg.periods_learned = int(status.get("periods_learned", 0))
    msg.periods_skipped = int(status.get("skipped_periods", 0))
    msg.offset_duty = float(status.get("offset_duty", math.nan))
    details = {k: float(v) for k, v in status.items()
               if k not in named and isinstance(v, (int, float)) and not isinstance(v, bool)}
    msg.detail_names = list(details)
    msg.detail_values = list(details.values())
    advice = str(status.get("model_advice", "") or "")
    mismatch = status.get("model_mismatch")
    if advice or mismatch is True:
        msg.model_match = ControllerState.MODEL_MATCH_OFF
    elif mismatch is False:
        msg.model_match = ControllerState.MODEL_MATCH_OK
    else:
        msg.model_match = ControllerState.MODEL_MATCH_UNKNOWN
    msg.model_advice = advice
    return msg


def pack_pressure(time_s: float, pressure_pa: float, clock: RigClock, frame_id: str = "",
                  variance_pa2: float = 0.0) -> FluidPressure:
    """One pressure value (Pa) at a rig time (s) as sensor_msgs/FluidPressure, stamped in ROS
    time. Pressure goes out decimated (core.decimation.BoxcarDecimator: one message per window,
    stamped at the window's centre), since FluidPressure holds one value."""
    msg = _stamped(FluidPressure, clock, float(time_s), frame_id)
    msg.fluid_pressure = float(pressure_pa)
    msg.variance = float(variance_pa2)
    return msg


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

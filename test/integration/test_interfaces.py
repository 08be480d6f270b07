"""pulsatile_pump_interfaces on the wire: rclpy between two processes, and rosbags from the .msg text.

Values are compared decoded, never as bytes: Fast CDR does not zero its alignment padding.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.ros
ROS_DOMAIN_ID = 76
PACKAGE = "pulsatile_pump_interfaces"
HERE = Path(__file__).resolve().parent

pp_msg = pytest.importorskip(f"{PACKAGE}.msg", reason="make build builds pulsatile_pump_interfaces")


def samples() -> dict[str, list]:
    """Each message type with values that exercise every field (NaN, negatives, big counters)."""
    from builtin_interfaces.msg import Time
    from std_msgs.msg import Header

    def header(frame: str, sec: int, nanosec: int) -> Header:
        return Header(stamp=Time(sec=sec, nanosec=nanosec), frame_id=frame)

    flow = [0.9 / 60000.0 * (1 + 0.1 * k) for k in range(50)]
    return {
        "FlowSamples": [
            pp_msg.FlowSamples(
                header=header("flow_sensor", 1_797_000_000, 123_456_789),
                rig_time_s=12.345,
                sample_period_s=1e-3,
                first_sample_index=2**40 + 7,
                flow_m3_per_s=flow,
            ),
            pp_msg.FlowSamples(header=header("s", 0, 1), sample_period_s=1e-4, flow_m3_per_s=[-1e-5]),
        ],
        "DutySamples": [
            pp_msg.DutySamples(
                header=header("sim_pump", 5, 999_999_999), rig_time_s=0.05, sample_period_s=1e-3,
                first_sample_index=50, duty=[0.0, 0.25, -0.5, 1.0],
            )
        ],
        "PeriodStart": [
            pp_msg.PeriodStart(header=header("rig", 1_797_000_001, 0), period_index=41, start_time_s=41.0)
        ],
        "DutyTable": [
            pp_msg.DutyTable(
                header=header("", 3, 4), update_number=4_000_000_000, sample_rate_hz=1000.0,
                duty=np.linspace(-1.0, 1.0, 1000).tolist(),
            )
        ],
        "PeriodMetrics": [
            pp_msg.PeriodMetrics(
                header=header("", 10, 20), period_index=-1, start_time_s=float("nan"), mean_pct=float("nan"),
                max_pct=float("nan"), t_max_s=float("nan"), rms_lpm=float("nan"),
                mean_flow_error_lpm=float("nan"), offset_duty=0.0, samples=0, complete=False,
                learned=False, compute_ms=float("nan"), table_sequence=1, offset_sequence=1,
            ),
            pp_msg.PeriodMetrics(
                header=header("", 11, 0), period_index=7, start_time_s=7.0, mean_pct=1.3, max_pct=3.6,
                t_max_s=0.431, rms_lpm=0.012, mean_flow_error_lpm=-0.004, offset_duty=-0.0123,
                samples=1000, complete=True, learned=True, compute_ms=2.5, table_sequence=9,
                offset_sequence=8,
            ),
        ],
        "ControllerState": [
            pp_msg.ControllerState(
                header=header("", 12, 0), controller="ilc", update_mode="table", periods_done=20,
                periods_learned=19, periods_skipped=1, offset_duty=0.0,
                detail_names=["trust", "basis_size"], detail_values=[0.5, 41.0],
                model_match=pp_msg.ControllerState.MODEL_MATCH_OFF,
                model_advice="gain 12 % low at harmonic 1: re-identify",
            ),
            pp_msg.ControllerState(
                controller="paper", model_match=pp_msg.ControllerState.MODEL_MATCH_UNKNOWN
            ),
        ],
    }


def plain(value):
    """A message as nested plain data (dicts, lists, floats), from any message implementation."""
    if hasattr(value, "get_fields_and_field_types"):  # rclpy
        return {name: plain(getattr(value, name)) for name in value.get_fields_and_field_types()}
    if hasattr(value, "__msgtype__"):  # rosbags dataclass; its constants (UPPER_CASE in rosidl) left out
        from dataclasses import fields

        names = [f.name for f in fields(value) if f.name.islower() and not f.name.startswith("_")]
        return {name: plain(getattr(value, name)) for name in names}
    if isinstance(value, (list, tuple, np.ndarray)) or type(value).__name__ == "array":
        return [plain(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


def same(a, b) -> bool:
    """Equal plain data, NaN equal to NaN."""
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b and type(a) is type(b)


def test_every_message_crosses_two_processes_and_back(ros_processes, probe):
    """The probe publishes each message, a node in another process echoes it: same values back."""
    from pulsatile_pump import ros_interface as ri

    ros_processes.env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(HERE), os.environ.get("PYTHONPATH")]))
    echo = ros_processes.start("interface_echo", module="interface_echo")
    sent = samples()
    received: dict[str, list] = {name: [] for name in sent}
    pubs = {}
    for name in sent:
        msg_type = getattr(pp_msg, name)
        pubs[name] = probe.node.create_publisher(msg_type, f"probe/{name}", ri.STREAM_QOS)
        probe.node.create_subscription(msg_type, f"echo/{name}", received[name].append, ri.STREAM_QOS)
    matched = probe.spin_until(
        lambda: all(
            probe.node.count_subscribers(f"probe/{n}") and probe.node.count_publishers(f"echo/{n}")
            for n in sent
        ),
        60.0,
    )
    assert matched, f"echo node not discovered; its log:\n{ros_processes.log('interface_echo')}"
    probe.spin_for(0.5)  # matching done both ways before the first message
    for name, messages in sent.items():
        for msg in messages:
            pubs[name].publish(msg)
    assert probe.spin_until(lambda: all(len(received[n]) == len(sent[n]) for n in sent), 60.0), {
        n: len(v) for n, v in received.items()
    }
    for name in sent:
        for mine, back in zip(sent[name], received[name], strict=True):
            assert same(plain(mine), plain(back)), name
    assert echo.poll() is None


def test_service_with_a_request_field_crosses_processes(ros_processes, probe):
    from pulsatile_pump_interfaces.srv import Reidentify

    ros_processes.env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(HERE), os.environ.get("PYTHONPATH")]))
    ros_processes.start("interface_echo", module="interface_echo")
    response = probe.call(Reidentify, "reidentify", Reidentify.Request(duration_s=12.5), timeout_s=60.0)
    assert response.success and response.message == "12.5"
    assert "ros__parameters" in response.model_yaml


def _share() -> Path:
    from ament_index_python.packages import get_package_share_directory

    return Path(get_package_share_directory(PACKAGE))


def _typestore():
    """Jazzy's types plus ours, registered from the installed .msg text (as a bag reader does)."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    for path in sorted((_share() / "msg").glob("*.msg")):
        types.update(get_types_from_msg(path.read_text(), f"{PACKAGE}/msg/{path.stem}"))
    store.register(types)
    return store


def test_rosbags_registers_the_types_with_the_hashes_rosidl_gives():
    """The RIHS01 hash rosbags computes from the .msg text is rosidl's: a bag names the same type."""
    store = _typestore()
    for name in samples():
        description = json.loads((_share() / "msg" / f"{name}.json").read_text())
        rosidl_hash = next(
            h["hash_string"] for h in description["type_hashes"] if h["type_name"] == f"{PACKAGE}/msg/{name}"
        )
        assert store.hash_rihs01(f"{PACKAGE}/msg/{name}") == rosidl_hash, name


def test_rosbags_and_rclpy_read_each_others_bytes():
    """rclpy's CDR decoded by rosbags and rosbags' CDR decoded by rclpy give the values sent."""
    from dataclasses import fields

    from rclpy.serialization import deserialize_message, serialize_message

    store = _typestore()
    for name, messages in samples().items():
        typename = f"{PACKAGE}/msg/{name}"
        for msg in messages:
            by_rosbags = store.deserialize_cdr(serialize_message(msg), typename)
            assert same(plain(msg), plain(by_rosbags)), name
            for constant in (f.name for f in fields(by_rosbags) if f.name.isupper()):
                assert getattr(by_rosbags, constant) == getattr(msg, constant), (name, constant)
            raw = bytes(store.serialize_cdr(by_rosbags, typename))
            back = deserialize_message(raw, getattr(pp_msg, name))
            assert same(plain(msg), plain(back)), name

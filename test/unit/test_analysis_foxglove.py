"""Foxglove view: the layout plots what the view logs; a bag converts; the live node serves on loopback."""

from __future__ import annotations

import base64
import json
import os
import signal
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from domains import domain_id
from mcap.reader import make_reader
from pulsatile_pump.analysis import foxglove_view as fv
from pulsatile_pump.analysis.bag_reader import read_run
from pulsatile_pump.core.paths import config_file, repo_root

SAMPLES = (repo_root() or Path.cwd()) / "bags" / "samples"
DOMAIN_ID = domain_id(75)
SCHEMAS = {fv.FLOW_CHANNEL: fv.FLOW_SCHEMA, fv.DUTY_CHANNEL: fv.DUTY_SCHEMA,
           fv.PRESSURE_CHANNEL: fv.PRESSURE_SCHEMA}


def _plotted_paths(node) -> list[str]:
    if isinstance(node, dict):
        found = [node["value"]] if "value" in node and "timestampMethod" in node else []
        return found + [p for value in node.values() for p in _plotted_paths(value)]
    if isinstance(node, list):
        return [p for value in node for p in _plotted_paths(value)]
    return []


def test_shipped_layout_is_the_generated_one_and_plots_the_view_channels():
    path = config_file("foxglove_layout.json")
    assert path.read_text() == fv.layout_json(), "regenerate: python -m pulsatile_pump.analysis.foxglove_view"
    paths = _plotted_paths(json.loads(path.read_text()))
    assert {f"{fv.FLOW_CHANNEL}.flow_lpm", f"{fv.FLOW_CHANNEL}.target_lpm", f"{fv.DUTY_CHANNEL}.duty"} <= set(
        paths
    )
    live_labels = set()
    bag = SAMPLES / "paper_mode"
    if bag.exists():
        live_labels = set(read_run(bag).period_metrics[0].value)
    for plotted in paths:
        channel, field = plotted.rsplit(".", 1)
        if channel in SCHEMAS:
            assert field in SCHEMAS[channel]["properties"], plotted
        else:
            assert channel == fv.METRICS_CHANNEL, plotted
            if live_labels:
                assert field in live_labels, f"{plotted}: not a label the supervisor publishes"


def test_bag_converts_to_the_view(tmp_path):
    bag = SAMPLES / "paper_mode"
    if not bag.exists():
        pytest.skip("curated bag missing")
    record = read_run(bag)
    out = fv.write_bag_view(record, tmp_path / "view.mcap", decimate=10)
    reference = record.references_lpm[0].value
    with out.open("rb") as handle:
        reader = make_reader(handle)
        flows = [json.loads(m.data) for _, _, m in reader.iter_messages(topics=[fv.FLOW_CHANNEL])]
        handle.seek(0)
        metrics = [
            json.loads(m.data) for _, _, m in make_reader(handle).iter_messages(topics=[fv.METRICS_CHANNEL])
        ]
    assert len(flows) == record.flow_t_s.size // 10
    assert len(metrics) == len(record.period_metrics)
    start = record.period_starts[0].start_time_s
    assert all("target_lpm" not in m for m in flows if m["t_s"] < start - 1e-9), "no target before a period"
    checked = 0
    for message in flows[::97]:
        i = int(np.searchsorted(record.flow_t_s, message["t_s"] - 1e-9))
        assert message["flow_lpm"] == pytest.approx(record.flow_lpm[i], abs=1e-12)
        if message["t_s"] >= start:
            k = round((message["t_s"] - start) * 1000.0)
            assert message["target_lpm"] == pytest.approx(reference[k % reference.size], abs=1e-9)
            checked += 1
    assert checked > 10


# -- live node, end to end over a real WebSocket --------------------------------------------


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def _listeners(port: int) -> list[str]:
    """Local addresses (hex, /proc/net/tcp{,6}) listening on port."""
    found = []
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        if not os.path.exists(table):
            continue
        for line in Path(table).read_text().splitlines()[1:]:
            fields = line.split()
            address, port_hex = fields[1].rsplit(":", 1)
            if int(port_hex, 16) == port and fields[3] == "0A":  # 0A = LISTEN
                found.append(address)
    return found


class _WebSocket:
    """The few bytes of RFC 6455 a Foxglove client needs (text frames out, any frames in)."""

    def __init__(self, port: int):
        self.sock = socket.create_connection(("127.0.0.1", port), timeout=10)
        key = base64.b64encode(os.urandom(16)).decode()
        self.sock.sendall(
            (
                f"GET / HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
                f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n"
                "Sec-WebSocket-Protocol: foxglove.sdk.v1\r\n\r\n"
            ).encode()
        )
        header = b""
        while b"\r\n\r\n" not in header:
            header += self.sock.recv(1)
        assert b" 101 " in header.split(b"\r\n")[0], header

    def _exact(self, size: int) -> bytes:
        data = b""
        while len(data) < size:
            chunk = self.sock.recv(size - len(data))
            if not chunk:
                raise ConnectionError("server closed")
            data += chunk
        return data

    def receive(self) -> tuple[int, bytes]:
        first, second = self._exact(2)
        length = second & 0x7F
        if length == 126:
            (length,) = struct.unpack(">H", self._exact(2))
        elif length == 127:
            (length,) = struct.unpack(">Q", self._exact(8))
        return first & 0x0F, self._exact(length)

    def send_text(self, text: str) -> None:
        payload = text.encode()
        mask = os.urandom(4)
        header = bytes([0x81])
        size = len(payload)
        header += bytes([0x80 | size]) if size < 126 else bytes([0x80 | 126]) + struct.pack(">H", size)
        self.sock.sendall(header + mask + bytes(b ^ mask[i % 4] for i, b in enumerate(payload)))

    def close(self) -> None:
        self.sock.close()


@pytest.fixture
def bridge():
    port = _free_port()
    env = dict(os.environ, ROS_DOMAIN_ID=str(DOMAIN_ID), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    process = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "pulsatile_pump.nodes.foxglove_bridge_lite",
            "--ros-args",
            "-p",
            f"port:={port}",
            "-p",
            "decimate:=5",
        ],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
    )
    deadline = time.monotonic() + 20
    while not _listeners(port):
        if process.poll() is not None or time.monotonic() > deadline:
            process.kill()
            pytest.fail(f"bridge did not start: {process.stdout.read().decode()[-2000:]}")
        time.sleep(0.1)
    yield port
    process.send_signal(signal.SIGINT)
    try:
        process.wait(timeout=10)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait()
        for leftover in Path("/dev/shm").glob(f"*{process.pid}*"):
            leftover.unlink(missing_ok=True)


def test_live_bridge_serves_flow_against_target_on_loopback(bridge, monkeypatch):
    port = bridge
    monkeypatch.setenv("ROS_DOMAIN_ID", str(DOMAIN_ID))
    assert _listeners(port) and all(
        a in ("0100007F", "00000000000000000000000001000000") for a in _listeners(port)
    )
    import rclpy
    from std_msgs.msg import Float64MultiArray

    from pulsatile_pump import ros_interface as ri

    client = _WebSocket(port)
    channels: dict[str, int] = {}
    deadline = time.monotonic() + 10
    while fv.FLOW_CHANNEL not in channels and time.monotonic() < deadline:
        opcode, payload = client.receive()
        if opcode == 1:
            message = json.loads(payload)
            if message.get("op") == "advertise":
                channels.update({c["topic"]: c["id"] for c in message["channels"]})
    assert fv.FLOW_CHANNEL in channels and fv.METRICS_CHANNEL in channels
    client.send_text(
        json.dumps({"op": "subscribe", "subscriptions": [{"id": 7, "channelId": channels[fv.FLOW_CHANNEL]}]})
    )

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=DOMAIN_ID)
    try:
        node = rclpy.create_node("test_foxglove_publisher", context=context)
        flow = node.create_publisher(ri.FLOW_TYPE, ri.FLOW, ri.STREAM_QOS)
        start = node.create_publisher(ri.PERIOD_START_TYPE, ri.PERIOD_START, ri.EVENT_QOS)
        clock = ri.RigClock(time.time_ns)
        reference = node.create_publisher(Float64MultiArray, ri.REFERENCE, ri.LATCHED_QOS)
        table = np.full(1000, 0.9 / ri.LPM_PER_M3S)
        t = np.arange(50) / 1000.0
        q = (0.8 + 0.001 * np.arange(50)) / ri.LPM_PER_M3S
        received: list[dict] = []
        deadline = time.monotonic() + 20
        client.sock.settimeout(0.5)
        while not received and time.monotonic() < deadline:
            reference.publish(ri.pack_vector(table))
            start.publish(ri.pack_period_start(0, 0.0, clock))
            flow.publish(ri.pack_samples(t, q, clock))
            try:
                while True:
                    opcode, payload = client.receive()
                    if opcode == 2 and payload[0] == 1 and struct.unpack("<I", payload[1:5])[0] == 7:
                        received.append(json.loads(payload[13:]))
            except TimeoutError:
                pass
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
        client.close()
    assert received, "no flow sample reached the Foxglove client"
    first = received[0]
    k = round(first["t_s"] * 1000.0)
    assert k % 5 == 0 and first["flow_lpm"] == pytest.approx(0.8 + 0.001 * k)
    if "target_lpm" in first:
        assert first["target_lpm"] == pytest.approx(0.9)


def test_bag_with_pressure_converts_to_the_pressure_channel(tmp_path):
    """A recorded pressure channel (rig time, Pa) reaches the view's /pump/pressure in mmHg."""
    bag = SAMPLES / "paper_mode"
    if not bag.exists():
        pytest.skip("bags/samples/paper_mode missing")
    from mcap.reader import make_reader

    record = read_run(bag)
    t = np.arange(0.0045, 2.0, 0.01)
    record.pressure = {"downstream": (t, np.full(t.size, 100.0 * fv.PA_PER_MMHG))}
    out = fv.write_bag_view(record, tmp_path / "view.mcap")
    with out.open("rb") as handle:
        reader = make_reader(handle)
        values = [json.loads(m.data) for _, _, m in reader.iter_messages(topics=[fv.PRESSURE_CHANNEL])]
    assert len(values) == t.size
    assert all(v["channel"] == "downstream" and v["pressure_mmhg"] == pytest.approx(100.0) for v in values)

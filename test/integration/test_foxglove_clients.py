"""The live view with clients the project did not write: the official npm @foxglove/ws-protocol client.

foxglove-sdk's server alone refuses a client that offers only `foxglove.websocket.v1` (HTTP
400); foxglove_bridge_lite's front (nodes/subprotocol_front.py) serves it and one offering
`foxglove.sdk.v1` (Foxglove) alike. The client subscribes as Foxglove does, decodes the JSON
messages, and the values must be the ones published on the ROS topics. `make test` installs
the client (test/live_client, npm ci from the npm registry).
"""

from __future__ import annotations

import json
import math
import re
import shutil
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from pulsatile_pump.core.metrics import PERIOD_METRIC_FIELDS
from std_msgs.msg import Float64MultiArray, String

from pulsatile_pump import ros_interface as ri

pytestmark = [pytest.mark.ros, pytest.mark.timeout(240)]
ROS_DOMAIN_ID = 78
CLIENT = Path(__file__).resolve().parents[1] / "live_client"
RATE_HZ = 100.0


def _client_installed() -> None:
    assert shutil.which("node"), "node is missing: make test installs it (tools/ensure_node.sh)"
    assert (CLIENT / "node_modules" / "@foxglove" / "ws-protocol").is_dir(), (
        "the npm client is missing: make live-client (npm ci --prefix test/live_client)"
    )


def _bridge_port(ros_processes, timeout_s: float = 60.0) -> int:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        found = re.search(r"server on ws://127\.0\.0\.1:(\d+)", ros_processes.log("foxglove_bridge_lite"))
        if found:
            return int(found.group(1))
        time.sleep(0.1)
    raise AssertionError(ros_processes.log("foxglove_bridge_lite"))


class RunPublisher:
    """Publishes a run's topics from the probe: reference, period starts, flow blocks, metrics, status."""

    def __init__(self, probe):
        node = probe.node
        self.flow = node.create_publisher(ri.FLOW_TYPE, ri.FLOW, ri.STREAM_QOS)
        self.start = node.create_publisher(ri.PERIOD_START_TYPE, ri.PERIOD_START, ri.EVENT_QOS)
        self.metrics = node.create_publisher(ri.PERIOD_METRICS_TYPE, ri.PERIOD_METRICS, ri.STREAM_QOS)
        self.clock = ri.RigClock(time.time_ns)
        self.status = node.create_publisher(String, ri.STATUS, ri.EVENT_QOS)
        reference = node.create_publisher(Float64MultiArray, ri.REFERENCE, ri.LATCHED_QOS)
        reference.publish(ri.pack_vector(np.full(100, 0.9) / ri.LPM_PER_M3S))
        self.sent_flow: dict[float, float] = {}
        self.block = 0
        # the rows as PeriodMetrics carries them (counters whole, flags 0/1, NaN where none)
        self.opening = self._typed({name: math.nan for name in PERIOD_METRIC_FIELDS} | {"period_index": -1.0})
        self.scored = self._typed({name: float(k) + 0.25 for k, name in enumerate(PERIOD_METRIC_FIELDS)})
        self.state = {"node": "test_probe", "state": "running", "samples": 7, "last_error": ""}

    def _typed(self, row: dict[str, float]) -> dict[str, float]:
        return ri.unpack_labelled(ri.pack_period_metrics(row, self.clock))

    def tick(self) -> None:
        """One block of 10 samples at 100 Hz; a period start, metrics (an opening row, all NaN, and a
        scored one by turns) and status every tenth block."""
        t = (self.block * 10 + np.arange(10)) / RATE_HZ
        q_lpm = 0.9 + 0.1 * np.sin(2 * np.pi * t)
        if self.block % 10 == 0:
            self.start.publish(ri.pack_period_start(self.block // 10, float(t[0]), self.clock))
            self.metrics.publish(ri.pack_period_metrics(self.opening if self.block % 20 == 0 else self.scored,
                                                        self.clock))
            self.status.publish(ri.status_message(**self.state))
        self.flow.publish(ri.pack_samples(t, q_lpm / ri.LPM_PER_M3S, self.clock))
        self.sent_flow.update(zip(np.round(t, 6).tolist(), q_lpm.tolist(), strict=True))
        self.block += 1


def _watch(probe, run: RunPublisher, port: int, subprotocol: str | None) -> list[dict]:
    """Run the npm client until it has 3 messages of each channel; publish meanwhile."""
    import os

    env = dict(os.environ) | ({"PP_SUBPROTOCOL": subprotocol} if subprotocol else {})
    topics = ["/pump/flow", "/pump/period_metrics", "/pump/status"]
    client = subprocess.Popen(
        ["node", str(CLIENT / "watch.mjs"), f"ws://127.0.0.1:{port}", "3", *topics],
        cwd=CLIENT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    try:
        deadline = time.monotonic() + 90.0
        while client.poll() is None and time.monotonic() < deadline:
            run.tick()
            probe.spin_for(0.1)  # 10 blocks of 10 samples a second: real time
        out, err = client.communicate(timeout=10.0)
    finally:
        if client.poll() is None:
            client.kill()
            client.communicate()
    assert client.returncode == 0, f"client failed: {err}\n{out}"
    return [json.loads(line) for line in out.splitlines()]


@pytest.mark.parametrize("subprotocol", [None, "foxglove.sdk.v1"], ids=["websocket.v1", "sdk.v1"])
def test_npm_client_gets_the_published_values_with_either_subprotocol(ros_processes, probe, subprotocol):
    _client_installed()
    ros_processes.start("foxglove_bridge_lite", ["-p", "port:=0", "-p", "decimate:=1"])
    port = _bridge_port(ros_processes)
    run = RunPublisher(probe)
    lines = _watch(probe, run, port, subprotocol)

    assert lines[0] == {"open": subprotocol or "foxglove.websocket.v1"}
    advertised = [line["advertise"] for line in lines if "advertise" in line]
    schemas = {channel["topic"]: json.loads(channel["schema"]) for channel in advertised}
    assert list(schemas["/pump/period_metrics"]["properties"]) == list(PERIOD_METRIC_FIELDS)
    assert {"node", "state", "last_error"} <= set(schemas["/pump/status"]["properties"])

    messages = [m for m in lines if "message" in m]
    flows = [m["message"] for m in messages if m["topic"] == "/pump/flow"]
    assert len(flows) >= 3
    for sample in flows:
        assert sample["flow_lpm"] == pytest.approx(run.sent_flow[round(sample["t_s"], 6)], rel=1e-12)
    metrics = [m["message"] for m in messages if m["topic"] == "/pump/period_metrics"]
    for row in metrics:  # the opening row's NaN arrive as null (NaN is not JSON)
        expected = run.opening if row["period_index"] == -1 else run.scored
        assert row == {k: (None if math.isnan(v) else v) for k, v in expected.items()}
    assert any(row["period_index"] == -1 for row in metrics)  # the client read the all-NaN row too
    statuses = [m["message"] for m in messages if m["topic"] == "/pump/status"]
    assert statuses and all(s == run.state for s in statuses)

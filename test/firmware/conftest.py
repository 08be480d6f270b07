"""Fixtures of the firmware tests: the built ELF running in simavr, a link to it, and ROS.

Every ROS participant these tests make (the arduino_bridge subprocess and the in-test probe)
uses domain 63 on loopback only, and UDP rather than shared memory, so a killed process leaves
no Fast DDS files in /dev/shm.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest
from domains import domain_id

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "firmware" / "harness"))
sys.path.insert(0, str(ROOT / "src" / "pulsatile_pump"))

import simharness  # noqa: E402
from pulsatile_pump.protocol.link import SerialLink  # noqa: E402

ROS_DOMAIN = domain_id(63)
ROS_ENV = {
    "ROS_DOMAIN_ID": str(ROS_DOMAIN),
    "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
    "FASTDDS_BUILTIN_TRANSPORTS": "UDPv4",
    "RMW_IMPLEMENTATION": os.environ.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp"),
}


@pytest.fixture(scope="session")
def firmware_built() -> None:
    """Builds the ELFs, the harness and the C codec test (the Makefile skips what is current)."""
    simharness.build_firmware()


@pytest.fixture
def harness(firmware_built, tmp_path):
    """The one-quadrant firmware running in simavr at real-time speed."""
    h = simharness.SimHarness(tmp_path).start()
    yield h
    h.stop()


@pytest.fixture
def link(harness):
    """A handshaken SerialLink to the simulated firmware; unsolicited frames in link.frames."""
    frames: list = []
    lk = SerialLink(str(harness.link), on_frame=frames.append)
    lk.frames = frames
    lk.open()
    lk.hello = lk.handshake(timeout_s=5.0)
    yield lk
    lk.close()


@pytest.fixture
def probe():
    """Test-side ROS node on the bridge tests' domain."""
    from fw_rosprobe import Probe

    p = Probe(ROS_DOMAIN, ROS_ENV)
    yield p
    p.close()


@pytest.fixture
def bridge_factory(tmp_path):
    """Starts arduino_bridge processes against a harness; all are stopped at teardown."""
    from fw_rosprobe import BridgeProcess

    started: list = []

    def start(port: Path, **params):
        params.setdefault("status_period_s", 0.2)
        b = BridgeProcess(ROS_ENV, tmp_path / f"bridge-{len(started)}.log", port=str(port), **params)
        started.append(b)
        return b

    yield start
    for b in started:
        b.stop()

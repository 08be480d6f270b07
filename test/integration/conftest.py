"""Shared fixtures for integration tests that start real ROS 2 node processes on loopback.

Every test module gets its own DDS domain (set `ROS_DOMAIN_ID = 8x` in the module, or one is
picked from 80-89), ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, and an rclpy context for probe
nodes in the test process. Processes started with `ros_processes.start(...)` are stopped with
SIGINT at the end of the test (SIGKILL only if they do not end), and the Fast DDS shared-memory
files a SIGKILLed process of ours left in /dev/shm are removed (only new ones that no live
process still maps).

    def test_x(ros_processes, probe):
        proc = ros_processes.start("sim_pump", ["-p", "mode:=realtime"])
        ...
"""

from __future__ import annotations

import contextlib
import itertools
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from domains import domain_id

_DOMAINS = itertools.cycle(range(80, 90))
SHM = Path("/dev/shm")


def _shm_files() -> set[str]:
    try:
        return {p.name for p in SHM.iterdir() if p.name.startswith("fastrtps_") and "port" not in p.name}
    except OSError:
        return set()


def _mapped_shm() -> set[str]:
    """Names of /dev/shm files some live process still maps or holds open."""
    names: set[str] = set()
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            for line in (proc / "maps").read_text().splitlines():
                if "/dev/shm/" in line:
                    names.add(line.rsplit("/", 1)[-1].strip())
        except OSError:
            continue
    return names


def clean_shm(before: set[str]) -> list[str]:
    """Remove Fast DDS segments created after `before` that no process maps any more."""
    stale = sorted((_shm_files() - before) - _mapped_shm())
    for name in stale:
        with contextlib.suppress(OSError):
            (SHM / name).unlink()
    return stale


@pytest.fixture(scope="module")
def ros_domain(request) -> int:
    """This module's domain id; sets ROS_DOMAIN_ID / LOCALHOST in os.environ for the module."""
    domain = domain_id(int(getattr(request.module, "ROS_DOMAIN_ID", 0) or next(_DOMAINS)))
    saved = {k: os.environ.get(k) for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")}
    os.environ["ROS_DOMAIN_ID"] = str(domain)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    yield domain
    for key, value in saved.items():
        if value is None:
            os.environ.pop(key, None)
        else:
            os.environ[key] = value


@pytest.fixture(scope="module")
def ros_env(ros_domain) -> dict[str, str]:
    """Environment for child processes: this module's domain, loopback only, unbuffered output."""
    env = dict(os.environ)
    env.update(ROS_DOMAIN_ID=str(ros_domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONUNBUFFERED="1")
    return env


@pytest.fixture(scope="module")
def rclpy_context(ros_domain):
    """rclpy initialised in this process on the module's domain (probe nodes)."""
    import rclpy

    if rclpy.ok():
        rclpy.shutdown()
    rclpy.init()
    yield rclpy
    rclpy.try_shutdown()


class Probe:
    """A node in the test process with helpers to wait for messages and call services."""

    def __init__(self, rclpy_module, name: str = "test_probe", namespace: str = "/"):
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node

        self.rclpy = rclpy_module
        self.node = Node(name, namespace=namespace)
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)

    def spin_until(self, predicate, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if predicate():
                return True
            self.executor.spin_once(timeout_sec=0.05)
        return bool(predicate())

    def spin_for(self, seconds: float) -> None:
        self.spin_until(lambda: False, seconds)

    def call(self, srv_type, name: str, request, timeout_s: float = 20.0):
        client = self.node.create_client(srv_type, name)
        if not self.spin_until(client.service_is_ready, timeout_s):
            raise TimeoutError(f"service {name} not available within {timeout_s} s")
        future = client.call_async(request)
        if not self.spin_until(future.done, timeout_s):
            raise TimeoutError(f"service {name} did not answer within {timeout_s} s")
        return future.result()

    def close(self) -> None:
        self.node.destroy_node()


@pytest.fixture
def probe(rclpy_context):
    p = Probe(rclpy_context)
    yield p
    p.close()


class RosProcesses:
    """Node processes of one test; stopped (and their leftovers cleaned) at teardown."""

    def __init__(self, env: dict[str, str], log_dir: Path):
        self.env = env
        self.log_dir = log_dir
        self.processes: list[tuple[str, subprocess.Popen, Path]] = []
        self.killed = False
        self.shm_before = _shm_files()

    def start(
        self, node: str, ros_args: list[str] | None = None, module: str | None = None, name: str | None = None
    ) -> subprocess.Popen:
        """Start `python -m pulsatile_pump.nodes.<node> --ros-args <ros_args>` (or any module)."""
        module = module or f"pulsatile_pump.nodes.{node}"
        label = name or node
        log = self.log_dir / f"{label}.log"
        cmd = [sys.executable, "-m", module] + (["--ros-args", *ros_args] if ros_args else [])
        with log.open("wb") as handle:
            proc = subprocess.Popen(
                cmd, env=self.env, stdout=handle, stderr=subprocess.STDOUT, start_new_session=True
            )
        self.processes.append((label, proc, log))
        return proc

    def log(self, label: str) -> str:
        for name, _, path in self.processes:
            if name == label:
                return path.read_text(errors="replace")
        return ""

    def stop(self, proc: subprocess.Popen, sig: int = signal.SIGINT, timeout_s: float = 15.0) -> int:
        """Signal one process and wait; SIGKILL if it does not end. Returns its exit code."""
        if proc.poll() is None:
            proc.send_signal(sig)
            try:
                proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
                self.killed = True
        return proc.returncode

    def stop_all(self) -> None:
        for _, proc, _ in reversed(self.processes):
            self.stop(proc)
        if self.killed:
            clean_shm(self.shm_before)


@pytest.fixture
def ros_processes(ros_env, tmp_path):
    procs = RosProcesses(ros_env, tmp_path)
    yield procs
    procs.stop_all()


def no_traceback(text: str) -> bool:
    """True when a node's output has no Python traceback."""
    return "Traceback (most recent call last)" not in text

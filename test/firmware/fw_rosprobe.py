"""A test-side ROS node (own context, domain 63, loopback) and the arduino_bridge subprocess."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import rclpy
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.srv import SetParameters
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import Float64, String
from std_srvs.srv import Trigger

from pulsatile_pump import ros_interface as ri

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "install" / "pulsatile_pump" / "lib" / "pulsatile_pump" / "arduino_bridge"


class BridgeProcess:
    """The real arduino_bridge console script, started with parameters; stopped with SIGINT."""

    def __init__(self, env: dict[str, str], log_path: Path, **params: Any) -> None:
        module = [sys.executable, "-m", "pulsatile_pump.nodes.arduino_bridge"]
        cmd = [str(SCRIPT)] if SCRIPT.exists() else module
        cmd += ["--ros-args"]
        for name, value in params.items():
            text = str(value).lower() if isinstance(value, bool) else str(value)
            cmd += ["-p", f"{name}:={text}"]
        self.log_path = log_path
        self._log = open(log_path, "w")  # noqa: SIM115 - closed in stop()
        self.proc = subprocess.Popen(
            cmd, env={**os.environ, **env}, stdout=self._log, stderr=subprocess.STDOUT
        )

    def freeze(self) -> None:
        os.kill(self.proc.pid, signal.SIGSTOP)

    def thaw(self) -> None:
        os.kill(self.proc.pid, signal.SIGCONT)

    def stop(self) -> int | None:
        if self.proc.poll() is None:
            self.thaw()
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()  # UDP-only transport: a killed process leaves no /dev/shm files
                self.proc.wait()
        self._log.close()
        return self.proc.returncode


class Probe:
    """Publishes the bridge's inputs, collects its outputs, calls its services."""

    def __init__(self, domain_id: int, env: dict[str, str]) -> None:
        saved = {k: os.environ.get(k) for k in env}
        os.environ.update(env)
        try:
            self.context = rclpy.Context()
            rclpy.init(context=self.context, domain_id=domain_id)
            self.node = Node("bridge_probe", context=self.context)
        finally:
            for k, v in saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.status: list[dict] = []
        self.periods: list[tuple[int, float]] = []
        self.applied: list[tuple[float, float]] = []
        n = self.node
        n.create_subscription(
            String, ri.STATUS, lambda m: self.status.append(json.loads(m.data)), ri.EVENT_QOS
        )
        n.create_subscription(ri.PERIOD_START_TYPE, ri.PERIOD_START,
                              lambda m: self.periods.append(ri.unpack_period_start(m)), ri.EVENT_QOS)
        n.create_subscription(ri.DUTY_APPLIED_TYPE, ri.DUTY_APPLIED, self._on_applied, ri.STREAM_QOS)
        self.pub_table = n.create_publisher(ri.DUTY_TABLE_TYPE, ri.DUTY_TABLE, ri.LATCHED_QOS)
        self.pub_offset = n.create_publisher(Float64, ri.DUTY_OFFSET, ri.LATCHED_QOS)
        self.pub_duty = n.create_publisher(Float64, ri.DUTY_COMMAND, ri.COMMAND_QOS)
        self.pub_once = n.create_publisher(ri.PLAY_ONCE_TABLE_TYPE, ri.PLAY_ONCE_TABLE, ri.LATCHED_QOS)
        self.stop_client = n.create_client(Trigger, ri.STOP_SERVICE)
        self.lifecycle = n.create_client(ChangeState, "arduino_bridge/change_state")
        self.params = n.create_client(SetParameters, "arduino_bridge/set_parameters")

    def _on_applied(self, msg) -> None:
        t, v = ri.unpack_samples(msg)
        self.applied.extend(zip(t.tolist(), v.tolist(), strict=True))

    def spin_until(self, predicate: Callable[[], bool], timeout_s: float = 15.0, what: str = "") -> None:
        deadline = time.monotonic() + timeout_s
        while not predicate():
            if time.monotonic() > deadline:
                last = self.status[-1] if self.status else None
                raise TimeoutError(f"{what or predicate} not within {timeout_s} s; last status {last}")
            self.executor.spin_once(timeout_sec=0.05)

    def spin_for(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.05)

    def last(self) -> dict:
        return self.status[-1] if self.status else {}

    def call(self, client, request, timeout_s: float = 10.0):
        if not client.wait_for_service(timeout_sec=timeout_s):
            raise TimeoutError(f"service {client.srv_name} not available")
        future = client.call_async(request)
        self.spin_until(future.done, timeout_s, f"answer of {client.srv_name}")
        return future.result()

    def transition(self, transition_id: int) -> bool:
        req = ChangeState.Request()
        req.transition = Transition(id=transition_id)
        return self.call(self.lifecycle, req).success

    def set_parameter(self, name: str, value: Any):
        req = SetParameters.Request()
        req.parameters = [Parameter(name, value=value).to_parameter_msg()]
        result = self.call(self.params, req).results[0]
        return result

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


__all__ = ["BridgeProcess", "ParameterMsg", "Probe"]

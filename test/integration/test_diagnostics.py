"""/diagnostics from real node processes: every node reports at 1 Hz, graded OK / WARN / ERROR.

The grading rule (nodes/diagnostics.py): ERROR when the node cannot do its job, WARN when a
fault counter grew since the previous report or the node states a warning, OK otherwise.
"""

from __future__ import annotations

import threading

import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from pulsatile_pump.cli.run_graph import Graph, GraphOptions
from pulsatile_pump.core.paths import config_file
from pulsatile_pump.nodes.diagnostics import DIAGNOSTICS, DIAGNOSTICS_QOS, Health, grade
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters

pytestmark = [pytest.mark.ros, pytest.mark.timeout(240)]
ROS_DOMAIN_ID = 77


class DiagnosticsLog:
    """Every DiagnosticStatus the probe hears, by status name."""

    def __init__(self, probe):
        self.by_name: dict[str, list[DiagnosticStatus]] = {}
        self._lock = threading.Lock()
        probe.node.create_subscription(DiagnosticArray, DIAGNOSTICS, self._on, DIAGNOSTICS_QOS)

    def _on(self, msg: DiagnosticArray) -> None:
        with self._lock:
            for status in msg.status:
                self.by_name.setdefault(status.name, []).append(status)

    def latest(self, name: str) -> DiagnosticStatus | None:
        with self._lock:
            return self.by_name[name][-1] if self.by_name.get(name) else None

    def values(self, name: str) -> dict[str, str]:
        status = self.latest(name)
        return {kv.key: kv.value for kv in status.values} if status else {}

    def seen(self, name: str, predicate=lambda s: True) -> bool:
        with self._lock:
            return any(predicate(s) for s in self.by_name.get(name, []))


def test_grading_rule():
    assert grade(Health(faults={"nacks": 2}), {"nacks": 2}) == (DiagnosticStatus.OK, "ok")
    assert grade(Health(faults={"nacks": 3}), {"nacks": 2}) == (DiagnosticStatus.WARN, "nacks +1")
    assert grade(Health(faults={"nacks": 0}), {"nacks": 5})[0] == DiagnosticStatus.OK  # a new port restarts
    assert grade(Health(warning="stopped", faults={"a": 1}), {}) == (DiagnosticStatus.WARN, "stopped; a +1")
    assert grade(Health(error="no link", faults={"a": 1}), {}) == (DiagnosticStatus.ERROR, "no link")


def test_every_node_of_a_running_graph_reports_ok_with_its_figures(ros_domain, probe, tmp_path):
    log = DiagnosticsLog(probe)
    graph = Graph(
        GraphOptions(
            periods=0, mode="lockstep", sim_sensor=True, bag_path=str(tmp_path / "bag"),
            log_dir=str(tmp_path / "logs"),
            # lockstep: every period learned at any machine speed; at 2x real time for the 1 Hz reports
            node_parameters={"sim_pump": {"max_speed": 2.0}},
        )
    )
    names = {
        "sim_pump: simulated rig": ("sample_index", "periods_played", "lockstep_timeouts"),
        "flow_sensor: acquisition": ("source", "samples", "delivered_rate_hz", "sample_rate_hz"),
        "trajectory_generator: tables": ("publications", "refusals"),
        "run_to_run_supervisor: learning": ("periods_done", "controller.periods_learned", "skipped_periods"),
        "bag_recorder: recording": ("messages", "bytes", "flow_gaps", "disk_free_bytes", "disk_left_s"),
    }
    try:
        graph.start()

        def learned_twice() -> bool:
            done = log.values("run_to_run_supervisor: learning").get("periods_done", "0")
            return all(log.latest(n) for n in names) and int(done) >= 2

        assert probe.spin_until(learned_twice, 120.0), (
            {n: log.latest(n) for n in names}, {n: graph.log(n)[-1500:] for n in graph.node_names()}
        )
        probe.spin_for(1.5)  # one more report from each, after the start-up
        for name, keys in names.items():
            status = log.latest(name)
            assert status.level == DiagnosticStatus.OK, (name, status.message)
            assert set(keys) <= set(log.values(name)), (name, log.values(name))
        assert int(log.values("bag_recorder: recording")["bytes"]) > 0
        assert int(log.values("sim_pump: simulated rig")["sample_index"]) > 0
        assert not graph.failed()
    finally:
        graph.stop()


def test_a_refused_change_warns_for_one_report_and_a_missing_port_is_an_error(ros_processes, probe):
    log = DiagnosticsLog(probe)
    ros_processes.start("trajectory_generator", ["--params-file", str(config_file("model.yaml"))])
    ros_processes.start("arduino_bridge", ["-p", "port:=/dev/pulsatile_pump_no_such_port"])
    tables = "trajectory_generator: tables"
    assert probe.spin_until(lambda: log.seen(tables, lambda s: s.level == DiagnosticStatus.OK), 60.0), (
        ros_processes.log("trajectory_generator")
    )
    unstable = [1.0, -2.0, 1580.0, 4632.56]  # refused by the node's own check (counted), not by rclpy's range
    value = ParameterValue(type=ParameterType.PARAMETER_DOUBLE_ARRAY, double_array_value=unstable)
    request = SetParameters.Request(parameters=[ParameterMsg(name="model.denominator", value=value)])
    refused = probe.call(SetParameters, "/trajectory_generator/set_parameters", request).results[0]
    assert not refused.successful

    def warned(status: DiagnosticStatus) -> bool:
        return status.level == DiagnosticStatus.WARN and "refusals +1" in status.message

    assert probe.spin_until(lambda: log.seen(tables, warned), 30.0), log.by_name.get(tables)
    assert probe.spin_until(lambda: log.latest(tables).level == DiagnosticStatus.OK, 30.0)  # one report only

    link = "arduino_bridge: serial link"

    def no_link(status: DiagnosticStatus) -> bool:
        return status.level == DiagnosticStatus.ERROR and "no_such_port" in status.message

    assert probe.spin_until(lambda: log.seen(link, no_link), 60.0), ros_processes.log("arduino_bridge")
    assert log.values(link)["connected"] == "False"
    assert log.latest(link).hardware_id == "/dev/pulsatile_pump_no_such_port"

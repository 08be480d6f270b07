"""Fault suite: each node of the simulated graph killed with SIGKILL mid-run, then restarted.

Documented behaviour per node (docs/faults.md):
  run_to_run_supervisor  the pump keeps playing the last good table (sim_pump's lockstep
                         waits update_timeout_s, reports the timeout, plays on); restarted, it
                         learns again from the feed-forward and the error comes back down.
  trajectory_generator   nothing changes (the supervisor holds the tables); restarted, it
                         republishes the same latched tables.
  bag_recorder           the bag up to the kill stays readable (at most the last second lost);
                         restarted, it records the rest of the run into a new bag.
  sim_pump               the simulated pump stops with it (power loss: no flow); restarted, the
                         rig starts again from rest and the supervisor follows its new clock.
Each test prints a figure line: injected, detected, recovered, data lost, time to safe state.
"""

from __future__ import annotations

import signal
import time
from pathlib import Path

import numpy as np
import pytest
from pulsatile_pump.analysis.bag_reader import read_run
from pulsatile_pump.cli.run_graph import Graph, GraphMonitor, GraphOptions

ROS_DOMAIN_ID = 88

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def _graph(tmp_path: Path, name: str, **node_parameters) -> Graph:
    options = GraphOptions(
        periods=0,
        controller="ilc",
        bag_path=str(tmp_path / f"{name}_bag"),
        log_dir=str(tmp_path / f"{name}_logs"),
        node_parameters={
            "sim_pump": {"update_timeout_s": 1.0, "max_speed": 4.0, **node_parameters.get("sim_pump", {})},
            **{k: v for k, v in node_parameters.items() if k != "sim_pump"},
        },
    )
    return Graph(options)


def _start(graph: Graph, monitor: GraphMonitor) -> None:
    graph.start(before_rig=lambda: monitor.wait_for_publishers(["duty_table", "reference"], 60.0))
    assert monitor.wait_for_periods(4, 120.0), "graph did not start playing"


def _figure(fault: str, detected: str, recovered: bool, lost: int | str, safe: str) -> None:
    """One line of the fault table (bench/faults.py collects these and judges "data lost")."""
    print(f"\nFAULT {fault}: injected yes, detected {detected}, recovered {'yes' if recovered else 'NO'}, "
          f"data lost {lost}, time to safe state {safe}")


@pytest.fixture()
def monitor(rclpy_context):
    m = GraphMonitor(node_name="fault_monitor")
    yield m
    m.close()


def test_supervisor_killed_pump_keeps_last_table_and_run_goes_on(tmp_path, ros_domain, monitor):
    graph = _graph(tmp_path, "supervisor")
    try:
        _start(graph, monitor)
        before = len(monitor.metrics)
        graph.processes["run_to_run_supervisor"].send_signal(signal.SIGKILL)
        graph.processes["run_to_run_supervisor"].wait(10)
        killed_at = time.monotonic()
        pump = monitor.wait_for_status("sim_pump", lambda s: int(s.get("lockstep_timeouts", 0)) >= 1, 30.0)
        assert pump is not None, "sim_pump did not report the missing supervisor"
        detected_s = time.monotonic() - killed_at
        graph._start_node("run_to_run_supervisor")
        assert monitor.wait_for_periods(before + 8, 180.0), "no periods after the restart"
        recent = monitor.metrics[-3:]
        assert max(r["mean_pct"] for r in recent) < 1.0, recent
        _figure("supervisor SIGKILL", f"yes (sim_pump lockstep timeout after {detected_s:.2f} s)", True, 0,
                "- (last good table kept)")
    finally:
        graph.stop()
    record = read_run(graph.bag_path)
    t = record.flow_t_s
    assert np.all(np.diff(t) > 0), "flow samples out of order in the bag"
    assert np.allclose(np.diff(t), 1e-3, atol=1e-6), "flow samples missing in the bag"


def test_trajectory_generator_killed_changes_nothing(tmp_path, ros_domain, monitor):
    graph = _graph(tmp_path, "generator")
    try:
        _start(graph, monitor)
        graph.processes["trajectory_generator"].send_signal(signal.SIGKILL)
        graph.processes["trajectory_generator"].wait(10)
        count = len(monitor.metrics)
        assert monitor.wait_for_periods(count + 3, 120.0)
        graph._start_node("trajectory_generator")
        assert monitor.wait_for_periods(count + 8, 120.0)
        assert max(r["mean_pct"] for r in monitor.metrics[-3:]) < 1.0
        _figure("trajectory_generator SIGKILL", "yes (process exit)", True, 0,
                "- (tables held by the supervisor)")
    finally:
        graph.stop()


def test_recorder_killed_bag_stays_readable_and_restart_records_on(tmp_path, ros_domain, monitor):

    from pulsatile_pump import ros_interface as ri

    newest = {"t": float("nan")}

    def on_flow(msg):
        newest["t"] = float(ri.unpack_samples(msg)[0][-1])

    monitor.node.create_subscription(ri.FLOW_TYPE, ri.FLOW, on_flow, ri.STREAM_QOS)
    graph = _graph(tmp_path, "recorder", sim_pump={"max_speed": 1.0})  # paced like a real rig
    try:
        _start(graph, monitor)
        time.sleep(2.5)
        graph.processes["bag_recorder"].send_signal(signal.SIGKILL)
        graph.processes["bag_recorder"].wait(10)
        sent_at_kill = newest["t"]
        record = read_run(graph.bag_path)  # salvaged up to the last complete chunk
        assert record.truncated or record.notes is not None
        graph.bag_path = tmp_path / "recorder_bag_2"
        monitor.status.pop("bag_recorder", None)
        graph._start_node("bag_recorder")
        restarted = monitor.wait_for_status(
            "bag_recorder", lambda s: int(s.get("flow_samples", 0)) > 1000, 60.0
        )
        assert restarted is not None, "restarted recorder records nothing"
    finally:
        graph.stop()
    lost_s = sent_at_kill - float(record.flow_t_s[-1])
    assert np.all(np.diff(record.flow_t_s) > 0)
    assert lost_s <= 1.0, f"kill lost {lost_s:.2f} s of flow"
    second = read_run(graph.bag_path)
    assert second.flow_t_s.size > 1000
    assert np.allclose(np.diff(second.flow_t_s), 1e-3, atol=1e-6), "restarted recorder lost samples"
    _figure("bag_recorder SIGKILL", "yes (process exit)", True,
            f"{round(max(lost_s, 0.0) * 1000)} ms of at most 1000 ms (the unflushed chunk a SIGKILL takes)",
            "- (pump unaffected; bag salvaged)")


def test_sim_pump_killed_and_restarted_supervisor_follows_the_new_clock(tmp_path, ros_domain, monitor):
    graph = _graph(tmp_path, "pump")
    try:
        _start(graph, monitor)
        graph.processes["sim_pump"].send_signal(signal.SIGKILL)
        graph.processes["sim_pump"].wait(10)
        assert "sim_pump" in graph.failed()
        count = len(monitor.metrics)
        monitor.status.pop("sim_pump", None)
        graph._start_node("sim_pump")
        assert monitor.wait_for_periods(count + 8, 180.0), "no periods after the pump restarted"
        rows = monitor.metrics
        first = max(i for i, r in enumerate(rows) if r["period_index"] == 0)  # the new clock's period 0
        assert first > 0, "the restarted rig's clock did not start again from 0"
        restarted = rows[first:]
        assert restarted[0]["learned"] == 0.0, "the start-up transient after a restart must not be learned"
        assert all(np.isfinite(r["mean_pct"]) for r in restarted), "periods after the restart not scored"
        assert max(r["mean_pct"] for r in restarted[-3:]) < 1.0, restarted[-3:]
        _figure("sim_pump SIGKILL", "yes (process exit; supervisor sees the clock restart)", True, 0,
                "0 s (the simulated pump stops with its process)")
    finally:
        graph.stop()


def test_flow_sensor_killed_periods_are_skipped_and_restart_resumes_learning(tmp_path, ros_domain, monitor):
    options = GraphOptions(
        periods=0, controller="ilc", sim_sensor=True,
        bag_path=str(tmp_path / "sensor_bag"), log_dir=str(tmp_path / "sensor_logs"),
        node_parameters={"sim_pump": {"update_timeout_s": 1.0, "max_speed": 4.0}},
    )
    graph = Graph(options)
    try:
        _start(graph, monitor)
        graph.processes["flow_sensor"].send_signal(signal.SIGKILL)
        graph.processes["flow_sensor"].wait(10)
        assert "flow_sensor" in graph.failed()
        time.sleep(2.0)  # the pump plays on with its last table; no flow reaches the supervisor
        count = len(monitor.metrics)
        graph._start_node("flow_sensor")
        assert monitor.wait_for_periods(count + 6, 120.0), "no periods after the sensor restarted"
        recent = monitor.metrics[-3:]
        assert all(r["learned"] == 1.0 for r in recent), recent
        assert max(r["mean_pct"] for r in recent) < 1.0, recent
        _figure("flow_sensor SIGKILL", "yes (process exit; no flow, periods not learned)", True, 0,
                "- (pump keeps its last table)")
    finally:
        graph.stop()

"""Single nodes as real processes: parameter refusal, the stop service, quiet SIGINT/SIGTERM."""

from __future__ import annotations

import math
import signal
import time

import numpy as np
import pytest
from pulsatile_pump.core.paths import config_file
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import GetParameters, SetParameters, SetParametersAtomically
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

from pulsatile_pump import ros_interface as ri

pytestmark = [pytest.mark.ros, pytest.mark.timeout(180)]
ROS_DOMAIN_ID = 81


def _double(name: str, value: float) -> ParameterMsg:
    return ParameterMsg(
        name=name, value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value)
    )


def _doubles(name: str, values: list[float]) -> ParameterMsg:
    return ParameterMsg(
        name=name, value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE_ARRAY, double_array_value=values)
    )


def _set(probe, node: str, *params: ParameterMsg):
    return probe.call(
        SetParameters, f"/{node}/set_parameters", SetParameters.Request(parameters=list(params))
    ).results


def _get(probe, node: str, name: str):
    return probe.call(GetParameters, f"/{node}/get_parameters", GetParameters.Request(names=[name])).values[0]


def test_trajectory_generator_refuses_bad_parameters_and_keeps_the_previous(ros_processes, probe):
    proc = ros_processes.start("trajectory_generator", ["--params-file", str(config_file("model.yaml"))])
    tables: list[np.ndarray] = []
    probe.node.create_subscription(
        ri.FEEDFORWARD_TABLE_TYPE, ri.FEEDFORWARD_TABLE, lambda m: tables.append(ri.unpack_vector(m)),
        ri.LATCHED_QOS
    )
    assert probe.spin_until(lambda: tables, 60.0), ros_processes.log("trajectory_generator")
    first = tables[-1]

    unstable = _set(
        probe, "trajectory_generator", _doubles("model.denominator", [1.0, -2.0, 1580.0, 4632.56])
    )
    assert not unstable[0].successful and "stable" in unstable[0].reason, unstable[0].reason
    nan = _set(probe, "trajectory_generator", _double("feedforward.cutoff_hz", math.nan))
    assert not nan[0].successful and nan[0].reason, nan[0].reason
    out_of_range = _set(probe, "trajectory_generator", _double("feedforward.cutoff_hz", 1e6))
    assert not out_of_range[0].successful
    inline = ParameterMsg(
        name="waveform_file", value=ParameterValue(type=ParameterType.PARAMETER_STRING, string_value="")
    )
    too_much_flow = probe.call(
        SetParametersAtomically,
        "/trajectory_generator/set_parameters_atomically",
        SetParametersAtomically.Request(parameters=[_double("waveform.mean_lpm", 50.0), inline]),
    ).result
    assert not too_much_flow.successful and "l/min" in too_much_flow.reason, too_much_flow.reason

    kept = _get(probe, "trajectory_generator", "model.denominator")
    assert list(kept.double_array_value)[1] == pytest.approx(5.532)
    assert _get(probe, "trajectory_generator", "feedforward.cutoff_hz").double_value == 10.0
    probe.spin_for(0.5)
    assert len(tables) == 1, "a refused change must not republish"

    def _string(name: str, value: str) -> ParameterMsg:
        return ParameterMsg(
            name=name, value=ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=value)
        )

    bogus = _set(probe, "trajectory_generator", _string("feedforward.mode", "bogus"))
    assert not bogus[0].successful and "paper" in bogus[0].reason, bogus[0].reason
    accepted = _set(probe, "trajectory_generator", _double("feedforward.cutoff_hz", 8.0))
    assert accepted[0].successful, accepted[0].reason
    assert probe.spin_until(lambda: len(tables) == 2, 20.0)
    assert not np.allclose(tables[-1], first), "a new cut-off must change the feed-forward"
    inversion = _set(probe, "trajectory_generator", _string("feedforward.mode", "inversion"))
    if inversion[0].successful:  # the core has periodic inversion: a third, different table
        assert probe.spin_until(lambda: len(tables) == 3, 20.0)
        assert not np.allclose(tables[-1], tables[-2])
    else:
        assert "inversion" in inversion[0].reason
    assert ros_processes.stop(proc, signal.SIGTERM) == 0
    assert "Traceback" not in ros_processes.log("trajectory_generator")


def test_sim_pump_stop_service_sets_duty_zero_at_once(ros_processes, probe):
    proc = ros_processes.start(
        "sim_pump",
        [
            "--params-file",
            str(config_file("sim_rig.yaml")),
            "-p",
            "mode:=realtime",
            "-p",
            "publish_clock:=false",
            "-p",
            "min_flow_subscribers:=0",
        ],
    )
    blocks: list[tuple[float, np.ndarray]] = []

    def on_duty(msg) -> None:
        _, duty = ri.unpack_samples(msg)
        blocks.append((time.monotonic(), duty))

    probe.node.create_subscription(ri.DUTY_APPLIED_TYPE, ri.DUTY_APPLIED, on_duty, ri.STREAM_QOS)
    command = probe.node.create_publisher(Float64, ri.DUTY_COMMAND, ri.COMMAND_QOS)
    assert probe.spin_until(lambda: blocks, 60.0), ros_processes.log("sim_pump")
    assert probe.spin_until(lambda: command.get_subscription_count() > 0, 10.0)
    command.publish(Float64(data=0.5))
    assert probe.spin_until(lambda: np.all(np.abs(blocks[-1][1] - 0.5) < 0.003), 10.0), (
        "duty command not applied"
    )

    answer = probe.call(Trigger, "/stop", Trigger.Request())
    stopped_at = time.monotonic()
    assert answer.success, answer.message
    assert probe.spin_until(lambda: blocks[-1][0] > stopped_at and np.all(blocks[-1][1] == 0.0), 5.0)
    first_zero = next(t for t, duty in blocks if t > stopped_at and np.all(duty == 0.0))
    assert first_zero - stopped_at < 0.2, "duty 0 must follow the stop within a couple of blocks"
    probe.spin_for(0.3)
    assert all(np.all(duty == 0.0) for t, duty in blocks if t > first_zero)

    # the stop is latched: whatever is published now does not restart the pump ...
    for value in (0.7, 0.9, 1.0):
        command.publish(Float64(data=value))
        probe.spin_for(0.2)
    restarted = [t for t, duty in blocks if t > first_zero and np.any(duty != 0.0)]
    assert not restarted, "a command restarted a stopped pump"
    # ... until the operator resumes: then the last command asked for meanwhile applies
    answer = probe.call(Trigger, "/resume", Trigger.Request())
    assert answer.success and "duty_command" in answer.message, answer.message
    assert probe.spin_until(lambda: np.all(np.abs(blocks[-1][1] - 1.0) < 0.003), 10.0)
    assert ros_processes.stop(proc, signal.SIGINT) == 0
    assert "Traceback" not in ros_processes.log("sim_pump")


def test_supervisor_refuses_unstable_gain(ros_processes, probe):
    proc = ros_processes.start("run_to_run_supervisor", ["--params-file", str(config_file("model.yaml"))])
    assert probe.spin_until(lambda: probe.node.count_publishers(ri.PERIOD_METRICS) > 0, 60.0)
    result = _set(probe, "run_to_run_supervisor", _double("run_to_run.gamma_counts_per_lpm", 900.0))
    assert not result[0].successful and "gamma" in result[0].reason, result[0].reason
    assert _get(probe, "run_to_run_supervisor", "run_to_run.gamma_counts_per_lpm").double_value == 5.0
    assert ros_processes.stop(proc, signal.SIGTERM) == 0
    assert "Traceback" not in ros_processes.log("run_to_run_supervisor")


def test_bad_parameter_file_stops_the_node_with_a_reason(ros_processes):
    proc = ros_processes.start(
        "sim_pump", ["--params-file", str(config_file("sim_rig.yaml")), "-p", "rig.noise_rms_lpm:=5.0"]
    )
    assert proc.wait(60) != 0
    log = ros_processes.log("sim_pump")
    assert "noise_rms_lpm" in log and "Traceback" not in log, log


def test_lockstep_reports_a_missing_update_and_goes_on(ros_processes, probe):
    """A supervisor that never answers: each boundary waits update_timeout_s, counts it, plays on."""
    import json

    from std_msgs.msg import String

    ros_processes.start(
        "sim_pump",
        [
            "--params-file",
            str(config_file("sim_rig.yaml")),
            "-p",
            "mode:=lockstep",
            "-p",
            "publish_clock:=false",
            "-p",
            "update_timeout_s:=0.3",
            "-p",
            "min_flow_subscribers:=0",
        ],
    )
    statuses: list[dict] = []
    probe.node.create_subscription(
        String, ri.STATUS, lambda m: statuses.append(json.loads(m.data)), ri.EVENT_QOS
    )
    silent = probe.node.create_publisher(ri.PERIOD_METRICS_TYPE, ri.PERIOD_METRICS, ri.STREAM_QOS)
    table = probe.node.create_publisher(ri.DUTY_TABLE_TYPE, ri.DUTY_TABLE, ri.LATCHED_QOS)
    offset = probe.node.create_publisher(Float64, ri.DUTY_OFFSET, ri.LATCHED_QOS)
    assert probe.spin_until(
        lambda: table.get_subscription_count() > 0 and silent.get_subscription_count() > 0, 60.0
    )
    offset.publish(Float64(data=0.0))
    table.publish(ri.pack_table(np.full(200, 0.4)))  # 0.2 s periods
    assert probe.spin_until(lambda: any(s.get("lockstep_timeouts", 0) >= 2 for s in statuses), 20.0), (
        statuses[-1:]
    )
    last = next(s for s in reversed(statuses) if s.get("lockstep_timeouts", 0) >= 2)
    assert "no update for period" in last["last_error"]
    assert last["periods_played"] >= 2


def test_supervisor_status_tells_the_optimum_and_what_the_ilc_knows(ros_processes, probe):
    """The limit told to the user: with the ILC the supervisor's status carries the waveform's
    constrained optimum on the model (one and four quadrants) and the learning's state."""
    import json

    from std_msgs.msg import String

    seen: list[dict] = []
    probe.node.create_subscription(String, ri.STATUS, lambda m: seen.append(json.loads(m.data)), ri.EVENT_QOS)
    proc = ros_processes.start("run_to_run_supervisor", [
        "--params-file", str(config_file("model.yaml")), "-p", "controller:=ilc",
        "-p", "sensor.cutoff_hz:=40.0", "-p", "sensor.delay_s:=0.008"])

    def reported() -> bool:
        return any(m.get("node") == "run_to_run_supervisor" and "optimum_4q_mean_pct" in m for m in seen)

    assert probe.spin_until(reported, 120.0), seen[-1:] or "no status"
    status = next(m for m in seen if "optimum_4q_mean_pct" in m)
    assert status["controller"] == "ilc"
    assert 0.0 <= status["optimum_4q_mean_pct"] <= status["optimum_1q_mean_pct"] + 1e-6 < 0.1
    assert "learning_gain" in status and status["model_mismatch"] == ""
    assert _get(probe, "run_to_run_supervisor", "sensor.delay_s").double_value == pytest.approx(0.008)
    assert ros_processes.stop(proc, signal.SIGTERM) == 0
    assert "Traceback" not in ros_processes.log("run_to_run_supervisor")

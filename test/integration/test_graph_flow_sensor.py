"""flow_sensor: without NI-DAQmx it stops and says what to install; with source sim it carries the graph."""

from __future__ import annotations

import numpy as np
import pytest
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState

pytestmark = [pytest.mark.ros, pytest.mark.timeout(300)]
ROS_DOMAIN_ID = 83
PERIODS = 3
SEED = 5


def _daq_runtime_present() -> bool:
    try:
        import nidaqmx
        import nidaqmx.errors

        nidaqmx.Task().close()
        return True
    except Exception:
        return False


@pytest.mark.skipif(_daq_runtime_present(), reason="NI-DAQmx is installed here")
def test_daq_source_without_runtime_stops_with_install_hint(ros_processes):
    proc = ros_processes.start("flow_sensor", ["-p", "source:=daq"])
    assert proc.wait(60) != 0
    log = ros_processes.log("flow_sensor")
    assert "NI-DAQmx" in log and "install" in log, log
    assert "Traceback" not in log, log


def _analog_block(t, volts, *more_rows):
    """A sim/analog message (sim_pump's DAQ wires): rows time s, flow V, sync V (0), then any
    further inputs (pressure transducers' V)."""
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension

    n = len(t)
    rows = [t, volts, np.zeros(n), *more_rows]
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label="time_s,flow_volts,sync_volts", size=len(rows),
                                          stride=len(rows) * n),
                      MultiArrayDimension(label="sample", size=n, stride=n)]
    msg.data = np.concatenate([np.asarray(r, dtype=float) for r in rows]).tolist()
    return msg


def test_lifecycle_deactivate_stops_flow_and_activate_resumes(ros_processes, probe):
    from std_msgs.msg import Float64MultiArray

    from pulsatile_pump import ros_interface as ri

    ros_processes.start("flow_sensor", ["-p", "source:=sim"])
    state = probe.call(GetState, "/flow_sensor/get_state", GetState.Request())
    assert state.current_state.label == "active"
    answer = probe.call(
        ChangeState,
        "/flow_sensor/change_state",
        ChangeState.Request(transition=Transition(id=Transition.TRANSITION_DEACTIVATE)),
    )
    assert answer.success
    assert (
        probe.call(GetState, "/flow_sensor/get_state", GetState.Request()).current_state.label == "inactive"
    )
    # inactive: analog blocks arriving are not published as flow
    flows: list = []
    probe.node.create_subscription(ri.FLOW_TYPE, ri.FLOW, flows.append, ri.STREAM_QOS)
    analog = probe.node.create_publisher(Float64MultiArray, "sim/analog", ri.STREAM_QOS)
    assert probe.spin_until(lambda: analog.get_subscription_count() > 0, 20.0)
    block = _analog_block([0.0, 0.001], [1.0, 1.0])
    analog.publish(block)
    probe.spin_for(1.0)
    assert not flows
    answer = probe.call(
        ChangeState,
        "/flow_sensor/change_state",
        ChangeState.Request(transition=Transition(id=Transition.TRANSITION_ACTIVATE)),
    )
    assert answer.success
    analog.publish(block)
    assert probe.spin_until(lambda: flows, 10.0)
    t, q = ri.unpack_samples(flows[-1])
    assert list(t) == [0.0, 0.001]
    assert flows[-1].sample_period_s == 0.001 and flows[-1].rig_time_s == 0.0
    assert q[0] * ri.LPM_PER_M3S == pytest.approx(1.0)  # scale 1 l/min per V, offset 0


def test_graph_through_flow_sensor_equals_core(ros_env, rclpy_context, tmp_path):
    from pulsatile_pump.cli.run_graph import GraphOptions, run
    from test_graph import core_errors

    options = GraphOptions(periods=PERIODS, seed=SEED, bag_path=str(tmp_path / "bag"), sim_sensor=True)
    rows, graph = run(options, timeout_s=180.0, quiet=True)
    assert len(rows) >= PERIODS, graph.log("flow_sensor") + graph.log("sim_pump")
    for row, result in zip(rows[:PERIODS], core_errors(SEED, PERIODS), strict=True):
        assert row["samples"] == 1000
        assert row["start_time_s"] == pytest.approx(result.start_time_s, abs=1e-12)  # cut on the DAQ clock
        assert row["mean_pct"] == pytest.approx(result.error.mean_pct, rel=1e-9)
        assert row["max_pct"] == pytest.approx(result.error.max_pct, rel=1e-9)
    assert all(code == 0 for code in graph.exit_codes.values()), graph.exit_codes
    from test_graph import _flow_times_rosbags

    times = _flow_times_rosbags(tmp_path / "bag")  # the recorder has flow_sensor's samples too
    np.testing.assert_allclose(times[: PERIODS * 1000], np.arange(PERIODS * 1000) / 1000.0, atol=1e-9)


def test_filter_setting_other_than_the_transonics_is_refused_with_the_allowed_values(ros_processes):
    proc = ros_processes.start("flow_sensor", ["-p", "source:=sim", "-p", "sensor.cutoff_hz:=50.0"])
    assert proc.wait(60) != 0
    log = ros_processes.log("flow_sensor")
    assert "sensor.cutoff_hz" in log and "10, 40, 100, 160" in log, log
    assert "Traceback" not in log, log


def test_simulated_meter_applies_its_filter_and_delay_and_reports_them(ros_processes, probe):
    import json

    from pulsatile_pump.core.sensor import SensorDynamics, SensorLine
    from std_msgs.msg import Float64MultiArray, String

    from pulsatile_pump import ros_interface as ri

    ros_processes.start("flow_sensor", ["-p", "source:=sim", "-p", "sensor.simulate:=true",
                                        "-p", "sensor.cutoff_hz:=40.0", "-p", "sensor.delay_s:=0.003"])
    statuses: list = []
    flows: list = []
    probe.node.create_subscription(String, ri.STATUS, statuses.append, ri.EVENT_QOS)
    probe.node.create_subscription(ri.FLOW_TYPE, ri.FLOW, flows.append, ri.STREAM_QOS)
    analog = probe.node.create_publisher(Float64MultiArray, "sim/analog", ri.STREAM_QOS)
    assert probe.spin_until(lambda: analog.get_subscription_count() > 0 and statuses, 30.0)
    status = json.loads(statuses[-1].data)
    assert status["sensor"] == {"cutoff_hz": 40.0, "order": 2, "delay_s": 0.003, "simulated": True}
    n = 100
    t = np.arange(n) / 1000.0
    volts = np.where(np.arange(n) >= 20, 1.0, 0.0)  # a step of 1 l/min (scale 1 l/min per V)
    analog.publish(_analog_block(t, volts))
    assert probe.spin_until(lambda: flows, 10.0)
    _, q = ri.unpack_samples(flows[-1])
    expected = SensorLine(SensorDynamics(40.0, 2, 0.003), 1000.0, 0.0).run(volts)
    np.testing.assert_allclose(q * ri.LPM_PER_M3S, expected, atol=1e-12)
    assert np.all(q[:23] == 0.0) and q[23] > 0.0  # 3 samples late, then the filter's rise


def test_pressure_channels_calibrated_decimated_and_stamped_like_the_flow(ros_processes, probe):
    """Two transducers (V -> Pa by their own calibration) come out on pressure/<name> as
    FluidPressure at pressure.rate_hz: means over 10 ms windows of the sample grid, stamped at each
    window's centre on the flow's rig-clock mapping."""
    from std_msgs.msg import Float64MultiArray

    from pulsatile_pump import ros_interface as ri

    ros_processes.start("flow_sensor", [
        "-p", "source:=sim", "-p", "pressure.channels:=['Dev1/ai2', 'Dev1/ai3']",
        "-p", "pressure.names:=['inlet', 'outlet']", "-p", "pressure.pa_per_volt:=[1000.0, 2000.0]",
        "-p", "pressure.offset_pa:=[100.0, -50.0]", "-p", "pressure.rate_hz:=100.0"])
    flows: list = []
    got: dict[str, list] = {"inlet": [], "outlet": []}
    probe.node.create_subscription(ri.FLOW_TYPE, ri.FLOW, flows.append, ri.STREAM_QOS)
    for name in got:
        probe.node.create_subscription(ri.PRESSURE_TYPE, f"pressure/{name}", got[name].append, ri.STREAM_QOS)
    analog = probe.node.create_publisher(Float64MultiArray, "sim/analog", ri.STREAM_QOS)
    assert probe.spin_until(lambda: analog.get_subscription_count() > 0, 30.0), (
        ros_processes.log("flow_sensor"))
    n = 100
    t = np.arange(n) / 1000.0
    inlet_v, outlet_v = 0.01 * np.arange(n), np.full(n, 0.5)
    analog.publish(_analog_block(t, np.ones(n), inlet_v, outlet_v))
    assert probe.spin_until(lambda: flows and len(got["inlet"]) >= 9 and len(got["outlet"]) >= 9, 20.0), (
        ros_processes.log("flow_sensor"))
    epoch_ns = ri.ns_from_time(flows[0].header.stamp) - round(flows[0].rig_time_s * 1e9)
    inlet = got["inlet"][:9]
    np.testing.assert_allclose([m.fluid_pressure for m in inlet],
                               1000.0 * inlet_v[:90].reshape(9, 10).mean(axis=1) + 100.0, rtol=1e-12)
    centres = [(ri.ns_from_time(m.header.stamp) - epoch_ns) / 1e9 for m in inlet]
    np.testing.assert_allclose(centres, 0.0045 + 0.01 * np.arange(9), atol=2e-9)
    assert all(m.fluid_pressure == pytest.approx(950.0) for m in got["outlet"][:9])
    assert inlet[0].header.frame_id == "flow_sensor/inlet"


def test_pressure_channels_without_a_calibration_each_are_refused(ros_processes):
    proc = ros_processes.start("flow_sensor", [
        "-p", "source:=sim", "-p", "pressure.channels:=['Dev1/ai2', 'Dev1/ai3']",
        "-p", "pressure.names:=['inlet', 'outlet']", "-p", "pressure.pa_per_volt:=[1000.0]",
        "-p", "pressure.offset_pa:=[0.0, 0.0]"])
    assert proc.wait(60) != 0
    log = ros_processes.log("flow_sensor")
    assert "pressure.pa_per_volt has 1 entries for 2 pressure.channels" in log, log

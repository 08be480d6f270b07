"""A load step on the running simulated rig, through the graph, gives the core's numbers.

sim_pump (lockstep) and run_to_run_supervisor (ILC) as processes. The test sets sim_pump's
plant gain 10 % lower together with `plant_change_period` 6 in one atomic parameter change
(nodes/plant_changes.py) before the first sample (so the request lands in time at any machine
speed); the rig changes at the start of period 6, mid-run. Every period's error must equal the core's closed
loop with `changed_rig` at period 6 on the same seed, and the ILC must re-learn the step. A
change a running rig cannot make (the sensor's filter, another plant order) is refused with
the field named, and the run goes on.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

pytestmark = [pytest.mark.ros, pytest.mark.timeout(300)]
ROS_DOMAIN_ID = 79
SEED = 4
STEP_AT = 6
PERIODS = 12
GAIN = 0.9


def stepped_plant():
    from pulsatile_pump.core.control.scenarios import mismatched_plant
    from pulsatile_pump.core.model import paper_model

    return mismatched_plant(paper_model(), gain_factor=GAIN)


def core_results():
    """The core's closed loop on sim_pump's default rig (paper plant, RigConfig defaults)."""
    from pulsatile_pump.core.closed_loop import run_closed_loop
    from pulsatile_pump.core.control.model_keeper import ModelKeepingController
    from pulsatile_pump.core.control.modes import make_controller
    from pulsatile_pump.core.control.refinement_worker import IlcBuilder
    from pulsatile_pump.core.control.scenarios import changed_rig
    from pulsatile_pump.core.model import PumpModel, paper_model
    from pulsatile_pump.core.paths import config_file
    from pulsatile_pump.core.rig import RigConfig, SimulatedRig
    from pulsatile_pump.core.sensor import SensorDynamics
    from pulsatile_pump.core.waveform import FourierWaveform

    rig = SimulatedRig(paper_model(), RigConfig(seed=SEED))
    ilc = make_controller("ilc", PumpModel.load(config_file("model.yaml")),
                          FourierWaveform.from_yaml(config_file("waveforms", "fistula_paper.yaml")),
                          1000.0, sensor=SensorDynamics())
    controller = ModelKeepingController(ilc, IlcBuilder.like(ilc))  # the supervisor's: refinement on
    before = run_closed_loop(rig, controller, STEP_AT)
    return before + run_closed_loop(changed_rig(rig, stepped_plant()), controller, PERIODS - STEP_AT)


def _parameter(name: str, value):
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue

    if isinstance(value, int):
        return Parameter(name=name, value=ParameterValue(type=ParameterType.PARAMETER_INTEGER,
                                                         integer_value=value))
    if isinstance(value, float):
        return Parameter(name=name, value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE,
                                                         double_value=value))
    return Parameter(name=name, value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE_ARRAY,
                                                     double_array_value=[float(v) for v in value]))


def test_load_step_mid_run_equals_the_core_and_is_relearned(ros_processes, probe):
    from rcl_interfaces.srv import SetParameters, SetParametersAtomically
    from std_msgs.msg import String

    from pulsatile_pump import ros_interface as ri

    metrics: list[dict] = []
    status: list[dict] = []
    probe.node.create_subscription(ri.PERIOD_METRICS_TYPE, ri.PERIOD_METRICS,
                                   lambda m: metrics.append(ri.unpack_labelled(m)), ri.STREAM_QOS)
    probe.node.create_subscription(String, ri.STATUS, lambda m: status.append(json.loads(m.data)),
                                   ri.EVENT_QOS)
    ros_processes.start("run_to_run_supervisor", ["-p", "controller:=ilc", "-p", "report_optimum:=false"])
    assert probe.spin_until(lambda: probe.node.count_publishers(ri.PERIOD_METRICS) > 0, 120.0)
    # the pump waits for two flow readers, the supervisor and this probe: the probe subscribes
    # once the step is requested, so the request lands before the first sample at any speed
    ros_processes.start("sim_pump", ["-p", "mode:=lockstep", "-p", "publish_clock:=false",
                                     "-p", f"rig.seed:={SEED}", "-p", f"max_periods:={PERIODS}",
                                     "-p", "min_flow_subscribers:=2", "-p", "start_timeout_s:=300.0"])

    def scored(index: int) -> bool:
        return any(m.get("period_index") == index for m in metrics)

    service = "/sim_pump/set_parameters"
    refused = probe.call(SetParameters, service, SetParameters.Request(
        parameters=[_parameter("rig.sensor_cutoff_hz", 40.0)]), timeout_s=120.0).results[0]
    assert not refused.successful and "read-only" in refused.reason.lower(), refused.reason
    one_pole_more = np.polymul(stepped_plant().denominator, [1.0, 200.0])  # stable, another order
    refused = probe.call(SetParameters, service, SetParameters.Request(
        parameters=[_parameter("plant.denominator", list(one_pole_more))])).results[0]
    assert not refused.successful and "running plant's order" in refused.reason, refused.reason

    step = stepped_plant()
    result = probe.call(SetParametersAtomically, "/sim_pump/set_parameters_atomically",
                        SetParametersAtomically.Request(parameters=[
                            _parameter("plant.numerator", list(step.numerator)),
                            _parameter("plant_change_period", STEP_AT)])).result
    assert result.successful, result.reason
    probe.node.create_subscription(ri.FLOW_TYPE, ri.FLOW, lambda _m: None, ri.STREAM_QOS)
    assert probe.spin_until(lambda: scored(PERIODS - 1), 180.0), ros_processes.log("run_to_run_supervisor")
    assert probe.spin_until(lambda: any(s.get("node") == "sim_pump" and s.get("plant_changes")
                                        for s in status), 30.0)

    change = next(s for s in reversed(status) if s.get("node") == "sim_pump" and s.get("plant_changes"))
    assert [c["period"] for c in change["plant_changes"]] == [STEP_AT], change["plant_changes"]
    assert change["plant_changes"][0]["parameters"] == ["plant.numerator"]
    graph = {int(m["period_index"]): m for m in metrics if m.get("period_index", -1) >= 0}
    expected = core_results()
    for index, result in enumerate(expected):
        assert graph[index]["mean_pct"] == pytest.approx(result.error.mean_pct, rel=1e-9), index
        assert graph[index]["max_pct"] == pytest.approx(result.error.max_pct, rel=1e-9), index
    errors = np.array([r.error.mean_pct for r in expected])
    print(f"\nload step gain x{GAIN} at period {STEP_AT}, mean % per period: "
          + " ".join(f"{e:.2f}" for e in errors))
    assert errors[STEP_AT] > 3 * errors[STEP_AT - 1]  # the step shows
    # and is re-learned within the run (measured flow: the 160 Hz sensor's lag stays in it)
    assert max(errors[-2:]) < min(0.5, errors[STEP_AT] / 5), errors

"""The supervisor's `reidentify` service: a full identification through sim_pump, adopted.

sim_pump (lockstep) simulates a rig that is not the model the supervisor was given (DC gain
x0.8, resonance 7.0 Hz instead of the paper model's 6.3 Hz); the ILC learns a few periods; the
service plays the identification programme through the pump, fits it with the known sensor
taken out, and answers with the model, which must be the rig's; the supervisor's parameters then
hold it and the learning goes on from there (periods keep coming after the programme).
"""

from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest
import yaml

pytestmark = [pytest.mark.ros, pytest.mark.timeout(400)]
ROS_DOMAIN_ID = 92


def rig_plant() -> tuple[list[float], list[float]]:
    """The paper plant with the gain x0.8 and the resonance at 7.0 Hz (damping kept)."""
    wn = 2 * np.pi * 7.0
    zeta = 1.3 / np.sqrt(1580.0)
    denominator = np.polymul([1.0, 2.932], [1.0, 2 * zeta * wn, wn * wn])
    paper_dc = 4617.0 / (2.932 * 1580.0)
    numerator = [0.8 * paper_dc * float(denominator[-1])]
    return numerator, [float(v) for v in denominator]


def start_on_the_rig(ros_processes, probe):
    """The ILC supervisor and sim_pump (lockstep) on the rig_plant(); (supervisor process,
    the period_metrics rows as they come, the count of learned periods)."""
    from pulsatile_pump import ros_interface as ri

    numerator, denominator = rig_plant()
    metrics: list[dict] = []
    probe.node.create_subscription(ri.PERIOD_METRICS_TYPE, ri.PERIOD_METRICS,
                                   lambda m: metrics.append(ri.unpack_labelled(m)), ri.STREAM_QOS)
    supervisor = ros_processes.start("run_to_run_supervisor", ["-p", "controller:=ilc",
                                                               "-p", "report_optimum:=false"])
    ros_processes.start("sim_pump", [
        "-p", "mode:=lockstep", "-p", "publish_clock:=false", "-p", "rig.seed:=3",
        "-p", f"plant.numerator:={numerator}", "-p", f"plant.denominator:={denominator}",
    ])

    def learned() -> int:
        return sum(1 for m in metrics if m.get("learned") == 1.0)

    return supervisor, metrics, learned


def test_reidentify_adopts_the_rig_model(ros_processes, probe, tmp_path):
    from pulsatile_pump.core.model import PumpModel
    from pulsatile_pump.core.yaml_io import flatten
    from std_msgs.msg import String

    from pulsatile_pump import ros_interface as ri

    numerator, denominator = rig_plant()
    models: list[str] = []
    probe.node.create_subscription(String, ri.MODEL, lambda m: models.append(m.data), ri.LATCHED_QOS)
    supervisor, metrics, learned = start_on_the_rig(ros_processes, probe)

    assert probe.spin_until(lambda: learned() >= 3, 120.0), ros_processes.log("run_to_run_supervisor")
    # what a lab types (`ros2 service call` where there is a ros2 CLI): identify --in-graph
    out = tmp_path / "reidentified.yaml"
    caller = subprocess.Popen(
        ["identify", "--in-graph", "--output", str(out), "--service-timeout-s", "200"],
        env=ros_processes.env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )
    probe.spin_until(lambda: caller.poll() is not None, 240.0)  # metrics keep coming in meanwhile
    output, _ = caller.communicate(timeout=30)
    assert caller.returncode == 0, output + ros_processes.log("run_to_run_supervisor")
    params = flatten(next(iter(yaml.safe_load(out.read_text()).values()))["ros__parameters"])
    model = PumpModel.from_parameters(params)
    pair = next(p for p in model.poles if p.imag > 0)
    assert abs(pair) / (2 * np.pi) == pytest.approx(7.0, rel=0.02)
    # identification puts P(0) near 1 and the gain into the map: compare the steady flow
    from pulsatile_pump.core.model import paper_model

    rig = PumpModel(tuple(numerator), tuple(denominator), paper_model().nonlinearity)
    for duty in (0.3, 0.5, 0.7):
        assert model.steady_flow(duty) == pytest.approx(rig.steady_flow(duty), rel=0.03), duty
        assert abs(rig.steady_flow(duty) - paper_model().steady_flow(duty)) > 0.05  # a change it saw
    assert "identified from" in output
    # published on `model`, and the learning resumes on the rig (periods after the programme)
    assert probe.spin_until(lambda: any("re-identified on request" in m for m in models), 20.0)
    before = learned()
    assert probe.spin_until(lambda: learned() >= before + 4, 120.0), ros_processes.log("sim_pump")
    assert supervisor.poll() is None
    after = [m for m in metrics if m.get("learned") == 1.0][before:]
    # the rebuilt ILC starts from rest and learns on the identified model
    assert after[3]["mean_pct"] < 1.0, json.dumps(after)

"""Model refinement during a run, through the graph: the learning goes on, every table in time.

sim_pump (lockstep) plays a rig whose pump gain is 10 % below and whose resonance is 10 %
above the paper model that trajectory_generator and run_to_run_supervisor (ILC, refinement on
by default) are given. The supervisor's model test and the rebuild on the refined model run in
its worker process (core.control.refinement_worker); the refined controller is taken in at the
update after the test's period (lockstep: the rig waits for each update, so the swap period is
fixed whatever the machine's speed). Checked:
  - every period's error equals the core's closed loop with the same keeper, inline, on the same
    rig and seed (so the adoption swapped at the same period, with the same carry-over);
  - at least one adoption, published on `model` with what changed, and the periods after it
    learned; the pump never played a boundary without its update (lockstep_timeouts 0) and
    each period's metrics name one more table than the last (no table held back or doubled);
  - the trajectory generator follows: its next `model` is the refined one and its feed-forward
    is the refined model's.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

pytestmark = [pytest.mark.ros, pytest.mark.timeout(300)]
ROS_DOMAIN_ID = 98
SEED = 3
PERIODS = 10
GAIN, RESONANCE = 0.9, 1.1


def rig_plant():
    from pulsatile_pump.core.control.model_refinement import moved_model
    from pulsatile_pump.core.model import paper_model

    return moved_model(paper_model(), np.log([GAIN, 1.0, RESONANCE, 1.0]), name="stepped")


def core_run():
    """(measured mean % per period, adoption periods) of the core's keeper on the same rig."""
    from pulsatile_pump.core.closed_loop import run_closed_loop
    from pulsatile_pump.core.control.ilc import IlcSettings
    from pulsatile_pump.core.control.model_keeper import ModelKeepingController
    from pulsatile_pump.core.control.refinement_worker import IlcBuilder
    from pulsatile_pump.core.model import PumpModel
    from pulsatile_pump.core.paths import config_file
    from pulsatile_pump.core.rig import RigConfig, SimulatedRig
    from pulsatile_pump.core.sensor import SensorDynamics
    from pulsatile_pump.core.waveform import FourierWaveform

    rig = SimulatedRig(rig_plant(), RigConfig(seed=SEED))
    build = IlcBuilder(1000.0, IlcSettings(), SensorDynamics())  # the supervisor's defaults
    waveform = FourierWaveform.from_yaml(config_file("waveforms", "fistula_paper.yaml"))
    keeper = ModelKeepingController(build(PumpModel.load(config_file("model.yaml")), waveform), build)
    results = run_closed_loop(rig, keeper, PERIODS)
    return [r.error.mean_pct for r in results], [entry["period"] for entry in keeper.history]


def generator_defaults() -> dict:
    from pulsatile_pump.nodes.run_config import control_specs, model_specs, waveform_specs

    return {spec.name: spec.default for spec in waveform_specs() + model_specs() + control_specs()}


def test_adoption_during_a_run(ros_processes, probe):
    import yaml
    from pulsatile_pump.core.yaml_io import flatten
    from pulsatile_pump.nodes.run_config import feedforward_table
    from std_msgs.msg import String

    from pulsatile_pump import ros_interface as ri

    metrics: list[dict] = []
    models: list[dict] = []
    feedforward: list[np.ndarray] = []
    pump_status: list[dict] = []
    probe.node.create_subscription(ri.PERIOD_METRICS_TYPE, ri.PERIOD_METRICS,
                                   lambda m: metrics.append(ri.unpack_labelled(m)), ri.STREAM_QOS)
    probe.node.create_subscription(
        String, ri.MODEL,
        lambda m: models.append(flatten(next(iter(yaml.safe_load(m.data).values()))["ros__parameters"])),
        ri.EVENT_QOS)
    probe.node.create_subscription(ri.FEEDFORWARD_TABLE_TYPE, ri.FEEDFORWARD_TABLE,
                                   lambda m: feedforward.append(np.asarray(m.duty, dtype=float)),
                                   ri.LATCHED_QOS)

    def on_status(msg: String) -> None:
        status = json.loads(msg.data)
        if status.get("node") == "sim_pump":
            pump_status.append(status)

    probe.node.create_subscription(String, ri.STATUS, on_status, ri.EVENT_QOS)
    plant = rig_plant()
    ros_processes.start("trajectory_generator")
    ros_processes.start("run_to_run_supervisor", ["-p", "controller:=ilc", "-p", "report_optimum:=false"])

    def discovered() -> bool:  # the lockstep run is over in seconds: miss none of its rows
        count = probe.node.count_publishers
        return count(ri.PERIOD_METRICS) > 0 and count(ri.MODEL) > 1 and count(ri.FEEDFORWARD_TABLE) > 0

    assert probe.spin_until(discovered, 60.0), ros_processes.log("run_to_run_supervisor")
    probe.spin_for(1.0)  # and they the probe
    ros_processes.start("sim_pump", [
        "-p", "mode:=lockstep", "-p", "publish_clock:=false", "-p", f"rig.seed:={SEED}",
        "-p", f"plant.numerator:={list(plant.numerator)}",
        "-p", f"plant.denominator:={list(plant.denominator)}",
        "-p", "update_timeout_s:=120.0",  # a last guard only: the pump waits for every update
    ])

    def scored() -> list[dict]:
        return [m for m in metrics if m.get("complete") == 1.0]

    assert probe.spin_until(lambda: len(scored()) >= PERIODS, 200.0), ros_processes.log(
        "run_to_run_supervisor")
    expected, adoptions = core_run()
    assert adoptions, "the core adopted no refined model on this rig: the test shows nothing"
    rows = scored()[:PERIODS]
    graph = [row["mean_pct"] for row in rows]
    print(f"adoptions after periods {adoptions}; mean % {np.round(graph, 3).tolist()}; "
          f"supervisor compute ms {np.round([row['compute_ms'] for row in rows], 1).tolist()}")
    assert graph == pytest.approx(expected, rel=1e-9), (graph, expected, adoptions)
    assert all(row["learned"] == 1.0 for row in rows)
    sequences = [row["table_sequence"] for row in rows]
    assert np.all(np.diff(sequences) == 1.0), sequences
    # the adoption on `model`, with what changed, and the generator's echo of it
    assert probe.spin_until(lambda: any("refinement.changes" in m for m in models), 30.0), models
    refined = next(m for m in models if "refinement.changes" in m)
    assert refined["refinement.period_index"] == float(rows[adoptions[0]]["period_index"])
    assert "adopted" in refined["refinement.changes"] and refined["model.name"] == "paper refined"
    model_keys = [k for k in refined if k.startswith("model.")]

    def generator_followed() -> bool:
        return any("refinement.changes" not in m and all(m.get(k) == refined[k] for k in model_keys)
                   for m in models)

    assert probe.spin_until(generator_followed, 30.0), models
    values = {**generator_defaults(), **{k: refined[k] for k in model_keys}}
    _, refined_duty, _, _ = feedforward_table(values)
    _, paper_duty, _, _ = feedforward_table(generator_defaults())
    assert probe.spin_until(lambda: any(np.allclose(table, refined_duty, rtol=0, atol=1e-12)
                                        for table in feedforward), 30.0)
    assert np.max(np.abs(refined_duty - paper_duty)) > 1e-3  # the refined model's, not the start's
    assert probe.spin_until(lambda: bool(pump_status), 30.0)
    assert pump_status[-1]["lockstep_timeouts"] == 0, pump_status[-1]

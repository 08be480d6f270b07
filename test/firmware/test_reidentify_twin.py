"""Identification inside the running lab graph: `run_graph --twin --controller ilc` (bridge on
the firmware ELF in simavr, flow_sensor on the twin's DAQ, trajectory generator, supervisor),
the supervisor's `reidentify` service plays the programme through the firmware as a chained
play-once (it sends no table meanwhile), lines it up with the flow, adopts the model and learns
on from rest: the lab session of README's "Typical lab session" in one graph.

The programme is the 27 s one (testing.short_programme, `reidentify.programme_file`); the model
must have identify_rig's structure on the same plant and lie within bench/identification.py's
tolerances of it; the learning goes on below 1 % mean on the new model.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
import yaml
from twin_helpers import core_identification, twin_domain

pytestmark = [pytest.mark.firmware, pytest.mark.ros, pytest.mark.slow]

SEED = 5
GOALS_PERCENT = {"dc_gain": 2.0, "slow_pole_rad_s": 3.0, "resonance_hz": 1.0, "damping": 15.0}
"""bench/identification.py's tolerances (its GOALS_PERCENT)."""


def characteristics(model) -> dict[str, float]:
    """DC gain, slow (real) pole, resonance and damping of a one-real, one-complex-pair model."""
    poles = np.asarray(model.poles)
    real = poles[np.abs(poles.imag) < 1e-9]
    pair = poles[poles.imag > 1e-9]
    assert real.size == 1 and pair.size == 1, poles
    wn = float(np.abs(pair[0]))
    return {"dc_gain": model.dc_gain, "slow_pole_rad_s": float(-real[0].real),
            "resonance_hz": wn / (2 * np.pi), "damping": float(-pair[0].real / wn)}


def call_reidentify(timeout_s: float):
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor

    from pulsatile_pump_interfaces.srv import Reidentify

    context = Context()
    rclpy.init(context=context)
    try:
        node = rclpy.create_node("reidentify_twin_caller", context=context)
        client = node.create_client(Reidentify, "reidentify")
        assert client.wait_for_service(timeout_sec=60.0), "no reidentify service"
        future = client.call_async(Reidentify.Request())
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        executor.spin_until_future_complete(future, timeout_sec=timeout_s)
        return future.result()
    finally:
        rclpy.try_shutdown(context=context)


def test_reidentify_in_the_running_twin_graph(firmware_built, tmp_path):
    from pulsatile_pump.cli.run_graph import Graph, GraphMonitor, GraphOptions
    from pulsatile_pump.core.model import PumpModel
    from pulsatile_pump.core.yaml_io import flatten
    from pulsatile_pump.testing.short_programme import write_short_programme

    programme = write_short_programme(tmp_path / "identification.yaml")
    began = time.monotonic()
    with twin_domain(67):
        graph = Graph(GraphOptions(
            sim=False, twin=True, controller="ilc", record=False, log_dir=str(tmp_path / "logs"),
            twin_args=["--seed", str(SEED)],
            node_parameters={"run_to_run_supervisor": {"reidentify.programme_file": str(programme)}}))
        monitor = GraphMonitor(node_name="reidentify_twin_monitor")
        try:
            graph.start()
            # the pump plays the ILC's waveform when the call comes: its decay runs into the rest
            assert monitor.wait_for_periods(2, 240.0), graph.log("run_to_run_supervisor")[-3000:]
            answer = call_reidentify(600.0)
            before = len(monitor.metrics)
            # the periods the programme cut come first, unscored (how many depends on when the
            # chain started), then the restart's transient: wait for what is checked, 2 learned
            monitor.wait_for_periods(before + 1000, 240.0, abort=lambda: sum(
                row.get("learned") == 1.0 for row in monitor.metrics[before:]) >= 2)
            after = list(monitor.metrics[before:])
        finally:
            monitor.close()
            graph.stop()
    log = graph.log("run_to_run_supervisor")
    print(f"reidentify through the twin graph: {time.monotonic() - began:.0f} s wall")
    assert answer is not None and answer.success, (answer, log[-3000:])
    line = next(x for x in log.splitlines() if "lined up with the flow" in x)
    print(line)
    print(answer.message)  # with the lining-up's start and rate fitted with the model
    assert "at a sync mark" in line, line
    params = flatten(next(iter(yaml.safe_load(answer.model_yaml).values()))["ros__parameters"])
    model = PumpModel.from_parameters(params)

    core = core_identification(programme, SEED)
    assert (len(model.numerator), len(model.denominator)) == (len(core.model.numerator),
                                                               len(core.model.denominator))
    through, reference = characteristics(model), characteristics(core.model)
    print({name: f"{100 * (through[name] / reference[name] - 1):+.2f} %" for name in GOALS_PERCENT})
    for name, goal in GOALS_PERCENT.items():
        assert abs(100.0 * (through[name] / reference[name] - 1.0)) <= goal, (name, through, reference)
    learned = [row for row in after if row.get("learned") == 1.0]
    print("after:", [round(row["mean_pct"], 3) for row in after])
    # the restart from rest is the supervisor's own: its transient's periods (2 on this model,
    # core.period_cut.transient_periods) are not learned, whatever the gap to the old grid
    scored = [row for row in after if np.isfinite(row["mean_pct"])]
    assert all(row.get("learned") != 1.0 for row in scored[:2]), after
    assert len(learned) >= 2 and all(row["mean_pct"] < 1.0 for row in learned), after

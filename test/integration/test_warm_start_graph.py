"""A heart-rate change at run time through the graph: the ILC keeps what it learned of the plant.

sim_pump (lockstep) and run_to_run_supervisor (ILC) as processes; after four learned periods at
75 beats/min the supervisor's waveform_file is switched to the same waveform at 90. The
supervisor warm-starts the ILC (nodes/model_keeping.py -> core model_keeper.retarget): the
first learned period at the new rate must be far better than a rebuild from rest gives on the
same rig in the core (run_rate_changes, warm=False); the change lands at the boundary after the
period in progress, which the old controller still learns from.
"""

from __future__ import annotations

import pytest

pytestmark = [pytest.mark.ros, pytest.mark.timeout(240)]
ROS_DOMAIN_ID = 93
SEED = 7


def cold_first_period_pct(waveforms) -> tuple[float, float]:
    """(cold, warm) measured mean % of the first period at the new rate, in the core."""
    from pulsatile_pump.core.control.model_keeper import ModelKeepingController, run_rate_changes
    from pulsatile_pump.core.control.modes import make_controller
    from pulsatile_pump.core.model import PumpModel
    from pulsatile_pump.core.paths import config_file
    from pulsatile_pump.core.rig import SimulatedRig
    from pulsatile_pump.core.sensor import SensorDynamics

    found = []
    for warm in (False, True):
        rig = SimulatedRig.load(config_file("sim_rig.yaml"))
        rig.reset(SEED)

        def build(model, waveform):
            return make_controller("ilc", model, waveform, 1000.0, sensor=SensorDynamics())

        keeper = ModelKeepingController(build(PumpModel.load(config_file("model.yaml")), waveforms[0]), build,
                                        refining=False)
        found.append(run_rate_changes(rig, keeper, waveforms, 4, warm)[1][0].error.mean_pct)
    return found[0], found[1]


def test_heart_rate_change_is_warm_started(ros_processes, probe, tmp_path):
    from pulsatile_pump.core.paths import config_file
    from pulsatile_pump.core.waveform import FourierWaveform
    from rcl_interfaces.msg import Parameter as ParameterMsg
    from rcl_interfaces.msg import ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters

    from pulsatile_pump import ros_interface as ri

    base = FourierWaveform.from_yaml(config_file("waveforms", "fistula_paper.yaml"))
    waveforms = [base.scaled(period_s=60.0 / bpm) for bpm in (75.0, 90.0)]
    files = [w.to_yaml(tmp_path / f"fistula_{bpm}.yaml") for w, bpm in zip(waveforms, (75, 90), strict=True)]
    metrics: list[dict] = []
    probe.node.create_subscription(ri.PERIOD_METRICS_TYPE, ri.PERIOD_METRICS,
                                   lambda m: metrics.append(ri.unpack_labelled(m)), ri.STREAM_QOS)
    ros_processes.start("run_to_run_supervisor", ["-p", "controller:=ilc", "-p", "report_optimum:=false",
                                                  "-p", f"waveform_file:={files[0]}"])
    ros_processes.start("sim_pump", ["-p", "mode:=lockstep", "-p", "publish_clock:=false",
                                     "-p", f"rig.seed:={SEED}"])

    def learned(samples: int) -> list[dict]:
        return [m for m in metrics if m.get("learned") == 1.0 and m.get("samples") == samples]

    assert probe.spin_until(lambda: len(learned(800)) >= 4, 120.0), ros_processes.log("run_to_run_supervisor")
    value = ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=str(files[1]))
    result = probe.call(SetParameters, "/run_to_run_supervisor/set_parameters",
                        SetParameters.Request(parameters=[ParameterMsg(name="waveform_file", value=value)]))
    assert result.results[0].successful, result.results[0].reason
    assert probe.spin_until(lambda: len(learned(667)) >= 3, 120.0), ros_processes.log("run_to_run_supervisor")
    cold, warm = cold_first_period_pct(waveforms)
    first = learned(667)[0]
    print(f"first period at 90 bpm: graph {first['mean_pct']:.2f} %, core warm {warm:.2f} %, "
          f"cold {cold:.2f} %")
    assert first["mean_pct"] < 0.5 * cold, (first, cold, warm)
    # the change waits for the period in progress: the old table's periods are all learned
    # (800 samples), the new ones follow without a gap
    last_old = max(m["period_index"] for m in learned(800))
    assert first["period_index"] == last_old + 1, metrics[-8:]

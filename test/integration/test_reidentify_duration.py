"""The `reidentify` service's duration_s: the programme played for that long, a bad one refused.

sim_pump (lockstep) simulates a rig that is not the supervisor's model (DC gain x0.8,
resonance 7.0 Hz instead of the paper model's 6.3 Hz), as test_reidentify.py; the ILC learns a
few periods. A request of 10 s is refused at once, naming duration_s and the range, and the
learning goes on. A request of 75 s plays the staircase and steps as configured and a 17 s
PRBS (core.identification.programme.scaled_to_duration) and answers with the rig's model.
"""

from __future__ import annotations

import re

import numpy as np
import pytest

pytestmark = [pytest.mark.ros, pytest.mark.timeout(400)]
ROS_DOMAIN_ID = 99
DURATION_S = 75.0


def test_reidentify_for_a_duration(ros_processes, probe):
    import yaml
    from pulsatile_pump.core.model import PumpModel
    from pulsatile_pump.core.yaml_io import flatten
    from test_reidentify import start_on_the_rig

    from pulsatile_pump_interfaces.srv import Reidentify

    supervisor, _metrics, learned = start_on_the_rig(ros_processes, probe)

    assert probe.spin_until(lambda: learned() >= 2, 120.0), ros_processes.log("run_to_run_supervisor")
    refused = probe.call(Reidentify, "/reidentify", Reidentify.Request(duration_s=10.0), timeout_s=60.0)
    assert not refused.success
    assert "duration_s = 10.0 is invalid: allowed 0 (the programme as configured, 66 s) or 58..658 s" \
        in refused.message, refused.message
    before = learned()
    assert probe.spin_until(lambda: learned() >= before + 2, 120.0)  # nothing played, learning on

    answer = probe.call(Reidentify, "/reidentify", Reidentify.Request(duration_s=DURATION_S), timeout_s=300.0)
    assert answer.success, answer.message + ros_processes.log("run_to_run_supervisor")
    seconds = float(re.search(r"\(([0-9.]+) s of programme\)", answer.message).group(1))
    print(f"reidentify duration_s {DURATION_S}: {answer.message}")
    assert DURATION_S - 1.0 <= seconds <= DURATION_S + 0.5, answer.message
    model = PumpModel.from_parameters(flatten(next(iter(yaml.safe_load(answer.model_yaml).values()))
                                              ["ros__parameters"]))
    pair = next(p for p in model.poles if p.imag > 0)
    assert abs(pair) / (2 * np.pi) == pytest.approx(7.0, rel=0.02)
    after = learned()
    assert probe.spin_until(lambda: learned() >= after + 2, 120.0), ros_processes.log("sim_pump")
    assert supervisor.poll() is None

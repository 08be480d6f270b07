"""`identify` through the node graph: the programme on `play_once_table`, flow back from sim_pump.

Starts sim_pump (lockstep: faster than real time, no lost samples) and the identify command as
separate processes on ROS_DOMAIN_ID 70 with discovery on loopback only, and checks the model
written. Skipped when the sim_pump node is not in this checkout.
"""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from domains import domain_id
from pulsatile_pump.core.model import PumpModel

REPO = Path(__file__).resolve().parents[2]
DOMAIN = str(domain_id(70))

pytestmark = pytest.mark.skipif(
    not (REPO / "src/pulsatile_pump/pulsatile_pump/nodes/sim_pump.py").exists(),
    reason="the sim_pump node is not in this checkout",
)


def ros_env() -> dict[str, str]:
    env = dict(os.environ)
    env.update(ROS_DOMAIN_ID=DOMAIN, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONUNBUFFERED="1")
    env["PYTHONPATH"] = os.pathsep.join([str(REPO / "src" / "pulsatile_pump"), env.get("PYTHONPATH", "")])
    return env


def stop(process: subprocess.Popen) -> None:
    """SIGINT, then SIGKILL (and the Fast DDS shared-memory files of a killed process)."""
    if process.poll() is not None:
        return
    process.send_signal(signal.SIGINT)
    try:
        process.wait(timeout=10)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait(timeout=5)
        for leftover in Path("/dev/shm").glob(f"*fastrtps*{process.pid}*"):
            leftover.unlink(missing_ok=True)


@pytest.mark.timeout(240)
def test_identify_through_sim_pump(tmp_path):
    env = ros_env()
    pump = subprocess.Popen(
        [sys.executable, "-m", "pulsatile_pump.nodes.sim_pump", "--ros-args",
         "-p", "mode:=lockstep", "-p", "publish_clock:=false", "-p", "rig.seed:=11"],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )
    try:
        time.sleep(1.0)
        assert pump.poll() is None, pump.stdout.read() if pump.stdout else "sim_pump exited"
        out = tmp_path / "model.yaml"
        run = subprocess.run(
            [sys.executable, "-m", "pulsatile_pump.cli.identify", "--output", str(out),
             "--folder", str(tmp_path / "run"), "--timeout-s", "60", "--no-figures",
             "--sensor-from", str(REPO / "config" / "sim_rig.yaml")],  # the meter sim_pump simulates
            env=env, capture_output=True, text=True, timeout=200,
        )
        assert run.returncode == 0, run.stdout + run.stderr
        assert "step 23/23" in run.stderr  # progress was shown
        model = PumpModel.load(out)
        assert "cutoff_hz: 160.0" in out.read_text()  # the sensor taken out, beside the model
        pair = next(p for p in model.poles if p.imag > 0)
        assert abs(pair) / (2 * np.pi) == pytest.approx(np.sqrt(1580.0) / (2 * np.pi), rel=0.01)
        slow = min(-p.real for p in model.poles if abs(p.imag) < 1e-9)
        assert slow == pytest.approx(2.932, rel=0.03)
        assert (tmp_path / "run" / "identification_data.npz").exists()
    finally:
        stop(pump)

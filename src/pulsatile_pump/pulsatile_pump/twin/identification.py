"""`identify` in graph mode through the twin: the rig's nodes against the firmware ELF, the
identify command as its own process (bench/twin.py, test/firmware/test_identify_twin.py).

Only arduino_bridge and flow_sensor run (nothing else publishes a table while the programme
plays): the bridge feeds the programme to the firmware as a chained play-once, flow_sensor reads
the twin's DAQ and its sync input, identify lines the programme up with the flow.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from ..cli.run_graph import Graph, GraphMonitor, GraphOptions
from .config import TwinConfig


class RigNodes(Graph):
    """The rig's nodes only: the bridge (on the twin's pty) and the flow sensor (the twin's DAQ)."""

    def node_names(self) -> list[str]:
        return ["arduino_bridge", "flow_sensor"]


@dataclass
class IdentifyRun:
    """What one identify run through the twin gave."""

    report: dict
    """identify's report.json (parameters, order selection, ...)."""
    model_file: Path
    stderr: str
    bridge_status: dict
    """arduino_bridge's last status (play_once progress, chain_underruns)."""
    twin_dir: Path
    wall_s: float


def _play_once_state(monitor: GraphMonitor) -> str | None:
    return (monitor.status.get("arduino_bridge", {}).get("play_once") or {}).get("state")


def identify_through_twin(work: Path, config_file: Path, twin_args: list[str], timeout_s: float = 900.0,
                          ) -> IdentifyRun:
    """Start the twin and the rig's nodes, run `identify` (graph mode) with config_file, stop all."""
    work = Path(work)
    graph = RigNodes(GraphOptions(sim=False, twin=True, record=False, log_dir=str(work / "logs"),
                                  twin_args=list(twin_args)))
    monitor = GraphMonitor(node_name="identify_twin_monitor")
    began = time.monotonic()
    try:
        graph.start()
        deadline = time.monotonic() + 60.0
        while not monitor.status.get("arduino_bridge", {}).get("connected"):
            if time.monotonic() > deadline or graph.failed():
                raise RuntimeError(f"arduino_bridge did not connect: {graph.log('arduino_bridge')[-2000:]}")
            time.sleep(0.1)
        run = subprocess.run(
            [sys.executable, "-m", "pulsatile_pump.cli.identify", "--config", str(config_file),
             "--output", str(work / "model.yaml"), "--folder", str(work / "run"), "--no-figures",
             "--timeout-s", "60", "--sensor-from", str(TwinConfig.load().rig_path)],
            capture_output=True, text=True, timeout=timeout_s,
        )
        deadline = time.monotonic() + 30.0  # the bridge's status once the firmware said ONCE_DONE
        while time.monotonic() < deadline and _play_once_state(monitor) in ("feeding", "fed", None):
            time.sleep(0.1)
        bridge = dict(monitor.status.get("arduino_bridge", {}))
    finally:
        monitor.close()
        graph.stop()
    if run.returncode != 0:
        bridge_log = graph.log('arduino_bridge')[-3000:]
        raise RuntimeError(f"identify failed:\n{run.stdout}\n{run.stderr}\n{bridge_log}")
    report = json.loads((work / "run" / "report.json").read_text())
    return IdentifyRun(report, work / "model.yaml", run.stderr, bridge, graph.twin_dir,
                       time.monotonic() - began)

"""`identify` in graph mode through the real firmware: the twin's rig nodes (arduino_bridge on
the ELF's pty in simavr, flow_sensor reading the twin's DAQ on its own clock) and the identify
command as its own process.

The programme (a short one: 4 staircase levels held 5 s, one step amplitude, 3 s of PRBS;
27 s, 27 firmware tables) goes out as one `play_once_table`; the bridge feeds it to the
firmware as a chained play-once; identify lines it up with the measured flow (cross-correlation,
DAQ clock). The model must match the core's identify_rig on the same plant, noise and programme
within bench/identification.py's tolerances, with the same structure (poles and
zeros). Timing is the firmware's simulated clock.
"""

from __future__ import annotations

import numpy as np
import pytest
import simharness
from twin_helpers import core_identification, twin_domain

pytestmark = [pytest.mark.firmware, pytest.mark.ros, pytest.mark.slow]

SEED = 5
GOALS_PERCENT = {"dc_gain": 2.0, "slow_pole_rad_s": 3.0, "resonance_hz": 1.0, "damping": 15.0}
"""bench/identification.py's tolerances (the same numbers, its GOALS_PERCENT)."""
STEADY_TOLERANCE_LPM = 0.0075
"""0.5 % of 1.5 l/min: bench/identification.py's steady-state map goal."""


@pytest.fixture(scope="module")
def through_twin(firmware_built, tmp_path_factory):
    from pulsatile_pump.testing.short_programme import write_short_programme
    from pulsatile_pump.twin.identification import identify_through_twin

    work = tmp_path_factory.mktemp("identify_twin")
    config = work / "identification.yaml"
    write_short_programme(config)
    with twin_domain(66):
        run = identify_through_twin(work, config, ["--seed", str(SEED)])
    print(f"identify through the twin: {run.wall_s:.0f} s wall; {run.report['structure']}")
    print(*(x for x in run.stderr.splitlines() if "lined up" in x), sep="\n")
    candidates = run.report["order_selection"]["candidates"]
    print(f"lining-up fitted with the model: {run.report.get('timing')}; BIC differences "
          f"{ {row['structure']: round(row['difference'], 1) for row in candidates} }")
    return run, config


def test_the_bridge_fed_the_programme_as_a_chain_without_underrun(through_twin):
    bridge = through_twin[0].bridge_status
    chain = bridge.get("play_once", {})
    assert chain.get("state") == "done", bridge
    assert chain["chunks"] >= 24 and chain["started"] == chain["committed"] == chain["chunks"]
    assert bridge.get("chain_underruns") == 0


def test_identify_lines_the_programme_up_at_the_sync_edge(through_twin):
    """The start identify found (on the DAQ clock) is the first DAQ sample after the firmware's
    sync edge at the programme's first sample (the twin's truth)."""
    from pulsatile_pump.twin.server import read_truth

    run = through_twin[0]
    twin_dir = run.twin_dir
    line = next(x for x in run.stderr.splitlines() if "lined up with the flow" in x)
    assert "at a sync mark" in line, line
    start_s = float(line.split("(t = ")[1].split(" s")[0])
    edges = simharness.parse_log(twin_dir / "harness-1.log").rising("SYNC")
    truth = read_truth(twin_dir / "truth.f64")
    first_after = truth["daq_index"][np.searchsorted(truth["firmware_t_s"], edges[-1])]
    assert round(start_s * 1000.0) == first_after, (line, edges)
    assert abs(float(line.split("clock ")[1].split(" ppm")[0])) < 200  # the twin's DAQ: 2 ppm wander


def test_model_through_the_firmware_matches_identify_rig(through_twin):
    from pulsatile_pump.core.model import PumpModel

    run, config = through_twin
    report = run.report
    core = core_identification(config, SEED)
    through = report["parameters"]
    for name, goal in GOALS_PERCENT.items():
        reference = core.dynamics.parameters[name]
        assert abs(100.0 * (through[name] - reference) / reference) <= goal, (name, through[name], reference)
    # the structure as identify_rig's: the DAQ samples a fraction of a PWM period after its start,
    # a lead the fit took for a zero until identify read the flow on the programme's grid
    # and the lining-up's remaining start fraction and clock rate fitted with it (free_timing)
    assert report["timing"] is not None
    assert report["structure"] == core.report["structure"], (report["structure"], core.report["structure"])
    model = PumpModel.load(run.model_file)
    duty = np.array([0.2, 0.4, 0.6, 0.8])
    assert np.max(np.abs(model.steady_flow(duty) - core.model.steady_flow(duty))) <= STEADY_TOLERANCE_LPM

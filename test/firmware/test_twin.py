"""The rig's graph closed through the real firmware: run_graph --twin, short runs.

arduino_bridge talks to the ELF in simavr over its pty, flow_sensor reads the twin's DAQ (its
own clock, a start offset, a slow wander), the ILC supervisor learns between them. Judged
against the truth the twin logs (twin.analysis): every period cut at the firmware's sync edge
and as long as the firmware's period on the DAQ clock, within one DAQ sample; the ILC's error
from period 5 within 0.05 pp of the core runner (same plant and noise, update delay 1);
nothing recorded lost. Timing is the firmware's simulated clock and the DAQ's, never the wall.
"""

from __future__ import annotations

import numpy as np
import pytest
from twin_helpers import twin_domain

pytestmark = [pytest.mark.firmware, pytest.mark.ros, pytest.mark.slow]

PERIODS = 14
FROM_PERIOD = 5
SEED = 3
CRYSTAL_PPM = -50.0
"""The firmware's clock against the DAQ's: a Mega with a crystal (tens of ppm)."""


@pytest.fixture(scope="module")
def twin_env(firmware_built):
    with twin_domain(64):
        yield


def _twin_run(tmp_path, periods: int, ppm: float):
    from pulsatile_pump.cli.run_graph import GraphOptions, run
    from pulsatile_pump.twin.analysis import period_cuts, reference_lpm

    options = GraphOptions(
        sim=False, twin=True, controller="ilc", periods=periods, bag_path=str(tmp_path / "bag"),
        log_dir=str(tmp_path / "logs"),
        twin_args=["--firmware-clock-error-ppm", str(ppm), "--seed", str(SEED)],
    )
    rows, graph = run(options, timeout_s=240.0 + 10.0 * periods, quiet=True)
    assert len(rows) >= periods, graph.log("run_to_run_supervisor")[-3000:] + graph.log("twin")[-2000:]
    cuts = period_cuts(rows, graph.twin_dir / "truth.f64", graph.twin_dir / "harness-1.log", reference_lpm(),
                       1000.0, 1000.0)
    return rows, graph, cuts


@pytest.fixture(scope="module")
def ilc_run(twin_env, tmp_path_factory):
    return _twin_run(tmp_path_factory.mktemp("twin_ilc"), PERIODS, CRYSTAL_PPM)


def test_every_period_cut_at_the_sync_edge_within_one_sample(ilc_run):
    _, _, cuts = ilc_run
    assert len(cuts) >= PERIODS
    wrong = [c for c in cuts if not c.cut_right]
    assert not wrong, wrong
    lengths = [c.cut_length for c in cuts if c.cut_length is not None]
    assert len(lengths) >= PERIODS - 1 and set(lengths) <= {999, 1000, 1001}


def test_ilc_learns_through_the_firmware(ilc_run):
    rows, _, _ = ilc_run
    scored = np.array([r["mean_pct"] for r in rows if r["period_index"] >= FROM_PERIOD])
    assert scored.size >= PERIODS - FROM_PERIOD - 1 and np.all(np.isfinite(scored))
    assert scored.mean() < 0.5  # learned: the paper's feed-forward alone is about 4 % here


def _shifted_error_pct(reference: np.ndarray, samples: float) -> float:
    """The paper's error of the reference against itself shifted by a fraction of a sample."""
    from pulsatile_pump.core.metrics import period_error

    index = np.arange(reference.size)
    return period_error(np.interp(index + samples, index, reference, period=reference.size), reference,
                        1000.0).mean_pct


def test_ilc_through_the_firmware_reaches_the_core_runner_error(ilc_run):
    """Against the core runner (delay 1, the same plant and noise, the plant settled under the
    first table as in the twin, whose first scored period is a steady one): the measured error
    and the true flow at the DAQ samples the periods were cut into (what the ILC aligns) within
    0.05 pp. On the firmware's time base the true flow also carries the cut's sub-sample phase
    (the first DAQ sample after the edge, up to one sample late: a shift no DAQ sees), at most
    the reference shifted by that phase more."""
    from pulsatile_pump.twin.analysis import core_runner_errors, reference_lpm

    rows, _, cuts = ilc_run
    late = [c for c in cuts if c.period_index >= FROM_PERIOD][: PERIODS - FROM_PERIOD]
    twin_daq_true = np.array([c.daq_true_mean_pct for c in late])
    twin_true = np.array([c.true_mean_pct for c in late])
    core_measured, core_true = (e[FROM_PERIOD:] for e in core_runner_errors(PERIODS, SEED))
    assert twin_daq_true.size == PERIODS - FROM_PERIOD and np.all(np.isfinite(twin_daq_true))
    assert abs(twin_daq_true.mean() - core_true.mean()) <= 0.05, (twin_daq_true, core_true)
    phase = max(c.cut_sample - c.true_start_sample for c in late)
    assert 0.0 <= phase <= 1.0 + 1e-6
    assert twin_true.mean() <= core_true.mean() + 0.05 + _shifted_error_pct(reference_lpm(), phase), (
        twin_true, core_true, phase)
    scored = [r["mean_pct"] for r in rows if r["period_index"] >= FROM_PERIOD]
    measured = np.array(scored[: PERIODS - FROM_PERIOD])
    assert abs(measured.mean() - core_measured.mean()) <= 0.05, (measured, core_measured)
    assert measured.mean() < 0.5  # learned: the paper's feed-forward alone is about 1.3 %


def test_nothing_recorded_lost_and_the_graph_stops_cleanly(ilc_run):
    from pulsatile_pump.analysis.bag_reader import read_run

    _, graph, _ = ilc_run
    assert all(code in (0, -15) for code in graph.exit_codes.values()), graph.exit_codes
    record = read_run(str(graph.bag_path))
    t = record.flow_t_s
    assert t.size > PERIODS * 1000
    assert t[0] == 0.0, "the DAQ's first samples are not in the bag"  # flow_sensor waits for it
    steps = np.rint(np.diff(t) * 1000.0)
    assert np.all(steps == 1), "flow samples missing or repeated in the bag"
    status = graph.final_status.get("flow_sensor", {})
    assert status.get("last_error", "") == ""


def test_firmware_clock_half_a_percent_fast_still_cut_right(twin_env, tmp_path):
    """A resonator 0.5 % fast: the firmware's 1000-sample period lasts 995 DAQ samples."""
    _, _, cuts = _twin_run(tmp_path, 4, 5000.0)
    assert len(cuts) >= 4
    assert all(c.cut_right for c in cuts), cuts
    lengths = [c.cut_length for c in cuts if c.cut_length is not None]
    assert lengths and set(lengths) <= {994, 995, 996}

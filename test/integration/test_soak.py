"""Soak: 30 minutes of simulated time through the whole graph, faster than real time.

Checks that no node's memory grows beyond a stated bound once warmed up, that period starts
never drift from the sample clock (period k starts at exactly k T), and that the recorder kept
every flow and duty sample: on a loaded machine the lockstep pump outran the recorder until it
waited for the recorder's acknowledgements (sim_pump's back-pressure), so the pump must also
report no recorder timeout. SOAK_PERIODS overrides the length (default 1800 one-second periods).
"""

from __future__ import annotations

import contextlib
import os
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from pulsatile_pump.analysis.bag_reader import read_run
from pulsatile_pump.cli.run_graph import Graph, GraphMonitor, GraphOptions

ROS_DOMAIN_ID = 89
PERIODS = int(os.environ.get("SOAK_PERIODS", "1800"))
MEMORY_GROWTH_BOUND_MB = 25.0
"""Allowed RSS growth per node from the end of the first tenth of the run to its end."""

pytestmark = [pytest.mark.ros, pytest.mark.soak]


def rss_mb(pid: int) -> float:
    """Resident set size of a process (MiB) from /proc."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return float(line.split()[1]) / 1024.0
    return float("nan")


def test_thirty_minute_soak_has_no_memory_growth_and_no_period_drift(tmp_path, ros_domain, rclpy_context):
    options = GraphOptions(
        periods=PERIODS,
        controller="ilc",
        bag_path=str(tmp_path / "soak_bag"),
        log_dir=str(tmp_path / "soak_logs"),
    )
    graph = Graph(options)
    monitor = GraphMonitor(node_name="soak_monitor")
    samples: dict[str, list[tuple[int, float]]] = {}
    stop = threading.Event()

    def sample_memory() -> None:
        while not stop.wait(2.0):
            done = len(monitor.metrics)
            for name, proc in graph.processes.items():
                if proc.poll() is None:
                    with contextlib.suppress(OSError):  # the process ended between poll and read
                        samples.setdefault(name, []).append((done, rss_mb(proc.pid)))

    sampler = threading.Thread(target=sample_memory, daemon=True)
    started = time.monotonic()
    try:
        graph.start(before_rig=lambda: monitor.wait_for_publishers(["duty_table", "reference"], 60.0))
        sampler.start()
        assert monitor.wait_for_periods(PERIODS, timeout_s=PERIODS * 0.6 + 120), (
            f"only {len(monitor.metrics)} of {PERIODS} periods scored"
        )
        monitor.wait_for_recorder(60.0)
        pump = dict(monitor.status.get("sim_pump", {}))
    finally:
        stop.set()
        wall_s = time.monotonic() - started
        graph.stop()
        monitor.close()
    print(f"\nSOAK {PERIODS} simulated s in {wall_s:.0f} s wall ({PERIODS / wall_s:.1f}x real time)")

    warm = PERIODS // 10
    for name, series in sorted(samples.items()):
        after_warmup = [mb for done, mb in series if done >= warm]
        if len(after_warmup) < 2:
            continue
        growth = after_warmup[-1] - after_warmup[0]
        print(f"SOAK memory {name}: {after_warmup[0]:.1f} -> {after_warmup[-1]:.1f} MiB "
              f"(growth {growth:+.1f} MiB, bound {MEMORY_GROWTH_BOUND_MB} MiB)")
        assert growth <= MEMORY_GROWTH_BOUND_MB, f"{name} grew {growth:.1f} MiB during the soak"

    metrics = monitor.metrics
    indices = np.array([m["period_index"] for m in metrics])
    starts = np.array([m["start_time_s"] for m in metrics])
    np.testing.assert_array_equal(indices, np.arange(PERIODS))
    drift = np.max(np.abs(starts - indices * 1.0))
    print(f"SOAK period alignment: max |start - k T| = {drift:.3g} s over {PERIODS} periods")
    assert drift < 1e-9
    late = [m for m in metrics[warm:] if m["mean_pct"] > 0.5 or m["max_pct"] > 1.5]
    assert len(late) <= PERIODS // 100, f"{len(late)} periods above 0.5 % mean / 1.5 % max after warm-up"

    record = read_run(graph.bag_path)
    assert record.flow_t_s.size == PERIODS * 1000, "recorder lost flow samples during the soak"
    assert record.duty_t_s.size == PERIODS * 1000, "recorder lost duty samples during the soak"
    assert np.all(np.diff(record.flow_t_s) > 0)
    assert pump.get("recorder_timeouts") == 0, pump

"""Recording under CPU load: the lockstep graph at full speed while another process loads both cores.

Without back-pressure a lockstep pump outruns a starved recorder and its reliable keep-last
queues drop the oldest blocks (the soak lost 2 200 of 1.8 million samples that way). Here the
recorder's reader queue is made short (20 messages, a tenth of a second at this speed) so that
any run-ahead beyond the pump's window would lose samples; with the recorder's
acknowledgements the bag must still hold every flow and duty sample, in order.
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from pulsatile_pump.analysis.bag_reader import read_run
from pulsatile_pump.cli.run_graph import Graph, GraphMonitor, GraphOptions

ROS_DOMAIN_ID = 76
PERIODS = 40
LOAD_S = 150.0
"""The load ends by itself after this long (the test stops it sooner)."""

pytestmark = [pytest.mark.ros, pytest.mark.timeout(300)]

CORE_LOAD = r"""
import os, sys, time
deadline = time.monotonic() + float(sys.argv[1])
os.fork()  # two busy processes: both cores
while time.monotonic() < deadline:
    sum(i * i for i in range(10000))
"""


def load_both_cores(seconds: float) -> subprocess.Popen:
    """A process (and its forked twin) spinning on both cores until `seconds` have passed."""
    return subprocess.Popen([sys.executable, "-c", CORE_LOAD, str(seconds)], start_new_session=True)


def stop_load(load: subprocess.Popen) -> None:
    import os
    import signal

    if load.poll() is None:
        os.killpg(load.pid, signal.SIGTERM)  # its own session: the process and its twin
    load.wait(10)


def test_every_sample_is_recorded_while_both_cores_are_loaded(tmp_path, ros_domain, rclpy_context):
    options = GraphOptions(
        periods=PERIODS,
        bag_path=str(tmp_path / "loaded_bag"),
        log_dir=str(tmp_path / "loaded_logs"),
        node_parameters={"bag_recorder": {"reader_depth": 20}},
    )
    graph = Graph(options)
    monitor = GraphMonitor(node_name="load_monitor")
    load = load_both_cores(LOAD_S)
    try:
        graph.start(before_rig=lambda: monitor.wait_for_publishers(["duty_table", "reference"], 60.0))
        assert monitor.wait_for_periods(PERIODS, 240.0), f"only {len(monitor.metrics)} periods"
        # a sync point only: the recorder's status can lag its last write on a loaded machine (a
        # loaded CI run timed out here with every sample in the bag); the bag, read after the
        # recorder closed it, is the judge below
        monitor.wait_for_recorder(60.0)
        pump = dict(monitor.status.get("sim_pump", {}))
    finally:
        stop_load(load)
        graph.stop()
        monitor.close()
    record = read_run(graph.bag_path)
    expected = np.arange(PERIODS * 1000) / 1000.0
    print(f"\nLOAD recorded {record.flow_t_s.size} of {expected.size} flow samples at "
          f"{pump.get('speed_x_real_time', float('nan')):.1f}x real time with both cores loaded")
    np.testing.assert_allclose(record.flow_t_s, expected, rtol=0, atol=1e-9)
    np.testing.assert_allclose(record.duty_t_s, expected, rtol=0, atol=1e-9)
    assert pump.get("recorder_timeouts") == 0, pump

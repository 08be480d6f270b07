"""flow_sensor starts the DAQ only once its readers are matched, so the bag has sample 0.

A sample published before a reader's subscription matched never reaches it, and the DAQ's
clock starts with the task: in `run_graph --twin` the first ~1.4 s of samples were not in the
bag when the recorder matched late. flow_sensor (run_graph sets `min_flow_subscribers` for
the rig and the twin) holds the task until then. Here: the twin and flow_sensor alone; while
nobody reads `flow` the twin's DAQ has no reader and the firmware runs on; the first block a
late reader gets starts at the DAQ's sample 0.
"""

from __future__ import annotations

import subprocess

import pytest
from twin_helpers import twin_domain

pytestmark = [pytest.mark.firmware, pytest.mark.ros]

HELD_FIRMWARE_S = 1.0
"""Firmware time the reader stays away once flow_sensor is up (50 blocks at 1 kHz)."""


def test_the_daq_starts_once_its_reader_is_matched(firmware_built, tmp_path):
    import rclpy
    from pulsatile_pump.cli.run_graph import Graph, GraphMonitor, GraphOptions
    from pulsatile_pump.twin.control import TwinControl

    from pulsatile_pump import ros_interface as ri

    with twin_domain(66):
        options = GraphOptions(sim=False, twin=True, controller="ilc", periods=0, record=False,
                               log_dir=str(tmp_path / "logs"), bag_path=str(tmp_path / "bag"))
        graph = Graph(options)
        monitor = GraphMonitor(node_name="twin_start_monitor")
        control = None
        try:
            graph.log_dir.mkdir(parents=True, exist_ok=True)
            graph.start_twin()
            assert graph.parameters("flow_sensor")[1]["min_flow_subscribers"] == 1
            log = (graph.log_dir / "flow_sensor.log").open("wb")
            graph.processes["flow_sensor"] = subprocess.Popen(
                graph.command("flow_sensor"), env=graph.env, stdout=log, stderr=subprocess.STDOUT,
                start_new_session=True)
            log.close()
            assert monitor.wait_for_status("flow_sensor", lambda s: True, 120.0), graph.log("flow_sensor")
            control = TwinControl(graph.twin_dir / "daq.sock")
            held = control.wait_firmware_time(control.status()["firmware_t_s"] + HELD_FIRMWARE_S)
            assert not held["reader"] and held["daq_next"] == 0, held  # the DAQ waits for a reader
            first: list[float] = []
            monitor.node.create_subscription(
                ri.FLOW_TYPE, ri.FLOW, lambda m: first or first.append(ri.unpack_samples(m)[0][0]),
                ri.STREAM_QOS)
            assert monitor.wait_for_status(
                "flow_sensor", lambda s: bool(first), 120.0) and first, graph.log("flow_sensor")
            assert first[0] == 0.0, f"the first sample a reader got is at {first[0]} s on the DAQ clock"
            assert control.status()["reader"]
        finally:
            if control is not None:
                control.close()
            graph.stop()
            monitor.close()
            rclpy.try_shutdown()

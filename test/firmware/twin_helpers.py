"""Shared by the twin tests: a module's DDS domain for run_graph's processes and its monitor."""

from __future__ import annotations

import contextlib
import os

from domains import domain_id


@contextlib.contextmanager
def twin_domain(base: int):
    """os.environ on domain_id(base), loopback, UDP (a killed process leaves no /dev/shm files)."""
    import rclpy

    keys = ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", "FASTDDS_BUILTIN_TRANSPORTS")
    saved = {k: os.environ.get(k) for k in keys}
    os.environ.update(ROS_DOMAIN_ID=str(domain_id(base)), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
                      FASTDDS_BUILTIN_TRANSPORTS="UDPv4")
    if rclpy.ok():
        rclpy.shutdown()
    try:
        yield
    finally:
        rclpy.try_shutdown()
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value

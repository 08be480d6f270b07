"""Shared by the twin tests: a module's DDS domain for run_graph's processes and its monitor; the
core's identification they compare with."""

from __future__ import annotations

import contextlib
import functools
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


@functools.lru_cache(maxsize=4)
def _core_identification(programme_text: str, seed: int):
    import tempfile
    from dataclasses import replace
    from pathlib import Path

    from pulsatile_pump.core.identification import IdentificationConfig, identify_rig
    from pulsatile_pump.twin.config import TwinConfig

    twin = TwinConfig.load()
    rig = twin.rig()
    rig = type(rig)(rig.plant, replace(rig.config, noise_rms_lpm=twin.daq.noise_rms_lpm, seed=seed))
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "identification.yaml"
        path.write_text(programme_text)
        return identify_rig(rig, IdentificationConfig.load(path), sensor=rig.config.sensor)


def core_identification(programme, seed: int):
    """identify_rig on the twin's plant, noise and `seed` with the programme file: the reference
    of the twin's identification tests (computed once per session for the same programme)."""
    from pathlib import Path

    return _core_identification(Path(programme).read_text(), seed)

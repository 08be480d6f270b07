"""ament_python package of the pulsatile flow rig: ROS-free core, nodes and command-line tools."""

from glob import glob
from pathlib import Path

from setuptools import find_packages, setup

PACKAGE = "pulsatile_pump"
HERE = Path(__file__).resolve().parent


def _share_files(folder: str) -> list[tuple[str, list[str]]]:
    """data_files entries that mirror `folder` (config, launch) under share/pulsatile_pump."""
    entries: dict[str, list[str]] = {}
    for path in sorted(glob(f"{folder}/**/*", recursive=True)):
        if Path(path).is_file() and "__pycache__" not in path:
            target = str(Path("share") / PACKAGE / Path(path).parent)
            entries.setdefault(target, []).append(path)
    return sorted(entries.items())


# Every node and tool: what `ros2 run pulsatile_pump NAME` starts on a real install.
CONSOLE_SCRIPTS = [
    "sim_pump = pulsatile_pump.nodes.sim_pump:main",
    "arduino_bridge = pulsatile_pump.nodes.arduino_bridge:main",
    "flow_sensor = pulsatile_pump.nodes.flow_sensor:main",
    "trajectory_generator = pulsatile_pump.nodes.trajectory_generator:main",
    "run_to_run_supervisor = pulsatile_pump.nodes.run_to_run_supervisor:main",
    "bag_recorder = pulsatile_pump.nodes.bag_recorder:main",
    "identify = pulsatile_pump.cli.identify:main",
    "analyze = pulsatile_pump.cli.analyze:main",
    "bag_play = pulsatile_pump.cli.bag_play:main",
    "run_graph = pulsatile_pump.cli.run_graph:main",
    "demo = pulsatile_pump.cli.demo:main",
    "waveform_tool = pulsatile_pump.cli.waveform_tool:main",
    "sdcard = pulsatile_pump.cli.sdcard:main",
    "foxglove_bridge_lite = pulsatile_pump.nodes.foxglove_bridge_lite:main",
]

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        *_share_files("launch"),
        *_share_files("config"),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="pulsatile_pump maintainers",
    maintainer_email="maintainers@pulsatile-pump.invalid",
    description="Programmable pulsatile flow rig (Arduino gear pump) as a ROS 2 node graph",
    license="MIT",
    python_requires=">=3.11",
    entry_points={"console_scripts": CONSOLE_SCRIPTS},
)

"""The workspace is a real ament_python package: ament index, share files, console scripts."""

import configparser
import os
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
PACKAGE = REPO / "src" / "pulsatile_pump"


def test_package_xml_is_format_3_with_runtime_dependencies():
    root = ET.parse(PACKAGE / "package.xml").getroot()
    assert root.get("format") == "3"
    assert root.findtext("name") == "pulsatile_pump"
    assert root.find("export/build_type").text == "ament_python"
    depends = {e.text for e in root.findall("exec_depend")}
    assert {"rclpy", "std_msgs", "sensor_msgs", "std_srvs", "python3-numpy", "python3-scipy"} <= depends


def test_every_console_script_points_at_an_existing_module():
    text = (PACKAGE / "setup.py").read_text()
    scripts = re.findall(r'"(\w+) = (pulsatile_pump[\w.]*):main"', text)
    assert {"sim_pump", "arduino_bridge", "flow_sensor", "trajectory_generator",
            "run_to_run_supervisor", "bag_recorder"} <= {name for name, _ in scripts}
    cfg = configparser.ConfigParser()
    cfg.read(PACKAGE / "setup.cfg")
    assert cfg["install"]["install_scripts"] == "$base/lib/pulsatile_pump"  # where ros2 run looks


def test_colcon_meta_names_the_package():
    import json

    meta = json.loads((REPO / "colcon.meta").read_text())
    assert "pulsatile_pump" in meta["names"]


@pytest.mark.skipif("AMENT_PREFIX_PATH" not in os.environ, reason="run from a sourced install/ (make test)")
def test_ament_index_finds_the_installed_package_and_its_share_files():
    from ament_index_python.packages import get_package_prefix, get_package_share_directory

    share = Path(get_package_share_directory("pulsatile_pump"))
    assert (share / "package.xml").exists()
    assert (share / "config" / "sim_rig.yaml").exists()
    assert (share / "config" / "waveforms" / "fistula_paper.yaml").exists()
    prefix = Path(get_package_prefix("pulsatile_pump"))
    assert (prefix / "lib" / "pulsatile_pump" / "sim_pump").exists()


INTERFACES = REPO / "src" / "pulsatile_pump_interfaces"


def test_interfaces_package_generates_every_message_and_service_it_ships():
    root = ET.parse(INTERFACES / "package.xml").getroot()
    assert root.find("export/build_type").text == "ament_cmake"
    assert root.findtext("member_of_group") == "rosidl_interface_packages"
    listed = set(re.findall(r'"((?:msg|srv)/\w+\.(?:msg|srv))"', (INTERFACES / "CMakeLists.txt").read_text()))
    shipped = {str(p.relative_to(INTERFACES)) for p in INTERFACES.glob("*/*") if p.suffix in (".msg", ".srv")}
    assert listed == shipped


def test_fix_wheel_cmake_points_python_includes_at_this_venv_once(tmp_path):
    import sys
    import sysconfig

    sys.path.insert(0, str(REPO / "tools"))
    try:
        import fix_wheel_cmake
    finally:
        sys.path.pop(0)
    export = tmp_path / "share" / "std_msgs" / "cmake" / "export_std_msgs__rosidl_generator_pyExport.cmake"
    export.parent.mkdir(parents=True)
    other = 'INTERFACE_INCLUDE_DIRECTORIES "${_IMPORT_PREFIX}/include/std_msgs"'
    manylinux = (
        'INTERFACE_INCLUDE_DIRECTORIES "/opt/python/cp311-cp311/include/python3.11;'
        '/opt/python/cp311-cp311/lib/python3.11/site-packages/numpy/_core/include"'
    )
    export.write_text("".join(f"set_target_properties(t PROPERTIES {line})\n" for line in (other, manylinux)))
    assert fix_wheel_cmake.main(["fix", str(tmp_path)]) == 0
    fixed = export.read_text()
    assert other in fixed and "/opt/python" not in fixed
    assert str(Path(sysconfig.get_paths()["include"]).resolve()) in fixed
    fix_wheel_cmake.main(["fix", str(tmp_path)])
    assert export.read_text() == fixed


def test_period_metrics_message_has_the_supervisors_fields_in_order():
    from pulsatile_pump.core.metrics import PERIOD_METRIC_FIELDS

    text = (INTERFACES / "msg" / "PeriodMetrics.msg").read_text()
    fields = [line.split()[1] for line in text.splitlines() if line and not line.startswith("#")]
    assert fields == ["header", *PERIOD_METRIC_FIELDS]

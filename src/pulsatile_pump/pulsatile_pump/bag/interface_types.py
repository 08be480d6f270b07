"""pulsatile_pump_interfaces for rosbags, without rclpy: the typed messages' definitions.

rosbags knows the ROS 2 Jazzy types, not ours; it registers a type from its .msg text (with
the RIHS01 hash rosidl gives, test_interfaces). The writer needs the definitions to put them
in the bag; a reader finds them in the bag itself (the schema of each MCAP channel, or a
sqlite3 bag's message definitions), so analysing a bag never needs the package installed.
Where the package is: the share folders of AMENT_PREFIX_PATH (a sourced install), else the
source tree beside this package (a checkout).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from rosbags.typesys import get_types_from_msg

PACKAGE = "pulsatile_pump_interfaces"
_SOURCE_TREE = Path(__file__).resolve().parents[3] / PACKAGE


def _msg_folders() -> list[Path]:
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    folders = [Path(p) / "share" / PACKAGE / "msg" for p in prefixes]
    return [f for f in [*folders, _SOURCE_TREE / "msg"] if f.is_dir()]


def interface_definitions() -> dict[str, str]:
    """'pulsatile_pump_interfaces/msg/Name' -> its .msg text, from the first folder that has them."""
    for folder in _msg_folders():
        found = {f"{PACKAGE}/msg/{path.stem}": path.read_text() for path in sorted(folder.glob("*.msg"))}
        if found:
            return found
    return {}


def register_interfaces(typestore: Any) -> Any:
    """Add our message types to a rosbags typestore (no-op for those it has); returns it."""
    types: dict[str, Any] = {}
    for name, text in interface_definitions().items():
        if name not in typestore.fielddefs:
            types.update(get_types_from_msg(text, name))
    if types:
        typestore.register(types)
    return typestore


def register_definition(typestore: Any, msgtype: str, definition: str) -> None:
    """Register a type from a bag's ros2msg definition (with its dependencies) if the store lacks it."""
    if msgtype and definition and msgtype not in typestore.fielddefs:
        typestore.register(get_types_from_msg(definition, msgtype))

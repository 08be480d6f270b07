"""Shared test set-up: DDS stays on loopback for every ROS process a test starts."""

import os
import sys
from pathlib import Path

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", "42")

REPO = Path(__file__).resolve().parents[1]
PACKAGE_SRC = REPO / "src" / "pulsatile_pump"
for path in (PACKAGE_SRC, REPO / "test"):
    if str(path) not in sys.path:
        sys.path.insert(0, str(path))

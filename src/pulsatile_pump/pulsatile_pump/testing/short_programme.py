"""A short identification programme for tests: 4 staircase levels held 5 s, one step amplitude,
3 s of PRBS (27 s at 1 kHz), the rest as config/identification.yaml ships it."""

from __future__ import annotations

from pathlib import Path

import yaml

from ..core.paths import config_file


def write_short_programme(path: str | Path) -> Path:
    """config/identification.yaml with fewer levels, one step amplitude and a shorter PRBS."""
    data = yaml.safe_load(config_file("identification.yaml").read_text())
    ident = data["/**"]["ros__parameters"]["identification"]
    ident["staircase"].update(levels_duty=[0.1, 0.3, 0.5, 0.8], weights=[0.5, 5.0, 1.0, 1.0],
                              table_hold_s=5.0)
    ident["steps"].update(amplitudes_duty=[0.08], hold_s=1.0, prbs_s=3.0)
    Path(path).write_text(yaml.safe_dump(data))
    return Path(path)

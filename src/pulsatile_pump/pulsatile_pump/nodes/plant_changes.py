"""Load steps on the running simulated rig: sim_pump's plant.* and rig.* set while it plays.

A lab's rig changes under a running controller (a clamp turned, a test section swapped, the
fluid warming up); sim_pump lets a test, a bench or a user make that happen at a known moment:
`ros2 param set /sim_pump plant.numerator ...` (or several at once with
set_parameters_atomically, together with `plant_change_period`), or scheduled from the start
with `plant_change_file` (a rig file as sim_rig.yaml) and `plant_change_period`. The change is
applied at the
start of period `plant_change_period` (0, or a period already begun: the next period to
start), never inside a period, so in lockstep a run with a step is as reproducible as one
without. The running plant's state, sensor line, clock and noise stream carry over
(`core.control.scenarios.changed_rig`); what a running rig cannot change (sample rate, sensor
dynamics, downstream load, seed) stays read-only. Each applied change is kept for `status`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from ..core.control.scenarios import RIG_FIXED_WHILE_RUNNING, changed_rig
from ..core.rig import SimulatedRig

RUNNING_PREFIXES = ("plant.", "rig.")


def fixed_while_running(name: str) -> bool:
    """True for the rig.* parameters a running rig cannot change."""
    return name.startswith("rig.") and name[len("rig."):] in RIG_FIXED_WHILE_RUNNING


@dataclass
class PlantChanges:
    """The change waiting for its period, and the ones applied (for status)."""

    pending: SimulatedRig | None = None
    pending_period: int = 0
    pending_names: list[str] = field(default_factory=list)
    applied: list[dict[str, Any]] = field(default_factory=list)

    def request(self, target: SimulatedRig, names: set[str], at_period: int) -> None:
        """Queue `target` (plant and config as the parameters now are) for period `at_period`,
        `names` what changed (for status); a newer request replaces one not yet applied."""
        self.pending, self.pending_period = target, int(at_period)
        self.pending_names = sorted(names)

    def apply_if_due(self, running: SimulatedRig, period_index: int) -> SimulatedRig:
        """The rig to play period `period_index` on (call as the period starts)."""
        if self.pending is None or period_index < self.pending_period:
            return running
        changed = changed_rig(running, self.pending.plant, self.pending.config)
        self.applied.append({"period": period_index, "time_s": running.time_s,
                             "parameters": self.pending_names})
        self.pending = None
        return changed

    def status(self) -> dict[str, Any]:
        return {
            "plant_changes": self.applied[-20:],
            "plant_change_pending": (
                {"period": self.pending_period, "parameters": self.pending_names}
                if self.pending is not None else None
            ),
        }

"""The supervisor's model keeping: warm starts on run-time changes, the refined model on `model`.

Not a node: the run_to_run_supervisor holds one and calls it where it builds its controller and
after each update; the science is core.control.model_keeper / model_refinement.

`model` has two publishers, on purpose and without a fight: the trajectory generator publishes
the *configured* model (its parameters: the file identify wrote, a user's change) whenever they
change, and the supervisor publishes the model it *refined* from the running rig (or
re-identified on request), with what changed, at which period and rig time (`refinement.*`
keys beside `model.*`; readers of the model ignore them). Each node follows the other
(`follow_model`): it sets its `model.*` parameters to a message's only when they differ, so its
own messages and the echo of what it sent are no-ops. The supervisor takes a new configured
model as a run-time change (warm start, below); the generator takes a refined one and
recomputes its feed-forward, so the feed-forward path runs on the model of the rig as it is
now. The generator listens without history (volatile): a refined model published before it
started does not override the model it was started with. Both publish latched; the newest of
each is in every bag.
"""

from __future__ import annotations

from typing import Any

import yaml
from rclpy.node import Node
from rclpy.parameter import Parameter

from ..core.control.ilc import IterativeLearningController
from ..core.control.model_keeper import ModelKeepingController
from ..core.control.model_refinement import RefinementSettings
from ..core.control.refinement_worker import IlcBuilder, ProcessRunner
from ..core.yaml_io import flatten, unflatten
from .common import ParamSpec

SPECS = [
    ParamSpec("model_refinement.enabled", True,
              "refine the model from the ILC's rig/model ratios and the mean flow while running, and "
              "adopt it when the likelihood-ratio test says the rig differs (docs/control.md); the test "
              "and the rebuild run in a worker process, the learning goes on meanwhile"),
    ParamSpec("model_refinement.significance", 1e-3,
              "false-adoption chance of the refinement's test per period", 1e-12, 0.5),
    ParamSpec("warm_start", True,
              "on a run-time change of waveform, heart rate or model keep what was learned of the plant "
              "(its state, the learning law, the table when the waveform is the same)"),
]
PARAMETERS = {spec.name for spec in SPECS}
WORKER_NICENESS = 10  # the update's p99 with a build beside it as without (bench/refinement_timing.py)


class SupervisorModelKeeper:
    """Wraps the supervisor's ILC (core ModelKeepingController) and reports its refinements.

    The model's test and the rebuild on a refined model run in one worker process
    (core.control.refinement_worker.ProcessRunner), started with the first ILC that refines.
    When the swap comes (core model_keeper's rule) follows ilc.update_delay_periods: 0 (the
    rig waits for each update: lockstep) the update after the test's period, waiting for the
    worker, so a run is the same whatever the machine's speed and equals the core's closed
    loop; otherwise the first update after the worker is done, so no update waits for it, and
    the worker runs niced (WORKER_NICENESS) so it does not slow the update on a loaded machine.
    """

    def __init__(self) -> None:
        self.published = 0  # refinements published on `model`
        self.runner: ProcessRunner | None = None

    def controller(self, fresh: Any, previous: Any, values: dict[str, Any]) -> Any:
        """The controller to use: fresh, warm-started from previous when both are ILCs."""
        if not isinstance(fresh, IterativeLearningController):
            return fresh
        if values["warm_start"] and isinstance(previous, ModelKeepingController):
            previous.build = IlcBuilder.like(fresh)  # refined models get the new settings and sensor
            self.configure(previous, values)
            # rebuilt right after a period's update: the rig plays the tables already sent first
            previous.retarget(fresh, tables_in_flight=int(values.get("ilc.update_delay_periods", 0)))
            return previous
        keeper = ModelKeepingController(fresh, IlcBuilder.like(fresh))
        self.configure(keeper, values)
        return keeper

    def configure(self, controller: Any, values: dict[str, Any]) -> None:
        """model_refinement.* onto the controller (no rebuild: they only gate the test)."""
        if isinstance(controller, ModelKeepingController):
            significance = float(values["model_refinement.significance"])
            controller.settings = RefinementSettings(significance=significance)
            controller.refining = bool(values["model_refinement.enabled"])
            controller.waits = int(values["ilc.update_delay_periods"]) == 0
            if controller.refining and self.runner is None:  # niced where no update waits for it
                self.runner = ProcessRunner(niceness=0 if controller.waits else WORKER_NICENESS)
            if self.runner is not None:
                controller.runner = self.runner

    def close(self) -> None:
        """Stop the worker process (the node's close())."""
        if self.runner is not None:
            self.runner.close()

    def new_refinement(self, controller: Any, period_index: int, start_time_s: float) -> str | None:
        """The `model` text of a refinement adopted since the last call, else None."""
        history = getattr(controller, "history", [])
        if len(history) <= self.published:
            return None
        self.published = len(history)
        entry = history[-1]
        params = controller.model.to_parameters("model.")
        params.update({"refinement.period_index": int(period_index),
                       "refinement.rig_time_s": float(start_time_s),
                       "refinement.changes": str(entry["changes"]), "refinement.count": len(history)})
        return yaml.safe_dump({"/**": {"ros__parameters": unflatten(params)}}, sort_keys=False)


def follow_model(node: Node, values: dict[str, Any], text: str) -> str:
    """Set node's model.* parameters to those of a `model` message that differ from `values`,
    atomically (one rebuild for the whole model, not one per parameter); '' or why not."""
    try:
        data = yaml.safe_load(text)
        params = flatten(next(iter(data.values()))["ros__parameters"])
    except (yaml.YAMLError, AttributeError, KeyError, StopIteration, TypeError) as exc:
        return f"model topic unreadable: {exc}"
    changes = {k: v for k, v in params.items() if k.startswith("model.") and k in values and values[k] != v}
    if not changes:
        return ""
    result = node.set_parameters_atomically([Parameter(k, value=v) for k, v in changes.items()])
    return "" if result.successful else f"model from topic refused: {result.reason}"

"""trajectory_generator: waveform + identified model -> reference and feed-forward table.

Publishes (transient local, so late joiners get them) `reference` (m³/s per table sample),
`feedforward_table` (unclipped duty fraction per table sample) and `model` (the model as a
ROS 2 parameters YAML). A parameter change is tried in full first (model stable, waveform
feasible for the pump, table finite); a bad one is refused with the reason and the previous
tables stay published. An accepted one is recomputed and published at once.

It follows the model the supervisor adopts (`follow_model_topic`): a refined or re-identified
model on `model` becomes its `model.*` parameters, so the feed-forward is the refined model's
(nodes/model_keeping.py says why the two publishers of `model` do not fight).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import yaml
from rclpy.node import Node
from std_msgs.msg import Float64MultiArray, String

from .. import ros_interface as ri
from ..core.yaml_io import unflatten
from .common import ParameterGuard, ParamSpec, run_node
from .diagnostics import DiagnosticsPublisher, Health
from .model_keeping import follow_model
from .run_config import control_specs, feedforward_table, model_specs, waveform_specs


def model_yaml(values: dict[str, Any]) -> str:
    """The model.* parameters as a ROS 2 parameters file text (what `model` carries)."""
    params = {k: v for k, v in values.items() if k.startswith("model.")}
    return yaml.safe_dump({"/**": {"ros__parameters": unflatten(params)}}, sort_keys=False)


SPECS = [ParamSpec("follow_model_topic", True,
                   "adopt the model the supervisor publishes on `model` (refined, re-identified)")]


class TrajectoryGenerator(Node):
    """Computes and publishes the reference and feed-forward (see module docstring)."""

    def __init__(self) -> None:
        super().__init__("trajectory_generator")
        self.reference_pub = self.create_publisher(Float64MultiArray, ri.REFERENCE, ri.LATCHED_QOS)
        self.feedforward_pub = self.create_publisher(ri.FEEDFORWARD_TABLE_TYPE, ri.FEEDFORWARD_TABLE,
                                                     ri.LATCHED_QOS)
        self.model_pub = self.create_publisher(String, ri.MODEL, ri.LATCHED_QOS)
        self.status_pub = self.create_publisher(String, ri.STATUS, ri.EVENT_QOS)
        self.publications = 0
        self.params = ParameterGuard(
            self,
            [*SPECS, *waveform_specs(), *model_specs(), *control_specs()],
            validate=self._check,
            on_change=self._publish,
        )
        self.last_error = ""
        self.diagnostics = DiagnosticsPublisher(self, "tables", self._health)
        self._publish(set())
        # volatile: models adopted from now on, not one latched before this start
        self.create_subscription(String, ri.MODEL, self._on_model, ri.EVENT_QOS)

    def _on_model(self, msg: String) -> None:
        if self.params["follow_model_topic"]:
            self.last_error = follow_model(self, self.params.values, msg.data) or self.last_error

    def _check(self, candidate: dict[str, Any]) -> None:
        feedforward_table(candidate)

    def _publish(self, changed: set[str]) -> None:
        if changed and changed <= {spec.name for spec in SPECS}:
            return
        reference_lpm, duty, model, waveform = feedforward_table(self.params.values)
        self.reference_pub.publish(ri.pack_vector(reference_lpm / ri.LPM_PER_M3S))
        self.feedforward_pub.publish(ri.pack_table(duty, 0, self.params["table_rate_hz"],
                                                   self.get_clock().now().to_msg()))
        self.model_pub.publish(String(data=model_yaml(self.params.values)))
        self.publications += 1
        negative = int(np.count_nonzero(duty < model.actuator.duty_min))
        self.status_pub.publish(
            ri.status_message(
                node="trajectory_generator",
                state="published",
                publications=self.publications,
                waveform=waveform.name,
                model=model.name,
                table_samples=int(duty.size),
                samples_below_duty_min=negative,
                refusals=self.params.refusals,
                last_error=self.last_error or self.params.last_refusal,
            )
        )
        self.get_logger().info(
            f"published reference and feed-forward ({duty.size} samples, {negative} below duty_min)"
        )

    def _health(self) -> Health:
        """/diagnostics: tables published; a refused parameter change warns for one report."""
        return Health({"publications": self.publications}, {"refusals": self.params.refusals})


def main(args: list[str] | None = None) -> int:
    return run_node(TrajectoryGenerator, args)


if __name__ == "__main__":
    raise SystemExit(main())

"""Plumbing every node shares: a main() that ends quietly, and parameters that refuse bad values.

Usage in a node module::

    SPECS = [ParamSpec("block_size", 50, "flow samples per message", low=1, high=1000), ...]

    class MyNode(Node):
        def __init__(self):
            super().__init__("my_node")
            self.params = ParameterGuard(self, SPECS, validate=self._check, on_change=self._apply)

    def main(args=None):
        return run_node(MyNode, args)

`ParameterGuard` declares each parameter with a ParameterDescriptor (description, range or
choices, read-only flag), checks every change (type, finite, range, choices, then the node's
own whole-configuration check) and refuses it with the reason while the previous value stays.
`run_node` turns SIGINT/SIGTERM (KeyboardInterrupt, ExternalShutdownException) into a quiet
exit, calls the node's `close()` (e.g. to finish a bag) and picks the events executor, which
measured here about half the latency of the single-threaded one at a third of the CPU.
"""

from __future__ import annotations

import math
import os
import sys
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import rclpy
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
    SetParametersResult,
)
from rclpy.exceptions import InvalidParameterTypeException, ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter

from ..core.errors import PumpConfigError
from ..ros_interface import default_to_loopback


class StartupError(RuntimeError):
    """A node cannot start (bad parameter file, missing driver): printed without a traceback."""


_TYPES = {
    bool: ParameterType.PARAMETER_BOOL,
    int: ParameterType.PARAMETER_INTEGER,
    float: ParameterType.PARAMETER_DOUBLE,
    str: ParameterType.PARAMETER_STRING,
}
_ARRAY_TYPES = {
    bool: ParameterType.PARAMETER_BOOL_ARRAY,
    int: ParameterType.PARAMETER_INTEGER_ARRAY,
    float: ParameterType.PARAMETER_DOUBLE_ARRAY,
    str: ParameterType.PARAMETER_STRING_ARRAY,
}


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: name, default (its type is the parameter's type), meaning and limits.

    low/high bound numbers (and every element of a number array); choices lists the allowed
    strings; read_only parameters are fixed at start (e.g. the simulated plant). For an empty
    array default give element_type.
    """

    name: str
    default: Any
    description: str
    low: float | None = None
    high: float | None = None
    choices: tuple[str, ...] | None = None
    read_only: bool = False
    element_type: type | None = None

    @property
    def is_array(self) -> bool:
        return isinstance(self.default, (list, tuple))

    @property
    def base_type(self) -> type:
        if self.is_array:
            if self.element_type is not None:
                return self.element_type
            if not self.default:
                raise ValueError(f"parameter {self.name}: empty array default needs element_type")
            return type(self.default[0])
        return type(self.default)

    @property
    def ros_type(self) -> int:
        return (_ARRAY_TYPES if self.is_array else _TYPES)[self.base_type]

    def allowed(self) -> str:
        """The allowed values in words (for refusals and the interface table)."""
        if self.choices:
            return "one of " + ", ".join(self.choices)
        if self.low is None and self.high is None:
            return "any" if self.base_type is not float else "finite"
        lo = "-inf" if self.low is None else f"{self.low:g}"
        hi = "inf" if self.high is None else f"{self.high:g}"
        return f"[{lo}, {hi}]"

    def descriptor(self) -> ParameterDescriptor:
        """The ROS descriptor: type, description with unit, range, read-only."""
        text = self.description
        if self.choices:
            text += f" (one of: {', '.join(self.choices)})"
        desc = ParameterDescriptor(
            name=self.name, type=self.ros_type, description=text, read_only=self.read_only
        )
        if (
            not self.is_array
            and self.base_type in (int, float)
            and (self.low is not None or self.high is not None)
        ):
            if self.base_type is int:
                desc.integer_range = [
                    IntegerRange(
                        from_value=int(self.low if self.low is not None else -(2**63)),
                        to_value=int(self.high if self.high is not None else 2**63 - 1),
                        step=0,
                    )
                ]
            else:
                desc.floating_point_range = [
                    FloatingPointRange(
                        from_value=float(self.low if self.low is not None else -sys.float_info.max),
                        to_value=float(self.high if self.high is not None else sys.float_info.max),
                        step=0.0,
                    )
                ]
        else:
            desc.additional_constraints = self.allowed()
        return desc

    def check(self, value: Any) -> Any:
        """Return the value (ints widened to float for double parameters) or raise PumpConfigError."""
        values = list(value) if self.is_array else [value]
        checked = []
        for item in values:
            if self.base_type is float and isinstance(item, int) and not isinstance(item, bool):
                item = float(item)
            if not isinstance(item, self.base_type) or (self.base_type is int and isinstance(item, bool)):
                raise PumpConfigError(
                    self.name, value, f"a {self.base_type.__name__}{' array' if self.is_array else ''}"
                )
            if self.base_type in (int, float):
                if isinstance(item, float) and not math.isfinite(item):
                    raise PumpConfigError(self.name, value, f"finite numbers in {self.allowed()}")
                if (self.low is not None and item < self.low) or (self.high is not None and item > self.high):
                    raise PumpConfigError(self.name, value, self.allowed())
            if self.choices and item not in self.choices:
                raise PumpConfigError(self.name, value, self.allowed())
            checked.append(item)
        return checked if self.is_array else checked[0]


class ParameterGuard:
    """Declares a node's parameters from specs and guards every change.

    validate(candidate) gets the whole configuration as it would be after the change (dotted
    names -> values) and raises PumpConfigError/ValueError to refuse it; on_change(names) runs
    after an accepted change. `values` always holds the accepted configuration.
    """

    def __init__(
        self,
        node: Node,
        specs: Iterable[ParamSpec],
        validate: Callable[[dict[str, Any]], None] | None = None,
        on_change: Callable[[set[str]], None] | None = None,
    ):
        self.node = node
        self.specs = {spec.name: spec for spec in specs}
        self._validate = validate
        self._on_change = on_change
        self.values: dict[str, Any] = {}
        self.refusals = 0
        self.last_refusal = ""
        for spec in self.specs.values():
            default = list(spec.default) if spec.is_array else spec.default
            if spec.is_array and not default:
                default = Parameter.Type(spec.ros_type)
            try:
                param = node.declare_parameter(spec.name, default, spec.descriptor())
            except (ParameterException, InvalidParameterTypeException, ValueError, TypeError) as exc:
                raise StartupError(
                    f"{node.get_name()}: parameter {spec.name} refused ({spec.allowed()}): {exc}"
                ) from None
            try:
                self.values[spec.name] = spec.check(param.value if param.value is not None else [])
            except PumpConfigError as exc:
                raise StartupError(f"{node.get_name()}: parameter {exc}") from None
        if validate is not None:
            try:
                validate(dict(self.values))
            except (PumpConfigError, ValueError) as exc:
                raise StartupError(f"{node.get_name()}: parameters refused: {exc}") from None
        node.add_on_set_parameters_callback(self._on_set)
        node.add_post_set_parameters_callback(self._after_set)

    def __getitem__(self, name: str) -> Any:
        return self.values[name]

    def prefixed(self, prefix: str) -> dict[str, Any]:
        """The accepted values whose names start with prefix (names kept whole)."""
        return {k: v for k, v in self.values.items() if k.startswith(prefix)}

    def _refuse(self, reason: str) -> SetParametersResult:
        self.refusals += 1
        self.last_refusal = reason
        self.node.get_logger().warning(f"parameter change refused: {reason}")
        return SetParametersResult(successful=False, reason=reason)

    def _on_set(self, params: Sequence[Parameter]) -> SetParametersResult:
        candidate = dict(self.values)
        for param in params:
            spec = self.specs.get(param.name)
            if spec is None:  # use_sim_time and other rclpy parameters
                continue
            try:
                candidate[param.name] = spec.check(param.value)
            except PumpConfigError as exc:
                return self._refuse(str(exc))
        if self._validate is not None:
            try:
                self._validate(candidate)
            except (PumpConfigError, ValueError) as exc:
                return self._refuse(str(exc))
        self._pending = candidate
        return SetParametersResult(successful=True)

    def _after_set(self, params: Sequence[Parameter]) -> None:
        changed = {p.name for p in params if p.name in self.specs}
        if not changed:
            return
        self.values = getattr(self, "_pending", self.values)
        for name in changed:  # the post callback sees exactly what was set
            self.values[name] = self.specs[name].check(self.node.get_parameter(name).value)
        if self._on_change is not None:
            self._on_change(changed)


def specs_from_values(
    values: Mapping[str, Any],
    description: str,
    ranges: Mapping[str, tuple[float | None, float | None]] | None = None,
    read_only: bool = False,
) -> list[ParamSpec]:
    """Specs for a block of dotted core parameters (model.*, plant.*, rig.*) with given ranges.

    The core validates the assembled object; these ranges are the loose per-field bounds a
    descriptor can state (e.g. a PWM resolution of 1..16 bits).
    """
    ranges = ranges or {}
    specs = []
    for name, default in values.items():
        leaf = name.split(".", 1)[1] if "." in name else name
        low, high = ranges.get(leaf, (None, None))
        specs.append(ParamSpec(name, default, f"{description}: {leaf}", low, high, read_only=read_only))
    return specs


MODEL_RANGES: dict[str, tuple[float | None, float | None]] = {
    "input_full_scale_counts": (1.0, 65535.0),
    "nonlinearity.p1_lpm": (1e-9, 1000.0),
    "nonlinearity.p2_per_count": (1e-12, 1000.0),
    "nonlinearity.p3": (1e-12, 1e6),
    "nonlinearity.p4_lpm": (-1000.0, 1000.0),
    "actuator.quadrants": (1, 4),
    "actuator.duty_min": (-1.0, 1.0),
    "actuator.duty_max": (-1.0, 1.0),
    "actuator.resolution_bits": (1, 16),
    "numerator": (-1e12, 1e12),
    "denominator": (-1e12, 1e12),
}
"""Per-field bounds of a PumpModel's parameters (the model itself checks stability etc.)."""

RIG_RANGES: dict[str, tuple[float | None, float | None]] = {
    "sample_rate_hz": (10.0, 100000.0),
    "sensor_cutoff_hz": (0.0, 50000.0),
    "sensor_filter_order": (0, 8),
    "sensor_delay_s": (0.0, 0.05),
    "noise_rms_lpm": (0.0, 1.0),
    "dead_band_duty": (0.0, 0.5),
    "gain_drift_fraction": (-0.5, 0.5),
    "gain_drift_time_constant_s": (1e-6, 1e9),
    "seed": (0, 2**31 - 1),
}
"""Per-field bounds of the simulated rig's parameters (RigConfig checks the rest)."""


class LatchedStop:
    """The pump nodes' latched stop: while latched, nothing on the rig topics restarts the pump.

    Requests that arrive meanwhile are kept (the newest of each kind) and replayed by
    release(), offset before table so the table starts with its offset. One mechanism for
    arduino_bridge and sim_pump, whose stop/resume services must behave alike.
    """

    ORDER = ("duty_offset", "duty_table", "play_once_table", "duty_command")

    def __init__(self) -> None:
        self.latched = False
        self._held: dict[str, Any] = {}

    def hold(self, kind: str, msg: Any) -> bool:
        """True (and the message kept for release) while the stop is latched."""
        if not self.latched:
            return False
        self._held[kind] = msg
        return True

    def release(self, handlers: Mapping[str, Callable[[Any], None]]) -> str:
        """Clear the stop and hand each held request to its handler; the service's message."""
        self.latched = False
        held, self._held = self._held, {}
        for kind in self.ORDER:
            if kind in held:
                handlers[kind](held[kind])
        return "resumed" + (f": applied {', '.join(sorted(held))}" if held else "")


def make_executor():
    """The events executor when this rclpy has it (lower latency and CPU), else single-threaded.

    PULSATILE_PUMP_EXECUTOR=single picks the single-threaded executor.
    """
    if os.environ.get("PULSATILE_PUMP_EXECUTOR", "events") == "single":
        return SingleThreadedExecutor()
    try:
        from rclpy.experimental import EventsExecutor

        return EventsExecutor()
    except ImportError:  # pragma: no cover - older rclpy
        return SingleThreadedExecutor()


def run_node(factory: Callable[[], Node], args: Sequence[str] | None = None) -> int:
    """Create the node, spin it, and end quietly on Ctrl-C / SIGTERM; returns the exit code.

    The node's `close()`, when it has one, runs after spinning stops (also after a signal), so
    a recorder finishes its bag and a pump driver sets duty 0.
    """
    default_to_loopback()
    rclpy.init(args=args)
    node: Node | None = None
    code = 0
    try:
        try:
            node = factory()
        except RuntimeError:  # rclpy's RCLError: the context is gone while the node was made
            if rclpy.ok():
                raise
            return 0  # a SIGINT/SIGTERM during start-up (the graph stopping): stopped, not failed
        executor = make_executor()
        executor.add_node(node)
        # spin_once in a loop: the events executor's spin() was measured here to ignore
        # SIGINT and hold a core; spin_once wakes for every event and checks for shutdown.
        while rclpy.ok():
            try:
                executor.spin_once(timeout_sec=0.25)
            except RuntimeError:
                if rclpy.ok():
                    raise
                break  # the events executor can raise while a signal shuts the context down
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except StartupError as exc:
        print(f"error: {exc}", file=sys.stderr)
        code = 2
    finally:
        if node is not None:
            close = getattr(node, "close", None)
            if callable(close):
                try:
                    close()
                except Exception as exc:
                    print(f"error while closing {node.get_name()}: {exc}", file=sys.stderr)
                    code = code or 1
            node.destroy_node()
        rclpy.try_shutdown()
    return code

"""YAML files of the core: plain config files and ROS 2 parameter files (`ros__parameters`).

The identified model and the rig live in ROS 2 parameter files so nodes take them with
`--params-file`; the core reads and writes the same files without rclpy.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml

from .errors import PumpConfigError

MAX_CONFIG_BYTES = 1_000_000
"""Config files are small; a larger one is refused rather than parsed."""


class _NoAliasLoader(yaml.SafeLoader):
    """SafeLoader that refuses anchors/aliases: a hostile file cannot expand exponentially."""

    def compose_node(self, parent, index):  # type: ignore[override]
        if self.check_event(yaml.AliasEvent):
            event = self.peek_event()
            raise yaml.constructor.ConstructorError(
                None, None, "YAML aliases (*name) are not allowed in config files", event.start_mark
            )
        return super().compose_node(parent, index)


def _yaml_problem(exc: yaml.YAMLError) -> str:
    """What is wrong and on which line, e.g. "expected ',' or ']' at line 4, column 1"."""
    mark = getattr(exc, "problem_mark", None)
    problem = getattr(exc, "problem", None)
    if mark is None or not problem:
        return str(exc).replace("\n", " ")
    context, context_mark = getattr(exc, "context", None), getattr(exc, "context_mark", None)
    opening = f"{context} from line {context_mark.line + 1}: " if context and context_mark else ""
    return f"{opening}{problem} at line {mark.line + 1}, column {mark.column + 1}"


def load_yaml(path: str | Path) -> dict[str, Any]:
    """Load a YAML mapping, with a clear error for a missing, malformed or non-mapping file."""
    path = Path(path)
    try:
        size = path.stat().st_size
        if size > MAX_CONFIG_BYTES:
            raise PumpConfigError("file", str(path), f"a config file of at most {MAX_CONFIG_BYTES} bytes")
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise PumpConfigError("file", str(path), "a readable UTF-8 YAML file", None) from exc
    try:
        data = yaml.load(text, Loader=_NoAliasLoader)
    except yaml.YAMLError as exc:
        raise PumpConfigError("file", str(path), f"valid YAML ({_yaml_problem(exc)})") from exc
    if not isinstance(data, dict):
        raise PumpConfigError("file", str(path), "a YAML mapping at the top level")
    return data


def flatten(params: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested mappings to ROS dotted parameter names: {'model': {'p1': 1}} -> {'model.p1': 1}."""
    flat: dict[str, Any] = {}
    for key, value in params.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            flat.update(flatten(value, f"{name}."))
        else:
            flat[name] = value
    return flat


def unflatten(flat: Mapping[str, Any]) -> dict[str, Any]:
    """Inverse of flatten."""
    nested: dict[str, Any] = {}
    for name, value in flat.items():
        node = nested
        *parents, leaf = name.split(".")
        for part in parents:
            node = node.setdefault(part, {})
        node[leaf] = value
    return nested


def read_ros_parameters(path: str | Path, node_name: str | None = None) -> dict[str, Any]:
    """The flattened `ros__parameters` of a ROS 2 parameter file.

    Takes the section of `node_name` when present, else the wildcard `/**`, else the only
    section. Raises PumpConfigError when the file has no parameters section.
    """
    data = load_yaml(path)
    sections = {
        key: value["ros__parameters"]
        for key, value in data.items()
        if isinstance(value, Mapping) and isinstance(value.get("ros__parameters"), Mapping)
    }
    if not sections:
        raise PumpConfigError("ros__parameters", str(path), "a ROS 2 parameters file")
    for key in ([node_name, f"/{node_name}", f"/**/{node_name}"] if node_name else []) + ["/**", "**"]:
        if key in sections:
            return flatten(sections[key])
    if len(sections) == 1:
        return flatten(next(iter(sections.values())))
    raise PumpConfigError(
        "node section", str(path), f"one of {sorted(sections)} matching {node_name!r}"
    )


def write_ros_parameters(
    path: str | Path, params: Mapping[str, Any], header: str = "", node_name: str = "/**"
) -> Path:
    """Write dotted parameters as a ROS 2 parameter file; `header` becomes leading comments."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    body = yaml.safe_dump(
        {node_name: {"ros__parameters": unflatten(params)}}, sort_keys=False, width=100
    )
    comments = "".join(f"# {line}\n" if line else "#\n" for line in header.splitlines())
    path.write_text(comments + body)
    return path


def dataclass_from_parameters(
    cls: type,
    params: Mapping[str, Any],
    prefix: str,
    source: str | None = None,
    names: Mapping[str, str] | None = None,
) -> Any:
    """Build a frozen config dataclass from dotted parameters under `prefix`.

    Missing fields take the dataclass defaults; unknown names, wrong kinds (a list for a
    number, a bool for a float) and values the dataclass rejects raise PumpConfigError naming
    the dotted parameter. `names` maps parameter names to field names where they differ.
    Numbers are converted to the default's type (int or float), lists to tuples.
    """
    from dataclasses import MISSING, fields

    by_field = {f.name: f for f in fields(cls)}
    names = dict(names) if names else {name: name for name in by_field}
    values: dict[str, Any] = {}
    for key, value in params.items():
        if not key.startswith(prefix):
            continue
        name = key[len(prefix):]
        if name not in names:
            raise PumpConfigError(key, value, f"one of {sorted(names)}", source)
        field_name = names[name]
        default = by_field[field_name].default
        if default is MISSING:
            default = None
        if isinstance(default, tuple):
            if not isinstance(value, (list, tuple)):
                raise PumpConfigError(key, value, "a list", source)
            values[field_name] = tuple(value)
        elif isinstance(default, bool):
            if not isinstance(value, bool):
                raise PumpConfigError(key, value, "true or false", source)
            values[field_name] = value
        elif isinstance(default, (int, float)):
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise PumpConfigError(key, value, "a number", source)
            if isinstance(default, int) and float(value) != int(value):
                raise PumpConfigError(key, value, "an integer", source)
            values[field_name] = type(default)(value)
        else:
            values[field_name] = value
    try:
        return cls(**values)
    except PumpConfigError as exc:
        parameter = {field_name: name for name, field_name in names.items()}.get(exc.field, exc.field)
        field = exc.field if exc.field.startswith(prefix) else f"{prefix}{parameter}"
        raise PumpConfigError(field, exc.value, exc.allowed, source) from None
    except (TypeError, ValueError) as exc:
        raise PumpConfigError(f"{prefix}*", str(exc), "values of the documented types", source) from exc

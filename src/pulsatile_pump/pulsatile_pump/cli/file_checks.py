"""Every file a command is given, read and checked before anything starts.

A node started with a bad `--params-file` ends in rcl's "Failed to parse global arguments"
traceback, or refuses one parameter in its own log, while the rest of the graph waits. So
each command line tool (run_graph, identify, analyze, demo, waveform_tool, sdcard) calls
`check_files` once, first, and a bad file is answered with the file, the line or field and
what is allowed (a PumpConfigError, as the core's loaders do):

- ROS 2 parameter files (`--params`, and the model and rig files, which the nodes also take
  with --params-file) are read as rcl_yaml_param_parser reads them: every section a node name
  mapping to `ros__parameters`, every value a bool, integer, double or string, or a list of
  one of these kinds, typed by rcl's rules (quoted = string; an integer is not a double: ROS
  refuses `1000` for a double parameter); and, when the nodes the file is for are known, each
  parameter checked against the node's own ParamSpec (name, type, range, choices).
- model, rig, identification and waveform files go through the core's loaders, and the
  waveform is checked against the model's flow range, as the trajectory generator would.
- bags (analyze, identify --from-bag) are read by analysis.bag_reader.read_run, the commands'
  first step, which answers a bad one the same way (docs/bad_input.md): not checked twice here.
"""

from __future__ import annotations

import difflib
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from ..core.errors import InfeasibleWaveformError, PumpConfigError
from ..core.yaml_io import load_yaml

PARAMS = "ros__parameters"
ROS_BUILTIN_PARAMETERS = ("use_sim_time", "start_type_description_service")
"""Parameters rclpy declares on every node (and qos_overrides.*)."""

_INT = re.compile(r"[-+]?\d+")
_HEX = re.compile(r"[-+]?0[xX][0-9a-fA-F]+")
_BOOLS = {v: True for v in ("true", "True", "TRUE", "yes", "Yes", "YES", "on", "On", "ON")}
_BOOLS.update({v: False for v in ("false", "False", "FALSE", "no", "No", "NO", "off", "Off", "OFF")})
_KIND = {bool: "bool", int: "integer", float: "double", str: "string"}


@dataclass
class CheckedFiles:
    """What check_files read (the loaded objects, so a command does not read a file twice)."""

    model: Any = None
    rig: Any = None
    waveform: Any = None
    identification: Any = None
    parameters: dict[str, dict[str, dict[str, Any]]] = field(default_factory=dict)
    """parameters file -> node section -> flat parameters, typed as rcl types them."""


def _where(path: Path, line: int | None) -> str:
    return f"{path}, line {line}" if line else str(path)


def _rcl_scalar(node: yaml.ScalarNode) -> Any:
    """A scalar typed as rcl_yaml_param_parser types it (quoted: string; then bool, int, double)."""
    text = node.value
    if node.style in ("'", '"'):
        return text
    if text in _BOOLS:
        return _BOOLS[text]
    if _INT.fullmatch(text):
        return int(text, 10)
    if _HEX.fullmatch(text):
        return int(text, 16)
    if "_" not in text:  # strtod's doubles: 1.5, 1e3, inf, nan (and YAML's .inf, .nan)
        try:
            return float(text.lower().replace(".inf", "inf").replace(".nan", "nan"))
        except ValueError:
            pass
    return text


def _compose(path: Path) -> yaml.Node:
    """The YAML node tree of a file (load_yaml first: size, encoding, aliases, syntax, mapping)."""
    load_yaml(path)  # refuses files over MAX_CONFIG_BYTES, aliases, bad syntax, a non-mapping
    from ..core.yaml_io import _NoAliasLoader

    return yaml.compose(path.read_text(), Loader=_NoAliasLoader)


def _value(node: yaml.Node, name: str, path: Path) -> Any:
    line = node.start_mark.line + 1
    if isinstance(node, yaml.ScalarNode):
        return _rcl_scalar(node)
    if isinstance(node, yaml.SequenceNode):
        items = []
        for item in node.value:
            if not isinstance(item, yaml.ScalarNode):
                raise PumpConfigError(name, "a nested list or mapping", "a list of plain values",
                                      _where(path, item.start_mark.line + 1))
            items.append(_rcl_scalar(item))
        kinds = {type(v) for v in items}
        if len(kinds) > 1:
            found = ", ".join(sorted(_KIND[k] for k in kinds))
            raise PumpConfigError(name, items, f"a list of one kind (this one mixes {found}; "
                                  "write 1.0, not 1, in a list of doubles)", _where(path, line))
        return items
    raise PumpConfigError(name, "a mapping", "a value", _where(path, line))


def _parameters(node: yaml.Node, prefix: str, path: Path, out: dict[str, tuple[Any, int]]) -> None:
    """Flatten a ros__parameters mapping into dotted names -> (rcl-typed value, line)."""
    if isinstance(node, yaml.ScalarNode) and node.value in ("", "~", "null"):
        return  # an empty ros__parameters section
    if not isinstance(node, yaml.MappingNode):
        raise PumpConfigError(prefix.rstrip(".") or PARAMS, "a plain value", "a mapping of parameters",
                              _where(path, node.start_mark.line + 1))
    for key, value in node.value:
        name = f"{prefix}{key.value}"
        if name in out:  # YAML keeps the last silently; a lab's edit then does nothing
            where = _where(path, key.start_mark.line + 1)
            raise PumpConfigError(name, "given twice", "each parameter once", where)
        if isinstance(value, yaml.MappingNode):
            _parameters(value, f"{name}.", path, out)
        else:
            out[name] = (_value(value, name, path), key.start_mark.line + 1)


def _sections(node: yaml.MappingNode, path: Path, prefix: str = "") -> dict[str, dict[str, tuple[Any, int]]]:
    """Node name (nested keys joined by /) -> its flat parameters, as rcl reads a parameters file."""
    sections: dict[str, dict[str, tuple[Any, int]]] = {}
    for key, value in node.value:
        name = f"{prefix}/{key.value.strip('/')}" if prefix else key.value
        line = key.start_mark.line + 1
        if key.value == PARAMS:
            if not prefix:
                raise PumpConfigError(PARAMS, "at the top level", "a node name above it (e.g. /**:)",
                                      _where(path, line))
            flat: dict[str, tuple[Any, int]] = {}
            _parameters(value, "", path, flat)
            sections[prefix] = flat
        elif isinstance(value, yaml.MappingNode):
            sections.update(_sections(value, path, name))
        else:
            raise PumpConfigError(key.value, "a value outside ros__parameters",
                                  "a node name mapping to `ros__parameters:` (a ROS 2 parameters file)",
                                  _where(path, line))
    return sections


def _matches(pattern: str, node_name: str) -> bool:
    """rcl's node-name match: '/**' any namespaces, '*' one token; no leading '/' = from the root."""
    pattern = pattern if pattern.startswith("/") else "/" + pattern
    regex = "".join(
        "(/[^/]+)*" if token == "**" else "/[^/]+" if token == "*" else "/" + re.escape(token)
        for token in pattern.strip("/").split("/")
    )
    return re.fullmatch(regex or "/", node_name) is not None


def _check_against_spec(spec: Any, value: Any, section: str, where: str) -> None:
    name = f"{section}: {spec.name}"
    values = value if isinstance(value, list) else [value]
    if spec.base_type is float and any(isinstance(v, int) and not isinstance(v, bool) for v in values):
        raise PumpConfigError(name, value, f"a double ({spec.allowed()}): write {float(values[0])!r}, "
                              "ROS refuses an integer for a double parameter", where)
    if spec.is_array != isinstance(value, list):
        raise PumpConfigError(name, value, "a list" if spec.is_array else "a single value", where)
    try:
        spec.check(value)
    except PumpConfigError as exc:
        raise PumpConfigError(name, value, exc.allowed, where) from None


def check_parameters_file(
    path: str | Path, nodes: Sequence[str] = (), namespace: str = ""
) -> dict[str, dict[str, Any]]:
    """A ROS 2 parameters file as rcl reads it; with `nodes`, each value checked against their specs.

    Every parameter of a section that matches one of `nodes` (under `namespace`) must be a
    parameter of at least one of them, of its type and within its range.
    """
    path = Path(path)
    sections = _sections(_compose(path), path)
    if nodes:
        from ..nodes.interface_table import node_specs  # imports the nodes, hence rclpy

        specs = node_specs()
        ns = "/" + namespace.strip("/") if namespace.strip("/") else ""
        for section, params in sections.items():
            targets = [n for n in nodes if _matches(section, f"{ns}/{n}")]
            known = {spec.name: spec for n in targets for spec in specs.get(n, [])}
            for name, (value, line) in params.items() if targets else ():
                where = _where(path, line)
                if name in ROS_BUILTIN_PARAMETERS or name.startswith("qos_overrides."):
                    continue
                if name not in known:
                    close = difflib.get_close_matches(name, list(known), n=1)
                    hint = f" (did you mean {close[0]}?)" if close else ""
                    raise PumpConfigError(f"{section}: {name}", value,
                                          f"a parameter of {', '.join(targets)}{hint}", where)
                _check_against_spec(known[name], value, section, where)
    return {section: {k: v for k, (v, _) in params.items()} for section, params in sections.items()}


def _exists(path: str | Path, what: str) -> Path:
    path = Path(path)
    if not path.is_file():
        raise PumpConfigError(what, str(path), "an existing, readable file")
    return path


def check_files(
    model: str | Path | None = None,
    rig: str | Path | None = None,
    waveform: str | Path | None = None,
    parameters: Mapping[str | Path, Iterable[str]] | None = None,
    identification: str | Path | None = None,
    namespace: str = "",
    ros_parameter_files: bool = False,
    feasible: bool = True,
) -> CheckedFiles:
    """Read and check each file given (None = not given); raise PumpConfigError at the first bad one.

    parameters maps a ROS 2 parameters file to the nodes it is given to. ros_parameter_files:
    the model and rig files also go to nodes with --params-file (run_graph, demo), so they are
    read as rcl reads them too. feasible: the waveform must lie within the model's flow range
    (the default model's when no model file is given).
    """
    from ..core.model import PumpModel
    from ..core.paths import config_file
    from ..core.rig import SimulatedRig
    from ..core.waveform import FourierWaveform

    checked = CheckedFiles()
    for path, nodes in (parameters or {}).items():
        file = _exists(path, "parameters file")
        checked.parameters[str(path)] = check_parameters_file(file, list(nodes), namespace)
    if model is not None:
        if ros_parameter_files:
            check_parameters_file(_exists(model, "model file"))
        checked.model = PumpModel.load(_exists(model, "model file"))
    if rig is not None:
        if ros_parameter_files:
            check_parameters_file(_exists(rig, "rig file"))
        checked.rig = SimulatedRig.load(_exists(rig, "rig file"))
    if identification is not None:
        from ..core.identification import IdentificationConfig

        checked.identification = IdentificationConfig.load(_exists(identification, "identification file"))
    if waveform is not None:
        checked.waveform = FourierWaveform.from_yaml(_exists(waveform, "waveform file"))
        try:
            if feasible:
                low, high = (checked.model or PumpModel.load(config_file("model.yaml"))).flow_range_lpm()
                checked.waveform.check_feasible(high, low)
        except InfeasibleWaveformError as exc:
            allowed = f"a waveform the pump can give ({exc})"
            raise PumpConfigError("waveform file", str(waveform), allowed) from None
    return checked

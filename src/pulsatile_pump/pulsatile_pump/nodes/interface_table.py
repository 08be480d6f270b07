"""The README's interface table, generated from the nodes' own parameter specs.

    python -m pulsatile_pump.nodes.interface_table > docs/interface_table.md

Topics and QoS come from ros_interface (one place), parameters with their ranges from each
node's ParamSpecs, so the table cannot drift from the code. arduino_bridge is listed by its
topics only (its parameters are in its own module).
"""

from __future__ import annotations

from .. import ros_interface as ri

QOS = {
    "stream": "reliable, keep last 100, volatile",
    "event": "reliable, keep last 50, volatile",
    "latched": "reliable, keep last 1, transient local",
    "command": "reliable, keep last 10, volatile",
    "clock": "best effort, keep last 1",
    "diagnostics": "reliable, keep last 10, volatile",
}

def _type(topic: str) -> str:
    """The topic's message type as ros_interface has it, e.g. pulsatile_pump_interfaces/FlowSamples."""
    return ri.type_name(ri.TOPIC_TYPES[topic]).replace("/msg/", "/")


PRESSURE = f"{ri.PRESSURE_PREFIX}/<channel>"

TOPICS = [
    # topic, type, unit / layout, qos
    (ri.FLOW, _type(ri.FLOW), "header.stamp = first sample (ROS time), rig_time_s, sample_period_s, "
     "first_sample_index, flow_m3_per_s[] (m³/s)", "stream"),
    (ri.PERIOD_START, _type(ri.PERIOD_START), "header.stamp = period start (ROS time), period_index, "
     "start_time_s (rig clock)", "event"),
    (ri.REFERENCE, _type(ri.REFERENCE), "target flow per table sample, m³/s", "latched"),
    (ri.FEEDFORWARD_TABLE, _type(ri.FEEDFORWARD_TABLE), "unclipped feed-forward duty per table sample "
     "(duty[], fraction), sample_rate_hz, update_number 0", "latched"),
    (ri.DUTY_TABLE, _type(ri.DUTY_TABLE), "duty table from the next period boundary (duty[], fraction "
     "-1..1), sample_rate_hz, update_number N (lockstep handshake)", "latched"),
    (ri.DUTY_OFFSET, _type(ri.DUTY_OFFSET), "run-to-run offset added from the next boundary, duty fraction",
     "latched"),
    (ri.DUTY_COMMAND, _type(ri.DUTY_COMMAND), "direct duty (streaming mode), fraction", "command"),
    (ri.PLAY_ONCE_TABLE, _type(ri.PLAY_ONCE_TABLE), "duty table played once (identification), fraction",
     "latched"),
    (ri.DUTY_APPLIED, _type(ri.DUTY_APPLIED), "as `flow`, duty[] applied (after limits, PWM steps)",
     "stream"),
    (ri.PERIOD_METRICS, _type(ri.PERIOD_METRICS), "per-period metrics by name (%, s, l/min, duty, ms), "
     "header.stamp = the period's start", "stream"),
    (ri.CONTROLLER_STATE, _type(ri.CONTROLLER_STATE), "supervisor: controller, periods done/learned/skipped, "
     "offset, the controller's state() by name, model match (1 Hz)", "event"),
    (PRESSURE, "sensor_msgs/FluidPressure", "pressure, Pa, 100 Hz (10 ms means), stamped at each window's "
     "centre; sim_pump `downstream` (windkessel), flow_sensor `pressure.names`", "stream"),
    (ri.MODEL, _type(ri.MODEL), "model.* as a ROS 2 parameters YAML (supervisor: the refined model, "
     "with refinement.* saying what changed and when)", "latched"),
    (ri.STATUS, _type(ri.STATUS), "JSON: node, state, counters, last_error", "event"),
    (ri.RECORDED, _type(ri.RECORDED),
     "labelled [recorder_id, sample_time_s, flow_samples]: flow written up to (lockstep back-pressure)",
     "event"),
    ("sim/analog", "std_msgs/Float64MultiArray", "sim only: [time_s; sensor V; sync V; pressure V...] × n "
     "(DAQ wires)", "stream"),
    ("/clock", "rosgraph_msgs/Clock", "sim_pump's sample clock mapped to ROS time (starts at the wall time "
     "the run began), s", "clock"),
    (
        "/diagnostics",
        "diagnostic_msgs/DiagnosticArray",
        "1 Hz from every node: `<node>: <task>` OK/WARN/ERROR with key/values (nodes/diagnostics.py)",
        "diagnostics",
    ),
]

NODES = {
    "sim_pump": {
        "pub": [ri.FLOW, ri.PERIOD_START, ri.DUTY_APPLIED, "pressure/downstream", ri.STATUS, "sim/analog",
                "/clock", "/diagnostics"],
        "sub": [ri.DUTY_TABLE, ri.DUTY_OFFSET, ri.DUTY_COMMAND, ri.PLAY_ONCE_TABLE, ri.PERIOD_METRICS,
                ri.RECORDED],
        "srv": "`stop` (std_srvs/Trigger): duty 0 from the next sample, playback stopped, latched; "
        "`resume` (std_srvs/Trigger): clears the latch",
    },
    "flow_sensor (lifecycle)": {
        "pub": [ri.FLOW, ri.PERIOD_START, PRESSURE, ri.STATUS, "/diagnostics"],
        "sub": ["sim/analog (source sim)"],
        "srv": "lifecycle services (change_state, get_state, ...)",
    },
    "trajectory_generator": {
        "pub": [ri.REFERENCE, ri.FEEDFORWARD_TABLE, ri.MODEL, ri.STATUS, "/diagnostics"],
        "sub": [f"{ri.MODEL} (volatile: the models the supervisor adopts from then on)"],
        "srv": "",
    },
    "run_to_run_supervisor": {
        "pub": [ri.DUTY_TABLE, ri.DUTY_OFFSET, ri.PERIOD_METRICS, ri.CONTROLLER_STATE, ri.MODEL, ri.STATUS,
                "/diagnostics"],
        "sub": [ri.FLOW, ri.PERIOD_START, ri.MODEL, "(during `reidentify`) `duty_applied`"],
        "srv": "`reidentify` (pulsatile_pump_interfaces/srv/Reidentify; publishes `play_once_table`)",
    },
    "bag_recorder": {
        "pub": [ri.STATUS, ri.RECORDED, "/diagnostics"],
        "sub": ["every topic above except sim/analog and /clock"],
        "srv": "",
    },
    "arduino_bridge (lifecycle)": {
        "pub": [ri.PERIOD_START, ri.DUTY_APPLIED, ri.STATUS, "/diagnostics"],
        "sub": [ri.DUTY_TABLE, ri.DUTY_OFFSET, ri.DUTY_COMMAND, ri.PLAY_ONCE_TABLE],
        "srv": "`stop` (std_srvs/Trigger): duty 0, latched; `resume` (std_srvs/Trigger) clears it; "
               "`save_standalone` (std_srvs/SetBool): playing table to EEPROM",
    },
}


def node_specs() -> dict[str, list]:
    """Every node's ParamSpecs, by node name (the table below, and cli/file_checks.py)."""
    from . import (
        arduino_bridge,
        bag_recorder,
        flow_sensor,
        foxglove_bridge_lite,
        model_keeping,
        reidentify,
        run_to_run_supervisor,
        sim_pump,
        trajectory_generator,
    )
    from .run_config import control_specs, model_specs, waveform_specs

    shared = waveform_specs() + model_specs() + control_specs()
    return {
        "sim_pump": sim_pump.SPECS + sim_pump.plant_and_rig_specs(),
        "flow_sensor": flow_sensor.SPECS,
        "trajectory_generator": trajectory_generator.SPECS + shared,
        "run_to_run_supervisor": (run_to_run_supervisor.SPECS + model_keeping.SPECS + reidentify.SPECS
                                  + shared),
        "bag_recorder": bag_recorder.SPECS,
        "arduino_bridge": arduino_bridge.SPECS,
        "foxglove_bridge_lite": foxglove_bridge_lite.SPECS,
    }


def _specs():
    """The nodes of the table, labelled as in NODES (foxglove_bridge_lite is a viewer, not listed)."""
    specs = node_specs()
    return {label: specs[label.split(" ")[0]] for label in NODES}


def _default(value) -> str:
    text = repr(value) if not isinstance(value, str) else (value or '""')
    if "/" in text and len(text) > 40:
        text = "…/" + text.rsplit("/", 2)[-2] + "/" + text.rsplit("/", 1)[-1]
    return text.replace("|", "\\|")


def markdown() -> str:
    """The whole interface table as Markdown."""
    lines = [
        "# Interface table",
        "",
        "Generated by `python -m pulsatile_pump.nodes.interface_table` from the nodes' parameter specs.",
        "All names relative (REP 144): run a rig under a namespace (`pump1/flow`); `/clock` and",
        "`/diagnostics` are global.",
        "Units on topics follow REP 103 (flow m³/s, duty fraction, time s); parameters name their units.",
        "Every parameter has a descriptor with its range; a bad value (NaN, out of range, an unstable",
        "model, an infeasible waveform) is refused with the reason and the previous value stays.",
        "",
        "## Topics",
        "",
        "| topic | type | unit / layout | QoS |",
        "|---|---|---|---|",
    ]
    lines += [f"| `{t}` | {ty} | {unit} | {QOS[q]} |" for t, ty, unit, q in TOPICS]
    lines += ["", "## Nodes", "", "| node | publishes | subscribes | services |", "|---|---|---|---|"]
    for node, io in NODES.items():
        pub = ", ".join(f"`{t}`" for t in io["pub"])
        sub = ", ".join(f"`{t}`" if " " not in t else t for t in io["sub"]) or "-"
        lines.append(f"| {node} | {pub} | {sub} | {io['srv'] or '-'} |")
    lines += ["", "## Parameters", ""]
    for node, specs in _specs().items():
        lines += [f"### {node}", "", "| parameter | default | allowed | meaning |", "|---|---|---|---|"]
        for spec in specs:
            flag = " (fixed at start)" if spec.read_only else ""
            lines.append(
                f"| `{spec.name}` | {_default(spec.default)} | {spec.allowed()} | {spec.description}{flag} |"
            )
        lines.append("")
    return "\n".join(lines)


if __name__ == "__main__":
    print(markdown())

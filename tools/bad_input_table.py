"""Write docs/bad_input.md: every kind of bad input and the exact message it gets.

Each case is run for real (nothing is typed in by hand), so the table cannot drift from the
code; test/unit/test_bad_input_table.py runs the same cases and checks each one is refused
with a message that names the field.
"""

from __future__ import annotations

import sys
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "src" / "pulsatile_pump"))

from pulsatile_pump.core.model import PumpModel, paper_model  # noqa: E402
from pulsatile_pump.core.rig import RigConfig, SimulatedRig  # noqa: E402
from pulsatile_pump.core.waveform import FourierWaveform  # noqa: E402


def _open_missing_port(_folder: Path) -> None:
    from pulsatile_pump.protocol.link import SerialLink

    SerialLink("/dev/ttyACM_does_not_exist").open()


def _not_our_firmware(_folder: Path) -> None:
    """A port that answers, but with text (an Arduino running another sketch)."""
    import os
    import threading
    import tty

    from pulsatile_pump.protocol.link import SerialLink

    master, slave = os.openpty()
    tty.setraw(slave)
    stop = threading.Event()

    def chatter() -> None:
        while not stop.wait(0.05):
            os.write(master, b"Hello from another sketch\r\n")

    threading.Thread(target=chatter, daemon=True).start()
    link = SerialLink(os.ttyname(slave))
    try:
        link.open()
        link.handshake(timeout_s=1.0)
    finally:
        stop.set()
        link.close()
        os.close(master)
        os.close(slave)


def _foreign_bag(folder: Path) -> None:
    from pulsatile_pump.analysis.bag_reader import read_run
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    bag = folder / "someone_elses_bag"
    with Writer(bag, version=8) as writer:
        connection = writer.add_connection("/chatter", "std_msgs/msg/String", typestore=store)
        message = store.types["std_msgs/msg/String"](data="hi")
        writer.write(connection, 1, store.serialize_cdr(message, "std_msgs/msg/String"))
    read_run(bag)


def _not_a_bag(folder: Path) -> None:
    from pulsatile_pump.analysis.bag_reader import read_run

    (folder / "notes").mkdir(exist_ok=True)
    (folder / "notes" / "readme.txt").write_text("not a bag")
    read_run(folder / "notes")


def _graph_file(folder: Path, node: str, line: str) -> None:
    """A parameters file for run_graph --params, checked as run_graph checks it."""
    from pulsatile_pump.cli.file_checks import check_files

    check_files(parameters={_write(folder, "graph.yaml", f"/**/{node}:\n  ros__parameters:\n    {line}\n"): [node]})


def _run_graph_model(folder: Path, text: str) -> None:
    from pulsatile_pump.cli.file_checks import check_files

    check_files(model=_write(folder, "m.yaml", text), ros_parameter_files=True)


def _checked_waveform(folder: Path, text: str) -> None:
    from pulsatile_pump.cli.file_checks import check_files

    check_files(waveform=_write(folder, "w.yaml", text))


PAPER_LITERAL = np.array([-0.015 - 1.0j, -0.036 - 0.03j, -6e-3 + 1.2e-3j, -0.012 + 6e-4j])


@dataclass(frozen=True)
class BadInput:
    """One bad input: what it is, the field the message must name, and how to provoke it."""

    kind: str
    description: str
    must_name: str
    provoke: Callable[[Path], object]


def _write(folder: Path, name: str, text: str) -> Path:
    path = folder / name
    path.write_text(text)
    return path


def _model_text(**changes: object) -> str:
    params = paper_model().to_parameters()
    params.update({f"model.{k}": v for k, v in changes.items()})
    lines = ["/**:", "  ros__parameters:"]
    lines += [f"    {key}: {value!r}".replace("nan", ".nan").replace("inf", ".inf") for key, value in params.items()]
    return "\n".join(lines) + "\n"


CASES: list[BadInput] = [
    BadInput("model file", "unstable pole", "model.denominator",
             lambda d: PumpModel.load(_write(d, "m.yaml", _model_text(denominator=[1.0, -0.5, 100.0])))),
    BadInput("model file", "p2 <= 0 (non-monotonic map)", "model.nonlinearity.p2_per_count",
             lambda d: PumpModel.load(_write(d, "m.yaml", _model_text(**{"nonlinearity.p2_per_count": 0.0})))),
    BadInput("model file", "NaN gain", "model.nonlinearity.p1_lpm",
             lambda d: PumpModel.load(_write(d, "m.yaml", _model_text(**{"nonlinearity.p1_lpm": float("nan")})))),
    BadInput("model file", "infinite numerator", "model.numerator[0]",
             lambda d: PumpModel.load(_write(d, "m.yaml", _model_text(numerator=[float("inf")])))),
    BadInput("model file", "two quadrants", "model.actuator.quadrants",
             lambda d: PumpModel.load(_write(d, "m.yaml", _model_text(**{"actuator.quadrants": 2})))),
    BadInput("any YAML", "alias bomb (billion laughs)", "aliases",
             lambda d: PumpModel.load(_write(d, "m.yaml", "a: &a [1, 1]\nb: [*a, *a]\n"))),
    BadInput("any YAML", "arbitrary Python object tag", "valid YAML",
             lambda d: PumpModel.load(_write(d, "m.yaml", "!!python/object/apply:os.system ['true']\n"))),
    BadInput("any YAML", "not YAML at all", "valid YAML",
             lambda d: FourierWaveform.from_yaml(_write(d, "w.yaml", "{[unclosed\n"))),
    BadInput("waveform file", "negative period", "period_s",
             lambda d: FourierWaveform.from_yaml(_write(d, "w.yaml", "period_s: -1\nmean_lpm: 1\nharmonics_lpm: []\n"))),
    BadInput("waveform file", "harmonic not [re, im]", "harmonics_lpm[c_2]",
             lambda d: FourierWaveform.from_yaml(
                 _write(d, "w.yaml", "period_s: 1\nmean_lpm: 1\nharmonics_lpm: [[0, 0.1], [1]]\n"))),
    BadInput("waveform", "the paper's literal table (c1 = -0.015 - i)", "t = ",
             lambda d: FourierWaveform(1.0, 0.9, PAPER_LITERAL, name="paper_literal").check_feasible(
                 paper_model().flow_range_lpm()[1])),
    BadInput("waveform", "above the pump's maximum", "maximum steady flow",
             lambda d: FourierWaveform(1.0, 1.5, np.array([0.2j]), name="too_high").check_feasible(
                 paper_model().flow_range_lpm()[1])),
    BadInput("parameters file", "run_graph --model: not YAML (was rcl's 'Failed to parse global arguments')",
             "line 4", lambda d: _run_graph_model(d, "/**:\n  ros__parameters:\n    model: {name: [unclosed\n")),
    BadInput("parameters file", "a value outside ros__parameters", "ros__parameters",
             lambda d: _run_graph_model(d, "/**:\n  model:\n    name: x\n")),
    BadInput("parameters file", "a misspelt parameter", "did you mean block_size",
             lambda d: _graph_file(d, "sim_pump", "blok_size: 50")),
    BadInput("parameters file", "an integer for a double parameter", "write 1000.0",
             lambda d: _graph_file(d, "trajectory_generator", "table_rate_hz: 1000")),
    BadInput("parameters file", "a list mixing integers and doubles", "one kind",
             lambda d: _graph_file(d, "trajectory_generator", "model: {numerator: [4617, 1.0]}")),
    BadInput("parameters file", "a node parameter out of its range", "sim_pump: block_size",
             lambda d: _graph_file(d, "sim_pump", "block_size: 0")),
    BadInput("parameters file", "a parameter given twice", "once",
             lambda d: _graph_file(d, "sim_pump", "block_size: 50\n    block_size: 20")),
    BadInput("waveform file", "beyond the model's flow range (run_graph, demo, sdcard)", "a waveform the pump can give",
             lambda d: _checked_waveform(d, "period_s: 1\nmean_lpm: 1.5\nharmonics_lpm: [[0, 0.2]]\n")),
    BadInput("rig file", "unknown parameter", "rig.bogus",
             lambda d: RigConfig.from_parameters({"rig.bogus": 1.0})),
    BadInput("rig file", "sensor filter above Nyquist", "rig.sensor_cutoff_hz",
             lambda d: RigConfig(sensor_cutoff_hz=800.0)),
    BadInput("rig input", "NaN duty", "duty",
             lambda d: SimulatedRig(paper_model()).run(np.array([0.2, np.nan]))),
    BadInput("serial port", "a port that does not exist", "ttyACM_does_not_exist", _open_missing_port),
    BadInput("serial port", "not our firmware (no HELLO, wrong handshake)", "no HELLO", _not_our_firmware),
    BadInput("bag", "a rosbag2 of another project", "flow", _foreign_bag),
    BadInput("bag", "a folder that is not a bag", "notes", _not_a_bag),
]


def run_case(case: BadInput, folder: Path) -> str:
    """The message the case gets; raises AssertionError if it was accepted."""
    try:
        case.provoke(folder)
    except Exception as exc:  # the table shows whatever the refusal is
        return f"{type(exc).__name__}: {exc}"
    raise AssertionError(f"{case.kind}: {case.description} was accepted")


def table() -> str:
    rows = ["| input | case | message |", "|---|---|---|"]
    with tempfile.TemporaryDirectory() as tmp:
        for case in CASES:
            message = run_case(case, Path(tmp)).replace(tmp, "<dir>").replace("|", "\\|")
            rows.append(f"| {case.kind} | {case.description} | `{message}` |")
    return "\n".join(rows)


def main() -> None:
    out = REPO / "docs" / "bad_input.md"
    header = (
        "# Bad input and the message it gets\n\n"
        "Generated by `tools/bad_input_table.py` from the real code (each case is run).\n"
        "Nothing already recorded is touched by any of these: they are refused before use.\n"
        "Every command (run_graph, identify, demo, waveform_tool, sdcard) reads and checks each file\n"
        "it is given before it starts anything (cli/file_checks.py): ROS 2 parameter files as rcl\n"
        "reads them and against each node's parameter specs, model, rig, programme and waveform\n"
        "files with the core's loaders, the waveform against the model's flow range. `analyze` and\n"
        "`identify --from-bag` read their bags first with the bag reader (rows `bag`).\n\n"
    )
    out.write_text(header + table() + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()

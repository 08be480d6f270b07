"""`demo`: the whole job on the built-in simulated pump, through the ROS 2 node graph (`make demo`).

  1. identify: the identification programme through the graph (sim_pump + `identify`), else the
     core's identify_rig on the simulated rig, else the shipped config/model.yaml (said so);
  2. the trajectory generator computes the feed-forward from that model;
  3. 20 periods of run-to-run with ILC (the paper's mode when this core has no ILC), sim_pump in
     lockstep, faster than real time, every topic recorded in a bag;
  4. the per-period error table in the paper's terms, and figures (the analysis report of the
     bag plus the error per period).
Everything goes to bags/demo_<UTC time>/ (model, identification report, bag, figures).
`demo --core` runs the core closed loop alone (no ROS processes).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

from ..core.closed_loop import error_table, run_closed_loop
from ..core.control.paper_mode import PaperModeController
from ..core.errors import InfeasibleWaveformError, PumpConfigError
from ..core.metrics import PAPER_MAX_ERROR_PCT, PAPER_MEAN_ERROR_PCT
from ..core.model import PumpModel
from ..core.paths import bags_dir, config_file
from ..core.rig import SimulatedRig
from ..core.waveform import FourierWaveform
from .file_checks import check_files


def _say(text: str) -> None:
    print(text, flush=True)


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env["PYTHONUNBUFFERED"] = "1"
    return env


def identify_through_graph(out: Path, rig_file: str) -> Path:
    """sim_pump (lockstep) + the `identify` command through the graph; returns the model file."""
    model_file = out / "model.yaml"
    pump = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "pulsatile_pump.nodes.sim_pump",
            "--ros-args",
            "--params-file",
            rig_file,
            "-p",
            "publish_clock:=false",
            "-p",
            "free_run_speed:=20.0",
        ],
        env=_env(),
        stdout=(out / "identify_sim_pump.log").open("wb"),
        stderr=subprocess.STDOUT,
        start_new_session=True,
    )
    try:
        result = subprocess.run(
            [
                sys.executable,
                "-m",
                "pulsatile_pump.cli.identify",
                "--output",
                str(model_file),
                "--folder",
                str(out / "identification"),
                "--quiet",
                "--sensor-from",  # the lab knows its flowmeter's filter setting: taken out of the model
                rig_file,
            ],
            env=_env(),
            capture_output=True,
            text=True,
            timeout=600,
        )
    finally:
        pump.send_signal(2)
        try:
            pump.wait(15)
        except subprocess.TimeoutExpired:
            pump.kill()
    if result.returncode != 0 or not model_file.exists():
        raise RuntimeError(
            (result.stdout + result.stderr).strip()[-800:] or f"identify exit {result.returncode}"
        )
    return model_file


def identify_in_core(out: Path, rig_file: str) -> Path:
    """The core's identify_rig on the simulated rig (no ROS)."""
    from ..core.identification import identify_rig

    rig = SimulatedRig.load(rig_file)
    result = identify_rig(rig, sensor=rig.config.sensor)  # the flowmeter's setting is known
    if getattr(result, "model", None) is None:
        raise RuntimeError("identify_rig returned no model")
    note = "identified by demo (core identify_rig on the simulated rig)"
    return result.save_model(out / "model.yaml", note)


def identify(out: Path, rig_file: str, how: str) -> tuple[Path, str]:
    """The model to control with, and how it was obtained."""
    attempts = {"graph": identify_through_graph, "core": identify_in_core}
    order = ["graph", "core"] if how == "graph" else (["core"] if how == "core" else [])
    for name in order:
        try:
            started = time.monotonic()
            path = attempts[name](out, rig_file)
            return (
                path,
                f"identified ({'through the node graph' if name == 'graph' else 'core identify_rig'}, "
                f"{time.monotonic() - started:.0f} s)",
            )
        except Exception as exc:
            _say(
                f"note: identification {name} did not work "
                f"({str(exc).splitlines()[-1] if str(exc) else repr(exc)})"
            )
    shipped = config_file("model.yaml")
    return shipped, f"the shipped {shipped} (identification skipped or failed)"


def choose_controller(requested: str) -> str:
    try:
        from ..core.control.modes import MODES
    except ImportError:
        MODES = ("paper",)
    if requested != "auto":
        return requested
    if "ilc" in MODES:
        return "ilc"
    _say("note: this core has no ILC yet; running the paper's feed-forward + run-to-run")
    return "paper"


def error_figure(rows: list[dict], path: Path, title: str) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    periods = [int(r["period_index"]) for r in rows]
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.semilogy(periods, [r["mean_pct"] for r in rows], "o-", label="mean error")
    ax.semilogy(periods, [r["max_pct"] for r in rows], "s-", label="max error")
    ax.axhline(PAPER_MEAN_ERROR_PCT, color="grey", ls="--", label=f"paper mean {PAPER_MEAN_ERROR_PCT} %")
    ax.axhline(PAPER_MAX_ERROR_PCT, color="grey", ls=":", label=f"paper max {PAPER_MAX_ERROR_PCT} %")
    ax.xaxis.set_major_locator(plt.MaxNLocator(integer=True))
    ax.set_xlabel("period")
    ax.set_ylabel("relative error, % (paper metric)")
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def run_core(args: argparse.Namespace) -> int:
    rig = SimulatedRig.load(args.rig)
    model = PumpModel.load(args.model or config_file("model.yaml"))
    waveform = FourierWaveform.from_yaml(args.waveform)
    controller = PaperModeController(model, waveform, rig.config.sample_rate_hz)
    results = run_closed_loop(rig, controller, args.periods)
    _say(
        f"Paper mode (feed-forward + run-to-run) on the simulated rig (core only), waveform '{waveform.name}'"
    )
    _say(error_table(results))
    _say(f"paper reports: mean {PAPER_MEAN_ERROR_PCT} %, max {PAPER_MAX_ERROR_PCT} %")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="demo", description=__doc__.split("\n\n")[0])
    parser.add_argument("--periods", type=int, default=20, help="periods of run-to-run (default 20)")
    parser.add_argument(
        "--controller", default="auto", help="auto (ILC when the core has it), paper, inversion, ilc"
    )
    parser.add_argument(
        "--identify",
        choices=("graph", "core", "none"),
        default="graph",
        help="how to get the model (default: through the graph)",
    )
    parser.add_argument("--model", default="", help="use this model file (skips identification)")
    parser.add_argument("--rig", default=str(config_file("sim_rig.yaml")), help="simulated rig file")
    parser.add_argument(
        "--waveform", default=str(config_file("waveforms", "fistula_paper.yaml")), help="waveform"
    )
    parser.add_argument("--out", default="", help="output folder (default bags/demo_<time>)")
    parser.add_argument("--core", action="store_true", help="core closed loop only, no ROS processes")
    args = parser.parse_args(argv)
    if args.periods < 1:
        parser.error("--periods must be >= 1")
    try:  # every file first: nothing is identified or started for a run that cannot go
        check_files(model=args.model or None, rig=args.rig, waveform=args.waveform, ros_parameter_files=True)
    except (PumpConfigError, InfeasibleWaveformError) as exc:
        print(f"demo: error: {exc}", file=sys.stderr)
        return 2
    if args.core:
        return run_core(args)

    from ..ros_interface import default_to_loopback
    from .run_graph import CLEAN_EXIT, TABLE_HEADER, GraphOptions, format_row, run

    default_to_loopback()
    out = Path(args.out) if args.out else bags_dir() / time.strftime("demo_%Y%m%d_%H%M%S", time.gmtime())
    out.mkdir(parents=True, exist_ok=True)
    started = time.monotonic()
    _say(f"demo: everything goes to {out}")
    _say("1/4 identification on the simulated pump ...")
    if args.model:
        model_file, how = Path(args.model), f"given ({args.model})"
    else:
        model_file, how = identify(out, args.rig, args.identify)
    model = PumpModel.load(model_file)
    _say(f"    model: {how}")
    _say(
        f"    P(s) poles {', '.join(f'{p:.3g}' for p in model.poles)} rad/s; "
        f"Q = {model.nonlinearity.p1_lpm:.4g} ln({model.nonlinearity.p2_per_count:.4g} x + "
        f"{model.nonlinearity.p3:.4g}) + {model.nonlinearity.p4_lpm:.4g} l/min"
    )
    controller = choose_controller(args.controller)
    _say(
        f"2/4 feed-forward from the trajectory generator; 3/4 {args.periods} periods of "
        f"{'ILC' if controller == 'ilc' else controller + ' mode'} through the node graph (lockstep) ..."
    )
    options = GraphOptions(
        periods=args.periods,
        controller=controller,
        model_file=str(model_file),
        rig_file=args.rig,
        waveform_file=args.waveform,
        bag_path=str(out / "run"),
    )
    graph_started = time.monotonic()
    rows, graph = run(options, quiet=True)
    graph_wall = time.monotonic() - graph_started
    rows = rows[: args.periods]
    if len(rows) < args.periods or any(c not in CLEAN_EXIT for c in graph.exit_codes.values()):
        _say(
            f"the graph did not finish: {len(rows)} periods, exit codes {graph.exit_codes}; "
            f"logs in {graph.log_dir}"
        )
        return 1
    _say(
        "4/4 per-period error (the paper's metric: 10 Hz zero-phase 5th-order Butterworth, "
        "|Q - Q_ref| / Q_ref)"
    )
    _say(TABLE_HEADER)
    for row in rows:
        _say(format_row(row))
    last = rows[-1]
    _say(
        f"last period: mean {last['mean_pct']:.2f} %, max {last['max_pct']:.2f} % "
        f"at t = {last['t_max_s']:.3f} s; "
        f"paper: mean {PAPER_MEAN_ERROR_PCT} %, max {PAPER_MAX_ERROR_PCT} %"
    )
    sim = graph.final_status.get("sim_pump", {})
    _say(
        f"graph: {args.periods} simulated seconds; sim_pump ran at "
        f"{float(sim.get('speed_x_real_time', 0)):.1f}x "
        f"real time ({graph_wall:.1f} s wall with start-up and shutdown), "
        f"{sim.get('lockstep_timeouts', '?')} lockstep timeouts"
    )
    figure = error_figure(
        rows, out / "figures" / "error_per_period.png", f"{controller} through the node graph, simulated pump"
    )
    written = [figure]
    report = out / "report"
    analysed = subprocess.run(
        [
            sys.executable,
            "-m",
            "pulsatile_pump.cli.analyze",
            str(out / "run"),
            "--out",
            str(report),
            "--quiet",
        ],
        env=_env(),
        capture_output=True,
        text=True,
        timeout=600,
    )
    if analysed.returncode == 0:
        written += sorted(report.glob("*.png"))
    else:
        _say(
            f"note: analyze could not report on the bag: {(analysed.stdout + analysed.stderr).strip()[-300:]}"
        )
    _say(f"bag: {out / 'run'} (rosbag2, MCAP; read it with `analyze {out / 'run'}` or Foxglove)")
    _say("figures: " + ", ".join(str(p) for p in written))
    if (report / "report.md").exists():
        _say(f"report: {report / 'report.md'} (per-period metrics, paper-style figures, CSV)")
    _say(f"demo done in {time.monotonic() - started:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

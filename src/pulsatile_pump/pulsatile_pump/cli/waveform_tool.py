"""waveform_tool: import, rescale and check flow waveforms for the rig (no ROS needed).

    waveform_tool fit patient.csv --harmonics 8 --flow-unit ml/s --mean-lpm 0.9 --out my.yaml --plot my.png
    waveform_tool scale config/waveforms/carotid_scaled.yaml --heart-rate-bpm 75 --pi 0.4 --out fast.yaml
    waveform_tool check my.yaml --model config/model.yaml --simulate 10
    waveform_tool plot my.yaml --out my.png
    waveform_tool library [--write]

A waveform the pump cannot give (below its minimum or above its maximum steady flow) is not
written unless --force; `check` exits with 1 for it.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..analysis.waveform_tools import (
    FLOW_UNITS_TO_LPM,
    check_against_pump,
    fit_csv,
    plot_waveform,
    rescale,
)
from ..core.errors import InfeasibleWaveformError, PumpConfigError
from ..core.model import PumpModel
from ..core.paths import config_file
from ..core.waveform import FourierWaveform
from .file_checks import check_files

INFEASIBLE = 1
BAD_INPUT = 2


def _model(path: str | None) -> PumpModel:
    return PumpModel.load(path or config_file("model.yaml"))


def _add_scaling(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--mean-lpm", type=float, help="new mean flow (l/min)")
    parser.add_argument("--heart-rate-bpm", type=float, help="new heart rate (beats/min)")
    parser.add_argument("--pi", type=float, help="new pulsatility index (max - min) / mean")
    parser.add_argument("--name", help="name stored in the YAML")


def _add_output(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--model", help="pump model YAML to check against (default config/model.yaml)")
    parser.add_argument("--out", help="waveform YAML to write")
    parser.add_argument("--plot", help="PNG of the samples, the fit and the pump's limits")
    parser.add_argument("--force", action="store_true", help="write even when the pump cannot give it")


def _simulate(waveform: FourierWaveform, model: PumpModel, periods: int) -> list[str]:
    """Play the waveform on a simulated rig with `model` as the plant, ILC, as a last check."""
    from ..core.closed_loop import run_closed_loop
    from ..core.control.ilc import IterativeLearningController
    from ..core.rig import RigConfig, SimulatedRig

    rig = SimulatedRig(model, RigConfig())
    rate = rig.config.sample_rate_hz
    controller = IterativeLearningController(model, waveform, rate, sensor=rig.config.sensor)
    results = run_closed_loop(rig, controller, periods)
    last = results[-1].error
    return [
        f"simulated {periods} periods (ILC, this model as the plant, default sensor and dead band): "
        f"last period mean error {last.mean_pct:.2f} %, max {last.max_pct:.2f} % at {last.t_max_s:.3f} s",
    ]


def _finish(waveform: FourierWaveform, args: argparse.Namespace, samples=None, comment: str = "") -> int:
    model = _model(args.model)
    check = check_against_pump(waveform, model)
    print(f"{waveform.name}: {waveform.n_harmonics} harmonics, period {waveform.period_s:.4g} s")
    for line in check.lines():
        print("  " + line)
    if args.plot:
        print(f"plot: {plot_waveform(waveform, args.plot, samples, model)}")
    if args.out:
        if not check.feasible and not args.force:
            print(
                f"not written: {args.out} (the pump cannot give it; --force writes it anyway)",
                file=sys.stderr,
            )
            return INFEASIBLE
        print(f"waveform: {waveform.to_yaml(args.out, comment)}")
    return 0 if check.feasible else INFEASIBLE


def cmd_fit(args: argparse.Namespace) -> int:
    waveform, t, q = fit_csv(args.csv, args.harmonics, args.period_s, args.flow_unit, args.name)
    original = waveform
    if args.mean_lpm is not None or args.heart_rate_bpm is not None or args.pi is not None:
        waveform = rescale(waveform, args.mean_lpm, args.heart_rate_bpm, args.pi, args.name)
        # samples on the plot in the rescaled waveform's units and time
        t = t * waveform.period_s / original.period_s
        q = waveform.mean_lpm + (q - original.mean_lpm) * _harmonic_gain(original, waveform)
    comment = f"Fitted by waveform_tool from {Path(args.csv).name} ({args.harmonics} harmonics)."
    return _finish(waveform, args, (t, q), comment)


def _harmonic_gain(before: FourierWaveform, after: FourierWaveform) -> float:
    """Factor the rescaling applied to the pulsatile part (for plotting the samples alongside)."""
    if not before.n_harmonics:
        return 1.0
    big = int(abs(before.harmonics_lpm).argmax())
    return float(abs(after.harmonics_lpm[big]) / abs(before.harmonics_lpm[big]))


def cmd_scale(args: argparse.Namespace) -> int:
    waveform = rescale(
        FourierWaveform.from_yaml(args.waveform), args.mean_lpm, args.heart_rate_bpm, args.pi, args.name
    )
    return _finish(waveform, args, None, f"Rescaled by waveform_tool from {Path(args.waveform).name}.")


def cmd_check(args: argparse.Namespace) -> int:
    waveform = FourierWaveform.from_yaml(args.waveform)
    args.out = None
    args.force = False
    status = _finish(waveform, args)
    if status == 0:
        from ..core.control.optimum import model_optimum

        print("  " + model_optimum(waveform=waveform, model=_model(args.model)).line())
    if args.simulate and status == 0:
        for line in _simulate(waveform, _model(args.model), args.simulate):
            print("  " + line)
    return status


def cmd_plot(args: argparse.Namespace) -> int:
    waveform = FourierWaveform.from_yaml(args.waveform)
    print(f"plot: {plot_waveform(waveform, args.out, None, _model(args.model))}")
    return 0


def cmd_library(args: argparse.Namespace) -> int:
    from ..analysis.waveform_library import write_library

    if args.write:
        for path in write_library():
            print(f"wrote {path}")
    model = _model(args.model)
    for path in sorted(config_file("waveforms").glob("*.yaml")):
        waveform = FourierWaveform.from_yaml(path)
        check = check_against_pump(waveform, model)
        print(
            f"{path.name:28s} mean {check.mean_lpm:5.3f} l/min  PI {check.pulsatility_index:4.2f}  "
            f"{check.heart_rate_bpm:3.0f} beats/min  N={waveform.n_harmonics}  "
            f"{'feasible' if check.feasible else 'NOT feasible'}"
        )
    return 0


def build_parser() -> argparse.ArgumentParser:
    """Command-line options."""
    parser = argparse.ArgumentParser(
        prog="waveform_tool",
        description=__doc__.splitlines()[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="\n".join(__doc__.splitlines()[1:]),
    )
    sub = parser.add_subparsers(dest="command", required=True)
    fit = sub.add_parser("fit", help="fit N harmonics to a CSV of time_s, flow")
    fit.add_argument("csv")
    fit.add_argument("--harmonics", type=int, default=8, help="number of harmonics N (default 8)")
    fit.add_argument("--period-s", type=float, help="period (default: the CSV holds one period)")
    fit.add_argument(
        "--flow-unit", default="l/min", choices=sorted(FLOW_UNITS_TO_LPM), help="the CSV's flow unit"
    )
    _add_scaling(fit)
    _add_output(fit)
    fit.set_defaults(run=cmd_fit)
    scale = sub.add_parser("scale", help="rescale a waveform YAML")
    scale.add_argument("waveform")
    _add_scaling(scale)
    _add_output(scale)
    scale.set_defaults(run=cmd_scale)
    check = sub.add_parser("check", help="check a waveform YAML against a pump model")
    check.add_argument("waveform")
    check.add_argument("--model", help="pump model YAML (default config/model.yaml)")
    check.add_argument("--plot", help="PNG of the waveform and the pump's limits")
    check.add_argument(
        "--simulate", type=int, default=0, metavar="PERIODS", help="also play it in simulation"
    )
    check.set_defaults(run=cmd_check)
    plot = sub.add_parser("plot", help="plot a waveform YAML with the pump's limits")
    plot.add_argument("waveform")
    plot.add_argument("--out", required=True)
    plot.add_argument("--model")
    plot.set_defaults(run=cmd_plot)
    library = sub.add_parser("library", help="list (and with --write regenerate) config/waveforms/")
    library.add_argument("--write", action="store_true", help="rewrite the generated library files")
    library.add_argument("--model")
    library.set_defaults(run=cmd_library)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the `waveform_tool` console script."""
    args = build_parser().parse_args(argv)
    try:  # the fit's CSV is read by the fit; infeasibility is what `check` reports, not a bad file
        model, waveform = getattr(args, "model", None), getattr(args, "waveform", None)
        check_files(model=model, waveform=waveform, feasible=False)
        return args.run(args)
    except (PumpConfigError, InfeasibleWaveformError) as exc:
        print(f"waveform_tool: error: {exc}", file=sys.stderr)
        return BAD_INPUT


if __name__ == "__main__":
    sys.exit(main())

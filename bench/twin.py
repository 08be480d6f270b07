"""Benchmark: the rig's graph closed through the real firmware, against its digital twin.

`run_graph --twin` (arduino_bridge on the firmware's pty in simavr, flow_sensor reading the
twin's DAQ, trajectory generator, ILC supervisor, recorder) is run with the firmware's clock
off against the DAQ's by 0, -0.5 %, -50 ppm, +50 ppm and +0.5 % (and the DAQ started at a
fraction of a sample off the PWM grid, with a slow wander). For each run, every scored period
is checked against the truth (twin.analysis): the cut within one DAQ sample of the firmware's
sync edge, its length within one sample of the firmware's period on the DAQ clock; the error
of the measured flow and of the true flow (before the sensor, on the firmware's time base)
from period 5, beside the run without skew and the core runner (run_closed_loop, the same
plant and noise, update delay 1). Also the other wiring (periods from the bridge's
firmware-clock events, sync input unused): how far its cuts are off. And how fast the twin
ran against real time. And `identify` in graph mode through the firmware (chained play-once,
the programme lined up with the DAQ's flow) against the core's identify_rig, with the firmware's
clock at 0 and +0.5 %. Writes bench/results/twin.json.

    ROS_DOMAIN_ID=160 python bench/twin.py [--periods 600] [--cases 0,-5000,-50,50,5000]
        [--other-wiring-periods 8] [--no-identify] [--identify-cases 0,5000] [--results twin.json]
    python bench/twin.py --reanalyse bench/results/a.json b.json --results twin_600.json
        (the runs those results name, judged again from their logs, in one table)

`identify` alone (bench/results/twin_identify.json):
    python bench/twin.py --periods 6 --cases "" --other-wiring-periods 0 --results twin_identify.json
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

import argparse  # noqa: E402
import json  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from dataclasses import replace  # noqa: E402

import numpy as np  # noqa: E402
from pulsatile_pump.cli.run_graph import GraphOptions, run  # noqa: E402
from pulsatile_pump.core.paths import config_file  # noqa: E402
from pulsatile_pump.twin.analysis import (  # noqa: E402
    core_runner_errors,
    period_cuts,
    reference_lpm,
    twin_speed,
)
from pulsatile_pump.twin.config import TwinConfig  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "bench" / "results"
FROM_PERIOD = 5


def twin_run(periods: int, ppm: float, seed: int, graph_file: str = "", label: str = "") -> dict:
    work = Path(tempfile.mkdtemp(prefix=f"twin_{label or int(ppm)}_"))
    options = GraphOptions(
        sim=False, twin=True, controller="ilc", periods=periods, bag_path=str(work / "bag"),
        log_dir=str(work / "logs"), graph_file=graph_file,
        twin_args=["--firmware-clock-error-ppm", str(ppm), "--seed", str(seed)],
    )
    began = time.monotonic()
    _, graph = run(options, timeout_s=300.0 + 10.0 * periods, quiet=True)  # a guard: firmware-timed
    result = analyse_run(work, ppm, label)
    result.update(graph_wall_s=time.monotonic() - began, exit_codes=graph.exit_codes)
    return result


def analyse_run(work: Path, ppm: float, label: str = "") -> dict:
    """One recorded twin run (its folder) against the truth: rows from the bag's period_metrics."""
    from pulsatile_pump.analysis.bag_reader import read_run

    rows = [m.value for m in read_run(str(work / "bag")).period_metrics if m.value["period_index"] >= 0]
    learned = [r for r in rows if r.get("learned", 0.0) == 1.0]
    twin_dir = work / "logs" / "twin"
    reference = reference_lpm()
    cuts = period_cuts(rows, twin_dir / "truth.f64", twin_dir / "harness-1.log", reference, 1000.0, 1000.0)
    late = [c for c in cuts if c.period_index >= FROM_PERIOD]
    firmware_s, twin_wall_s = twin_speed(work / "logs" / "twin.log") or (float("nan"), float("nan"))
    return {
        "label": label or f"{ppm:+g} ppm",
        "firmware_clock_error_ppm": ppm,
        "periods_scored": len(rows),
        "periods_not_learned": len(rows) - len(learned),
        "periods_cut_wrong": sum(not c.cut_right for c in cuts),
        "max_start_error_samples": max((abs(c.start_error_samples) for c in cuts), default=float("nan")),
        "max_length_error_samples": max((abs(c.cut_length - c.true_length) for c in cuts
                                         if c.cut_length is not None), default=float("nan")),
        "true_length_samples_median": float(np.median([c.true_length for c in cuts if c.true_length]))
        if cuts else float("nan"),
        "measured_mean_pct_from_5": float(np.nanmean([c.measured_mean_pct for c in late])) if late else None,
        "true_mean_pct_from_5": float(np.nanmean([c.true_mean_pct for c in late])) if late else None,
        "daq_true_mean_pct_from_5": float(np.nanmean([c.daq_true_mean_pct for c in late])) if late else None,
        "start_phase_samples_mean": float(np.mean([c.cut_sample - c.true_start_sample for c in cuts]))
        if cuts else float("nan"),
        "measured_mean_pct": [c.measured_mean_pct for c in cuts],
        "true_mean_pct": [c.true_mean_pct for c in cuts],
        "start_error_samples": [c.start_error_samples for c in cuts],
        "firmware_s": firmware_s,
        "twin_wall_s": twin_wall_s,
        "speed_x_real_time": firmware_s / twin_wall_s,
        "logs": str(work),
    }


def identification_through_twin(seed: int, ppm: float = 0.0) -> dict:
    """`identify` (graph mode) through the firmware, beside identify_rig on the same plant.

    The rig's nodes against the twin (twin.identification): identify publishes the programme
    (config/identification.yaml, 58 s) on `play_once_table`, arduino_bridge feeds it to the
    firmware as a chained play-once, flow_sensor reads the DAQ, identify lines the programme up
    with the flow (sync mark, clock rate by cross-correlation) and fits. The firmware's clock is
    `ppm` off the DAQ's.
    """
    from pulsatile_pump.core.identification import IdentificationConfig, identify_rig
    from pulsatile_pump.core.model import PumpModel
    from pulsatile_pump.twin.identification import identify_through_twin

    config_path = config_file("identification.yaml")
    work = Path(tempfile.mkdtemp(prefix=f"twin_identify_{int(ppm)}_"))
    twin_args = ["--seed", str(seed), "--firmware-clock-error-ppm", str(ppm)]
    run = identify_through_twin(work, config_path, twin_args)
    twin = TwinConfig.load()
    rig = twin.rig()
    rig = type(rig)(rig.plant, replace(rig.config, noise_rms_lpm=twin.daq.noise_rms_lpm, seed=seed))
    core = identify_rig(rig, IdentificationConfig.load(config_path), sensor=rig.config.sensor)
    model = PumpModel.load(run.model_file)
    names = ("dc_gain", "slow_pole_rad_s", "resonance_hz", "damping")
    a, b = run.report["parameters"], core.dynamics.parameters
    line = next((x for x in run.stderr.splitlines() if "lined up with the flow" in x), "")
    selection = run.report["order_selection"]
    return {
        "firmware_clock_error_ppm": ppm,
        "structure": [run.report["order_selection"]["verdict"].split(":")[0], core.dynamics.structure.label],
        "twin": {k: a[k] for k in names}, "core_identify_rig": {k: b[k] for k in names},
        "difference_percent": {k: 100.0 * (a[k] - b[k]) / b[k] for k in names},
        "steady_flow_lpm_at_duty": {f"{d:.2f}": [float(model.steady_flow(np.array([d]))[0]),
                                                 float(core.model.steady_flow(np.array([d]))[0])]
                                    for d in (0.2, 0.4, 0.6, 0.8)},
        "alignment": line.removeprefix("identify: "),
        "timing_fitted": run.report.get("timing"),  # the lining-up's error fitted with the model
        "candidates_bic": {row["structure"]: row["difference"] for row in selection["candidates"]},
        "play_once": run.bridge_status.get("play_once"),
        "chain_underruns": run.bridge_status.get("chain_underruns"),
        "wall_s": run.wall_s,
        "logs": str(work),
    }


def _pct(value: float | None) -> str:
    return "-" if value is None else f"{value:.3f}"


def summarise(periods: int, seed: int, results: str, core_measured: np.ndarray, core_true: np.ndarray,
              runs: list[dict], other: dict | None, identification: list[dict] | None) -> None:
    """Print the table and write bench/results/<results>."""
    core = {"measured_mean_pct": core_measured.tolist(), "true_mean_pct": core_true.tolist()}
    core_from_5 = float(np.mean(core_measured[FROM_PERIOD:]))
    core_true_from_5 = float(np.mean(core_true[FROM_PERIOD:]))
    base = next((r for r in runs if r["firmware_clock_error_ppm"] == 0.0), None)
    print(f"core runner (delay 1), from period {FROM_PERIOD}: measured {core_from_5:.3f} %, "
          f"true {core_true_from_5:.3f} %")
    print(f"{'case':>22} {'periods':>7} {'unlearned':>9} {'cut wrong':>9} {'start err':>9} "
          f"{'len err':>7} {'len':>7} {'phase':>5} {'meas %':>7} {'true %':>7} {'daq tr %':>8} "
          f"{'d true pp':>9} {'speed':>6}")
    for r in runs + ([other] if other else []):
        true_pct = r["true_mean_pct_from_5"]
        d = true_pct - base["true_mean_pct_from_5"] if base and true_pct is not None else float("nan")
        print(f"{r['label']:>22} {r['periods_scored']:>7} {r.get('periods_not_learned', -1):>9} "
              f"{r['periods_cut_wrong']:>9} {r['max_start_error_samples']:>9.0f} "
              f"{r['max_length_error_samples']:>7.0f} {r['true_length_samples_median']:>7.1f} "
              f"{r.get('start_phase_samples_mean', float('nan')):>5.2f} "
              f"{_pct(r['measured_mean_pct_from_5']):>7} "
              f"{_pct(true_pct):>7} {_pct(r.get('daq_true_mean_pct_from_5')):>8} {d:>9.3f} "
              f"{r['speed_x_real_time']:>6.2f}")
    for ident in identification or []:
        if "error" in ident:
            print(f"identify through the firmware failed: {ident['error']}")
            continue
        print(f"identify through the firmware ({ident['firmware_clock_error_ppm']:+g} ppm) vs identify_rig "
              f"({ident['structure']}; {ident['alignment']}; fitted timing {ident.get('timing_fitted')}; "
              f"BIC {ident.get('candidates_bic')}; {ident['wall_s']:.0f} s wall):")
        for name, diff in ident["difference_percent"].items():
            print(f"  {name:>16} twin {ident['twin'][name]:10.4f}  core "
                  f"{ident['core_identify_rig'][name]:10.4f}  {diff:+6.2f} %")
    RESULTS.mkdir(parents=True, exist_ok=True)
    out = {"periods": periods, "seed": seed, "from_period": FROM_PERIOD,
           "core_runner": {"measured_mean_pct_from_5": core_from_5, "true_mean_pct_from_5": core_true_from_5,
                           **core},
           "runs": runs, "firmware_clock_wiring": other, "identification": identification}
    (RESULTS / results).write_text(json.dumps(out, indent=1))


def reanalyse(files: list[str], seed: int, results: str) -> int:
    """The runs of earlier result files, judged again from their logs, in one table (the core
    runner over the longest of them)."""
    runs = []
    for name in files:
        for old in json.loads(Path(name).read_text())["runs"]:
            run = analyse_run(Path(old["logs"]), old["firmware_clock_error_ppm"], old["label"])
            run.update(graph_wall_s=old.get("graph_wall_s"), exit_codes=old.get("exit_codes"))
            runs.append(run)
    periods = max(r["periods_scored"] for r in runs)
    core_measured, core_true = core_runner_errors(periods, seed)
    summarise(periods, seed, results, core_measured, core_true, runs, None, None)
    return 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--periods", type=int, default=600)
    parser.add_argument("--cases", default="0,-5000,-50,50,5000", help="firmware clock errors, ppm")
    parser.add_argument("--seed", type=int, default=3)
    parser.add_argument("--other-wiring-periods", type=int, default=8)
    parser.add_argument("--results", default="twin.json", help="file under bench/results/")
    parser.add_argument("--identify", action=argparse.BooleanOptionalAction, default=True,
                        help="`identify` (graph mode) through the firmware")
    parser.add_argument("--identify-cases", default="0,5000", help="firmware clock errors for identify, ppm")
    parser.add_argument("--reanalyse", nargs="+", metavar="RESULTS_JSON",
                        help="judge the runs these result files name again from their logs (no new run)")
    args = parser.parse_args()
    if args.reanalyse:
        return reanalyse(args.reanalyse, args.seed, args.results)
    cases = [float(c) for c in args.cases.split(",") if c]
    core_measured, core_true = core_runner_errors(args.periods, args.seed)
    runs = [twin_run(args.periods, ppm, args.seed) for ppm in cases]
    other = None
    if args.other_wiring_periods:
        graph_a = Path(tempfile.mkdtemp(prefix="twin_wiring_")) / "graph_rig_firmware_clock.yaml"
        text = config_file("graph_rig.yaml").read_text()
        graph_a.write_text(text.replace("sync_channel: Dev1/ai1", 'sync_channel: ""')
                           .replace("publish_period_start: false", "publish_period_start: true"))
        other = twin_run(args.other_wiring_periods, 0.0, args.seed, str(graph_a), "firmware-clock wiring")
    identification = []
    for ppm in [float(c) for c in args.identify_cases.split(",") if c] if args.identify else []:
        try:
            identification.append(identification_through_twin(args.seed, ppm))
        except Exception as exc:  # reported, the clock runs above are kept
            identification.append({"error": f"{type(exc).__name__}: {exc}"})
    summarise(args.periods, args.seed, args.results, core_measured, core_true, runs, other, identification)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

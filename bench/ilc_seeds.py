"""Benchmark: the ILC over many noise seeds, beside the sensor noise alone.

One seed says little about a target that sits near the sensor's noise floor (the issue's
four-quadrant max of 0.6 %: a perfect controller, the reference plus the rig's 0.01 l/min
sensor noise, already has a max of 0.39 % on average in the paper's metric and above 0.6 %
in a few periods in a hundred). This runs the ILC (model from identify_rig, never the rig's
true parameters) on the default rig with `--seeds` different noise seeds, one and four
quadrants, and prints per period: the median and 90th percentile of mean and max error, the
share of seeds within the issue's target, and the same for the noise alone (the reference
plus the same rig's noise, no controller error) so the two can be compared; the controller's
own error (the same duty played through a copy of the rig without sensor noise: what the
measurement shows minus its noise), the flow before the sensor, and the update time.
Writes bench/results/ilc_seeds.json.

    python -P bench/ilc_seeds.py [--seeds 20] [--periods 20] [--set false_alarm_per_period=1e-4 ...]
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import fields, replace
from pathlib import Path

import numpy as np
from pulsatile_pump.core.closed_loop import error_series, own_error_series, run_closed_loop
from pulsatile_pump.core.control.ilc import IlcSettings, IterativeLearningController
from pulsatile_pump.core.control.modes import with_quadrants
from pulsatile_pump.core.identification import identify_rig
from pulsatile_pump.core.metrics import period_error
from pulsatile_pump.core.paths import config_file
from pulsatile_pump.core.rig import SimulatedRig
from pulsatile_pump.core.threads import limit_blas_threads
from pulsatile_pump.core.waveform import FourierWaveform

RESULTS = Path(__file__).resolve().parent / "results"
TARGETS = {1: (0.3, 1.0), 4: (0.2, 0.6)}  # (mean %, max %) of the issue, within 3 periods
FIRST_SEED = 100


def parse_settings(pairs: list[str]) -> IlcSettings:
    """IlcSettings with `name=value` overrides (numbers), for tuning runs."""
    known = {f.name: f.type for f in fields(IlcSettings)}
    overrides: dict[str, float | int] = {}
    for pair in pairs:
        name, _, value = pair.partition("=")
        if name not in known:
            raise SystemExit(f"--set {pair}: unknown setting; known: {', '.join(sorted(known))}")
        overrides[name] = int(value) if known[name] in (int, "int") else float(value)
    return replace(IlcSettings(), **overrides)


def noise_alone(rig: SimulatedRig, reference: np.ndarray, periods: int) -> tuple[np.ndarray, np.ndarray]:
    """(mean %, max %) per period of the reference plus this rig's sensor noise (its seed)."""
    rng = np.random.default_rng(rig.config.seed)
    rate = rig.config.sample_rate_hz
    errors = [period_error(reference + rig.config.noise_rms_lpm * rng.standard_normal(reference.size),
                           reference, rate) for _ in range(periods)]
    return np.array([e.mean_pct for e in errors]), np.array([e.max_pct for e in errors])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--periods", type=int, default=20)
    parser.add_argument("--set", dest="settings", action="append", default=[], metavar="NAME=VALUE")
    parser.add_argument("--quadrants", type=int, nargs="+", default=[1, 4])
    parser.add_argument("--output", type=Path, default=RESULTS / "ilc_seeds.json")
    args = parser.parse_args()
    settings = parse_settings(args.settings)
    print(limit_blas_threads(1), "(as the supervisor node does)")
    rig_file = config_file("sim_rig.yaml")
    waveform = FourierWaveform.from_yaml(config_file("waveforms", "fistula_paper.yaml"))
    base_rig = SimulatedRig.load(rig_file)
    rate = base_rig.config.sample_rate_hz
    _, reference = waveform.sample(rate)
    model = identify_rig(SimulatedRig.load(rig_file)).model
    seeds = range(FIRST_SEED, FIRST_SEED + args.seeds)
    report: dict = {"seeds": list(seeds), "periods": args.periods, "settings": settings.__dict__, "runs": {}}
    shown = [1, 2, 3, 4, 5, 6, 10, args.periods - 1]
    for quadrants in args.quadrants:
        target = TARGETS[quadrants]
        runs = {"mean": [], "max": [], "true_mean": [], "true_max": [], "noise_mean": [], "noise_max": [],
                "own_mean": [], "own_max": [], "update_ms": []}
        started = time.perf_counter()
        for seed in seeds:
            plant = with_quadrants(base_rig.plant, quadrants)
            rig = SimulatedRig(plant, replace(base_rig.config, seed=seed))
            controller = IterativeLearningController(
                with_quadrants(model, quadrants), waveform, rate, settings, sensor=base_rig.config.sensor
            )
            results = run_closed_loop(rig, controller, args.periods)
            mean, peak = error_series(results)
            true = [period_error(r.true_flow_lpm, reference, rate) for r in results]
            noise_mean, noise_max = noise_alone(rig, reference, args.periods)
            quiet = SimulatedRig(plant, replace(base_rig.config, seed=seed, noise_rms_lpm=0.0))
            own_mean, own_max = own_error_series(results, quiet, reference)
            runs["own_mean"].append(own_mean)
            runs["own_max"].append(own_max)
            runs["mean"].append(mean)
            runs["max"].append(peak)
            runs["true_mean"].append([e.mean_pct for e in true])
            runs["true_max"].append([e.max_pct for e in true])
            runs["noise_mean"].append(noise_mean)
            runs["noise_max"].append(noise_max)
            runs["update_ms"].append([1e3 * r.update_wall_s for r in results])
        arrays = {k: np.array(v, dtype=float) for k, v in runs.items()}
        within = (arrays["mean"] <= target[0]) & (arrays["max"] <= target[1])
        noise_within = (arrays["noise_mean"] <= target[0]) & (arrays["noise_max"] <= target[1])
        own_within = (arrays["own_mean"] <= target[0]) & (arrays["own_max"] <= target[1])
        print(f"\nILC, {quadrants} quadrant(s), {args.seeds} seeds, target mean <= {target[0]} % / max <= "
              f"{target[1]} % ({time.perf_counter() - started:.0f} s)")
        print(f"{'period':>6} {'mean med':>8} {'p90':>6} {'max med':>8} {'p90':>6} {'within':>7} | "
              f"{'noise alone: max med':>20} {'p90':>6} {'within':>7} | "
              f"{'own: max med':>12} {'worst':>6} {'within':>7} | {'true flow mean/max med':>22}")
        for k in shown:
            column = {name: values[:, k] for name, values in arrays.items()}
            print(f"{k:>6} {np.median(column['mean']):8.3f} {np.percentile(column['mean'], 90):6.3f} "
                  f"{np.median(column['max']):8.3f} {np.percentile(column['max'], 90):6.3f} "
                  f"{100 * within[:, k].mean():6.0f}% | {np.median(column['noise_max']):20.3f} "
                  f"{np.percentile(column['noise_max'], 90):6.3f} {100 * noise_within[:, k].mean():6.0f}% | "
                  f"{np.median(column['own_max']):12.3f} {column['own_max'].max():6.3f} "
                  f"{100 * own_within[:, k].mean():6.0f}% | "
                  f"{np.median(column['true_mean']):10.3f} / {np.median(column['true_max']):.3f}")
        tail = slice(3, None)
        update = arrays["update_ms"][:, 1:]
        summary = {
            "within_from_3": float(within[:, tail].mean()),
            "noise_alone_within_from_3": float(noise_within[:, tail].mean()),
            "within_at_3": float(within[:, 3].mean()),
            "noise_alone_within_at_3": float(noise_within[:, 3].mean()),
            "own_within_from_3": float(own_within[:, tail].mean()),
            "own_worst_from_3": (float(arrays["own_mean"][:, tail].max()),
                                 float(arrays["own_max"][:, tail].max())),
            "median_max_at_3": float(np.median(arrays["max"][:, 3])),
            "median_mean_at_3": float(np.median(arrays["mean"][:, 3])),
            "update_ms_median": float(np.median(update)),
            "update_ms_p95": float(np.percentile(update, 95)),
            "update_ms_p99": float(np.percentile(update, 99)),
            "update_ms_max": float(update.max()),
        }
        print(f"periods 3..{args.periods - 1}: within target {100 * summary['within_from_3']:.1f} % "
              f"of periods (noise alone: {100 * summary['noise_alone_within_from_3']:.1f} %); own error "
              f"within target in {100 * summary['own_within_from_3']:.1f} % (worst mean/max "
              f"{summary['own_worst_from_3'][0]:.3f}/{summary['own_worst_from_3'][1]:.3f} %); update median "
              f"{summary['update_ms_median']:.2f} ms, p95 {summary['update_ms_p95']:.2f}, "
              f"p99 {summary['update_ms_p99']:.2f}, max {summary['update_ms_max']:.2f}")
        report["runs"][f"q{quadrants}"] = {"summary": summary,
                                           **{k: v.round(4).tolist() for k, v in arrays.items()}}
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(json.dumps(report, indent=1))
    print(f"results in {args.output}")


if __name__ == "__main__":
    main()

"""Never worse, with any model the user gives it (issue 12): the ILC on models wrong the issue's ways.

Per rig (the default rig, and rigs drawn from bench/robustness.py's population with its draw
function) the model a user would hold: `identify_rig` with the shipped programme and the known
sensor (the right structure, the control case), then that model wrong the issue's ways: a
first-order model (identify_rig restricted to one pole: what it picked on noisy data), the DC
gain x0.7 and x1.3, the resonance x0.7 and x1.3, the damping x0.3 and x3 (all moved on the
identified model, so each case is wrong by that much on top of the identification). The ILC
gets the law's default ratio prior (a model a user gives it: gain and resonance +-30 %, damping
x3; `--ratio-prior identified` gives the right-structure and first-order models their
identification's, `identified_uncertainty`). Each case runs 1Q and 4Q, `--seeds` noise seeds,
`--periods` periods, no load step. Per case, on the flow in the loop (before the sensor) beside
the measured flow: period 1's error (the first period played from the model once the pump runs),
the worst later period, bounded (no period after the first above twice period 1; also with the
band learned noise can add, robustness.learned_noise_bound, as the population bench judges),
the first period whose `state()["model_mismatch"]` names the model as off, and what it says.
`--controller keeper` runs each case as the supervisor does: the ILC inside the
ModelKeepingController with refinement on (the model refined from the periods and adopted when
its test says so), in lockstep.

    nice -n 10 python -P bench/wrong_models.py [--rigs 0,1,2] [--seeds 1 2 3] [--periods 30] [--jobs 2]
                                               [--cases first_order,gain_0.7] [--quadrants 1 4]

Writes bench/results/wrong_models.json.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src" / "pulsatile_pump"))
# robustness.py's draws, reused: bench/ goes last on the path (bench/control.py would shadow
# python-control if it came first)
sys.path.append(str(ROOT / "bench"))

import robustness  # noqa: E402
from pulsatile_pump.core.closed_loop import run_closed_loop  # noqa: E402
from pulsatile_pump.core.control.ilc import IlcSettings, IterativeLearningController  # noqa: E402
from pulsatile_pump.core.control.learning_law import identified_uncertainty  # noqa: E402
from pulsatile_pump.core.control.model_keeper import ModelKeepingController  # noqa: E402
from pulsatile_pump.core.control.modes import with_quadrants  # noqa: E402
from pulsatile_pump.core.control.refinement_worker import IlcBuilder, InlineRunner  # noqa: E402
from pulsatile_pump.core.control.scenarios import mismatched_plant, moved_resonance  # noqa: E402
from pulsatile_pump.core.identification import identify_rig  # noqa: E402
from pulsatile_pump.core.identification.config import IdentificationConfig  # noqa: E402
from pulsatile_pump.core.identification.errors import IdentificationError  # noqa: E402
from pulsatile_pump.core.metrics import period_error  # noqa: E402
from pulsatile_pump.core.model import PumpModel  # noqa: E402
from pulsatile_pump.core.paths import config_file  # noqa: E402
from pulsatile_pump.core.rig import RigConfig, SimulatedRig  # noqa: E402
from pulsatile_pump.core.threads import limit_blas_threads  # noqa: E402

WAVEFORM = robustness.WAVEFORM
CASES = ("identified", "first_order", "gain_0.7", "gain_1.3", "resonance_0.7", "resonance_1.3",
         "damping_0.3", "damping_3")
"""The model the ILC is given, per rig: identified (right structure), then wrong the issue's ways."""


def wrong_model(identified: PumpModel, first_order: PumpModel, case: str) -> PumpModel:
    """The model of `case` (CASES) from the rig's identified and first-order models."""
    if case == "identified":
        return identified
    if case == "first_order":
        return first_order
    kind, factor = case.rsplit("_", 1)
    if kind == "gain":
        return mismatched_plant(identified, gain_factor=float(factor))
    if kind == "resonance":
        return moved_resonance(identified, frequency_factor=float(factor))
    return moved_resonance(identified, damping_factor=float(factor))


def rig_of(index: int | None, draws: list[dict]) -> tuple[PumpModel, RigConfig]:
    """The rig's true plant and config: None the default rig, else the population's rig `index`."""
    default = SimulatedRig.load(config_file("sim_rig.yaml"))
    if index is None:
        return default.plant, default.config
    draw = draws[index]
    return robustness.plant_of(draw, default.plant, after=False), robustness.config_of(draw)


def identify(plant: PumpModel, config: RigConfig) -> dict:
    """The rig identified as a user would (known sensor), full and restricted to first order."""
    rig_config = replace(config, gain_drift_fraction=0.0)
    shipped = IdentificationConfig.load()
    first = replace(shipped, candidate_poles=(1,), candidate_zeros=(0,))
    out = {}
    for name, settings in (("identified", shipped), ("first_order", first)):
        result = identify_rig(SimulatedRig(plant, rig_config), settings, sensor=config.sensor)
        out[name] = result.model
        out[f"{name}_uncertainty"] = identified_uncertainty(result.report["parameters"],
                                                            result.report["std_errors"])
    return out


def run_case(task: tuple) -> dict:
    rig_label, plant, config, models, case, quadrants, seed, periods, ratio_prior, keeping = task
    limit_blas_threads(1)
    row = {"rig": rig_label, "case": case, "quadrants": quadrants, "seed": seed}
    try:
        model = with_quadrants(wrong_model(models["identified"], models["first_order"], case), quadrants)
    except Exception as exc:  # e.g. a resonance moved on a model that has none
        row["error"] = str(exc)
        return row
    known = {}
    if ratio_prior == "identified" and case in ("identified", "first_order"):
        known = models[f"{case}_uncertainty"]
    rig_config = replace(config, seed=seed)
    controller = IterativeLearningController(model, WAVEFORM, settings=IlcSettings(**known),
                                             sensor=config.sensor)
    if keeping:  # as the supervisor runs it: the model refined from the periods and adopted when
        # the test says so (model_keeper.py), in lockstep (the rebuild inside the update)
        controller = ModelKeepingController(controller, IlcBuilder.like(controller), refining=True,
                                            waits=True, runner=InlineRunner())
    reference = controller.reference_lpm
    first_report: dict = {}
    reported: list[bool] = []

    def on_period(_result) -> None:
        text = controller.model_mismatch()
        reported.append(bool(text))
        if text and not first_report:
            first_report.update({"period": controller.periods_seen - 1, "text": text})

    results = run_closed_loop(SimulatedRig(with_quadrants(plant, quadrants), rig_config), controller, periods,
                              on_period=on_period)
    true = np.array([period_error(r.true_flow_lpm, reference, 1000.0).mean_pct for r in results])
    true_max = np.array([period_error(r.true_flow_lpm, reference, 1000.0).max_pct for r in results])
    measured = np.array([r.error.mean_pct for r in results])
    band = robustness.learned_noise_bound(rig_config, controller)
    row.update({
        "period_1_pct": float(true[1]), "worst_after_first_pct": float(true[2:].max()),
        "worst_period": int(2 + np.argmax(true[2:])),
        "bounded": bool(np.all(true[2:] <= 2.0 * true[1])),
        "bounded_max": bool(np.all(true_max[2:] <= 2.0 * true_max[1])),
        "bounded_with_noise_band": bool(np.all(true[2:] <= 2.0 * true[1] + band)),
        "learned_noise_bound_pct": band,
        "last_true_pct": float(true[-1]), "last_measured_pct": float(measured[-1]),
        "first_mismatch_period": first_report.get("period"), "first_mismatch": first_report.get("text", ""),
        "last_mismatch": controller.model_mismatch(), "periods_reported": int(sum(reported)),
        "changes_detected": controller.law.changes_detected,
        "true_mean_pct": true.round(4).tolist(), "true_max_pct": true_max.round(4).tolist(),
        "measured_mean_pct": measured.round(4).tolist(),
    })
    return row


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rigs", default="0,1,2,3",
                        help="population rigs (indices of robustness.py's draws)")
    parser.add_argument("--no-default", action="store_true", help="leave the default rig out")
    parser.add_argument("--population-seed", type=int, default=12, help="robustness.py's --seed")
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    parser.add_argument("--periods", type=int, default=30)
    parser.add_argument("--quadrants", type=int, nargs="+", default=[1, 4], choices=[1, 4])
    parser.add_argument("--cases", default=",".join(CASES))
    parser.add_argument("--ratio-prior", choices=["settings", "identified"], default="settings")
    parser.add_argument("--controller", choices=["ilc", "keeper"], default="ilc",
                        help="the ILC alone, or as the supervisor runs it: with the model kept current "
                             "(ModelKeepingController, refinement on, lockstep)")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--out", default=str(ROOT / "bench" / "results" / "wrong_models.json"))
    args = parser.parse_args()
    limit_blas_threads(1)
    cases = [c for c in args.cases.split(",") if c]
    unknown = set(cases) - set(CASES)
    if unknown:
        raise SystemExit(f"unknown cases {sorted(unknown)}; known: {', '.join(CASES)}")
    indices = [int(v) for v in args.rigs.split(",") if v]
    rng = np.random.default_rng(args.population_seed)
    base = SimulatedRig.load(config_file("sim_rig.yaml")).plant
    draws = [robustness.draw_rig(rng, base) for _ in range(max(indices, default=-1) + 1)]
    rigs = ([] if args.no_default else [("default", None)]) + [(f"population {i}", i) for i in indices]
    started = time.time()
    tasks, identified = [], {}
    for label, index in rigs:
        plant, config = rig_of(index, draws)
        try:
            models = identify(plant, config)
        except IdentificationError as exc:
            print(f"{label}: identification refused ({exc}); left out", flush=True)
            continue
        identified[label] = {"draws": draws[index] if index is not None else None,
                             **{name: models[name].to_parameters("model.")
                                for name in ("identified", "first_order")}}
        for quadrants in args.quadrants:
            for case in cases:
                for seed in args.seeds:
                    rig_seed = seed if index is None else (draws[index]["seed"] + seed) % 100000
                    tasks.append((label, plant, config, models, case, quadrants, rig_seed, args.periods,
                                  args.ratio_prior, args.controller == "keeper"))
    print(f"identified {len(identified)} rigs ({time.time() - started:.0f} s); {len(tasks)} runs", flush=True)
    rows = []
    with ProcessPoolExecutor(max_workers=max(1, min(args.jobs, 2))) as pool:
        for row in pool.map(run_case, tasks):
            rows.append(row)
            if "error" in row:
                print(f"{row['rig']:<14} {row['case']:<14} {row['quadrants']}Q seed {row['seed']}: "
                      f"{row['error']}")
                continue
            print(f"[{time.time() - started:5.0f} s] {row['rig']:<14} {row['case']:<14} {row['quadrants']}Q "
                  f"seed {row['seed']:>5}: p1 {row['period_1_pct']:6.2f} "
                  f"worst {row['worst_after_first_pct']:6.2f} (period {row['worst_period']:2d}) "
                  f"last {row['last_true_pct']:.3f}/{row['last_measured_pct']:.3f} "
                  f"bounded {row['bounded']} mismatch@{row['first_mismatch_period']}", flush=True)
    print_table(rows)
    ok = [r for r in rows if "error" not in r]
    summary = {
        "runs": len(ok),
        "bounded": int(sum(r["bounded"] for r in ok)),
        "bounded_with_noise_band": int(sum(r["bounded_with_noise_band"] for r in ok)),
        "wrong_model_runs": int(sum(r["case"] != "identified" for r in ok)),
        "wrong_model_reported": int(sum(r["case"] != "identified" and r["first_mismatch_period"] is not None
                                        for r in ok)),
        "right_model_runs": int(sum(r["case"] == "identified" for r in ok)),
        "right_model_false_reports": int(sum(r["case"] == "identified"
                                             and r["first_mismatch_period"] is not None for r in ok)),
    }
    print(f"bounded {summary['bounded']} of {summary['runs']} (with the noise band "
          f"{summary['bounded_with_noise_band']}); wrong models reported "
          f"{summary['wrong_model_reported']} of {summary['wrong_model_runs']}; right model reported (false) "
          f"{summary['right_model_false_reports']} of {summary['right_model_runs']}")
    out = {"periods": args.periods, "seeds": args.seeds, "population_seed": args.population_seed,
           "ratio_prior": args.ratio_prior, "controller": args.controller,
           "cases": cases, "rigs": identified, "summary": summary,
           "rows": rows}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=1, default=float))
    print(f"wrote {args.out}")
    return 0


def print_table(rows: list[dict]) -> None:
    """One line per rig, case and quadrants: over the seeds, flow in the loop (mean %)."""
    print(f"\n{'rig':<14} {'model':<14} {'Q':>2} {'period 1 %':>12} {'worst later %':>14} "
          f"{'last true/meas %':>19} {'bounded':>8} {'mismatch at':>12}  first report (one seed)")
    groups: dict[tuple, list[dict]] = {}
    for row in rows:
        if "error" not in row:
            groups.setdefault((row["rig"], row["case"], row["quadrants"]), []).append(row)
    for (rig, case, quadrants), group in groups.items():
        def span(key: str, digits: int = 2, group=group) -> str:
            values = [g[key] for g in group]
            return f"{min(values):.{digits}f}-{max(values):.{digits}f}"
        periods = [g["first_mismatch_period"] for g in group]
        at = ",".join("-" if p is None else str(p) for p in periods)
        text = next((g["first_mismatch"] for g in group if g["first_mismatch"]), "")
        text = text.removeprefix("model does not match the rig at ").split("; learning")[0]
        last = f"{np.median([g['last_true_pct'] for g in group]):.3f}/" \
               f"{np.median([g['last_measured_pct'] for g in group]):.3f}"
        print(f"{rig:<14} {case:<14} {quadrants:>2} {span('period_1_pct'):>12} "
              f"{span('worst_after_first_pct'):>14} {last:>19} "
              f"{sum(g['bounded'] for g in group):>4}/{len(group):<3} {at:>12}  {text}")


if __name__ == "__main__":
    raise SystemExit(main())

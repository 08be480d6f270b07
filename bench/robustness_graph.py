"""A few rigs of the robustness population through the node graph, against the core (issue 12).

Three rigs drawn as bench/robustness.py draws them (same seed, same first draws), each
identified with the shipped programme and its known sensor, then learned by the ILC for
`--periods` periods twice: through the core's closed loop and through the graph (sim_pump in
lockstep with the drawn rig as its true plant, trajectory_generator and run_to_run_supervisor as
separate processes, the identified model and sensor.* in the model file). Lockstep plays the
same samples as the core, so the measured period errors must agree to rounding; the true flow
(before the sensor) is the core's, reported beside. The load step (the population's second
draw: gain, resonance and map) comes at `--step-at`: in the core by `changed_rig`, in the graph
by sim_pump's `plant_change_file` / `plant_change_period` (the same change at the same period).

    nice -n 10 python -P bench/robustness_graph.py [--rigs 3] [--periods 20] [--step-at 10]

Writes bench/results/robustness_graph.json. Needs the built workspace (make build) sourced.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src" / "pulsatile_pump"))

from pulsatile_pump.cli.run_graph import GraphOptions, run  # noqa: E402
from pulsatile_pump.core.closed_loop import run_closed_loop  # noqa: E402
from pulsatile_pump.core.control.model_keeper import ModelKeepingController  # noqa: E402
from pulsatile_pump.core.control.modes import make_controller  # noqa: E402
from pulsatile_pump.core.control.refinement_worker import IlcBuilder  # noqa: E402
from pulsatile_pump.core.control.scenarios import changed_rig  # noqa: E402
from pulsatile_pump.core.identification import identify_rig  # noqa: E402
from pulsatile_pump.core.identification.config import IdentificationConfig  # noqa: E402
from pulsatile_pump.core.metrics import period_error  # noqa: E402
from pulsatile_pump.core.paths import config_file  # noqa: E402
from pulsatile_pump.core.rig import SimulatedRig  # noqa: E402


def population():
    """bench/robustness.py's draw (one definition of the population)."""
    spec = importlib.util.spec_from_file_location("robustness", ROOT / "bench" / "robustness.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def run_one(index: int, draw: dict, periods: int, step_at: int, folder: Path, bench) -> dict:
    base = SimulatedRig.load(config_file("sim_rig.yaml")).plant
    config = bench.config_of(draw)
    plant = bench.plant_of(draw, base, after=False)
    identified = identify_rig(SimulatedRig(plant, replace(config, gain_drift_fraction=0.0)),
                              IdentificationConfig.load(), sensor=config.sensor)
    model = identified.model
    ilc = make_controller("ilc", model, bench.WAVEFORM, 1000.0, sensor=config.sensor)
    controller = ModelKeepingController(ilc, IlcBuilder.like(ilc))  # the supervisor's: refinement on
    after = bench.plant_of(draw, base, after=True)
    rig = SimulatedRig(plant, config)
    core = run_closed_loop(rig, controller, step_at)
    core += run_closed_loop(changed_rig(rig, after), controller, periods - step_at)
    rig_file = SimulatedRig(plant, config).save(folder / f"rig_{index}.yaml")
    after_file = SimulatedRig(after, config).save(folder / f"rig_{index}_after.yaml")
    model_file = model.save(folder / f"model_{index}.yaml", extra=config.sensor.to_parameters())
    step = {"plant_change_file": str(after_file), "plant_change_period": step_at}
    rows, graph = run(GraphOptions(periods=periods, controller="ilc", record=False, seed=config.seed,
                                   rig_file=str(rig_file), model_file=str(model_file),
                                   bag_path=str(folder / f"run_{index}"), node_parameters={"sim_pump": step}),
                      timeout_s=600.0, quiet=True)
    graph_mean = [float(r["mean_pct"]) for r in rows[:periods]]
    reference = controller.reference_lpm
    core_mean = [r.error.mean_pct for r in core]
    true_mean = [period_error(r.true_flow_lpm, reference, 1000.0).mean_pct for r in core]
    difference = [abs(g - c) for g, c in zip(graph_mean, core_mean, strict=False)]
    return {"index": index, "draws": draw, "identified_order": len(model.denominator) - 1, "step_at": step_at,
            "graph_periods": len(graph_mean), "graph_measured_mean_pct": graph_mean,
            "core_measured_mean_pct": core_mean, "core_true_mean_pct": true_mean,
            "max_abs_difference_pp": max(difference) if difference else None,
            "exit_codes": dict(graph.exit_codes)}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rigs", type=int, default=3)
    parser.add_argument("--periods", type=int, default=20)
    parser.add_argument("--step-at", type=int, default=10, help="period the load step comes at")
    parser.add_argument("--seed", type=int, default=12)
    args = parser.parse_args()
    bench = population()
    rng = np.random.default_rng(args.seed)
    base = SimulatedRig.load(config_file("sim_rig.yaml")).plant
    draws = [bench.draw_rig(rng, base) for _ in range(args.rigs)]
    rows = []
    with tempfile.TemporaryDirectory(prefix="robustness_graph_") as tmp:
        for index, draw in enumerate(draws):
            row = run_one(index, draw, args.periods, args.step_at, Path(tmp), bench)
            rows.append(row)
            print(f"rig {index}: resonance {draw['resonance_hz']:.1f} Hz damping {draw['damping']:.2f} "
                  f"filter {draw['sensor_cutoff_hz']:.0f} Hz delay {1e3 * draw['sensor_delay_s']:.0f} ms "
                  f"noise {draw['noise_rms_lpm']:.3f} l/min: {row['graph_periods']} graph periods, "
                  f"max |graph - core| {row['max_abs_difference_pp']:.2e} pp", flush=True)
            print(f"{'period':>6} {'graph meas %':>12} {'core meas %':>11} {'core true %':>11}")
            for k, (g, c, t) in enumerate(zip(row["graph_measured_mean_pct"], row["core_measured_mean_pct"],
                                              row["core_true_mean_pct"], strict=False)):
                mark = "  <- load step" if k == args.step_at else ""
                print(f"{k:6d} {g:12.4f} {c:11.4f} {t:11.4f}{mark}")
    out = ROOT / "bench" / "results" / "robustness_graph.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    result = {"seed": args.seed, "periods": args.periods, "step_at": args.step_at, "rigs": rows}
    out.write_text(json.dumps(result, indent=1, default=float))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Benchmark of the identification (issue 3): accuracy, spread against the Cramér-Rao bound, time.

1. 20 noise seeds on the rig with its unmodelled effects off (sensor filter, dead band, drift):
   the spread of DC gain, slow pole, resonance frequency and damping beside the Cramér-Rao
   bound computed from the Fisher information of the experiment actually run (goal <= 1.5x),
   and no failure from the default starts.
2. The default simulated rig (noise and unmodelled effects on): errors against the truth
   (goals: slow pole 3 %, resonance 1 %, damping 15 %, DC gain 2 %, steady-state map within
   0.5 % of 1.5 l/min over 0.5-1.4 l/min).
3. Fit times (goals: dynamic fit < 1 s, whole fit < 5 s) and the experiment's duration.
4. Noise sweep (issue 12): 20 seeds x sensor noise 0.002-0.05 l/min rms on the default rig,
   with the sensor known and, for contrast, unknown: the share of seeds identified with the
   right structure (goal >= 19 of 20 at every level, sensor known), each parameter's error
   and spread beside the fit's own standard error (ratio about 1 when the reported standard
   errors are right).
5. A 40 Hz flowmeter filter with 8 ms delay, sensor known, against the 160 Hz / no-delay rig
   on the same seeds (goal: within the tolerances of section 2), and with the sensor unknown.
6. A seeded population of rigs from the ranges the robustness bench draws (resonance 3-15 Hz,
   damping 0.02-0.3, slow pole 1-10 rad/s, DC gain +-30 %, map p1 0.3-0.9 l/min, p2 0.02-0.1
   per count, dead band 0-5 %, noise 0.002-0.05 l/min, filter 10/40/160 Hz, delay 0-10 ms),
   sensor known: right-order share and parameter errors (core.identification.check).
Sections 1-3 use the shipped programme as the API default has it (no PRBS), 4-6 the shipped
config file's (with its PRBS). No controller runs here, so there is no true-flow error to
report; the flow before the sensor enters only through the known sensor.
Prints tables and writes bench/results/identification.json.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

# a script's folder comes first on sys.path: bench/control.py would shadow python-control
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

import numpy as np  # noqa: E402
from pulsatile_pump.core.identification import IdentificationConfig, identify_rig  # noqa: E402
from pulsatile_pump.core.identification.check import (  # noqa: E402
    IdentificationCheck,
    check_identification,
    check_population,
    right_order_share,
)
from pulsatile_pump.core.identification.cramer_rao import dynamic_bound, experiment_bound  # noqa: E402
from pulsatile_pump.core.identification.dynamic_fit import Structure, fit_structure  # noqa: E402
from pulsatile_pump.core.model import LogNonlinearity, PumpModel  # noqa: E402
from pulsatile_pump.core.paths import config_file  # noqa: E402
from pulsatile_pump.core.rig import RigConfig, SimulatedRig  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results"
PARAMETERS = ("dc_gain", "slow_pole_rad_s", "resonance_hz", "damping")
GOALS_PERCENT = {"dc_gain": 2.0, "slow_pole_rad_s": 3.0, "resonance_hz": 1.0, "damping": 15.0}
NOISE_LEVELS_LPM = (0.002, 0.005, 0.01, 0.02, 0.03, 0.05)


def truth(rig: SimulatedRig) -> dict[str, float]:
    """True dynamic parameters in the staircase's scale (DC gain 1: see cramer_rao.py)."""
    poles = rig.plant.poles
    real = [-p.real for p in poles if abs(p.imag) < 1e-9]
    pair = next(p for p in poles if p.imag > 1e-9)
    omega = abs(pair)
    return {"dc_gain": 1.0, "slow_pole_rad_s": float(min(real)), "resonance_hz": omega / (2 * np.pi),
            "damping": float(-pair.real / omega)}


def true_steady_flow(rig: SimulatedRig, duty: np.ndarray) -> np.ndarray:
    """The rig's noiseless steady-state flow (l/min) at each duty, dead band and drift-free gain."""
    _, counts = rig._effective_counts(np.asarray(duty, dtype=float), np.zeros(np.size(duty)))
    return rig.plant.nonlinearity.physical_flow(rig.plant.dc_gain * counts)


def map_error(rig: SimulatedRig, model, low_lpm: float = 0.5, high_lpm: float = 1.4) -> float:
    """Largest |model - true| steady flow (l/min) over the PWM counts whose true flow is in [low, high]."""
    duty = np.arange(256) / 255.0  # what the firmware can apply: compare where both are defined
    q_true = true_steady_flow(rig, duty)
    inside = (q_true >= low_lpm) & (q_true <= high_lpm)
    return float(np.max(np.abs(model.steady_flow(duty[inside]) - q_true[inside])))


def bound_for(result, rig: SimulatedRig) -> dict[str, float]:
    """Cramér-Rao standard deviations for this experiment's step input (true plant, true noise)."""
    plant = rig.plant
    gain = plant.dc_gain
    nl = plant.nonlinearity

    def slope(x_scaled: np.ndarray) -> np.ndarray:
        return nl.slope(gain * x_scaled) * gain

    return dynamic_bound(result.steps.u_counts, rig.config.sample_rate_hz, np.array(plant.numerator),
                         np.array(plant.denominator), slope, rig.config.noise_rms_lpm, Structure(3, 0))


def whole_experiment_bound_for(result, rig: SimulatedRig, config: IdentificationConfig) -> dict[str, float]:
    """The bound with the staircase included and the map unknown too (cramer_rao.experiment_bound)."""
    plant = rig.plant
    p1, p2, p3, p4 = plant.nonlinearity.params
    scaled_map = LogNonlinearity(p1, p2 * plant.dc_gain / p3, 1.0, p4 + p1 * np.log(p3))
    samples = np.full(result.static.u_counts.size, round(config.average_s * rig.config.sample_rate_hz))
    return experiment_bound(result.static.u_counts, samples, result.steps.u_counts, rig.config.sample_rate_hz,
                            np.array(plant.numerator), np.array(plant.denominator), scaled_map,
                            rig.config.noise_rms_lpm, Structure(3, 0))


def seeds_study(seeds: int, config: IdentificationConfig) -> dict:
    base = SimulatedRig.load(config_file("sim_rig.yaml"))
    rig_config = base.config.without_unmodelled_effects()
    estimates = {name: [] for name in PARAMETERS}
    failures: list[str] = []
    times: list[float] = []
    bound = whole = None
    for seed in range(seeds):
        rig = SimulatedRig(base.plant, replace(rig_config, seed=seed))
        try:
            result = identify_rig(rig, config)
        except Exception as exc:
            failures.append(f"seed {seed}: {type(exc).__name__}: {exc}")
            continue
        if result.dynamics.structure != Structure(3, 0):
            failures.append(f"seed {seed}: chose {result.dynamics.structure.label}")
        for name in PARAMETERS:
            estimates[name].append(result.dynamics.parameters.get(name, np.nan))
        times.append(result.timings_s["total_fit_s"])
        if bound is None:
            bound = bound_for(result, rig)
            whole = whole_experiment_bound_for(result, rig, config)
    true = truth(base)
    rows = []
    for name in PARAMETERS:
        values = np.array(estimates[name])
        spread = float(np.std(values, ddof=1)) if values.size > 1 else float("nan")
        rows.append({"parameter": name, "truth": true[name], "mean": float(np.mean(values)),
                     "bias_percent": float(100 * (np.mean(values) - true[name]) / true[name]),
                     "spread": spread, "cramer_rao": bound[name] if bound else float("nan"),
                     "ratio": spread / bound[name] if bound else float("nan"),
                     "cramer_rao_whole": whole[name] if whole else float("nan"),
                     "ratio_whole": spread / whole[name] if whole else float("nan")})
    return {"seeds": seeds, "failures": failures, "rows": rows, "fit_times_s": times}


def default_rig_study(config: IdentificationConfig, seeds: int) -> dict:
    rows = []
    for seed in range(seeds):
        base = SimulatedRig.load(config_file("sim_rig.yaml"))
        rig = SimulatedRig(base.plant, replace(base.config, seed=seed))
        start = time.perf_counter()
        result = identify_rig(rig, config, sensor=rig.config.sensor)
        wall = time.perf_counter() - start
        true = truth(rig)
        estimates = result.dynamics.parameters
        errors = {name: 100 * (estimates[name] - true[name]) / true[name] for name in PARAMETERS}
        map_err = map_error(rig, result.model)
        # one dynamic fit of the chosen structure on its own, timed
        steps = result.steps
        t0 = time.perf_counter()
        from pulsatile_pump.core.identification.sensor_model import sensor_filter

        rate = rig.config.sample_rate_hz
        fit_structure(steps.u_counts, steps.x_counts, steps.weights, rate, result.dynamics.structure,
                      sensor=sensor_filter(rig.config.sensor, rate))
        single = time.perf_counter() - t0
        rows.append({
            "seed": seed, "structure": result.dynamics.structure.label,
            "estimates": result.dynamics.parameters, "truth": true, "errors_percent": errors,
            "map_error_lpm": map_err, "map_error_percent_of_1p5": 100 * map_err / 1.5,
            "experiment_s": result.data.duration_s, "static_fit_s": result.timings_s["static_fit_s"],
            "order_selection_s": result.timings_s["dynamic_fit_s"], "single_dynamic_fit_s": single,
            "whole_fit_s": result.timings_s["total_fit_s"], "identify_rig_wall_s": wall,
            "frequency_fit": result.report["frequency_fit"], "fit_percent": result.dynamics.fit_percent,
        })
    return {"rows": rows}


def summarise(checks: list[IdentificationCheck]) -> dict:
    """Right-order share and, per parameter, the error's mean and spread beside the mean reported
    standard error (ratio spread / std error about 1 when the standard errors are right)."""
    out: dict = {"rigs": len(checks), "right_order_share": right_order_share(checks),
                 "failures": [c.error for c in checks if c.error],
                 "structures": [c.structure for c in checks]}
    for name in PARAMETERS:
        right = [c for c in checks if c.right_order and name in c.errors_percent]
        errors = np.array([c.errors_percent[name] for c in right])
        std = np.array([100.0 * c.std_errors[name] / c.truth[name] for c in right])
        z = np.array([c.z_scores[name] for c in right])
        out[name] = {
            "mean_error_percent": float(np.mean(errors)) if errors.size else float("nan"),
            "spread_percent": float(np.std(errors, ddof=1)) if errors.size > 1 else float("nan"),
            "max_abs_error_percent": float(np.max(np.abs(errors))) if errors.size else float("nan"),
            "mean_std_error_percent": float(np.mean(std)) if std.size else float("nan"),
            "rms_z": float(np.sqrt(np.mean(z**2))) if z.size else float("nan"),
        }
    return out


def noise_sweep(seeds: int, sensor_known: bool, config: IdentificationConfig) -> dict:
    """The default rig at every noise level, `seeds` noise seeds each."""
    base = SimulatedRig.load(config_file("sim_rig.yaml"))
    levels = {}
    for noise in NOISE_LEVELS_LPM:
        rigs = [SimulatedRig(base.plant, replace(base.config, noise_rms_lpm=noise, seed=seed))
                for seed in range(seeds)]
        started = time.perf_counter()
        checks = check_population(rigs, config, sensor_known)
        per_rig = (time.perf_counter() - started) / seeds
        levels[f"{noise:g}"] = {**summarise(checks), "seconds_per_rig": per_rig}
    return {"seeds": seeds, "sensor_known": sensor_known, "levels": levels}


def slow_sensor_study(seeds: int, config: IdentificationConfig) -> dict:
    """40 Hz filter and 8 ms delay (sensor known, and unknown) against the 160 Hz / no-delay rig."""
    base = SimulatedRig.load(config_file("sim_rig.yaml"))
    rows = []
    for seed in range(seeds):
        fast = SimulatedRig(base.plant, replace(base.config, seed=seed))
        slow_config = replace(base.config, seed=seed, sensor_cutoff_hz=40.0, sensor_delay_s=0.008)
        reference = check_identification(fast, config)
        known = check_identification(SimulatedRig(base.plant, slow_config), config)
        unknown = check_identification(SimulatedRig(base.plant, slow_config), config, sensor_known=False)
        row = {"seed": seed, "reference_160hz": reference.to_dict(), "known_40hz_8ms": known.to_dict(),
               "unknown_40hz_8ms": unknown.to_dict()}
        for label, check in (("known", known), ("unknown", unknown)):
            row[f"{label}_minus_reference_percent"] = {
                n: check.errors_percent[n] - reference.errors_percent[n]
                for n in PARAMETERS if n in check.errors_percent and n in reference.errors_percent
            }
        row["known_within_tolerances"] = all(
            abs(v) <= GOALS_PERCENT[n] for n, v in row["known_minus_reference_percent"].items()
        ) and known.right_order
        rows.append(row)
    return {"rows": rows}


DEFAULT_DC_GAIN = 4617.0 / (2.932 * 1580.0)


def draw_identification_rig(rng: np.random.Generator) -> tuple[SimulatedRig, dict]:
    """One rig from the robustness bench's ranges (see the module docstring) and its draws."""
    draws = {
        "resonance_hz": rng.uniform(3.0, 15.0), "damping": rng.uniform(0.02, 0.3),
        "slow_pole_rad_s": rng.uniform(1.0, 10.0), "dc_gain_factor": rng.uniform(0.7, 1.3),
        "p1_lpm": rng.uniform(0.3, 0.9), "p2_per_count": rng.uniform(0.02, 0.1),
        "dead_band_duty": rng.uniform(0.0, 0.05), "noise_rms_lpm": rng.uniform(0.002, 0.05),
        "sensor_cutoff_hz": float(rng.choice([10.0, 40.0, 160.0])),
        "sensor_delay_s": round(float(rng.uniform(0.0, 0.010)), 3), "seed": int(rng.integers(1 << 16)),
    }
    omega = 2.0 * np.pi * draws["resonance_hz"]
    slow = draws["slow_pole_rad_s"]
    gain = DEFAULT_DC_GAIN * draws["dc_gain_factor"]
    denominator = np.polymul([1.0, slow], [1.0, 2.0 * draws["damping"] * omega, omega * omega])
    plant = PumpModel((gain * slow * omega * omega,), tuple(float(v) for v in denominator),
                      LogNonlinearity(draws["p1_lpm"], draws["p2_per_count"], 1.0, 0.0), name="drawn")
    rig_config = RigConfig(noise_rms_lpm=draws["noise_rms_lpm"], dead_band_duty=draws["dead_band_duty"],
                           sensor_cutoff_hz=draws["sensor_cutoff_hz"], sensor_delay_s=draws["sensor_delay_s"],
                           seed=draws["seed"])
    return SimulatedRig(plant, rig_config), draws


def population_study(count: int, seed: int, config: IdentificationConfig) -> dict:
    """`count` seeded rigs from the robustness ranges, identified with their sensor known."""
    rng = np.random.default_rng(seed)
    drawn = [draw_identification_rig(rng) for _ in range(count)]
    checks = check_population([rig for rig, _ in drawn], config)
    rows = [{"draws": draws, **check.to_dict()} for (_, draws), check in zip(drawn, checks, strict=True)]
    return {"seed": seed, **summarise(checks), "rows": rows}


def print_summary(title: str, summary: dict) -> None:
    share = summary["right_order_share"]
    print(f"{title}: right order {round(share * summary['rigs'])}/{summary['rigs']} ({100 * share:.0f} %)"
          + (f", {len(summary['failures'])} refused" if summary["failures"] else ""))
    for name in PARAMETERS:
        r = summary[name]
        print(f"    {name:>16}: error mean {r['mean_error_percent']:+7.3f} %, "
              f"spread {r['spread_percent']:6.3f} %, max |error| {r['max_abs_error_percent']:6.3f} %, "
              f"reported std error {r['mean_std_error_percent']:6.3f} %, rms z {r['rms_z']:5.2f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=20, help="noise seeds, unmodelled effects off")
    parser.add_argument("--default-seeds", type=int, default=3, help="seeds on the default rig")
    parser.add_argument("--sweep-seeds", type=int, default=20, help="seeds per noise level, sensor known")
    parser.add_argument("--unknown-sweep-seeds", type=int, default=20, help="seeds per level, sensor unknown")
    parser.add_argument("--sensor-seeds", type=int, default=5, help="seeds of the 40 Hz / 8 ms case")
    parser.add_argument("--population", type=int, default=30, help="rigs of the population check")
    parser.add_argument("--population-seed", type=int, default=7, help="seed of the population's draws")
    args = parser.parse_args()
    config = IdentificationConfig()  # sections 1-3: the API's default programme (no PRBS)
    shipped = IdentificationConfig.load()  # sections 4-6: the shipped file's (PRBS included)
    spread = seeds_study(args.seeds, config)
    print(f"== {args.seeds} noise seeds, unmodelled effects off: spread vs Cramér-Rao bound (goal <= 1.5x)")
    print("   CR bound: steps, map known (stricter); CR whole: staircase + steps, map unknown too")
    print(f"{'parameter':>16} {'truth':>10} {'mean':>10} {'bias %':>8} {'spread':>10} {'CR bound':>10} "
          f"{'ratio':>6} {'CR whole':>10} {'ratio':>6}")
    for r in spread["rows"]:
        print(f"{r['parameter']:>16} {r['truth']:>10.5g} {r['mean']:>10.5g} {r['bias_percent']:>8.3f} "
              f"{r['spread']:>10.3g} {r['cramer_rao']:>10.3g} {r['ratio']:>6.2f} "
              f"{r['cramer_rao_whole']:>10.3g} {r['ratio_whole']:>6.2f}")
    print(f"failures: {len(spread['failures'])}", *spread["failures"], sep="\n  ")

    default = default_rig_study(config, args.default_seeds)
    print("\n== default simulated rig (noise + sensor filter + dead band): errors in % (goals in brackets)")
    header = "".join(f"{n + ' [' + str(GOALS_PERCENT[n]) + ']':>24}" for n in PARAMETERS)
    print(f"{'seed':>4}{header}{'map err % of 1.5 [0.5]':>24}")
    for r in default["rows"]:
        cells = "".join(f"{r['errors_percent'][n]:>24.3f}" for n in PARAMETERS)
        print(f"{r['seed']:>4}{cells}{r['map_error_percent_of_1p5']:>24.3f}")
    r0 = default["rows"][0]
    print("\nidentified (seed 0) beside the truth (staircase scale):")
    for n in PARAMETERS:
        print(f"  {n:>16}: {r0['estimates'][n]:.5g} (truth {r0['truth'][n]:.5g})")
    print("\n== times (goals: one dynamic fit < 1 s, whole fit < 5 s) and experiment length")
    print(f"{'seed':>4} {'single dyn fit s':>16} {'order selection s':>18} {'whole fit s':>12} "
          f"{'experiment s':>13}")
    for r in default["rows"]:
        print(f"{r['seed']:>4} {r['single_dynamic_fit_s']:>16.3f} {r['order_selection_s']:>18.3f} "
              f"{r['whole_fit_s']:>12.3f} {r['experiment_s']:>13.1f}")

    sweep = noise_sweep(args.sweep_seeds, True, shipped)
    unknown = noise_sweep(args.unknown_sweep_seeds, False, shipped) if args.unknown_sweep_seeds else None
    for result, label in ((sweep, "known"), (unknown, "unknown")):
        if result is None:
            continue
        print(f"\n== noise sweep, default rig, sensor {label}, {result['seeds']} seeds per level "
              f"(goal with the sensor known: right order >= 19 of 20 at every level)")
        for noise, summary in result["levels"].items():
            print_summary(f"  noise {noise} l/min ({summary['seconds_per_rig']:.1f} s per rig)", summary)

    slow = slow_sensor_study(args.sensor_seeds, shipped)
    print("\n== 40 Hz filter + 8 ms delay vs 160 Hz / no delay (same seeds): parameter error difference, "
          "percentage points (tolerances: " + ", ".join(f"{n} {g}" for n, g in GOALS_PERCENT.items()) + ")")
    for row in slow["rows"]:
        for label in ("known", "unknown"):
            diffs = ", ".join(f"{n} {v:+.3f}" for n, v in row[f"{label}_minus_reference_percent"].items())
            structure = row[f"{label}_40hz_8ms"]["structure"]
            print(f"  seed {row['seed']} sensor {label:<7}: {structure}; {diffs}")
        print(f"  seed {row['seed']} known within tolerances: {row['known_within_tolerances']}")

    population = population_study(args.population, args.population_seed, shipped)
    print(f"\n== population of {args.population} rigs (seed {args.population_seed}), sensor known")
    print_summary("  all rigs", population)
    for row in population["rows"]:
        if not row["right_order"]:
            d = row["draws"]
            print(f"    wrong: {row['structure']} on resonance {d['resonance_hz']:.1f} Hz, damping "
                  f"{d['damping']:.3f}, slow pole {d['slow_pole_rad_s']:.2f} rad/s, "
                  f"noise {d['noise_rms_lpm']:.3f}, "
                  f"filter {d['sensor_cutoff_hz']:g} Hz: {row['verdict'] or row['error'][:120]}")

    RESULTS.mkdir(exist_ok=True)
    results = {"spread": spread, "default": default, "noise_sweep_sensor_known": sweep,
               "noise_sweep_sensor_unknown": unknown, "slow_sensor": slow, "population": population,
               "identification_right_order_share": population["right_order_share"]}
    (RESULTS / "identification.json").write_text(json.dumps(results, indent=2, default=float))
    print(f"\nwritten {RESULTS / 'identification.json'}")




if __name__ == "__main__":
    main()

"""Benchmark: every control mode on the default simulated rig and on rigs away from the model.

The controllers' model is the one identification finds on the default simulated rig
(identify_rig), never the rig's true parameters. Modes: paper (F(s) feed-forward +
run-to-run), inversion (periodic inversion + run-to-run), ilc (bounded learning), each one
quadrant (SSR, duty 0..1) and four quadrants (H-bridge, duty -1..1). Rigs: default, slow gain
drift on, slow pole and gain 10 % away either way. Printed per rig and mode: mean/max error
(paper's metric, no time shift) of the first periods, the steady state, the constrained
optimum on the TRUE plant (the yardstick) and the paper's 1.3 % / 3.6 %; the update time per
period. Also the ILC with the rig's noise off against the optimum, the paper's negative
stretch, and the figures (Fig. 5, Fig. 6, error per period). Writes bench/results/control.json.

    python bench/control.py [--periods 100] [--quick]
"""

from __future__ import annotations

import sys
from pathlib import Path

# This file is bench/control.py: run as a script its folder comes first on sys.path and would
# shadow python-control (`import control` in the model). Drop it before importing the core.
sys.path = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
from pulsatile_pump.core.closed_loop import (  # noqa: E402
    PeriodResult,
    error_series,
    own_error_series,
    run_closed_loop,
)
from pulsatile_pump.core.control.feedforward import negative_stretches, paper_feedforward_counts  # noqa: E402
from pulsatile_pump.core.control.figures import (  # noqa: E402
    error_per_period_figure,
    feedforward_figure,
    measured_vs_target_figure,
)
from pulsatile_pump.core.control.ilc import IlcSettings  # noqa: E402
from pulsatile_pump.core.control.inversion import periodic_inversion_duty  # noqa: E402
from pulsatile_pump.core.control.modes import make_controller, with_quadrants  # noqa: E402
from pulsatile_pump.core.control.optimum import constrained_optimum  # noqa: E402
from pulsatile_pump.core.control.scenarios import perturbed_model, standard_scenarios  # noqa: E402
from pulsatile_pump.core.metrics import PAPER_MAX_ERROR_PCT, PAPER_MEAN_ERROR_PCT, period_error  # noqa: E402
from pulsatile_pump.core.paths import config_file  # noqa: E402
from pulsatile_pump.core.rig import SimulatedRig  # noqa: E402
from pulsatile_pump.core.threads import limit_blas_threads  # noqa: E402
from pulsatile_pump.core.waveform import FourierWaveform  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results"
FIGURES = RESULTS / "control_figures"
MODES = ("paper", "inversion", "ilc")
SHOWN_PERIODS = 7
# Targets of the issue (ILC, default rig, identified model).
TARGETS = {1: (0.3, 1.0), 4: (0.2, 0.6)}


def identified_model(rig_file: Path):
    """(model, how it was obtained): identify_rig on a fresh default rig, else a perturbed copy."""
    try:
        from pulsatile_pump.core.identification import identify_rig
    except ImportError:
        return perturbed_model(SimulatedRig.load(rig_file).plant), "PERTURBED paper model (no identification)"
    started = time.perf_counter()
    model = identify_rig(SimulatedRig.load(rig_file)).model
    return model, f"identify_rig on the default rig ({time.perf_counter() - started:.1f} s)"


def first_within(mean: np.ndarray, peak: np.ndarray, target: tuple[float, float]) -> int | None:
    """First period from which mean and max both stay within target until the end."""
    ok = (mean <= target[0]) & (peak <= target[1])
    for index in range(ok.size):
        if ok[index:].all():
            return index
    return None


def true_flow_series(results: list[PeriodResult], reference: np.ndarray, rate: float) -> tuple:
    """(mean %, max %) per period of the flow before the sensor: the controller without the noise."""
    errors = [period_error(r.true_flow_lpm, reference, rate) for r in results]
    return np.array([e.mean_pct for e in errors]), np.array([e.max_pct for e in errors])


def noise_floor(rig: SimulatedRig, reference: np.ndarray, periods: int = 200) -> dict:
    """The paper's metric of the reference plus the rig's sensor noise alone (no controller error)."""
    rng = np.random.default_rng(12345)
    noise = rig.config.noise_rms_lpm
    rate = rig.config.sample_rate_hz
    errors = [period_error(reference + noise * rng.standard_normal(reference.size), reference, rate)
              for _ in range(periods)]
    mean = np.array([e.mean_pct for e in errors])
    peak = np.array([e.max_pct for e in errors])
    return {"mean_pct": float(mean.mean()), "max_pct": float(peak.mean()),
            "max_pct_p95": float(np.percentile(peak, 95)), "max_pct_worst": float(peak.max())}


def summarise(results: list[PeriodResult], reference: np.ndarray, rate: float, settle: int = 6) -> dict:
    mean, peak = error_series(results)
    true_mean, true_peak = true_flow_series(results, reference, rate)
    tail = slice(settle, None)
    update_wall = np.array([r.update_wall_s for r in results]) * 1e3
    update_cpu = np.array([r.update_cpu_s for r in results]) * 1e3
    duty = np.concatenate([r.duty for r in results])
    return {
        "mean_pct": mean.round(4).tolist(),
        "max_pct": peak.round(4).tolist(),
        "steady_mean_pct": float(mean[tail].mean()),
        "steady_worst_mean_pct": float(mean[tail].max()),
        "steady_worst_max_pct": float(peak[tail].max()),
        "steady_median_max_pct": float(np.median(peak[tail])),
        "true_flow_mean_pct": true_mean.round(4).tolist(),
        "true_flow_max_pct": true_peak.round(4).tolist(),
        "true_flow_steady_mean_pct": float(true_mean[tail].mean()),
        "true_flow_steady_worst_max_pct": float(true_peak[tail].max()),
        "update_ms": update_wall.round(3).tolist(),
        "update_ms_median": float(np.median(update_wall)),
        "update_ms_p99": float(np.percentile(update_wall, 99)),
        "update_ms_max": float(update_wall.max()),
        "update_cpu_ms_median": float(np.median(update_cpu)),
        "update_cpu_ms_max": float(update_cpu.max()),
        "update_cpu_ms_p95": float(np.percentile(update_cpu, 95)),
        "duty_min": float(duty.min()),
        "duty_max": float(duty.max()),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--periods", type=int, default=100)
    parser.add_argument("--quick", action="store_true", help="30 periods, coarser optimum")
    args = parser.parse_args()
    periods = 30 if args.quick else args.periods
    print(limit_blas_threads(1), "(as the supervisor node does)")
    rig_file = config_file("sim_rig.yaml")
    waveform = FourierWaveform.from_yaml(config_file("waveforms", "fistula_paper.yaml"))
    default_rig = SimulatedRig.load(rig_file)
    rate = default_rig.config.sample_rate_hz
    model, model_source = identified_model(rig_file)
    print(f"model: {model_source}")
    print(f"  P(s) = {np.round(model.numerator, 2).tolist()} / {np.round(model.denominator, 3).tolist()}")
    print(f"  f: p = {tuple(round(v, 4) for v in model.nonlinearity.params)}")
    scenarios = standard_scenarios(default_rig.plant, default_rig.config)
    _, reference = waveform.sample(rate)

    # The paper's feed-forward (Fig. 5) and where it is negative.
    paper_counts = paper_feedforward_counts(model, reference, rate)
    stretches = negative_stretches(paper_counts, rate)
    print("paper feed-forward below zero (cut at zero, one quadrant): "
          + ", ".join(f"{a:.3f}-{b:.3f} s" for a, b in stretches))

    floor = noise_floor(default_rig, reference)
    print(f"sensor noise alone ({default_rig.config.noise_rms_lpm} l/min rms) in the paper's metric: "
          f"mean {floor['mean_pct']:.3f} %, max {floor['max_pct']:.3f} % (95th percentile "
          f"{floor['max_pct_p95']:.3f} %, worst of 200 periods {floor['max_pct_worst']:.3f} %)")
    report: dict = {"noise_floor": floor, "model_source": model_source, "model": model.to_parameters(),
                    "periods": periods,
                    "paper": {"mean_pct": PAPER_MEAN_ERROR_PCT, "max_pct": PAPER_MAX_ERROR_PCT},
                    "paper_feedforward_negative_s": stretches, "runs": {}, "optimum": {}, "noise_off": {}}
    spacing = 0.01 if args.quick else 0.005
    header = (f"{'rig':<8} {'q':>1} {'mode':<9} "
              + " ".join(f"{'p' + str(k):>11}" for k in range(SHOWN_PERIODS))
              + f" {'steady mean':>11} {'worst max':>9} {'optimum':>11} {'paper':>9} {'upd ms':>7}")
    print("\nmean/max error per period (%), paper's metric, no time shift; steady = periods 6..end")
    print(header)
    runs_for_figure: dict = {}
    last_periods: dict = {}
    for quadrants in (1, 4):
        for scenario in scenarios:
            rig_for_opt = scenario.rig(quadrants)
            optimum = constrained_optimum(rig_for_opt, waveform, time_s=periods / 2, spacing_s=spacing)
            key = f"{scenario.name}/q{quadrants}"
            report["optimum"][key] = {"mean_pct": optimum.error.mean_pct, "max_pct": optimum.error.max_pct}
            for mode in MODES:
                controller = make_controller(mode, with_quadrants(model, quadrants), waveform, rate,
                                             sensor=scenario.config.sensor)
                results = run_closed_loop(scenario.rig(quadrants), controller, periods)
                summary = summarise(results, reference, rate)
                mean, peak = np.array(summary["mean_pct"]), np.array(summary["max_pct"])
                if mode == "ilc":
                    target = TARGETS[quadrants]
                    own_mean, own_peak = own_error_series(
                        results, scenario.rig(quadrants, noise_rms_lpm=0.0), reference
                    )
                    summary["own_mean_pct"] = own_mean.round(4).tolist()
                    summary["own_max_pct"] = own_peak.round(4).tolist()
                    summary["own_first_period_within_target"] = first_within(own_mean, own_peak, target)
                    summary["first_period_within_target"] = first_within(mean, peak, target)
                    within = (mean[3:] <= target[0]) & (peak[3:] <= target[1])
                    summary["fraction_within_target_from_3"] = float(within.mean())
                    summary["median_from_3"] = (float(np.median(mean[3:])), float(np.median(peak[3:])))
                    # the optimum plus the noise floor of a converged ILC (0.12 % / 0.4 % from the
                    # sensor alone, plus what the learning takes in)
                    floor = (optimum.error.mean_pct + 0.2, optimum.error.max_pct + 0.6)
                    summary["first_period_within_optimum_plus_noise"] = first_within(
                        mean, peak, (max(target[0], floor[0]), max(target[1], floor[1]))
                    )
                report["runs"][f"{key}/{mode}"] = summary
                if scenario.name == "default":
                    runs_for_figure[f"{mode} q{quadrants}"] = results
                    last_periods[f"{mode} q{quadrants}"] = results[-1]
                shown = range(min(SHOWN_PERIODS, mean.size))
                cells = " ".join(f"{mean[k]:5.2f}/{peak[k]:<5.2f}" for k in shown)
                print(f"{scenario.name:<8} {quadrants:>1} {mode:<9} {cells} "
                      f"{summary['steady_mean_pct']:11.3f} {summary['steady_worst_max_pct']:9.2f} "
                      f"{optimum.error.mean_pct:5.2f}/{optimum.error.max_pct:<5.2f} "
                      f"{PAPER_MEAN_ERROR_PCT:4.1f}/{PAPER_MAX_ERROR_PCT:<4.1f} "
                      f"{summary['update_ms_median']:7.2f}")

    # A rig that does not wait for the update (realtime, the Arduino): it lands a period late.
    print("\nILC, default rig, update landing one period late (realtime rig), planned for vs not")
    report["delayed_update"] = {}
    for quadrants in (1, 4):
        for planned in (True, False):
            settings = IlcSettings(update_delay_periods=1 if planned else 0)
            quad_model = with_quadrants(model, quadrants)
            controller = make_controller("ilc", quad_model, waveform, rate, ilc=settings,
                                         sensor=scenarios[0].config.sensor)
            results = run_closed_loop(scenarios[0].rig(quadrants), controller, periods, delay_periods=1)
            mean, peak = error_series(results)
            label = f"q{quadrants}/{'planned' if planned else 'not planned'}"
            report["delayed_update"][label] = {"mean_pct": mean.round(4).tolist(),
                                               "max_pct": peak.round(4).tolist()}
            cells = " ".join(f"{m:.2f}/{x:.2f}" for m, x in zip(mean[:7], peak[:7], strict=True))
            print(f"  {label:<16} periods 0-6: {cells}; steady mean {mean[6:].mean():.3f} %, "
                  f"worst max {peak[6:].max():.2f} %")

    # ILC with the rig's noise off, against the constrained optimum (default rig).
    print("\nILC, default rig, noise off, vs the constrained optimum on the true plant")
    for quadrants in (1, 4):
        scenario = scenarios[0]
        rig = scenario.rig(quadrants, noise_rms_lpm=0.0)
        optimum = constrained_optimum(rig, waveform, spacing_s=spacing)
        played = optimum.played_error(scenario.rig(quadrants, noise_rms_lpm=0.0), reference)
        controller = make_controller("ilc", with_quadrants(model, quadrants), waveform, rate,
                                     sensor=scenario.config.sensor)
        results = run_closed_loop(rig, controller, 12)
        mean, peak = error_series(results)
        allowed = (max(1.1 * optimum.error.mean_pct, optimum.error.mean_pct + 0.05),
                   max(1.1 * optimum.error.max_pct, optimum.error.max_pct + 0.05))
        within = first_within(mean, peak, allowed)
        report["noise_off"][f"q{quadrants}"] = {
            "optimum_mean_pct": optimum.error.mean_pct, "optimum_max_pct": optimum.error.max_pct,
            "ilc_mean_pct": mean.round(4).tolist(), "ilc_max_pct": peak.round(4).tolist(),
            "allowed": allowed, "first_period_within": within,
            "optimum_played_8bit_mean_pct": played.mean_pct,
            "optimum_played_8bit_max_pct": played.max_pct,
        }
        cells = " ".join(f"{m:.3f}/{p:.3f}" for m, p in zip(mean[:7], peak[:7], strict=True))
        print(f"  q{quadrants}: optimum {optimum.error.mean_pct:.3f}/{optimum.error.max_pct:.3f} % "
              f"(played by the rig, 8-bit PWM: {played.mean_pct:.3f}/{played.max_pct:.3f} %), "
              f"ILC periods 0-6: {cells}; within 10 % or 0.05 pp from period {within}")

    # Update timing of the ILC (the one with real work per period).
    ilc_runs = [v for k, v in report["runs"].items() if k.endswith("/ilc")]
    every = np.concatenate([r["update_ms"] for r in ilc_runs])
    wall_median = float(np.median(every))
    wall_p99 = float(np.percentile(every, 99))
    wall_max = float(every.max())
    over = int(np.sum(every >= 10.0))
    cpu_median = float(np.median([r["update_cpu_ms_median"] for r in ilc_runs]))
    cpu_max = float(max(r["update_cpu_ms_max"] for r in ilc_runs))
    slowest = max(ilc_runs, key=lambda r: r["update_ms_max"])
    slowest_period = int(np.argmax(slowest["update_ms"]))
    report["ilc_update_ms"] = {"wall_median": wall_median, "wall_p99": wall_p99, "wall_max": wall_max,
                               "updates": int(every.size), "at_or_over_10_ms": over,
                               "cpu_median": cpu_median, "cpu_max": cpu_max,
                               "slowest_after_period": slowest_period}
    print(f"\nILC update per period over {every.size} updates (12 runs): wall median {wall_median:.2f} ms, "
          f"99th percentile {wall_p99:.2f}, max {wall_max:.1f} (after period {slowest_period}); "
          f"{over} at or over the 10 ms goal; CPU median {cpu_median:.2f} ms, max {cpu_max:.1f}")
    print("\nILC steady state (periods 6..end), measured flow (the paper's metric) and the flow before the"
          "\nsensor: the sensor's 160 Hz filter delays the measurement by about 1.4 ms, so a controller that"
          "\ntracks the measured flow makes the true flow lead by that (about 0.14 % mean, 0.46 % max,"
          "\nwith the noise off)")
    for key, summary in report["runs"].items():
        if key.endswith("/ilc"):
            print(f"  {key:<16} measured mean {summary['steady_mean_pct']:.3f} % worst max "
                  f"{summary['steady_worst_max_pct']:.2f} %; true flow mean "
                  f"{summary['true_flow_steady_mean_pct']:.3f} % worst max "
                  f"{summary['true_flow_steady_worst_max_pct']:.2f} %")
    for quadrants in (1, 4):
        summary = report["runs"][f"default/q{quadrants}/ilc"]
        med_mean, med_max = summary["median_from_3"]
        own_mean, own_max = np.array(summary["own_mean_pct"]), np.array(summary["own_max_pct"])
        print(f"ILC q{quadrants} default rig, target mean <= {TARGETS[quadrants][0]} %, max <= "
              f"{TARGETS[quadrants][1]} %: the controller's own error (duty replayed without sensor noise) "
              f"within it in every period from {summary['own_first_period_within_target']} (of {periods}; "
              f"worst from 3: {own_mean[3:].max():.3f} / {own_max[3:].max():.2f} %); the measured flow "
              f"within it in {100 * summary['fraction_within_target_from_3']:.0f} % of periods "
              f"3..{periods - 1} (median {med_mean:.3f} % / {med_max:.2f} %; every period from "
              f"{summary['first_period_within_target']}: the sensor noise alone exceeds 0.6 % max in "
              f"a few periods in a hundred, see bench/ilc_seeds.py); duty "
              f"{summary['duty_min']:.3f}..{summary['duty_max']:.3f}")

    # Figures.
    FIGURES.mkdir(parents=True, exist_ok=True)
    inversion_counts = model.counts_from_duty(periodic_inversion_duty(model, reference, rate))
    ilc_table = model.counts_from_duty(runs_for_figure["ilc q1"][-1].commanded_duty)
    tables = {"paper (P F)^-1, unclipped": paper_counts, "periodic inversion, unclipped": inversion_counts,
              "ILC table (one quadrant, learned)": ilc_table}
    feedforward_figure(tables, rate, FIGURES / "fig5_feedforward.png")
    measured_vs_target_figure(reference, {k: last_periods[k] for k in ("paper q1", "inversion q1", "ilc q1")},
                              rate, FIGURES / "fig6_measured_vs_target.png")
    optimum_default = report["optimum"]["default/q1"]
    error_per_period_figure(runs_for_figure, FIGURES / "error_per_period.png",
                            (optimum_default["mean_pct"], optimum_default["max_pct"]),
                            title="Error per period, default rig, identified model")
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "control.json").write_text(json.dumps(report, indent=1))
    print(f"figures in {FIGURES}; results in {RESULTS / 'control.json'}")


if __name__ == "__main__":
    main()

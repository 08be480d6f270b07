"""Robustness of the learning on a seeded population of rigs (issue 12).

Each rig is drawn from the issue's ranges (resonance 3-15 Hz, damping 0.02-0.3, slow pole
1-10 rad/s, DC gain +-30 %, map p1 0.3-0.9 l/min and p2 0.02-0.1 per count, only rigs on which
the waveform is feasible, dead band 0-5 %, sensor noise 0.002-0.05 l/min, flowmeter filter
10/40/160 Hz with 0-10 ms delay, slow gain drift), identified with `identify_rig`, then learned
30 periods with a load step (gain, resonance and map drawn again) at period 15. Per rig: the
constrained optimum before and after the step, the noise floor (the sensor noise alone in the
metric), periods to converge, worst period after the first, true and measured error.
Shares are judged on the flow in the loop; "bounded" allows, beyond twice period 1 (twice the
first changed period after the step), the error one period's sensor noise can add once learned
(`learned_noise_bound`); the bare rule is reported beside it. The ILC takes the law's prior of
the rig/model ratio from what the identification knows (its parameters' standard errors,
`identified_uncertainty`); `--ratio-prior settings` runs it with the defaults a hand-written
model gets (gain +-30 %, resonance +-30 %, damping x3). `--delay-periods 1` runs the rigs as
the Arduino, the realtime sim_pump and the twin do (period k's update lands at the boundary
after k + 1; the ILC with update_delay_periods = 1); the load step then lands under the tables
in flight. `--controller keeper` runs each rig as the supervisor does: the ILC inside the
ModelKeepingController with refinement on (its default), in lockstep.

    python -P bench/robustness.py [--rigs 50] [--jobs 2] [--periods 30] [--quadrants 1 4] [--only 3,7]
                                  [--ratio-prior identified|settings] [--delay-periods 0..3]
                                  [--controller ilc|keeper]

Writes bench/results/robustness.json (keys as the issue lists them; robustness_delay1.json with
--delay-periods 1).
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

from pulsatile_pump.core.closed_loop import run_closed_loop  # noqa: E402
from pulsatile_pump.core.control.ilc import IlcSettings, IterativeLearningController  # noqa: E402
from pulsatile_pump.core.control.learning_law import identified_uncertainty  # noqa: E402
from pulsatile_pump.core.control.model_keeper import ModelKeepingController  # noqa: E402
from pulsatile_pump.core.control.modes import with_quadrants  # noqa: E402
from pulsatile_pump.core.control.optimum import constrained_optimum  # noqa: E402
from pulsatile_pump.core.control.refinement_worker import IlcBuilder, InlineRunner  # noqa: E402
from pulsatile_pump.core.control.scenarios import changed_rig  # noqa: E402
from pulsatile_pump.core.errors import PumpConfigError  # noqa: E402
from pulsatile_pump.core.identification import identify_rig  # noqa: E402
from pulsatile_pump.core.identification.config import IdentificationConfig  # noqa: E402
from pulsatile_pump.core.identification.errors import IdentificationError  # noqa: E402
from pulsatile_pump.core.metrics import period_error  # noqa: E402
from pulsatile_pump.core.model import LogNonlinearity, PumpModel  # noqa: E402
from pulsatile_pump.core.paths import config_file  # noqa: E402
from pulsatile_pump.core.rig import RigConfig, SimulatedRig  # noqa: E402
from pulsatile_pump.core.threads import limit_blas_threads  # noqa: E402
from pulsatile_pump.core.waveform import FourierWaveform  # noqa: E402

WAVEFORM = FourierWaveform.from_yaml(config_file("waveforms", "fistula_paper.yaml"))
STEP_AT = 15
MARGIN_PP = 0.05
QUADRANT_KEYS = {1: "one_quadrant", 4: "four_quadrant"}


def third_order_plant(base: PumpModel, resonance_hz: float, damping: float, slow_pole: float, gain: float,
                      p1: float, p2: float) -> PumpModel:
    """(gain * P(0) wn^2 a) / ((s + a)(s^2 + 2 zeta wn s + wn^2)) with the map (p1, p2, 1, 0)."""
    wn = 2 * np.pi * resonance_hz
    denominator = np.polymul([1.0, slow_pole], [1.0, 2 * damping * wn, wn * wn])
    numerator = (gain * base.dc_gain * denominator[-1],)
    nonlinearity = LogNonlinearity(p1, p2, 1.0, 0.0)
    return replace(base, numerator=numerator, denominator=tuple(float(v) for v in denominator),
                   nonlinearity=nonlinearity, name="drawn")


def draw_rig(rng: np.random.Generator, base: PumpModel) -> dict:
    """One rig's draws (plain data), feasible for the waveform (redrawn otherwise)."""
    while True:
        draw = {
            "resonance_hz": float(rng.uniform(3, 15)), "damping": float(rng.uniform(0.02, 0.3)),
            "slow_pole_rad_s": float(rng.uniform(1, 10)), "gain": float(rng.uniform(0.7, 1.3)),
            "p1_lpm": float(rng.uniform(0.3, 0.9)), "p2_per_count": float(rng.uniform(0.02, 0.1)),
            "dead_band_duty": float(rng.uniform(0, 0.05)), "noise_rms_lpm": float(rng.uniform(0.002, 0.05)),
            "sensor_cutoff_hz": float(rng.choice([10.0, 40.0, 160.0])),
            "sensor_delay_s": float(rng.integers(0, 11)) / 1000.0,
            "drift_fraction": float(rng.uniform(-0.05, 0.05)),
            "step_gain": float(rng.uniform(0.85, 1.15)), "step_resonance": float(rng.uniform(0.9, 1.1)),
            "step_p1": float(rng.uniform(0.9, 1.1)), "seed": int(rng.integers(0, 2**31)),
        }
        plant = plant_of(draw, base, after=False)
        changed = plant_of(draw, base, after=True)
        try:
            for p in (plant, changed):
                low, high = p.flow_range_lpm()
                WAVEFORM.check_feasible(high, low)
        except Exception:
            continue
        return draw


def plant_of(draw: dict, base: PumpModel, after: bool) -> PumpModel:
    g = draw["step_gain"] if after else 1.0
    r = draw["step_resonance"] if after else 1.0
    m = draw["step_p1"] if after else 1.0
    return third_order_plant(base, draw["resonance_hz"] * r, draw["damping"], draw["slow_pole_rad_s"],
                             draw["gain"] * g, draw["p1_lpm"] * m, draw["p2_per_count"])


def config_of(draw: dict) -> RigConfig:
    return RigConfig(sensor_cutoff_hz=draw["sensor_cutoff_hz"], sensor_delay_s=draw["sensor_delay_s"],
                     noise_rms_lpm=draw["noise_rms_lpm"], dead_band_duty=draw["dead_band_duty"],
                     gain_drift_fraction=draw["drift_fraction"], gain_drift_time_constant_s=300.0,
                     seed=draw["seed"] % 100000)


def noise_floor(config: RigConfig, reference: np.ndarray, periods: int = 20) -> float:
    """Mean % error of the sensor noise alone in the metric (no controller error)."""
    rng = np.random.default_rng(config.seed + 7)
    errors = [period_error(reference + config.noise_rms_lpm * rng.standard_normal(reference.size),
                           reference, config.sample_rate_hz).mean_pct for _ in range(periods)]
    return float(np.mean(errors))


def learned_noise_bound(config: RigConfig, controller: IterativeLearningController, periods: int = 200,
                        quantile: float = 0.999) -> float:
    """What one period of sensor noise, taken into the table at gain 1, can add to the flow in the loop (%).

    Period 1 is played from the model (nothing learned yet), so its true error has no noise
    in it; a later table holds learned noise whose variance the Kalman law keeps at most R
    (its posterior, K R <= R), i.e. at most one period's noise taken back through the sensor's
    inverse in the learned band. The bound on a later period is then twice period 1 plus this
    noise's upper quantile (0.999 over `periods` simulated periods, about mean + 3 sigma).
    """
    rng = np.random.default_rng(config.seed + 11)
    reference = controller.reference_lpm
    errors = []
    for _ in range(periods):
        noise = controller.noise_in_loop_lpm(config.noise_rms_lpm * rng.standard_normal(reference.size))
        errors.append(period_error(reference + noise, reference, config.sample_rate_hz).mean_pct)
    return float(np.quantile(errors, quantile))


class StepAtPeriod:
    """A running rig whose plant steps to `after` once `step_at` periods are played: one closed
    loop over the step, so the tables in flight of a late update (delay_periods) carry over."""

    def __init__(self, rig: SimulatedRig, after: PumpModel, step_at: int):
        self.rig, self.after, self.left = rig, after, step_at

    def __getattr__(self, name: str):
        return getattr(self.rig, name)

    def run(self, table: np.ndarray):
        if self.left == 0:
            self.rig = changed_rig(self.rig, self.after)
        self.left -= 1
        return self.rig.run(table)


def run_rig(task: tuple[int, dict, int, int, str, int, bool]) -> dict:
    index, draw, quadrants, periods, ratio_prior, delay, keeping = task
    limit_blas_threads(1)
    base = SimulatedRig.load(config_file("sim_rig.yaml")).plant
    config = config_of(draw)
    before = with_quadrants(plant_of(draw, base, after=False), quadrants)
    after = with_quadrants(plant_of(draw, base, after=True), quadrants)
    row = {"index": index, "draws": draw}
    try:  # the lab knows its flowmeter's filter setting: the sensor is taken out of the fit
        identified = identify_rig(SimulatedRig(before, replace(config, gain_drift_fraction=0.0)),
                                  IdentificationConfig.load(), sensor=config.sensor)
    except IdentificationError as exc:  # a rig the programme cannot identify counts as a failure
        row.update({"identified_order": 0, "error": f"identification refused: {exc}"})
        return row
    model = with_quadrants(identified.model, quadrants)
    row["identified_order"] = int(len(identified.model.denominator) - 1)
    quiet = replace(config, noise_rms_lpm=0.0, gain_drift_fraction=0.0)
    opt_before = constrained_optimum(SimulatedRig(before, quiet), WAVEFORM, spacing_s=0.01, row_step=4,
                                     iterations=10).error.mean_pct
    opt_after = constrained_optimum(SimulatedRig(after, quiet), WAVEFORM, spacing_s=0.01, row_step=4,
                                    iterations=10).error.mean_pct
    try:
        known = {}  # the law's default parameter errors (a model a user wrote down)
        if ratio_prior == "identified":  # what the identification knows: its standard errors
            known = identified_uncertainty(identified.report["parameters"], identified.report["std_errors"])
        settings = IlcSettings(update_delay_periods=delay, **known)
        controller = IterativeLearningController(model, WAVEFORM, settings=settings, sensor=config.sensor)
        if keeping:  # as the supervisor runs it: the model kept current (model_keeper.py), lockstep
            controller = ModelKeepingController(controller, IlcBuilder.like(controller), refining=True,
                                                waits=True, runner=InlineRunner())
    except PumpConfigError as exc:
        row.update({"error": str(exc)})
        return row
    rig = StepAtPeriod(SimulatedRig(before, config), after, STEP_AT)
    results = run_closed_loop(rig, controller, periods, delay_periods=delay)
    reference = controller.reference_lpm
    measured = np.array([r.error.mean_pct for r in results])
    true = np.array([period_error(r.true_flow_lpm, reference, 1000.0).mean_pct for r in results])
    true_max = np.array([period_error(r.true_flow_lpm, reference, 1000.0).max_pct for r in results])
    floor = noise_floor(config, reference)
    # the yardstick is on the flow in the loop: the optimum, what the learned noise leaves
    # (a share of the noise floor) and the margin
    limit_before = opt_before + floor + MARGIN_PP
    limit_after = opt_after + floor + MARGIN_PP
    within = true <= np.where(np.arange(periods) < STEP_AT, limit_before, limit_after)
    converge = next((k for k in range(1, STEP_AT) if np.all(within[k:STEP_AT])), None)
    reconverge = next((k - STEP_AT for k in range(STEP_AT, periods) if np.all(within[k:])), None)
    # bounded on the flow in the loop: twice the first period's error plus what learned noise
    # can add (learned_noise_bound); the bare "twice period 1" beside it for comparison
    band = learned_noise_bound(config, controller)
    bounded_before = bool(np.all(true[2:STEP_AT] <= 2 * true[1] + band))
    bounded_after = bool(np.all(true[STEP_AT + 1:] <= 2 * true[STEP_AT] + band))
    bare = bool(np.all(true[2:STEP_AT] <= 2 * true[1]) and np.all(true[STEP_AT + 1:] <= 2 * true[STEP_AT]))
    row.update({
        "optimum_before_pct": opt_before, "optimum_after_pct": opt_after, "noise_floor_pct": floor,
        "periods_to_converge": converge, "periods_to_reconverge_after_step": reconverge,
        "within_by_period_5": bool(np.all(within[5:STEP_AT])),
        "within_5_after_step": bool(np.all(within[STEP_AT + 5:])),
        "bounded": bounded_before and bounded_after, "bounded_without_noise_band": bare,
        "learned_noise_bound_pct": band,
        "frozen": bool(true[-1] > max(limit_after, 0.5 * true[STEP_AT])),
        "worst_after_first_pct": float(true[2:].max()), "period_1_pct": float(true[1]),
        "true_mean_pct": true.tolist(), "true_max_pct": true_max.tolist(),
        "measured_mean_pct": measured.tolist(),
        "changes_detected": controller.state()["changes_detected"],
        "model_mismatch": controller.state()["model_mismatch"],
        "update_ms_p99": float(np.percentile([1e3 * r.update_cpu_s for r in results], 99)),
        "update_ms": [1e3 * r.update_cpu_s for r in results],
    })
    return row


def _pooled_p99(rows: list[dict], keep) -> float:
    """99th percentile of the update CPU time (ms) over the kept periods of every rig."""
    times = [t for r in rows for k, t in enumerate(r.get("update_ms", [])) if keep(k)]
    return float(np.percentile(times, 99)) if times else float("nan")


def summary(rows: list[dict]) -> dict:
    ok = [r for r in rows if "error" not in r]

    def share(key: str) -> float:  # over every rig: one that could not be run is not within
        return float(np.mean([bool(r.get(key, False)) for r in rows])) if rows else 0.0

    return {
        "rigs": len(rows),
        "share_within_by_period_5": share("within_by_period_5"),
        "share_within_5_after_step": share("within_5_after_step"),
        "share_bounded": share("bounded"),
        "share_bounded_without_noise_band": share("bounded_without_noise_band"),
        "frozen": int(sum(r["frozen"] for r in ok)),
        "identification_right_order_share": float(np.mean([r["identified_order"] == 3 for r in rows])),
        "failed": len(rows) - len(ok),
        # CPU time of every update of every rig pooled (a rig's own p99 over 30 periods is its
        # worst period, the one after the step), and of the periods away from the step
        "update_ms_p99_pooled": _pooled_p99(ok, lambda k: True),
        "update_ms_p99_pooled_away_from_step": _pooled_p99(ok, lambda k: not STEP_AT <= k < STEP_AT + 3),
        "rows": rows,
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rigs", type=int, default=50)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--periods", type=int, default=30)
    parser.add_argument("--seed", type=int, default=12)
    parser.add_argument("--quadrants", type=int, nargs="+", default=[1, 4], choices=[1, 4])
    parser.add_argument("--only", default="", help="comma-separated rig indices (of the --rigs drawn)")
    parser.add_argument("--ratio-prior", choices=["identified", "settings"], default="identified",
                        help="the law's rig/model ratio prior: from the identification's standard errors "
                             "(identified_uncertainty) or the settings' defaults")
    parser.add_argument("--delay-periods", type=int, default=0, choices=[0, 1, 2, 3],
                        help="update_delay_periods of the rig and the ILC (1: a rig that does not wait)")
    parser.add_argument("--controller", choices=["ilc", "keeper"], default="ilc",
                        help="the ILC alone, or as the supervisor runs it (ModelKeepingController, "
                             "refinement on, lockstep)")
    parser.add_argument("--out", default=None,
                        help="default bench/results/robustness.json (robustness_delay<D>.json with a delay)")
    args = parser.parse_args()
    if args.out is None:
        suffix = f"_delay{args.delay_periods}" if args.delay_periods else ""
        args.out = str(ROOT / "bench" / "results" / f"robustness{suffix}.json")
    rng = np.random.default_rng(args.seed)
    base = SimulatedRig.load(config_file("sim_rig.yaml")).plant
    draws = [draw_rig(rng, base) for _ in range(args.rigs)]
    chosen = {int(v) for v in args.only.split(",") if v} or set(range(args.rigs))
    out: dict = {"seed": args.seed, "periods": args.periods, "step_at_period": STEP_AT,
                 "margin_pp": MARGIN_PP, "ratio_prior": args.ratio_prior,
                 "delay_periods": args.delay_periods, "controller": args.controller}
    started = time.time()
    with ProcessPoolExecutor(max_workers=max(1, min(args.jobs, 2))) as pool:
        for quadrants, key in ((q, QUADRANT_KEYS[q]) for q in args.quadrants):
            rows = []
            tasks = [(i, d, quadrants, args.periods, args.ratio_prior, args.delay_periods,
                      args.controller == "keeper")
                     for i, d in enumerate(draws) if i in chosen]
            for row in pool.map(run_rig, tasks):
                rows.append(row)
                tag = row.get("error") or (
                    f"p1 {row['period_1_pct']:.2f} worst {row['worst_after_first_pct']:.2f} "
                    f"end {row['true_mean_pct'][-1]:.3f} (opt {row['optimum_after_pct']:.3f} floor "
                    f"{row['noise_floor_pct']:.3f}) within5 {row['within_by_period_5']} "
                    f"after {row['within_5_after_step']} bounded {row['bounded']} "
                    f"(noise band {row['learned_noise_bound_pct']:.3f})")
                print(f"[{time.time() - started:6.0f} s] {key} rig {row['index']:2d}: {tag}", flush=True)
            out[key] = summary(rows)
            s = out[key]
            print(f"{key}: within by p5 {s['share_within_by_period_5']:.2f}, within 5 after step "
                  f"{s['share_within_5_after_step']:.2f}, bounded {s['share_bounded']:.2f}, "
                  f"frozen {s['frozen']}, right order {s['identification_right_order_share']:.2f}, "
                  f"failed {s['failed']}, update p99 {s['update_ms_p99_pooled']:.1f} ms CPU (pooled; "
                  f"{s['update_ms_p99_pooled_away_from_step']:.1f} away from the step)", flush=True)
            Path(args.out).parent.mkdir(parents=True, exist_ok=True)  # after each quadrant
            Path(args.out).write_text(json.dumps(out, indent=1, default=float))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

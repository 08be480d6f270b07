"""One rig of the robustness population with the learning law's state period by period (issue 12).

bench/robustness.py reports each rig's error per period; why a rig re-learns slowly after the
load step is in the law's state per harmonic: the innovation against its variance (the
detector's z = |nu|^2/(P + R)), the gain K, |m|^2/R, the rig/model ratio g^ and its standard
deviation. Beside g^ stands the rig's own ratio as the draws give it, before and after the step
(the drawn plant's response over the identified model's, times the mean of the map's slope ratio
over the reference at the same flow): what g^ should find. The rig is set up exactly as
bench/robustness.py sets it up (identified model, known sensor, load step at period 15).

    python -P bench/relearn_trace.py --rig 49 [--quadrants 1] [--ratio-prior identified|settings]
                                     [--delay-periods 0] [--harmonics 0,1,2,3,4,5,6] [--periods 14 24]

Writes bench/results/relearn_trace_<rig>_q<quadrants>.json (every period, every harmonic).
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src" / "pulsatile_pump"))

from pulsatile_pump.core.closed_loop import run_closed_loop  # noqa: E402
from pulsatile_pump.core.control.ilc import IlcSettings, IterativeLearningController  # noqa: E402
from pulsatile_pump.core.control.learning_law import identified_uncertainty  # noqa: E402
from pulsatile_pump.core.control.modes import with_quadrants  # noqa: E402
from pulsatile_pump.core.identification import identify_rig  # noqa: E402
from pulsatile_pump.core.identification.config import IdentificationConfig  # noqa: E402
from pulsatile_pump.core.metrics import period_error  # noqa: E402
from pulsatile_pump.core.model import PumpModel  # noqa: E402
from pulsatile_pump.core.paths import config_file  # noqa: E402
from pulsatile_pump.core.rig import SimulatedRig  # noqa: E402

# robustness.py's population and set-up, reused: bench/ goes last on the path (bench/control.py
# would shadow python-control if it came first)
sys.path.append(str(ROOT / "bench"))
import robustness  # noqa: E402


def rig_ratio(rig: PumpModel, model: PumpModel, reference_lpm: np.ndarray,
              harmonics_hz: np.ndarray) -> np.ndarray:
    """The rig's response over the model's per harmonic of the virtual flow, as g is defined: the
    linear parts' ratio times the mean ratio of the maps' slopes at the same flow (the reference)."""
    s = 2j * np.pi * harmonics_hz

    def response(p: PumpModel) -> np.ndarray:
        return np.polyval(p.numerator, s) / np.polyval(p.denominator, s)

    def slope(p: PumpModel) -> np.ndarray:
        p1, p2, p3, p4 = p.nonlinearity.params
        x = (np.exp((reference_lpm - p4) / p1) - p3) / p2
        return p1 * p2 / (p2 * x + p3)

    return float(np.mean(slope(rig) / slope(model))) * response(rig) / response(model)


class LawRecorder:
    """Records the law's per-harmonic state at every learned period (wraps the instance's methods)."""

    def __init__(self, law):
        self.law, self.rows, self._detected = law, [], {}
        step, detect = law.step, law.detect_change

        def detect_change(innovation, variance):
            alarm = detect(innovation, variance)
            self._detected = {"innovation": np.asarray(innovation), "variance": np.asarray(variance),
                              "alarm": alarm}
            return alarm

        def recorded_step(measured, noise, *args, **kwargs):
            theta = step(measured, noise, *args, **kwargs)
            d = self._detected
            self.rows.append({
                "alarm": bool(d["alarm"]),
                "measured_over_noise": (np.abs(law.last_measured) ** 2 / np.asarray(noise)).tolist(),
                "z": (np.abs(d["innovation"]) ** 2 / d["variance"]).tolist(),
                "gain": law.last_gain.tolist(),
                "ratio_abs": np.abs(law.ratio).tolist(),
                "ratio_deg": np.degrees(np.angle(law.ratio)).tolist(),
                "ratio_sd": np.sqrt(law.ratio_variance).tolist(),
            })
            return theta

        law.detect_change, law.step = detect_change, recorded_step


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rig", type=int, required=True, help="index in bench/robustness.py's population")
    parser.add_argument("--rigs", type=int, default=50)
    parser.add_argument("--seed", type=int, default=12)
    parser.add_argument("--quadrants", type=int, default=1, choices=[1, 4])
    parser.add_argument("--ratio-prior", choices=["identified", "settings"], default="identified")
    parser.add_argument("--delay-periods", type=int, default=0, choices=[0, 1, 2, 3])
    parser.add_argument("--periods", type=int, nargs=2, default=[14, 24],
                        help="first and last period printed")
    parser.add_argument("--harmonics", default="0,1,2,3,4,5,6,7", help="harmonics printed (all are written)")
    args = parser.parse_args()
    bench = robustness
    rng = np.random.default_rng(args.seed)
    base = SimulatedRig.load(config_file("sim_rig.yaml")).plant
    draws = [bench.draw_rig(rng, base) for _ in range(args.rigs)]
    draw = draws[args.rig]
    config = bench.config_of(draw)
    before = with_quadrants(bench.plant_of(draw, base, after=False), args.quadrants)
    after = with_quadrants(bench.plant_of(draw, base, after=True), args.quadrants)
    identified = identify_rig(SimulatedRig(before, replace(config, gain_drift_fraction=0.0)),
                              IdentificationConfig.load(), sensor=config.sensor)
    known = {}
    if args.ratio_prior == "identified":
        known = identified_uncertainty(identified.report["parameters"], identified.report["std_errors"])
    settings = IlcSettings(update_delay_periods=args.delay_periods, **known)
    model = with_quadrants(identified.model, args.quadrants)
    controller = IterativeLearningController(model, bench.WAVEFORM, settings=settings, sensor=config.sensor)
    recorder = LawRecorder(controller.law)
    rig = bench.StepAtPeriod(SimulatedRig(before, config), after, bench.STEP_AT)
    results = run_closed_loop(rig, controller, 30, delay_periods=args.delay_periods)
    reference = controller.reference_lpm
    true = [period_error(r.true_flow_lpm, reference, 1000.0).mean_pct for r in results]
    harmonics_hz = np.asarray(controller.harmonic_hz)
    own = {"before": rig_ratio(before, model, reference, harmonics_hz),
           "after": rig_ratio(after, model, reference, harmonics_hz)}
    shown = [int(h) for h in args.harmonics.split(",") if h]
    first = controller.settings.skip_periods  # the law's row k is learned from period k + first

    def line(name: str, values, fmt: str) -> str:
        return f"    {name:10s}" + " ".join(fmt.format(values[h]) for h in shown)

    print(f"rig {args.rig} ({args.quadrants}Q, {args.ratio_prior} prior, delay {args.delay_periods}): draws "
          + ", ".join(f"{k} {v:.3g}" for k, v in draw.items() if k != "seed"))
    print(f"    {'harmonic':10s}" + " ".join(f"{h:>7d}" for h in shown))
    for name, ratio in own.items():
        print(line(f"rig |g| {name[0]}", np.abs(ratio), "{:7.2f}"))
        print(line(f"rig deg {name[0]}", np.degrees(np.angle(ratio)), "{:7.0f}"))
    for k, row in enumerate(recorder.rows):
        period = k + first
        if not args.periods[0] <= period <= args.periods[1]:
            continue
        print(f"period {period}: true {true[period]:.3f} %{'  ALARM' if row['alarm'] else ''}")
        print(line("|m|^2/R", row["measured_over_noise"], "{:7.1f}"))
        print(line("z", row["z"], "{:7.1f}"))
        print(line("K", row["gain"], "{:7.2f}"))
        print(line("|g^|", row["ratio_abs"], "{:7.2f}"))
        print(line("deg g^", row["ratio_deg"], "{:7.0f}"))
        print(line("sd g", row["ratio_sd"], "{:7.2f}"))
    out = ROOT / "bench" / "results" / f"relearn_trace_{args.rig}_q{args.quadrants}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({
        "rig": args.rig, "draws": draw, "quadrants": args.quadrants, "ratio_prior": args.ratio_prior,
        "delay_periods": args.delay_periods, "first_learned_period": first,
        "harmonics_hz": harmonics_hz.tolist(),
        "true_mean_pct": true, "measured_mean_pct": [r.error.mean_pct for r in results],
        "rig_ratio": {k: {"abs": np.abs(v).tolist(), "deg": np.degrees(np.angle(v)).tolist()}
                      for k, v in own.items()},
        "law": recorder.rows,
    }, indent=1))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

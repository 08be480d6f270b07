"""The ILC with a late update (update_delay_periods 1, as on the Arduino and the twin) on rigs
whose resonance or gain the model misplaces (issue 12: never worse, with any model).

The default rig's plant (the paper's) with its sensor; the model is the plant with its
resonance moved by 1/factor (so the rig's resonance is `factor` times the model's) or its gain
divided by the factor. Each case runs with the update landing at the next boundary (delay 0)
and one later (delay 1), over `--periods` periods and seeds; the flow in the loop (before the
sensor) and the measured flow are reported side by side.

    nice -n 10 python -P bench/late_update.py [--periods 40] [--seeds 1 2 3]

Writes bench/results/late_update.json.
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
from pulsatile_pump.core.control.ilc import IlcSettings  # noqa: E402
from pulsatile_pump.core.control.modes import make_controller  # noqa: E402
from pulsatile_pump.core.control.scenarios import mismatched_plant  # noqa: E402
from pulsatile_pump.core.metrics import period_error  # noqa: E402
from pulsatile_pump.core.model import PumpModel, paper_model  # noqa: E402
from pulsatile_pump.core.paths import config_file  # noqa: E402
from pulsatile_pump.core.rig import RigConfig, SimulatedRig  # noqa: E402
from pulsatile_pump.core.sensor import SensorDynamics  # noqa: E402
from pulsatile_pump.core.waveform import FourierWaveform  # noqa: E402

WAVEFORM = FourierWaveform.from_yaml(config_file("waveforms", "fistula_paper.yaml"))
CASES = [("resonance", 1.1), ("resonance", 0.9), ("resonance", 1.05), ("resonance", 0.95),
         ("gain", 0.8), ("gain", 1.2), ("none", 1.0)]


def resonance_moved(model: PumpModel, factor: float) -> PumpModel:
    """The model with its complex poles scaled by `factor` (DC gain kept)."""
    poles = np.array([p * factor if abs(p.imag) > 1e-9 else p for p in model.poles])
    denominator = np.real(np.poly(poles))
    numerator = np.asarray(model.numerator) * denominator[-1] / model.denominator[-1]
    return replace(model, numerator=tuple(float(v) for v in numerator),
                   denominator=tuple(float(v) for v in denominator))


def model_for(kind: str, factor: float) -> PumpModel:
    """The model a user holds for a rig whose resonance (or gain) is `factor` times the model's."""
    if kind == "resonance":
        return resonance_moved(paper_model(), 1.0 / factor)
    if kind == "gain":
        return mismatched_plant(paper_model(), gain_factor=1.0 / factor)
    return paper_model()


def run_case(kind: str, factor: float, delay: int, seed: int, periods: int) -> dict:
    rig = SimulatedRig(paper_model(), RigConfig(seed=seed))
    controller = make_controller("ilc", model_for(kind, factor), WAVEFORM, 1000.0,
                                 ilc=IlcSettings(update_delay_periods=delay), sensor=SensorDynamics())
    results = run_closed_loop(rig, controller, periods, delay_periods=delay)
    reference = controller.reference_lpm
    true = [period_error(r.true_flow_lpm, reference, 1000.0).mean_pct for r in results]
    measured = [r.error.mean_pct for r in results]
    return {"kind": kind, "factor": factor, "delay_periods": delay, "seed": seed,
            "true_mean_pct": true, "measured_mean_pct": measured,
            "period_1_pct": true[1], "worst_after_first_pct": max(true[1:]),
            "bounded": bool(max(true[2:]) <= 2.0 * true[1]),
            "periods_5_30_true_pct": float(np.mean(true[5:31])), "last_true_pct": true[-1],
            "last_measured_pct": measured[-1]}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--periods", type=int, default=40)
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    args = parser.parse_args()
    rows = []
    print(f"{'rig vs model':<18} {'delay':>5} {'seed':>4} {'period 1 %':>10} {'worst %':>8} "
          f"{'5-30 %':>7} {'last true %':>11} {'last meas %':>11} bounded")
    for kind, factor in CASES:
        for delay in (0, 1):
            for seed in args.seeds:
                row = run_case(kind, factor, delay, seed, args.periods)
                rows.append(row)
                label = f"{kind} x{factor:g}"
                print(f"{label:<18} {delay:>5} {seed:>4} {row['period_1_pct']:>10.3f} "
                      f"{row['worst_after_first_pct']:>8.3f} {row['periods_5_30_true_pct']:>7.3f} "
                      f"{row['last_true_pct']:>11.3f} {row['last_measured_pct']:>11.3f} {row['bounded']}",
                      flush=True)
    out = ROOT / "bench" / "results" / "late_update.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"periods": args.periods, "seeds": args.seeds, "rows": rows}, indent=1))
    print(f"wrote {out}; bounded {sum(r['bounded'] for r in rows)} of {len(rows)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

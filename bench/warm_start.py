"""Heart-rate changes at run time: warm start against a rebuild from scratch (issue 12).

The fistula waveform at 75, then 90, then 120 beats/min on one running default rig (the
identified model, its known sensor), `--periods` periods each, through the core's closed loop
as the lockstep graph plays it. "cold" is what a parameter change did before: a fresh ILC that
takes the pump to be at rest and knows nothing of it; "warm" is `ModelKeepingController.retarget`
(plant state carried over, the ratio prior from the model's known uncertainty). Per rate: the
constrained optimum (one quadrant, on the model), the first period within 15 % of it (flow in
the loop, before the sensor), and the error of each period, true and measured.

    nice -n 10 python -P bench/warm_start.py [--periods 12]

Writes bench/results/warm_start.json.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src" / "pulsatile_pump"))

from pulsatile_pump.core.control.model_keeper import ModelKeepingController, run_rate_changes  # noqa: E402
from pulsatile_pump.core.control.modes import make_controller  # noqa: E402
from pulsatile_pump.core.control.optimum import model_optimum  # noqa: E402
from pulsatile_pump.core.metrics import period_error  # noqa: E402
from pulsatile_pump.core.model import PumpModel  # noqa: E402
from pulsatile_pump.core.paths import config_file  # noqa: E402
from pulsatile_pump.core.rig import SimulatedRig  # noqa: E402
from pulsatile_pump.core.threads import limit_blas_threads  # noqa: E402
from pulsatile_pump.core.waveform import FourierWaveform  # noqa: E402

RATES_BPM = (75.0, 90.0, 120.0)
WITHIN = 1.15  # "within 15 % of the constrained optimum"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--periods", type=int, default=12)
    args = parser.parse_args()
    limit_blas_threads(1)
    model = PumpModel.load(config_file("model.yaml"))
    base = FourierWaveform.from_yaml(config_file("waveforms", "fistula_paper.yaml"))
    waveforms = [base.scaled(period_s=60.0 / bpm) for bpm in RATES_BPM]
    optimum = [model_optimum(model, w).as_dict()["optimum_1q_mean_pct"] for w in waveforms]
    rows = []
    for warm in (False, True):
        rig = SimulatedRig.load(config_file("sim_rig.yaml"))
        sensor = rig.config.sensor

        def build(m, w, sensor=sensor):
            return make_controller("ilc", m, w, 1000.0, sensor=sensor)

        keeper = ModelKeepingController(build(model, waveforms[0]), build)
        for bpm, best, results in zip(RATES_BPM, optimum, run_rate_changes(rig, keeper, waveforms,
                                                                            args.periods, warm), strict=True):
            reference_lpm = _reference(waveforms[RATES_BPM.index(bpm)])
            true = [period_error(r.true_flow_lpm, reference_lpm, 1000.0).mean_pct for r in results]
            measured = [r.error.mean_pct for r in results]
            first = next((k for k, e in enumerate(true) if e <= WITHIN * best), None)
            rows.append({"start": "warm" if warm else "cold", "bpm": bpm, "optimum_1q_mean_pct": best,
                         "first_period_within": first, "true_mean_pct": true, "measured_mean_pct": measured})
    print(f"{'start':>5} {'bpm':>4} {'optimum %':>9} {'within by':>9}  true / measured mean % per period")
    for row in rows:
        series = " ".join(f"{t:.2f}/{m:.2f}" for t, m in zip(row["true_mean_pct"], row["measured_mean_pct"],
                                                              strict=True))
        within = "-" if row["first_period_within"] is None else str(row["first_period_within"])
        print(f"{row['start']:>5} {row['bpm']:4.0f} {row['optimum_1q_mean_pct']:9.3f} {within:>9}  {series}")
    out = ROOT / "bench" / "results" / "warm_start.json"
    out.write_text(json.dumps({"periods": args.periods, "within_factor": WITHIN, "rows": rows}, indent=1))
    print(f"wrote {out}")
    return 0


def _reference(waveform: FourierWaveform) -> np.ndarray:
    return waveform.sample(1000.0)[1]


if __name__ == "__main__":
    raise SystemExit(main())

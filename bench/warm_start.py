"""Heart-rate changes at run time: warm start against a rebuild from scratch (issue 12).

The fistula waveform at 75, then 90, then 120 beats/min on one running default rig, `--periods`
periods each, through the core's closed loop as the lockstep graph plays it. The model is what
a user has: `identify_rig` on the default rig with the shipped programme and the known sensor
(`--model paper`: config/model.yaml, the paper's, which here is the rig's true plant). "cold"
is what a parameter change did before: a fresh ILC that takes the pump to be at rest and knows
nothing of it; "warm" is `ModelKeepingController.retarget` (plant state carried over, the ratio
prior from the model's known uncertainty). The ILC's ratio prior is the identification's
(`identified_uncertainty`, what identify writes beside the model as ilc.*_uncertainty and the
supervisor builds its ILC with); `--ratio-prior settings` gives the law's defaults, as a
hand-written model gets them (and `--model paper` always). Per rate: the constrained optimum (one quadrant) on
the model (what the supervisor reports, the goal's yardstick) and on the true plant, the least
error the ILC's own table (ilc.knots_per_period cubic B-splines) can give on the true plant,
the first period within 15 % of the model's optimum (flow in the loop, before the sensor), and
the error of each period, true and measured.

    nice -n 10 python -P bench/warm_start.py [--periods 12] [--model identified|paper]
                                             [--ratio-prior identified|settings]

Writes bench/results/warm_start.json.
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

from pulsatile_pump.core.control.ilc import IlcSettings  # noqa: E402
from pulsatile_pump.core.control.learning_law import identified_uncertainty  # noqa: E402
from pulsatile_pump.core.control.model_keeper import ModelKeepingController, run_rate_changes  # noqa: E402
from pulsatile_pump.core.control.modes import make_controller  # noqa: E402
from pulsatile_pump.core.control.optimum import constrained_optimum, model_optimum  # noqa: E402
from pulsatile_pump.core.identification import identify_rig  # noqa: E402
from pulsatile_pump.core.identification.config import IdentificationConfig  # noqa: E402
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
    parser.add_argument("--model", choices=("identified", "paper"), default="identified")
    parser.add_argument("--ratio-prior", choices=("identified", "settings"), default="identified")
    args = parser.parse_args()
    limit_blas_threads(1)
    known: dict[str, float] = {}  # the law's default prior (a hand-written model)
    if args.model == "paper":
        model = PumpModel.load(config_file("model.yaml"))
    else:
        rig = SimulatedRig.load(config_file("sim_rig.yaml"))
        identified = identify_rig(rig, IdentificationConfig.load(), sensor=rig.config.sensor)
        model = identified.model
        if args.ratio_prior == "identified":
            known = identified_uncertainty(identified.report["parameters"], identified.report["std_errors"])
    settings = IlcSettings(**known)
    base = FourierWaveform.from_yaml(config_file("waveforms", "fistula_paper.yaml"))
    waveforms = [base.scaled(period_s=60.0 / bpm) for bpm in RATES_BPM]
    optimum = [model_optimum(model, w).as_dict()["optimum_1q_mean_pct"] for w in waveforms]
    limits = [_limits(w) for w in waveforms]
    rows = []
    for warm in (False, True):
        rig = SimulatedRig.load(config_file("sim_rig.yaml"))
        sensor = rig.config.sensor

        def build(m, w, sensor=sensor):
            return make_controller("ilc", m, w, 1000.0, sensor=sensor, ilc=settings)

        keeper = ModelKeepingController(build(model, waveforms[0]), build)
        for bpm, best, results in zip(RATES_BPM, optimum, run_rate_changes(rig, keeper, waveforms,
                                                                            args.periods, warm), strict=True):
            reference_lpm = _reference(waveforms[RATES_BPM.index(bpm)])
            true = [period_error(r.true_flow_lpm, reference_lpm, 1000.0).mean_pct for r in results]
            measured = [r.error.mean_pct for r in results]
            first = next((k for k, e in enumerate(true) if e <= WITHIN * best), None)
            rows.append({"start": "warm" if warm else "cold", "bpm": bpm, "optimum_1q_mean_pct": best,
                         **limits[RATES_BPM.index(bpm)],
                         "first_period_within": first, "true_mean_pct": true, "measured_mean_pct": measured})
    print(f"{'start':>5} {'bpm':>4} {'optimum %':>9} {'true pl.':>8} {'basis':>6} {'within by':>9}  "
          "true / measured mean % per period")
    for row in rows:
        series = " ".join(f"{t:.2f}/{m:.2f}" for t, m in zip(row["true_mean_pct"], row["measured_mean_pct"],
                                                              strict=True))
        within = "-" if row["first_period_within"] is None else str(row["first_period_within"])
        print(f"{row['start']:>5} {row['bpm']:4.0f} {row['optimum_1q_mean_pct']:9.3f} "
              f"{row['true_plant_optimum_1q_mean_pct']:8.3f} {row['ilc_basis_limit_mean_pct']:6.3f} "
              f"{within:>9}  {series}")
    out = ROOT / "bench" / "results" / "warm_start.json"
    result = {"periods": args.periods, "model": args.model, "ratio_prior": args.ratio_prior,
              "settings": known, "model_parameters": model.to_parameters("model."),
              "within_factor": WITHIN, "rows": rows}
    out.write_text(json.dumps(result, indent=1))
    print(f"wrote {out}")
    return 0


def _limits(waveform: FourierWaveform) -> dict[str, float]:
    """On the rig's true plant (noise off): the constrained optimum (4 ms grid, the benchmark's
    yardstick), and the least error within the ILC's table basis (its lifted model's own
    optimisation, run to convergence), flow in the loop."""
    rig = SimulatedRig.load(config_file("sim_rig.yaml"))
    quiet = SimulatedRig(rig.plant, replace(rig.config, noise_rms_lpm=0.0))
    controller = make_controller("ilc", rig.plant, waveform, 1000.0, sensor=rig.config.sensor)
    reference = _reference(waveform)
    best = controller.lifted.flow(controller.lifted.optimise(reference, controller.coefficients, 60, 1e-8))
    return {"true_plant_optimum_1q_mean_pct": constrained_optimum(quiet, waveform).error.mean_pct,
            "ilc_basis_limit_mean_pct": period_error(best, reference, 1000.0).mean_pct}


def _reference(waveform: FourierWaveform) -> np.ndarray:
    return waveform.sample(1000.0)[1]


if __name__ == "__main__":
    raise SystemExit(main())

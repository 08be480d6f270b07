"""Benchmark: the ILC on rigs it has not seen (beyond the issue's +-10 % rigs).

The model is the one identify_rig finds on the default simulated rig; each rig below then
differs from it the way a real loop might: a stiffer or looser pump (dead band), a noisier
sensor, a flowmeter filter set to 40 Hz, pump gain and slow pole 20 % away, another pump map,
a faster gain drift. Printed per rig, one and four quadrants: the measured mean/max error at
periods 3 and 6, the mean over the last 20 periods and their worst max, and the constrained
optimum of that rig (where the reference is out of reach, that is the floor). Writes
bench/results/unseen_rigs.json.

    python -P bench/unseen_rigs.py [--periods 60]
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
from pulsatile_pump.core.closed_loop import error_series, run_closed_loop
from pulsatile_pump.core.control.ilc import IterativeLearningController
from pulsatile_pump.core.control.modes import with_quadrants
from pulsatile_pump.core.control.optimum import constrained_optimum
from pulsatile_pump.core.control.scenarios import mismatched_plant
from pulsatile_pump.core.identification import identify_rig
from pulsatile_pump.core.metrics import period_error
from pulsatile_pump.core.paths import config_file
from pulsatile_pump.core.rig import SimulatedRig
from pulsatile_pump.core.threads import limit_blas_threads
from pulsatile_pump.core.waveform import FourierWaveform

RESULTS = Path(__file__).resolve().parent / "results"


def unseen_rigs(base: SimulatedRig) -> dict[str, tuple]:
    """name -> (plant, rig config), each away from the rig the model was identified on."""
    plant, config = base.plant, base.config
    nonlinearity = plant.nonlinearity
    return {
        "default": (plant, config),
        "dead band 0.03": (plant, replace(config, dead_band_duty=0.03)),
        "no dead band": (plant, replace(config, dead_band_duty=0.0)),
        "noise 0.02 l/min": (plant, replace(config, noise_rms_lpm=0.02)),
        "sensor 40 Hz": (plant, replace(config, sensor_cutoff_hz=40.0)),
        "gain -20 %": (mismatched_plant(plant, 1.0, 0.8), config),
        "gain +20 %": (mismatched_plant(plant, 1.0, 1.2), config),
        "slow pole -20 %": (mismatched_plant(plant, 0.8, 1.0), config),
        "slow pole +20 %": (mismatched_plant(plant, 1.2, 1.0), config),
        "map p1 0.5": (replace(plant, nonlinearity=replace(nonlinearity, p1_lpm=0.5)), config),
        "drift +20 %, 60 s": (
            plant, replace(config, gain_drift_fraction=0.2, gain_drift_time_constant_s=60.0)
        ),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--periods", type=int, default=60)
    args = parser.parse_args()
    print(limit_blas_threads(1), "(as the supervisor node does)")
    waveform = FourierWaveform.from_yaml(config_file("waveforms", "fistula_paper.yaml"))
    base = SimulatedRig.load(config_file("sim_rig.yaml"))
    model = identify_rig(SimulatedRig.load(config_file("sim_rig.yaml"))).model
    print(f"model from identify_rig on the default rig; its dead band (zero-flow duty) "
          f"{model.zero_flow_duty:.4f}")
    report: dict = {"periods": args.periods, "runs": {}}
    print(f"\n{'rig':<18} {'q':>1} {'p3':>11} {'p6':>11} {'last 20: mean':>13} {'worst max':>9} "
          f"{'optimum':>11}")
    for quadrants in (1, 4):
        for name, (plant, config) in unseen_rigs(base).items():
            rig_plant = with_quadrants(plant, quadrants)
            optimum = constrained_optimum(SimulatedRig(rig_plant, config), waveform, spacing_s=0.01)
            controller = IterativeLearningController(with_quadrants(model, quadrants), waveform,
                                                     sensor=config.sensor)
            results = run_closed_loop(SimulatedRig(rig_plant, config), controller, args.periods)
            mean, peak = error_series(results)
            true_mean = np.array([period_error(r.true_flow_lpm, controller.reference_lpm, 1000.0).mean_pct
                                  for r in results])
            tail = slice(-20, None)
            duty = np.concatenate([r.commanded_duty for r in results])
            report["runs"][f"{name}/q{quadrants}"] = {
                "mean_pct": mean.round(4).tolist(), "max_pct": peak.round(4).tolist(),
                "optimum": (optimum.error.mean_pct, optimum.error.max_pct),
                "duty_range": (float(duty.min()), float(duty.max())),
                "changes_detected": controller.state()["changes_detected"],
                "model_mismatch": controller.state()["model_mismatch"],
                "true_flow_mean_pct": true_mean.round(4).tolist(),
            }
            print(f"{name:<18} {quadrants:>1} {mean[3]:5.2f}/{peak[3]:<5.2f} {mean[6]:5.2f}/{peak[6]:<5.2f} "
                  f"{mean[tail].mean():13.3f} (true {true_mean[tail].mean():.3f}) {peak[tail].max():9.2f} "
                  f"{optimum.error.mean_pct:5.2f}/{optimum.error.max_pct:<5.2f}")
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "unseen_rigs.json").write_text(json.dumps(report, indent=1))
    print(f"results in {RESULTS / 'unseen_rigs.json'}")


if __name__ == "__main__":
    main()

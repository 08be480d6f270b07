"""The update's time per period with model refinement on and off (issue 12: < 10 ms at the 99th percentile).

The ILC (ModelKeepingController, as the supervisor runs it) given the paper model on the
default rig with the pump gain x0.8 (refined models get adopted; with the resonance x1.1 too
the ILC diverges with delay_periods 1, refinement or not: docs/control.md),
`--periods` periods through the core's closed loop with delay_periods 1 (a rig that does not
wait for the update). Each update's wall time is taken around `update()`:
  off      model_refinement.enabled false;
  worker   on, the test and the rebuild in the worker process, taken in when done (what the
           supervisor does when ilc.update_delay_periods is not 0);
  inline   on, the test and the rebuild inside the update (the supervisor before: an
           adoption's rebuild in the update).
Per mode: update ms p50 / p99 / max (wall) and the update thread's CPU p50 / p99, the keeper's
share of it (the update less the ILC's own learning step: submitting, taking a result in, the
warm start at a swap), the adoptions (test period -> swap period), the error of the last five
periods, flow in the loop (true) and measured. Without --realtime the periods follow each other
as fast as the simulation goes (the worker has a few ms per period, so a swap comes many
periods after its test); with it each period lasts its 0.8 s, as on a rig.

    nice -n 10 python -P bench/refinement_timing.py [--periods 60] [--realtime]

Writes bench/results/refinement_timing.json.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src" / "pulsatile_pump"))

from pulsatile_pump.core.closed_loop import run_closed_loop  # noqa: E402
from pulsatile_pump.core.control.ilc import IlcSettings  # noqa: E402
from pulsatile_pump.core.control.model_keeper import ModelKeepingController  # noqa: E402
from pulsatile_pump.core.control.model_refinement import moved_model  # noqa: E402
from pulsatile_pump.core.control.refinement_worker import IlcBuilder, InlineRunner, ProcessRunner  # noqa: E402
from pulsatile_pump.core.metrics import period_error  # noqa: E402
from pulsatile_pump.core.model import PumpModel  # noqa: E402
from pulsatile_pump.core.paths import config_file  # noqa: E402
from pulsatile_pump.core.rig import SimulatedRig  # noqa: E402
from pulsatile_pump.core.threads import limit_blas_threads  # noqa: E402
from pulsatile_pump.core.waveform import FourierWaveform  # noqa: E402

DELAY = 1
WORKER_NICENESS = 10  # what the supervisor gives it when no update waits for it
GAIN, RESONANCE = 0.8, 1.0  # the rig against the paper model it is given (see docs/control.md)
MODES = ("off", "worker", "inline")


class Timed:
    """The controller with each update's wall time and the CPU time of its thread kept (ms): the
    wall time holds what the other processes of a loaded machine take of the cores meanwhile,
    the CPU time what the update itself costs."""

    def __init__(self, controller: ModelKeepingController):
        self.controller = controller
        self.update_ms: list[float] = []
        self.keeper_ms: list[float] = []
        self.update_cpu_ms: list[float] = []

    def __getattr__(self, name: str):
        return getattr(self.controller, name)

    def update(self, measured_lpm: np.ndarray) -> np.ndarray:
        began, began_cpu = time.perf_counter(), time.thread_time()
        table = self.controller.update(measured_lpm)
        self.update_ms.append(1e3 * (time.perf_counter() - began))
        self.update_cpu_ms.append(1e3 * (time.thread_time() - began_cpu))
        # the ILC's own learning step (ilc.last_update_s; the swapped-in one's after a swap):
        # the rest is the keeper's (submitting, taking a result in, the warm start)
        self.keeper_ms.append(self.update_ms[-1] - 1e3 * self.controller.inner.last_update_s)
        return table


def run(mode: str, periods: int, runner: ProcessRunner, realtime: bool) -> dict:
    default = SimulatedRig.load(config_file("sim_rig.yaml"))
    rig = SimulatedRig(moved_model(default.plant, np.log([GAIN, 1.0, RESONANCE, 1.0])), default.config)
    waveform = FourierWaveform.from_yaml(config_file("waveforms", "fistula_paper.yaml"))
    build = IlcBuilder(1000.0, IlcSettings(update_delay_periods=DELAY), rig.config.sensor)
    keeper = ModelKeepingController(build(PumpModel.load(config_file("model.yaml")), waveform), build,
                                    refining=mode != "off", waits=mode == "inline",
                                    runner=runner if mode == "worker" else InlineRunner())
    timed = Timed(keeper)
    clock = [time.monotonic()]

    def pace(_result) -> None:  # --realtime: each period takes its length on the wall clock
        clock[0] += waveform.period_s
        time.sleep(max(0.0, clock[0] - time.monotonic()))

    results = run_closed_loop(rig, timed, periods, delay_periods=DELAY, on_period=pace if realtime else None)
    reference = waveform.sample(1000.0)[1]
    update = np.asarray(timed.update_ms)
    return {
        "mode": mode, "update_ms_p50": float(np.percentile(update, 50)),
        "update_ms_p99": float(np.percentile(update, 99)), "update_ms_max": float(update.max()),
        "keeper_ms_p99": float(np.percentile(timed.keeper_ms, 99)),
        "keeper_ms_max": float(max(timed.keeper_ms)),
        "update_cpu_ms_p50": float(np.percentile(timed.update_cpu_ms, 50)),
        "update_cpu_ms_p99": float(np.percentile(timed.update_cpu_ms, 99)),
        "adoptions": [(h["tested_after_period"], h["period"]) for h in keeper.history], "tests": keeper.tests,
        "error": keeper.last_error,
        "true_mean_pct_last5": [period_error(r.true_flow_lpm, reference, 1000.0).mean_pct
                                for r in results[-5:]],
        "measured_mean_pct_last5": [r.error.mean_pct for r in results[-5:]], "update_ms": update.tolist(),
        "keeper_ms": timed.keeper_ms, "update_cpu_ms": timed.update_cpu_ms,
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--periods", type=int, default=60)
    parser.add_argument("--realtime", action="store_true", help="pace each period to its length (0.8 s)")
    args = parser.parse_args()
    limit_blas_threads(1)
    runner = ProcessRunner(niceness=WORKER_NICENESS)
    try:
        while not runner.ready():
            time.sleep(0.05)
        rows = [run(mode, args.periods, runner, args.realtime) for mode in MODES]
    finally:
        runner.close()
    print(f"{'mode':>7} {'p50 ms':>7} {'p99 ms':>7} {'max ms':>7} {'CPU p50/p99':>12} "
          f"{'keeper p99/max':>14}  adoptions (test -> swap)  last 5 periods true / measured mean %")
    for row in rows:
        series = " ".join(f"{t:.2f}/{m:.2f}" for t, m in zip(row["true_mean_pct_last5"],
                                                              row["measured_mean_pct_last5"], strict=True))
        print(f"{row['mode']:>7} {row['update_ms_p50']:7.2f} {row['update_ms_p99']:7.2f} "
              f"{row['update_ms_max']:7.1f} {row['update_cpu_ms_p50']:5.2f}/{row['update_cpu_ms_p99']:<6.2f} "
              f"{row['keeper_ms_p99']:6.2f}/{row['keeper_ms_max']:<7.1f}"
              f"  {row['adoptions']!s:<24}  {series}")
    out = ROOT / "bench" / "results" / "refinement_timing.json"
    result = {"periods": args.periods, "realtime": args.realtime, "gain": GAIN, "resonance": RESONANCE,
              "delay_periods": DELAY, "rows": rows}
    out.write_text(json.dumps(result, indent=1))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

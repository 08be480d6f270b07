"""Closed-loop runner of the core: plays periods against the simulated rig.

Period k plays the table the controller produced after period k-1, as the node graph does
(the update takes effect at the next period boundary); period 0 plays `controller.table()`
from the rig's current state. Everything is deterministic (seeded rig, no clocks in the
numbers), so the graph must give the same numbers; only the update timings vary.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from .errors import PumpConfigError
from .metrics import PeriodError, period_error
from .rig import SimulatedRig


class PeriodicController(Protocol):
    """A controller that produces one duty table per period from the last measured one.

    Required: name, reference_lpm (l/min, one value per table sample), rate_hz (table
    rate), table() -> duty fractions for the next period, update(measured_lpm) -> the table
    to play next. Controllers of the core also offer `offset_duty` (the run-to-run offset c,
    or the learned mean change) and `state()` (a plain dict for status topics).
    """

    name: str
    reference_lpm: np.ndarray
    rate_hz: float

    def table(self) -> np.ndarray: ...

    def update(self, measured_lpm: np.ndarray) -> np.ndarray: ...


@dataclass(frozen=True)
class PeriodResult:
    """One played period: its input, output and the paper's error."""

    index: int
    start_time_s: float
    duty: np.ndarray  # duty as the firmware applied it (limits, quantisation)
    flow_lpm: np.ndarray  # measured (sensor) flow
    error: PeriodError
    commanded_duty: np.ndarray | None = None  # the table as the controller produced it
    true_flow_lpm: np.ndarray | None = None  # flow before the sensor (benchmarks)
    update_wall_s: float = 0.0  # time the controller's update took after this period
    update_cpu_s: float = 0.0  # its CPU time (thread), less sensitive to a loaded machine


def run_closed_loop(
    rig: SimulatedRig,
    controller: PeriodicController,
    periods: int,
    warmup_periods: int = 0,
    on_period: Callable[[PeriodResult], None] | None = None,
    delay_periods: int = 0,
) -> list[PeriodResult]:
    """Play `periods` periods (after `warmup_periods` not reported), updating after each.

    delay_periods D: the table an update returns after period k is played from period
    k + 1 + D, and until then the rig repeats the table it has. 0 is the lockstep graph (the
    rig waits at the boundary for the update); 1 is a rig that does not wait (realtime
    sim_pump, the Arduino): period k's last samples arrive after its end, so its update
    lands at the boundary after next.
    """
    if abs(rig.config.sample_rate_hz - controller.rate_hz) > 1e-9:
        raise PumpConfigError(
            "rig.sample_rate_hz",
            rig.config.sample_rate_hz,
            f"the controller's table rate {controller.rate_hz} Hz",
        )
    if int(periods) != periods or periods < 0 or int(warmup_periods) != warmup_periods or warmup_periods < 0:
        raise PumpConfigError("periods", (periods, warmup_periods), "integers >= 0")
    if int(delay_periods) != delay_periods or not 0 <= delay_periods <= 3:
        raise PumpConfigError("delay_periods", delay_periods, "an integer 0..3")
    model = getattr(controller, "model", None)
    if model is not None and model.actuator.duty_min < rig.plant.actuator.duty_min:
        # a four-quadrant controller on a one-quadrant pump would learn with limits it does not have
        raise PumpConfigError(
            "actuator.duty_min",
            model.actuator.duty_min,
            f">= the rig's {rig.plant.actuator.duty_min} ({rig.plant.actuator.quadrants} quadrant"
            f"{'s' if rig.plant.actuator.quadrants > 1 else ''}): drive both with the same quadrants",
        )
    results: list[PeriodResult] = []
    table = np.asarray(controller.table(), dtype=float)
    on_the_way: list[np.ndarray] = [table] * int(delay_periods)  # updates not landed yet
    for index in range(warmup_periods + periods):
        start = rig.time_s
        block = rig.run(table)
        error = period_error(block.flow_lpm, controller.reference_lpm, controller.rate_hz)
        wall, cpu = time.perf_counter(), time.thread_time()
        next_table = np.asarray(controller.update(block.flow_lpm), dtype=float)
        wall, cpu = time.perf_counter() - wall, time.thread_time() - cpu
        if index >= warmup_periods:
            result = PeriodResult(
                index, start, block.duty_applied, block.flow_lpm, error, table, block.true_flow_lpm, wall, cpu
            )
            results.append(result)
            if on_period is not None:
                on_period(result)
        on_the_way.append(next_table)
        table = on_the_way.pop(0)
    return results


def error_series(results: list[PeriodResult]) -> tuple[np.ndarray, np.ndarray]:
    """(mean %, max %) per period."""
    return (
        np.array([r.error.mean_pct for r in results]),
        np.array([r.error.max_pct for r in results]),
    )


def own_error_series(
    results: list[PeriodResult], quiet_rig: SimulatedRig, reference_lpm: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(mean %, max %) per period of the controller's own error, the sensor noise taken out.

    The applied duty of every period is replayed, in order, through `quiet_rig`: a fresh copy
    of the rig the results came from with its sensor noise off (same plant, sensor filter,
    dead band and drift). Its measured flow is what the rig's sensor showed minus its noise,
    so the error separates what the controller leaves from what the measurement adds.
    """
    rate = quiet_rig.config.sample_rate_hz
    errors = [period_error(quiet_rig.run(r.duty).flow_lpm, reference_lpm, rate) for r in results]
    return np.array([e.mean_pct for e in errors]), np.array([e.max_pct for e in errors])


def error_table(results: list[PeriodResult]) -> str:
    """Per-period error table in the paper's terms (text)."""
    lines = [f"{'period':>6} {'mean %':>8} {'max %':>8} {'t_max s':>8} {'mean Q err l/min':>17}"]
    for r in results:
        e = r.error
        lines.append(
            f"{r.index:>6d} {e.mean_pct:8.2f} {e.max_pct:8.2f} {e.t_max_s:8.3f} {e.mean_flow_error_lpm:17.4f}"
        )
    return "\n".join(lines)

"""The model test and the refined controller's build, off the update path.

What an adoption costs (2 shared cores): the likelihood-ratio test (`refine_model`) 20-40 ms,
the ILC on the refined model 0.3-2 s (its lifted matrices, the opening optimisation, the
noise gains). A rig that does not wait for the update has 0.8 s per period and the update
must stay under 10 ms, so neither can be in it. They run as a `RefinementJob`: a snapshot of
what the test needs (the law's ratios and variances at the harmonics it learns, the learned
table's virtual flow and the period's mean flow), tested and, when adopted, built elsewhere;
the controller keeps learning on the old model meanwhile and the result is taken in at a
period boundary (`ModelKeepingController`, model_keeper.py, states when).

Where it runs:
  `InlineRunner`   in the caller, at once (the core's closed loop: nothing runs beside it).
  `ProcessRunner`  in one worker process (spawned: no fork of a process with DDS threads),
                   started with the runner and warmed up (numpy, scipy, the core imported), so
                   the first job does not pay for the start. A thread does not do: the build is
                   mostly Python holding the GIL, and an update beside it took 30-39 ms at the
                   99th percentile instead of 8.5 ms (measured here, any switch interval). The
                   built controller comes back pickled (1.5 MB, 0.5 ms to load).
Both give the very same numbers (the same code on the same inputs, one BLAS thread each).
"""

from __future__ import annotations

import os
import threading
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from multiprocessing import get_context
from typing import Any

import numpy as np

from ..errors import PumpConfigError, require_range
from ..model import PumpModel
from ..sensor import SensorDynamics
from ..waveform import FourierWaveform
from .ilc import IlcSettings, IterativeLearningController
from .model_refinement import Refinement, RefinementSettings, mean_gain_factor, refine_model


@dataclass(frozen=True)
class IlcBuilder:
    """Builds the ILC on (model, waveform) with the running one's rate, settings and sensor
    (a plain object, not a closure: it goes to the worker with the job)."""

    rate_hz: float
    settings: IlcSettings
    sensor: SensorDynamics | None = None

    @classmethod
    def like(cls, controller: IterativeLearningController) -> IlcBuilder:
        return cls(controller.rate_hz, controller.settings, controller.sensor)

    def __call__(self, model: PumpModel, waveform: FourierWaveform) -> IterativeLearningController:
        return IterativeLearningController(model, waveform, self.rate_hz, self.settings, self.sensor)


@dataclass(frozen=True)
class RefinementJob:
    """What one test of the model needs, copied at a period boundary (see module doc)."""

    model: PumpModel
    waveform: FourierWaveform
    frequency_hz: np.ndarray  # the harmonics the learning excites
    ratio: np.ndarray  # the law's rig/model ratio estimates there
    ratio_variance: np.ndarray
    virtual_counts: np.ndarray  # the learned table's periodic virtual flow on the model
    mean_flow_lpm: float  # the period's measured mean flow
    settings: RefinementSettings
    build: Any  # (model, waveform) -> controller; picklable for a ProcessRunner

    def run(self) -> tuple[Refinement, IterativeLearningController | None]:
        """The test and, when it adopts, the controller on the refined model (else None)."""
        try:
            gain = mean_gain_factor(self.model, self.virtual_counts, self.mean_flow_lpm)
        except PumpConfigError:
            gain = None
        refinement = refine_model(self.model, self.frequency_hz, self.ratio, self.ratio_variance,
                                  self.settings, gain_factor=gain)
        if not refinement.adopted:
            return refinement, None
        name = self.model.name if self.model.name.endswith("refined") else f"{self.model.name} refined"
        refined = PumpModel(refinement.model.numerator, refinement.model.denominator,
                            refinement.model.nonlinearity, refinement.model.actuator,
                            refinement.model.input_full_scale_counts, name)
        return refinement, self.build(refined, self.waveform)


def _run(job: RefinementJob) -> tuple[Refinement, IterativeLearningController | None]:
    return job.run()


class InlineRunner:
    """Runs each job in the caller, at once (always ready)."""

    def submit(self, job: RefinementJob) -> Future:
        future: Future = Future()
        try:
            future.set_result(job.run())
        except Exception as exc:  # reported where the result is taken, as a worker's would be
            future.set_exception(exc)
        return future

    def ready(self) -> bool:
        return True

    def close(self) -> None:
        pass


def _worker_start(parent_pid: int, niceness: int) -> None:
    """In the worker: one BLAS thread (the same numbers as the caller's), its niceness, Ctrl-C
    left to the parent (it stops the worker), and an exit when the parent is gone (SIGKILLed)."""
    import signal
    import time

    from ..threads import limit_blas_threads

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    limit_blas_threads(1)
    if niceness:
        os.nice(niceness)

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(1.0)
        os._exit(0)

    threading.Thread(target=watch, name="parent_watch", daemon=True).start()


def _warm_up() -> bool:
    from . import ilc, model_refinement  # noqa: F401  (imported: the first job runs at once)

    return True


class ProcessRunner:
    """Runs jobs one at a time in a spawned worker process (see module doc). A worker that died
    (killed, out of memory) fails its job and is started again for the next one.

    niceness: added to the worker's (0..19). Where no update waits for the worker, 10 leaves
    the CPU to the update path on a loaded machine (the update's p99 with a job running beside
    it: bench/refinement_timing.py); where the update waits for it (lockstep), 0.
    """

    def __init__(self, niceness: int = 0) -> None:
        self.niceness = int(require_range("niceness", niceness, 0, 19))
        self._start()

    def _start(self) -> None:
        self._pool = ProcessPoolExecutor(max_workers=1, mp_context=get_context("spawn"),
                                         initializer=_worker_start, initargs=(os.getpid(), self.niceness))
        self._warm = self._pool.submit(_warm_up)

    def submit(self, job: RefinementJob) -> Future:
        try:
            return self._pool.submit(_run, job)
        except BrokenProcessPool as exc:
            self._pool.shutdown(wait=False, cancel_futures=True)
            self._start()
            failed: Future = Future()
            failed.set_exception(exc)
            return failed

    def ready(self) -> bool:
        """The worker has started and imported the core (a job now runs at once)."""
        return self._warm.done() and self._warm.exception() is None

    def close(self) -> None:
        self._pool.shutdown(wait=False, cancel_futures=True)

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
                   started with the runner (numpy, scipy, the core imported before it says it
                   is up), fed over a pipe. A thread does not do: the build is mostly Python
                   holding the GIL, and an update beside it took 30-39 ms at the 99th
                   percentile instead of 8.5 ms (measured here, any switch interval). The
                   built controller comes back pickled (1.5 MB, 0.5 ms to load).
Both give the very same numbers (the same code on the same inputs, one BLAS thread each).
"""

from __future__ import annotations

import os
import threading
from collections import deque
from concurrent.futures import Future
from dataclasses import dataclass
from multiprocessing import get_context
from multiprocessing.connection import Connection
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


def _serve(connection: Connection, parent_pid: int, niceness: int) -> None:
    """The worker: one BLAS thread (the same numbers as the caller's), its niceness, Ctrl-C left
    to the parent (it stops the worker), an exit when the parent is gone (SIGKILLed too); then
    jobs in, (ok, result or exception) out, until the pipe closes."""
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
    try:
        connection.send((True, "ready"))  # imported: a job runs at once from now on
    except OSError:
        return  # the caller stopped (and closed the pipe) while this worker was starting
    while True:
        try:
            job = connection.recv()
        except (EOFError, OSError):
            return  # the caller closed the pipe: stop
        try:
            outcome = (True, job.run())
        except Exception as exc:  # sent back: the caller reports it and keeps its model
            outcome = (False, exc)
        try:
            connection.send(outcome)
        except OSError:
            return  # closed while the job ran


class ProcessRunner:
    """Runs jobs one at a time in a spawned worker process (see module doc), over a pipe: the
    job is pickled by the caller as it is sent and the result read when the caller takes it
    in, so no helper thread of the caller's process takes the GIL from the update
    (concurrent.futures' process pool has two: submitting took 3.6-7.7 ms in 5 of 10 tries).
    A worker that died (killed, out of memory) fails its job and is started again.

    niceness: added to the worker's (0..19). Where no update waits for the worker, 10 leaves
    the CPU to the update path on a loaded machine; where the update waits for it (lockstep), 0.
    """

    def __init__(self, niceness: int = 0) -> None:
        self.niceness = int(require_range("niceness", niceness, 0, 19))
        self._start()

    def _start(self) -> None:
        context = get_context("spawn")
        self._connection, child = context.Pipe()
        self._process = context.Process(target=_serve, args=(child, os.getpid(), self.niceness),
                                        name="model_refinement", daemon=True)
        self._process.start()
        child.close()
        self._ready = False
        self._waiting: deque[_Pending] = deque()  # sent, not answered yet, oldest first

    def _poll(self) -> bool:
        try:
            return self._connection.poll()
        except (EOFError, OSError):
            return True  # gone: the read says so

    def _read(self) -> tuple[bool, Any]:
        try:
            return self._connection.recv()
        except (EOFError, OSError) as exc:
            return self._died(exc)

    def _died(self, exc: BaseException) -> tuple[bool, Any]:
        failure = (False, RuntimeError(f"the model refinement worker died ({exc!r}); started again"))
        for pending in self._waiting:  # their jobs are gone with it
            pending.outcome = failure
        self.close()
        self._start()
        return failure

    def fill(self, pending: _Pending, block: bool) -> None:
        """Read the worker's answers, in the order the jobs went out, until pending has its own
        (or, not blocking, while there are any): a job given up by the caller still takes its
        answer off the pipe. The worker's first message only says it is up."""
        while pending.outcome is None:
            if not (block or self._poll()):
                return
            message = self._read()
            if not self._ready and message[0]:
                self._ready = True
                continue
            if self._waiting:
                self._waiting.popleft().outcome = message

    def ready(self) -> bool:
        """The worker has started and imported the core (a job now runs at once)."""
        if not self._ready and self._poll() and self._read()[0]:  # its first message: it is up
            self._ready = True
        return self._ready

    def submit(self, job: RefinementJob) -> _Pending:
        """Send the job (a worker still starting reads it once it is up)."""
        pending = _Pending(self)
        self._waiting.append(pending)
        try:
            self._connection.send(job)
        except (EOFError, OSError) as exc:
            self._died(exc)
        return pending

    def close(self) -> None:
        """Stop the worker (the pipe closed, it ends; killed if it does not within 1 s)."""
        self._connection.close()
        self._process.join(timeout=1.0)
        if self._process.is_alive():
            self._process.kill()
            self._process.join(timeout=1.0)


class _Pending:
    """The outcome of the job in the worker, with a Future's done() and result()."""

    def __init__(self, runner: ProcessRunner, outcome: tuple[bool, Any] | None = None):
        self.runner = runner
        self.outcome = outcome

    def done(self) -> bool:
        self.runner.fill(self, block=False)
        return self.outcome is not None

    def result(self) -> Any:
        self.runner.fill(self, block=True)
        ok, value = self.outcome
        if not ok:
            raise value
        return value

"""The ILC with its model kept current, and warm starts that keep what was learned of the plant.

`ModelKeepingController` wraps an IterativeLearningController. After every learned period it
tests the model against the law's rig/model ratios (model_refinement.refine_model: a stated
model, a likelihood-ratio test); when the rig differs significantly the ILC is rebuilt on the
refined model and everything learned is moved over (`warm_start`), so the learning continues
on the model of the rig as it is now and `history` says what changed at which period.

The test and the rebuild run off the update (refinement_worker.py: a job, one at a time) and
the old controller learns on meanwhile. The swap rule: a job submitted after period k's update
is taken in at the update of a later period j, after the old controller has learned j; the
rebuilt controller is warm-started from the old one *as it is then* (its plant state, table
and law after period j, the ratios learned in between re-referenced to the new model with the
rest), so nothing learned while the build ran is lost; its first table goes out as period j's
update. Which j: `waits` True (a rig that waits for the update: lockstep, the core's closed
loop) j = k + 1, the update waiting for the job if it is not done: deterministic, the same
periods whatever the machine's speed; `waits` False (a rig that does not wait) the first
update after the job is done: no update ever waits. While a job runs no other is submitted.

`retarget(fresh)` is a run-time change of heart rate, waveform or model: the fresh controller
(built from rest, knowing nothing) gets
  - the plant state the rig will be in when its first table lands (the old model's state,
    mapped into the new model's coordinates by matching its free response: what the past
    does to the coming period is the same whatever the state space realisation);
  - with the same waveform: the learned table and the whole learning law, its rig/model
    ratios re-referenced to the new model (g' = g P_old / P_new: the same knowledge of the rig);
  - with another waveform (other harmonics): not the old table, but the prior of the
    rig/model ratio at the new harmonics from the refined model's parameter covariance
    (Refinement.ratio_variance), in place of the wide prior from the settings' stated errors,
    so the first steps at the new rate are as large as what is known of the plant allows.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from ..model import PumpModel
from ..waveform import FourierWaveform
from .ilc import IterativeLearningController
from .model_refinement import Refinement, RefinementSettings, rereferenced_ratio
from .refinement_worker import InlineRunner, RefinementJob

RATIO_VARIANCE_FLOOR = 1e-4  # (1 % rms): the model's structure is never known better than this

Builder = Callable[[PumpModel, FourierWaveform], IterativeLearningController]


def _harmonics_hz(controller: IterativeLearningController) -> np.ndarray:
    """Frequencies of the law's harmonics (the virtual flow's rfft bins over one period), Hz."""
    return np.arange(controller.law.bins) / controller.waveform.period_s


def _same_waveform(old: IterativeLearningController, new: IterativeLearningController) -> bool:
    return (old.reference_lpm.shape == new.reference_lpm.shape
            and np.array_equal(old.reference_lpm, new.reference_lpm)
            and old.lifted.size == new.lifted.size and old.rate_hz == new.rate_hz)


def _same_plant(a: PumpModel, b: PumpModel) -> bool:
    return a.numerator == b.numerator and a.denominator == b.denominator


def periodic_state(controller: IterativeLearningController, duty: np.ndarray) -> np.ndarray:
    """The plant's state at each boundary of `duty` played periodically, in the controller's
    coordinates (its lifted model: one period's transition and input matrices), the PWM's
    rounding and the dead band taken as the ILC takes them."""
    lifted = controller.lifted
    eye = np.eye(lifted.period_transition.shape[0])
    played = controller.model.actuator.quantise(duty)
    return np.linalg.solve(eye - lifted.period_transition, lifted.next_state(np.zeros(eye.shape[0]), played))


def transferred_state(old: IterativeLearningController, new: IterativeLearningController,
                      tables_in_flight: int) -> np.ndarray:
    """The plant state at the boundary where new's first table lands, in new's coordinates.

    tables_in_flight: old tables the rig plays before that boundary (0 right after an update
    with the rig waiting for it; 1 for a change during a period: the table being played).
    Same plant: the old model's state, played on through the tables in flight (exact, the
    realisation is the same). Another plant: the old state means nothing to it, so the rig is
    taken to be in the periodic state of the last old table, on the new model (a model change
    is adopted once learning has settled; mapping the old state by its free response instead
    cost 2.5 % in the next period when the true plant was adopted).
    """
    tables = list(old._committed)
    if not _same_plant(old.model, new.model):
        latest = tables[max(tables_in_flight - 1, 0)] if tables else old.coefficients
        return periodic_state(new, old._duty_of(latest))
    state = old.start_state
    for coefficients in tables[:tables_in_flight]:
        state = old.lifted.next_state(state, old.model.actuator.quantise(old._duty_of(coefficients)))
    return state


def warm_start(
    old: IterativeLearningController,
    new: IterativeLearningController,
    refinement: Refinement | None = None,
    tables_in_flight: int = 1,
) -> IterativeLearningController:
    """new, carrying what old learned of the plant (see module doc). Returns new.

    With the same waveform the tables in flight are old's, in the same basis: new keeps them as
    what the rig plays first (its state at the start of the next period measured, its table the
    one after them, as the ILC's own queue has it). A rig that does not wait (D = 1) played the
    fresh controller's opening table once after every warm start before (2.3 % after a
    refinement's swap at 0.8 % otherwise, bench/refinement_timing.py --realtime). With another
    waveform the old tables are of another length: the state is taken after them.
    """
    same = _same_waveform(old, new)
    in_flight = list(old._committed)[:tables_in_flight] if same else []
    new.start_state = transferred_state(old, new, 0 if same else tables_in_flight)
    new.carry_sensor_history(old)
    new.periods_seen = max(new.periods_seen, new.settings.skip_periods)  # not from rest: learn at once
    if same:
        law = old.law
        f = _harmonics_hz(old)
        law.ratio, law.ratio_variance = rereferenced_ratio(old.model, new.model, f, law.ratio,
                                                           law.ratio_variance)
        _, law.ratio_prior_variance = rereferenced_ratio(old.model, new.model, f, law.ratio,
                                                         law.ratio_prior_variance)
        # the x-steps of the same coefficients on the new model
        law.rescale_steps(new.model.frequency_response(f) / old.model.frequency_response(f))
        new.law = law
        new.coefficients = old.coefficients.copy()
        new.initial_mean_duty = old.initial_mean_duty
        new.periods_learned = old.periods_learned
    elif refinement is not None:
        known = np.maximum(refinement.ratio_variance(_harmonics_hz(new)), RATIO_VARIANCE_FLOOR)
        prior = np.minimum(new.law.ratio_prior_variance, known)
        new.law.ratio_prior_variance = prior
        new.law.ratio_variance = prior.copy()
    if same or new.settings.update_delay_periods == 0:
        # the tables in flight, then the learned table plus the correction from the state it meets
        new._committed.clear()
        new._committed.extend(in_flight)
        new._commit_next()
    return new


class ModelKeepingController:
    """An ILC whose model is refined from its own data and kept across run-time changes.

    runner: where the test and the rebuild run (refinement_worker: InlineRunner by default,
    ProcessRunner in the supervisor); waits: when a result is taken in (module doc).
    """

    name = "ilc"

    def __init__(self, controller: IterativeLearningController, build: Builder,
                 settings: RefinementSettings | None = None, refining: bool = True,
                 runner: Any = None, waits: bool = True):
        self.inner = controller
        self.refining = refining  # test and adopt refined models after each update
        self.build = build
        self.settings = settings or RefinementSettings()
        self.runner = runner or InlineRunner()
        self.waits = waits
        self.last_refinement: Refinement | None = None
        self.last_error = ""
        self.history: list[dict[str, Any]] = []  # adoptions: period, what changed
        self.periods = 0
        self.tests = 0  # results taken in
        self._job: tuple[Any, IterativeLearningController, int] | None = None  # future, tested, period

    # -- the PeriodicController protocol, passed through ----------------------------------

    def __getattr__(self, name: str) -> Any:
        """model, waveform, reference_lpm, rate_hz, offset_duty, ...: the ILC's current ones."""
        if name == "inner":  # not set yet (construction, copying): no recursion
            raise AttributeError(name)
        return getattr(self.inner, name)

    def table(self) -> np.ndarray:
        return self.inner.table()

    def period_not_learned(self) -> np.ndarray:
        return self.inner.period_not_learned()

    def update(self, measured_lpm: np.ndarray) -> np.ndarray:
        """The ILC's update; then the last test's result taken in (a swap when it adopted) and
        the next test submitted (module doc)."""
        learning = self.inner
        table = learning.update(measured_lpm)
        self.last_measured_lpm = np.asarray(measured_lpm, dtype=float)
        self.periods += 1
        if not self.refining:
            self._job = None
        else:
            self._take_result()
            if self._job is None and self.inner.periods_learned > 0:
                self._submit()
        return table if self.inner is learning else self.inner.table()

    # -- the model kept current -----------------------------------------------------------

    def refine(self) -> Refinement:
        """Test the model now and take the result in at once (an adoption swaps here)."""
        waits, self.waits = self.waits, True
        try:
            self._submit()
            self._take_result()
        finally:
            self.waits = waits
        return self.last_refinement

    def job(self) -> RefinementJob:
        """The test of the model on what the law has learned so far (copied: the old controller
        learns on while it runs)."""
        inner = self.inner
        law = inner.law
        harmonics = _harmonics_hz(inner)
        seen = harmonics <= inner.settings.metric_cutoff_hz  # what the learning excites
        return RefinementJob(
            inner.model, inner.waveform, harmonics[seen], law.ratio[seen].copy(),
            law.ratio_variance[seen].copy(),
            inner.lifted.virtual_flow(inner.coefficients),  # the learned table, periodic, on the model
            float(np.mean(self.last_measured_lpm)), self.settings, self.build)

    def pending(self) -> bool:
        """A test (and maybe a build) is running."""
        return self._job is not None

    def _submit(self) -> None:
        runner = self.runner
        if self.waits and not runner.ready():
            runner = InlineRunner()  # the worker is still starting: the same numbers here, now
        self._job = (runner.submit(self.job()), self.inner, self.periods - 1)

    def _take_result(self) -> None:
        if self._job is None:
            return
        future, tested, period = self._job
        if not (self.waits or future.done()):
            return
        self._job = None
        try:
            refinement, fresh = future.result()
        except Exception as exc:  # a worker that died: the learning goes on, the model is kept
            self.last_error = f"model refinement failed: {exc!r}"
            return
        if tested is not self.inner:  # a run-time change replaced the controller meanwhile
            return
        self.tests += 1
        self.last_refinement = refinement
        if fresh is not None:
            delay = int(self.inner.settings.update_delay_periods)
            self.inner = warm_start(self.inner, fresh, refinement, delay)
            self.history.append({"period": self.periods - 1, "tested_after_period": period,
                                 "changes": refinement.changes(), **refinement.as_dict()})

    def retarget(self, fresh: IterativeLearningController, tables_in_flight: int = 1) -> None:
        """A run-time change (heart rate, waveform, model): fresh, warm-started from this one."""
        refinement = self.last_refinement
        if refinement is not None and not _same_plant(fresh.model, self.inner.model):
            refinement = None  # the covariance is of the old model's parameters
        self.inner = warm_start(self.inner, fresh, refinement, tables_in_flight)

    def state(self) -> dict[str, Any]:
        state = dict(self.inner.state())
        state["model_refinements"] = len(self.history)
        state["model_refinement_running"] = int(self.pending())
        if self.last_refinement is not None:
            state["model_refinement"] = self.last_refinement.changes()
        if self.last_error:
            state["model_refinement_error"] = self.last_error
        return state


def run_rate_changes(rig, controller: ModelKeepingController, waveforms: list[FourierWaveform],
                     periods: int, warm: bool = True) -> list[list]:
    """Play `periods` periods of each waveform in turn on one running rig (the core's closed loop).

    The change lands at a period boundary, the rig waiting for it (tables_in_flight 0, as the
    lockstep graph). warm=False is what a rebuild from scratch does: a fresh ILC that takes the
    pump to be at rest and knows nothing of it. Returns the PeriodResults per waveform.
    """
    from ..closed_loop import run_closed_loop

    results = []
    for index, waveform in enumerate(waveforms):
        if index:
            fresh = controller.build(controller.model, waveform)
            if warm:
                controller.retarget(fresh, tables_in_flight=0)
            else:
                controller.inner = fresh
        results.append(run_closed_loop(rig, controller, periods))
    return results

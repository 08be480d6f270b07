"""The model test and the rebuild off the update (core/control/refinement_worker.py) and the
swap rule of ModelKeepingController (model_keeper.py)."""

from __future__ import annotations

import pickle
import threading
import time
from concurrent.futures import Future, ThreadPoolExecutor

import numpy as np
import pytest
from pulsatile_pump.core.closed_loop import run_closed_loop
from pulsatile_pump.core.control.ilc import IlcSettings
from pulsatile_pump.core.control.model_keeper import ModelKeepingController, periodic_state
from pulsatile_pump.core.control.model_refinement import moved_model
from pulsatile_pump.core.control.refinement_worker import (
    IlcBuilder,
    InlineRunner,
    ProcessRunner,
    RefinementJob,
)
from pulsatile_pump.core.model import paper_model
from pulsatile_pump.core.paths import config_file
from pulsatile_pump.core.rig import RigConfig, SimulatedRig
from pulsatile_pump.core.sensor import SensorDynamics
from pulsatile_pump.core.waveform import FourierWaveform

WAVEFORM = FourierWaveform.from_yaml(config_file("waveforms", "fistula_paper.yaml"))
BUILD = IlcBuilder(1000.0, IlcSettings(), SensorDynamics())
SEED = 3


def stepped_rig() -> SimulatedRig:
    """Gain 10 % below and resonance 10 % above the paper model: adopted after a few periods."""
    return SimulatedRig(moved_model(paper_model(), np.log([0.9, 1.0, 1.1, 1.0])), RigConfig(seed=SEED))


def keeper(runner=None, waits: bool = True) -> ModelKeepingController:
    return ModelKeepingController(BUILD(paper_model(), WAVEFORM), BUILD, runner=runner, waits=waits)


def wait_until_ready(runner: ProcessRunner, timeout_s: float = 120.0) -> None:
    """A last guard only: the worker imports numpy, scipy and the core before it is up."""
    deadline = time.monotonic() + timeout_s
    while not runner.ready():
        assert time.monotonic() < deadline, "the worker did not start"
        time.sleep(0.05)


class GatedRunner:
    """Runs each job in a thread that starts only when the test opens the gate: the test decides
    when the worker is done (the job itself is the real one)."""

    def __init__(self) -> None:
        self.gate = threading.Event()
        self.pool = ThreadPoolExecutor(max_workers=1)

    def submit(self, job: RefinementJob) -> Future:
        def gated():
            self.gate.wait()
            return job.run()

        return self.pool.submit(gated)

    def ready(self) -> bool:
        return True

    def close(self) -> None:
        self.gate.set()
        self.pool.shutdown()


def test_a_built_controller_goes_through_pickle_whole():
    controller = BUILD(paper_model(), WAVEFORM)
    copy = pickle.loads(pickle.dumps(controller))
    assert np.array_equal(copy.table(), controller.table())
    frequency = np.array([1.0, 6.0])
    assert np.array_equal(copy.lifted.plant_response(frequency), controller.lifted.plant_response(frequency))


def test_the_lockstep_swap_is_the_same_in_the_worker_and_inline():
    """waits=True: the test of period k is taken in at k + 1 wherever it ran, so a worker
    process gives the very periods the inline runner gives (the graph equals the core)."""
    series, adoptions = [], []
    runner = ProcessRunner()
    try:
        for candidate in (InlineRunner(), runner):
            controller = keeper(candidate)
            series.append([r.error.mean_pct for r in run_closed_loop(stepped_rig(), controller, 8)])
            adoptions.append([(h["tested_after_period"], h["period"]) for h in controller.history])
    finally:
        runner.close()
    assert series[0] == series[1]
    assert adoptions[0] == adoptions[1] and adoptions[0], adoptions
    assert all(period == tested + 1 for tested, period in adoptions[0])


def test_without_waiting_the_learning_goes_on_and_the_swap_carries_it():
    """waits=False: while the test and the rebuild run, every update returns with the old
    controller's next table and learns; once the worker is done the next update swaps, and
    the new controller holds every period learned meanwhile."""
    dry = keeper()  # where the first test adopts, inline (deterministic: the same run below)
    run_closed_loop(stepped_rig(), dry, 8)
    assert dry.history, dry.last_refinement.changes()
    first = dry.history[0]["tested_after_period"]
    controller = keeper()  # inline and waiting up to the period before it
    rig = stepped_rig()
    run_closed_loop(rig, controller, first)
    learned = controller.inner.periods_learned
    runner = GatedRunner()
    controller.runner, controller.waits = runner, False
    try:
        results = run_closed_loop(rig, controller, 4)  # the test of period `first` held meanwhile
        old = controller.inner
        assert controller.pending() and not controller.history and old.periods_learned == learned + 4
        runner.gate.set()
        controller._job[0].result(timeout=120)
        results += run_closed_loop(rig, controller, 1)
    finally:
        runner.close()
    assert controller.history, controller.last_refinement.changes()
    entry = controller.history[0]
    assert (entry["tested_after_period"], entry["period"]) == (first, first + 4)
    new = controller.inner
    assert new is not old and new.model.name == "paper refined"
    assert new.periods_learned == old.periods_learned == learned + 5  # the four meanwhile, and this one
    assert new.law is old.law and np.array_equal(new.coefficients, old.coefficients)
    assert all(r.error.mean_pct < 2.0 for r in results), [r.error.mean_pct for r in results]


def test_a_result_for_a_replaced_controller_is_dropped():
    """A run-time change while the test runs: its result is of the old model, not taken in."""
    runner = GatedRunner()
    controller = keeper(runner, waits=False)
    rig = stepped_rig()
    try:
        run_closed_loop(rig, controller, 3)
        controller.retarget(BUILD(paper_model(), WAVEFORM.scaled(period_s=0.8)), tables_in_flight=0)
        runner.gate.set()
        controller._job[0].result(timeout=60)
        controller.update(controller.reference_lpm)  # takes the finished job in (and drops it)
    finally:
        runner.close()
    assert controller.history == [] and controller.tests == 0


def test_a_worker_that_died_keeps_the_model_and_says_why():
    import os
    import signal

    runner = ProcessRunner()
    try:
        wait_until_ready(runner)
        os.kill(runner._process.pid, signal.SIGKILL)
        runner._process.join(timeout=60)
        controller = keeper(runner)
        run_closed_loop(stepped_rig(), controller, 3)
        assert controller.model.name == "paper" and controller.inner.periods_learned == 2
        assert "worker died" in controller.state()["model_refinement_error"]
        wait_until_ready(runner)  # started again: the next tests run in it
        tests = controller.tests
        run_closed_loop(stepped_rig(), controller, 2)
        assert controller.tests > tests
    finally:
        runner.close()


def test_the_periodic_state_is_the_state_a_periodic_table_returns_to():
    controller = BUILD(paper_model(), WAVEFORM)
    duty = controller.table()
    state = periodic_state(controller, duty)
    played = controller.model.actuator.quantise(duty)
    assert controller.lifted.next_state(state, played) == pytest.approx(state, rel=1e-9, abs=1e-9)


def test_a_warm_start_with_tables_in_flight_changes_nothing():
    """A rig that does not wait (delay 1): the rebuilt ILC on the same model and waveform keeps
    the table in flight and goes on with the very same periods."""
    from pulsatile_pump.core.control.model_keeper import warm_start

    build = IlcBuilder(1000.0, IlcSettings(update_delay_periods=1), SensorDynamics())
    series = []
    for retarget in (False, True):
        rig = SimulatedRig(paper_model(), RigConfig(seed=SEED))
        controller = ModelKeepingController(build(paper_model(), WAVEFORM), build, refining=False)
        results = run_closed_loop(rig, controller, 4, delay_periods=1)
        if retarget:
            controller.inner = warm_start(controller.inner, build(paper_model(), WAVEFORM), None, 1)
        results += run_closed_loop(rig, controller, 3, delay_periods=1)
        series.append([r.error.mean_pct for r in results])
    assert series[0] == series[1]


def test_an_answer_given_up_on_does_not_become_the_next_ones():
    """refining turned off while a job runs: its answer is still read off the pipe, in order,
    so the next job gets its own."""
    runner = ProcessRunner()
    try:
        wait_until_ready(runner)
        controller = keeper(runner, waits=False)
        run_closed_loop(stepped_rig(), controller, 2)
        first = controller._job[0]
        controller.refining = False
        run_closed_loop(stepped_rig(), controller, 1)  # the job dropped, its answer not yet read
        second = runner.submit(controller.job())
        refinement, _ = second.result()
        assert first.outcome is not None and first.outcome[0]  # read first, kept apart
        # the second answer is the second job's (other data: another statistic), not the first's
        assert refinement.statistic != first.outcome[1][0].statistic
    finally:
        runner.close()


def test_a_worker_whose_caller_stops_while_it_starts_ends_quietly():
    """A node stopped (SIGTERM) while its worker still imports: the pipe is closed before the
    worker says it is up; it must end with exit code 0, not a BrokenPipe traceback in the log."""
    runner = ProcessRunner()
    runner._connection.close()  # the caller gone before the worker's "ready"
    runner._process.join(timeout=120.0)
    assert runner._process.exitcode == 0

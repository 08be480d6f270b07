"""Score a periodic run while its bag streams past: memory independent of the run's length.

A day at 1 kHz is 86 million flow samples (1.4 GB as two float64 arrays) and, with ILC, a
1000-sample duty table per period; `read_run` would hold all of it. Here the messages come in
log-time order (every file of a split bag) and only what the next periods need is kept: the
flow and duty samples since the oldest period not yet scored, the reference, table, offset and
feed-forward in force (captured at each period's start event, which is what
RunRecord.latest_before gives in memory), the newest model and status. A period is cut and
scored with the same functions as in memory (periods.cut_period, periods.Scorer) once flow
has passed the start of the next period by one period (late or reordered blocks within that
are still placed by their stamps). Each period's metrics go to the CSV as they are scored;
kept are the last rows, a binned error trace and a count (analysis.period_log.PeriodLog):
nothing grows with the number of periods.
"""

from __future__ import annotations

from collections import deque
from pathlib import Path
from typing import Any

import numpy as np

from ..core.model import Actuator
from . import bag_format as bf
from .bag_reader import (
    BagFormatError,
    PeriodStart,
    ProgressCallback,
    RunRecord,
    Stamped,
    open_run,
    pressure_series,
)
from .period_log import PeriodLog
from .periods import (
    NO_MODEL_NOTE,
    InForce,
    LiveMatch,
    Period,
    PeriodGrid,
    RunAnalysis,
    Scorer,
    check_last_n,
    cut_period,
    period_grid,
)

MAX_NOTES = 50
"""Notes kept word for word (a count of the others is added)."""
RATE_SAMPLES = 200
"""Flow samples that fix the sample rate (the median step, as RunRecord.flow_rate_hz)."""
RECENT_ROWS = 40
"""Metrics rows kept at least (the report's per-period table); more when the summary asks."""


PRESSURE_KEEP = 10_000
"""Pressure messages kept per channel while streaming (100 s at 100 Hz): the report's last periods."""

class _Samples:
    """Sample blocks since the oldest period not yet scored, sorted on demand."""

    def __init__(self) -> None:
        self.blocks: list[tuple[np.ndarray, np.ndarray]] = []
        self.newest_s = -np.inf
        self.count = 0

    def add(self, t: np.ndarray, v: np.ndarray) -> None:
        if t.size:
            self.blocks.append((t, v))
            self.newest_s = max(self.newest_s, float(t[-1]))
            self.count += t.size

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        if not self.blocks:
            return np.zeros(0), np.zeros(0)
        t = np.concatenate([b[0] for b in self.blocks])
        v = np.concatenate([b[1] for b in self.blocks])
        if t.size > 1 and np.any(np.diff(t) < 0):
            order = np.argsort(t, kind="stable")
            t, v = t[order], v[order]
        self.blocks = [(t, v)]
        return t, v

    def drop_before(self, time_s: float) -> None:
        t, v = self.arrays()
        keep = int(np.searchsorted(t, time_s))
        self.blocks = [(t[keep:], v[keep:])] if keep < t.size else []


class RunStreamAnalysis:
    """Feed (topic, log time, value) from bag_reader.RunStream; finish() gives the RunAnalysis."""

    def __init__(
        self, record: RunRecord, last_n: int = 10, keep_periods: int = 3, metrics_csv: Path | None = None
    ):
        check_last_n(last_n)
        self.record = record
        self.last_n = last_n
        self.flow = _Samples()
        self.duty = _Samples()
        self.pending: deque[list] = deque()  # [period-start event, what was in force at it (or None)]
        self._stamp = -1
        self.recent_indices: deque[int] = deque(maxlen=1000)
        self.in_force: dict[str, Any] = {}
        self.first: dict[str, Any] = {}
        self.statuses: dict[str, Stamped] = {}
        self.log = PeriodLog(max(last_n, RECENT_ROWS), metrics_csv)
        self.periods: deque[Period] = deque(maxlen=keep_periods)
        self.live = LiveMatch()
        self.pressure: dict[str, deque[tuple[int, float]]] = {}  # the newest PRESSURE_KEEP per channel
        self.notes: list[str] = []
        self.left_out = 0
        self.grid: PeriodGrid | None = None
        self.scorer: Scorer | None = None
        self._rate_t: list[np.ndarray] = []

    # -- input ----------------------------------------------------------------------------------

    def feed(self, name: str, stamp: int, value: Any) -> None:
        if stamp > self._stamp:  # what is in force at an event includes messages of its own stamp
            self._close_snapshots()
            self._stamp = stamp
        if name == bf.FLOW:
            self.flow.add(*value)
            if self.grid is None:
                self._rate_t.append(value[0])
            self._score_ready()
        elif name == bf.DUTY_APPLIED:
            self.duty.add(*value)
        elif name == bf.PERIOD_START:
            if value.index not in self.recent_indices:  # the first event of each index counts
                self.recent_indices.append(value.index)
                self.pending.append([value, None])
        elif name in (bf.REFERENCE, bf.DUTY_TABLE, bf.DUTY_OFFSET, bf.FEEDFORWARD_TABLE):
            if name == bf.REFERENCE and not self.record.references_lpm:
                self.record.references_lpm.append(Stamped(stamp, value))  # fixes the period grid
            self.first.setdefault(name, value)
            self.in_force[name] = value
        elif name == bf.PERIOD_METRICS:
            self.live.live(value)
        elif name == bf.MODEL:
            self.record.models[:] = [Stamped(stamp, value)]
        elif name == bf.STATUS:
            node = value.get("node", "?") if isinstance(value, dict) else "?"
            self.statuses[str(node)] = Stamped(stamp, value)
        elif name == bf.PARAMETERS:
            self.record.parameters.update(value)
        elif name.startswith(bf.PRESSURE_PREFIX + "/"):
            self.pressure.setdefault(name.split("/", 1)[1], deque(maxlen=PRESSURE_KEEP)).append(value)

    def _close_snapshots(self) -> None:
        """Events recorded before the current stamp: what is in force at them is now known."""
        for entry in reversed(self.pending):
            if entry[1] is not None:
                break
            entry[1] = dict(self.in_force)

    def _in_force(self, at_event: dict[str, Any]) -> InForce:
        """What was in force at the event; a value first recorded after it counts from the start
        (RunRecord.latest_before: "the last one recorded up to then, else the first")."""

        def value(name: str) -> Any:
            return at_event.get(name, self.first.get(name))

        names = (bf.REFERENCE, bf.DUTY_TABLE, bf.DUTY_OFFSET, bf.FEEDFORWARD_TABLE)
        return InForce(*(value(name) for name in names))

    # -- scoring --------------------------------------------------------------------------------

    def _ready_grid(self, final: bool = False) -> PeriodGrid | None:
        """The period grid once the rate and the period are known (RunRecord's rules)."""
        if self.grid is not None:
            return self.grid
        seen = sum(t.size for t in self._rate_t)
        if not self.record.references_lpm or seen < (2 if final else RATE_SAMPLES):
            return None
        self.record.period_starts = [event for event, _ in list(self.pending)[:2]]
        by_parameter = any(str(k).endswith("table_rate_hz") for k in self.record.parameters)
        if len(self.record.period_starts) < 2 and not by_parameter:
            if final:
                raise BagFormatError(
                    f"{self.record.path}: one period-start event and no `table_rate_hz` parameter: "
                    f"the period is unknown"
                )
            return None  # the period length comes from the event spacing: wait for two events
        rate_hz = float(f"{1.0 / np.median(np.diff(np.concatenate(self._rate_t))):.9g}")
        self.grid = period_grid(self.record, rate_hz)
        self._rate_t = []
        model = self.record.model()
        self.scorer = Scorer(model.actuator if model is not None else Actuator())
        return self.grid

    def _score_ready(self) -> None:
        grid = self._ready_grid()
        if grid is None:
            return
        while len(self.pending) >= 2 and self._next_is_complete(grid):
            self._score_first(last=False)
        if len(self.pending) > 10:  # events without flow (a sensor gone): do not wait for it forever
            self._score_first(last=False)

    def _next_is_complete(self, grid: PeriodGrid) -> bool:
        """Flow has passed the following period's start by one period."""
        return self.flow.newest_s >= self.pending[1][0].start_time_s + grid.period_s

    def _score_first(self, last: bool) -> None:
        event, at_event = self.pending.popleft()
        in_force = self._in_force(self.in_force if at_event is None else at_event)
        grid = self.grid
        stop = self.pending[0][0].start_time_s if self.pending else event.start_time_s + grid.period_s
        if in_force.reference_lpm is None:
            self._note(f"period {event.index}: no reference before it, left out")
        else:
            cut = cut_period(event, stop, self.flow.arrays(), self.duty.arrays(), grid, in_force, last)
            if isinstance(cut, str):
                self._note(cut)
            elif cut is not None:
                metrics = self.scorer(cut)
                self.log.add(metrics)
                self.periods.append(cut)
                self.live.ours(metrics.as_dict())
                self.live.prune(event.index - 20)
        half_dt = 0.5 / grid.rate_hz
        self.flow.drop_before(stop - half_dt)
        self.duty.drop_before(stop - half_dt)

    def _note(self, text: str) -> None:
        self.left_out += 1
        if len(self.notes) < MAX_NOTES:
            self.notes.append(text)

    # -- result ---------------------------------------------------------------------------------

    def finish(self) -> RunAnalysis:
        record = self.record
        if self.flow.count == 0:
            cut = " before the cut" if record.truncated else ""
            raise BagFormatError(f"{record.path}: the `flow` topic has no samples{cut}")
        if not record.references_lpm:
            raise BagFormatError(f"{record.path}: no `reference` recorded: cannot compute errors")
        if self._ready_grid(final=True) is None:
            raise BagFormatError(f"{record.path}: fewer than 2 flow samples")
        self._close_snapshots()
        while self.pending:
            self._score_first(last=len(self.pending) == 1)
        if not self.log.count:
            why = "; ".join(self.notes) or "no samples"
            raise BagFormatError(f"{record.path}: no complete period recorded ({why})")
        if self.left_out > len(self.notes):
            self.notes.append(f"... {self.left_out - len(self.notes)} more periods left out")
        last = self.periods[-1]
        record.flow_t_s = last.start_time_s + last.t_s  # the last period stands for the samples
        record.flow_lpm = last.flow_lpm
        record.status = sorted(self.statuses.values(), key=lambda s: s.log_time_ns)
        record.period_starts = [PeriodStart(p.index, p.start_time_s, 0) for p in self.periods]
        record.pressure = {c: pressure_series(v, record.rig_clock_epoch_ns) for c, v in self.pressure.items()}
        model = record.model()
        notes = list(self.notes) + ([NO_MODEL_NOTE] if model is None else [])
        self.log.close()
        return RunAnalysis(
            record, list(self.periods), list(self.log.recent), self.scorer.landmarks(last),
            self.scorer.actuator, model, min(self.last_n, self.log.count), notes, self.live, self.log,
        )

def stream_run(
    path: str | Path,
    last_n: int = 10,
    progress: ProgressCallback | None = None,
    namespace: str | None = None,
    metrics_csv: str | Path | None = None,
) -> RunAnalysis:
    """Read and score a periodic run in one pass (see module docstring); with `metrics_csv`
    every period's row is written there as it is scored (the file appears when the run is read)."""
    stream = open_run(path, namespace)
    if bf.PERIOD_START not in stream.wanted.values():
        raise BagFormatError(f"{path}: no `period_start` topic: not a periodic run")
    rows_to = None if metrics_csv is None else Path(metrics_csv)
    analysis = RunStreamAnalysis(stream.record, last_n, metrics_csv=rows_to)
    try:
        for name, stamp, value in stream.messages(progress):
            analysis.feed(name, stamp, value)
        return analysis.finish()
    except BaseException:
        analysis.log.abandon()
        raise


def is_periodic(path: str | Path, namespace: str | None = None) -> bool:
    """Does the bag hold a periodic run (period_start and reference), judged by its topics alone?"""
    names = set(open_run(path, namespace).wanted.values())
    return bf.PERIOD_START in names and bf.REFERENCE in names

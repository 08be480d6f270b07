"""The identification programme: a steady-state staircase, a lead-in, steps, then a PRBS.

Played against the simulated rig adaptively (each level held until it has settled, up to
the hold limit), or as one table with fixed holds for the node graph's `play_once_table`
(settling then checked in the recorded data). Step holds are fixed in both.

The steps show the slow pole and the map's linearity; a resonance whose ringing after a step
is small (a slow pole far below it filters the step, heavy damping ends the ringing in tens
of ms, noise hides it) shows far better in a pseudo-random binary sequence between the
largest step's two levels: a maximum-length sequence (9-bit LFSR, bits of `prbs_bit_s`)
has a flat spectrum up to about 0.44 / bit, so every bit edge rings the resonance again.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy import signal

from ..errors import PumpConfigError
from ..rig import SimulatedRig
from .config import IdentificationConfig
from .data import LEAD_IN, LEVEL, PRBS, STEP, ExperimentData, Segment
from .errors import IdentificationError, NotSettledError
from .settling import settled_index


@dataclass(frozen=True)
class PlannedSegment:
    """One entry of the programme: kind, duty (fraction) and hold (s; max hold when adaptive)."""

    kind: str
    duty: float
    hold_s: float


@dataclass(frozen=True)
class Progress:
    """What a progress display shows: step k of n and the time left (simulated or lab seconds)."""

    step: int
    steps: int
    label: str
    elapsed_s: float
    remaining_s: float

    def __str__(self) -> str:
        return (
            f"step {self.step}/{self.steps} {self.label:<22} "
            f"elapsed {self.elapsed_s:6.1f} s, about {self.remaining_s:5.1f} s left"
        )


ProgressCallback = Callable[[Progress], None]


def step_sequence(config: IdentificationConfig) -> list[float]:
    """Step levels (duty): for each amplitude up, back, down, back around the base."""
    base = config.step_base_duty
    levels: list[float] = []
    for amplitude in config.step_amplitudes_duty:
        levels += [base + amplitude, base, base - amplitude, base]
    return levels


def prbs_duty(config: IdentificationConfig, rate_hz: float) -> np.ndarray:
    """The PRBS section, one duty per sample: base +- the largest step amplitude (module docstring)."""
    samples = round(config.prbs_s * rate_hz)
    per_bit = max(1, round(config.prbs_bit_s * rate_hz))
    bits = signal.max_len_seq(9)[0]
    bits = np.tile(bits, -(-samples // (per_bit * bits.size)))
    amplitude = max(config.step_amplitudes_duty)
    return config.step_base_duty + amplitude * (2.0 * np.repeat(bits, per_bit)[:samples] - 1.0)


def plan(config: IdentificationConfig, adaptive: bool = True) -> list[PlannedSegment]:
    """The programme's segments; level holds are the hold limit when adaptive, else fixed."""
    hold = config.max_hold_s if adaptive else config.table_hold_s
    segments = [PlannedSegment(LEVEL, d, hold) for d in config.levels_duty]
    segments.append(PlannedSegment(LEAD_IN, config.step_base_duty, hold))
    segments += [PlannedSegment(STEP, d, config.step_hold_s) for d in step_sequence(config)]
    if config.prbs_s > 0.0:
        segments.append(PlannedSegment(PRBS, config.step_base_duty, config.prbs_s))
    return segments


def expected_duration_s(config: IdentificationConfig, level_hold_s: float | None = None) -> float:
    """Programme length (s) when every level settles after `level_hold_s` (default table hold)."""
    hold = config.table_hold_s if level_hold_s is None else level_hold_s
    steps = 4 * len(config.step_amplitudes_duty) * config.step_hold_s
    return (len(config.levels_duty) + 1) * hold + steps + config.prbs_s


def programme_table(config: IdentificationConfig, rate_hz: float) -> tuple[np.ndarray, list[Segment]]:
    """The whole programme as one duty table (fixed holds) and its planned segments."""
    duty: list[np.ndarray] = []
    segments: list[Segment] = []
    start = 0
    for planned in plan(config, adaptive=False):
        n = round(planned.hold_s * rate_hz)
        duty.append(prbs_duty(config, rate_hz) if planned.kind == PRBS else np.full(n, planned.duty))
        segments.append(Segment(planned.kind, planned.duty, start, start + n))
        start += n
    return np.concatenate(duty), segments


def locate_settling(
    flow_lpm: np.ndarray, segment: Segment, rate_hz: float, config: IdentificationConfig
) -> Segment:
    """The segment with its settled sample set, or NotSettledError when the hold was too short."""
    index = settled_index(
        flow_lpm[segment.start:segment.stop],
        rate_hz,
        config.settle_window_s,
        config.settle_tolerance_lpm,
        config.settle_noise_sigmas,
        config.min_hold_s,
    )
    averaging = round(config.average_s * rate_hz)
    if index is None or segment.start + index + averaging > segment.stop:
        held = segment.samples / rate_hz
        raise NotSettledError(
            f"{segment.kind} at duty {segment.duty:.3f}: the flow did not settle within its hold of "
            f"{held:.1f} s (settling: two {config.settle_window_s} s window means within "
            f"{config.settle_tolerance_lpm} l/min or {config.settle_noise_sigmas} standard errors, then "
            f"{config.average_s} s to average). Raise staircase.max_hold_s / table_hold_s, or check "
            f"the rig for drift, a leak or air in the loop."
        )
    return Segment(segment.kind, segment.duty, segment.start, segment.stop, segment.start + index)


def run_on_rig(
    rig: SimulatedRig, config: IdentificationConfig, progress: ProgressCallback | None = None
) -> ExperimentData:
    """Play the programme once on the rig: levels held until settled (hold limit), then steps."""
    rate = rig.config.sample_rate_hz
    chunk = max(1, round(config.settle_window_s * rate))
    averaging = round(config.average_s * rate)
    planned = plan(config, adaptive=True)
    times: list[np.ndarray] = []
    duties: list[np.ndarray] = []
    flows: list[np.ndarray] = []
    truths: list[np.ndarray] = []
    segments: list[Segment] = []
    start = 0
    settle_guess_s = config.table_hold_s  # time-left estimate per level until levels have been held
    held_levels: list[float] = []
    for k, entry in enumerate(planned):
        if progress is not None:
            remaining = sum(
                settle_guess_s if p.kind in (LEVEL, LEAD_IN) else p.hold_s for p in planned[k:]
            )
            label = f"{entry.kind} duty {entry.duty:.3f}"
            progress(Progress(k + 1, len(planned), label, start / rate, remaining))
        limit = round(entry.hold_s * rate)
        level_flow: list[np.ndarray] = []
        if entry.kind == STEP:
            blocks = [rig.run(entry.duty, limit)]
        elif entry.kind == PRBS:
            blocks = [rig.run(prbs_duty(config, rate))]
        else:
            blocks = []
            settled_at: int | None = None
            held = 0
            while held < limit:
                n = min(chunk, limit - held)
                if settled_at is not None:
                    n = min(n, settled_at + averaging - held)
                    if n <= 0:
                        break
                block = rig.run(entry.duty, n)
                blocks.append(block)
                level_flow.append(block.flow_lpm)
                held += n
                if settled_at is None:
                    settled_at = settled_index(
                        np.concatenate(level_flow), rate, config.settle_window_s,
                        config.settle_tolerance_lpm, config.settle_noise_sigmas, config.min_hold_s,
                    )
        n_samples = sum(b.flow_lpm.size for b in blocks)
        segment = Segment(entry.kind, entry.duty, start, start + n_samples)
        for block in blocks:
            times.append(block.t_s)
            duties.append(block.duty_applied)
            flows.append(block.flow_lpm)
            truths.append(block.true_flow_lpm)
        if entry.kind in (LEVEL, LEAD_IN):
            segment = locate_settling(np.concatenate(flows), segment, rate, config)
            if entry.kind == LEVEL:
                held_levels.append(segment.samples / rate)
                settle_guess_s = float(np.mean(held_levels))
        segments.append(segment)
        start += n_samples
    if progress is not None:
        progress(Progress(len(planned), len(planned), "done", start / rate, 0.0))
    return ExperimentData(
        np.concatenate(times),
        np.concatenate(duties),
        np.concatenate(flows),
        rate,
        tuple(segments),
        rig.plant.input_full_scale_counts,
        np.concatenate(truths),
    )


def trim_idle(
    t_s: np.ndarray, duty: np.ndarray, flow_lpm: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Drop the idle samples (duty below half a PWM count) before the programme and after it."""
    active = np.flatnonzero(np.asarray(duty) > 0.5 / 255.0)
    if active.size == 0:
        raise IdentificationError("the recording has no sample with the pump driven (duty > 0)")
    window = slice(int(active[0]), int(active[-1]) + 1)
    return np.asarray(t_s)[window], np.asarray(duty)[window], np.asarray(flow_lpm)[window]


def segment_recording(
    t_s: np.ndarray, duty: np.ndarray, flow_lpm: np.ndarray, config: IdentificationConfig,
    input_full_scale_counts: float = 255.0,
) -> ExperimentData:
    """Split a recording (bag, graph) of the programme at its duty changes into segments.

    Idle samples (duty 0) before and after are dropped; then the first len(levels) constant runs
    are the staircase, the next the lead-in, the next 4 per step amplitude steps, and what follows
    (the PRBS, when the programme has one) one PRBS segment.
    Samples must be uniform in time (one rate); duty is the applied duty at each flow sample.
    """
    t, duty, flow_lpm = trim_idle(np.asarray(t_s, dtype=float), np.asarray(duty, dtype=float), flow_lpm)
    if t.size < 100:
        raise NotSettledError(f"recording has {t.size} samples: too short for an identification programme")
    rate = float(1.0 / np.median(np.diff(t)))
    change = np.flatnonzero(np.abs(np.diff(duty)) > 0.5 / 255.0) + 1
    bounds = np.concatenate([[0], change, [duty.size]])
    runs = [(int(a), int(b)) for a, b in itertools.pairwise(bounds) if b > a]
    # a run shorter than 20 ms is a transition glitch between table entries: merge it forward
    runs = [r for r in runs if r[1] - r[0] >= round(0.02 * rate)]
    n_levels = len(config.levels_duty)
    expected = n_levels + 1 + 4 * len(config.step_amplitudes_duty)
    if len(runs) < n_levels + 2:
        raise NotSettledError(
            f"recording has {len(runs)} constant-duty runs; the programme has {expected} "
            f"({n_levels} levels, a lead-in and steps): is this an identification recording?"
        )
    segments: list[Segment] = []
    n_steps = 4 * len(config.step_amplitudes_duty)
    if config.prbs_s > 0.0 and len(runs) > n_levels + 1 + n_steps:
        prbs_runs = runs[n_levels + 1 + n_steps:]
        runs = [*runs[: n_levels + 1 + n_steps], (prbs_runs[0][0], duty.size)]  # to the end, last bit too
    for i, (a, b) in enumerate(runs):
        dynamic = STEP if i <= n_levels + n_steps else PRBS
        kind = LEVEL if i < n_levels else LEAD_IN if i == n_levels else dynamic
        segment = Segment(kind, float(np.median(duty[a:b])), a, b)
        if kind in (LEVEL, LEAD_IN):
            segment = locate_settling(flow_lpm, segment, rate, config)
        segments.append(segment)
    flow = np.asarray(flow_lpm, dtype=float)
    return ExperimentData(t, duty, flow, rate, tuple(segments), input_full_scale_counts)


def scaled_to_duration(config: IdentificationConfig, duration_s: float) -> IdentificationConfig:
    """The programme as one table lasting `duration_s` (what `reidentify`'s duration_s asks for;
    0: as configured).

    The staircase and the steps stay as configured: their holds are what the rig needs to
    settle (shorter, the first levels of the default rig do not: 3.6 s instead of 4 s already
    fails), and a longer hold adds nothing (each level is averaged over average_s once
    settled). The time asked for beyond them goes to the PRBS, the part that measures the
    resonance, averaging the noise over more bits: prbs_s = duration_s - the rest. Refused,
    naming duration_s and its range in seconds, below the staircase and steps alone (no PRBS)
    and beyond a 600 s PRBS.
    """
    fixed = expected_duration_s(config) - config.prbs_s
    duration = float(duration_s)
    if duration == 0.0:
        return config
    if not fixed <= duration <= fixed + 600.0:  # NaN too
        raise PumpConfigError(
            "duration_s", duration_s,
            f"0 (the programme as configured, {fixed + config.prbs_s:g} s) or {fixed:g}..{fixed + 600:g} s "
            f"(the staircase and steps, {fixed:g} s, then a PRBS for the rest)")
    return config.with_changes(prbs_s=duration - fixed)

"""The raw data of an identification experiment and its segmentation (levels, lead-in, steps).

Saved as .npz (everything, reloadable) and .csv (time, duty, flow, segment) in the output
folder, so a fit can be redone or checked in a spreadsheet.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ..errors import PumpConfigError

LEVEL = "level"
LEAD_IN = "lead_in"
STEP = "step"
PRBS = "prbs"
KINDS = (LEVEL, LEAD_IN, STEP, PRBS)


@dataclass(frozen=True)
class Segment:
    """A constant-duty part of the programme: samples [start, stop) of the recording.

    `settled` is the sample (absolute) from which a level's mean is taken; None for steps.
    """

    kind: str
    duty: float
    start: int
    stop: int
    settled: int | None = None

    @property
    def samples(self) -> int:
        return self.stop - self.start


@dataclass(frozen=True, eq=False)
class ExperimentData:
    """Samples at a uniform rate: time (s), duty applied (fraction), measured flow (l/min)."""

    t_s: np.ndarray
    duty: np.ndarray
    flow_lpm: np.ndarray
    sample_rate_hz: float
    segments: tuple[Segment, ...]
    input_full_scale_counts: float = 255.0
    true_flow_lpm: np.ndarray | None = None  # simulated rigs only, for benchmarks

    def __post_init__(self) -> None:
        n = np.asarray(self.flow_lpm).size
        for name in ("t_s", "duty", "flow_lpm"):
            array = np.asarray(getattr(self, name), dtype=float)
            if array.ndim != 1 or array.size != n:
                raise PumpConfigError(name, array.shape, f"1-D with {n} samples like flow_lpm")
            if not np.all(np.isfinite(array)):
                raise PumpConfigError(name, "NaN or inf", "finite samples")
            object.__setattr__(self, name, array)
        for segment in self.segments:
            if segment.kind not in KINDS or not 0 <= segment.start < segment.stop <= n:
                raise PumpConfigError("segments", segment, f"kind in {KINDS}, 0 <= start < stop <= {n}")

    @property
    def duration_s(self) -> float:
        return self.flow_lpm.size / self.sample_rate_hz

    @property
    def u_counts(self) -> np.ndarray:
        """Pump input in PWM counts."""
        return self.duty * self.input_full_scale_counts

    def of_kind(self, kind: str) -> list[Segment]:
        return [s for s in self.segments if s.kind == kind]

    def step_range(self) -> tuple[int, int]:
        """Samples [start, stop) of the dynamic part: lead-in (from its settled point), steps, PRBS."""
        lead = self.of_kind(LEAD_IN)
        steps = self.of_kind(STEP) + self.of_kind(PRBS)
        if not steps:
            raise PumpConfigError("segments", "no steps", "a programme with step segments")
        start = lead[0].settled if lead and lead[0].settled is not None else steps[0].start
        start = max(start - round(0.5 * self.sample_rate_hz), lead[0].start if lead else steps[0].start)
        return start, max(s.stop for s in steps)

    # -- files ----------------------------------------------------------------------------

    def save(self, folder: str | Path, stem: str = "identification_data") -> tuple[Path, Path]:
        """Write <stem>.npz and <stem>.csv in folder; returns both paths."""
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        npz = folder / f"{stem}.npz"
        arrays = {"t_s": self.t_s, "duty": self.duty, "flow_lpm": self.flow_lpm}
        if self.true_flow_lpm is not None:
            arrays["true_flow_lpm"] = np.asarray(self.true_flow_lpm, dtype=float)
        meta = {
            "sample_rate_hz": self.sample_rate_hz,
            "input_full_scale_counts": self.input_full_scale_counts,
            "segments": [asdict(s) for s in self.segments],
        }
        np.savez_compressed(npz, meta=json.dumps(meta), **arrays)
        labels = np.full(self.flow_lpm.size, "", dtype=object)
        for i, segment in enumerate(self.segments):
            labels[segment.start:segment.stop] = f"{segment.kind}{i}"
        csv = folder / f"{stem}.csv"
        with csv.open("w") as handle:
            handle.write("t_s,duty,flow_lpm,segment\n")
            for t, d, q, label in zip(self.t_s, self.duty, self.flow_lpm, labels, strict=True):
                handle.write(f"{t:.6f},{d:.6f},{q:.6f},{label}\n")
        return npz, csv

    @classmethod
    def load(cls, path: str | Path) -> ExperimentData:
        """Read a .npz written by save."""
        with np.load(Path(path), allow_pickle=False) as archive:
            meta = json.loads(str(archive["meta"]))
            return cls(
                archive["t_s"],
                archive["duty"],
                archive["flow_lpm"],
                float(meta["sample_rate_hz"]),
                tuple(Segment(**s) for s in meta["segments"]),
                float(meta["input_full_scale_counts"]),
                archive.get("true_flow_lpm", None),
            )

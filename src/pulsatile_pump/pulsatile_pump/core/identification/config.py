"""Settings of the identification experiment and fits (config/identification.yaml).

Duty levels are fractions of the supply (the topics' unit); holds in seconds; flow
tolerances in l/min. The file is a ROS 2 parameters file (`identification.*`) so the
`identify` command and a launch file read the same thing.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from ..errors import PumpConfigError, require_range
from ..paths import config_file
from ..yaml_io import dataclass_from_parameters, read_ros_parameters, write_ros_parameters

PAPER_WEIGHTS = (0.5, 0.5, 1.0, 1.0, 5.0, 5.0, 1.0, 1.0, 1.0)
"""Drost et al.: weights of the 9 steady-state points, heavy in the working regime."""

ORDER_CRITERIA = ("bic", "aic")

# dotted parameter name -> dataclass field
_PARAMETER_NAMES = {
    "staircase.levels_duty": "levels_duty",
    "staircase.weights": "weights",
    "staircase.min_hold_s": "min_hold_s",
    "staircase.max_hold_s": "max_hold_s",
    "staircase.table_hold_s": "table_hold_s",
    "staircase.average_s": "average_s",
    "settling.window_s": "settle_window_s",
    "settling.tolerance_lpm": "settle_tolerance_lpm",
    "settling.noise_sigmas": "settle_noise_sigmas",
    "steps.base_duty": "step_base_duty",
    "steps.amplitudes_duty": "step_amplitudes_duty",
    "steps.hold_s": "step_hold_s",
    "steps.prbs_s": "prbs_s",
    "steps.prbs_bit_s": "prbs_bit_s",
    "staircase.max_rms_residual_lpm": "max_static_rms_lpm",
    "dynamics.max_relative_std": "max_relative_std",
    "dynamics.candidate_poles": "candidate_poles",
    "dynamics.candidate_zeros": "candidate_zeros",
    "dynamics.criterion": "order_criterion",
    "dynamics.strong_evidence": "order_strong_evidence",
    "dynamics.max_evaluations": "max_evaluations",
}


@dataclass(frozen=True)
class IdentificationConfig:
    """The programme (staircase, then steps around the working point) and the fit settings."""

    levels_duty: tuple[float, ...] = (0.05, 0.10, 0.15, 0.20, 0.30, 0.40, 0.55, 0.75, 1.00)
    weights: tuple[float, ...] = PAPER_WEIGHTS
    min_hold_s: float = 1.5
    max_hold_s: float = 10.0
    table_hold_s: float = 4.0
    average_s: float = 1.0
    settle_window_s: float = 0.5
    settle_tolerance_lpm: float = 0.001
    settle_noise_sigmas: float = 3.0
    step_base_duty: float = 0.30
    step_amplitudes_duty: tuple[float, ...] = (0.04, 0.08, 0.16)
    step_hold_s: float = 1.5
    prbs_s: float = 0.0  # the shipped config/identification.yaml adds 8 s (docs/identification.md)
    prbs_bit_s: float = 0.02
    max_static_rms_lpm: float = 0.02
    max_relative_std: float = 0.25
    candidate_poles: tuple[int, ...] = (1, 2, 3, 3, 4)
    candidate_zeros: tuple[int, ...] = (0, 0, 0, 1, 0)
    order_criterion: str = "bic"
    order_strong_evidence: float = 6.0
    max_evaluations: int = 200

    def __post_init__(self) -> None:
        levels = tuple(float(v) for v in self.levels_duty)
        object.__setattr__(self, "levels_duty", levels)
        if len(levels) < 4:
            raise PumpConfigError(
                "staircase.levels_duty", list(levels), "at least 4 levels (3 parameters + 1)"
            )
        for i, level in enumerate(levels):
            require_range(f"staircase.levels_duty[{i}]", level, 0.0, 1.0, low_open=True)
        if any(b <= a for a, b in itertools.pairwise(levels)):
            raise PumpConfigError("staircase.levels_duty", list(levels), "strictly increasing duty fractions")
        weights = tuple(float(v) for v in self.weights)
        object.__setattr__(self, "weights", weights)
        if len(weights) != len(levels):
            raise PumpConfigError(
                "staircase.weights", list(weights), f"{len(levels)} weights, one per level"
            )
        for i, weight in enumerate(weights):
            require_range(f"staircase.weights[{i}]", weight, 0.0, low_open=True)
        require_range("staircase.average_s", self.average_s, 0.05, 60.0)
        require_range("settling.window_s", self.settle_window_s, 0.05, 10.0)
        require_range("staircase.min_hold_s", self.min_hold_s, 0.0, 600.0)
        require_range("staircase.max_hold_s", self.max_hold_s, self.min_hold_s + self.average_s, 600.0)
        shortest = 2 * self.settle_window_s + self.average_s
        require_range("staircase.table_hold_s", self.table_hold_s, shortest, 600.0)
        require_range("settling.tolerance_lpm", self.settle_tolerance_lpm, 0.0, 1.0, low_open=True)
        require_range("settling.noise_sigmas", self.settle_noise_sigmas, 0.0, 10.0)
        amplitudes = tuple(float(v) for v in self.step_amplitudes_duty)
        object.__setattr__(self, "step_amplitudes_duty", amplitudes)
        if not amplitudes:
            raise PumpConfigError("steps.amplitudes_duty", [], "at least one step amplitude")
        for i, amplitude in enumerate(amplitudes):
            high = min(self.step_base_duty, 1.0 - self.step_base_duty)
            require_range(f"steps.amplitudes_duty[{i}]", amplitude, 0.0, high, low_open=True, high_open=True)
        require_range("steps.base_duty", self.step_base_duty, 0.0, 1.0, low_open=True, high_open=True)
        require_range("steps.hold_s", self.step_hold_s, 0.1, 60.0)
        require_range("steps.prbs_s", self.prbs_s, 0.0, 600.0)
        require_range("steps.prbs_bit_s", self.prbs_bit_s, 0.002, 1.0)
        require_range("staircase.max_rms_residual_lpm", self.max_static_rms_lpm, 0.0, 1.0, low_open=True)
        require_range("dynamics.max_relative_std", self.max_relative_std, 0.0, 10.0, low_open=True)
        poles = tuple(int(v) for v in self.candidate_poles)
        zeros = tuple(int(v) for v in self.candidate_zeros)
        object.__setattr__(self, "candidate_poles", poles)
        object.__setattr__(self, "candidate_zeros", zeros)
        if not poles or len(poles) != len(zeros):
            raise PumpConfigError(
                "dynamics.candidate_zeros", list(zeros), f"one zero count per candidate ({len(poles)})"
            )
        for i, (n_poles, n_zeros) in enumerate(zip(poles, zeros, strict=True)):
            if not 1 <= n_poles <= 6:
                raise PumpConfigError(f"dynamics.candidate_poles[{i}]", n_poles, "1..6")
            if not 0 <= n_zeros < n_poles:
                raise PumpConfigError(f"dynamics.candidate_zeros[{i}]", n_zeros, f"0..{n_poles - 1} (proper)")
        if self.order_criterion not in ORDER_CRITERIA:
            raise PumpConfigError("dynamics.criterion", self.order_criterion, f"one of {ORDER_CRITERIA}")
        require_range("dynamics.strong_evidence", self.order_strong_evidence, 0.0, 100.0)
        if int(self.max_evaluations) < 10:
            raise PumpConfigError("dynamics.max_evaluations", self.max_evaluations, "an integer >= 10")

    @property
    def candidates(self) -> list[tuple[int, int]]:
        """(poles, zeros) of the transfer functions tried, in the order given."""
        return list(zip(self.candidate_poles, self.candidate_zeros, strict=True))

    def with_changes(self, **changes: Any) -> IdentificationConfig:
        """A copy with fields changed (validated again)."""
        return replace(self, **changes)

    # -- files ----------------------------------------------------------------------------

    def to_parameters(self, prefix: str = "identification.") -> dict[str, Any]:
        """Dotted ROS parameter names and values."""
        out: dict[str, Any] = {}
        for name, attribute in _PARAMETER_NAMES.items():
            value = getattr(self, attribute)
            out[f"{prefix}{name}"] = list(value) if isinstance(value, tuple) else value
        return out

    @classmethod
    def from_parameters(
        cls, params: dict[str, Any], prefix: str = "identification.", source: str | None = None
    ) -> IdentificationConfig:
        """Build from dotted parameters; missing ones take the defaults, unknown ones are errors."""
        return dataclass_from_parameters(cls, params, prefix, source, _PARAMETER_NAMES)

    @classmethod
    def load(cls, path: str | Path | None = None) -> IdentificationConfig:
        """Read config/identification.yaml (or `path`)."""
        path = Path(path) if path is not None else config_file("identification.yaml")
        return cls.from_parameters(read_ros_parameters(path), source=str(path))

    def save(self, path: str | Path, header: str = "") -> Path:
        """Write as a ROS 2 parameters file."""
        return write_ros_parameters(path, self.to_parameters(), header)

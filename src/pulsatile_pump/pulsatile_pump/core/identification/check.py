"""How well identification recovers a simulated rig whose truth is known: for benches and tests.

`check_identification(rig)` runs `identify_rig` on a SimulatedRig with the shipped programme
(config/identification.yaml, PRBS included) and the rig's own sensor as the known sensor (as
a lab that reads its meter's setting would) and compares with the
rig's true plant: the structure (the right order is the true plant's number of poles and
zeros), each parameter's error and its error in units of the fit's own standard error (a
z-score: about N(0, 1) when the fit and its uncertainty are right), and the report's verdict.
`right_order_share(checks)` is the share of rigs identified with the right structure; a rig
whose identification raised an error counts as wrong.

The truth is in the staircase's scale (DC gain 1): the Wiener model's gain and the map's
scale are identifiable only as a product (see cramer_rao.py).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..model import PumpModel
from ..rig import SimulatedRig
from .config import IdentificationConfig
from .errors import IdentificationError
from .pipeline import IdentificationResult, identify_rig
from .structure import Structure

PARAMETERS = ("dc_gain", "slow_pole_rad_s", "resonance_hz", "damping")


def true_structure(plant: PumpModel) -> Structure:
    """The structure of a true plant: its numbers of poles and zeros."""
    numerator = np.trim_zeros(np.asarray(plant.numerator, dtype=float), "f")
    return Structure(len(plant.denominator) - 1, numerator.size - 1)


def true_parameters(plant: PumpModel) -> dict[str, float]:
    """The named parameters of a true plant (slowest real pole, least-damped pair), DC gain 1."""
    poles = plant.poles
    out = {"dc_gain": 1.0}
    real = [-p.real for p in poles if abs(p.imag) < 1e-9]
    if real:
        out["slow_pole_rad_s"] = float(min(real))
    pairs = [p for p in poles if p.imag > 1e-9]
    if pairs:
        pair = min(pairs, key=lambda p: -p.real / abs(p))
        out["resonance_hz"] = float(abs(pair) / (2.0 * np.pi))
        out["damping"] = float(-pair.real / abs(pair))
    return out


@dataclass(frozen=True)
class IdentificationCheck:
    """One rig's identification against its truth (errors in % of the truth; z = error / std error)."""

    structure: str
    right_order: bool
    truth: dict[str, float]
    estimates: dict[str, float] = field(default_factory=dict)
    std_errors: dict[str, float] = field(default_factory=dict)
    errors_percent: dict[str, float] = field(default_factory=dict)
    z_scores: dict[str, float] = field(default_factory=dict)
    verdict: str = ""
    error: str = ""  # the IdentificationError's message when the identification refused the rig
    duration_s: float = 0.0  # of the experiment

    def to_dict(self) -> dict[str, Any]:
        """Plain numbers (JSON-ready)."""
        return dict(self.__dict__)


def compare(result: IdentificationResult, plant: PumpModel) -> IdentificationCheck:
    """An identification result against the true plant."""
    truth = true_parameters(plant)
    fit = result.dynamics
    estimates = {k: fit.parameters[k] for k in PARAMETERS if k in fit.parameters and k in truth}
    std = {k: fit.std_errors.get(k, float("nan")) for k in estimates}
    errors = {k: 100.0 * (estimates[k] - truth[k]) / truth[k] for k in estimates}
    z = {k: (estimates[k] - truth[k]) / std[k] if std[k] > 0 else float("nan") for k in estimates}
    return IdentificationCheck(
        fit.structure.label, fit.structure == true_structure(plant), truth, estimates, std, errors, z,
        result.selection.verdict(), "", result.data.duration_s,
    )


def check_identification(
    rig: SimulatedRig, config: IdentificationConfig | None = None, sensor_known: bool = True
) -> IdentificationCheck:
    """identify_rig on the rig (its own sensor known, unless sensor_known is False) against its truth;
    `config` defaults to the shipped file's programme."""
    config = config or IdentificationConfig.load()
    try:
        result = identify_rig(rig, config, sensor=rig.config.sensor if sensor_known else None)
    except IdentificationError as exc:
        return IdentificationCheck("failed", False, true_parameters(rig.plant), error=str(exc))
    return compare(result, rig.plant)


def check_population(
    rigs: Iterable[SimulatedRig], config: IdentificationConfig | None = None, sensor_known: bool = True
) -> list[IdentificationCheck]:
    """check_identification for every rig, in order."""
    return [check_identification(rig, config, sensor_known) for rig in rigs]


def right_order_share(checks: Iterable[IdentificationCheck]) -> float:
    """Share of the checks (0..1) identified with the true structure; failures count as wrong."""
    checks = list(checks)
    return sum(c.right_order for c in checks) / len(checks) if checks else float("nan")

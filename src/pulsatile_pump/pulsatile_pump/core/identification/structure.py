"""Transfer-function structures of the dynamic fit and their stable parametrisation.

A real pole is -exp(a), a pair is s^2 + 2 zeta omega s + omega^2 with omega = exp(b),
zeta = exp(c) (zeta > 1 gives two real poles), the DC gain is exp(k) > 0 and the zeros are
free (numerator 1 + b1 s + ...): every parameter vector is a stable model.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Structure:
    """Numbers of poles and zeros; poles as pairs, plus one real pole when odd."""

    poles: int
    zeros: int = 0

    @property
    def pairs(self) -> int:
        return self.poles // 2

    @property
    def real_poles(self) -> int:
        return self.poles % 2

    @property
    def n_parameters(self) -> int:
        """Parameters of the transfer function (gain, poles, zeros), not the nuisance ones."""
        return 1 + self.poles + self.zeros

    @property
    def label(self) -> str:
        return f"{self.poles} poles, {self.zeros} zeros"


def polynomials(structure: Structure, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(numerator, denominator) in descending powers of s for parameters theta."""
    gain = np.exp(theta[0])
    denominator = np.array([1.0])
    i = 1
    for _ in range(structure.real_poles):
        denominator = np.convolve(denominator, [1.0, np.exp(theta[i])])
        i += 1
    for _ in range(structure.pairs):
        omega, zeta = np.exp(theta[i]), np.exp(theta[i + 1])
        denominator = np.convolve(denominator, [1.0, 2.0 * zeta * omega, omega * omega])
        i += 2
    zeros = np.concatenate([theta[i:i + structure.zeros][::-1], [1.0]])  # b_m ... b_1, 1
    numerator = gain * denominator[-1] * zeros
    return numerator, denominator


def describe(structure: Structure, theta: np.ndarray) -> dict[str, float]:
    """Named physical parameters: DC gain, slow pole (rad/s), resonance (Hz) and damping."""
    out = {"dc_gain": float(np.exp(theta[0]))}
    i = 1
    if structure.real_poles:
        out["slow_pole_rad_s"] = float(np.exp(theta[1]))
        i = 2
    resonances = [
        (float(np.exp(theta[j])), float(np.exp(theta[j + 1]))) for j in range(i, i + 2 * structure.pairs, 2)
    ]
    under = [r for r in resonances if r[1] < 1.0]
    if under:
        omega, zeta = min(under, key=lambda r: r[1])
        out["resonance_hz"] = omega / (2.0 * np.pi)
        out["damping"] = zeta
    if "slow_pole_rad_s" not in out:
        _numerator, denominator = polynomials(structure, theta)
        real = [-p.real for p in np.roots(denominator) if abs(p.imag) < 1e-9]
        if real:
            out["slow_pole_rad_s"] = float(min(real))
    return out


def derived_jacobian(structure: Structure, theta: np.ndarray) -> tuple[list[str], np.ndarray]:
    """d(named parameters)/d(theta) for the delta-method standard errors (log parameters)."""
    names: list[str] = []
    rows: list[np.ndarray] = []
    n = theta.size

    def row(index: int, scale: float) -> np.ndarray:
        r = np.zeros(n)
        r[index] = scale
        return r

    named = describe(structure, theta)
    names.append("dc_gain")
    rows.append(row(0, named["dc_gain"]))
    i = 1
    if structure.real_poles:
        names.append("slow_pole_rad_s")
        rows.append(row(1, named["slow_pole_rad_s"]))
        i = 2
    if "resonance_hz" in named:
        for j in range(i, i + 2 * structure.pairs, 2):
            if abs(np.exp(theta[j + 1]) - named["damping"]) < 1e-15:
                names += ["resonance_hz", "damping"]
                rows += [row(j, named["resonance_hz"]), row(j + 1, named["damping"])]
                break
    return names, np.array(rows)

"""Starting values of the dynamic fit: naive, ARX on decimated data, warm from a smaller fit."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from scipy import signal

from .structure import Structure

if TYPE_CHECKING:
    from .dynamic_fit import DynamicFit, OutputErrorProblem


def _decimated(
    u: np.ndarray, x: np.ndarray, rate_hz: float, target_hz: float = 100.0
) -> tuple[np.ndarray, np.ndarray, float]:
    factor = max(1, int(rate_hz // target_hz))
    if factor == 1:
        return u, x, rate_hz
    x_d = signal.decimate(x, factor, ftype="fir", zero_phase=True)
    u_d = signal.decimate(u, factor, ftype="fir", zero_phase=True)
    return u_d, x_d, rate_hz / factor


def project_poles(structure: Structure, poles: np.ndarray, gain: float, zeros: int = 0) -> np.ndarray:
    """Parameters theta for the structure nearest to given continuous-time poles (rad/s)."""
    poles = np.asarray(poles, dtype=complex)
    poles = np.where(poles.real >= 0, -np.abs(poles.real) - 0.1 + 1j * poles.imag, poles)
    complex_upper = sorted([p for p in poles if p.imag > 1e-9], key=lambda p: abs(p))
    real = sorted([-p.real for p in poles if abs(p.imag) <= 1e-9])
    pairs: list[tuple[float, float]] = []
    for p in complex_upper[: structure.pairs]:
        omega = abs(p)
        pairs.append((omega, max(-p.real / omega, 1e-3)))
    theta_real: list[float] = []
    if structure.real_poles:
        slow = real.pop(0) if real else 1.0
        theta_real.append(np.log(max(slow, 1e-3)))
    while len(pairs) < structure.pairs:
        if len(real) >= 2:
            a, b = real.pop(0), real.pop(0)
            pairs.append((np.sqrt(a * b), (a + b) / (2.0 * np.sqrt(a * b))))
        else:
            pairs.append((2.0 * np.pi * 5.0 * (len(pairs) + 1), 0.2))
    theta = [np.log(max(gain, 1e-3)), *theta_real]
    for omega, zeta in pairs:
        theta += [np.log(omega), np.log(zeta)]
    theta += [0.0] * zeros
    return np.array(theta, dtype=float)


def arx_start(structure: Structure, u: np.ndarray, x: np.ndarray, rate_hz: float) -> np.ndarray:
    """Initial estimate: least-squares ARX on data decimated to about 100 Hz, poles to s = fs ln z."""
    u_d, x_d, fs = _decimated(u - u[0], x - x[0], rate_hz)
    n = structure.poles
    rows = np.arange(n, x_d.size)
    regressors = np.column_stack(
        [-x_d[rows - k] for k in range(1, n + 1)] + [u_d[rows - k] for k in range(1, n + 1)]
    )
    coef, *_ = np.linalg.lstsq(regressors, x_d[rows], rcond=None)
    a = np.concatenate([[1.0], coef[:n]])
    b = coef[n:]
    z_poles = np.roots(a)
    radius = np.maximum(np.abs(z_poles), 1e-12)
    z_poles = np.where(radius >= 0.999, 0.999 * z_poles / radius, z_poles)
    z_poles = np.where(np.abs(z_poles) < 1e-6, 1e-6, z_poles)
    s_poles = np.log(z_poles.astype(complex)) * fs
    gain = float(np.sum(b) / np.sum(a)) if abs(np.sum(a)) > 1e-12 else 1.0
    return project_poles(structure, s_poles, gain if gain > 0 else 1.0, structure.zeros)


def naive_start(structure: Structure) -> np.ndarray:
    """A start knowing nothing but that pumps are slow with a lightly damped resonance: 3 rad/s, 5 Hz."""
    poles = [-3.0]
    for k in range(structure.pairs):
        omega = 2 * np.pi * 5.0 * (k + 1)
        poles += [complex(-0.1 * omega, omega), complex(-0.1 * omega, -omega)]
    chosen = poles[: structure.poles] if structure.real_poles else poles[1:]
    return project_poles(structure, np.array(chosen), 1.0, structure.zeros)


def embed(fit: DynamicFit, structure: Structure) -> np.ndarray:
    """Warm start for a larger structure from a smaller fit: same poles and zeros, extra poles fast."""
    poles = list(fit.poles)
    fastest = max(abs(p) for p in poles)
    extra = max(structure.poles - len(poles), 0)
    poles += [-(20.0 + 5.0 * k) * fastest for k in range(extra)]  # far above: nearly the same model
    theta = project_poles(structure, np.array(poles), float(np.exp(fit.theta[0])), 0)
    zeros = np.zeros(structure.zeros)
    known = fit.theta[1 + fit.structure.poles:]
    zeros[: min(known.size, zeros.size)] = known[: zeros.size]
    return np.concatenate([theta, zeros])


SCAN_DAMPINGS = (0.02, 0.06, 0.2, 0.6)


def resonance_scan_start(
    problem: OutputErrorProblem, structure: Structure, warm: DynamicFit | None
) -> np.ndarray:
    """Initial estimate from a scan of the resonance: the best of a grid of (frequency, damping).

    The output-error cost has a local minimum without the resonance wherever the starting
    pair is far from it, and a noisy record hides it from the ARX fit; for a fixed pair the
    gain, offset and initial states are linear, so each grid point costs one simulation.
    The other poles: the real poles of the smaller fit (`warm`), slowest first, else 3 rad/s,
    then fast ones (20x the pair) to fill the structure.
    """
    top_hz = min(50.0, 0.3 / (problem.dt * problem.block))
    frequencies = np.geomspace(0.5, top_hz, 48)
    known_real = sorted(-p.real for p in warm.poles if abs(p.imag) <= 1e-9) if warm is not None else []
    others = structure.poles - 2
    best: tuple[float, np.ndarray] | None = None
    for f in frequencies:
        omega = 2.0 * np.pi * f
        real = (known_real or [3.0])[:others]
        real += [20.0 * omega * (k + 1) for k in range(others - len(real))]
        for zeta in SCAN_DAMPINGS:
            pair = omega * complex(-zeta, np.sqrt(1.0 - zeta**2))
            poles = np.array([-r for r in real] + [pair, np.conj(pair)])
            theta = project_poles(structure, poles, 1.0, structure.zeros)
            cost, gain = problem.profile_cost(theta)
            if best is None or cost < best[0]:
                theta[0] = np.log(max(gain, 1e-3))
                best = (cost, theta)
    assert best is not None
    return best[1]

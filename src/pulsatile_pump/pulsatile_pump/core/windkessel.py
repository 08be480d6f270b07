"""Downstream windkessel: the pressure the pump's flow makes in a resistive, compliant load.

Mock circulatory loops end in a resistance (a clamp, a capillary bed) behind a compliance (an
air chamber, an elastic tube); the windkessel is their lumped model (Westerhof, Lankhaar and
Westerhof 2009, "The arterial Windkessel", Med Biol Eng Comput 47:131). With Q the flow into
the load (m^3/s) and p the pressure at its inlet (Pa):

    two-element    C dp/dt = Q - (p - p_out) / R
    three-element  p = Zc Q + p_c,   C dp_c/dt = Q - (p_c - p_out) / R

R (Pa s/m^3) is the peripheral resistance, C (m^3/Pa) the compliance, Zc (Pa s/m^3) the
characteristic impedance of the tube before the compliance (0 = the two-element model), and
p_out the pressure the load drains to. The input impedance is Z(s) = Zc + R / (1 + s R C):
a steady flow Q gives p_out + (R + Zc) Q, a pulsation well above 1/(2 pi R C) sees about Zc.

The load is driven by the flow: a gear pump is a flow source, so the pressure does not act
back on the flow in this model. It is discretised with a zero-order hold on Q
(scipy.signal.cont2discrete), exact for flow held over each sample, as the rig holds its duty.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import signal

from .errors import PumpConfigError, require_range

MAX_OUTFLOW_PRESSURE_PA = 1e6
"""10 bar: far above any mock loop; a larger outflow pressure is a unit mistake."""


@dataclass(frozen=True)
class Windkessel:
    """A two- or three-element windkessel (module docstring); SI units in the names."""

    resistance_pa_s_per_m3: float
    compliance_m3_per_pa: float
    characteristic_impedance_pa_s_per_m3: float = 0.0
    outflow_pressure_pa: float = 0.0

    def __post_init__(self) -> None:
        require_range("resistance_pa_s_per_m3", self.resistance_pa_s_per_m3, 0.0, low_open=True)
        require_range("compliance_m3_per_pa", self.compliance_m3_per_pa, 0.0, low_open=True)
        require_range("characteristic_impedance_pa_s_per_m3", self.characteristic_impedance_pa_s_per_m3, 0.0)
        require_range(
            "outflow_pressure_pa", self.outflow_pressure_pa, -MAX_OUTFLOW_PRESSURE_PA, MAX_OUTFLOW_PRESSURE_PA
        )

    @property
    def time_constant_s(self) -> float:
        """R C, s: how fast the load's pressure follows a change of mean flow."""
        return self.resistance_pa_s_per_m3 * self.compliance_m3_per_pa

    def impedance(self, frequency_hz: np.ndarray | float) -> np.ndarray:
        """Input impedance Z(j 2 pi f) = Zc + R / (1 + j 2 pi f R C), Pa s/m^3."""
        s = 2j * np.pi * np.asarray(frequency_hz, dtype=float)
        return self.characteristic_impedance_pa_s_per_m3 + self.resistance_pa_s_per_m3 / (
            1.0 + s * self.time_constant_s
        )

    def steady_pressure_pa(self, flow_m3_per_s: float) -> float:
        """Pressure a steady flow settles at: p_out + (R + Zc) Q."""
        total = self.resistance_pa_s_per_m3 + self.characteristic_impedance_pa_s_per_m3
        return float(self.outflow_pressure_pa + total * flow_m3_per_s)

    def discrete(self, rate_hz: float) -> tuple[np.ndarray, np.ndarray]:
        """(b, a) of the load from flow to pressure above p_out at rate_hz, zero-order hold on Q."""
        require_range("rate_hz", rate_hz, 0.0, low_open=True)
        a = np.array([[-1.0 / self.time_constant_s]])
        b = np.array([[1.0 / self.compliance_m3_per_pa]])
        c = np.array([[1.0]])
        d = np.array([[self.characteristic_impedance_pa_s_per_m3]])
        num, den = signal.ss2tf(*signal.cont2discrete((a, b, c, d), 1.0 / rate_hz, method="zoh")[:4])
        return np.atleast_1d(np.squeeze(num)), np.atleast_1d(np.squeeze(den))


class WindkesselLine:
    """A windkessel sampled at a fixed rate: flow per sample in, pressure per sample out."""

    def __init__(self, windkessel: Windkessel, rate_hz: float):
        self.windkessel = windkessel
        self._b, self._a = windkessel.discrete(rate_hz)
        self.reset()

    def reset(self, flow_m3_per_s: float = 0.0) -> None:
        """Settled at a steady flow (0: at rest, the compliance at the outflow pressure)."""
        self._state = signal.lfilter_zi(self._b, self._a) * float(flow_m3_per_s)

    def run(self, flow_m3_per_s: np.ndarray) -> np.ndarray:
        """Inlet pressure (Pa) at each sample of a block of flow (m^3/s); the state carries over."""
        flow = np.asarray(flow_m3_per_s, dtype=float)
        if flow.ndim != 1 or not np.all(np.isfinite(flow)):
            raise PumpConfigError("flow_m3_per_s", "not a finite 1-D array", "finite flow samples, m^3/s")
        above, self._state = signal.lfilter(self._b, self._a, flow, zi=self._state)
        return self.windkessel.outflow_pressure_pa + above

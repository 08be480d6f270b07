"""The pump as a Wiener system: virtual flow x = P(s) u, flow Q = p1 ln(p2 x + p3) + p4.

Units follow the paper so its numbers can be typed in unchanged:
  u  pump input in PWM counts (duty x input_full_scale_counts; 255 counts = duty 1.0),
  x  virtual flow in PWM counts (P(0) is about 1: x settles at u),
  Q  flow in l/min; p1 and p4 in l/min, p2 in 1/count, p3 dimensionless.
The actuator maps duty (fraction of the supply, 0..1 one quadrant, -1..1 four quadrants)
to counts and quantises it to the firmware's PWM resolution.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import control
import numpy as np

from .errors import DomainError, PumpConfigError, require_finite, require_range
from .yaml_io import read_ros_parameters, write_ros_parameters


@dataclass(frozen=True)
class Actuator:
    """SSR (one quadrant) or H-bridge (four quadrants) driven by a PWM pin.

    duty_min/duty_max are the limits the controller may command (fractions of the supply);
    resolution_bits is the PWM resolution the duty is quantised to (8 = analogWrite).
    """

    quadrants: int = 1
    duty_min: float = 0.0
    duty_max: float = 1.0
    resolution_bits: int = 8

    def __post_init__(self) -> None:
        if self.quadrants not in (1, 4):
            raise PumpConfigError("actuator.quadrants", self.quadrants, "1 or 4")
        floor = 0.0 if self.quadrants == 1 else -1.0
        require_range("actuator.duty_min", self.duty_min, floor, 1.0)
        require_range("actuator.duty_max", self.duty_max, floor, 1.0)
        if self.duty_max <= self.duty_min:
            raise PumpConfigError(
                "actuator.duty_max", self.duty_max, f"> actuator.duty_min = {self.duty_min}"
            )
        if not (isinstance(self.resolution_bits, (int, np.integer)) and 1 <= self.resolution_bits <= 16):
            raise PumpConfigError("actuator.resolution_bits", self.resolution_bits, "an integer 1..16")

    @property
    def levels(self) -> int:
        """Number of PWM steps from 0 to full duty (255 for 8 bits)."""
        return 2 ** int(self.resolution_bits) - 1

    def clip(self, duty: np.ndarray | float) -> np.ndarray:
        """Duty limited to [duty_min, duty_max]."""
        return np.clip(np.asarray(duty, dtype=float), self.duty_min, self.duty_max)

    def quantise(self, duty: np.ndarray | float) -> np.ndarray:
        """Clip, then round to the PWM resolution, as the firmware applies it."""
        return np.round(self.clip(duty) * self.levels) / self.levels


@dataclass(frozen=True)
class LogNonlinearity:
    """Q = p1 ln(p2 x + p3) + p4 (l/min from counts), monotonic increasing for p1, p2 > 0."""

    p1_lpm: float
    p2_per_count: float
    p3: float
    p4_lpm: float

    def __post_init__(self) -> None:
        require_range("nonlinearity.p1_lpm", self.p1_lpm, 0.0, low_open=True)
        require_range("nonlinearity.p2_per_count", self.p2_per_count, 0.0, low_open=True)
        require_range("nonlinearity.p3", self.p3, 0.0, low_open=True)
        require_finite("nonlinearity.p4_lpm", self.p4_lpm)

    @property
    def params(self) -> tuple[float, float, float, float]:
        """(p1, p2, p3, p4)."""
        return (self.p1_lpm, self.p2_per_count, self.p3, self.p4_lpm)

    @property
    def x_lower_bound(self) -> float:
        """The log's domain is x > -p3/p2 (counts)."""
        return -self.p3 / self.p2_per_count

    def flow(self, x_counts: np.ndarray | float) -> np.ndarray:
        """Q (l/min) for virtual flow x; DomainError where p2 x + p3 <= 0."""
        x = np.asarray(x_counts, dtype=float)
        argument = self.p2_per_count * x + self.p3
        if np.any(~np.isfinite(argument)) or np.any(argument <= 0.0):
            worst = float(np.nanmin(x)) if np.any(np.isfinite(x)) else float("nan")
            raise DomainError(
                f"log nonlinearity: virtual flow x = {worst:.4g} counts is outside its domain "
                f"x > -p3/p2 = {self.x_lower_bound:.4g} counts"
            )
        return self.p1_lpm * np.log(argument) + self.p4_lpm

    def virtual(self, q_lpm: np.ndarray | float) -> np.ndarray:
        """Exact inverse x = (exp((Q - p4)/p1) - p3)/p2 (counts); defined for every finite Q."""
        q = np.asarray(q_lpm, dtype=float)
        if np.any(~np.isfinite(q)):
            raise DomainError("log nonlinearity inverse: flow must be finite")
        exponent = (q - self.p4_lpm) / self.p1_lpm
        if np.any(exponent > 700.0):
            raise DomainError(
                f"log nonlinearity inverse: flow {float(np.max(q)):.4g} l/min overflows exp"
            )
        return (np.exp(exponent) - self.p3) / self.p2_per_count

    def slope(self, x_counts: np.ndarray | float) -> np.ndarray:
        """dQ/dx (l/min per count), for linearisation."""
        x = np.asarray(x_counts, dtype=float)
        return self.p1_lpm * self.p2_per_count / (self.p2_per_count * x + self.p3)

    def physical_flow(self, x_counts: np.ndarray) -> np.ndarray:
        """Flow of a real pump for any x: the log for x >= 0, mirrored for reverse rotation.

        The fitted log only describes forward pumping; a simulated rig must stay defined when
        the resonance swings x below zero or an H-bridge reverses the motor.
        """
        x = np.asarray(x_counts, dtype=float)
        q0 = self.p1_lpm * np.log(self.p3) + self.p4_lpm
        forward = self.p1_lpm * np.log(self.p2_per_count * np.abs(x) + self.p3) + self.p4_lpm
        return q0 + np.sign(x) * (forward - q0)


@dataclass(frozen=True)
class PumpModel:
    """Identified (or true, for the simulated rig) Wiener model of pump and flow loop."""

    numerator: tuple[float, ...]
    denominator: tuple[float, ...]
    nonlinearity: LogNonlinearity
    actuator: Actuator = Actuator()
    input_full_scale_counts: float = 255.0
    name: str = "model"

    def __post_init__(self) -> None:
        num = tuple(require_finite(f"numerator[{i}]", v) for i, v in enumerate(self.numerator))
        den = tuple(require_finite(f"denominator[{i}]", v) for i, v in enumerate(self.denominator))
        if not num or not any(num):
            raise PumpConfigError("numerator", self.numerator, "a non-zero polynomial in s")
        if len(den) < 2 or den[0] == 0.0:
            raise PumpConfigError("denominator", self.denominator, "degree >= 1, leading coefficient != 0")
        if len(num) > len(den):
            raise PumpConfigError("numerator", self.numerator, f"degree <= denominator degree {len(den) - 1}")
        object.__setattr__(self, "numerator", num)
        object.__setattr__(self, "denominator", den)
        poles = np.roots(den)
        if np.any(poles.real >= 0.0):
            unstable = ", ".join(f"{p:.4g}" for p in poles if p.real >= 0)
            raise PumpConfigError("denominator", list(den), f"stable poles (Re < 0); unstable: {unstable}")
        if self.dc_gain <= 0.0:
            raise PumpConfigError("numerator", list(num), f"positive DC gain (got {self.dc_gain:.4g})")
        require_range("input_full_scale_counts", self.input_full_scale_counts, 0.0, low_open=True)

    # -- linear part ----------------------------------------------------------------------

    @property
    def transfer_function(self) -> control.TransferFunction:
        """P(s) from u (counts) to x (counts)."""
        return control.tf(list(self.numerator), list(self.denominator))

    @property
    def poles(self) -> np.ndarray:
        """Poles of P(s) (rad/s)."""
        return np.roots(self.denominator)

    @property
    def dc_gain(self) -> float:
        """P(0), counts of x per count of u."""
        return float(np.polyval(self.numerator, 0.0) / np.polyval(self.denominator, 0.0))

    def frequency_response(self, frequency_hz: np.ndarray) -> np.ndarray:
        """P(j 2 pi f), complex."""
        s = 2j * np.pi * np.asarray(frequency_hz, dtype=float)
        return np.polyval(self.numerator, s) / np.polyval(self.denominator, s)

    # -- unit conversions and steady state -------------------------------------------------

    def counts_from_duty(self, duty: np.ndarray | float) -> np.ndarray:
        """u in counts for a duty fraction."""
        return np.asarray(duty, dtype=float) * self.input_full_scale_counts

    def duty_from_counts(self, counts: np.ndarray | float) -> np.ndarray:
        """Duty fraction for u in counts."""
        return np.asarray(counts, dtype=float) / self.input_full_scale_counts

    def steady_flow(self, duty: np.ndarray | float) -> np.ndarray:
        """Steady-state flow (l/min) at constant duty."""
        return self.nonlinearity.flow(self.dc_gain * self.counts_from_duty(duty))

    def duty_for_steady_flow(self, q_lpm: np.ndarray | float) -> np.ndarray:
        """Duty whose steady state is q (inverse of steady_flow)."""
        return self.duty_from_counts(self.nonlinearity.virtual(q_lpm) / self.dc_gain)

    @property
    def zero_flow_duty(self) -> float:
        """Duty (>= 0) below which the model's steady flow is zero: the pump's dead band.

        A real pump only turns above some duty (static friction, the SSR's threshold); the
        identified map holds that as its flow offset (p4 < 0: Q = 0 at x > 0). Below this
        duty the pump stands still, in either direction, which the linear part cannot know.
        """
        zero_x = float(self.nonlinearity.virtual(0.0))
        return max(0.0, float(self.duty_from_counts(zero_x / self.dc_gain)))

    def effective_duty(self, duty: np.ndarray | float) -> np.ndarray:
        """The duty as the linear part P sees it, the dead band taken out.

        Above the dead band b the duty acts as it is (the map was fitted there); inside it
        the pump stands still, as at b; beyond -b (H-bridge, reverse) it acts as duty + 2b
        (mirrored about the zero-flow point). Continuous and monotone; flat on [-b, b].
        """
        u = np.asarray(duty, dtype=float)
        band = self.zero_flow_duty
        if band == 0.0:
            return u
        return np.where(u >= band, u, np.where(u <= -band, u + 2.0 * band, band))

    def duty_for_effective(self, effective: np.ndarray | float) -> np.ndarray:
        """The duty to command for an effective duty (the inverse of effective_duty).

        At the zero-flow point itself the pump is simply off (duty 0); just below it (H-bridge)
        the duty jumps across the dead band to -b, the classic dead-band inverse.
        """
        v = np.asarray(effective, dtype=float)
        band = self.zero_flow_duty
        if band == 0.0:
            return v
        return np.where(v > band, v, np.where(v < band, v - 2.0 * band, 0.0))

    def flow_range_lpm(self) -> tuple[float, float]:
        """Steady flow at the actuator's limits (at zero duty for four quadrants)."""
        low = max(self.actuator.duty_min, 0.0)
        return float(self.steady_flow(low)), float(self.steady_flow(self.actuator.duty_max))

    def with_actuator(self, **changes: Any) -> PumpModel:
        """A copy with actuator fields changed (e.g. quadrants=4, duty_min=-1)."""
        return replace(self, actuator=replace(self.actuator, **changes))

    # -- ROS 2 parameters -----------------------------------------------------------------

    def to_parameters(self, prefix: str = "model.") -> dict[str, Any]:
        """Dotted ROS parameter names and values (what the nodes declare)."""
        p1, p2, p3, p4 = self.nonlinearity.params
        return {
            f"{prefix}name": self.name,
            f"{prefix}numerator": [float(v) for v in self.numerator],
            f"{prefix}denominator": [float(v) for v in self.denominator],
            f"{prefix}input_full_scale_counts": float(self.input_full_scale_counts),
            f"{prefix}nonlinearity.p1_lpm": float(p1),
            f"{prefix}nonlinearity.p2_per_count": float(p2),
            f"{prefix}nonlinearity.p3": float(p3),
            f"{prefix}nonlinearity.p4_lpm": float(p4),
            f"{prefix}actuator.quadrants": int(self.actuator.quadrants),
            f"{prefix}actuator.duty_min": float(self.actuator.duty_min),
            f"{prefix}actuator.duty_max": float(self.actuator.duty_max),
            f"{prefix}actuator.resolution_bits": int(self.actuator.resolution_bits),
        }

    @classmethod
    def from_parameters(
        cls, params: dict[str, Any], prefix: str = "model.", source: str | None = None
    ) -> PumpModel:
        """Build from dotted parameters; a missing or bad field raises PumpConfigError naming it."""

        def get(name: str, default: Any = None) -> Any:
            key = f"{prefix}{name}"
            if key not in params:
                if default is None:
                    raise PumpConfigError(key, "missing", "a value", source)
                return default
            return params[key]

        def polynomial(name: str) -> tuple[float, ...]:
            value = get(name)
            if not isinstance(value, (list, tuple)) or not value:
                raise PumpConfigError(f"{prefix}{name}", value, "a non-empty list of numbers", source)
            return tuple(require_finite(f"{prefix}{name}[{i}]", v, source) for i, v in enumerate(value))

        try:
            nonlinearity = LogNonlinearity(
                *(
                    require_finite(f"{prefix}nonlinearity.{name}", get(f"nonlinearity.{name}"), source)
                    for name in ("p1_lpm", "p2_per_count", "p3", "p4_lpm")
                )
            )
            actuator = Actuator(
                quadrants=int(get("actuator.quadrants", 1)),
                duty_min=float(get("actuator.duty_min", 0.0)),
                duty_max=float(get("actuator.duty_max", 1.0)),
                resolution_bits=int(get("actuator.resolution_bits", 8)),
            )
            return cls(
                polynomial("numerator"),
                polynomial("denominator"),
                nonlinearity,
                actuator,
                require_finite(
                    f"{prefix}input_full_scale_counts", get("input_full_scale_counts", 255.0), source
                ),
                str(get("name", "model")),
            )
        except PumpConfigError as exc:
            if exc.source is None and source is not None:
                field = exc.field if exc.field.startswith(prefix) else f"{prefix}{exc.field}"
                raise PumpConfigError(field, exc.value, exc.allowed, source) from None
            raise
        except (TypeError, ValueError) as exc:
            raise PumpConfigError(f"{prefix}*", str(exc), "numbers of the documented types", source) from exc

    def save(
        self, path: str | Path, header: str = "", prefix: str = "model.", extra: dict[str, Any] | None = None
    ) -> Path:
        """Write as a ROS 2 parameters file with the unit of every field in the header; `extra`
        parameters (e.g. the known sensor's sensor.*) go in the same section, and `load` ignores them."""
        units = (
            "Units: u (pump input) and x (virtual flow) in PWM counts, input_full_scale_counts\n"
            "counts = duty 1.0; P(s) = numerator/denominator in s (descending powers, rad/s),\n"
            "from u to x; flow Q = p1_lpm ln(p2_per_count x + p3) + p4_lpm in l/min;\n"
            "actuator duty limits are fractions of the supply; resolution_bits is the PWM\n"
            "resolution the duty is quantised to (8 = analogWrite)."
        )
        text = (header + "\n" if header else "") + units
        return write_ros_parameters(path, {**self.to_parameters(prefix), **(extra or {})}, text)

    @classmethod
    def load(cls, path: str | Path, prefix: str = "model.", node_name: str | None = None) -> PumpModel:
        """Read from a ROS 2 parameters file."""
        return cls.from_parameters(read_ros_parameters(path, node_name), prefix, source=str(path))


def paper_model() -> PumpModel:
    """The paper's identified plant P(s) = 4617/((s+2.932)(s^2+2.6s+1580)), log map (0.6, 0.05, 1, 0)."""
    denominator = np.polymul([1.0, 2.932], [1.0, 2.6, 1580.0])
    return PumpModel(
        (4617.0,),
        tuple(float(v) for v in denominator),
        LogNonlinearity(0.6, 0.05, 1.0, 0.0),
        name="paper",
    )

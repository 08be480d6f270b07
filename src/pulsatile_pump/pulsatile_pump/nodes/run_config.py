"""Parameters that the trajectory generator and the supervisor share: waveform, model, controller.

Both nodes take the same files (`config/model.yaml` for `model.*`, `config/graph*.yaml` for
the rest), so the supervisor's controller is built exactly as the core's closed-loop runner
builds it. Controllers other than the paper's are found in the core at run time, so the node
graph follows whatever core/control/ provides.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any

import numpy as np

from ..core.control.feedforward import PaperFilter, paper_feedforward_duty
from ..core.control.learning_law import PRIOR_RANGES, LawSettings
from ..core.control.paper_mode import PaperModeController
from ..core.control.run_to_run import PAPER_GAMMA_COUNTS_PER_LPM
from ..core.errors import PumpConfigError
from ..core.model import PumpModel, paper_model
from ..core.paths import config_file
from ..core.sensor import MAX_SENSOR_DELAY_S, SensorDynamics
from ..core.waveform import FourierWaveform
from .common import MODEL_RANGES, ParamSpec, specs_from_values

DEFAULT_WAVEFORM = str(config_file("waveforms", "fistula_paper.yaml"))


def waveform_specs() -> list[ParamSpec]:
    """waveform_file, or the inline waveform.* when waveform_file is empty."""
    return [
        ParamSpec(
            "waveform_file", DEFAULT_WAVEFORM, "waveform YAML (core format); empty = inline waveform.*"
        ),
        ParamSpec("waveform.period_s", 1.0, "inline waveform: period, s", 0.01, 60.0),
        ParamSpec("waveform.mean_lpm", 0.9, "inline waveform: mean flow c_0, l/min", 0.0, 100.0),
        ParamSpec("waveform.harmonics_real_lpm", [0.0], "inline waveform: Re c_1..c_N, l/min", -100.0, 100.0),
        ParamSpec("waveform.harmonics_imag_lpm", [0.0], "inline waveform: Im c_1..c_N, l/min", -100.0, 100.0),
    ]


def model_specs() -> list[ParamSpec]:
    """model.* (the identified model; default the paper's) and sensor.* (the flowmeter's known
    output filter and delay, which identify writes beside the model)."""
    model = specs_from_values(paper_model().to_parameters("model."), "identified model", MODEL_RANGES)
    return [
        *model,
        ParamSpec("sensor.cutoff_hz", 160.0,
                  "flowmeter output filter cutoff, Hz (Transonic: 10, 40, 100, 160)", 0.1, 10000.0),
        ParamSpec("sensor.order", 2, "flowmeter output filter order (Butterworth; 0 = none)", 0, 8),
        ParamSpec("sensor.delay_s", 0.0, "delay from the flow in the loop to a sample, s",
                  0.0, MAX_SENSOR_DELAY_S),
    ]


LEARNING_PRIOR = tuple(PRIOR_RANGES)
"""The ILC settings that say how well the model is known (identify writes them as ilc.*)."""
_PRIOR_MEANINGS = {
    "model_uncertainty": "the model's gain error the learning assumes, relative (identify writes it)",
    "resonance_uncertainty": "the model's resonance-frequency error the learning assumes, relative "
                             "(identify writes it)",
    "damping_uncertainty": "the model's damping error the learning assumes, factor (identify writes it)",
}


def learning_prior_specs() -> list[ParamSpec]:
    """ilc.*_uncertainty: the model's errors the ILC's learning assumes (its ratio prior). The
    defaults hold for a hand-written model; identify writes 3 standard errors of its fit beside
    the model (core.control.learning_law.identified_uncertainty)."""
    return [ParamSpec(f"ilc.{name}", getattr(LawSettings, name), _PRIOR_MEANINGS[name], low, high)
            for name, (low, high) in PRIOR_RANGES.items()]


def sensor_from_values(values: dict[str, Any]) -> SensorDynamics:
    """The sensor's known dynamics of a configuration (defaults where a value is missing)."""
    return SensorDynamics.from_parameters(
        {k: v for k, v in values.items() if k.startswith("sensor.")}, source="parameters"
    )


def control_specs() -> list[ParamSpec]:
    """Table rate, feed-forward filter and run-to-run gain."""
    return [
        ParamSpec("table_rate_hz", 1000.0, "duty table and reference sample rate, Hz", 10.0, 100000.0),
        ParamSpec(
            "feedforward.mode",
            "paper",
            "feed-forward: paper = (P F)^-1, inversion = periodic inversion",
            choices=("paper", "inversion"),
        ),
        ParamSpec("feedforward.cutoff_hz", 10.0, "paper low-pass F(s) cut-off, Hz", 0.1, 200.0),
        ParamSpec("feedforward.damping", 0.7, "paper low-pass F(s) damping zeta", 0.05, 5.0),
        ParamSpec(
            "run_to_run.gamma_counts_per_lpm",
            PAPER_GAMMA_COUNTS_PER_LPM,
            "run-to-run gain gamma, PWM counts per l/min",
            0.0,
            1000.0,
        ),
        ParamSpec(
            "inversion.bandwidth_hz",
            _default_bandwidth(),
            "periodic inversion: highest harmonic inverted, Hz",
            0.1,
            5000.0,
        ),
        ParamSpec("controller", "paper", "per-period controller", choices=tuple(available_controllers())),
    ]


def _default_bandwidth() -> float:
    try:
        from ..core.control.inversion import DEFAULT_BANDWIDTH_HZ

        return float(DEFAULT_BANDWIDTH_HZ)
    except ImportError:
        return 20.0


def waveform_from_values(values: dict[str, Any]) -> FourierWaveform:
    """The waveform of a configuration (file or inline)."""
    path = values.get("waveform_file", "")
    if path:
        return FourierWaveform.from_yaml(path)
    real = np.asarray(values["waveform.harmonics_real_lpm"], dtype=float)
    imag = np.asarray(values["waveform.harmonics_imag_lpm"], dtype=float)
    if real.size != imag.size:
        raise PumpConfigError(
            "waveform.harmonics_imag_lpm", list(imag), f"as many values as harmonics_real_lpm ({real.size})"
        )
    return FourierWaveform(
        float(values["waveform.period_s"]),
        float(values["waveform.mean_lpm"]),
        real + 1j * imag,
        name="inline",
    )


def model_from_values(values: dict[str, Any]) -> PumpModel:
    """The identified model of a configuration (raises naming the field; unstable refused)."""
    return PumpModel.from_parameters(values, "model.", source="parameters")


def lowpass_from_values(values: dict[str, Any]) -> PaperFilter:
    return PaperFilter(float(values["feedforward.cutoff_hz"]), float(values["feedforward.damping"]))


def _core_function(candidates: list[tuple[str, str]]) -> Callable | None:
    """The first of (module, attribute) that the core provides, else None."""
    for module, attribute in candidates:
        try:
            found = getattr(importlib.import_module(module), attribute, None)
        except ImportError:
            continue
        if callable(found):
            return found
    return None


_INVERSION = [("pulsatile_pump.core.control.inversion", "periodic_inversion_duty")]


def feedforward_table(values: dict[str, Any]) -> tuple[np.ndarray, np.ndarray, PumpModel, FourierWaveform]:
    """(reference l/min, unclipped feed-forward duty, model, waveform) of a configuration."""
    model = model_from_values(values)
    waveform = waveform_from_values(values)
    low, high = model.flow_range_lpm()
    waveform.check_feasible(high, low)
    rate = float(values["table_rate_hz"])
    _, reference = waveform.sample(rate)
    if values["feedforward.mode"] == "paper":
        duty = paper_feedforward_duty(model, reference, rate, lowpass_from_values(values))
    else:
        invert = _core_function(_INVERSION)
        if invert is None:
            raise PumpConfigError(
                "feedforward.mode", "inversion", "paper (no periodic inversion in this core yet)"
            )
        duty = np.asarray(
            invert(model, reference, rate, float(values["inversion.bandwidth_hz"])), dtype=float
        )
    if not np.all(np.isfinite(duty)):
        raise PumpConfigError("feed-forward", "NaN or inf", "a finite table (check the model)")
    return reference, duty, model, waveform


def _modes():
    """The core's controller registry (core.control.modes), when this core has it."""
    try:
        return importlib.import_module("pulsatile_pump.core.control.modes")
    except ImportError:
        return None


def available_controllers() -> list[str]:
    """Controller names this core offers (paper always)."""
    modes = _modes()
    return list(getattr(modes, "MODES", ("paper",))) if modes is not None else ["paper"]


def make_controller(values: dict[str, Any]):
    """The core PeriodicController a configuration names, built as the core's runner builds it."""
    name = values["controller"]
    model = model_from_values(values)
    waveform = waveform_from_values(values)
    rate = float(values["table_rate_hz"])
    gamma = float(values["run_to_run.gamma_counts_per_lpm"])
    modes = _modes()
    if modes is not None and name in available_controllers():
        ilc = None
        if name == "ilc":
            from ..core.control.ilc import IlcSettings

            prior = {name: float(values[f"ilc.{name}"]) for name in LEARNING_PRIOR if f"ilc.{name}" in values}
            ilc = IlcSettings(update_delay_periods=int(values.get("ilc.update_delay_periods", 0)), **prior)
        return modes.make_controller(
            name,
            model,
            waveform,
            rate,
            gamma_counts_per_lpm=gamma,
            lowpass=lowpass_from_values(values),
            bandwidth_hz=float(values["inversion.bandwidth_hz"]),
            ilc=ilc,
            sensor=sensor_from_values(values) if name == "ilc" else None,
        )
    if name == "paper":
        return PaperModeController(model, waveform, rate, gamma, lowpass_from_values(values))
    raise PumpConfigError("controller", name, "one of " + ", ".join(available_controllers()))

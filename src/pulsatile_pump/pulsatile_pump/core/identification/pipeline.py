"""The whole identification: run (or take) the experiment, fit the log map, fit the dynamics.

`identify_rig` plays the programme on a SimulatedRig; `fit_from_data` fits a recording from a
bag or the node graph; both end in `fit_experiment`, which returns the model (a PumpModel
ready for `model.save('config/model.yaml')`) and a report of every number behind it.

With `sensor` (the flowmeter's known filter and delay, core.sensor.SensorDynamics) the model is
the plant *before* the sensor: the delay is shifted out of the flow record and the filter is
simulated after the model (sensor_model.py). Without it the sensor's lag is fitted as if it
were the plant's.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy import signal

from ..errors import PumpConfigError
from ..model import Actuator, PumpModel
from ..rig import SimulatedRig
from ..sensor import SensorDynamics
from .config import IdentificationConfig
from .data import LEVEL, ExperimentData
from .dynamic_fit import DynamicFit, check_fit
from .frequency import FrequencyFit, frequency_fit
from .order_selection import OrderSelection, select_order
from .programme import ProgressCallback, run_on_rig, segment_recording
from .sensor_model import delay_samples, sensor_filter
from .settling import window_statistics
from .static_fit import StaticFit, fit_nonlinearity


@dataclass(frozen=True, eq=False)
class StepData:
    """The dynamic part of the experiment as fitted: input, virtual flow and its weights."""

    t_s: np.ndarray
    u_counts: np.ndarray
    x_counts: np.ndarray
    weights: np.ndarray  # 1 / sigma_x per sample (1/count)
    model_x_counts: np.ndarray


@dataclass(frozen=True, eq=False)
class IdentificationResult:
    """The identified model, the report behind it and the raw data."""

    model: PumpModel
    report: dict[str, Any]
    data: ExperimentData
    static: StaticFit
    dynamics: DynamicFit
    selection: OrderSelection
    steps: StepData
    frequency: FrequencyFit
    timings_s: dict[str, float] = field(default_factory=dict)
    sensor: SensorDynamics | None = None  # the known sensor taken out of the model (None: none known)

    def sensor_parameters(self) -> dict[str, Any]:
        """sensor.* for the model file: the sensor dynamics NOT in the model, which a controller must
        take into account (order 0, no delay when none was known: the model holds the sensor's lag)."""
        return (self.sensor or SensorDynamics(order=0)).to_parameters("sensor.")

    def learning_prior_parameters(self) -> dict[str, float]:
        """ilc.* for the model file: the model's parameter errors the ILC's learning assumes,
        from this fit's standard errors (core.control.learning_law.identified_uncertainty): an
        identified model is known far better than the defaults a hand-written model gets."""
        from ..control.learning_law import identified_uncertainty

        prior = identified_uncertainty(self.report["parameters"], self.report["std_errors"])
        return {f"ilc.{name}": value for name, value in prior.items()}

    def save_model(self, path: str | Path, header: str = "") -> Path:
        """The model file: model.* and, in the same section, sensor.* and the learning's prior
        ilc.* (PumpModel.load ignores them)."""
        note = (header + "\n" if header else "") + (
            "sensor.*: the flow sensor's known filter and delay, taken out of the model (the model is\n"
            "the flow before the sensor); order 0 and no delay: none known, the model includes its lag.\n"
            "ilc.*_uncertainty: the model's errors the ILC's learning assumes (3 standard errors of\n"
            "this fit)."
        )
        extra = {**self.sensor_parameters(), **self.learning_prior_parameters()}
        return self.model.save(path, note, extra=extra)


def level_statistics(
    data: ExperimentData, average_s: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(u counts, mean flow, standard error, sample std) of each staircase level's settled window."""
    n = round(average_s * data.sample_rate_hz)
    rows = []
    for segment in data.of_kind(LEVEL):
        start = segment.settled if segment.settled is not None else segment.stop - n
        window = slice(start, min(start + n, segment.stop))
        stats = window_statistics(data.flow_lpm[window])
        rows.append((float(np.median(data.u_counts[window])), stats.mean_lpm, stats.sem_lpm, stats.std_lpm))
    u, mean, sem, std = (np.array(c) for c in zip(*rows, strict=True))
    return u, mean, sem, std


def virtual_flow_weights(
    static: StaticFit, flow_lpm: np.ndarray, noise_lpm: float, rate_hz: float
) -> np.ndarray:
    """1/sigma_x: noise on x = f^-1(Q) is sigma_Q dx/dQ, evaluated on the smoothed flow."""
    nl = static.nonlinearity
    sos = signal.butter(2, min(20.0, 0.4 * rate_hz), fs=rate_hz, output="sos")
    smooth = signal.sosfiltfilt(sos, flow_lpm)
    dx_dq = np.exp((smooth - nl.p4_lpm) / nl.p1_lpm) / (nl.p1_lpm * nl.p2_per_count)
    return 1.0 / (noise_lpm * dx_dq)


def unbiased_virtual_flow(static: StaticFit, flow_lpm: np.ndarray, noise_lpm: float) -> np.ndarray:
    """x = f^-1(Q) without the bias the inversion gives white Gaussian noise on Q.

    x = (exp((Q - p4)/p1) - p3)/p2 and E[exp(e/p1)] = exp(sigma^2 / (2 p1^2)) for e ~ N(0, sigma^2),
    so the plain inverse overstates x + p3/p2 by that factor (0.35 % at 0.05 l/min on the default
    map): a DC-gain bias several standard errors large. Dividing it out makes E[x] exact.
    """
    nl = static.nonlinearity
    correction = noise_lpm**2 / (2.0 * nl.p1_lpm**2)
    exponent = (np.asarray(flow_lpm, dtype=float) - nl.p4_lpm) / nl.p1_lpm - correction
    return (np.exp(exponent) - nl.p3) / nl.p2_per_count


def fit_experiment(
    data: ExperimentData,
    config: IdentificationConfig | None = None,
    actuator: Actuator | None = None,
    name: str = "identified",
    sensor: SensorDynamics | None = None,
    free_timing: bool = False,
) -> IdentificationResult:
    """Fit the Wiener model to a segmented experiment (with a known sensor: the plant before it).

    `free_timing`: the flow was lined up with the programme (alignment.line_up, a rig whose flow
    and input are on two clocks), so the lining-up's remaining start fraction and clock-rate error
    are fitted with every candidate (dynamic_fit.OutputErrorProblem) and the structure is chosen
    on the data lined up as well as they tell; report["timing"] gives what was found."""
    config = config or IdentificationConfig()
    rate = data.sample_rate_hz
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    u_levels, mean, sem, std = level_statistics(data, config.average_s)
    weights = np.asarray(config.weights, dtype=float)
    if weights.size != u_levels.size:
        raise PumpConfigError(
            "staircase.weights", list(config.weights), f"{u_levels.size} weights, one per recorded level"
        )
    static = fit_nonlinearity(u_levels, mean, sem, weights, config.max_static_rms_lpm)
    noise_lpm = max(float(np.median(std)), 1e-6)  # a noiseless simulation still gets finite weights
    timings["static_fit_s"] = time.perf_counter() - t0

    t1 = time.perf_counter()
    start, stop = data.step_range()
    lag = delay_samples(sensor, rate)  # the flow at sample k + lag answers the input at sample k
    stop = min(stop, data.flow_lpm.size - lag)
    window = slice(start, stop)
    u = data.u_counts[window]
    flow = data.flow_lpm[start + lag:stop + lag]
    x = unbiased_virtual_flow(static, flow, noise_lpm)
    w = virtual_flow_weights(static, flow, noise_lpm, rate)
    selection = select_order(
        u, x, w, rate, config.candidates, config.order_criterion, config.order_strong_evidence,
        config.max_evaluations, sensor_filter(sensor, rate), free_timing,
    )
    dynamics = selection.chosen
    check_fit(dynamics, rate, config.max_relative_std)
    timings["dynamic_fit_s"] = time.perf_counter() - t1
    model = PumpModel(
        tuple(float(v) for v in dynamics.numerator),
        tuple(float(v) for v in dynamics.denominator),
        static.nonlinearity,
        actuator or Actuator(),
        data.input_full_scale_counts,
        name,
    )
    seen = sensor_filter(sensor, rate)  # x is the flow as the sensor saw it: compare the model so
    numerator, denominator = (dynamics.numerator, dynamics.denominator) if seen is None else seen.cascade(
        dynamics.numerator, dynamics.denominator)
    frequency = frequency_fit(u, x, rate, numerator, denominator)
    timings["total_fit_s"] = time.perf_counter() - t0
    steps = StepData(data.t_s[window], u, x, w, dynamics.model_x_counts)
    report = build_report(model, static, dynamics, selection, frequency, data, noise_lpm, timings)
    report["sensor"] = None if sensor is None else sensor.to_parameters("")
    report["timing"] = dict(dynamics.timing) or None
    return IdentificationResult(
        model, report, data, static, dynamics, selection, steps, frequency, timings, sensor
    )


def build_report(
    model: PumpModel, static: StaticFit, dynamics: DynamicFit, selection: OrderSelection,
    frequency: FrequencyFit, data: ExperimentData, noise_lpm: float, timings: dict[str, float],
) -> dict[str, Any]:
    """Plain numbers (JSON-ready) for the command's output and the docs."""
    poles = model.poles
    p1, p2, p3, p4 = model.nonlinearity.params
    return {
        "structure": dynamics.structure.label,
        "numerator": [float(v) for v in model.numerator],
        "denominator": [float(v) for v in model.denominator],
        "poles_rad_s": [[float(p.real), float(p.imag)] for p in poles],
        "dc_gain": model.dc_gain,
        "parameters": dynamics.parameters,
        "std_errors": dynamics.std_errors,
        "nonlinearity": {"p1_lpm": p1, "p2_per_count": p2, "p3": p3, "p4_lpm": p4},
        "nonlinearity_std_errors": {**static.std_errors, "p3": 0.0},
        "static_fit": {
            "u_counts": static.u_counts.tolist(),
            "mean_lpm": static.mean_lpm.tolist(),
            "sem_lpm": static.sem_lpm.tolist(),
            "weights": static.weights.tolist(),
            "residual_lpm": static.residual_lpm.tolist(),
            "weighted_rms_residual_lpm": static.rms_residual_lpm,
        },
        "time_fit": {
            "fit_percent": dynamics.fit_percent,
            "weighted_rms": float(np.sqrt(dynamics.residual_sum_squares / dynamics.samples)),
            "samples": dynamics.samples,
            "start": dynamics.start,
            "evaluations": dynamics.nfev,
        },
        "frequency_fit": frequency.errors(),
        "order_selection": {
            "criterion": selection.criterion,
            "strong_evidence": selection.strong_evidence,
            "residual_correlation_time": selection.correlation_time,
            "verdict": selection.verdict(),
            "not_told_apart": [f.structure.label for f in selection.not_told_apart],
            "candidates": selection.table(),
            "failures": selection.failures,
        },
        "noise_lpm": noise_lpm,
        "experiment_duration_s": data.duration_s,
        "sample_rate_hz": data.sample_rate_hz,
        "timings_s": dict(timings),
    }


def identify_rig(
    rig: SimulatedRig, config: IdentificationConfig | None = None, progress: ProgressCallback | None = None,
    sensor: SensorDynamics | None = None,
) -> IdentificationResult:
    """Run the programme once on the simulated rig and fit; the model gets the rig's actuator.

    `sensor`: the flowmeter's dynamics as the lab knows them (e.g. rig.config.sensor); None
    fits the sensor's lag into the plant, as before sensors were known.
    """
    config = config or IdentificationConfig()
    data = run_on_rig(rig, config, progress)
    return fit_experiment(data, config, rig.plant.actuator, sensor=sensor)


def fit_from_data(
    t_s: np.ndarray,
    duty: np.ndarray,
    flow_lpm: np.ndarray,
    config: IdentificationConfig | None = None,
    actuator: Actuator | None = None,
    input_full_scale_counts: float = 255.0,
    sensor: SensorDynamics | None = None,
    free_timing: bool = False,
) -> IdentificationResult:
    """Fit a recording of the programme (uniform samples: time s, applied duty, flow l/min);
    `sensor` as in identify_rig; `free_timing` as in fit_experiment (a lined-up recording)."""
    config = config or IdentificationConfig()
    data = segment_recording(t_s, duty, flow_lpm, config, input_full_scale_counts)
    return fit_experiment(data, config, actuator, sensor=sensor, free_timing=free_timing)

"""Report figures in the paper's style: grey-scale lines, time in s, flow in l/min, input in PWM counts.

Fig. 5 of the paper: raw measurement light grey, 10 Hz filtered black, target dark grey.
Fig. 6: feed-forward in PWM units with the actuator's limits. Figs. 3 and 4: steady-state
points with the fitted curve, step response (input dashed, measurement grey, fit black).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.ticker import MaxNLocator

from ..core.metrics import PAPER_MAX_ERROR_PCT, PAPER_MEAN_ERROR_PCT
from .identification_view import IdentificationAnalysis
from .periods import Period, RunAnalysis

RAW_GREY = "0.75"
TARGET_GREY = "0.45"
SIZE = (6.4, 3.6)
DPI = 120

plt.rcParams.update({"font.family": "serif", "font.size": 9, "axes.grid": True, "grid.color": "0.9"})


def _save(fig: plt.Figure, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def flow_period(period: Period, path: Path, title: str = "") -> Path:
    """Measured (raw and filtered) against target over one period."""
    fig, ax = plt.subplots(figsize=SIZE)
    t = period.t_s
    ax.plot(t, period.flow_lpm, color=RAW_GREY, lw=0.6, label="measured (raw)")
    ax.plot(t, period.reference_lpm, color=TARGET_GREY, lw=1.6, label="target")
    ax.plot(t, period.filtered_lpm, color="k", lw=1.0, label="measured, 10 Hz zero-phase")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("Q [l/min]")
    ax.set_xlim(0.0, t[-1] + 1.0 / period.rate_hz)
    ax.set_title(title or f"Period {period.index}")
    ax.legend(loc="best", fontsize=8)
    return _save(fig, path)


def input_period(
    period: Period, duty_min: float, duty_max: float, full_scale_counts: float, path: Path
) -> Path:
    """Feed-forward / learned input over one period in PWM counts, with the actuator's limits."""
    fig, ax = plt.subplots(figsize=SIZE)
    t = period.t_s
    if period.feedforward is not None:
        ax.plot(
            t,
            period.feedforward * full_scale_counts,
            color=TARGET_GREY,
            ls="--",
            lw=1.0,
            label="feed-forward (computed)",
        )
    if period.duty_table is not None:
        commanded = period.duty_table + (period.duty_offset or 0.0)
        ax.plot(t, commanded * full_scale_counts, color=RAW_GREY, lw=1.6, label="table + offset (commanded)")
    if period.duty is not None:
        ax.plot(t, period.duty * full_scale_counts, color="k", lw=0.9, label="applied")
    for limit, name in ((duty_min, "min"), (duty_max, "max")):
        ax.axhline(limit * full_scale_counts, color="k", ls=":", lw=0.8)
        ax.annotate(
            f"duty {name}",
            (t[-1], limit * full_scale_counts),
            fontsize=7,
            ha="right",
            va="bottom" if name == "min" else "top",
        )
    ax.set_xlabel("t [s]")
    ax.set_ylabel("u [PWM counts]")
    ax.set_xlim(0.0, t[-1] + 1.0 / period.rate_hz)
    ax.set_title(f"Input, period {period.index}")
    ax.legend(loc="best", fontsize=8)
    return _save(fig, path)


def error_per_period(runs: list[tuple[str, RunAnalysis]], path: Path) -> Path:
    """Mean and max relative error per period (convergence), the paper's values for scale.

    Drawn from each run's binned trace (analysis.period_log.ErrorTrace): a point per period
    while a bin holds one period; in a longer run a line through the bins' means with their
    min..max as a band, so the figure has the same few thousand points for an hour or a month."""
    fig, ax = plt.subplots(figsize=SIZE)
    shades = ["k", TARGET_GREY, RAW_GREY]
    for number, (label, analysis) in enumerate(runs):
        bins = analysis.error_trace().bins()
        colour = shades[number % len(shades)]
        prefix = f"{label}: " if len(runs) > 1 else ""
        binned = f" (mean, min..max of {bins.width} periods)" if bins.width > 1 else ""
        for name, marker, style, what in (("max_pct", "o", "-", "max"), ("mean_pct", "s", "--", "mean")):
            ax.plot(
                bins.period_index,
                bins.mean[name],
                color=colour,
                marker=marker if bins.width == 1 else None,
                ms=3,
                lw=1.0,
                ls=style,
                label=f"{prefix}{what} error{binned}",
            )
            if bins.width > 1:
                ax.fill_between(
                    bins.period_index, bins.low[name], bins.high[name], color=colour, alpha=0.2, lw=0
                )
    ax.axhline(PAPER_MAX_ERROR_PCT, color="k", ls=":", lw=0.8)
    ax.axhline(PAPER_MEAN_ERROR_PCT, color="k", ls=":", lw=0.8)
    ax.annotate(
        "paper: max 3.6 %",
        (1.0, PAPER_MAX_ERROR_PCT),
        xycoords=("axes fraction", "data"),
        fontsize=7,
        va="bottom",
        ha="right",
    )
    ax.annotate(
        "paper: mean 1.3 %",
        (1.0, PAPER_MEAN_ERROR_PCT),
        xycoords=("axes fraction", "data"),
        fontsize=7,
        va="top",
        ha="right",
    )
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_yscale("log")
    ax.set_xlabel("period")
    ax.set_ylabel("relative error [%]")
    ax.set_title("Error per period (10 Hz zero-phase filtered)")
    ax.legend(loc="best", fontsize=8)
    return _save(fig, path)


def compare_flow(runs: list[tuple[str, Period]], path: Path) -> Path:
    """The filtered flow of one period of each run against the (first run's) target."""
    fig, ax = plt.subplots(figsize=SIZE)
    styles = ["-", "--", "-."]
    first = runs[0][1]
    ax.plot(first.t_s, first.reference_lpm, color=TARGET_GREY, lw=2.0, label="target")
    for number, (label, period) in enumerate(runs):
        ax.plot(
            period.t_s,
            period.filtered_lpm,
            color="k",
            ls=styles[number % 3],
            lw=1.0,
            label=f"{label} (period {period.index})",
        )
    ax.set_xlabel("t [s]")
    ax.set_ylabel("Q [l/min]")
    ax.set_title("Measured (10 Hz zero-phase) against target")
    ax.legend(loc="best", fontsize=8)
    return _save(fig, path)


def steady_state_fit(analysis: IdentificationAnalysis, path: Path) -> Path:
    """Steady-state flow against input (dots) and the model's static curve (line)."""
    fig, ax = plt.subplots(figsize=SIZE)
    model = analysis.model
    counts = np.array([p.duty for p in analysis.points]) * model.input_full_scale_counts
    flow = np.array([p.mean_flow_lpm for p in analysis.points])
    grid = np.linspace(0.0, max(counts.max(), 1.0) * 1.05, 200)
    ax.plot(grid, model.steady_flow(grid / model.input_full_scale_counts), color="k", lw=1.0, label="model")
    ax.errorbar(
        counts,
        flow,
        yerr=[p.std_flow_lpm for p in analysis.points],
        fmt="o",
        color="k",
        ms=4,
        mfc="white",
        label="measured steady state",
    )
    ax.set_xlabel("u [PWM counts]")
    ax.set_ylabel("Q [l/min]")
    ax.set_title("Steady state: Q = p1 ln(p2 x + p3) + p4")
    ax.legend(loc="best", fontsize=8)
    return _save(fig, path)


def step_response_fit(analysis: IdentificationAnalysis, path: Path) -> Path:
    """Virtual flow of the step part: input dashed, measured grey, model black (PWM counts)."""
    fig, ax = plt.subplots(figsize=SIZE)
    steps = getattr(analysis.fit, "steps", None)
    if steps is not None:  # the window the identification core fitted
        t, u, x, model_x = steps.t_s, steps.u_counts, steps.x_counts, steps.model_x_counts
    else:
        t, u, x, model_x = (
            analysis.t_s,
            analysis.u_counts,
            analysis.x_measured_counts,
            analysis.x_model_counts,
        )
        planned = [
            s
            for s in analysis.record.parameters.get("segments", [])
            if isinstance(s, dict) and s.get("kind") == "step"
        ]
        if planned:
            keep = t >= float(planned[0]["start_s"]) - 0.5
            t, u, x, model_x = t[keep], u[keep], x[keep], model_x[keep]
    ax.plot(t, u, color="k", ls="--", lw=0.8, label="input u")
    ax.plot(t, x, color=RAW_GREY, lw=0.6, label="measured x = f⁻¹(Q)")
    ax.plot(t, model_x, color="k", lw=1.0, label="model P(s) u")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("virtual flow [PWM counts]")
    ax.set_title("Step response (virtual flow)")
    ax.legend(loc="best", fontsize=8)
    return _save(fig, path)


PA_PER_MMHG = 133.322387415


def pressure_periods(pressure: dict[str, tuple[np.ndarray, np.ndarray]], periods: list[Period],
                     path: Path) -> Path:
    """Each pressure channel (mmHg) over the last periods, time on the rig clock (s)."""
    fig, ax = plt.subplots(figsize=SIZE)
    start = periods[0].start_time_s
    end = periods[-1].start_time_s + periods[-1].t_s[-1] + 1.0 / periods[-1].rate_hz
    greys = ["k", TARGET_GREY, RAW_GREY]
    for k, (channel, (t, pa)) in enumerate(sorted(pressure.items())):
        inside = (t >= start) & (t < end)
        ax.plot(t[inside], pa[inside] / PA_PER_MMHG, color=greys[k % len(greys)], lw=1.0, label=channel)
    ax.set_xlabel("t [s] (rig clock)")
    ax.set_ylabel("p [mmHg]")
    ax.set_title(f"Pressure, periods {periods[0].index}..{periods[-1].index}")
    ax.legend(loc="best", fontsize=8)
    return _save(fig, path)

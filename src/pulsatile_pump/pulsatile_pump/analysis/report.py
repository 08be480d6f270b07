"""The report folder: Markdown with tables and PNG figures, CSV of per-period metrics and of one period."""

from __future__ import annotations

import csv
import math
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import figures
from .identification_view import IdentificationAnalysis
from .period_log import csv_row
from .periods import METRIC_FIELDS, METRIC_UNITS, Period, RunAnalysis

MAX_TABLE_ROWS = 40
"""Per-period rows shown in the Markdown (all of them are in the CSV)."""
METRICS_CSV = "period_metrics.csv"
METRICS_CSV_B = "period_metrics_b.csv"
"""The per-period tables of the run and of the one compared with it (--compare)."""


@dataclass(frozen=True)
class Report:
    """Where a report was written."""

    folder: Path
    markdown: Path
    figures: list[Path]
    csv_files: list[Path]


def _fmt(value: float) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "–"
    if isinstance(value, int) or (float(value).is_integer() and abs(value) > 10):
        return f"{value:.0f}"
    return f"{value:.4g}"


def _md_table(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return "\n".join(lines)


def write_metrics_csv(analysis: RunAnalysis, path: Path) -> Path:
    """Every scored period, one row each. A streamed run wrote its rows as it was read
    (run_stream's metrics_csv): that file is the table, copied here when it lies elsewhere."""
    log = analysis.log
    if log is not None and log.csv is not None:
        if log.csv.path.resolve() != path.resolve():
            shutil.copyfile(log.csv.path, path)
        return path
    if log is not None and log.count > len(analysis.metrics):
        raise ValueError(
            f"{analysis.record.path}: streamed without metrics_csv, only the last "
            f"{len(analysis.metrics)} of {log.count} periods are at hand for {path.name}"
        )
    with path.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(METRIC_FIELDS)
        writer.writerows(csv_row(m) for m in analysis.metrics)
    return path


def write_period_csv(period: Period, path: Path) -> Path:
    """One aligned period: time from its start, target, raw, filtered, duty applied and commanded."""
    columns = {
        "t_s": period.t_s,
        "reference_lpm": period.reference_lpm,
        "measured_lpm": period.flow_lpm,
        "filtered_lpm": period.filtered_lpm,
    }
    if period.duty is not None:
        columns["duty_applied"] = period.duty
    if period.duty_table is not None:
        columns["duty_commanded"] = period.duty_table + (period.duty_offset or 0.0)
    if period.feedforward is not None:
        columns["feedforward_duty"] = period.feedforward
    with path.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(list(columns))
        writer.writerows(np.column_stack(list(columns.values())).tolist())
    return path


def _run_section(analysis: RunAnalysis, label: str) -> list[str]:
    record = analysis.record
    summary = analysis.summary()
    lines = [
        f"- bag: `{record.path}`" + (f" (namespace `{record.namespace}`)" if record.namespace else ""),
        f"- controller: {record.controller()}; "
        f"periods scored: {analysis.period_count}; flow rate {record.flow_rate_hz:g} Hz",
        f"- target landmarks: peak systole {analysis.landmarks.peak_systole_s:.3f} s, end systole "
        f"{analysis.landmarks.end_systole_s:.3f} s, end diastole {analysis.landmarks.end_diastole_s:.3f} s",
    ]
    if record.truncated:
        lines.append("- **truncated bag**: " + "; ".join(record.notes))
    lines += [f"- note: {n}" for n in analysis.notes]
    lines += ["", f"### {label}: last {analysis.last_n} periods (mean of each metric)", ""]
    rows = [[key, METRIC_UNITS.get(key, ""), _fmt(value)] for key, value in summary.items()]
    lines.append(_md_table(["metric", "unit", "value"], rows))
    return lines


def _per_period_table(analysis: RunAnalysis) -> str:
    keys = [
        "period_index",
        "mean_pct",
        "max_pct",
        "t_max_s",
        "rms_lpm",
        "nrms_pct",
        "mean_flow_error_lpm",
        "pi_measured",
        "pi_target",
        "peak_systole_error_pct",
        "end_systole_error_pct",
        "end_diastole_error_pct",
        "clipped_low_pct",
        "clipped_high_pct",
    ]
    shown = analysis.metrics[-MAX_TABLE_ROWS:]
    rows = [[_fmt(m.as_dict()[k]) for k in keys] for m in shown]
    return _md_table(keys, rows)


def _live_section(analysis: RunAnalysis) -> list[str]:
    live = analysis.compare_with_live()
    if live is None:
        return ["No live `period_metrics` in the bag to compare with."]
    rows = [[label, _fmt(diff)] for label, diff in sorted(live.max_abs_difference.items())]
    lines = [f"Periods matched with the supervisor's live `period_metrics`: {live.matched_periods}.", ""]
    lines.append(_md_table(["label", "largest |offline - live|"], rows))
    if live.unmatched_labels:
        lines.append("")
        lines.append("Live labels this analysis does not compute: " + ", ".join(live.unmatched_labels))
    return lines


def write_run_report(analysis: RunAnalysis, folder: Path, compare: RunAnalysis | None = None) -> Report:
    """Report of a periodic run (and, with `compare`, of a second run side by side)."""
    folder.mkdir(parents=True, exist_ok=True)
    record = analysis.record
    last = analysis.periods[-1]
    actuator = analysis.actuator
    scale = analysis.model.input_full_scale_counts if analysis.model else 255.0
    figs = [
        figures.flow_period(last, folder / "flow_period.png", f"{record.name}: period {last.index}"),
        figures.input_period(last, actuator.duty_min, actuator.duty_max, scale, folder / "input_period.png"),
        figures.error_per_period([(record.name, analysis)], folder / "error_per_period.png"),
    ]
    if any(t.size for t, _ in record.pressure.values()):  # pressure channels in the bag
        figs.append(figures.pressure_periods(record.pressure, analysis.periods, folder / "pressure.png"))
    csvs = [
        write_metrics_csv(analysis, folder / METRICS_CSV),
        write_period_csv(last, folder / "aligned_period.csv"),
    ]
    lines = [f"# Run report: {record.name}", ""]
    lines += _run_section(analysis, record.name)
    if compare is not None:
        other = compare.record
        lines += ["", f"## Side by side: {record.name} vs {other.name}", ""]
        a, b = analysis.summary(), compare.summary()
        rows = [[k, METRIC_UNITS.get(k, ""), _fmt(a[k]), _fmt(b[k]), _fmt(b[k] - a[k])] for k in a]
        lines.append(_md_table(["metric", "unit", record.name, other.name, "B - A"], rows))
        figs.append(
            figures.error_per_period(
                [(record.name, analysis), (other.name, compare)], folder / "compare_error_per_period.png"
            )
        )
        figs.append(
            figures.compare_flow(
                [(record.name, last), (other.name, compare.periods[-1])], folder / "compare_flow_period.png"
            )
        )
        csvs.append(write_metrics_csv(compare, folder / METRICS_CSV_B))
        lines += ["", f"### {other.name}", ""]
        lines += _run_section(compare, other.name)
    lines += ["", "## Figures", ""]
    lines += [f"![{f.stem}]({f.name})" for f in figs]
    lines += ["", "## Per period", "", _per_period_table(analysis), ""]
    lines += ["## Against the live metrics", "", *_live_section(analysis)]
    lines += ["", "CSV: " + ", ".join(f"`{c.name}`" for c in csvs), ""]
    markdown = folder / "report.md"
    markdown.write_text("\n".join(lines))
    return Report(folder, markdown, figs, csvs)


def write_identification_report(analysis: IdentificationAnalysis, folder: Path) -> Report:
    """Report of an identification run: steady-state points and fit, step response and fit."""
    folder.mkdir(parents=True, exist_ok=True)
    record = analysis.record
    figs = [
        figures.steady_state_fit(analysis, folder / "steady_state_fit.png"),
        figures.step_response_fit(analysis, folder / "step_response_fit.png"),
    ]
    points = folder / "steady_state_points.csv"
    with points.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(
            ["duty", "u_counts", "mean_flow_lpm", "std_flow_lpm", "start_s", "stop_s", "model_flow_lpm"]
        )
        for p in analysis.points:
            writer.writerow(
                [
                    p.duty,
                    p.duty * analysis.model.input_full_scale_counts,
                    p.mean_flow_lpm,
                    p.std_flow_lpm,
                    p.start_s,
                    p.stop_s,
                    float(analysis.model.steady_flow(p.duty)),
                ]
            )
    lines = [
        f"# Identification report: {record.name}",
        "",
        f"- bag: `{record.path}`",
        f"- curves from: {analysis.model_source}",
        f"- {len(analysis.segments)} constant-duty segments, {len(analysis.points)} steady-state points",
    ]
    if record.truncated:
        lines.append("- **truncated bag**: " + "; ".join(record.notes))
    lines += ["", _md_table(["quantity", "value"], [[k, _fmt(v)] for k, v in analysis.summary().items()]), ""]
    lines += ["## Figures", ""] + [f"![{f.stem}]({f.name})" for f in figs]
    lines += ["", f"CSV: `{points.name}`", ""]
    markdown = folder / "report.md"
    markdown.write_text("\n".join(lines))
    return Report(folder, markdown, figs, [points])

"""analyze BAG: the paper's figures and error table from a recorded run (offline, no ROS needed).

    analyze bags/samples/paper_mode                       # report in reports/paper_mode/
    analyze bags/samples/paper_mode --compare bags/samples/ilc --last 5
    analyze bags/samples/identification --out /tmp/ident
    analyze bags/samples/ilc --foxglove /tmp/ilc.mcap   # open in Foxglove with config/foxglove_layout.json

A bag cut short by a crash is analysed up to its last complete chunk; a bag that is not a run
of this project, or lacks a needed topic, is refused with a message naming what is missing.
A split bag (a directory of several MCAP files) is read whole; a periodic run is scored as
it streams (analysis.run_stream), so a days-long bag needs no more memory than an hour's.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..analysis.bag_reader import BagFormatError, RunRecord, bag_name, read_run
from ..analysis.identification_view import analyse_identification
from ..analysis.periods import RunAnalysis
from ..analysis.report import (
    METRICS_CSV,
    METRICS_CSV_B,
    Report,
    write_identification_report,
    write_run_report,
)
from ..analysis.run_stream import is_periodic, stream_run
from ..core.errors import PumpConfigError
from ..core.paths import repo_root

PROGRESS_MIN_BYTES = 2_000_000
"""Bags larger than this show reading progress on stderr."""


class ProgressPrinter:
    """Reading progress on stderr: a live percentage on a terminal, a line per quarter otherwise."""

    def __init__(self, label: str):
        self.label = label
        self.tty = sys.stderr.isatty()
        self.last = -1

    def __call__(self, fraction: float) -> None:
        percent = int(100 * min(max(fraction, 0.0), 1.0))
        step = 1 if self.tty else 25
        if percent // step == self.last // step and percent != 100:
            return
        if percent == self.last:
            return
        self.last = percent
        end = "\n" if (percent == 100 or not self.tty) else ""
        print(f"\rreading {self.label}: {percent:3d} %", end=end, file=sys.stderr, flush=True)


def _bag_bytes(path: Path) -> int:
    if path.is_file():
        return path.stat().st_size
    return sum(f.stat().st_size for f in path.glob("*") if f.is_file()) if path.is_dir() else 0


def _progress(path: Path, quiet: bool) -> ProgressPrinter | None:
    return None if quiet or _bag_bytes(path) < PROGRESS_MIN_BYTES else ProgressPrinter(path.name)


def _warn_truncated(record: RunRecord) -> None:
    if record.truncated:
        print(f"warning: {record.path} is truncated; " + "; ".join(record.notes), file=sys.stderr)


def load(path: Path, namespace: str | None, quiet: bool) -> RunRecord:
    """Read a whole bag into memory, with progress for large ones."""
    record = read_run(path, progress=_progress(path, quiet), namespace=namespace)
    _warn_truncated(record)
    return record


def load_periodic(
    path: Path, namespace: str | None, quiet: bool, last_n: int, metrics_csv: Path
) -> RunAnalysis:
    """Score a periodic run as its bag streams (each period's row straight into metrics_csv),
    with progress for large ones."""
    analysis = stream_run(path, last_n, _progress(path, quiet), namespace, metrics_csv)
    _warn_truncated(analysis.record)
    return analysis


def default_output(bag: Path, compare: Path | None) -> Path:
    """reports/<bag>[_vs_<bag>] in the checkout, else in the working directory."""
    root = repo_root() or Path.cwd()
    name = bag_name(bag) + (f"_vs_{bag_name(compare)}" if compare is not None else "")
    return root / "reports" / name


def run(args: argparse.Namespace) -> Report:
    """Analyse and write the report; raises BagFormatError / PumpConfigError on bad input."""
    bag = Path(args.bag)
    if not is_periodic(bag, args.namespace):
        record = load(bag, args.namespace, args.quiet)
        if args.compare:
            raise BagFormatError(
                f"{record.path}: --compare works on periodic runs; this is an identification run"
            )
        analysis = analyse_identification(record)
        out = Path(args.out) if args.out else default_output(bag, None)
        report = write_identification_report(analysis, out)
        for key, value in analysis.summary().items():
            print(f"{key:>22}: {value:.5g}")
        return report
    compare = Path(args.compare) if args.compare else None
    out = Path(args.out) if args.out else default_output(bag, compare)
    analysis = load_periodic(bag, args.namespace, args.quiet, args.last, out / METRICS_CSV)
    compared = None
    if compare is not None:
        compared = load_periodic(compare, args.namespace, args.quiet, args.last, out / METRICS_CSV_B)
    record, other = analysis.record, compared.record if compared is not None else None
    if args.foxglove:
        from ..analysis.foxglove_view import write_bag_view

        print(f"foxglove view: {write_bag_view(load(bag, args.namespace, args.quiet), args.foxglove)}")
    report = write_run_report(analysis, out, compared)
    summary = analysis.summary()
    print(f"{record.name}: last {analysis.last_n} of {analysis.period_count} periods")
    for key in (
        "mean_pct",
        "max_pct",
        "worst_max_pct",
        "t_max_s",
        "nrms_pct",
        "mean_flow_error_lpm",
        "pi_measured",
        "pi_target",
        "clipped_low_pct",
        "clipped_high_pct",
    ):
        line = f"{key:>22}: {summary[key]:10.4g}"
        if compared is not None:
            line += f"   {other.name}: {compared.summary()[key]:10.4g}"
        print(line)
    return report


def build_parser() -> argparse.ArgumentParser:
    """Command-line options."""
    parser = argparse.ArgumentParser(
        prog="analyze",
        description=__doc__.splitlines()[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="\n".join(__doc__.splitlines()[1:]),
    )
    parser.add_argument("bag", help="rosbag2 directory (or .mcap file) of a recorded run")
    parser.add_argument("--compare", metavar="BAG_B", help="a second run to put side by side")
    parser.add_argument("--out", metavar="DIR", help="report folder (default reports/<bag>)")
    parser.add_argument(
        "--last", type=int, default=10, metavar="N", help="periods in the summary (default 10)"
    )
    parser.add_argument("--namespace", help="rig namespace when the bag holds several (e.g. pump1)")
    parser.add_argument(
        "--foxglove",
        metavar="OUT.mcap",
        help="also write the run as the Foxglove view (config/foxglove_layout.json)",
    )
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress output")
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the `analyze` console script."""
    args = build_parser().parse_args(argv)
    try:
        report = run(args)
    except (BagFormatError, PumpConfigError) as exc:
        print(f"analyze: error: {exc}", file=sys.stderr)
        return 2
    print(f"report: {report.markdown}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

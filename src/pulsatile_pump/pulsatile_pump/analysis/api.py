"""One call from a recorded bag to its report folder (for the demo, scripts and notebooks).

    from pulsatile_pump.analysis.api import analyse_bag
    report = analyse_bag("bags/samples/paper_mode", "reports/paper_mode")
    print(report.markdown)
"""

from __future__ import annotations

from pathlib import Path

from .bag_reader import ProgressCallback, read_run
from .identification_view import analyse_identification
from .report import METRICS_CSV, METRICS_CSV_B, Report, write_identification_report, write_run_report
from .run_stream import is_periodic, stream_run


def analyse_bag(
    bag: str | Path,
    out: str | Path,
    last_n: int = 10,
    compare: str | Path | None = None,
    namespace: str | None = None,
    progress: ProgressCallback | None = None,
) -> Report:
    """Read, score and report a run (periodic or identification); raises BagFormatError on a bad bag.

    A periodic run is scored as its bag streams (every file of a split bag), in memory
    independent of its length."""
    if not is_periodic(bag, namespace):
        record = read_run(bag, progress=progress, namespace=namespace)
        return write_identification_report(analyse_identification(record), Path(out))
    out = Path(out)
    other = None
    if compare is not None:
        other = stream_run(compare, last_n, namespace=namespace, metrics_csv=out / METRICS_CSV_B)
    return write_run_report(stream_run(bag, last_n, progress, namespace, out / METRICS_CSV), out, other)

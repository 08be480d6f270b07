"""Offline analysis of recorded runs: curated bags, truncated bags, foreign bags, the report."""

from __future__ import annotations

import csv
import itertools
import os
import shutil
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest
from pulsatile_pump.analysis import bag_format as bf
from pulsatile_pump.analysis.bag_reader import BagFormatError, read_run
from pulsatile_pump.analysis.periods import analyse_run, reference_landmarks
from pulsatile_pump.analysis.sample_bags import ContractBagWriter, write_paper_mode_run
from pulsatile_pump.cli import analyze
from pulsatile_pump.core.paths import repo_root
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

SAMPLES = (repo_root() or Path.cwd()) / "bags" / "samples"
LIVE_TOLERANCE = 1e-9
"""Offline and live metrics come from the same samples: they must agree to rounding."""


@pytest.fixture(scope="module")
def long_paper_bag(tmp_path_factory) -> Path:
    """A paper-mode run long enough for several MCAP chunks (rosbags closes one per MiB)."""
    return write_paper_mode_run(tmp_path_factory.mktemp("bags") / "long_paper", periods=80)


@pytest.mark.parametrize("name", ["paper_mode", "ilc"])
def test_curated_bag_metrics_equal_the_live_supervisor_metrics(name):
    bag = SAMPLES / name
    if not bag.exists():
        pytest.skip(f"{bag} not generated (make sample-bags)")
    record = read_run(bag)
    analysis = analyse_run(record, last_n=5)
    live = analysis.compare_with_live()
    assert live is not None, "the curated bag must carry the live period_metrics"
    live_indices = {
        int(m.value["period_index"]) for m in record.period_metrics if m.value["period_index"] >= 0
    }
    assert {m.period_index for m in analysis.metrics} == live_indices, "every live period is analysed"
    assert live.matched_periods == len(analysis.metrics) >= 10
    assert not analysis.notes, f"a curated bag is complete: {analysis.notes}"
    for label in ("mean_pct", "max_pct", "t_max_s"):
        assert label in live.max_abs_difference, f"live metrics lack {label}"
    for label, difference in live.max_abs_difference.items():
        assert difference < LIVE_TOLERANCE, f"{label}: offline differs from live by {difference}"


def test_truncated_bag_is_analysed_up_to_its_cut(long_paper_bag, tmp_path):
    full = analyse_run(read_run(long_paper_bag))
    cut = tmp_path / "crashed"
    shutil.copytree(long_paper_bag, cut)
    mcap = next(cut.glob("*.mcap"))
    os.truncate(mcap, int(mcap.stat().st_size * 0.7))  # mid-chunk, summary and footer gone
    record = read_run(cut)
    assert record.truncated
    assert any("ends inside a record" in note for note in record.notes)
    analysis = analyse_run(record)
    kept = [m.period_index for m in analysis.metrics]
    assert 0 < len(kept) < len(full.metrics), "some but not all periods survive the cut"
    assert kept == list(range(len(kept))), "everything before the cut is kept, in order"
    assert record.flow_t_s[-1] < full.record.flow_t_s[-1]
    by_index = {m.period_index: m for m in full.metrics}
    for metrics in analysis.metrics:
        assert metrics.as_dict() == pytest.approx(
            by_index[metrics.period_index].as_dict(), rel=1e-12, abs=1e-12
        )


def test_recording_that_never_closed_is_read_without_metadata(long_paper_bag, tmp_path):
    cut = tmp_path / "no_metadata"
    shutil.copytree(long_paper_bag, cut)
    (cut / "metadata.yaml").unlink()
    record = read_run(cut)
    assert any("no metadata.yaml" in note for note in record.notes)
    assert len(analyse_run(record).metrics) == 80


def test_bag_cut_before_its_first_chunk_says_so(tmp_path):
    bag = write_paper_mode_run(tmp_path / "short", periods=3)
    mcap = next(bag.glob("*.mcap"))
    os.truncate(mcap, mcap.stat().st_size // 2)
    with pytest.raises(BagFormatError, match="before its first complete chunk"):
        read_run(bag)


def _foreign_bag(path: Path, topics: dict[str, str]) -> Path:
    store = get_typestore(Stores.ROS2_JAZZY)
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        for topic, msgtype in topics.items():
            connection = writer.add_connection(topic, msgtype, typestore=store)
            if msgtype == "std_msgs/msg/String":
                message = store.types[msgtype](data="hello")
            else:
                message = store.types[msgtype](data=1.0)
            writer.write(connection, 1_000, store.serialize_cdr(message, msgtype))
    return path


def test_foreign_bag_is_refused_naming_what_is_missing(tmp_path, capsys):
    bag = _foreign_bag(
        tmp_path / "chatter", {"/chatter": "std_msgs/msg/String", "/speed": "std_msgs/msg/Float64"}
    )
    with pytest.raises(BagFormatError) as info:
        read_run(bag)
    message = str(info.value)
    assert "not a pulsatile_pump run" in message and "`flow`" in message
    assert "/chatter (std_msgs/msg/String)" in message and "/speed" in message
    assert analyze.main([str(bag), "--out", str(tmp_path / "report")]) == 2
    assert "not a pulsatile_pump run" in capsys.readouterr().err
    assert not (tmp_path / "report").exists()


def test_wrong_type_on_a_contract_topic_is_named(tmp_path):
    bag = _foreign_bag(tmp_path / "wrong", {"/flow": "std_msgs/msg/Float64"})
    with pytest.raises(BagFormatError, match=r"/flow has type std_msgs/msg/Float64; the contract says"):
        read_run(bag)


def test_run_without_reference_is_refused_naming_it(tmp_path):
    with ContractBagWriter(tmp_path / "noref") as writer:
        writer.samples(bf.FLOW, np.arange(10) / 1000.0, np.full(10, 1e-5), 0.01)
        writer.vector(bf.PERIOD_START, [0.0, 0.0], 0.0, "period_index,start_time_s")
    with pytest.raises(BagFormatError, match="no `reference` topic"):
        read_run(tmp_path / "noref")


def test_missing_path_and_not_a_bag_are_clear(tmp_path):
    with pytest.raises(BagFormatError, match="no such bag"):
        read_run(tmp_path / "nowhere")
    (tmp_path / "empty").mkdir()
    with pytest.raises(BagFormatError, match="no metadata.yaml and no .mcap"):
        read_run(tmp_path / "empty")


def test_namespaced_rig_is_read(tmp_path):
    bag = write_paper_mode_run(tmp_path / "ns", periods=3, namespace="pump1")
    record = read_run(bag)
    assert record.namespace == "pump1"
    assert len(analyse_run(record).metrics) == 3
    with pytest.raises(BagFormatError, match="no `flow` topic in namespace 'pump2'"):
        read_run(bag, namespace="pump2")


def test_progress_reaches_one_and_only_grows(long_paper_bag):
    seen: list[float] = []
    read_run(long_paper_bag, progress=seen.append)
    assert seen and seen[-1] == 1.0
    assert all(b >= a for a, b in itertools.pairwise(seen))
    assert len(seen) > 2, "a long bag reports progress along the way"


def test_landmarks_of_a_sine_are_the_known_instants():
    t = np.arange(1000) / 1000.0
    marks = reference_landmarks(1.0 + 0.3 * np.sin(2 * np.pi * t), 1000.0)
    assert marks.peak_systole_s == pytest.approx(0.25, abs=1e-3)
    assert marks.end_systole_s == pytest.approx(0.5, abs=1e-3)  # steepest fall: no notch
    assert marks.end_diastole_s == pytest.approx(0.75, abs=1e-3)

    # systolic peak at 0.2 s and a dicrotic wave at 0.5 s (cyclic Gaussians): a notch between them
    def bump(centre: float, width: float) -> np.ndarray:
        return np.exp(-(((((t - centre + 0.5) % 1.0) - 0.5) / width) ** 2))

    notched = 0.8 + 0.6 * bump(0.2, 0.08) + 0.2 * bump(0.5, 0.1)
    marks = reference_landmarks(notched, 1000.0)
    notch = 200 + int(np.argmin(notched[200:500]))
    foot = 500 + int(np.argmin(notched[500:]))
    assert marks.peak_systole_s == pytest.approx(0.2, abs=1e-3)
    assert marks.end_systole_s == pytest.approx(notch / 1000.0, abs=1e-3)
    assert marks.end_diastole_s == pytest.approx(foot / 1000.0, abs=1e-3)
    assert 0.3 < marks.end_systole_s < 0.45 and marks.end_diastole_s > 0.7


def test_duty_use_and_pulsatility_match_the_recorded_samples():
    bag = SAMPLES / "paper_mode"
    if not bag.exists():
        pytest.skip("curated bag missing")
    record = read_run(bag)
    analysis = analyse_run(record)
    period, metrics = analysis.periods[-1], analysis.metrics[-1]
    window = (record.duty_t_s >= period.start_time_s - 5e-4) & (
        record.duty_t_s < period.start_time_s + 1 - 5e-4
    )
    duty = record.duty[window]
    assert metrics.clipped_low_pct == pytest.approx(100 * np.mean(duty <= 0.5 / 255))
    assert metrics.duty_max == pytest.approx(duty.max())
    assert metrics.pi_target == pytest.approx(0.53, abs=0.01)  # the fistula waveform's PI
    assert metrics.nrms_pct == pytest.approx(100 * metrics.rms_lpm / 0.9, rel=1e-9)


def test_report_folder_has_markdown_figures_and_csv(tmp_path, capsys):
    bag = SAMPLES / "paper_mode"
    if not bag.exists():
        pytest.skip("curated bag missing")
    out = tmp_path / "report"
    assert analyze.main([str(bag), "--out", str(out), "--last", "5"]) == 0
    assert f"report: {out / 'report.md'}" in capsys.readouterr().out
    text = (out / "report.md").read_text()
    assert "| metric | unit | value |" in text and "## Against the live metrics" in text
    for figure in ("flow_period.png", "input_period.png", "error_per_period.png"):
        image = mpimg.imread(out / figure)
        assert image.shape[0] > 200 and image.shape[1] > 300
        assert f"]({figure})" in text
    rows = list(csv.DictReader((out / "period_metrics.csv").open()))
    assert len(rows) == 20 and float(rows[0]["period_index"]) == 0
    period = list(csv.DictReader((out / "aligned_period.csv").open()))
    assert len(period) == 1000 and {"reference_lpm", "measured_lpm", "filtered_lpm", "duty_applied"} <= set(
        period[0]
    )


def test_two_bags_side_by_side(tmp_path):
    a, b = SAMPLES / "paper_mode", SAMPLES / "ilc"
    if not (a.exists() and b.exists()):
        pytest.skip("curated bags missing")
    out = tmp_path / "cmp"
    assert analyze.main([str(a), "--compare", str(b), "--out", str(out), "--quiet"]) == 0
    text = (out / "report.md").read_text()
    assert "## Side by side: paper_mode vs ilc" in text
    assert (out / "compare_error_per_period.png").exists() and (out / "compare_flow_period.png").exists()
    ilc = analyse_run(read_run(b), 5).summary()
    paper = analyse_run(read_run(a), 5).summary()
    assert ilc["max_pct"] < paper["max_pct"], "learning beats the fixed feed-forward on the same rig"


def test_identification_bag_gets_the_fits(tmp_path):
    bag = SAMPLES / "identification"
    if not bag.exists():
        pytest.skip("curated bag missing")
    out = tmp_path / "ident"
    assert analyze.main([str(bag), "--out", str(out), "--quiet"]) == 0
    text = (out / "report.md").read_text()
    assert "steady_state_fit.png" in text and "step_response_fit.png" in text
    points = list(csv.DictReader((out / "steady_state_points.csv").open()))
    assert len(points) >= 4
    # the fitted static curve passes through its own steady-state points
    for row in points:
        assert float(row["model_flow_lpm"]) == pytest.approx(float(row["mean_flow_lpm"]), abs=0.02)


def test_real_recorder_bag_cut_by_a_crash_keeps_its_live_metrics(tmp_path):
    """The curated paper-mode bag is bag_recorder's own output (small chunks): cut it mid-file."""
    bag = SAMPLES / "paper_mode"
    if not bag.exists():
        pytest.skip("curated bag missing")
    cut = tmp_path / "crashed"
    shutil.copytree(bag, cut)
    mcap = next(cut.glob("*.mcap"))
    os.truncate(mcap, int(mcap.stat().st_size * 0.6))
    record = read_run(cut)
    assert record.truncated
    analysis = analyse_run(record)
    assert 5 <= len(analysis.metrics) < 20
    assert any("left out" in note for note in analysis.notes), "the period cut by the crash is named"
    live = analysis.compare_with_live()
    assert live.matched_periods == len(analysis.metrics)
    assert max(live.max_abs_difference.values()) < LIVE_TOLERANCE


def test_one_call_api_writes_the_report(tmp_path):
    from pulsatile_pump.analysis.api import analyse_bag

    bag = SAMPLES / "ilc"
    if not bag.exists():
        pytest.skip("curated bag missing")
    report = analyse_bag(bag, tmp_path / "r", last_n=3)
    assert report.markdown.exists() and len(report.figures) == 3 and len(report.csv_files) == 2


def test_cli_shows_progress_on_long_bags(long_paper_bag, tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(analyze, "PROGRESS_MIN_BYTES", 0)  # the fixture bag counts as long
    assert analyze.main([str(long_paper_bag), "--out", str(tmp_path / "r")]) == 0
    err = capsys.readouterr().err
    assert "reading long_paper:  25 %" in err and "reading long_paper: 100 %" in err
    assert analyze.main([str(long_paper_bag), "--out", str(tmp_path / "q"), "--quiet"]) == 0
    assert "reading" not in capsys.readouterr().err


def test_cut_identification_bag_falls_back_to_the_recorded_model(tmp_path):
    """The fit needs the whole programme; a bag cut by a crash still gets its figures, from the model."""
    from pulsatile_pump.analysis.identification_view import analyse_identification

    bag = SAMPLES / "identification"
    if not bag.exists():
        pytest.skip("curated bag missing")
    cut = tmp_path / "cut"
    shutil.copytree(bag, cut)
    mcap = next(cut.glob("*.mcap"))
    os.truncate(mcap, int(mcap.stat().st_size * 0.5))  # in the staircase: lead-in and steps cut off
    analysis = analyse_identification(read_run(cut))
    assert analysis.record.truncated
    assert analysis.model_source.startswith("model recorded")
    assert any("refused" in note for note in analysis.notes)
    assert len(analysis.points) >= 3
    assert analysis.steady_rms_lpm < 0.05  # the recorded (paper) model is the simulated rig's plant

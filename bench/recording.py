"""Benchmark: does the recording hold? Samples produced vs recorded, split bags, a simulated day.

Parts (each merges its results into bench/results/recording.json, so they can run apart):
  speeds   lockstep graph at 1x, 10x and as fast as it goes, idle and with both cores loaded by
           another process: flow samples the pump produced vs samples in the bag, bag files.
           The fastest run lasts one simulated hour (hourly split: one file) and its bag is
           analysed (`analyze` peak RSS and time).
  day      24 simulated hours (faster than real time) with slow pump-gain drift, hourly files:
           wall time, bag size per hour, peak RSS per node at hours 1 and 24, then `analyze` of
           the whole bag (peak RSS, time) beside that of its first hour.
  kill     the recorder SIGKILLed just after it began a new file (real-time pacing): what the
           recovered bag lost before the kill, and that the finished files are untouched.
Every run reports the flow in the loop (true flow, before the sensor) beside the measured flow
(mean over the recorded periods, from sim_pump's and the supervisor's reports).

    nice -n 10 python bench/recording.py --part speeds
    nice -n 10 python bench/recording.py --part day [--hours 24] [--workdir DIR]
    nice -n 10 python bench/recording.py --part kill
    nice -n 10 python bench/recording.py --part analyze --bag DIR/day_24h   # a kept day bag again
Uses ROS_DOMAIN_ID BENCH_RECORDING_DOMAIN (default 172), loopback only.
"""

from __future__ import annotations

import sys
from pathlib import Path

# bench/ first on sys.path would shadow python-control with bench/control.py
sys.path = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

import argparse  # noqa: E402
import json  # noqa: E402
import os  # noqa: E402
import resource  # noqa: E402
import signal  # noqa: E402
import subprocess  # noqa: E402
import tempfile  # noqa: E402
import threading  # noqa: E402
import time  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results"
OUT = RESULTS / "recording.json"
HOUR_S = 3600.0
CORE_LOAD = r"""
import os, sys, time
deadline = time.monotonic() + float(sys.argv[1])
os.fork()
while time.monotonic() < deadline:
    sum(i * i for i in range(10000))
"""


def merge_results(part: str, value) -> None:
    """Write one part into recording.json, keeping the others."""
    RESULTS.mkdir(parents=True, exist_ok=True)
    data = json.loads(OUT.read_text()) if OUT.exists() else {}
    data[part] = value
    data["runs"] = runs_table(data)
    OUT.write_text(json.dumps(data, indent=2))


RUN_KEYS = ("speed", "loaded", "hours", "periods", "samples_produced", "samples_recorded", "bag_files",
            "speed_x_real_time", "wall_s", "recorder_timeouts", "true_mean_flow_lpm",
            "measured_mean_flow_lpm", "analyze_peak_rss_mib", "analyze_s")


def runs_table(data: dict) -> list[dict]:
    """One row per run: the speed runs and the day, with analyze's peak RSS for the 1-h and 24-h bags."""
    rows = [dict(r, hours=r.get("analysed_hours", r["periods"] / HOUR_S)) for r in data.get("speeds", [])]
    day = data.get("day")
    if day:
        whole = day.get("analyze_whole", {})
        rows.append(dict(day, analyze_peak_rss_mib=whole.get("analyze_peak_rss_mib"),
                         analyze_s=whole.get("analyze_s")))
    return [{k: r.get(k) for k in RUN_KEYS} for r in rows]


def rss_mib(pid: int) -> float | None:
    """Resident set size of a process (MiB), from /proc (None once it has ended)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return float(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def load_both_cores(seconds: float) -> subprocess.Popen:
    """Another process (and its forked twin) spinning on both cores; ends by itself."""
    return subprocess.Popen([sys.executable, "-c", CORE_LOAD, str(seconds)], start_new_session=True)


def stop_load(load: subprocess.Popen | None) -> None:
    if load is not None and load.poll() is None:
        os.killpg(load.pid, signal.SIGTERM)
        load.wait(10)


def bag_files(bag: Path) -> list[Path]:
    from pulsatile_pump.bag.mcap_bag import bag_files as files

    return files(bag)


def recorded_flow_samples(bag: Path) -> tuple[int, int]:
    """(flow samples, sample-clock gaps) in the bag, every file, decoded by type (rosbags)."""
    import numpy as np
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    count, gaps, last = 0, 0, None
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        flow = [c for c in reader.connections if c.topic.endswith("/flow")]
        for connection, _, raw in reader.messages(connections=flow):
            msg = reader.deserialize(raw, connection.msgtype)
            if hasattr(msg, "flow_m3_per_s"):  # FlowSamples (the std_msgs layout before it: [time; flow])
                t = msg.rig_time_s + np.arange(len(msg.flow_m3_per_s)) * msg.sample_period_s
            else:
                t = np.asarray(msg.data[: msg.layout.dim[1].size])
            if last is not None and t.size and t[0] - last > 1.5e-3:
                gaps += 1
            count += t.size
            last = float(t[-1]) if t.size else last
    return count, gaps


def analyze_once(bag: Path, out: Path) -> dict:
    """`analyze BAG` as its own process: wall time and peak RSS.

    The peak comes from GNU time (%M) around the process: a child forked straight from this
    bench would report the bench's own RSS at the fork as its maximum (ru_maxrss keeps the
    high-water mark from before the exec)."""
    started = time.monotonic()
    done = subprocess.run(
        ["/usr/bin/time", "-f", "peak_rss_kib=%M", sys.executable, "-m", "pulsatile_pump.cli.analyze",
         str(bag), "--out", str(out), "-q"],
        capture_output=True, text=True,
    )
    peak = [line for line in done.stderr.splitlines() if line.startswith("peak_rss_kib=")]
    return {
        "analyze_s": round(time.monotonic() - started, 2),
        "analyze_peak_rss_mib": round(int(peak[-1].split("=")[1]) / 1024.0, 1) if peak else None,
        "analyze_exit_code": done.returncode,
        "analyze_output_tail": done.stdout.strip().splitlines()[-3:],
    }


class NodeMemory:
    """RSS of every node process every few seconds, with the simulated time it was taken at."""

    def __init__(self, graph, monitor, every_s: float = 5.0):
        self.graph, self.monitor, self.every_s = graph, monitor, every_s
        self.samples: list[tuple[float, dict[str, float]]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def start(self) -> None:
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(self.every_s):
            sim_s = float(self.monitor.status.get("sim_pump", {}).get("time_s", 0.0))
            row = {n: rss_mib(p.pid) for n, p in self.graph.processes.items() if p.poll() is None}
            self.samples.append((sim_s, {n: v for n, v in row.items() if v is not None}))

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=10)

    def at_hour(self, hour: float) -> dict[str, float]:
        """Peak RSS per node over the simulated hour ending at `hour`."""
        rows = [r for s, r in self.samples if (hour - 1) * HOUR_S <= s <= hour * HOUR_S + 60]
        nodes = {n for r in rows for n in r}
        return {n: round(max(r.get(n, 0.0) for r in rows), 1) for n in sorted(nodes)}


def run_graph_once(
    periods: int, max_speed: float, loaded: bool, bag: Path, *, drift: bool = False, split_s: float = HOUR_S,
    memory: bool = False,
) -> dict:
    """One lockstep run with the recorder; returns the row for `runs` (and memory samples)."""
    from pulsatile_pump.cli.run_graph import Graph, GraphMonitor, GraphOptions

    pump = {"max_speed": float(max_speed), "update_timeout_s": 30.0}
    if drift:
        pump.update({"rig.gain_drift_fraction": 0.05, "rig.gain_drift_time_constant_s": 6 * HOUR_S})
    options = GraphOptions(
        periods=periods, bag_path=str(bag), log_dir=str(bag.with_name(bag.name + "_logs")),
        node_parameters={"sim_pump": pump, "bag_recorder": {"max_bagfile_duration_s": split_s}},
    )
    graph = Graph(options)
    monitor = GraphMonitor(node_name="recording_bench")
    recorder_memory = NodeMemory(graph, monitor) if memory else None
    load = load_both_cores(periods / max(max_speed, 20.0) + 600.0) if loaded else None
    started = time.monotonic()
    try:
        graph.start(lambda: monitor.wait_for_publishers(("period_metrics",), 60.0))
        if recorder_memory is not None:
            recorder_memory.start()
        finished = monitor.wait_for_status(
            "sim_pump", lambda s: s.get("state") == "finished", periods / max(max_speed, 0.5) * 4 + 3600
        )
        wall_s = time.monotonic() - started
        monitor.wait_for_recorder(120.0)
        time.sleep(1.5)  # a last status round
        status = {k: dict(v) for k, v in monitor.status.items()}
    finally:
        stop_load(load)
        if recorder_memory is not None:
            recorder_memory.stop()
        graph.stop(timeout_s=120.0)
        monitor.close()
    produced = int(status.get("sim_pump", {}).get("sample_index", 0))
    recorded, gaps = recorded_flow_samples(bag)
    metrics = monitor.metrics
    pump_status = status.get("sim_pump", {})
    row = {
        "speed": "fastest" if max_speed == 0 else f"{max_speed:g}x",
        "loaded": loaded,
        "periods": periods,
        "finished": finished is not None,
        "wall_s": round(wall_s, 1),
        "speed_x_real_time": round(float(status.get("sim_pump", {}).get("speed_x_real_time", 0.0)), 1),
        "samples_produced": produced,
        "samples_recorded": recorded,
        "recorded_gaps": gaps,
        "recorder_timeouts": status.get("sim_pump", {}).get("recorder_timeouts"),
        "bag_files": len(bag_files(bag)),
        "bag_bytes": sum(p.stat().st_size for p in bag_files(bag)),
        "true_mean_flow_lpm": _round(pump_status.get("true_flow_mean_lpm")),
        "measured_mean_flow_lpm": _round(pump_status.get("measured_flow_mean_lpm")),
        "mean_error_pct_last_10": _mean([m.get("mean_pct") for m in metrics[-10:]]),
        "analyze_peak_rss_mib": None,
    }
    if recorder_memory is not None:
        row["_memory"] = recorder_memory
    return row


def _round(value) -> float | None:
    return None if value is None else round(float(value), 5)


def _mean(values) -> float | None:
    values = [float(v) for v in values if v is not None]
    return round(sum(values) / len(values), 5) if values else None


def part_speeds(workdir: Path, short_s: int) -> list[dict]:
    rows = []
    for loaded in (False, True):
        for speed, periods in ((1.0, short_s), (10.0, 10 * short_s), (0.0, int(HOUR_S))):
            bag = workdir / f"bag_{'loaded' if loaded else 'idle'}_{speed:g}"
            row = run_graph_once(periods, speed, loaded, bag)
            if periods == int(HOUR_S):
                row.update(analyze_once(bag, workdir / f"report_{bag.name}"))
                row["analysed_hours"] = 1
            rows.append(row)
            print(json.dumps(row), flush=True)
    return rows


def part_day(workdir: Path, hours: float) -> dict:
    bag = workdir / f"day_{hours:g}h"
    row = run_graph_once(int(hours * HOUR_S), 0.0, False, bag, drift=True, memory=True)
    memory = row.pop("_memory")
    files = bag_files(bag)
    day = {
        **row,
        "hours": hours,
        "bag_bytes_per_file": [p.stat().st_size for p in files],
        "bag_mib_per_hour_mean": round(sum(p.stat().st_size for p in files) / hours / 2**20, 2),
        "peak_rss_mib_hour_1": memory.at_hour(1),
        "peak_rss_mib_last_hour": memory.at_hour(hours),
        "rss_samples": len(memory.samples),
    }
    merge_results("day", day)
    day.update(analyze_day(bag, workdir))
    merge_results("day", day)
    return day


def analyze_day(bag: Path, workdir: Path) -> dict:
    """`analyze` of the whole day bag and of its first hourly file: peak RSS and time of each."""
    whole = analyze_once(bag, workdir / "report_day")
    first_hour = analyze_once(bag_files(bag)[0], workdir / "report_day_h1")
    return {"analyze_whole": whole, "analyze_first_hour_file": first_hour,
            "analyze_peak_rss_mib": whole["analyze_peak_rss_mib"]}


def part_analyze(bag: Path, workdir: Path) -> dict:
    """Only the analysis of a day bag kept by an earlier `--part day --workdir` (the run itself
    takes an hour or more): merged into the `day` results."""
    data = json.loads(OUT.read_text()) if OUT.exists() else {}
    day = {**data.get("day", {}), **analyze_day(bag, workdir)}
    merge_results("day", day)
    return day


def part_kill(workdir: Path, split_s: float = 3.0) -> dict:
    """Real-time graph, files of split_s s; SIGKILL the recorder 0.3 s after its third file began
    (bench/graph.py's measurement); the finished files must be untouched by the kill and recovery."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("bench_graph", Path(__file__).with_name("graph.py"))
    bench_graph = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench_graph)
    sizes: dict[str, int] = {}

    def after_third_file_began(bag: Path) -> None:
        deadline = time.monotonic() + 60
        while len(list(bag.glob("*.mcap"))) < 3 and time.monotonic() < deadline:
            time.sleep(0.01)
        time.sleep(0.3)
        sizes.update({p.name: p.stat().st_size for p in bag.glob("*.mcap")})

    result = bench_graph.sigkill_loss(workdir, recorder={"max_bagfile_duration_s": split_s},
                                      before_kill=after_third_file_began)
    bag = workdir / "bag_killed"
    finished = sorted(sizes)[:-1]
    result.update({
        "split_s": split_s,
        "files_at_kill": len(sizes),
        "files_after_recovery": len(bag_files(bag)),
        "finished_files_untouched": all((bag / n).stat().st_size == sizes[n] for n in finished),
    })
    merge_results("recorder_sigkill_at_split", result)
    return result


def print_table(rows: list[dict]) -> None:
    columns = ("speed", "loaded", "samples_produced", "samples_recorded", "bag_files", "speed_x_real_time",
               "true_mean_flow_lpm", "measured_mean_flow_lpm", "analyze_peak_rss_mib")
    print(" ".join(f"{c:>22}" for c in columns))
    for row in rows:
        print(" ".join(f"{row.get(c)!s:>22}" for c in columns))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--part", choices=("speeds", "day", "kill", "analyze", "all"), default="all")
    parser.add_argument("--hours", type=float, default=24.0)
    parser.add_argument("--short-s", type=int, default=30, help="simulated s of the 1x run (10x: ten times)")
    parser.add_argument("--workdir", default="", help="keep bags here (default a temporary folder)")
    parser.add_argument("--bag", default="", help="--part analyze: the day bag to analyse")
    args = parser.parse_args(argv)
    os.environ["ROS_DOMAIN_ID"] = os.environ.get("BENCH_RECORDING_DOMAIN", "172")
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    resource.setrlimit(resource.RLIMIT_CORE, (0, 0))
    with tempfile.TemporaryDirectory(prefix="recording_bench_") as tmp:
        workdir = Path(args.workdir) if args.workdir else Path(tmp)
        workdir.mkdir(parents=True, exist_ok=True)
        if args.part in ("speeds", "all"):
            rows = part_speeds(workdir, args.short_s)
            merge_results("speeds", rows)
            print_table(rows)
        if args.part in ("kill", "all"):
            print(json.dumps(part_kill(workdir), indent=2))
        if args.part in ("day", "all"):
            print(json.dumps(part_day(workdir, args.hours), indent=2))
        if args.part == "analyze":
            if not args.bag:
                parser.error("--part analyze needs --bag DIR (a day bag kept with --workdir)")
            result = part_analyze(Path(args.bag), workdir)
            print(json.dumps({k: result[k] for k in ("analyze_whole", "analyze_first_hour_file")}, indent=2))
    print(f"wrote {OUT}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

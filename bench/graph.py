"""Benchmark: the simulated node graph as separate processes (run_graph's Graph).

Measures, on this machine, for the lockstep graph (recorder on):
  speed          simulated seconds per wall second from sim_pump's first sample to its last
  flow delivery  samples the supervisor and the recorder got per wall second, and loss/gaps
  recorder CPU   its process CPU time over the run's wall time (share of one core), and every node's
  latency        period boundary (last sample of a period out) -> the supervisor's update back in
                 sim_pump (the lockstep wait), mean and max; the supervisor's own compute time
and for a real-time run the delivered flow rate against the 1 kHz sample clock.
Writes bench/results/graph.json. Uses ROS_DOMAIN_ID 85, loopback only.

    python bench/graph.py [--periods 40] [--realtime-s 5]
"""

from __future__ import annotations

import sys
from pathlib import Path

# Run as a script, bench/ comes first on sys.path and bench/control.py would shadow
# python-control (imported by the core): drop the folder before importing the core.
sys.path = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

import argparse  # noqa: E402
import json  # noqa: E402
import os  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results"
CLOCK_TICKS = os.sysconf("SC_CLK_TCK")


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process (s), from /proc."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLOCK_TICKS


def bag_flow(bag: Path) -> tuple[int, int, int, float]:
    """(samples, gaps, missing samples, first sample time s) of the recorded flow, from the bag."""
    import numpy as np
    from pulsatile_pump.bag.mcap_bag import read_messages
    from rclpy.serialization import deserialize_message

    from pulsatile_pump import ros_interface as ri

    times = [
        ri.unpack_samples(deserialize_message(d, ri.FLOW_TYPE))[0]
        for _, _, d in read_messages(bag, "/flow")
    ]
    if not times:
        return 0, 0, 0, float("nan")
    t = np.concatenate(times)
    steps = np.diff(t)
    dt = float(np.median(steps))
    jumps = steps[steps > 1.5 * dt]
    return int(t.size), int(jumps.size), int(np.sum(np.round(jumps / dt) - 1)), float(t[0])


def run_once(periods: int, mode: str, workdir: Path, seconds: float = 0.0) -> dict:
    from pulsatile_pump.cli.run_graph import Graph, GraphMonitor, GraphOptions
    bag = workdir / f"bag_{mode}"
    graph = Graph(GraphOptions(periods=periods, mode=mode, bag_path=str(bag)))
    monitor = GraphMonitor()
    try:
        graph.start(lambda: monitor.wait_for_publishers(("period_metrics",), 60.0))
        # sim_pump's first status goes out with its first block: measure from there
        first = monitor.wait_for_status("sim_pump", lambda s: True, 60.0) or {}
        started = time.monotonic()
        cpu0 = {n: cpu_seconds(p.pid) for n, p in graph.processes.items()}
        if mode == "lockstep":
            monitor.wait_for_periods(periods, 600.0)
        else:
            time.sleep(seconds)
        wall = time.monotonic() - started  # CPU over the run itself (the recorder may still drain)
        cpu = {n: cpu_seconds(p.pid) - cpu0[n] for n, p in graph.processes.items()}
        if mode == "lockstep":
            monitor.wait_for_status("sim_pump", lambda s: s.get("state") == "finished", 10.0)
            monitor.wait_for_recorder(60.0)  # as run_graph does before a clean stop
        time.sleep(1.2)  # one more status round from every node
        last = dict(monitor.status.get("sim_pump", {}))
        sup = dict(monitor.status.get("run_to_run_supervisor", {}))
    finally:
        graph.stop()
        monitor.close()
    samples, gaps, missing, first_time = bag_flow(bag)
    published = int(last.get("sample_index", 0))
    rows = monitor.metrics
    compute = [r["compute_ms"] for r in rows if r.get("complete") == 1.0]
    if mode == "lockstep":
        speed = float(last.get("speed_x_real_time", 0.0))
    else:  # simulated time advanced over the measured window
        speed = (float(last.get("time_s", 0.0)) - float(first.get("time_s", 0.0))) / (wall + 1.2)
    return {
        "mode": mode,
        "periods": len(rows),
        "sim_seconds": float(last.get("time_s", 0.0)),
        "speed_x_real_time": speed,
        "samples_published": published,
        "supervisor_samples": int(sup.get("samples_received", 0)),
        "recorder_samples": samples,
        "recorder_gaps": gaps,
        "recorder_missing_samples": missing,
        "first_recorded_sample_s": first_time,
        "loss_fraction": missing / (samples + missing) if samples else None,
        "delivered_rate_samples_per_wall_s": speed * 1000.0 * (1.0 - missing / (samples + missing or 1)),
        "cpu_share_of_one_core": {n: c / wall for n, c in cpu.items()},
        "lockstep_update_latency_mean_ms": last.get("update_latency_mean_ms"),
        "lockstep_update_latency_max_ms": last.get("update_latency_max_ms"),
        "lockstep_timeouts": last.get("lockstep_timeouts"),
        "supervisor_compute_mean_ms": sum(compute) / len(compute) if compute else None,
        "supervisor_compute_max_ms": max(compute) if compute else None,
    }


def sigkill_loss(workdir: Path, seconds: float = 4.0, recorder: dict | None = None, before_kill=None) -> dict:
    """Real-time graph; SIGKILL the recorder; recover the bag; how much flow before the kill is lost.

    recorder: extra bag_recorder parameters; before_kill(bag): waits for the moment to kill
    (default: `seconds` after the pump's first status)."""
    from pulsatile_pump.bag.mcap_bag import recover
    from pulsatile_pump.cli.run_graph import Graph, GraphMonitor, GraphOptions

    from pulsatile_pump import ros_interface as ri

    bag = workdir / "bag_killed"
    graph = Graph(GraphOptions(periods=0, mode="realtime", bag_path=str(bag),
                               node_parameters={"bag_recorder": dict(recorder or {})}))
    monitor = GraphMonitor()
    newest = {"t": 0.0}

    def on_flow(msg) -> None:
        newest["t"] = float(ri.unpack_samples(msg)[0][-1])

    monitor.node.create_subscription(ri.FLOW_TYPE, ri.FLOW, on_flow, ri.STREAM_QOS)
    try:
        graph.start(lambda: monitor.wait_for_publishers(("period_metrics",), 60.0))
        monitor.wait_for_status("sim_pump", lambda s: True, 60.0)
        if before_kill is None:
            time.sleep(seconds)
        else:
            before_kill(bag)
        graph.processes["bag_recorder"].kill()
        at_kill = newest["t"]
        graph.processes["bag_recorder"].wait()
    finally:
        graph.stop()
        monitor.close()
    recover(bag)
    samples, gaps, _, _ = bag_flow(bag)
    import numpy as np
    from pulsatile_pump.bag.mcap_bag import read_messages
    from rclpy.serialization import deserialize_message

    last = max(
        (
            float(ri.unpack_samples(deserialize_message(d, ri.FLOW_TYPE))[0][-1])
            for _, _, d in read_messages(bag, "/flow")
        ),
        default=float("nan"),
    )
    return {
        "flow_time_at_kill_s": at_kill,
        "last_recovered_sample_s": last,
        "lost_before_kill_s": float(np.round(at_kill - last, 3)),
        "recovered_samples": samples,
        "gaps": gaps,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--periods", type=int, default=1000)
    parser.add_argument("--realtime-s", type=float, default=5.0)
    args = parser.parse_args(argv)
    os.environ["ROS_DOMAIN_ID"] = os.environ.get("BENCH_GRAPH_DOMAIN", "85")
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    with tempfile.TemporaryDirectory() as tmp:
        lockstep = run_once(args.periods, "lockstep", Path(tmp))
        realtime = run_once(0, "realtime", Path(tmp), args.realtime_s)
        killed = sigkill_loss(Path(tmp))
    realtime["delivered_rate_vs_sample_clock"] = (
        realtime["recorder_samples"] / realtime["sim_seconds"] if realtime["sim_seconds"] else None
    )
    print(f"{'measure':<48} {'lockstep':>12} {'realtime':>12}")
    lines = [
        ("simulated s / wall s (goal >= 10 in lockstep)", "speed_x_real_time", "{:.1f}"),
        ("flow samples published by sim_pump", "samples_published", "{:d}"),
        ("flow samples at the supervisor (1 Hz status)", "supervisor_samples", "{:d}"),
        ("flow samples recorded (read back from the bag)", "recorder_samples", "{:d}"),
        ("first recorded sample, s (realtime: before discovery)", "first_recorded_sample_s", "{:.3f}"),
        ("lost fraction within the recorded span", "loss_fraction", "{:.4f}"),
        ("gaps in the recorded sample clock", "recorder_gaps", "{:d}"),
        ("delivered flow rate, samples per wall s", "delivered_rate_samples_per_wall_s", "{:.0f}"),
        ("period end -> update back at the pump, mean ms", "lockstep_update_latency_mean_ms", "{:.2f}"),
        ("period end -> update back at the pump, max ms", "lockstep_update_latency_max_ms", "{:.2f}"),
        ("supervisor compute per period mean, ms", "supervisor_compute_mean_ms", "{:.2f}"),
    ]
    for label, key, fmt in lines:
        cells = []
        for result in (lockstep, realtime):
            value = result.get(key)
            cells.append(fmt.format(value) if isinstance(value, (int, float)) else "-")
        print(f"{label:<48} {cells[0]:>12} {cells[1]:>12}")
    for node in lockstep["cpu_share_of_one_core"]:
        cells = [f"{100 * r['cpu_share_of_one_core'].get(node, 0.0):.1f} %" for r in (lockstep, realtime)]
        print(f"{'CPU share of one core: ' + node:<48} {cells[0]:>12} {cells[1]:>12}")
    print(
        f"recorder SIGKILLed in a real-time run: flow up to {killed['flow_time_at_kill_s']:.3f} s was out, "
        f"the recovered bag ends at {killed['last_recovered_sample_s']:.3f} s "
        f"(lost {killed['lost_before_kill_s']:.3f} s; goal <= 1 s), {killed['gaps']} gaps"
    )
    RESULTS.mkdir(parents=True, exist_ok=True)
    out = RESULTS / "graph.json"
    out.write_text(
        json.dumps({"lockstep": lockstep, "realtime": realtime, "recorder_sigkill": killed}, indent=2)
    )
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

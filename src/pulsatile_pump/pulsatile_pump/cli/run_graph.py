"""run_graph: start the whole node graph, one process per node, and stop it cleanly.

For machines without `ros2 launch` (launch/sim.launch.py and rig.launch.py do the same on a
full Jazzy install). Every node gets its parameter files with --params-file; the graph runs
under an optional namespace; Ctrl-C (or the requested number of periods) stops the rig first,
then the controllers, then the recorder, so the bag is closed and readable.

    run_graph --periods 20                 simulated rig, lockstep, faster than real time
    run_graph --rig --namespace pump1      the real rig (arduino_bridge + flow_sensor)
    run_graph --twin --controller ilc      the rig's graph against its digital twin (docs/twin.md)

`Graph` is the same thing as a library (tests, bench, demo).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..bag.mcap_bag import default_bag_name
from ..core.errors import InfeasibleWaveformError, PumpConfigError
from ..core.paths import bags_dir, config_file
from .file_checks import CheckedFiles, check_files

NODE_MODULE = "pulsatile_pump.nodes.{}"
CLEAN_EXIT = (0, -signal.SIGTERM)
"""Exit codes of a clean stop (-SIGTERM: a node stopped while it was still starting)."""
STOP_ORDER = (
    "sim_pump",
    "arduino_bridge",
    "flow_sensor",
    "run_to_run_supervisor",
    "trajectory_generator",
    "bag_recorder",
)
"""The pump stops first, the recorder last (it keeps recording the shutdown)."""


@dataclass
class GraphOptions:
    """What to run. Paths default to the shipped config files."""

    sim: bool = True
    namespace: str = ""
    periods: int = 20
    mode: str = "lockstep"
    controller: str = "paper"
    record: bool = True
    bag_path: str = ""
    model_file: str = ""
    rig_file: str = ""
    graph_file: str = ""
    waveform_file: str = ""
    seed: int | None = None
    publish_clock: bool = True
    log_dir: str = ""
    sim_sensor: bool = False
    """Simulated rig only: flow through flow_sensor (source sim) from sim_pump's analog output."""
    twin: bool = False
    """The rig's graph (sim False) against the digital twin: the firmware ELF in simavr, the
    simulated plant and DAQ (twin.server); only the port and the DAQ source differ from --rig."""
    twin_config: str = ""
    twin_args: list[str] = field(default_factory=list)
    """Extra twin.server arguments (e.g. --firmware-clock-error-ppm 5000)."""
    bag_split_s: float = 0.0
    """A new bag file every this many seconds of bag time (rosbag2's max_bagfile_duration); 0 = one file."""
    remaps: dict[str, list[str]] = field(default_factory=dict)
    """Extra topic remaps per node, e.g. {"sim_pump": ["flow:=flow_in"]} (fault injection)."""
    node_parameters: dict[str, dict[str, Any]] = field(default_factory=dict)
    """Extra -p name:=value per node, e.g. {"sim_pump": {"rig.noise_rms_lpm": 0.0}}."""


def period_clock_problem(graph_file: str | Path) -> str:
    """Why a rig's parameter file cuts periods on the wrong clock ("" when it is right).

    The flow samples carry the DAQ's clock (sample k at k / rate from the task's start); the
    firmware's period events carry the Arduino's (micros since boot). The two never share an
    origin and differ in rate by up to 0.5 % (the Mega's resonator), so periods must be cut on
    the DAQ clock, from the sync pin on a DAQ input: one clock of periods per rig.
    """
    from ..core.yaml_io import read_ros_parameters

    sensor = read_ros_parameters(graph_file, "flow_sensor")
    bridge = read_ros_parameters(graph_file, "arduino_bridge")
    sync = str(sensor.get("sync_channel", ""))
    firmware_starts = bool(bridge.get("publish_period_start", True))
    if sync and firmware_starts:
        return (f"{graph_file}: flow_sensor.sync_channel = {sync!r} and arduino_bridge.publish_period_start "
                "= true: two clocks announce periods; set publish_period_start: false")
    if not sync:
        return (f"{graph_file}: flow_sensor.sync_channel is empty: periods would be cut on the firmware's "
                "clock while the flow carries the DAQ's (no common origin, up to 0.5 % rate apart); wire "
                "the sync pin 13 to a DAQ input, name it in sync_channel, set "
                "arduino_bridge.publish_period_start: false")
    return ""


class Graph:
    """The node processes of one rig (simulated or real)."""

    def __init__(self, options: GraphOptions, env: dict[str, str] | None = None):
        self.options = options
        self.env = dict(os.environ if env is None else env)
        self.env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        self.env["PYTHONUNBUFFERED"] = "1"
        o = options
        self.model_file = o.model_file or str(config_file("model.yaml"))
        self.rig_file = o.rig_file or str(config_file("sim_rig.yaml"))
        self.graph_file = o.graph_file or str(config_file("graph_sim.yaml" if o.sim else "graph_rig.yaml"))
        self.waveform_file = o.waveform_file or str(config_file("waveforms", "fistula_paper.yaml"))
        self.bag_path = Path(o.bag_path) if o.bag_path else bags_dir() / default_bag_name()
        self.log_dir = Path(o.log_dir) if o.log_dir else self.bag_path.with_name(self.bag_path.name + "_logs")
        self.twin_dir = self.log_dir / "twin"
        self.twin: subprocess.Popen | None = None
        self.processes: dict[str, subprocess.Popen] = {}
        self.exit_codes: dict[str, int] = {}
        self.final_status: dict[str, dict[str, Any]] = {}
        """The last `status` of each node before the stop (filled by run())."""
        self.checked_files: CheckedFiles | None = None

    def check_files(self) -> CheckedFiles:
        """Read and check every file the nodes will get, before any starts (cli/file_checks.py)."""
        if self.checked_files is None:
            given: dict[str, list[str]] = {}
            for node in self.node_names():
                for path in self.parameters(node)[0]:
                    given.setdefault(str(path), []).append(node)
            self.checked_files = check_files(
                model=self.model_file,
                rig=self.rig_file if self.options.sim else None,
                waveform=self.waveform_file,
                parameters=given,
                namespace=self.options.namespace,
                ros_parameter_files=True,
            )
        return self.checked_files

    # -- commands -----------------------------------------------------------------------------

    def node_names(self) -> list[str]:
        if self.options.sim:
            rig = ["sim_pump"] + (["flow_sensor"] if self.options.sim_sensor else [])
        else:
            rig = ["arduino_bridge", "flow_sensor"]
        return (
            (["bag_recorder"] if self.options.record else [])
            + ["trajectory_generator", "run_to_run_supervisor"]
            + rig
        )

    def parameters(self, node: str) -> tuple[list[str], dict[str, Any]]:
        """(parameter files, single overrides) of a node."""
        o = self.options
        files = [self.graph_file]
        params: dict[str, Any] = {}
        if node in ("trajectory_generator", "run_to_run_supervisor"):
            files.insert(0, self.model_file)
            params["waveform_file"] = self.waveform_file
        if node == "run_to_run_supervisor":
            params["controller"] = o.controller
            # a lockstep sim_pump waits at each boundary for the update; a realtime one and the
            # Arduino do not, so an update lands one boundary later (the ILC plans for that)
            params["ilc.update_delay_periods"] = 0 if (o.sim and o.mode == "lockstep") else 1
        if node == "sim_pump":
            files.insert(0, self.rig_file)
            params.update(mode=o.mode, max_periods=o.periods, publish_clock=o.publish_clock)
            params["min_flow_subscribers"] = 2 if o.record else 1
            if o.sim_sensor:
                params.update(publish_flow=False, analog_output=True)
            if o.seed is not None:
                params["rig.seed"] = int(o.seed)
        if o.twin and node == "arduino_bridge":
            params["port"] = str(self.twin_dir / "tty")
        if o.twin and node == "flow_sensor":
            params.update(source="twin", twin_socket=str(self.twin_dir / "daq.sock"))
        if node == "flow_sensor" and not o.sim:  # the DAQ's first sample reaches the recorder
            params["min_flow_subscribers"] = 2 if o.record else 1  # and the supervisor
        if node == "bag_recorder":
            params["bag_path"] = str(self.bag_path)
            run_files = [self.model_file, self.waveform_file, self.graph_file] + (
                [self.rig_file] if o.sim else []
            )
            params["run_files"] = run_files
            if o.bag_split_s > 0:
                params["max_bagfile_duration_s"] = float(o.bag_split_s)
            if not (o.sim and o.publish_clock):
                params["use_sim_time"] = False
        params.update(o.node_parameters.get(node, {}))
        return files, params

    def command(self, node: str) -> list[str]:
        files, params = self.parameters(node)
        cmd = [sys.executable, "-m", NODE_MODULE.format(node), "--ros-args"]
        if self.options.namespace:
            cmd += ["-r", f"__ns:=/{self.options.namespace.strip('/')}"]
        for remap in self.options.remaps.get(node, []):
            cmd += ["-r", remap]
        for path in files:
            cmd += ["--params-file", str(path)]
        if params:  # a file given last: it wins over the files before it (a -p would not)
            cmd += ["--params-file", str(self._override_file(node, params))]
        return cmd

    def _override_file(self, node: str, params: dict[str, Any]) -> Path:
        from ..core.yaml_io import write_ros_parameters

        self.log_dir.mkdir(parents=True, exist_ok=True)
        return write_ros_parameters(
            self.log_dir / f"{node}.overrides.yaml",
            params,
            f"run_graph overrides for {node}",
            node_name=f"/**/{node}",
        )

    # -- life cycle -----------------------------------------------------------------------------

    def start(self, before_rig=None, before_pump=None) -> None:
        """Start every node in its own process group (Ctrl-C reaches only run_graph).

        The rig's nodes start last, after before_rig() returns (e.g. once a monitor sees the
        supervisor), so nothing the rig publishes at full speed goes out before its readers;
        before_pump() runs between the flow sensor and the pump (a lockstep pump runs tens of
        times faster than real time: the sensor's flow must reach the recorder from the start).
        """
        self.check_files()
        self.log_dir.mkdir(parents=True, exist_ok=True)
        if self.options.twin:
            self.start_twin()
        rig_nodes = ("flow_sensor", "arduino_bridge", "sim_pump")  # the sensor before the pump
        for node in [n for n in self.node_names() if n not in rig_nodes]:
            self._start_node(node)
        if before_rig is not None and before_rig() is False and self.failed():
            return  # a controller node died: do not start the pump
        for node in [n for n in rig_nodes if n in self.node_names()]:
            if node == "sim_pump" and "flow_sensor" in self.processes and before_pump is not None:
                before_pump()
            self._start_node(node)

    def start_twin(self, timeout_s: float = 30.0) -> None:
        """The twin process first: the firmware's pty and the DAQ's socket must exist."""
        cmd = [sys.executable, "-m", "pulsatile_pump.twin.server", "--workdir", str(self.twin_dir)]
        if self.options.twin_config:
            cmd += ["--config", self.options.twin_config]
        cmd += list(self.options.twin_args)
        log = (self.log_dir / "twin.log").open("wb")
        self.twin = subprocess.Popen(cmd, env=self.env, stdout=log, stderr=subprocess.STDOUT,
                                     start_new_session=True)
        log.close()
        deadline = time.monotonic() + timeout_s
        while not (self.twin_dir / "daq.sock").exists():
            if self.twin.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"the twin did not start: {self.log('twin')[-2000:]}")
            time.sleep(0.05)

    def _start_node(self, node: str) -> None:
        log = (self.log_dir / f"{node}.log").open("wb")
        self.processes[node] = subprocess.Popen(
            self.command(node), env=self.env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True
        )
        log.close()

    def failed(self) -> dict[str, int]:
        """Nodes (and the twin) that ended by themselves (name -> exit code)."""
        ended = {n: p.returncode for n, p in self.processes.items() if p.poll() is not None}
        if self.twin is not None and self.twin.poll() is not None:
            ended["twin"] = self.twin.returncode
        return ended

    def stop(self, timeout_s: float = 15.0) -> dict[str, int]:
        """SIGTERM each node in STOP_ORDER, wait for it; SIGKILL only what does not end.

        SIGTERM rather than SIGINT: a running node ends the same quiet way on both, and one still
        importing ends silently on SIGTERM but with a KeyboardInterrupt traceback on SIGINT.
        """
        for node in STOP_ORDER:
            process = self.processes.get(node)
            if process is None:
                continue
            if process.poll() is None:
                process.send_signal(signal.SIGTERM)
                try:
                    process.wait(timeout_s)
                except subprocess.TimeoutExpired:
                    process.kill()
                    process.wait()
            self.exit_codes[node] = process.returncode
        if self.twin is not None:  # the rig's world last: it kept running while the nodes stopped
            if self.twin.poll() is None:
                self.twin.send_signal(signal.SIGTERM)
                try:
                    self.twin.wait(timeout_s)
                except subprocess.TimeoutExpired:
                    self.twin.kill()
                    self.twin.wait()
            self.exit_codes["twin"] = self.twin.returncode
        return self.exit_codes

    def log(self, node: str) -> str:
        path = self.log_dir / f"{node}.log"
        return path.read_text(errors="replace") if path.exists() else ""


class GraphMonitor:
    """An in-process node that collects `period_metrics` and `status` of one namespace."""

    def __init__(self, namespace: str = "", node_name: str = "run_graph_monitor"):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from std_msgs.msg import String

        from .. import ros_interface as ri

        if not rclpy.ok():
            rclpy.init()
        self._rclpy = rclpy
        self.node = Node(node_name, namespace="/" + namespace.strip("/") if namespace else "/")
        self.metrics: list[dict[str, float]] = []
        self.status: dict[str, dict[str, Any]] = {}
        self._lock = threading.Condition()
        self._ri = ri
        self.node.create_subscription(ri.PERIOD_METRICS_TYPE, ri.PERIOD_METRICS, self._on_metrics,
                                      ri.STREAM_QOS)
        self.node.create_subscription(String, ri.STATUS, self._on_status, ri.EVENT_QOS)
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._running = True
        self._thread.start()

    def _spin(self) -> None:
        while self._running and self._rclpy.ok():
            self.executor.spin_once(timeout_sec=0.1)

    def _on_metrics(self, msg) -> None:
        row = self._ri.unpack_labelled(msg)
        with self._lock:
            if row.get("period_index", -1) >= 0:
                self.metrics.append(row)
            self._lock.notify_all()

    def _on_status(self, msg) -> None:
        try:
            data = json.loads(msg.data)
        except json.JSONDecodeError:
            return
        with self._lock:
            self.status[str(data.get("node", "?"))] = data
            self._lock.notify_all()

    def wait_for_periods(self, count: int, timeout_s: float, on_row=None, abort=None) -> bool:
        """Wait until `count` periods are scored; on_row(row) for each new one; abort() -> stop."""
        deadline = time.monotonic() + timeout_s
        shown = 0
        with self._lock:
            while True:
                while on_row is not None and shown < len(self.metrics):
                    on_row(self.metrics[shown])
                    shown += 1
                if len(self.metrics) >= count:
                    return True
                if time.monotonic() > deadline or (abort is not None and abort()):
                    return False
                self._lock.wait(0.2)

    def wait_for_publishers(self, topics, timeout_s: float, count: int = 1, abort=None) -> bool:
        """Wait until each relative topic has `count` publishers discovered (then a little more)."""
        return self._wait_for_endpoints(self.node.count_publishers, topics, timeout_s, count, abort)

    def _wait_for_endpoints(self, counted, topics, timeout_s: float, count: int, abort) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and not (abort is not None and abort()):
            if all(counted(t) >= count for t in topics):
                time.sleep(0.3)  # discovery seen; give matching a moment
                return True
            time.sleep(0.05)
        return False

    def wait_for_subscribers(self, topics, timeout_s: float, count: int = 1, abort=None) -> bool:
        """Wait until each relative topic has `count` subscriptions discovered (then a little more)."""
        return self._wait_for_endpoints(self.node.count_subscribers, topics, timeout_s, count, abort)

    def wait_for_recorder(self, timeout_s: float) -> bool:
        """After the pump finished: wait until the recorder has every flow sample the pump sent."""
        pump = self.wait_for_status("sim_pump", lambda s: s.get("state") == "finished", min(timeout_s, 5.0))
        if pump is None:
            return False
        wanted = int(pump.get("sample_index", 0))
        done = self.wait_for_status(
            "bag_recorder", lambda s: int(s.get("flow_samples", 0)) >= wanted, timeout_s
        )
        return done is not None

    def wait_for_status(self, node: str, predicate, timeout_s: float) -> dict[str, Any] | None:
        deadline = time.monotonic() + timeout_s
        with self._lock:
            while time.monotonic() < deadline:
                status = self.status.get(node)
                if status is not None and predicate(status):
                    return status
                self._lock.wait(0.2)
        return None

    def close(self) -> None:
        self._running = False
        self._thread.join(timeout=2.0)
        self.node.destroy_node()


def format_row(row: dict[str, float]) -> str:
    """One line of the per-period error table."""
    return (
        f"{int(row['period_index']):>6d} {row['mean_pct']:8.2f} {row['max_pct']:8.2f} {row['t_max_s']:8.3f} "
        f"{row['mean_flow_error_lpm']:17.4f} {row['offset_duty']:11.4f}"
    )


TABLE_HEADER = (
    f"{'period':>6} {'mean %':>8} {'max %':>8} {'t_max s':>8} {'mean Q err l/min':>17} {'offset duty':>11}"
)


def run(
    options: GraphOptions, timeout_s: float | None = None, quiet: bool = False
) -> tuple[list[dict], Graph]:
    """Start the graph, print the error table as periods finish, stop it; returns (rows, graph)."""
    from ..ros_interface import default_to_loopback

    default_to_loopback()
    graph = Graph(options)
    graph.check_files()  # a bad file is refused before anything starts
    monitor = GraphMonitor(options.namespace)
    interrupted = False
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    started = time.monotonic()
    try:
        def died() -> bool:
            return bool(graph.failed())

        def controllers_seen() -> bool:
            """The supervisor publishes, and (when recording) the recorder's subscription to its
            metrics is discovered beside this monitor's: a lockstep run of a few periods lasts
            less than a late match, and a bag had none of them (test_graph, once in three runs)."""
            seen = monitor.wait_for_publishers(("period_metrics",), 60.0, abort=died)
            if options.record:
                seen = monitor.wait_for_subscribers(("period_metrics",), 60.0, count=2, abort=died) and seen
            return seen

        graph.start(
            controllers_seen,
            before_pump=lambda: monitor.wait_for_publishers(("flow",), 60.0, abort=died),
        )
        if not quiet:
            print(f"graph: {', '.join(graph.node_names())}; logs in {graph.log_dir}", flush=True)
            print(TABLE_HEADER, flush=True)
        wanted = options.periods if options.periods > 0 else 10**12
        limit = (
            timeout_s
            if timeout_s is not None
            else (60.0 + 30.0 * options.periods if options.periods else 1e12)
        )
        monitor.wait_for_periods(
            wanted,
            limit,
            None if quiet else (lambda r: print(format_row(r), flush=True)),
            abort=lambda: bool(graph.failed()),
        )
        if options.record and options.sim and options.periods > 0:
            monitor.wait_for_recorder(timeout_s=30.0)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)  # a second Ctrl-C must not cut the clean stop short
        try:
            if not quiet:
                print("stopping the graph ...", flush=True)
            failed = graph.failed()
            graph.final_status = dict(monitor.status)
            codes = graph.stop()
        finally:
            signal.signal(signal.SIGINT, previous)
            monitor.close()
    elapsed = time.monotonic() - started
    if not quiet:
        for node, code in failed.items():
            print(f"node {node} ended early with code {code}; its log:\n{graph.log(node)[-2000:]}")
        bad = {n: c for n, c in codes.items() if c not in CLEAN_EXIT}
        print(
            f"all nodes down ({'clean' if not bad else f'exit codes {bad}'}); {len(monitor.metrics)} periods "
            f"in {elapsed:.1f} s{' (interrupted)' if interrupted else ''}"
        )
        if options.record:
            print(
                graph.log("bag_recorder").strip().splitlines()[-1]
                if graph.log("bag_recorder").strip()
                else ""
            )
    return list(monitor.metrics), graph


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="run_graph", description=__doc__.split("\n\n")[0])
    which = parser.add_mutually_exclusive_group()
    which.add_argument("--sim", action="store_true", default=True, help="simulated pump (default)")
    which.add_argument("--rig", action="store_true", help="real rig: arduino_bridge + flow_sensor")
    which.add_argument("--twin", action="store_true",
                       help="the rig's graph against its digital twin (firmware in simavr, simulated DAQ)")
    parser.add_argument("--twin-config", default="", help="twin settings (default config/twin.yaml)")
    parser.add_argument("--namespace", default="", help="run the rig under this namespace (e.g. pump1)")
    parser.add_argument(
        "--periods", type=int, default=20, help="periods to run, 0 = until Ctrl-C (default 20)"
    )
    parser.add_argument(
        "--mode",
        choices=("lockstep", "realtime"),
        default="lockstep",
        help="simulated pump: lockstep (faster than real time) or realtime",
    )
    parser.add_argument("--controller", default="paper", help="paper, inversion or ilc")
    parser.add_argument("--no-bag", action="store_true", help="do not record")
    parser.add_argument("--bag", default="", help="bag directory (default bags/run_<time>)")
    parser.add_argument("--bag-split-s", type=float, default=0.0, metavar="S",
                        help="start a new bag file every S s of bag time (days-long runs: 3600)")
    parser.add_argument("--model", default="", help="model parameters file (default config/model.yaml)")
    parser.add_argument("--rig-config", default="", help="simulated rig file (default config/sim_rig.yaml)")
    parser.add_argument("--waveform", default="", help="waveform YAML (default fistula_paper)")
    parser.add_argument("--params", default="", help="node parameters file (default config/graph_sim.yaml)")
    parser.add_argument(
        "--sim-sensor",
        action="store_true",
        help="simulated rig: flow through flow_sensor (source sim) from the rig's analog output",
    )
    parser.add_argument("--seed", type=int, default=None, help="simulated rig noise seed")
    parser.add_argument("--timeout", type=float, default=None, help="give up after this many seconds")
    parser.add_argument("--log-dir", default="", help="node logs and overrides (default <bag>_logs)")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.periods < 0:
        print("error: --periods must be >= 0", file=sys.stderr)
        return 2
    if args.bag_split_s < 0:
        print("error: --bag-split-s must be >= 0 (0 = one file)", file=sys.stderr)
        return 2
    options = GraphOptions(
        sim=not (args.rig or args.twin),
        twin=args.twin,
        twin_config=args.twin_config,
        namespace=args.namespace,
        periods=args.periods,
        mode=args.mode,
        controller=args.controller,
        record=not args.no_bag,
        bag_path=args.bag,
        bag_split_s=args.bag_split_s,
        model_file=args.model,
        rig_file=args.rig_config,
        graph_file=args.params,
        waveform_file=args.waveform,
        seed=args.seed,
        sim_sensor=args.sim_sensor,
        log_dir=args.log_dir,
    )
    if not options.sim:
        from ..core.paths import config_file

        problem = period_clock_problem(options.graph_file or config_file("graph_rig.yaml"))
        if problem:
            print(f"error: {problem}", file=sys.stderr)
            return 2
    try:
        rows, graph = run(options, args.timeout)
    except (PumpConfigError, InfeasibleWaveformError) as exc:
        print(f"run_graph: error: {exc}", file=sys.stderr)
        return 2
    return 0 if rows and not any(c not in CLEAN_EXIT for c in graph.exit_codes.values()) else 1


if __name__ == "__main__":
    raise SystemExit(main())

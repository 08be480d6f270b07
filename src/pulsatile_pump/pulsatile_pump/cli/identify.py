"""identify: run the identification programme, fit the Wiener model, write it as ROS parameters.

    identify --sim                         # on the simulated rig (config/sim_rig.yaml), no ROS
    identify --from-bag bags/samples/identification
    identify                               # through a running graph (sim_pump or the real rig)
    identify --in-graph                    # ask the running supervisor to re-identify (its
                                           # `reidentify` service): the graph keeps its
                                           # controller running, which adopts the new model

The model goes to config/model.yaml (or --output), which the trajectory generator loads; the raw
data (npz and CSV), report.json and the figures (steady_state.png like the paper's Fig. 3,
step_response.png like its Fig. 4, bode.png) go to --folder (default bags/identify-<time>).
The flow sensor's known filter and delay (--sensor-cutoff-hz, --sensor-order, --sensor-delay-s,
or --sensor-from a parameters file with `sensor.*` or the flow_sensor's section; with --sim the
rig file's sensor by default) are taken out of the model and written beside it as `sensor.*`.
The science is in pulsatile_pump.core.identification; this module only moves data.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from ..core.errors import PumpConfigError, require_range
from ..core.identification import (
    IdentificationConfig,
    IdentificationError,
    IdentificationResult,
    Progress,
    fit_from_data,
    identify_rig,
    programme_table,
)
from ..core.identification.alignment import line_up, on_programme_grid
from ..core.identification.figures import write_figures
from ..core.identification.programme import trim_idle
from ..core.model import Actuator, PumpModel
from ..core.paths import bags_dir, config_file
from ..core.rig import SimulatedRig
from ..core.sensor import SensorDynamics
from ..core.units import LPM_PER_M3S
from ..core.yaml_io import read_ros_parameters
from .file_checks import check_files


class ProgressPrinter:
    """Step k of n and the time left, on one live line on a terminal, a line per step otherwise."""

    def __init__(self, quiet: bool = False, clock: str = "rig"):
        self.quiet = quiet
        self.tty = sys.stderr.isatty()
        self.clock = clock

    def __call__(self, progress: Progress) -> None:
        if self.quiet:
            return
        end = "" if self.tty and progress.step < progress.steps else "\n"
        print(f"\r{progress} ({self.clock} time)", end=end, file=sys.stderr, flush=True)


def held_values_at(sample_t_s: np.ndarray, value_t_s: np.ndarray, values: np.ndarray) -> np.ndarray:
    """The value in force at each sample time (the last one at or before it; the first before all)."""
    index = np.searchsorted(value_t_s, sample_t_s + 1e-9, side="right") - 1
    return values[np.clip(index, 0, values.size - 1)]


def trim_to_programme(
    t_s: np.ndarray, duty: np.ndarray, flow_lpm: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Drop the idle (duty 0) samples before the programme starts and after it ends."""
    return trim_idle(t_s, duty, flow_lpm)


def known_sensor(args: argparse.Namespace, rig: SimulatedRig | None = None) -> SensorDynamics | None:
    """The flow sensor's known dynamics: the command-line settings over --sensor-from's file over
    the simulated rig's own sensor; None when nothing is known (its lag is then fitted as plant)."""
    params: dict = {}
    if args.sensor_from:
        raw = read_ros_parameters(args.sensor_from, "flow_sensor")
        params = {k: v for k, v in raw.items() if k.startswith("sensor.")}
        if not params and any(k.startswith("rig.") for k in raw):
            params = SimulatedRig.from_parameters(raw, source=args.sensor_from).config.sensor.to_parameters()
        if not params:
            raise PumpConfigError("--sensor-from", args.sensor_from, "a file with sensor.* or rig.*")
    elif rig is not None:
        params = rig.config.sensor.to_parameters()
    for name in ("cutoff_hz", "order", "delay_s"):
        value = getattr(args, f"sensor_{name}")
        if value is not None:
            params[f"sensor.{name}"] = value
    if not params:
        return None
    return SensorDynamics.from_parameters(params, source=args.sensor_from or "command line")


# -- sources ------------------------------------------------------------------------------------


def from_sim(args: argparse.Namespace, config: IdentificationConfig) -> IdentificationResult:
    """The programme on the core's SimulatedRig (no ROS process)."""
    rig = SimulatedRig.load(args.rig)
    if args.seed is not None:
        rig = SimulatedRig(rig.plant, replace(rig.config, seed=args.seed))
    sensor = known_sensor(args, rig)
    return identify_rig(rig, config, ProgressPrinter(args.quiet, "rig"), sensor)


def from_bag(args: argparse.Namespace, config: IdentificationConfig) -> IdentificationResult:
    """A recorded experiment: `flow` and `duty_applied` read with rosbags (no rclpy)."""
    from ..analysis.bag_reader import BagFormatError, read_run

    try:
        record = read_run(args.from_bag, namespace=args.namespace)
    except BagFormatError as exc:
        if "duty_applied" not in str(exc):
            raise IdentificationError(str(exc)) from None
        # a rig that does not report its duty: line the played table up with the flow
        flow_t, flow, table = read_flow_and_table(args.from_bag, args.namespace)
        sensor = known_sensor(args)
        t, duty, flow = trim_to_programme(*lined_up(table, flow_t, flow, sensor=sensor))
        return fit_from_data(t, duty, flow, config, Actuator(), sensor=sensor, free_timing=True)
    if record.duty.size == 0:
        raise IdentificationError(
            f"{args.from_bag}: no `duty_applied` samples: cannot line the flow up with the input"
        )
    duty = held_values_at(record.flow_t_s, record.duty_t_s, record.duty)
    t, duty, flow = trim_to_programme(record.flow_t_s, duty, record.flow_lpm)
    recorded = record.model()
    actuator = recorded.actuator if recorded is not None else Actuator()
    scale = recorded.input_full_scale_counts if recorded is not None else 255.0
    return fit_from_data(t, duty, flow, config, actuator, scale, known_sensor(args))


def from_graph(args: argparse.Namespace, config: IdentificationConfig) -> IdentificationResult:
    """Publish the programme on `play_once_table`, collect `flow`, line the programme up with it."""
    sensor = known_sensor(args)
    t, duty, flow = collect_from_graph(config, args.rate_hz, args.namespace or "", args.timeout_s,
                                       ProgressPrinter(args.quiet, "lab"), sensor)
    # lined up by cross-correlation: the start's fraction and the clock rate are fitted with the model
    return fit_from_data(t, duty, flow, config, Actuator(), sensor=sensor, free_timing=True)


def collect_from_graph(
    config: IdentificationConfig, rate_hz: float, namespace: str, timeout_s: float, progress: ProgressPrinter,
    sensor: SensorDynamics | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Play the programme once through a running graph; returns (t s, duty, flow l/min) per sample.

    The known programme is lined up with the measured flow by cross-correlation (`lined_up`)
    and the flow read on the programme's grid (the pump's clock): on a rig the flow carries the
    DAQ's clock and `duty_applied` the firmware's (one value per 0.1 s status poll, another
    origin, up to 0.5 % rate apart), so `duty_applied` only tells how far the playback got.
    """
    import rclpy
    from rclpy.node import Node

    from .. import ros_interface as ri

    ri.default_to_loopback()
    table, segments = programme_table(config, rate_hz)
    rclpy.init()
    node = Node("identify", namespace=namespace or None)
    flow_blocks: list[tuple[np.ndarray, np.ndarray]] = []
    duty_blocks: list[tuple[np.ndarray, np.ndarray]] = []
    node.create_subscription(ri.FLOW_TYPE, ri.FLOW, lambda m: flow_blocks.append(ri.unpack_samples(m)),
                             ri.STREAM_QOS)
    node.create_subscription(ri.DUTY_APPLIED_TYPE, ri.DUTY_APPLIED,
                             lambda m: duty_blocks.append(ri.unpack_samples(m)), ri.STREAM_QOS)
    marks_s: list[float] = []  # period starts on the flow's clock: the firmware's sync pulse
    node.create_subscription(ri.PERIOD_START_TYPE, ri.PERIOD_START,
                             lambda m: marks_s.append(ri.unpack_period_start(m)[1]), ri.EVENT_QOS)
    publisher = node.create_publisher(ri.PLAY_ONCE_TABLE_TYPE, ri.PLAY_ONCE_TABLE, ri.LATCHED_QOS)
    try:
        deadline = time.monotonic() + timeout_s
        while publisher.get_subscription_count() == 0:
            rclpy.spin_once(node, timeout_sec=0.1)
            if time.monotonic() > deadline:
                raise IdentificationError(
                    f"no pump on `{node.resolve_topic_name(ri.PLAY_ONCE_TABLE)}` within {timeout_s} s: "
                    f"start sim_pump or arduino_bridge (same ROS_DOMAIN_ID, namespace {namespace!r})"
                )
        wait_for_flow_before(node, flow_blocks)
        publisher.publish(ri.pack_table(table, 0, rate_hz, node.get_clock().now().to_msg()))
        watch = PlaybackWatch(table.size, rate_hz)
        step = -1
        last_data = time.monotonic()
        while not watch.finished():
            counts = (len(flow_blocks), len(duty_blocks))
            rclpy.spin_once(node, timeout_sec=0.05)
            if (len(flow_blocks), len(duty_blocks)) == counts:
                if time.monotonic() - last_data > timeout_s:
                    raise IdentificationError(f"no `flow` or `duty_applied` samples for {timeout_s} s: "
                                              f"is the pump running?")
                continue
            last_data = time.monotonic()
            watch.update(flow_blocks, duty_blocks)
            played = watch.played()
            if played is None:
                continue
            current = next((k for k, s in enumerate(segments) if s.stop > played), len(segments) - 1)
            if current != step:
                step = current
                label = f"{segments[step].kind} duty {segments[step].duty:.3f}"
                left = max(table.size - played, 0) / rate_hz
                progress(Progress(step + 1, len(segments), label, played / rate_hz, left))
        # the last flow blocks may still be on their way
        settle = time.monotonic() + 0.5
        while time.monotonic() < settle:
            rclpy.spin_once(node, timeout_sec=0.05)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    if not flow_blocks:
        raise IdentificationError("no `flow` samples arrived: is the flow sensor (or sim_pump) running?")
    flow_t, flow = time_ordered_lpm(flow_blocks)
    return lined_up_at_marks(table, flow_t, flow, marks_s, sensor, rate_hz)


def time_ordered_lpm(flow_blocks: list[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray]:
    """`flow` blocks (t s, m³/s) as one series in time order (t s, l/min): blocks may arrive out of order."""
    flow_t = np.concatenate([b[0] for b in flow_blocks])
    flow = np.concatenate([b[1] for b in flow_blocks]) * LPM_PER_M3S
    order = np.argsort(flow_t, kind="stable")
    return flow_t[order], flow[order]


def lined_up_at_marks(
    table: np.ndarray, flow_t: np.ndarray, flow_lpm: np.ndarray, marks_s: list[float],
    sensor: SensorDynamics | None, rate_hz: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The programme lined up with the flow (`lined_up`), the period starts (sync marks, s on the
    flow's clock) given as the first flow sample at or after each, trimmed to the programme."""
    marks = np.searchsorted(flow_t, np.asarray(marks_s) - 1e-9)
    return trim_to_programme(*lined_up(table, flow_t, flow_lpm, marks[marks < flow_t.size], sensor, rate_hz))


FLOW_BEFORE_PROGRAMME_S = 1.0
"""Flow recorded before the programme goes out: the cross-correlation needs the programme's start
inside the recording (a rig's flow arrives all the time, so a late subscription loses its start)."""
FLOW_WAIT_S = 3.0
"""How long to wait for that flow: a lockstep simulated pump stands still (publishes nothing)
until it has something to play, and loses no sample when it starts."""


def wait_for_flow_before(node, flow_blocks: list) -> None:
    """Spin until FLOW_BEFORE_PROGRAMME_S of flow arrived, or none came within FLOW_WAIT_S."""
    import rclpy

    deadline = time.monotonic() + FLOW_WAIT_S
    while not (flow_blocks and flow_blocks[-1][0][-1] - flow_blocks[0][0][0] >= FLOW_BEFORE_PROGRAMME_S):
        late = time.monotonic() - deadline
        if late > 0 and (not flow_blocks or late > 10 * FLOW_BEFORE_PROGRAMME_S):
            return  # an idle lockstep pump (no flow yet), or a rig slower than 1/10 of real time
        rclpy.spin_once(node, timeout_sec=0.05)


class PlaybackWatch:
    """How far the pump has played the table: from `duty_applied` when the pump reports it, else
    from the flow clock since the first flow sample after the table was sent (plus 2 s)."""

    def __init__(self, table_samples: int, rate_hz: float):
        self.table_samples = table_samples
        self.rate_hz = rate_hz
        self.duty_start: float | None = None
        self.flow_start: float | None = None
        self.duty_end: float | None = None
        self.flow_end: float | None = None
        self._duty_seen = 0

    def update(self, flow_blocks: list, duty_blocks: list) -> None:
        if flow_blocks:
            self.flow_end = float(flow_blocks[-1][0][-1])
            if self.flow_start is None:
                self.flow_start = float(flow_blocks[-1][0][0])
        if duty_blocks:
            self.duty_end = float(duty_blocks[-1][0][-1])
            if self.duty_start is None:
                for block_t, block_duty in duty_blocks[self._duty_seen:]:
                    driven = np.flatnonzero(block_duty > 0.5 / 255.0)
                    if driven.size:
                        self.duty_start = float(block_t[driven[0]])
                        break
            self._duty_seen = len(duty_blocks)

    def played(self) -> int | None:
        """Samples of the table played so far (None before it starts)."""
        if self.duty_start is not None and self.duty_end is not None:
            return round((self.duty_end - self.duty_start) * self.rate_hz) + 1
        if self._duty_seen == 0 and self.flow_start is not None and self.flow_end is not None:
            return round((self.flow_end - self.flow_start) * self.rate_hz) + 1
        return None

    def finished(self) -> bool:
        played = self.played()
        if played is None:
            return False
        margin = 0 if self.duty_start is not None else round(2.0 * self.rate_hz)
        return played >= self.table_samples + margin  # lockstep pumps stop the clock at the end


def lined_up(
    table: np.ndarray, flow_t: np.ndarray, flow: np.ndarray, marks: np.ndarray | tuple = (),
    sensor: SensorDynamics | None = None, table_rate_hz: float | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t s, duty, flow l/min) on the programme's grid: the played table lined up with the flow
    (core.identification.alignment: cross-correlation with the flow config/model.yaml predicts,
    as the known sensor reads it, gives the start between samples and the pump's clock rate; a
    sync mark, a `period_start` at the programme's first sample, bounds the start to the sample
    before it), the flow read at the start of each table sample."""
    rate = float(1.0 / np.median(np.diff(flow_t)))
    aligned = line_up(table, rate, flow, PumpModel.load(config_file("model.yaml")), marks, sensor)
    # the mark used, not the start rounded up: a start on the bound of the mark's sample (mark - 1)
    # was read as found by cross-correlation alone
    start = aligned.mark if aligned.mark is not None else int(np.ceil(aligned.start - 1e-9))
    how = "at a sync mark" if aligned.mark is not None else "by cross-correlation"
    print(f"identify: the programme was lined up with the flow: it starts {how} at flow sample {start} "
          f"(t = {flow_t[start]:.4f} s on the flow's clock; {start - aligned.start:.2f} of a sample "
          f"before it), the pump's clock {-aligned.clock_error_ppm:+.0f} ppm against the flow's "
          f"(correlation {aligned.correlation:.2f})", file=sys.stderr)
    return on_programme_grid(aligned, table, table_rate_hz or rate, flow_t, flow)


def read_flow_and_table(path: str | Path, namespace: str | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(flow time s, flow l/min, the last `play_once_table`) of a bag, with rosbags (no rclpy)."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    def name_of(topic: str) -> str | None:
        space, _, name = topic.rpartition("/")
        if namespace is not None and space.strip("/") != namespace.strip("/"):
            return None
        return name if name in ("flow", "play_once_table") else None

    times: list[np.ndarray] = []
    values: list[np.ndarray] = []
    table: np.ndarray | None = None
    with AnyReader([Path(path)], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        wanted = [c for c in reader.connections if name_of(c.topic)]
        if len({c.topic for c in wanted if name_of(c.topic) == "flow"}) > 1:
            raise IdentificationError(f"{path}: several `flow` topics: choose one with --namespace")
        for connection, _, raw in reader.messages(connections=wanted):
            msg = reader.deserialize(raw, connection.msgtype)
            data = np.asarray(msg.data, dtype=float)
            if name_of(connection.topic) == "play_once_table":
                table = data
                continue
            dims = msg.layout.dim
            if len(dims) != 2 or dims[0].size != 2 or data.size != 2 * dims[1].size:
                raise IdentificationError(f"{path}: a `flow` message is not a [field=2, sample=n] block")
            n = int(dims[1].size)
            times.append(data[:n])
            values.append(data[n:] * LPM_PER_M3S)
    if not times:
        raise IdentificationError(f"{path}: no `flow` samples")
    if table is None:
        raise IdentificationError(
            f"{path}: neither `duty_applied` nor `play_once_table`: the input is unknown"
        )
    t = np.concatenate(times)
    order = np.argsort(t, kind="stable")
    return t[order], np.concatenate(values)[order], table


# -- output -------------------------------------------------------------------------------------


def summary(result: IdentificationResult) -> str:
    """Human-readable report: the model and the numbers behind it."""
    rep = result.report
    std = rep["std_errors"]
    selection = rep["order_selection"]
    lines = [f"structure: {selection['verdict']}"]
    sensor = rep.get("sensor")
    lines.append("  sensor known and taken out: " + (
        f"filter {sensor['cutoff_hz']:g} Hz order {sensor['order']}, delay {1000 * sensor['delay_s']:g} ms"
        if sensor else "none (the model includes the sensor's lag)"))
    for name, value in rep["parameters"].items():
        lines.append(f"  {name:>16} = {value:.5g} +- {std.get(name, float('nan')):.2g}")
    poles = ", ".join(f"{re:.4g}{im:+.4g}j" for re, im in rep["poles_rad_s"])
    lines.append(f"  poles (rad/s): {poles}")
    nl, nls = rep["nonlinearity"], rep["nonlinearity_std_errors"]
    lines.append("  Q = p1 ln(p2 x + p3) + p4: " + ", ".join(
        f"{k} = {v:.5g} +- {nls.get(k, 0.0):.2g}" for k, v in nl.items()) + " (p3 fixed)")
    tf, ff = rep["time_fit"], rep["frequency_fit"]
    lines.append(f"  time fit: {tf['fit_percent']:.1f} % (NRMSE), weighted RMS {tf['weighted_rms']:.3f} "
                 f"(1 = noise level); static fit RMS "
                 f"{rep['static_fit']['weighted_rms_residual_lpm']:.2g} l/min")
    lines.append(f"  frequency fit: {ff['magnitude_rms_db']:.2f} dB, {ff['phase_rms_deg']:.1f} deg RMS over "
                 f"{ff['band_low_hz']:.2g}-{ff['band_high_hz']:.2g} Hz ({ff['points']} coherent points)")
    if rep.get("timing"):
        timing = rep["timing"]
        lines.append(f"  lining-up fitted with the model: the flow read {timing['late_samples_mid']:+.2f} "
                     f"+- {timing['late_std_samples']:.2f} samples late at the step data's middle, rate "
                     f"{timing['rate_error_ppm']:+.0f} +- {timing['rate_std_ppm']:.0f} ppm")
    criterion = selection["criterion"]
    tau = selection["residual_correlation_time"]
    lines.append(f"  candidates ({criterion.upper()} difference to the chosen; F-test p-value of the smaller "
                 f"of a nested pair; residual correlation time {tau:.2f}):")
    lines += [f"    {row['structure']:<16} rms {row['rms_weighted']:.4f}  {criterion} "
              f"{row['difference']:+8.1f}  p {row['f_test_p_value']:.2g}" for row in selection["candidates"]]
    t = rep["timings_s"]
    lines.append(f"  experiment {rep['experiment_duration_s']:.1f} s; fits {t['total_fit_s']:.2f} s "
                 f"(static {t['static_fit_s']:.3f} s, dynamics incl. order selection "
                 f"{t['dynamic_fit_s']:.2f} s)")
    return "\n".join(lines)


def write_outputs(result: IdentificationResult, args: argparse.Namespace, source: str) -> list[Path]:
    """Model file, raw data, report and figures; returns what was written."""
    folder = Path(args.folder) if args.folder else bags_dir() / time.strftime("identify-%Y%m%d-%H%M%S")
    written = list(result.data.save(folder))
    report = folder / "report.json"
    report.write_text(json.dumps({"source": source, **result.report}, indent=2, default=float))
    written.append(report)
    if not args.no_figures:
        written += write_figures(result, folder)
    header = (f"Identified by `identify` from {source} on {time.strftime('%Y-%m-%d %H:%M:%S')}: "
              f"{result.report['structure']}; report and data in {folder}")
    written.insert(0, result.save_model(args.output, header))
    return written


def call_reidentify(namespace: str, timeout_s: float) -> Any:
    """The supervisor's answer to `reidentify` (pulsatile_pump_interfaces/srv/Reidentify)."""
    import rclpy
    from rclpy.node import Node

    from pulsatile_pump_interfaces.srv import Reidentify

    rclpy.init()
    node = Node("identify_in_graph", namespace=namespace or None)
    try:
        client = node.create_client(Reidentify, "reidentify")
        name = node.resolve_service_name("reidentify")
        if not client.wait_for_service(timeout_sec=min(timeout_s, 60.0)):
            raise IdentificationError(f"no `{name}` service: start the graph (run_graph) with its supervisor "
                                      "first (same ROS_DOMAIN_ID and namespace)")
        future = client.call_async(Reidentify.Request(duration_s=0.0))
        rclpy.spin_until_future_complete(node, future, timeout_sec=timeout_s)
        if not future.done():
            raise IdentificationError(f"`{name}` did not answer within --service-timeout-s {timeout_s:g} s")
        return future.result()
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def via_supervisor(args: argparse.Namespace) -> int:
    """identify --in-graph: the running supervisor re-identifies; its model goes to --output."""
    try:
        require_range("--service-timeout-s", args.service_timeout_s, 1.0, 86_400.0)
        answer = call_reidentify(args.namespace or "", args.service_timeout_s)
    except (IdentificationError, PumpConfigError) as exc:
        print(f"identify: error: {exc}", file=sys.stderr)
        return 2
    if not answer.success:
        print(f"identify: the supervisor refused: {answer.message}", file=sys.stderr)
        return 1
    Path(args.output).write_text(f"# {answer.message}\n{answer.model_yaml}")
    print(answer.message)
    print("written:", args.output, sep="\n  ")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="identify", description=__doc__.splitlines()[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    source = parser.add_mutually_exclusive_group()
    source.add_argument("--sim", action="store_true", help="run on the core's simulated rig (no ROS)")
    source.add_argument("--from-bag", metavar="BAG", help="fit a recorded experiment (flow and duty_applied)")
    source.add_argument("--in-graph", action="store_true",
                        help="call the running supervisor's `reidentify` service (what `ros2 service call` "
                             "does); it plays the programme, adopts the model; written to --output")
    parser.add_argument("--rig", default=str(config_file("sim_rig.yaml")), help="simulated rig file (--sim)")
    parser.add_argument("--seed", type=int, default=None, help="noise seed of the simulated rig (--sim)")
    parser.add_argument("--config", default=str(config_file("identification.yaml")),
                        help="programme and fit settings (default config/identification.yaml)")
    parser.add_argument("--output", default=str(config_file("model.yaml")),
                        help="model parameters file to write (default config/model.yaml)")
    parser.add_argument("--folder", default=None,
                        help="raw data, report and figures (default bags/identify-<time>)")
    parser.add_argument("--namespace", default=None, help="rig namespace (graph and bag)")
    parser.add_argument("--rate-hz", type=float, default=1000.0, help="graph: the pump's sample rate (Hz)")
    parser.add_argument("--timeout-s", type=float, default=30.0,
                        help="graph: give up after this long without data")
    parser.add_argument("--sensor-cutoff-hz", type=float, default=None,
                        help="the flowmeter's output filter setting (Hz; Transonic: 10, 40, 100, 160)")
    parser.add_argument("--sensor-order", type=int, default=None,
                        help="order of that filter (default 2; 0 = no filter)")
    parser.add_argument("--sensor-delay-s", type=float, default=None,
                        help="delay from the flow to a DAQ sample (s)")
    parser.add_argument("--sensor-from", default=None, metavar="FILE",
                        help="sensor.* from a parameters file (flow_sensor's section, or a rig file)")
    parser.add_argument("--service-timeout-s", type=float, default=600.0,
                        help="--in-graph: give up when the supervisor has not answered after this long")
    parser.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    parser.add_argument("--quiet", action="store_true", help="no progress lines")
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the `identify` console script."""
    args = build_parser().parse_args(argv)
    if args.in_graph:
        return via_supervisor(args)
    try:
        config = check_files(rig=args.rig if args.sim else None, identification=args.config).identification
        if args.sim:
            result, source = from_sim(args, config), f"simulated rig {args.rig}"
        elif args.from_bag:
            result, source = from_bag(args, config), f"bag {args.from_bag}"
        else:
            result, source = from_graph(args, config), "the running graph"
        written = write_outputs(result, args, source)
    except (IdentificationError, PumpConfigError) as exc:
        print(f"identify: error: {exc}", file=sys.stderr)
        return 2
    print(summary(result))
    print("written:", *written, sep="\n  ")
    return 0


if __name__ == "__main__":
    sys.exit(main())

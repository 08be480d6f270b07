"""Small rosbag2 (MCAP) runs of the simulated rig in the topic contract, without ROS.

Why: the analysis, its tests and the benchmark need recorded runs that do not depend on the
node graph being up. The core's closed loop (run_closed_loop + SimulatedRig) plays the periods
and every sample, table, event and live metric is written as docs/INTERFACE.md says the
recorder writes it (flow in m³/s, blocks of samples, labelled per-period metrics).

    python -m pulsatile_pump.analysis.sample_bags [OUT_DIR] [--source auto|graph|core]
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from ..bag.mcap_bag import BagWriter, qos_profile_dict
from ..core.closed_loop import PeriodicController, run_closed_loop
from ..core.control.paper_mode import PaperModeController
from ..core.model import PumpModel
from ..core.paths import bags_dir, config_file
from ..core.rig import SimulatedRig
from ..core.waveform import FourierWaveform
from ..core.yaml_io import unflatten
from . import bag_format as bf

EPOCH_NS = 1_767_225_600_000_000_000
"""Bag time of rig time 0 (2026-01-01 00:00 UTC), so generated bags are reproducible."""

BLOCK_SAMPLES = 50
"""Samples per `flow` / `duty_applied` message: 20 blocks/s at 1 kHz, as the sensor nodes publish."""


LATCHED_TOPICS = (bf.REFERENCE, bf.FEEDFORWARD_TABLE, bf.DUTY_TABLE, bf.DUTY_OFFSET, bf.MODEL, bf.PARAMETERS)
"""Topics the contract publishes transient local (depth 1): a replay must latch them again."""


def contract_qos(topic: str) -> Qos:
    """The QoS the contract's publisher offers on a topic (docs/INTERFACE.md), as the bag records it."""
    infinite = QosTime(9223372036, 854775807)
    latched = topic in LATCHED_TOPICS
    return Qos(
        QosHistory.KEEP_LAST,
        1 if latched else (50 if topic in (bf.PERIOD_START, bf.STATUS) else 100),
        QosReliability.RELIABLE,
        QosDurability.TRANSIENT_LOCAL if latched else QosDurability.VOLATILE,
        infinite,
        infinite,
        QosLiveliness.AUTOMATIC,
        infinite,
        False,
    )


class ContractBagWriter:
    """Writes the contract's topics into a new rosbag2 directory (MCAP, zstd chunks).

    Times are rig times in seconds; the bag (log) time is EPOCH_NS plus that time. By default
    through rosbags' Writer, which takes messages in any order; with `as_recorder` through the
    recorder's own writer (bag.mcap_bag.BagWriter: each channel's topic_type_hash and QoS,
    the `rosbag2` metadata record, 32 KiB chunks), which the readers take in file order, so
    the messages must come in log-time order (refused otherwise).
    """

    def __init__(
        self, path: str | Path, namespace: str = "", compress: bool = True, as_recorder: bool = False
    ):
        self.path = Path(path)
        self.namespace = namespace.strip("/")
        self.typestore = get_typestore(Stores.ROS2_JAZZY)
        compression = "zstd" if compress else "none"
        self._recorder = BagWriter(self.path, compression=compression) if as_recorder else None
        self._last_ns = 0
        if self._recorder is None:
            self._writer = Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
            if compress:
                self._writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        self._connections: dict[str, Any] = {}
        types = self.typestore.types
        self._array = types[bf.FLOAT64_MULTI_ARRAY]
        self._layout = types["std_msgs/msg/MultiArrayLayout"]
        self._dim = types["std_msgs/msg/MultiArrayDimension"]
        self._float64 = types[bf.FLOAT64]
        self._string = types[bf.STRING]

    def __enter__(self) -> ContractBagWriter:
        if self._recorder is None:
            self._writer.open()
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if self._recorder is not None:
            self._recorder.close()
        elif exc_type is None:
            self._writer.close()
        else:
            self._writer.abort()

    def set_parameters(self, parameters: Mapping[str, Any]) -> None:
        """Store the run's parameters in metadata.yaml custom_data (YAML text)."""
        text = yaml.safe_dump(dict(parameters))
        if self._recorder is not None:
            self._recorder.custom_data[bf.CUSTOM_DATA_PARAMETERS_KEY] = text
        else:
            self._writer.set_custom_data(bf.CUSTOM_DATA_PARAMETERS_KEY, text)

    def _write(self, topic: str, message: Any, log_time_s: float) -> None:
        name = f"/{self.namespace}/{topic}" if self.namespace else f"/{topic}"
        msgtype = bf.TOPIC_TYPES[topic]
        if name not in self._connections:
            self._connections[name] = self._add_topic(name, topic, msgtype)
        raw = self.typestore.serialize_cdr(message, msgtype)
        log_time_ns = EPOCH_NS + round(log_time_s * 1e9)
        if self._recorder is not None:
            if log_time_ns < self._last_ns:
                raise ValueError(f"{name}: log time {log_time_ns} ns before the previous message's "
                                 f"{self._last_ns} ns: the recorder's writer takes them in log-time order")
            self._last_ns = log_time_ns
            self._recorder.write(self._connections[name], log_time_ns, raw)
        else:
            self._writer.write(self._connections[name], log_time_ns, raw)

    def _add_topic(self, name: str, topic: str, msgtype: str) -> Any:
        qos = contract_qos(topic)
        if self._recorder is not None:
            latched = qos.durability == QosDurability.TRANSIENT_LOCAL
            return self._recorder.add_topic(name, msgtype, qos_profile_dict(True, latched, qos.depth))
        return self._writer.add_connection(
            name, msgtype, typestore=self.typestore, offered_qos_profiles=[qos]
        )

    def _multi_array(self, dims: Sequence[tuple[str, int, int]], data: np.ndarray) -> Any:
        layout = self._layout(
            dim=[self._dim(label=lb, size=sz, stride=st) for lb, sz, st in dims], data_offset=0
        )
        return self._array(layout=layout, data=np.ascontiguousarray(data, dtype=np.float64))

    def samples(self, topic: str, t_s: np.ndarray, values_si: np.ndarray, log_time_s: float) -> None:
        """A block [field=2: time_s / value, sample=n] (flow in m³/s, duty as a fraction)."""
        n = int(np.size(t_s))
        data = np.concatenate([np.asarray(t_s, float), np.asarray(values_si, float)])
        self._write(topic, self._multi_array([("field", 2, 2 * n), ("sample", n, n)], data), log_time_s)

    def vector(
        self, topic: str, values: Sequence[float] | np.ndarray, log_time_s: float, label: str = "sample"
    ) -> None:
        """A labelled 1-D array (tables, reference, events)."""
        arr = np.asarray(values, dtype=float).ravel()
        self._write(topic, self._multi_array([(label, arr.size, arr.size)], arr), log_time_s)

    def labelled(self, topic: str, values: Mapping[str, float], log_time_s: float) -> None:
        """Named numbers: labels comma separated in dim[0].label."""
        self.vector(topic, list(values.values()), log_time_s, ",".join(values.keys()))

    def scalar(self, topic: str, value: float, log_time_s: float) -> None:
        """A std_msgs/Float64."""
        self._write(topic, self._float64(data=float(value)), log_time_s)

    def text(self, topic: str, text: str, log_time_s: float) -> None:
        """A std_msgs/String."""
        self._write(topic, self._string(data=text), log_time_s)

    def status(self, log_time_s: float, **fields: Any) -> None:
        """A status JSON object."""
        self.text(bf.STATUS, json.dumps(fields, default=str, sort_keys=True), log_time_s)


def model_yaml_text(model: PumpModel, prefix: str = "model.") -> str:
    """The model as the ROS 2 parameters YAML the `model` topic carries."""
    return yaml.safe_dump(
        {"/**": {"ros__parameters": unflatten(model.to_parameters(prefix))}}, sort_keys=False
    )


@dataclass
class _RecordingController:
    """Wraps a PeriodicController and keeps every table it hands out (and its offset)."""

    inner: PeriodicController
    tables: list[np.ndarray] = field(default_factory=list)
    offsets: list[float | None] = field(default_factory=list)

    @property
    def name(self) -> str:
        return self.inner.name

    @property
    def reference_lpm(self) -> np.ndarray:
        return self.inner.reference_lpm

    @property
    def rate_hz(self) -> float:
        return self.inner.rate_hz

    def _keep(self, table: np.ndarray) -> np.ndarray:
        self.tables.append(np.array(table, dtype=float))
        offset = getattr(self.inner, "offset_duty", None)
        self.offsets.append(None if offset is None else float(offset))
        return table

    def table(self) -> np.ndarray:
        return self._keep(self.inner.table())

    def update(self, measured_lpm: np.ndarray) -> np.ndarray:
        return self._keep(self.inner.update(measured_lpm))


def _write_blocks(
    writer: ContractBagWriter, t_s: np.ndarray, flow_m3s: np.ndarray, duty: np.ndarray, dt_s: float
) -> None:
    """`flow` and `duty_applied` blocks interleaved in time, as the pump node publishes them."""
    for start in range(0, t_s.size, BLOCK_SAMPLES):
        stop = min(start + BLOCK_SAMPLES, t_s.size)
        # published once the block's last sample is in, a millisecond later
        published = float(t_s[stop - 1]) + dt_s
        writer.samples(bf.FLOW, t_s[start:stop], flow_m3s[start:stop], published)
        writer.samples(bf.DUTY_APPLIED, t_s[start:stop], duty[start:stop], published)


def write_periodic_run(
    path: str | Path,
    controller: PeriodicController,
    rig: SimulatedRig,
    model: PumpModel,
    waveform: FourierWaveform,
    periods: int,
    parameters: Mapping[str, Any] | None = None,
    namespace: str = "",
) -> Path:
    """Play `periods` periods in closed loop on the rig and record them in the contract's format.

    The live per-period metrics (`period_metrics`) are the ones run_closed_loop computed, i.e.
    what a supervisor running the core publishes; the tables are those the controller handed out.
    """
    recording = _RecordingController(controller)
    results = run_closed_loop(rig, recording, periods)
    dt = 1.0 / controller.rate_hz
    params = {
        "controller": controller.name,
        "table_rate_hz": float(controller.rate_hz),
        "periods": int(periods),
        "waveform": waveform.to_dict(),
        **{k: v for k, v in rig.config.to_parameters("rig.").items()},
        **(dict(parameters) if parameters else {}),
    }
    with ContractBagWriter(path, namespace) as writer:
        writer.set_parameters(params)
        writer.text(bf.PARAMETERS, yaml.safe_dump(params), 0.0)
        writer.text(bf.MODEL, model_yaml_text(model), 0.0)
        writer.vector(bf.REFERENCE, controller.reference_lpm / bf.LPM_PER_M3S, 0.0)
        feedforward = getattr(controller, "feedforward_duty", None)
        if feedforward is not None:
            writer.vector(bf.FEEDFORWARD_TABLE, feedforward, 0.0)
        writer.status(0.0, node="sample_bags", state="running", controller=controller.name)
        published: np.ndarray | None = None
        for result in results:
            k = result.index
            start = result.start_time_s
            # The contract plays duty_table + duty_offset: a controller with a fixed feed-forward
            # and a run-to-run offset publishes them apart; any other publishes its whole table.
            offset = recording.offsets[k]
            split = offset is not None and feedforward is not None
            table = feedforward if split else recording.tables[k]
            # the table and offset in force for this period arrive before its boundary
            if published is None or not np.array_equal(table, published):
                writer.vector(bf.DUTY_TABLE, table, max(start - 0.002, 0.0))
                published = table
            writer.scalar(bf.DUTY_OFFSET, offset if split else 0.0, max(start - 0.002, 0.0))
            writer.vector(bf.PERIOD_START, [float(k), start], start, "period_index,start_time_s")
            t = start + np.arange(result.flow_lpm.size) * dt
            _write_blocks(writer, t, result.flow_lpm / bf.LPM_PER_M3S, result.duty, dt)
            metrics = {"period_index": float(k), **result.error.as_dict()}
            if recording.offsets[k] is not None:
                metrics["offset_duty"] = recording.offsets[k]
            writer.labelled(bf.PERIOD_METRICS, metrics, float(t[-1]) + 2 * dt)
        end = rig.time_s
        writer.vector(bf.PERIOD_START, [float(periods), end], end, "period_index,start_time_s")
        writer.status(end + dt, node="sample_bags", state="stopped", periods=periods)
    return Path(path)


def identification_programme(rate_hz: float = 1000.0) -> tuple[np.ndarray, list[dict[str, Any]]]:
    """The identification core's programme (staircase, lead-in, steps) as one duty sequence.

    Returns (duty per sample, segment list with kind, duty, start_s and duration_s).
    """
    from ..core.identification import IdentificationConfig, programme_table

    duty, planned = programme_table(IdentificationConfig(), rate_hz)
    segments = [
        {
            "kind": seg.kind,
            "duty": float(seg.duty),
            "start_s": seg.start / rate_hz,
            "duration_s": seg.samples / rate_hz,
        }
        for seg in planned
    ]
    return duty, segments


def write_identification_run(
    path: str | Path, rig: SimulatedRig, model: PumpModel, namespace: str = ""
) -> Path:
    """An identification run: the core's programme on the rig, flow and applied duty recorded."""
    duty, segments = identification_programme(rig.config.sample_rate_hz)
    dt = rig.dt_s
    t0 = rig.time_s
    block = rig.run(duty)
    params = {
        "programme": "identification",
        "segments": segments,
        **{k: v for k, v in rig.config.to_parameters("rig.").items()},
    }
    with ContractBagWriter(path, namespace, as_recorder=True) as writer:
        writer.set_parameters(params)
        writer.text(bf.PARAMETERS, yaml.safe_dump(params), t0)
        writer.text(bf.MODEL, model_yaml_text(model), t0)
        writer.status(t0, node="identify", state="running", programme="staircase, lead-in, steps")
        _write_blocks(writer, block.t_s, block.flow_lpm / bf.LPM_PER_M3S, block.duty_applied, dt)
        writer.status(float(block.t_s[-1]) + dt, node="identify", state="done")
    return Path(path)


def default_rig_model_waveform() -> tuple[SimulatedRig, PumpModel, FourierWaveform]:
    """The shipped simulated rig, default model and the paper's waveform."""
    return (
        SimulatedRig.load(config_file("sim_rig.yaml")),
        PumpModel.load(config_file("model.yaml")),
        FourierWaveform.from_yaml(config_file("waveforms", "fistula_paper.yaml")),
    )


def write_paper_mode_run(path: str | Path, periods: int = 20, namespace: str = "") -> Path:
    """Paper mode (clipped feed-forward + run-to-run, gamma 5 counts per l/min) on the default rig."""
    rig, model, waveform = default_rig_model_waveform()
    controller = PaperModeController(model, waveform, rig.config.sample_rate_hz)
    params = {"run_to_run.gamma_counts_per_lpm": controller.run_to_run.gamma_counts_per_lpm}
    return write_periodic_run(path, controller, rig, model, waveform, periods, params, namespace)


def ilc_controller_factory():
    """The control engineer's ILC controller class, when the core has one (else None)."""
    try:
        from ..core.control import ilc
    except ImportError:
        return None
    return getattr(ilc, "IterativeLearningController", None)


def write_ilc_run(path: str | Path, periods: int = 20, namespace: str = "") -> Path | None:
    """An ILC run on the default rig (None while the core has no ILC controller)."""
    factory = ilc_controller_factory()
    if factory is None:
        return None
    rig, model, waveform = default_rig_model_waveform()
    controller = factory(model, waveform, rig.config.sample_rate_hz)
    return write_periodic_run(path, controller, rig, model, waveform, periods, None, namespace)


def write_graph_run(
    path: str | Path,
    controller: str,
    periods: int = 20,
    mode: str = "realtime",
    timeout_s: float | None = None,
) -> Path:
    """A run of the real node graph (sim_pump, trajectory_generator, supervisor, bag_recorder).

    Runs `run_graph` as a process (this package stays free of rclpy) in the caller's
    ROS_DOMAIN_ID, on loopback, and refuses a bag that is not complete: every flow sample and
    the live period_metrics of every period (a lockstep graph on a busy machine can outrun the
    recorder: reliable keep-last QoS then drops the oldest blocks).
    """
    import os
    import subprocess

    path = Path(path)
    timeout_s = timeout_s if timeout_s is not None else 30.0 + 10.0 * periods
    env = dict(os.environ)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    command = [
        sys.executable,
        "-m",
        "pulsatile_pump.cli.run_graph",
        "--periods",
        str(periods),
        "--controller",
        controller,
        "--mode",
        mode,
        "--bag",
        str(path),
        "--timeout",
        str(timeout_s),
    ]
    import tempfile

    # the nodes' logs go to a scratch folder, not next to the curated bag
    with tempfile.TemporaryDirectory(prefix="sample_bag_logs_") as logs:
        try:
            done = subprocess.run([*command, "--log-dir", logs], env=env, capture_output=True, text=True,
                                  timeout=timeout_s + 120.0)
        except subprocess.TimeoutExpired as exc:
            raise RuntimeError(f"run_graph for {path} did not end within {timeout_s + 120.0:.0f} s") from exc
    if not (path / "metadata.yaml").exists():
        raise RuntimeError(
            f"run_graph left no closed bag at {path} (exit {done.returncode}): {done.stdout[-1500:]}"
        )
    from .bag_reader import read_run
    from .periods import table_rate_hz

    record = read_run(path)
    table = record.references_lpm[0].value.size
    expected = periods * round(record.flow_rate_hz * table / table_rate_hz(record, table))
    if record.flow_t_s.size < expected:
        raise RuntimeError(f"{path}: the recorder kept {record.flow_t_s.size} of {expected} flow samples")
    live = {int(m.value.get("period_index", -1)) for m in record.period_metrics} & set(range(periods))
    if len(live) < periods:
        raise RuntimeError(
            f"{path}: the recorder kept the live period_metrics of {len(live)} of {periods} periods"
        )
    return path


def graph_available() -> bool:
    """True when the node graph can run here (rclpy installed), without importing it."""
    import importlib.util

    return importlib.util.find_spec("rclpy") is not None


def regenerate_samples(out_dir: str | Path | None = None, source: str = "auto") -> list[Path]:
    """Rewrite the curated sample bags: identification, paper mode, ILC.

    source "graph": paper mode and ILC recorded from the real node graph (run_graph +
    bag_recorder); "core": everything from the core's closed loop; "auto": the graph when ROS 2
    is here. The identification run always comes from the core generator (the identification
    core's programme on the simulated rig), as `identify --from-bag` reads it.
    """
    if source not in ("auto", "graph", "core"):
        raise ValueError(f"source = {source!r}: allowed auto, graph, core")
    use_graph = source == "graph" or (source == "auto" and graph_available())
    out = Path(out_dir) if out_dir else bags_dir() / "samples"
    out.mkdir(parents=True, exist_ok=True)
    jobs = {
        "identification": lambda p: write_identification_run(p, *default_rig_model_waveform()[:2]),
        # paper mode in real time (a lockstep paper graph runs ~35x real time and outruns the
        # recorder here); ILC lockstep (its updates pace the graph, and in real time the
        # supervisor's start-up misses the first periods)
        "paper_mode": (lambda p: write_graph_run(p, "paper", 20, "realtime"))
        if use_graph
        else write_paper_mode_run,
        "ilc": (lambda p: write_graph_run(p, "ilc", 12, "lockstep")) if use_graph else write_ilc_run,
    }
    fallbacks = {"paper_mode": write_paper_mode_run, "ilc": write_ilc_run}
    written: list[Path] = []
    for name, job in jobs.items():
        target = out / name
        _remove_bag(target)
        try:
            path = job(target)
        except RuntimeError as exc:
            if not use_graph or name not in fallbacks:
                raise
            print(f"{name}: the graph's bag is not complete ({exc}); written from the core's closed loop")
            _remove_bag(target)
            path = fallbacks[name](target)
        if path is not None:
            written.append(path)
    return written


def _remove_bag(target: Path) -> None:
    if target.exists():
        for child in sorted(target.iterdir()):
            child.unlink()
        target.rmdir()


def main(argv: list[str] | None = None) -> int:
    """Regenerate the sample bags and print their sizes."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out_dir", nargs="?", help="folder for the bags (default bags/samples)")
    parser.add_argument(
        "--source",
        choices=("auto", "graph", "core"),
        default="auto",
        help="graph: paper mode and ILC from the real node graph; core: the core's closed loop",
    )
    args = parser.parse_args(argv)
    for path in regenerate_samples(args.out_dir, args.source):
        size = sum(f.stat().st_size for f in path.iterdir())
        print(f"{path}  {size / 1024:.0f} KiB")
    return 0


if __name__ == "__main__":
    sys.exit(main())

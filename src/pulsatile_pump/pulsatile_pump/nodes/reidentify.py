"""Re-identification on request, for the supervisor: the programme through the pump it drives.

Not a node. The supervisor's `reidentify` service (pulsatile_pump_interfaces/srv/Reidentify)
calls `GraphIdentification.run`: the identification programme (core.identification, the one
`identify` plays) goes out on `play_once_table`, which the pump plays at once in place of its
duty table (arduino_bridge: as the firmware's chained play-once); `flow`, `period_start` and
`duty_applied` are collected by a helper node spun in its own thread (the supervisor's executor
waits in the service call, so it neither learns nor sends a table meanwhile: a table would end
the firmware's chain) until the pump has played the whole table: seen in `duty_applied` when
the pump reports every sample (sim_pump), else when the flow covers the table from its sync
mark (`rig_programme_end_s`; a rig: `duty_applied` is the firmware's 0.1 s status poll). The
table goes out only once 1 s of flow reached the helper: what flow_sensor published before it
matched the helper's readers never arrives. A pump that reports every sample gives the programme's start
itself (`programme_start`, exact); a rig's programme is lined up with the flow as `identify`
does (cross-correlation, the sync mark, the flow read on the programme's grid:
cli.identify.lined_up). Then it is fitted by core.identification's fit_from_data with the
supervisor's known sensor taken out (a lined-up programme with its start's fraction and clock
rate fitted too, `free_timing`). The supervisor then adopts the model (its parameters, a
controller rebuilt from rest: the programme ends with the pump standing) and publishes it on
`model`.
"""

from __future__ import annotations

import copy
import threading
import time
from typing import Any

import numpy as np
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from std_msgs.msg import String

from .. import ros_interface as ri
from ..core.model import PumpModel
from ..core.sensor import SensorDynamics
from .common import ParamSpec

REIDENTIFY_SERVICE = "reidentify"
SPECS = [
    ParamSpec("reidentify.programme_file", "", "identification programme and fit settings the service "
              "plays (empty: config/identification.yaml)", read_only=True),
]
"""The supervisor's parameters for this service."""
READER_DEPTH = 10000  # blocks the reader may hold (the pump runs 10x real time and more)
PLAYED_MARGIN_S = 2.0  # flow beyond the table's length before a rig's playback counts as done
END_MARGIN_S = 0.2  # flow past the programme's end seen from its sync mark (filter, a block's rounding)
REST_S = 5.0  # duty 0 before the programme: the slow pole (~0.3 s) and the resonance (~0.8 s) die out


def programme_start(duty_t_s: np.ndarray, duty: np.ndarray, played: np.ndarray) -> float | None:
    """Rig time of the programme's first sample in the applied duty, None before it shows.

    The pump starts a play-once table at its next block, in place of the duty table it was
    playing, so the programme is found by content: the first run of samples that equals the
    table (as the PWM plays it) for its first `window` samples (2 s, or all of a shorter table).
    """
    order = np.argsort(duty_t_s, kind="stable")
    t, u = np.asarray(duty_t_s)[order], np.asarray(duty)[order]
    window = min(2000, played.size)
    if u.size < window:
        return None
    tolerance = 0.5 / 255.0
    first = np.abs(u - played[0]) < tolerance
    starts = np.flatnonzero(first & ~np.concatenate([[False], first[:-1]]))
    for index in starts:
        segment = u[index:index + window]
        if segment.size == window and np.all(np.abs(segment - played[:window]) < tolerance):
            return float(t[index])
    return None


def rig_programme_end_s(sent_s: float, marks_s: list[float], length_s: float, clock_error: float) -> float:
    """Flow time (s) by which a rig has played the table: its length (on a pump clock up to
    `clock_error` slow: alignment.MAX_CLOCK_ERROR) past its start. The start is the last sync
    mark since the table went out (the periodic table's boundary the firmware starts it at; a
    chained play-once raises no other, and the pump stops after it), so a chain that starts
    late (a loaded bridge uploading its first chunk) is still recorded to its end; without a
    mark, PLAYED_MARGIN_S past the first flow sample after it went out. A mark more than the
    table's length after that is not the programme's (a pump playing a table again after it)."""
    marks = [m for m in marks_s if sent_s <= m <= sent_s + length_s]
    if not marks:
        return sent_s + length_s + PLAYED_MARGIN_S
    return max(marks) + length_s * (1.0 + clock_error) + END_MARGIN_S


def flow_span_s(blocks: list[tuple[np.ndarray, np.ndarray]]) -> float:
    """Flow time (s) the blocks received so far cover, 0 before two samples."""
    return float(blocks[-1][0][-1] - blocks[0][0][0]) if blocks else 0.0


class GraphIdentification:
    """One identification through the running pump (see module doc)."""

    def __init__(self, parent: Node, timeout_s: float = 60.0):
        self.parent = parent
        self.timeout_s = float(timeout_s)
        self.last_sample_s = -np.inf  # rig time of the programme's last sample: older flow is its own

    def run(self, model: PumpModel, sensor: SensorDynamics, rate_hz: float, programme_file: str = "",
            duration_s: float = 0.0) -> tuple[Any, str]:
        """(IdentificationResult, its summary); raises IdentificationError with the reason.

        duration_s: the programme scaled to last that long (core.identification.programme.
        scaled_to_duration; 0 as configured); a bad one raises PumpConfigError before anything
        is played."""
        # imported here: the identification stack (and cli.identify's figures) is not needed
        # to start the supervisor, only to answer this service
        from ..cli.identify import (
            FLOW_BEFORE_PROGRAMME_S,
            FLOW_WAIT_S,
            held_values_at,
            lined_up_at_marks,
            time_ordered_lpm,
            trim_to_programme,
        )
        from ..core.identification import IdentificationConfig, fit_from_data, programme_table
        from ..core.identification.alignment import MAX_CLOCK_ERROR
        from ..core.identification.errors import IdentificationError
        from ..core.identification.programme import scaled_to_duration

        config = scaled_to_duration(IdentificationConfig.load(programme_file or None), duration_s)
        programme, _segments = programme_table(config, rate_hz)
        # the pump is running the duty table: it stands still first, so the programme starts
        # from rest as `identify` plays it on an idle pump (its lead-in settles from there)
        table = np.concatenate([np.zeros(round(REST_S * rate_hz)), programme])
        node = Node("supervisor_reidentify", namespace=self.parent.get_namespace(),
                    context=self.parent.context)
        flow: list[tuple[np.ndarray, np.ndarray]] = []
        duty: list[tuple[np.ndarray, np.ndarray]] = []
        deep = copy.copy(ri.STREAM_QOS)
        deep.depth = READER_DEPTH
        marks_s: list[float] = []  # period starts on the flow's clock: the programme's sync pulse
        # announced before `flow` (discovery announces a participant's readers in order): once flow
        # arrives from flow_sensor, its period_start writer knows this reader too
        node.create_subscription(ri.PERIOD_START_TYPE, ri.PERIOD_START,
                                 lambda m: marks_s.append(ri.unpack_period_start(m)[1]), ri.EVENT_QOS)
        node.create_subscription(ri.FLOW_TYPE, ri.FLOW,
                                 lambda m: flow.append(ri.unpack_samples(m)), deep)
        node.create_subscription(ri.DUTY_APPLIED_TYPE, ri.DUTY_APPLIED,
                                 lambda m: duty.append(ri.unpack_samples(m)), deep)
        publisher = node.create_publisher(ri.PLAY_ONCE_TABLE_TYPE, ri.PLAY_ONCE_TABLE, ri.LATCHED_QOS)
        executor = SingleThreadedExecutor(context=self.parent.context)
        executor.add_node(node)
        done = threading.Event()
        spinner = threading.Thread(target=lambda: self._spin(executor, done), daemon=True)
        spinner.start()
        try:
            self._wait(lambda: publisher.get_subscription_count() > 0 and node.count_publishers(ri.FLOW) > 0,
                       "no pump on play_once_table / flow")
            # flow reaching this reader, not only a writer known: a rig's flow and sync marks
            # published before flow_sensor matched it are lost (the programme's start among them)
            idle_after = time.monotonic() + FLOW_WAIT_S  # an idle lockstep pump publishes nothing
            self._wait(lambda: flow_span_s(flow) >= FLOW_BEFORE_PROGRAMME_S
                       or (not flow and time.monotonic() > idle_after),
                       "no flow reached the re-identification", progress=lambda: len(flow))
            sent_after = len(flow)
            publisher.publish(ri.pack_table(table, 0, rate_hz, node.get_clock().now().to_msg()))
            played = model.actuator.quantise(table)
            length_s = (table.size - 1.5) / rate_hz

            window: list[float | None] = [None]

            def finished() -> bool:
                if duty:
                    duty_t = np.concatenate([b[0] for b in list(duty)])
                    window[0] = programme_start(duty_t, np.concatenate([b[1] for b in list(duty)]), played)
                    if window[0] is not None:
                        newest_flow = max(b[0][-1] for b in list(flow))  # the flow may trail its duty
                        return min(duty_t.max(), newest_flow) >= window[0] + length_s
                blocks = list(flow)[sent_after:]  # a rig: the flow covers the table from its start
                return bool(blocks) and blocks[-1][0][-1] >= rig_programme_end_s(
                    blocks[0][0][0], list(marks_s), length_s, MAX_CLOCK_ERROR)

            self._wait(finished, "the pump did not play the programme", progress=lambda: len(flow))
        finally:
            done.set()
            spinner.join(timeout=5.0)
            executor.remove_node(node)
            node.destroy_node()
        flow_t, flow_lpm = time_ordered_lpm(flow)
        gaps = int(np.count_nonzero(np.diff(flow_t) > 1.5 / rate_hz))
        if gaps:
            raise IdentificationError(f"{gaps} gaps in the flow while the programme played: the reader "
                                      f"fell behind the pump")
        if window[0] is not None:  # the pump reported every sample: the start is exact
            start = float(window[0])
            inside = (flow_t >= start - 0.5 / rate_hz) & (flow_t < start + (table.size - 0.5) / rate_hz)
            if np.count_nonzero(inside) < table.size:
                raise IdentificationError(f"{table.size - np.count_nonzero(inside)} of the programme's "
                                          f"{table.size} flow samples lost: the reader fell behind the pump")
            duty_t = np.concatenate([b[0] for b in duty])
            u = held_values_at(flow_t[inside], duty_t, np.concatenate([b[1] for b in duty]))
            t, u, q = trim_to_programme(flow_t[inside], u, flow_lpm[inside])
        else:
            t, u, q = lined_up_at_marks(table, flow_t, flow_lpm, marks_s, sensor, rate_hz)
        self.last_sample_s = float(flow_t.max())
        result = fit_from_data(t, u, q, config, model.actuator, model.input_full_scale_counts, sensor,
                               free_timing=window[0] is None)  # lined up: its start and rate fitted too
        timing = result.report.get("timing")
        fitted = "" if not timing else (f"; lining-up fitted with the model: the flow read "
                                        f"{timing['late_samples_mid']:+.2f} samples late, "
                                        f"{timing['rate_error_ppm']:+.0f} ppm")
        return result, f"identified from {t.size} samples ({t.size / rate_hz:.1f} s of programme){fitted}"

    @staticmethod
    def _spin(executor: SingleThreadedExecutor, done: threading.Event) -> None:
        while not done.is_set():
            executor.spin_once(timeout_sec=0.05)

    def _wait(self, predicate, what: str, progress=None) -> None:
        """Until predicate(); gives up after timeout_s without progress (a stopped pump)."""
        from ..core.identification.errors import IdentificationError

        last, marker = time.monotonic(), progress() if progress else None
        while not predicate():
            time.sleep(0.02)
            if progress is not None and progress() != marker:
                last, marker = time.monotonic(), progress()
            if time.monotonic() - last > self.timeout_s:
                raise IdentificationError(f"{what} within {self.timeout_s} s")


def service_type():
    """pulsatile_pump_interfaces/srv/Reidentify (std_srvs/Trigger where it is not built)."""
    try:
        from pulsatile_pump_interfaces.srv import Reidentify

        return Reidentify
    except ImportError:  # pragma: no cover - a workspace without the interfaces package
        from std_srvs.srv import Trigger

        return Trigger


def serve(supervisor: Any, request: Any, response: Any) -> Any:
    """The supervisor's `reidentify` service: identify, adopt, answer with the model."""
    import yaml
    from rclpy.parameter import Parameter

    from ..core.errors import PumpConfigError
    from ..core.identification.errors import IdentificationError
    from ..core.yaml_io import unflatten
    from .run_config import model_from_values, sensor_from_values

    values = supervisor.params.values
    identification = GraphIdentification(supervisor)
    try:
        result, summary = identification.run(model_from_values(values), sensor_from_values(values),
                                             supervisor.rate_hz, str(values["reidentify.programme_file"]),
                                             float(getattr(request, "duration_s", 0.0)))
    except (IdentificationError, PumpConfigError, ValueError) as exc:
        response.success, response.message = False, f"re-identification failed: {exc}"
        supervisor.last_error = response.message
        return response
    # the programme's samples are not periods of the table: drop them and the period they cut
    supervisor.ignore_flow_before_s = identification.last_sample_s
    supervisor.forget_samples()
    supervisor.restarting_from_rest("period after a re-identification (the pump starts from rest)",
                                    identification.last_sample_s)
    params = {**result.model.to_parameters("model."), **result.learning_prior_parameters()}
    supervisor.rebuild_cold = True  # the programme ends with the pump standing: learn from rest
    try:
        # atomically: one change, one rebuild (set_parameters sets, and rebuilds, one by one)
        result_all = supervisor.set_parameters_atomically([Parameter(k, value=v) for k, v in params.items()
                                                          if k in supervisor.params.specs])
    finally:
        supervisor.rebuild_cold = False
    if not result_all.successful:
        response.success, response.message = False, f"identified model refused: {result_all.reason}"
        return response
    text = yaml.safe_dump({"/**": {"ros__parameters": unflatten(
        {**params, "refinement.changes": f"re-identified on request: {summary}"})}}, sort_keys=False)
    supervisor.model_pub.publish(String(data=text))
    response.success = True
    response.message = summary
    if hasattr(response, "model_yaml"):
        response.model_yaml = text
    return response

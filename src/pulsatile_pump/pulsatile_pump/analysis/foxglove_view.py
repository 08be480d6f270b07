"""The run as Foxglove sees it: flow against target, duty, per-period errors, as JSON channels.

Foxglove cannot unpack the contract's sample blocks (Float64MultiArray, [time, value] rows)
into a time series, so this view turns them into one JSON message per (decimated) sample on
channels the layout config/foxglove_layout.json plots. The same view serves two sinks:
- live: nodes/foxglove_bridge_lite.py feeds it from the topics while a run goes on, with
  foxglove-sdk's WebSocket server (bound to 127.0.0.1 unless told otherwise);
- offline: `analyze BAG --foxglove OUT.mcap` feeds it from a recorded bag into an MCAP file.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ..core.metrics import PERIOD_METRIC_FIELDS

FLOW_CHANNEL = "/pump/flow"
DUTY_CHANNEL = "/pump/duty"
METRICS_CHANNEL = "/pump/period_metrics"
STATUS_CHANNEL = "/pump/status"
PRESSURE_CHANNEL = "/pump/pressure"
PA_PER_MMHG = 133.322387415

_NUMBER = {"type": "number"}
FLOW_SCHEMA = {
    "type": "object",
    "properties": {"t_s": _NUMBER, "flow_lpm": _NUMBER, "target_lpm": _NUMBER, "error_pct": _NUMBER},
}
DUTY_SCHEMA = {
    "type": "object",
    "properties": {"t_s": _NUMBER, "duty": _NUMBER, "duty_min": _NUMBER, "duty_max": _NUMBER},
}
PRESSURE_SCHEMA = {
    "title": "pulsatile_pump pressure",
    "type": "object",
    "properties": {
        "channel": {"type": "string", "description": "pressure channel (pressure/<channel>)"},
        "pressure_pa": {"type": "number", "description": "pressure, Pa (sensor_msgs/FluidPressure)"},
        "pressure_mmhg": {"type": "number", "description": "the same in mmHg"},
    },
}
METRICS_SCHEMA = {
    "title": "pulsatile_pump period_metrics",
    "type": "object",
    "properties": {
        name: {"type": ["number", "null"], "description": meaning}  # null: NaN (no value this period)
        for name, meaning in PERIOD_METRIC_FIELDS.items()
    },
}
STATUS_SCHEMA = {
    "title": "pulsatile_pump status",
    "type": "object",
    "properties": {
        "node": {"type": "string", "description": "the node reporting"},
        "state": {"type": "string", "description": "what the node is doing (e.g. running, recording)"},
        "last_error": {"type": "string", "description": "the last problem the node met, empty when none"},
        "refusals": {"type": "integer", "description": "parameter changes refused"},
        "text": {"type": "string", "description": "a status that was not a JSON object, as sent"},
    },
    "additionalProperties": {
        "description": "the node's own counters (docs/INTERFACE.md, `status`)",
        "type": ["number", "string", "boolean", "object", "array", "null"],
    },
}


def json_safe(value: Any) -> Any:
    """NaN and infinities as null: the SDK writes them as NaN, which no JSON parser (Foxglove's,
    a browser's JSON.parse) accepts, so the whole message would be lost."""
    if isinstance(value, float) and not np.isfinite(value):
        return None
    if isinstance(value, Mapping):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    return value


class FoxgloveView:
    """Logs a run's samples, tables and metrics on the view's JSON channels of a foxglove Context."""

    def __init__(
        self, context: Any = None, decimate: int = 10, duty_limits: tuple[float, float] = (0.0, 1.0)
    ):
        import foxglove

        if decimate < 1:
            from ..core.errors import PumpConfigError

            raise PumpConfigError("decimate", decimate, "an integer >= 1 (1 = every sample)")
        self.context = context if context is not None else foxglove.Context()
        self.decimate = int(decimate)
        self.duty_limits = duty_limits
        kwargs = {"message_encoding": "json", "context": self.context}
        self.flow = foxglove.Channel(FLOW_CHANNEL, schema=FLOW_SCHEMA, **kwargs)
        self.duty = foxglove.Channel(DUTY_CHANNEL, schema=DUTY_SCHEMA, **kwargs)
        self.metrics = foxglove.Channel(METRICS_CHANNEL, schema=METRICS_SCHEMA, **kwargs)
        self.status_channel = foxglove.Channel(STATUS_CHANNEL, schema=STATUS_SCHEMA, **kwargs)
        self.pressure_channel = foxglove.Channel(PRESSURE_CHANNEL, schema=PRESSURE_SCHEMA, **kwargs)
        self.reference_lpm: np.ndarray | None = None
        self.period_s: float | None = None
        self.period_start_s: float | None = None
        self._flow_count = 0
        self._duty_count = 0

    # -- inputs --------------------------------------------------------------------------

    def set_reference(self, reference_lpm: np.ndarray, table_rate_hz: float) -> None:
        """The target over one period (l/min per table sample)."""
        self.reference_lpm = np.asarray(reference_lpm, dtype=float)
        self.period_s = self.reference_lpm.size / float(table_rate_hz)

    def period_start(self, start_time_s: float) -> None:
        """A period boundary on the rig clock (s)."""
        self.period_start_s = float(start_time_s)

    def target_at(self, t_s: np.ndarray) -> np.ndarray:
        """Target flow (l/min) at rig times t, from the last period start; NaN before one."""
        t = np.asarray(t_s, dtype=float)
        if self.reference_lpm is None or self.period_start_s is None or not self.period_s:
            return np.full(t.shape, np.nan)
        phase = np.mod(t - self.period_start_s, self.period_s) / self.period_s
        n = self.reference_lpm.size
        grid = np.arange(n + 1) / n
        return np.interp(phase, grid, np.append(self.reference_lpm, self.reference_lpm[0]))

    def flow_block(self, t_s: np.ndarray, flow_lpm: np.ndarray, log_time_ns: int | None = None) -> int:
        """One block of flow samples; returns how many messages were logged."""
        t_all = np.asarray(t_s, float)
        keep = self._decimated(t_all.size, "_flow_count")
        t, q = t_all[keep], np.asarray(flow_lpm, float)[keep]
        target = self.target_at(t)
        for k in range(t.size):
            message = {"t_s": float(t[k]), "flow_lpm": float(q[k])}
            if np.isfinite(target[k]):
                message["target_lpm"] = float(target[k])
                message["error_pct"] = float(100.0 * (q[k] - target[k]) / target[k]) if target[k] > 0 else 0.0
            self.flow.log(message, log_time=self._log_time(log_time_ns, t_all[-1], t[k]))
        return int(t.size)

    def duty_block(self, t_s: np.ndarray, duty: np.ndarray, log_time_ns: int | None = None) -> int:
        """One block of applied duty samples."""
        t_all = np.asarray(t_s, float)
        keep = self._decimated(t_all.size, "_duty_count")
        t, d = t_all[keep], np.asarray(duty, float)[keep]
        low, high = self.duty_limits
        for k in range(t.size):
            message = {"t_s": float(t[k]), "duty": float(d[k]), "duty_min": low, "duty_max": high}
            self.duty.log(message, log_time=self._log_time(log_time_ns, t_all[-1], t[k]))
        return int(t.size)

    def period_metrics(self, values: Mapping[str, float], log_time_ns: int | None = None) -> None:
        """The supervisor's metrics of one period (NaN, a field the period has none of, as null)."""
        self.metrics.log(json_safe({k: float(v) for k, v in values.items()}), log_time=log_time_ns)

    def status(self, values: Mapping[str, Any] | str, log_time_ns: int | None = None) -> None:
        """A node's status report."""
        message = dict(values) if isinstance(values, Mapping) else {"text": str(values)}
        self.status_channel.log(json_safe(message), log_time=log_time_ns)

    def pressure(self, channel: str, pressure_pa: float, log_time_ns: int | None = None) -> None:
        """One (decimated) pressure value of a channel, Pa."""
        message = {"channel": channel, "pressure_pa": float(pressure_pa),
                   "pressure_mmhg": float(pressure_pa) / PA_PER_MMHG}
        self.pressure_channel.log(json_safe(message), log_time=log_time_ns)

    # -- helpers -------------------------------------------------------------------------

    def _decimated(self, size: int, counter: str) -> np.ndarray:
        start = getattr(self, counter)
        index = np.arange(start, start + size)
        setattr(self, counter, start + size)
        return np.flatnonzero(index % self.decimate == 0)

    @staticmethod
    def _log_time(base_ns: int | None, block_end_s: float, t_s: float) -> int | None:
        """Per-sample log times: the block's log time less the sample's distance from its end."""
        if base_ns is None:
            return None
        return int(base_ns - round((block_end_s - t_s) * 1e9))


def write_bag_view(record, path: str | Path, decimate: int = 10) -> Path:
    """A recorded run (analysis.bag_reader.RunRecord) as an MCAP file of the view's channels."""
    import foxglove

    from .periods import table_rate_hz  # the table rate rule the analysis uses

    path = Path(path)
    context = foxglove.Context()
    model = record.model()
    limits = (model.actuator.duty_min, model.actuator.duty_max) if model is not None else (0.0, 1.0)
    writer = foxglove.open_mcap(path, allow_overwrite=True, context=context)
    try:
        view = FoxgloveView(context, decimate, limits)
        epoch_ns = record.period_starts[0].log_time_ns if record.period_starts else 0
        offset_s = record.period_starts[0].start_time_s if record.period_starts else float(record.flow_t_s[0])

        def stamp(t_s: float) -> int:
            return int(epoch_ns + round((t_s - offset_s) * 1e9))

        if record.references_lpm:
            reference = record.references_lpm[0].value
            view.set_reference(reference, table_rate_hz(record, reference.size))
        starts = iter(record.period_starts)
        next_start = next(starts, None)
        block = int(max(round(record.flow_rate_hz / 20.0), 1))  # 50 ms pieces, as recorded
        for begin in range(0, record.flow_t_s.size, block):
            t = record.flow_t_s[begin : begin + block]
            while next_start is not None and next_start.start_time_s <= t[0] + 0.5 / record.flow_rate_hz:
                view.period_start(next_start.start_time_s)
                next_start = next(starts, None)
            view.flow_block(t, record.flow_lpm[begin : begin + block], stamp(float(t[-1])))
        for begin in range(0, record.duty_t_s.size, block):
            t = record.duty_t_s[begin : begin + block]
            view.duty_block(t, record.duty[begin : begin + block], stamp(float(t[-1])))
        for channel, (t_p, pa) in record.pressure.items():
            for k in range(t_p.size):
                view.pressure(channel, float(pa[k]), stamp(float(t_p[k])))
        for stamped in record.period_metrics:
            view.period_metrics(stamped.value, stamped.log_time_ns)
        for stamped in record.status:
            view.status(stamped.value, stamped.log_time_ns)
    finally:
        writer.close()
    return path


def _series(path: str, label: str, colour: str | None = None, dashed: bool = False) -> Any:
    import foxglove.layouts as fl

    return fl.PlotSeries(
        value=path,
        label=label,
        color=colour,
        enabled=True,
        timestamp_method="receiveTime",
        line_style="dashed" if dashed else None,
    )


def build_layout() -> Any:
    """The Foxglove layout of the view's channels (foxglove.layouts), as shipped in config/."""
    import foxglove.layouts as fl

    def plot(title: str, series: list[Any]) -> Any:
        config = fl.PlotConfig(
            paths=series, show_legend=True, legend_display="floating", x_axis_val="timestamp"
        )
        return fl.PlotPanel(title=title, config=config)

    flow = plot(
        "Flow vs target [l/min]",
        [
            _series(f"{FLOW_CHANNEL}.flow_lpm", "measured", "#404040"),
            _series(f"{FLOW_CHANNEL}.target_lpm", "target", "#e07020"),
        ],
    )
    duty = plot(
        "Duty applied (fraction of the supply) and its limits",
        [
            _series(f"{DUTY_CHANNEL}.duty", "duty", "#202020"),
            _series(f"{DUTY_CHANNEL}.duty_min", "duty min", "#a0a0a0", dashed=True),
            _series(f"{DUTY_CHANNEL}.duty_max", "duty max", "#a0a0a0", dashed=True),
        ],
    )
    errors = plot(
        "Error per period [%] (10 Hz zero-phase filtered, the paper's metric)",
        [
            _series(f"{METRICS_CHANNEL}.mean_pct", "mean error"),
            _series(f"{METRICS_CHANNEL}.max_pct", "max error"),
        ],
    )
    instant = plot("Instantaneous error of the raw flow [%]", [_series(f"{FLOW_CHANNEL}.error_pct", "error")])
    pressure = plot("Pressure [mmHg]", [_series(f"{PRESSURE_CHANNEL}.pressure_mmhg", "pressure", "#2060c0")])
    status = fl.RawMessagesPanel(title="Status", config=fl.RawMessagesConfig(topic_path=STATUS_CHANNEL))
    lower = fl.SplitContainer(
        direction="row",
        items=[
            fl.SplitItem(
                content=fl.SplitContainer(
                    direction="column",
                    items=[fl.SplitItem(content=duty), fl.SplitItem(content=instant),
                           fl.SplitItem(content=pressure)],
                )
            ),
            fl.SplitItem(
                content=fl.SplitContainer(
                    direction="column",
                    items=[fl.SplitItem(proportion=2, content=errors), fl.SplitItem(content=status)],
                )
            ),
        ],
    )
    root = fl.SplitContainer(
        direction="column", items=[fl.SplitItem(content=flow), fl.SplitItem(content=lower)]
    )
    return fl.Layout(content=root)


def layout_json() -> str:
    """The layout as pretty JSON (what config/foxglove_layout.json holds)."""
    import json

    return json.dumps(json.loads(build_layout().to_json()), indent=2) + "\n"


def main(argv: list[str] | None = None) -> int:
    """Write the layout: python -m pulsatile_pump.analysis.foxglove_view [PATH]."""
    import sys

    from ..core.paths import config_file

    args = sys.argv[1:] if argv is None else argv
    target = Path(args[0]) if args else config_file("foxglove_layout.json")
    target.write_text(layout_json())
    print(target)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

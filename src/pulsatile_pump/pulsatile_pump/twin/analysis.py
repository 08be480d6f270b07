"""What a twin run did, judged against what really happened (truth log, harness log).

The truth log (server.TRUTH_COLUMNS) gives, for every DAQ sample flow_sensor got, the firmware
time it was taken at and the true flow. The harness log gives the firmware's sync edges on the
firmware clock. So for each period the graph scored (period_metrics: start_time_s on the DAQ
clock) this module finds:
  - the true period start on the DAQ: the firmware's sync edge mapped onto the DAQ's sample
    index (fractional), against the sample flow_sensor cut the period at (within one sample:
    the first sample at or after the edge);
  - the period's true length in DAQ samples, against the one between consecutive cuts;
  - the error of the true flow (before the sensor) on the firmware's time base: the period's
    table samples are at edge + j / table rate on the firmware clock, interpolated from the
    truth log, scored with the paper's metric like the measured flow;
  - the error of the true flow at the DAQ samples the period was cut into, resampled onto the
    table as the supervisor does (core.period_cut): what the ILC aligned. The two differ by the
    cut's sub-sample phase: the first DAQ sample after the edge is up to one sample late, a
    shift no DAQ sees (at 0 ppm it stays put: 0.63 ms here, worth up to 0.07 pp on the
    fistula waveform; with skew it walks through the grid).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..core.metrics import period_error
from ..core.period_cut import resample_to_table
from .server import read_truth


def reference_lpm(rate_hz: float = 1000.0) -> np.ndarray:
    """The shipped waveform (fistula_paper.yaml) at the table rate, l/min: what the runs are scored on."""
    from ..core.paths import config_file
    from ..core.waveform import FourierWaveform

    return FourierWaveform.from_yaml(config_file("waveforms", "fistula_paper.yaml")).sample(rate_hz)[1]


def firmware_sync_edges_s(harness_log: str | Path) -> np.ndarray:
    """Rising edges of the sync pin on the firmware clock (s), from a pp_harness log."""
    edges = []
    for line in Path(harness_log).read_text().splitlines():
        parts = line.split()
        if len(parts) == 4 and parts[0] == "PIN" and parts[2] == "SYNC" and parts[3] == "1":
            edges.append(int(parts[1]) / 16_000_000)
    return np.array(edges)


@dataclass(frozen=True)
class PeriodCut:
    """One scored period against the truth (samples on the DAQ clock)."""

    period_index: int
    cut_sample: int
    true_start_sample: float
    cut_length: int | None
    true_length: float | None
    measured_mean_pct: float
    true_mean_pct: float
    daq_true_mean_pct: float = float("nan")

    @property
    def start_error_samples(self) -> float:
        """Cut sample minus the first DAQ sample at or after the true edge."""
        return self.cut_sample - float(np.ceil(self.true_start_sample - 1e-9))

    @property
    def cut_right(self) -> bool:
        """Start within one sample, length within one sample of the firmware's period."""
        start_ok = abs(self.start_error_samples) <= 1
        length_ok = self.cut_length is None or abs(self.cut_length - self.true_length) <= 1
        return start_ok and length_ok


def period_cuts(rows: list[dict], truth_path: str | Path, harness_log: str | Path,
                reference_lpm: np.ndarray, table_rate_hz: float, daq_rate_hz: float) -> list[PeriodCut]:
    """Every scored period (rows of period_metrics) against the firmware's and the plant's truth."""
    truth = read_truth(truth_path)
    order = np.argsort(truth["daq_index"])
    index, t_fw, true_flow = (truth[k][order] for k in ("daq_index", "firmware_t_s", "true_flow_lpm"))
    edges_fw = firmware_sync_edges_s(harness_log)
    edges_fw = edges_fw[(edges_fw >= t_fw[0]) & (edges_fw <= t_fw[-1])]
    edge_samples = np.interp(edges_fw, t_fw, index)  # the true edge, fractional DAQ sample
    n = reference_lpm.size
    cuts: list[PeriodCut] = []
    starts = sorted((int(r["period_index"]), float(r["start_time_s"]), float(r["mean_pct"])) for r in rows
                    if np.isfinite(r["start_time_s"]))  # not a controller's opening announcement
    for k, (period, start_s, mean_pct) in enumerate(starts):
        cut = round(start_s * daq_rate_hz)
        if edge_samples.size == 0:
            break
        nearest = int(np.argmin(np.abs(edge_samples - cut)))
        true_start = float(edge_samples[nearest])
        cut_length = true_length = None
        if k + 1 < len(starts) and starts[k + 1][0] == period + 1 and nearest + 1 < edge_samples.size:
            cut_length = round(starts[k + 1][1] * daq_rate_hz) - cut
            true_length = float(edge_samples[nearest + 1] - true_start)
        grid_fw = edges_fw[nearest] + np.arange(n) / table_rate_hz
        if grid_fw[-1] > t_fw[-1]:
            true_pct = float("nan")
        else:
            true_flow_fw = np.interp(grid_fw, t_fw, true_flow)
            true_pct = period_error(true_flow_fw, reference_lpm, table_rate_hz).mean_pct
        daq_pct = _daq_true_pct(index, true_flow, cut, cut_length or n, reference_lpm, table_rate_hz)
        cuts.append(PeriodCut(period, cut, true_start, cut_length, true_length, mean_pct, true_pct, daq_pct))
    return cuts


def _daq_true_pct(index: np.ndarray, true_flow: np.ndarray, cut: int, length: int,
                  reference_lpm: np.ndarray, table_rate_hz: float) -> float:
    """The true flow at DAQ samples cut .. cut + length (NaN where not delivered), onto the table."""
    wanted = cut + np.arange(length + 1)
    at = np.clip(np.searchsorted(index, wanted), 0, index.size - 1)
    grid = np.where(index[at] == wanted, true_flow[at], np.nan)
    flow = resample_to_table(grid, length, reference_lpm.size)
    if np.isnan(flow).any():
        return float("nan")
    return period_error(flow, reference_lpm, table_rate_hz).mean_pct


def twin_speed(twin_log: str | Path) -> tuple[float, float] | None:
    """(firmware seconds, wall seconds) the twin process ran, from its TWIN_SPEED line."""
    for line in Path(twin_log).read_text(errors="replace").splitlines():
        if line.startswith("TWIN_SPEED"):
            fields = dict(part.split("=", 1) for part in line.split()[1:])
            return float(fields["firmware_s"]), float(fields["wall_s"])
    return None


def core_runner_errors(periods: int, seed: int, delay_periods: int = 1,
                       settle_periods: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """The yardstick: the core's closed loop (run_closed_loop) with the ILC on the twin's plant
    (config/twin.yaml: its rig file, the DAQ's noise), the update landing `delay_periods` late as
    on the Arduino, the plant first settled under the first table for `settle_periods` (as in
    the twin: the bridge plays it while the graph starts, the first scored period is a steady
    one, not the start from rest). Returns (measured, true-flow) mean % per period."""
    from dataclasses import replace

    from ..core.closed_loop import run_closed_loop
    from ..core.control.ilc import IlcSettings
    from ..core.control.modes import make_controller
    from ..core.model import PumpModel
    from ..core.paths import config_file
    from ..core.rig import SimulatedRig
    from ..core.sensor import SensorDynamics
    from ..core.waveform import FourierWaveform
    from ..core.yaml_io import read_ros_parameters
    from .config import TwinConfig

    twin = TwinConfig.load()
    rig = twin.rig()
    rig = SimulatedRig(rig.plant, replace(rig.config, noise_rms_lpm=twin.daq.noise_rms_lpm, seed=seed))
    controller = make_controller(
        "ilc", PumpModel.load(config_file("model.yaml")),
        FourierWaveform.from_yaml(config_file("waveforms", "fistula_paper.yaml")), 1000.0,
        ilc=IlcSettings(update_delay_periods=delay_periods),
        # the sensor the supervisor assumes: sensor.* of the model file, else its defaults
        sensor=SensorDynamics.from_parameters(read_ros_parameters(config_file("model.yaml"))),
    )
    for _ in range(settle_periods):
        rig.run(np.asarray(controller.table(), dtype=float))
    results = run_closed_loop(rig, controller, periods, delay_periods=delay_periods)
    reference = controller.reference_lpm
    measured = np.array([r.error.mean_pct for r in results])
    true = np.array([period_error(r.true_flow_lpm, reference, 1000.0).mean_pct for r in results])
    return measured, true

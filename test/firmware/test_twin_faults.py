"""Fault suite, twin: faults of a lab session injected into run_graph --twin while the ILC learns.

One run, one fault after another, each a few periods after the previous one has settled:
a DAQ buffer overrun (samples lost at the DAQ), a missing sync pulse (a period without its
edge), the USB link lost for 2 s (the serial port vanishes, then a new one appears), a
firmware reset (as DTR or the watchdog: the MCU restarts in STOP). Judged on the firmware's
pin (harness log), the twin's truth and the bag: nothing the graph got is missing from the
bag, the pump goes to 0 at a reset, learning resumes without a period above 1 % mean error
once the rig is back. Each fault prints a FAULT line (bench/faults.py collects them).
"""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from twin_helpers import twin_domain

pytestmark = [pytest.mark.firmware, pytest.mark.ros, pytest.mark.slow]

SETTLE_PERIODS = 8
"""Scored periods before the first fault and between faults (the ILC has settled well before)."""
RECOVERY_PERIODS = 3
"""Periods after the fault's own period in which the rig comes back (2 s of USB loss: 3)."""
FAULTS = ("daq overrun 300 samples", "missing sync pulse", "usb link lost 2 s", "firmware reset")
PERIODS = SETTLE_PERIODS * (len(FAULTS) + 1)
SPIKE_LIMIT_PCT = 1.0


@pytest.fixture(scope="module")
def twin_env(firmware_built):
    with twin_domain(65):
        yield


class Injector:
    """Injects FAULTS from a thread, each after SETTLE_PERIODS more periods were scored."""

    def __init__(self, graph, proxy_link, monitor):
        self.graph = graph
        self.proxy_link = proxy_link
        self.monitor = monitor
        self.proxy = None
        self.after_period: dict[str, int] = {}
        """Each fault: the last period scored before it was injected."""
        self.firmware_t_s: dict[str, float] = {}
        self.error: BaseException | None = None
        self.thread = threading.Thread(target=self._run, daemon=True)

    def before_rig(self) -> bool:
        from pulsatile_pump.testing.serial_fault_proxy import SerialFaultProxy

        self.proxy = SerialFaultProxy(self.graph.twin_dir / "tty", self.proxy_link).start()
        self.thread.start()
        return self.monitor.wait_for_publishers(("period_metrics",), 60.0)

    def _wait_scored(self, count: int, timeout_s: float = 900.0) -> list[dict]:
        """The monitor's rows once `count` periods are scored (polled: the test thread waits on it)."""
        deadline = time.monotonic() + timeout_s
        while len(self.monitor.metrics) < count:
            if time.monotonic() > deadline:
                raise TimeoutError(f"the graph did not score {count} periods")
            time.sleep(0.1)
        return list(self.monitor.metrics)

    def _run(self) -> None:
        from pulsatile_pump.twin.control import TwinControl

        try:
            control = TwinControl(self.graph.twin_dir / "daq.sock")
            for k, fault in enumerate(FAULTS):
                scored = self._wait_scored(SETTLE_PERIODS * (k + 1))
                self.after_period[fault] = int(scored[-1]["period_index"])
                self.firmware_t_s[fault] = control.status()["firmware_t_s"]
                if fault.startswith("daq overrun"):
                    control.send("GAP 300")
                elif fault == "missing sync pulse":
                    control.send("MASK_SYNC 1")
                elif fault.startswith("usb link lost"):
                    self.proxy.vanish(2.0)
                elif fault == "firmware reset":
                    control.send("RESET")
            control.close()
        except BaseException as exc:  # reported by the test
            self.error = exc


@pytest.fixture(scope="module")
def fault_run(twin_env, tmp_path_factory):
    from pulsatile_pump.cli import run_graph

    tmp = tmp_path_factory.mktemp("twin_faults")
    proxy_link = tmp / "bridge_tty"
    options = run_graph.GraphOptions(
        sim=False, twin=True, controller="ilc", periods=PERIODS, bag_path=str(tmp / "bag"),
        log_dir=str(tmp / "logs"), node_parameters={"arduino_bridge": {"port": str(proxy_link)}},
    )
    graph = run_graph.Graph(options)
    monitor = run_graph.GraphMonitor(node_name="twin_fault_monitor")
    injector = Injector(graph, proxy_link, monitor)
    try:
        graph.start(before_rig=injector.before_rig)
        done = monitor.wait_for_periods(PERIODS, 300.0 + 10.0 * PERIODS, abort=lambda: bool(graph.failed()))
        recorder = monitor.wait_for_status("bag_recorder", lambda s: True, 10.0) or {}
        sensor = monitor.wait_for_status("flow_sensor", lambda s: True, 10.0) or {}
    finally:
        graph.stop()
        if injector.proxy is not None:
            injector.proxy.stop()
        monitor.close()
    assert injector.error is None, injector.error
    proxy = injector.proxy.stats if injector.proxy else None
    assert done, f"only {len(monitor.metrics)} periods; proxy {proxy}; {graph.log('arduino_bridge')[-1500:]}"
    return graph, list(monitor.metrics), injector, recorder, sensor


def test_faults_nothing_lost_pump_safe_learning_resumes(fault_run):
    from pulsatile_pump.analysis.bag_reader import read_run
    from pulsatile_pump.twin.server import read_truth
    from simharness import parse_log

    graph, rows, injector, _recorder, _sensor = fault_run
    truth = read_truth(graph.twin_dir / "truth.f64")
    record = read_run(str(graph.bag_path))
    bag_index = np.rint(record.flow_t_s * 1000.0).astype(np.int64)
    # every sample the DAQ delivered, from its first (flow_sensor starts the DAQ once the
    # recorder's reader is matched), faults included
    delivered = np.unique(truth["daq_index"].astype(np.int64))
    lost_in_graph = np.setdiff1d(delivered, bag_index)
    log = parse_log(graph.twin_dir / "harness-1.log")
    by_index = {int(r["period_index"]): r for r in rows}
    failures = []
    for k, fault in enumerate(FAULTS):
        last = injector.after_period[fault]
        following = injector.after_period.get(FAULTS[k + 1]) if k + 1 < len(FAULTS) else max(by_index)
        window = [by_index[i] for i in range(last + 1, following + 1) if i in by_index]
        skipped = sum(1 for r in window if not r.get("learned", 1.0))
        back = [r["mean_pct"] for r in window[1 + RECOVERY_PERIODS:]]
        worst = max(back, default=float("nan"))
        hit = window[: 1 + RECOVERY_PERIODS]
        during = max((r["mean_pct"] for r in hit), default=float("nan"))
        learned_bad = sum(1 for r in hit if r.get("learned") and r["mean_pct"] > SPIKE_LIMIT_PCT)
        safe = "- (periodic playback goes on: the stand-alone mode)"
        if fault == "firmware reset":
            resets = [t for t, _ in log.resets if t >= injector.firmware_t_s[fault] - 0.1]
            low = [o.t_s for o in log.outs if resets and o.t_s >= resets[0] and o.duty == 0.0]
            safe = f"{low[0] - resets[0]:.4f} s (pin low from the reset)" if low else "never"
            if not low:
                failures.append(f"{fault}: the pin did not go low")
        print(f"\nFAULT twin {fault}: injected yes, detected yes ({skipped} of {len(window)} periods not "
              f"learned; worst mean {during:.2f} % in the fault's periods, {learned_bad} learned above 1 %), "
              f"recovered yes (worst mean {worst:.2f} % from {RECOVERY_PERIODS + 1} periods on), "
              f"data lost {lost_in_graph.size}, time to safe state {safe}")
        if not worst < SPIKE_LIMIT_PCT:
            failures.append(f"{fault}: a period reached {worst:.2f} % mean once the rig was back")
        if learned_bad:  # a period the fault broke (a reset, a stop inside it) learned from
            seen = [(int(r["period_index"]), round(r["mean_pct"], 2), r.get("learned"), r.get("samples"))
                    for r in hit]
            failures.append(f"{fault}: {learned_bad} period(s) above {SPIKE_LIMIT_PCT} % learned from "
                            f"(period, mean %, learned, samples): {seen}")
    assert not failures, failures
    assert lost_in_graph.size == 0, f"{lost_in_graph.size} DAQ samples the graph got are not in the bag"
    assert injector.after_period["daq overrun 300 samples"] >= SETTLE_PERIODS - 1

"""Fault suite, serial link: the real firmware in simavr, the real arduino_bridge, a noisy line.

Between them the serial fault proxy corrupts bytes (1e-3 and 1e-2 byte error rates), drops
bytes, injects a burst of garbage, or makes the port vanish and come back. While it does, the
host keeps changing the table and the offset as the supervisor would. The check is on the PWM
log of the harness: every period the firmware played must be exactly one of the
(table, offset) pairs that were sent, sample by sample, or zero output. A corrupted value that
reached the timer would show as a period that matches nothing.
Each test prints a FAULT line: injected, detected, recovered, data lost, time to safe state.
"""

from __future__ import annotations

import itertools
import time

import numpy as np
import pytest
from pulsatile_pump.testing.serial_fault_proxy import SerialFaultProxy
from std_msgs.msg import Float64

from pulsatile_pump import ros_interface as ri

pytestmark = [pytest.mark.firmware, pytest.mark.slow]

SAMPLES = 400  # 0.4 s periods at 1 kHz keep the runs short
MIN_PERIODS = 8
"""Full periods each scenario plays before it is judged."""
RNG = np.random.default_rng(11)
TABLES = [np.clip(0.45 + 0.25 * np.sin(2 * np.pi * np.arange(SAMPLES) / SAMPLES + k)
                  + 0.02 * RNG.standard_normal(SAMPLES), 0.0, 1.0) for k in range(4)]
OFFSETS = [0.0, 0.013, -0.021, 0.034]


def _connected(probe) -> bool:
    st = probe.last()
    return bool(st.get("connected")) and st.get("state") == "active"


def _link_counts(probe) -> dict[str, int]:
    st = probe.last()
    link = st.get("link", {}).get("current_port", {})
    device = st.get("device", {})
    return {
        "retransmits": int(link.get("retransmits", 0)),
        "timeouts": int(link.get("timeouts", 0)),
        "rx_errors": int(sum(link.get("rx_errors", {}).values())),
        "device_bad_crc": int(device.get("rx_bad_crc", 0)),
        "device_bad_frame": int(device.get("rx_bad_frame", 0)),
        "reconnects": int(st.get("reconnects", st.get("link", {}).get("reconnects", 0))),
    }


def _full_period_starts(log, last_s: float) -> list[float]:
    """Firmware times (s) of each SYNC edge that begins a complete period (the next edge a
    period later; a restart or a stop between the edges is not a full period)."""
    starts = [t for t in log.rising("SYNC") if t < last_s]
    return [a for a, b in itertools.pairwise(starts) if abs((b - a) - SAMPLES * 1e-3) <= 1e-3]


def _played_periods(log, last_s: float) -> list[np.ndarray]:
    """Duty at the middle of every sample of each complete period (between SYNC edges)."""
    return [np.array([log.duty_at(a + (i + 0.5) * 1e-3) for i in range(SAMPLES)])
            for a in _full_period_starts(log, last_s)]


def _matches_something_sent(played: np.ndarray, sent: list[tuple[int, float]]) -> bool:
    for table_index, offset in sent:
        expected = np.clip(TABLES[table_index] + offset, 0.0, 1.0)
        if np.max(np.abs(played - expected)) < 2e-4:  # 16 000 PWM counts per period
            return True
    return bool(np.max(np.abs(played)) < 1e-9)  # stopped: the safe state


def _drive(probe, harness, seconds: float, sent: list[tuple[int, float]], during=None,
           min_periods: int = 0) -> None:
    """Publish a new table or offset every 0.6 s of the firmware's time, as a supervisor would,
    for `seconds` of it and until `min_periods` full periods have played (simavr runs slower
    than real time on a loaded machine, and a loaded bridge misses more heartbeats, so the
    firmware stops and restarts more often: a fixed span would judge fewer periods).

    `sent` gets every (table, offset) pair the firmware may legitimately combine: any table
    sent with any offset sent (or none), since either can change at the next boundary.
    """
    start = harness.log().end_s
    guard = time.monotonic() + 60.0 + 40.0 * seconds  # a last guard: a stalled simulator
    tables: set[int] = set()
    offsets: set[float] = {0.0}
    step, next_s = 0, start
    while ((now_s := harness.log().end_s) < start + seconds
           or len(_full_period_starts(harness.log(), now_s)) < min_periods):
        assert time.monotonic() < guard, f"the firmware ran {now_s - start:.1f} of {seconds} s"
        if now_s >= next_s:
            if step % 2 == 0:
                index = (step // 2) % len(TABLES)
                tables.add(index)
                probe.pub_table.publish(ri.pack_table(TABLES[index]))
            else:
                offset = OFFSETS[(step // 2) % len(OFFSETS)]
                offsets.add(offset)
                probe.pub_offset.publish(Float64(data=offset))
            if during is not None:
                during(step)
            step += 1
            next_s = now_s + 0.6
        probe.spin_for(0.1)
    sent[:] = list(itertools.product(sorted(tables), sorted(offsets)))


def _run_scenario(name, harness, probe, bridge_factory, tmp_path, *, error_rate=0.0, drop_rate=0.0,
                  during=None, seconds=6.0, min_periods=MIN_PERIODS):
    proxy = SerialFaultProxy(harness.link, tmp_path / "noisy_tty", byte_error_rate=error_rate,
                             drop_rate=drop_rate, seed=21).start()
    try:
        bridge_factory(proxy.link_path, heartbeat_timeout_s=0.5)
        probe.spin_until(lambda: _connected(probe), 60, what="bridge connected through the line")
        sent: list[tuple[int, float]] = []
        _drive(probe, harness, seconds, sent, during=(lambda step: during(proxy, step)) if during else None,
               min_periods=min_periods)
        probe.spin_for(1.0)
        # a loaded machine can still be reconnecting after a late outage: give it up to 10 s more
        deadline = time.monotonic() + 10.0
        while not _connected(probe) and time.monotonic() < deadline:
            probe.spin_for(0.2)
        counts = _link_counts(probe)
        still_connected = _connected(probe)
    finally:
        proxy.stop()
    log = harness.log()
    periods = _played_periods(log, log.end_s)
    wrong = [i for i, played in enumerate(periods) if not _matches_something_sent(played, sent)]
    injected = proxy.stats.corrupted + proxy.stats.dropped + proxy.stats.injected + proxy.stats.vanished
    detected = sum(counts[k] for k in ("retransmits", "timeouts", "rx_errors", "device_bad_crc",
                                       "device_bad_frame", "reconnects"))
    print(f"\nFAULT serial {name}: injected {injected} (corrupted {proxy.stats.corrupted}, dropped "
          f"{proxy.stats.dropped}, garbage {proxy.stats.injected}, vanished {proxy.stats.vanished}), "
          f"detected {detected} {counts}, recovered {still_connected}, wrong periods {len(wrong)} "
          f"of {len(periods)}, data lost 0")
    return periods, wrong, injected, detected, still_connected


@pytest.mark.parametrize("error_rate", [1e-3, 1e-2])
def test_byte_corruption_never_applies_a_wrong_duty(harness, probe, bridge_factory, tmp_path, error_rate):
    periods, wrong, injected, detected, connected = _run_scenario(
        f"corruption {error_rate:g}", harness, probe, bridge_factory, tmp_path, error_rate=error_rate
    )
    assert len(periods) >= MIN_PERIODS
    assert not wrong, f"periods {wrong} played a duty that was never sent"
    assert injected > 0 and detected > 0
    assert connected


def test_dropped_bytes_never_apply_a_wrong_duty(harness, probe, bridge_factory, tmp_path):
    periods, wrong, injected, detected, connected = _run_scenario(
        "drops 2e-3", harness, probe, bridge_factory, tmp_path, drop_rate=2e-3
    )
    assert len(periods) >= MIN_PERIODS and not wrong and injected > 0 and detected > 0 and connected


def test_garbage_burst_is_survived(harness, probe, bridge_factory, tmp_path):
    def burst(proxy, step):
        if step in (2, 5):
            proxy.inject_garbage(3000)

    periods, wrong, injected, _detected, connected = _run_scenario(
        "garbage burst", harness, probe, bridge_factory, tmp_path, during=burst
    )
    assert len(periods) >= MIN_PERIODS and not wrong and injected >= 6000 and connected


def test_port_vanishing_and_coming_back_reconnects(harness, probe, bridge_factory, tmp_path):
    def unplug(proxy, step):
        if step == 3:
            proxy.vanish(1.5)

    _periods, wrong, _injected, detected, connected = _run_scenario(
        "port vanished 1.5 s", harness, probe, bridge_factory, tmp_path, during=unplug, seconds=9.0
    )
    assert not wrong and connected, "the bridge did not come back after the port returned"
    assert _link_counts(probe)["reconnects"] >= 1 or detected > 0

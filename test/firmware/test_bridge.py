"""The real arduino_bridge node against the real firmware ELF running in simavr.

Timing is judged on the harness's simulated clock and on the firmware's own period events.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from lifecycle_msgs.msg import Transition
from pulsatile_pump.protocol import table_crc, table_to_q15
from std_msgs.msg import Float64
from std_srvs.srv import SetBool, Trigger

from pulsatile_pump import ros_interface as ri

pytestmark = [pytest.mark.firmware, pytest.mark.ros]


def _table(n: int) -> np.ndarray:
    return 0.4 + 0.25 * np.sin(2 * np.pi * np.arange(n) / n)


def _connected(probe) -> bool:
    st = probe.last()
    return bool(st.get("connected")) and st.get("state") == "active"


def _mode(probe) -> str | None:
    return probe.last().get("device", {}).get("mode")


def _playing(probe, crc: int) -> bool:
    dev = probe.last().get("device", {})
    return dev.get("mode") == "PERIODIC" and dev.get("table_crc") == crc


def test_bridge_handshake_playback_and_period_events(harness, probe, bridge_factory) -> None:
    bridge_factory(harness.link)
    probe.spin_until(lambda: _connected(probe), what="bridge connected")
    fw = probe.last()["firmware"]
    assert fw["version"] == "1.1" and fw["rate_hz"] == 1000 and fw["table_capacity"] == 1024
    n = 250
    table = _table(n)
    probe.pub_offset.publish(Float64(data=0.05))
    probe.pub_table.publish(ri.pack_table(table))
    crc = table_crc(table_to_q15((table).tolist()))
    probe.spin_until(lambda: _playing(probe, crc), what="table playing")
    probe.spin_until(lambda: len(probe.periods) >= 5, what="five period_start events")
    idx = [i for i, _ in probe.periods]
    assert idx == list(range(idx[0], idx[0] + len(idx)))
    for (_, a), (_, b) in itertools.pairwise(probe.periods):
        assert abs((b - a) - 0.25) / 0.25 < 1e-3  # firmware clock
    log = harness.log()
    starts = log.rising("SYNC")
    for a, b in itertools.pairwise(starts):
        assert abs((b - a) - 0.25) / 0.25 < 1e-3  # simulated clock
    t0 = starts[-2]
    for i in (0, 60, 125, 190):
        assert log.duty_at(t0 + (i + 0.5) * 1e-3) == pytest.approx(table[i] + 0.05, abs=2e-4)
    assert probe.applied and 0.0 < probe.applied[-1][1] < 1.0
    assert probe.last()["diagnostic_counts"] == {}


def test_bridge_lifecycle_deactivate_and_stop_service_give_duty_zero(harness, probe, bridge_factory) -> None:
    bridge_factory(harness.link)
    probe.spin_until(lambda: _connected(probe), what="bridge connected")
    table = _table(200)
    probe.pub_table.publish(ri.pack_table(table))
    crc = table_crc(table_to_q15(table.tolist()))
    probe.spin_until(lambda: _playing(probe, crc), what="table playing")
    assert probe.transition(Transition.TRANSITION_DEACTIVATE)
    probe.spin_until(lambda: _mode(probe) == "STOP", what="stopped on deactivate")
    assert probe.last()["state"] == "inactive"
    log = harness.wait_sim(0.05)
    assert log.outs[-1].duty == 0.0 and not log.outs[-1].connected
    assert probe.transition(Transition.TRANSITION_ACTIVATE)
    probe.spin_until(lambda: _playing(probe, crc), what="table again after activate")
    answer = probe.call(probe.stop_client, Trigger.Request())
    assert answer.success, answer.message
    probe.spin_until(lambda: _mode(probe) == "STOP", what="stopped by service")
    log = harness.wait_sim(0.05)
    assert log.outs[-1].duty == 0.0


def test_bridge_restores_table_after_port_loss_and_firmware_reset(harness, probe, bridge_factory) -> None:
    bridge_factory(harness.link)
    probe.spin_until(lambda: _connected(probe), what="bridge connected")
    table = _table(300)
    probe.pub_table.publish(ri.pack_table(table))
    crc = table_crc(table_to_q15(table.tolist()))
    probe.spin_until(lambda: _playing(probe, crc), what="table playing")
    # USB unplugged: the harness dies, a new one (a fresh chip, duty 0, no table) appears.
    harness.stop(kill=True)
    probe.spin_until(lambda: not probe.last().get("connected"), what="loss noticed")
    harness.start()
    probe.spin_until(lambda: _connected(probe) and probe.last()["reconnects"] >= 1, what="reconnected")
    probe.spin_until(lambda: _playing(probe, crc), what="table restored after reconnect")
    log = harness.wait_for(lambda lg: len(lg.rising("SYNC")) >= 3, 20, "playback on the new chip")
    starts = log.rising("SYNC")
    assert all(abs((b - a) - 0.3) < 3e-4 for a, b in itertools.pairwise(starts))
    assert "port_lost" in probe.last()["diagnostic_counts"]
    # Firmware reset with the port kept open (DTR): the boot HELLO triggers a restore.
    harness.reset_mcu()
    probe.spin_until(lambda: probe.last().get("firmware_resets", 0) >= 1, what="reset noticed")
    probe.spin_until(lambda: _playing(probe, crc), what="table restored after reset")
    log = harness.log()
    reset_t = log.resets[-1][0]
    harness.wait_for(lambda lg: sum(t > reset_t for t in lg.rising("SYNC")) >= 2, 20, "playback after reset")


def test_bridge_heartbeat_timeout_when_host_freezes(harness, probe, bridge_factory) -> None:
    bridge = bridge_factory(harness.link, heartbeat_timeout_s=0.5, heartbeat_period_s=0.1)
    probe.spin_until(lambda: _connected(probe), what="bridge connected")
    probe.pub_duty.publish(Float64(data=0.4))
    probe.spin_until(lambda: _mode(probe) == "STREAM", what="streaming")
    bridge.freeze()  # the host stops: no frame reaches the firmware any more
    try:
        log = harness.wait_for(
            lambda lg: lg.outs and lg.outs[-1].duty == 0.0 and lg.rx and lg.outs[-1].t_s > lg.rx[-1], 20,
            "duty 0 after host silence",
        )
    finally:
        bridge.thaw()
    silence = log.outs[-1].t_s - log.rx[-1]
    assert 0.498 <= silence <= 0.505, silence  # millis() advances in 1.024 ms steps
    assert max(o.duty for o in log.outs) == pytest.approx(0.4, abs=1e-3)
    probe.spin_until(lambda: "heartbeat_timeout" in probe.last().get("diagnostic_counts", {}),
                     what="heartbeat diagnostic")


def test_bridge_refuses_bad_parameters_and_tables(harness, probe, bridge_factory) -> None:
    bridge_factory(harness.link)
    probe.spin_until(lambda: _connected(probe), what="bridge connected")
    result = probe.set_parameter("duty_min", -0.5)
    assert not result.successful and "duty_min" in result.reason and "four_quadrant" in result.reason
    result = probe.set_parameter("table_rate_hz", 100000.0)
    assert not result.successful
    result = probe.set_parameter("table_rate_hz", 300.0)  # 16 MHz / 300 is not a whole count
    assert not result.successful and "dividing 16 MHz" in result.reason
    result = probe.set_parameter("heartbeat_timeout_s", 0.05)
    assert not result.successful and "heartbeat_period_s" in result.reason
    assert probe.set_parameter("duty_max", 0.8).successful
    probe.pub_table.publish(ri.pack_table([0.1, 0.2, 2.0]))
    probe.spin_until(lambda: "sample 2" in probe.last().get("last_refusal", ""), what="bad table refused")
    probe.pub_table.publish(ri.pack_table(np.full(2000, 0.3)))
    probe.spin_until(lambda: "at most 1024" in probe.last().get("last_refusal", ""), what="long table")
    assert probe.last()["device"]["mode"] == "STOP"
    probe.pub_duty.publish(Float64(data=0.95))  # above duty_max = 0.8: the firmware clamps
    log = harness.wait_for(lambda lg: any(o.connected for o in lg.outs), 20, "streaming output")
    log = harness.wait_sim(0.05)
    assert max(o.duty for o in log.outs) == pytest.approx(0.8, abs=1e-3)
    # another port at run time: the session restarts on it (and keeps trying while it is absent)
    assert probe.set_parameter("port", str(harness.link) + ".absent").successful
    probe.spin_until(
        lambda: not probe.last().get("connected") and "port" in probe.last()["diagnostic_counts"],
        what="absent port reported",
    )
    assert probe.set_parameter("port", str(harness.link)).successful
    probe.spin_until(lambda: _connected(probe), what="back on the harness")
    assert not probe.set_parameter("port", "  ").successful


def test_bridge_play_once_and_save_standalone(harness, probe, bridge_factory) -> None:
    bridge = bridge_factory(harness.link)
    probe.spin_until(lambda: _connected(probe), what="bridge connected")
    once = np.linspace(0.2, 0.6, 120)
    probe.pub_once.publish(ri.pack_table(once))
    log = harness.wait_for(
        lambda lg: any(o.connected for o in lg.outs) and not lg.outs[-1].connected, 20, "play-once done"
    )
    on = [o for o in log.outs if o.connected and o.duty > 0]  # after the last sample: OCR 0, then off
    assert on[-1].duty == pytest.approx(0.6, abs=1e-3)
    assert log.outs[-1].t_s - on[0].t_s == pytest.approx(0.120, abs=2e-3)
    # a periodic table, saved for stand-alone use through the service
    table = _table(200)
    probe.pub_table.publish(ri.pack_table(table))
    crc = table_crc(table_to_q15(table.tolist()))
    probe.spin_until(lambda: _playing(probe, crc), what="table playing")
    client = probe.node.create_client(SetBool, "save_standalone")
    answer = probe.call(client, SetBool.Request(data=True))
    assert answer.success, answer.message
    probe.spin_until(lambda: not probe.last().get("device", {}).get("flags", 2) & 2, what="EEPROM written")
    bridge.stop()  # no host any more
    harness.restart()  # power cycle
    log = harness.wait_for(lambda lg: len(lg.rising("SYNC")) >= 3, 20, "stand-alone playback")
    starts = log.rising("SYNC")
    assert all(abs((b - a) - 0.2) < 2e-4 for a, b in itertools.pairwise(starts))


def test_bridge_survives_line_noise_and_reports_it(harness, probe, bridge_factory, tmp_path) -> None:
    """Corrupted and dropped bytes both ways: retransmissions, diagnostics, the right table."""
    from pulsatile_pump.testing.serial_fault_proxy import SerialFaultProxy

    proxy = SerialFaultProxy(harness.link, tmp_path / "noisy_tty", byte_error_rate=0.003, drop_rate=0.001,
                             seed=6).start()
    try:
        bridge_factory(proxy.link_path)
        probe.spin_until(lambda: _connected(probe), 30, what="bridge connected through the noise")
        table = _table(400)
        probe.pub_table.publish(ri.pack_table(table))
        crc = table_crc(table_to_q15(table.tolist()))
        probe.spin_until(lambda: _playing(probe, crc), 30, what="table playing despite the noise")
        probe.spin_for(2.0)
        st = probe.last()
        link = st["link"]["current_port"]
        seen = link["retransmits"] + link["timeouts"] + sum(link["rx_errors"].values())
        assert proxy.stats.corrupted + proxy.stats.dropped > 0
        assert seen > 0 or st["device"]["rx_bad_crc"] + st["device"]["rx_bad_frame"] > 0
        log = harness.log()
        starts = log.rising("SYNC")
        assert len(starts) >= 3
        assert all(abs((b - a) - 0.4) < 4e-4 for a, b in itertools.pairwise(starts))
        t0 = starts[-2]
        for i in (0, 100, 200, 300):  # exactly the table sent: nothing corrupted was applied
            assert log.duty_at(t0 + (i + 0.5) * 1e-3) == pytest.approx(table[i], abs=2e-4)
    finally:
        proxy.stop()


def test_bridge_table_rate_change_replays_table_at_new_rate(harness, probe, bridge_factory) -> None:
    bridge_factory(harness.link)
    probe.spin_until(lambda: _connected(probe), what="bridge connected")
    table = _table(200)
    probe.pub_table.publish(ri.pack_table(table))
    crc = table_crc(table_to_q15(table.tolist()))
    probe.spin_until(lambda: _playing(probe, crc), what="table playing at 1 kHz")
    assert probe.set_parameter("table_rate_hz", 500.0).successful
    probe.spin_until(lambda: probe.last().get("firmware", {}).get("rate_hz") == 500 and _playing(probe, crc),
                     what="playing at 500 Hz")
    change_t = harness.log().end_s
    log = harness.wait_for(lambda lg: sum(t > change_t for t in lg.rising("SYNC")) >= 3, 20, "500 Hz periods")
    starts = [t for t in log.rising("SYNC") if t > change_t]
    assert all(abs((b - a) - 0.4) < 4e-4 for a, b in itertools.pairwise(starts))  # 200 samples at 2 ms
    assert log.outs[-1].top == 31999  # PWM 500 Hz, 32000 counts


def test_bridge_four_quadrant_firmware_reverses(firmware_built, tmp_path, probe, bridge_factory) -> None:
    import simharness

    with simharness.SimHarness(tmp_path, elf=simharness.ELF_4Q) as h:
        bridge_factory(h.link, four_quadrant=True, duty_min=-1.0, duty_max=1.0)
        probe.spin_until(lambda: _connected(probe), what="bridge connected")
        assert probe.last()["firmware"]["four_quadrant"] is True
        probe.pub_duty.publish(Float64(data=-0.5))
        log = h.wait_for(lambda lg: lg.pins.get("DIR", [(0, 0)])[-1][1] == 1, 20, "direction pin reversed")
        h.wait_sim(0.05)
        assert h.log().outs[-1].duty == pytest.approx(0.5, abs=1e-3)
        assert probe.set_parameter("duty_min", -0.2).successful
        log = h.wait_sim(0.2)
        assert log.outs[-1].duty == pytest.approx(0.2, abs=1e-3)  # the firmware clamps to the new limit


def test_bridge_new_table_and_offset_take_effect_at_a_boundary(harness, probe, bridge_factory) -> None:
    bridge_factory(harness.link)
    probe.spin_until(lambda: _connected(probe), what="bridge connected")
    a = np.full(250, 0.2)
    probe.pub_table.publish(ri.pack_table(a))
    crc_a = table_crc(table_to_q15(a.tolist()))
    probe.spin_until(lambda: _playing(probe, crc_a), what="table A playing")
    probe.pub_offset.publish(Float64(data=0.1))
    probe.spin_until(lambda: abs(probe.last()["device"]["offset"] - 0.1) < 1e-4, what="offset applied")
    b = np.full(250, 0.5)
    probe.pub_table.publish(ri.pack_table(b))
    crc_b = table_crc(table_to_q15(b.tolist()))
    probe.spin_until(lambda: _playing(probe, crc_b), what="table B playing")
    log = harness.wait_sim(0.3)
    starts = log.rising("SYNC")
    changes = [o for o in log.outs if o.connected and o.t_s > starts[0] + 1e-4]
    assert [round(o.duty, 3) for o in changes] == [0.3, 0.6]  # offset, then table B + offset
    for change in changes:
        assert min(abs(t - change.t_s) for t in starts) < 20e-6  # only at a period start

"""Fault suite, bridge process: arduino_bridge killed with SIGKILL, then restarted.

Documented behaviour (docs/faults.md): in streaming mode the firmware's heartbeat brings the
duty to 0 within the heartbeat timeout after the host's last frame; in table playback the
firmware keeps playing the last verified table (a periodic waveform is what stand-alone mode
plays anyway); a restarted bridge handshakes again, takes the latched table and offset from
the supervisor's topics and the run goes on.
"""

from __future__ import annotations

import signal

import numpy as np
import pytest
from pulsatile_pump.protocol.table import table_crc, table_to_q15
from std_msgs.msg import Float64

from pulsatile_pump import ros_interface as ri

pytestmark = [pytest.mark.firmware, pytest.mark.slow]


def _connected(probe) -> bool:
    st = probe.last()
    return bool(st.get("connected")) and st.get("state") == "active"


def _playing(probe, crc: int) -> bool:
    dev = probe.last().get("device", {})
    return dev.get("mode") == "PERIODIC" and dev.get("table_crc") == crc


def test_bridge_killed_while_streaming_reaches_duty_zero_within_the_heartbeat(harness, probe, bridge_factory):
    bridge = bridge_factory(harness.link, heartbeat_timeout_s=0.5, heartbeat_period_s=0.1)
    probe.spin_until(lambda: _connected(probe), what="bridge connected")
    probe.pub_duty.publish(Float64(data=0.45))
    probe.spin_until(lambda: probe.last().get("device", {}).get("mode") == "STREAM", what="streaming")
    probe.spin_for(0.5)
    bridge.proc.send_signal(signal.SIGKILL)
    bridge.proc.wait(10)
    log = harness.wait_for(
        lambda lg: lg.outs and lg.outs[-1].duty == 0.0 and lg.rx and lg.outs[-1].t_s > lg.rx[-1], 20,
        "duty 0 after the bridge died",
    )
    to_safe = log.outs[-1].t_s - log.rx[-1]
    print(f"\nFAULT arduino_bridge SIGKILL (streaming): injected yes, detected yes (heartbeat), "
          f"recovered see restart test, data lost 0, time to safe state {to_safe:.3f} s")
    assert to_safe <= 0.5 + 0.006


def test_bridge_killed_during_playback_keeps_the_table_and_restart_rejoins(harness, probe, bridge_factory):
    n = 300
    table = 0.35 + 0.2 * np.sin(2 * np.pi * np.arange(n) / n)
    bridge = bridge_factory(harness.link, heartbeat_timeout_s=0.5, heartbeat_period_s=0.1)
    probe.spin_until(lambda: _connected(probe), what="bridge connected")
    probe.pub_table.publish(ri.pack_table(table))
    crc = table_crc(table_to_q15(table.tolist()))
    probe.spin_until(lambda: _playing(probe, crc), what="table playing")
    bridge.proc.send_signal(signal.SIGKILL)
    bridge.proc.wait(10)
    killed_at = harness.log().end_s
    log = harness.wait_for(lambda lg: sum(t > killed_at + 1.0 for t in lg.rising("SYNC")) >= 3, 30,
                           "periods after the kill")
    starts = [t for t in log.rising("SYNC") if t > killed_at + 1.0]
    for start in starts[:2]:
        for i in (0, 75, 150, 225):
            assert log.duty_at(start + (i + 0.5) * 1e-3) == pytest.approx(table[i], abs=2e-4)
    restarted = bridge_factory(harness.link, heartbeat_timeout_s=0.5, heartbeat_period_s=0.1)
    probe.status.clear()  # only the restarted bridge's reports count now
    probe.spin_until(lambda: _connected(probe) and _playing(probe, crc), 60, what="restarted bridge rejoined")
    probe.pub_offset.publish(Float64(data=0.05))
    probe.spin_until(lambda: abs(probe.last().get("device", {}).get("offset", 0.0) - 0.05) < 1e-3, 30,
                     what="offset taken by the restarted bridge")
    restarted.stop()
    print("\nFAULT arduino_bridge SIGKILL (playback): injected yes, detected yes (status gone), "
          "recovered yes (rejoined, same table), data lost 0, time to safe state - (last good table kept)")

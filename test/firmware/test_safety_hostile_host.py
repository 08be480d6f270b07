"""Safety: whatever a node on the ROS network publishes, limits hold and the stop always works.

A hostile publisher floods the bridge with duty commands, offsets and tables far outside the
configured limits (and NaN, infinities, oversized tables). The PWM log of the real firmware
must never exceed duty_max nor the slew limit; the stop service must bring duty 0 during the
flood and keep it there (latched) while the flood goes on, until resume.
"""

from __future__ import annotations

import numpy as np
import pytest
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

from pulsatile_pump import ros_interface as ri

pytestmark = [pytest.mark.firmware, pytest.mark.slow]

DUTY_MAX = 0.6
SLEW_PER_S = 2.0


def _connected(probe) -> bool:
    st = probe.last()
    return bool(st.get("connected")) and st.get("state") == "active"


def _flood(probe, rng, rounds: int) -> None:
    hostile = [np.nan, np.inf, -np.inf, 5.0, -3.0, 1e9, 0.95, 0.3, 0.59]
    for k in range(rounds):
        probe.pub_duty.publish(Float64(data=float(rng.choice(hostile + list(rng.uniform(-2, 2, 3))))))
        if k % 5 == 0:
            probe.pub_offset.publish(Float64(data=float(rng.choice([0.5, -0.5, np.nan, 0.02]))))
        if k % 7 == 0:
            size = int(rng.choice([400, 5000]))
            table = rng.uniform(-1.0, 3.0, size) if k % 2 else rng.uniform(0.1, 0.55, size)
            probe.pub_table.publish(ri.pack_table(table))
        probe.spin_for(0.02)


def test_hostile_publisher_cannot_exceed_limits_and_stop_latches(harness, probe, bridge_factory):
    bridge_factory(harness.link, duty_max=DUTY_MAX, max_duty_slew_per_s=SLEW_PER_S,
                   heartbeat_timeout_s=0.5)
    probe.spin_until(lambda: _connected(probe), what="bridge connected")
    rng = np.random.default_rng(3)
    _flood(probe, rng, 150)
    assert probe.stop_client.wait_for_service(timeout_sec=10)
    future = probe.stop_client.call_async(Trigger.Request())
    probe.spin_until(future.done, 10, what="stop answered during the flood")
    assert future.result().success, future.result().message
    stopped_at = harness.log().end_s
    _flood(probe, rng, 100)  # still flooding: the latched stop must hold
    probe.spin_for(0.5)
    log = harness.log()
    on = [o for o in log.outs if o.connected]
    assert on, "nothing was ever applied"
    duties = np.array([o.duty for o in on])
    times = np.array([o.t_s for o in on])
    assert duties.max() <= DUTY_MAX + 1e-4, f"duty {duties.max():.4f} above the limit {DUTY_MAX}"
    assert duties.min() >= 0.0
    dt = np.maximum(np.diff(times), 1e-3)  # the firmware steps once per 1 ms sample
    allowed = SLEW_PER_S * dt + 1.5 / 16000  # plus one PWM count of rounding
    excess = np.abs(np.diff(duties)) - allowed
    steps = np.abs(np.diff(duties)) / dt
    assert excess.max() <= 0.0, f"slew {steps.max():.3f}/s above {SLEW_PER_S}/s"
    after = [o.duty for o in log.outs if o.t_s > stopped_at + 0.1]
    assert all(d == 0.0 for d in after), "a published command restarted the pump after stop"
    refusals = probe.last().get("refusals", 0)
    assert refusals > 0 and probe.last().get("stop_latched") is True
    print(f"\nSAFETY hostile flood: max duty {duties.max():.4f} (limit {DUTY_MAX}), max slew "
          f"{steps.max():.2f}/s (limit {SLEW_PER_S}), {refusals} refusals, stop latched and held")

"""core/windkessel.py and the simulated rig's optional pressure output."""

from __future__ import annotations

import numpy as np
import pytest
from pulsatile_pump.core.errors import PumpConfigError
from pulsatile_pump.core.model import paper_model
from pulsatile_pump.core.rig import RigConfig, SimulatedRig
from pulsatile_pump.core.windkessel import Windkessel, WindkesselLine
from scipy import signal

RATE_HZ = 1000.0
MEAN_M3S = 0.9 / 60000.0
# about 100 mmHg at 0.9 l/min, R C = 1.5 s, Zc 5 % of R: a mock loop's numbers
LOAD = Windkessel(8.9e8, 1.5 / 8.9e8, 4.4e7, 1000.0)


def test_step_response_is_the_exponential_at_every_sample():
    """Two-element, flow step Q at t = 0: p(t) = p_out + R Q (1 - exp(-t / RC)), exactly (ZOH)."""
    two = Windkessel(LOAD.resistance_pa_s_per_m3, LOAD.compliance_m3_per_pa, 0.0, 1000.0)
    line = WindkesselLine(two, RATE_HZ)
    n = 5000
    pressure = np.concatenate([line.run(np.full(1234, MEAN_M3S)), line.run(np.full(n - 1234, MEAN_M3S))])
    t = np.arange(n) / RATE_HZ
    expected = 1000.0 + two.resistance_pa_s_per_m3 * MEAN_M3S * (1.0 - np.exp(-t / two.time_constant_s))
    np.testing.assert_allclose(pressure, expected, rtol=1e-10, atol=1e-6)


def test_steady_flow_settles_at_the_total_resistance():
    line = WindkesselLine(LOAD, RATE_HZ)
    pressure = line.run(np.full(int(20 * LOAD.time_constant_s * RATE_HZ), MEAN_M3S))
    assert pressure[-1] == pytest.approx(LOAD.steady_pressure_pa(MEAN_M3S), rel=1e-8)  # e^-20 left
    line.reset(MEAN_M3S)  # settled at that flow from the start
    np.testing.assert_allclose(line.run(np.full(10, MEAN_M3S)), LOAD.steady_pressure_pa(MEAN_M3S), rtol=1e-12)


def test_discrete_load_has_the_impedance_of_the_model_below_the_table_rate():
    """The ZOH discretisation matches Z(j 2 pi f) where the paper's waveform has its harmonics."""
    b, a = LOAD.discrete(RATE_HZ)
    f = np.array([0.0, 1.0, 2.0, 4.0, 10.0, 50.0])
    _, response = signal.freqz(b, a, worN=f, fs=RATE_HZ)
    # the ZOH delays the compliance's part by half a sample (Zc acts at once): taken out here
    zc = LOAD.characteristic_impedance_pa_s_per_m3
    response = (response - zc) * np.exp(1j * np.pi * f / RATE_HZ) + zc
    np.testing.assert_allclose(response, LOAD.impedance(f), rtol=(np.pi * 50.0 / RATE_HZ) ** 2 / 12)
    assert abs(LOAD.impedance(1e4)) == pytest.approx(LOAD.characteristic_impedance_pa_s_per_m3, rel=1e-3)


@pytest.mark.parametrize(
    ("fields", "name"),
    [
        ({"resistance_pa_s_per_m3": 0.0}, "resistance_pa_s_per_m3"),
        ({"compliance_m3_per_pa": -1e-9}, "compliance_m3_per_pa"),
        ({"characteristic_impedance_pa_s_per_m3": -1.0}, "characteristic_impedance_pa_s_per_m3"),
        ({"outflow_pressure_pa": float("nan")}, "outflow_pressure_pa"),
    ],
)
def test_a_load_outside_the_model_is_refused_naming_the_field(fields, name):
    values = {"resistance_pa_s_per_m3": 1e9, "compliance_m3_per_pa": 1e-9} | fields
    with pytest.raises(PumpConfigError, match=name):
        Windkessel(**values)
    rig_fields = {f"windkessel_{k}": v for k, v in values.items()}
    with pytest.raises(PumpConfigError, match=f"rig.windkessel_{name}"):
        RigConfig(**rig_fields)


def test_rig_without_a_load_is_unchanged_and_with_one_gives_its_pressure():
    duty = np.tile(np.linspace(0.2, 0.8, 1000), 3)
    plain = SimulatedRig(paper_model(), RigConfig(seed=3)).run(duty)
    assert plain.pressure_pa is None and RigConfig().windkessel is None
    fields = {f"windkessel_{k}": getattr(LOAD, k) for k in LOAD.__dataclass_fields__}
    loaded = SimulatedRig(paper_model(), RigConfig(seed=3, **fields)).run(duty)
    np.testing.assert_array_equal(loaded.flow_lpm, plain.flow_lpm)  # a flow source: no feedback
    np.testing.assert_array_equal(loaded.true_flow_lpm, plain.true_flow_lpm)
    expected = WindkesselLine(LOAD, RATE_HZ).run(plain.true_flow_lpm / 60000.0)  # from rest, as the rig
    np.testing.assert_allclose(loaded.pressure_pa, expected, rtol=1e-12)
    assert RigConfig.from_parameters(RigConfig(**fields).to_parameters()).windkessel == LOAD

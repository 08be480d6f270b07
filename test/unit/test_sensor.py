"""The flowmeter's known dynamics: the rig simulates exactly what SensorDynamics describes."""

from __future__ import annotations

import numpy as np
import pytest
from pulsatile_pump.core.errors import PumpConfigError
from pulsatile_pump.core.sensor import SensorDynamics, SensorLine


@pytest.mark.parametrize("cutoff_hz,delay_s", [(160.0, 0.0), (40.0, 0.008), (10.0, 0.003)])
def test_sensor_line_matches_its_frequency_response(cutoff_hz: float, delay_s: float) -> None:
    rate = 1000.0
    sensor = SensorDynamics(cutoff_hz, 2, delay_s)
    t = np.arange(4000) / rate
    frequency = 3.0
    out = SensorLine(sensor, rate).run(np.sin(2 * np.pi * frequency * t))
    h = sensor.response(rate)(np.array([frequency]))[0]
    expected = np.abs(h) * np.sin(2 * np.pi * frequency * t + np.angle(h))
    # after the filter has settled (3 s), the simulated output is the response at that frequency
    np.testing.assert_allclose(out[3000:], expected[3000:], atol=1e-6)


def test_delay_is_whole_samples_and_lag_adds_up() -> None:
    sensor = SensorDynamics(40.0, 2, 0.008)
    assert sensor.delay_samples(1000.0) == 8
    filter_only = SensorDynamics(40.0, 2, 0.0).group_delay_s(1.0)
    assert sensor.group_delay_s(1.0) == pytest.approx(filter_only + 0.008, abs=1e-6)


@pytest.mark.parametrize(
    "field,kwargs", [("sensor.delay_s", {"delay_s": 0.2}), ("sensor.order", {"order": 9})]
)
def test_bad_settings_name_the_field(field: str, kwargs: dict) -> None:
    with pytest.raises(PumpConfigError, match=field.replace(".", r"\.")):
        SensorDynamics(**kwargs)


def test_parameters_round_trip() -> None:
    sensor = SensorDynamics(40.0, 2, 0.008)
    assert sensor.to_parameters() == {"sensor.cutoff_hz": 40.0, "sensor.order": 2, "sensor.delay_s": 0.008}
    assert SensorDynamics.from_parameters(sensor.to_parameters()) == sensor
    with pytest.raises(PumpConfigError, match="sensor.delay_s"):
        SensorDynamics.from_parameters({"sensor.delay_s": 1.0})

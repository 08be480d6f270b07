"""The identification programme lengthened or shortened to a requested duration (reidentify's
duration_s: core.identification.programme.scaled_to_duration)."""

from __future__ import annotations

import numpy as np
import pytest
from pulsatile_pump.core.errors import PumpConfigError
from pulsatile_pump.core.identification import IdentificationConfig, programme_table
from pulsatile_pump.core.identification.programme import expected_duration_s, scaled_to_duration

RATE_HZ = 1000.0


def test_the_time_asked_for_goes_to_the_prbs():
    shipped = IdentificationConfig.load(None)
    planned = expected_duration_s(shipped)
    base, _ = programme_table(shipped, RATE_HZ)
    for duration in (planned - shipped.prbs_s, 90.0, 200.0):
        config = scaled_to_duration(shipped, duration)
        table, _ = programme_table(config, RATE_HZ)
        assert table.size == round(duration * RATE_HZ)
        assert config.prbs_s == pytest.approx(duration - planned + shipped.prbs_s)
        fixed = round((planned - shipped.prbs_s) * RATE_HZ)  # staircase and steps as configured
        assert np.array_equal(table[:fixed], base[:fixed])
    assert scaled_to_duration(shipped, 0.0) == shipped


@pytest.mark.parametrize("bad", [10.0, -1.0, float("nan"), float("inf"), 1e5])
def test_a_duration_outside_the_programme_is_refused_with_the_range(bad):
    shipped = IdentificationConfig.load(None)
    with pytest.raises(PumpConfigError, match=r"duration_s .*allowed 0 \(the programme as configured, 66 s\) "
                                              r"or 58\.\.658 s"):
        scaled_to_duration(shipped, bad)

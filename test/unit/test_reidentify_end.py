"""When a rig has played the re-identification's table: from its sync mark, whenever it started."""

import pytest
from pulsatile_pump.core.identification.alignment import MAX_CLOCK_ERROR
from pulsatile_pump.nodes.reidentify import END_MARGIN_S, PLAYED_MARGIN_S, rig_programme_end_s

LENGTH_S = 32.0


def test_the_end_is_the_tables_length_past_the_last_mark_since_it_went_out():
    """A periodic boundary after sending (the chain's first chunk was still uploading), then the
    programme's mark 2.5 s after sending: recorded to the programme's end on a slow clock."""
    end = rig_programme_end_s(10.0, [8.0, 9.0, 10.4, 12.5], LENGTH_S, MAX_CLOCK_ERROR)
    assert end == pytest.approx(12.5 + LENGTH_S * (1 + MAX_CLOCK_ERROR) + END_MARGIN_S)
    assert end > 10.0 + LENGTH_S + PLAYED_MARGIN_S  # the margin from the first flow would cut it short


def test_without_a_mark_the_margin_from_the_first_flow_sample_after_sending():
    end = rig_programme_end_s(10.0, [8.0, 9.0], LENGTH_S, MAX_CLOCK_ERROR)
    assert end == 10.0 + LENGTH_S + PLAYED_MARGIN_S


def test_a_mark_after_the_tables_length_is_not_the_programmes():
    end = rig_programme_end_s(10.0, [10.5, 10.0 + LENGTH_S + 3.0], LENGTH_S, MAX_CLOCK_ERROR)
    assert end == pytest.approx(10.5 + LENGTH_S * (1 + MAX_CLOCK_ERROR) + END_MARGIN_S)

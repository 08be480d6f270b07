"""Periods cut edge to edge on the DAQ clock and resampled onto the table (core.period_cut)."""

import control
import numpy as np
import pytest
from pulsatile_pump.core.errors import PumpConfigError
from pulsatile_pump.core.period_check import assemble_period, check_period
from pulsatile_pump.core.period_cut import (
    TRANSIENT_HORIZON_PERIODS,
    PeriodLengths,
    cut_period,
    resample_to_table,
    transient_periods,
)

RATE = 1000.0
N = 1000


def _waveform(phase):
    """A periodic flow, l/min, at a phase in periods (the firmware's time base)."""
    return 1.0 + 0.4 * np.sin(2 * np.pi * phase) + 0.1 * np.sin(6 * np.pi * phase + 0.3)


def _daq(ratio: float, edge0_samples: float, periods: int = 4):
    """DAQ samples (t s, flow) of a table whose period lasts N * ratio DAQ samples, the first edge
    edge0 samples after the DAQ's sample 0; and the cut starts (first sample at or after each edge)."""
    index = np.arange(int(np.ceil(edge0_samples + (periods + 1) * N * ratio)) + 5)
    phase = (index - edge0_samples) / (N * ratio)
    starts = np.ceil(edge0_samples + np.arange(periods + 1) * N * ratio)
    return index / RATE, _waveform(phase), starts


@pytest.mark.parametrize("ratio", [0.995, 1.005, 1.0 - 50e-6, 1.0 + 50e-6])
@pytest.mark.parametrize("edge0", [0.0, 0.37, 0.99])
def test_edge_to_edge_cut_is_the_period_on_the_firmware_time_base(ratio, edge0):
    """995 / 1005 samples per period, an edge between two DAQ samples: the resampled period is
    the table's N samples within what a cut up to one sample late allows; the first N samples
    (the old cut) are not."""
    t, q, starts = _daq(ratio, edge0)
    reference = _waveform(np.arange(N) / N)
    slope = np.max(np.abs(np.diff(reference)))  # flow change per table sample
    for k in range(3):
        length = int(starts[k + 1] - starts[k])
        assert abs(length - N * ratio) < 1.0
        period = cut_period(t, q, starts[k] / RATE, length, N, RATE)
        assert period.flow_lpm.size == N and period.missing == 0
        assert np.max(np.abs(period.flow_lpm - reference)) <= 1.01 * slope
    if abs(ratio - 1.0) > 1e-3:  # the first N samples drift 5 samples off by the end
        old = assemble_period(t, q, starts[1] / RATE, N, RATE)
        assert np.max(np.abs(old.flow_lpm - reference)) > 3 * slope


def test_a_period_of_n_samples_is_the_samples_themselves():
    """Lockstep sim_pump (exact N-sample periods): bit for bit what assemble_period gives."""
    rng = np.random.default_rng(1)
    t = 5.0 + np.arange(1200) / RATE
    q = rng.normal(1.0, 0.1, t.size)
    np.testing.assert_array_equal(cut_period(t, q, 5.0, N, N, RATE).flow_lpm,
                                  assemble_period(t, q, 5.0, N, RATE).flow_lpm)


def test_resampling_keeps_a_missing_sample_where_it_was():
    grid = np.arange(11, dtype=float)
    grid[4] = np.nan
    out = resample_to_table(grid, 10, 5)  # positions 0, 2, 4, 6, 8
    np.testing.assert_array_equal(np.isnan(out), [False, False, True, False, False])
    out = resample_to_table(grid, 9, 10)  # positions 0, 0.9, 1.8, ... between neighbours
    assert np.isnan(out[4]) and np.isnan(out[5]) and np.count_nonzero(np.isnan(out)) == 2


def test_a_gap_in_a_resampled_period_is_still_a_reason_to_skip():
    t, q, starts = _daq(0.995, 0.5)
    keep = np.ones(t.size, bool)
    keep[int(starts[1]) + 300: int(starts[1]) + 340] = False
    length = int(starts[2] - starts[1])
    period = check_period(cut_period(t[keep], q[keep], starts[1] / RATE, length, N, RATE))
    assert not period.ok and 39 <= period.missing <= 42
    assert "samples missing" in period.problems[0]


@pytest.mark.parametrize("nominal", [995, 1000, 1005])
def test_lengths_of_the_clock_are_learned_and_a_missing_edge_is_not(nominal):
    lengths = PeriodLengths(N)
    rng = np.random.default_rng(2)
    for _ in range(20):  # quantisation: one sample either way
        assert lengths.judge(nominal + int(rng.integers(0, 2))) == ""
    assert abs(lengths.expected() - nominal) <= 1 and lengths.allowed() < 5
    missing_edge = lengths.judge(2 * nominal)
    assert "after " + str(2 * nominal) + " samples" in missing_edge
    assert lengths.judge(nominal + 6)  # a reset late in the period: a few samples short or long
    assert lengths.judge(nominal - 420)  # a reset that cut the period short
    assert lengths.judge(nominal) == ""  # the estimate did not move


def test_first_period_may_have_any_length_of_the_clock_range():
    assert PeriodLengths(N).judge(995) == "" and PeriodLengths(N).judge(1005) == ""
    assert PeriodLengths(N).judge(980)  # beyond a resonator's 0.5 %


def test_a_changed_clock_is_learned_again_from_the_median():
    lengths = PeriodLengths(N, history=9)
    for _ in range(9):
        lengths.judge(1000)
    verdicts = [lengths.judge(1004) for _ in range(9)]
    assert verdicts[0] and verdicts[-1] == ""


def test_tolerance_outside_its_range_is_refused():
    with pytest.raises(PumpConfigError, match="period.length_tolerance_samples"):
        PeriodLengths(N, tolerance_samples=0.1)
    with pytest.raises(PumpConfigError, match="period.max_clock_error"):
        PeriodLengths(N, max_clock_error=0.2)


@pytest.mark.parametrize("rate_rad_s, period_s", [(2.93, 1.0), (2.93, 0.5), (0.8, 1.0), (10.0, 1.0)])
def test_periods_not_learned_after_a_restart_are_those_its_transient_reaches(rate_rad_s, period_s):
    # first order: period k after a step carries (e^-skT - e^-s(k+1)T) / (sT) mean error
    plant = control.tf([3.0], [1.0 / rate_rad_s, 1.0])
    x = rate_rad_s * period_s
    mean_error = [(np.exp(-x * k) - np.exp(-x * (k + 1))) / x for k in range(100)]
    expected = max(1, next(k for k, e in enumerate(mean_error) if e < 0.01))
    assert transient_periods(plant, period_s, residual=0.01) == expected


def test_a_plant_too_slow_for_the_horizon_and_a_bad_residual():
    assert transient_periods(control.tf([1.0], [100.0, 1.0]), 1.0) == TRANSIENT_HORIZON_PERIODS
    with pytest.raises(PumpConfigError, match="restart_residual"):
        transient_periods(control.tf([1.0], [1.0, 1.0]), 1.0, residual=0.0)


@pytest.mark.parametrize("ratio", [0.995, 1.0, 1.00005, 1.005])
def test_gaps_of_whole_periods_are_missed_edges_and_other_gaps_are_not(ratio):
    """A gap of m + 1 periods of this clock (each edge on the DAQ's grid) counts m missed edges;
    a stop or reset restarts off the grid and counts none, nor does anything before a length
    is known."""
    lengths = PeriodLengths(1000)
    assert lengths.edges_missed(2000) == 0  # nothing known yet
    rng = np.random.default_rng(3)
    edges = np.floor(np.cumsum(np.full(40, 1000 * ratio)) + rng.uniform(0, 1))
    for length in np.diff(edges[:20]).astype(int):
        assert lengths.judge(int(length)) == ""
    for missed in (1, 2, 3):
        gap = int(edges[20 + missed + 1] - edges[20])
        assert lengths.edges_missed(gap) == missed, gap
        assert lengths.judge(gap) != ""  # still not learned: the cut period holds the missed edge
    period = 1000 * ratio
    off_grid = [round(1.5 * period), round(2 * period) + 40, round(2 * period) - 40, round(0.6 * period)]
    assert [lengths.edges_missed(gap) for gap in off_grid] == [0, 0, 0, 0]

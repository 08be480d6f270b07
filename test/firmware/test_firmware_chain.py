"""Chained play-once in the real firmware (simavr): a programme longer than the 1024-sample table
played as chunks the host commits while the one before plays.

Judged on the simulated clock from the harness log: every sample of the programme at the output
on the 1 ms grid across the chunk joints, one sync pulse for the whole programme, and an
underrun (the host late) stops the output at the end of the last chunk committed.
"""

from __future__ import annotations

import pytest
import simharness
from fw_helpers import events, periods, q15, wait_event
from pulsatile_pump.protocol import EventCode, Mode, MsgType, NackReason, TableKind
from pulsatile_pump.protocol.chain import STATUS_CHAIN_OPEN, STATUS_NEXT_PENDING
from pulsatile_pump.protocol.link import NackError, SerialLink
from pulsatile_pump.protocol.messages import pack_table_begin, pack_table_chunk
from pulsatile_pump.protocol.table import chunks, table_crc

pytestmark = [pytest.mark.firmware]

CHUNK = 1000  # one second at 1 kHz: the time the host has to commit the next chunk


def programme(n: int) -> list[int]:
    """Every sample different from its neighbours (a sawtooth of period 97 samples over 0.1..0.8),
    so a sample repeated, skipped or taken from the wrong buffer shows at the output."""
    return [q15(0.1 + 0.7 * ((i * 7) % 97) / 96) for i in range(n)]


def assert_played(log: simharness.Log, start_s: float, samples: list[int]) -> None:
    """Sample i of the programme is the output during [start + i ms, start + (i + 1) ms)."""
    wrong = [i for i, q in enumerate(samples)
             if abs(log.duty_at(start_s + (i + 0.5) * 1e-3) - q / 32767) > 2 / 16000]
    assert not wrong, f"{len(wrong)} samples wrong, first at {wrong[:5]}"


def begin_refused(link: SerialLink, kind: TableKind, n: int) -> NackError:
    with pytest.raises(NackError) as refused:
        link.request(MsgType.TABLE_BEGIN, pack_table_begin(int(kind), n, 0))
    return refused.value


def test_chain_plays_seamlessly_with_one_sync_pulse(harness, link) -> None:
    assert link.hello.chained_play_once and (link.hello.fw_major, link.hello.fw_minor) >= (1, 1)
    samples = programme(2 * CHUNK + 500)
    pieces = [samples[:CHUNK], samples[CHUNK:2 * CHUNK], samples[2 * CHUNK:]]
    link.upload_table(pieces[0], TableKind.CHAIN_FIRST)
    wait_event(link.frames, EventCode.ONCE_STARTED)
    link.upload_table(pieces[1], TableKind.CHAIN_MORE)
    st = link.status()  # chunk 1 plays, chunk 2 armed: both buffers in use
    assert st.mode == Mode.ONCE and st.flags & STATUS_CHAIN_OPEN and st.flags & STATUS_NEXT_PENDING
    refused = begin_refused(link, TableKind.CHAIN_LAST, len(pieces[2]))
    assert (refused.nack.reason, refused.nack.detail) == (NackReason.BUSY, 3)  # flow control: wait
    assert begin_refused(link, TableKind.ONCE, 10).nack.reason == NackReason.BUSY  # no new programme
    nxt = wait_event(link.frames, EventCode.CHAIN_NEXT, timeout_s=30)
    assert (nxt.arg, nxt.arg2) == (table_crc(pieces[1]), 2)
    link.upload_table(pieces[2], TableKind.CHAIN_LAST)
    wait_event(link.frames, EventCode.ONCE_DONE, timeout_s=30)
    harness.wait_sim(0.05)
    log = harness.log()
    syncs = log.rising("SYNC")
    assert len(syncs) == 1, "one sync pulse for the programme, none at the chunk joints"
    assert_played(log, syncs[0], samples)
    end = syncs[0] + len(samples) * 1e-3
    assert log.duty_at(end + 0.5e-3) == 0.0 and log.duty_at(end + 20e-3) == 0.0
    codes = [e.code for e in events(link.frames)]
    assert codes.count(EventCode.CHAIN_NEXT) == 2 and EventCode.CHAIN_UNDERRUN not in codes
    assert len(periods(link.frames)) == 1 and link.status().mode == Mode.STOP


def test_underrun_stops_at_the_last_committed_sample_and_refuses_a_late_follower(harness, link) -> None:
    first = [q15(0.6)] * 300
    link.upload_table(first, TableKind.CHAIN_FIRST)
    underrun = wait_event(link.frames, EventCode.CHAIN_UNDERRUN, timeout_s=30)
    assert underrun.arg == 1  # after one chunk
    harness.wait_sim(0.05)
    log = harness.log()
    start = log.rising("SYNC")[0]
    assert_played(log, start, first)
    stopped = [o for o in log.outs if o.t_s > start + 0.3 - 1e-4]
    assert stopped and all(o.duty == 0.0 for o in stopped) and not stopped[-1].connected
    # at the boundary after sample 299 (the sync edge, set in the interrupt, lags BOTTOM by a few us)
    assert abs(stopped[0].t_s - (start + 0.3)) < 10e-6
    codes = [e.code for e in events(link.frames)]
    assert EventCode.ONCE_DONE not in codes
    # the host, late, sends the next chunk: refused, the programme is not resumed mid-way
    late = begin_refused(link, TableKind.CHAIN_MORE, 300)
    assert (late.nack.reason, late.nack.detail) == (NackReason.CHAIN_OVER, 1)
    assert link.status().mode == Mode.STOP and link.status().applied_q15 == 0


def test_stop_and_streaming_end_a_chain(harness, link) -> None:
    link.upload_table([q15(0.5)] * 800, TableKind.CHAIN_FIRST)
    wait_event(link.frames, EventCode.ONCE_STARTED)
    link.stop()
    assert begin_refused(link, TableKind.CHAIN_LAST, 10).nack.reason == NackReason.CHAIN_OVER
    link.upload_table([q15(0.5)] * 800, TableKind.CHAIN_FIRST)
    follower = [q15(0.4)] * 400
    link.request(MsgType.TABLE_BEGIN, pack_table_begin(int(TableKind.CHAIN_MORE), 400, table_crc(follower)))
    link.duty(q15(0.2))  # streaming takes over while the follower is being uploaded
    for first, piece in chunks(follower):
        link.request(MsgType.TABLE_CHUNK, pack_table_chunk(first, piece))
    with pytest.raises(NackError) as refused:
        link.request(MsgType.TABLE_COMMIT)
    assert refused.value.nack.reason == NackReason.CHAIN_OVER
    st = link.status()
    assert st.mode == Mode.STREAM and not st.flags & STATUS_CHAIN_OPEN
    link.stop()


def test_old_hosts_see_plain_play_once_unchanged(harness, link) -> None:
    """Kind ONCE (protocol 1 hosts) plays one table and ends; a table over the capacity is still refused."""
    link.upload_table([q15(0.3)] * 200, TableKind.ONCE)
    wait_event(link.frames, EventCode.ONCE_DONE, timeout_s=30)
    refused = begin_refused(link, TableKind.CHAIN_FIRST, 1025)
    assert (refused.nack.reason, refused.nack.detail) == (NackReason.TABLE_TOO_BIG, 1024)
    assert begin_refused(link, 5, 10).nack.reason == NackReason.OUT_OF_RANGE


def test_four_quadrant_build_chains_a_reversing_programme(firmware_built, tmp_path) -> None:
    """fw-4q: a chain whose joint reverses the pump passes through one sample at 0 (the
    H-bridge rule) and plays every other sample; the direction pin follows the sign."""
    first = [q15(0.4)] * CHUNK
    last = [q15(-0.3)] * 400
    with simharness.SimHarness(tmp_path, elf=simharness.ELF_4Q) as h:
        lk = SerialLink(str(h.link), on_frame=(frames := []).append)
        lk.frames = frames
        lk.open()
        try:
            assert lk.handshake(timeout_s=5.0).four_quadrant
            lk.set_limits(-32767, 32767, 0, 500)  # reverse allowed
            lk.upload_table(first, TableKind.CHAIN_FIRST)
            wait_event(frames, EventCode.ONCE_STARTED)
            lk.upload_table(last, TableKind.CHAIN_LAST)
            wait_event(frames, EventCode.ONCE_DONE, timeout_s=30)
            h.wait_sim(0.05)
        finally:
            lk.close()
        log = h.log()
    start = log.rising("SYNC")[0]
    assert_played(log, start, first)
    assert log.duty_at(start + (CHUNK + 0.5) * 1e-3) == 0.0  # the reversal's sample at 0
    magnitudes = [abs(q) for q in last[1:]]
    assert_played(log, start + (CHUNK + 1) * 1e-3, magnitudes)
    assert log.rising("DIR") and start + CHUNK * 1e-3 < log.rising("DIR")[-1] < start + (CHUNK + 2) * 1e-3

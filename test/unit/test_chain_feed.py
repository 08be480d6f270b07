"""ChainFeed: which chunk of a long play-once goes next, and when (the firmware's flow control)."""

import pytest
from pulsatile_pump.protocol.chain import STATUS_CHAIN_OPEN, STATUS_NEXT_PENDING, ChainFeed
from pulsatile_pump.protocol.frames import TableKind


def test_chunks_in_order_each_only_after_the_one_before_started() -> None:
    feed = ChainFeed(tuple(range(2500)), 1024)
    assert feed.chunks == 3
    piece, kind = feed.next_chunk()
    assert (piece[0], len(piece), kind) == (0, 1024, TableKind.CHAIN_FIRST)
    feed.on_committed()
    assert feed.next_chunk() is None  # the first has not started: its buffer is the other's
    feed.on_started(1)  # EVENT ONCE_STARTED
    piece, kind = feed.next_chunk()
    assert (piece[0], len(piece), kind) == (1024, 1024, TableKind.CHAIN_MORE)
    feed.on_committed()
    feed.on_status(True, STATUS_CHAIN_OPEN | STATUS_NEXT_PENDING)  # armed, not started: wait
    assert feed.next_chunk() is None
    feed.on_status(True, STATUS_CHAIN_OPEN)  # a lost CHAIN_NEXT made up by the STATUS poll
    piece, kind = feed.next_chunk()
    assert (piece[0], len(piece), kind) == (2048, 452, TableKind.CHAIN_LAST)
    feed.on_committed()
    assert feed.state == "fed" and feed.next_chunk() is None
    feed.on_started(3)
    feed.on_done()
    assert feed.as_dict()["state"] == "done" and feed.as_dict()["samples_committed"] == 2500


def test_an_underrun_ends_the_feed() -> None:
    feed = ChainFeed(tuple(range(3000)), 1000)
    feed.on_committed()
    feed.on_started(1)
    feed.on_underrun(1)
    assert feed.next_chunk() is None and feed.state == "underrun" and feed.underrun_after_chunks == 1
    feed.on_done()  # a late ONCE_DONE does not hide it
    assert feed.state == "underrun"


def test_a_programme_that_fits_one_table_is_not_a_chain() -> None:
    with pytest.raises(ValueError, match="more samples than one chunk"):
        ChainFeed(tuple(range(1000)), 1024)

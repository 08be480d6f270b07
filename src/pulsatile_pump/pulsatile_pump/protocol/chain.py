"""A play-once programme longer than the firmware's table, fed as a chain of chunks (ROS-free).

The firmware (1.1, capability CAP_CHAIN) plays a chained play-once from its two table buffers:
the chunk playing promised a follower, the host uploads and commits the follower into the
other buffer, and the firmware switches to it at the sample after the playing chunk's last
one, without a period boundary or sync pulse (the programme's first sample has the one sync
pulse of a play-once). Kinds: CHAIN_FIRST, then CHAIN_MORE, the last CHAIN_LAST; a follower
after the chain ended is refused (NACK CHAIN_OVER), never started on its own.

Flow control is the firmware's state: a follower may be uploaded only once the chunk before it
has started (EVENT CHAIN_NEXT, whose arg2 counts the chunks started, or a STATUS with
CHAIN_OPEN set and NEXT_PENDING clear). A chunk that ends with no follower armed is an
underrun: the firmware stops (duty 0) and says EVENT CHAIN_UNDERRUN; the feed ends there.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from .frames import TableKind

STATUS_NEXT_PENDING = 0x04
STATUS_CHAIN_OPEN = 0x40


@dataclass
class ChainFeed:
    """Which chunk goes next and what the firmware has started; one per programme."""

    samples_q15: tuple[int, ...]
    chunk_samples: int
    committed: int = 0  # chunks the firmware acknowledged
    started: int = 0  # chunks the firmware started playing
    state: str = "feeding"  # feeding | fed | done | underrun | cancelled
    underrun_after_chunks: int | None = None

    def __post_init__(self) -> None:
        if self.chunk_samples < 1 or len(self.samples_q15) <= self.chunk_samples:
            raise ValueError(f"a chain of {len(self.samples_q15)} samples in chunks of {self.chunk_samples}: "
                             f"needs chunk_samples >= 1 and more samples than one chunk")

    @property
    def chunks(self) -> int:
        return -(-len(self.samples_q15) // self.chunk_samples)

    def next_chunk(self) -> tuple[Sequence[int], TableKind] | None:
        """The next chunk and its kind when the firmware has a buffer free for it, else None."""
        if self.state != "feeding" or self.committed > self.started:
            return None
        first = self.committed * self.chunk_samples
        piece = self.samples_q15[first:first + self.chunk_samples]
        if self.committed == 0:
            return piece, TableKind.CHAIN_FIRST
        return piece, TableKind.CHAIN_LAST if self.committed + 1 == self.chunks else TableKind.CHAIN_MORE

    def on_committed(self) -> None:
        self.committed += 1
        if self.committed == self.chunks:
            self.state = "fed"

    def on_started(self, chunks_started: int) -> None:
        """EVENT ONCE_STARTED (1) or CHAIN_NEXT (arg2): counts, so a lost event is made up later."""
        self.started = max(self.started, chunks_started)

    def on_status(self, mode_once: bool, flags: int) -> None:
        """A STATUS while the chain plays: CHAIN_OPEN without NEXT_PENDING means every chunk
        committed has started (the follower's buffer is free)."""
        if mode_once and flags & STATUS_CHAIN_OPEN and not flags & STATUS_NEXT_PENDING:
            self.on_started(self.committed)

    def on_underrun(self, chunks_played: int) -> None:
        self.state = "underrun"
        self.underrun_after_chunks = chunks_played

    def on_done(self) -> None:
        if self.state in ("feeding", "fed"):
            self.state = "done"

    def as_dict(self) -> dict[str, object]:
        """Progress for the bridge's status: samples and chunks committed and started."""
        return {
            "samples": len(self.samples_q15),
            "chunk_samples": self.chunk_samples,
            "chunks": self.chunks,
            "committed": self.committed,
            "started": self.started,
            "samples_committed": min(self.committed * self.chunk_samples, len(self.samples_q15)),
            "state": self.state,
            "underrun_after_chunks": self.underrun_after_chunks,
        }

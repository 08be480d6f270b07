"""Frame layout, message types and the streaming decoder (firmware/PROTOCOL.md).

A frame before stuffing is ``[type u8][seq u8][payload <= 58 bytes][frame_crc big-endian]``; on
the wire it is COBS-encoded and followed by 0x00, at most 64 bytes in all (the ATmega at
1 Mbaud answers each frame before the next arrives).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

from .cobs import CobsError, cobs_decode, cobs_encode
from .crc import frame_crc

PROTOCOL_VERSION = 1
MAX_PAYLOAD = 58
MAX_DECODED = MAX_PAYLOAD + 4
MAX_ENCODED = MAX_DECODED + 1
MAX_WIRE = MAX_ENCODED + 1
DELIMITER = b"\x00"


class MsgType(IntEnum):
    """Type byte. Host requests < 0x80, firmware frames >= 0x80."""

    HELLO = 0x01
    STATUS_REQ = 0x02
    SET_LIMITS = 0x10
    SET_RATE = 0x11
    DUTY = 0x12
    OFFSET = 0x13
    TABLE_BEGIN = 0x20
    TABLE_CHUNK = 0x21
    TABLE_COMMIT = 0x22
    STOP = 0x30
    SAVE = 0x31
    SET_AUTOSTART = 0x32
    TEST_HANG = 0x3E
    ACK = 0x80
    NACK = 0x81
    HELLO_REPLY = 0x82
    STATUS = 0x83
    PERIOD = 0x84
    EVENT = 0x85


class NackReason(IntEnum):
    """Why the firmware refused a frame; `detail` in the NACK qualifies it."""

    BAD_CRC = 1
    BAD_COBS = 2
    TOO_SHORT = 3
    TOO_LONG = 4
    UNKNOWN_TYPE = 5
    BAD_LENGTH = 6
    OUT_OF_RANGE = 7
    TABLE_TOO_BIG = 8
    NO_UPLOAD = 9
    CHUNK_GAP = 10
    INCOMPLETE = 11
    TABLE_CRC = 12
    BUSY = 13
    NO_TABLE = 14
    BAD_VERSION = 15
    NOT_STOPPED = 16
    RX_OVERFLOW = 17
    CHAIN_OVER = 18


# NACKs that mean "the frame was not understood": the request is sent again as it was.
GARBLED_REASONS = frozenset(
    {NackReason.BAD_CRC, NackReason.BAD_COBS, NackReason.TOO_SHORT, NackReason.TOO_LONG}
)


class Mode(IntEnum):
    """Firmware output mode."""

    STOP = 0
    STREAM = 1
    PERIODIC = 2
    ONCE = 3


class TableKind(IntEnum):
    """What an uploaded table is for."""

    PERIODIC = 0
    ONCE = 1
    # a chained play-once (firmware 1.1, CAP_CHAIN): its first chunk, a follower with another
    # to come, the last follower
    CHAIN_FIRST = 2
    CHAIN_MORE = 3
    CHAIN_LAST = 4


class EventCode(IntEnum):
    """Codes of EVENT frames."""

    HEARTBEAT_TIMEOUT = 1
    ONCE_DONE = 2
    SAVE_DONE = 3
    TABLE_SWAPPED = 4
    ONCE_STARTED = 5
    SAVE_FAILED = 6
    CHAIN_NEXT = 7
    CHAIN_UNDERRUN = 8


class FrameError(ValueError):
    """A received block that is not a valid frame; `kind` names the check that failed."""

    def __init__(self, kind: str, message: str) -> None:
        super().__init__(message)
        self.kind = kind


@dataclass(frozen=True)
class Frame:
    """One decoded frame."""

    type: int
    seq: int
    payload: bytes

    @property
    def type_name(self) -> str:
        try:
            return MsgType(self.type).name
        except ValueError:
            return f"0x{self.type:02X}"


def encode_frame(msg_type: int, seq: int, payload: bytes = b"") -> bytes:
    """Whole wire frame: COBS(type, seq, payload, crc16 BE) + 0x00."""
    if not 0 <= msg_type <= 0xFF:
        raise ValueError(f"frame type {msg_type} outside 0..255")
    if not 0 <= seq <= 0xFF:
        raise ValueError(f"frame seq {seq} outside 0..255")
    if len(payload) > MAX_PAYLOAD:
        raise ValueError(f"frame payload is {len(payload)} bytes, at most {MAX_PAYLOAD} allowed")
    raw = bytes([msg_type, seq]) + bytes(payload)
    raw += frame_crc(raw).to_bytes(2, "big")
    return cobs_encode(raw) + DELIMITER


def decode_block(block: bytes) -> Frame:
    """Check and decode the bytes between two delimiters (delimiter excluded)."""
    if len(block) > MAX_ENCODED:
        raise FrameError("too_long", f"frame of {len(block)} bytes exceeds {MAX_ENCODED}")
    try:
        raw = cobs_decode(block)
    except CobsError as exc:
        raise FrameError("bad_cobs", str(exc)) from exc
    if len(raw) < 4:
        raise FrameError("too_short", f"frame of {len(raw)} decoded bytes, at least 4 needed")
    if frame_crc(raw[:-2]) != int.from_bytes(raw[-2:], "big"):
        raise FrameError("bad_crc", "CRC-16 mismatch")
    return Frame(raw[0], raw[1], raw[2:-2])


class FrameDecoder:
    """Splits a byte stream at delimiters; never holds more than one maximal frame.

    ``feed`` returns decoded frames and the FrameErrors of rejected blocks, in stream order.
    Bytes of an over-long block are dropped until the next delimiter.
    """

    def __init__(self, max_encoded: int = MAX_ENCODED) -> None:
        self._buf = bytearray()
        self._overflow = False
        self._max = max_encoded

    def feed(self, data: bytes) -> list[Frame | FrameError]:
        out: list[Frame | FrameError] = []
        for byte in data:
            if byte == 0:
                if self._overflow:
                    out.append(FrameError("too_long", "frame longer than allowed, dropped"))
                elif self._buf:
                    try:
                        out.append(decode_block(bytes(self._buf)))
                    except FrameError as exc:
                        out.append(exc)
                self._buf.clear()
                self._overflow = False
            elif len(self._buf) < self._max:
                self._buf.append(byte)
            else:
                self._overflow = True
        return out

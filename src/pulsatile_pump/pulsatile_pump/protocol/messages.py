"""Payloads of each message type, packed little-endian (firmware/PROTOCOL.md).

Duty travels as q15: a signed 16-bit fraction of full duty, 32767 = 1.0, so the protocol does
not depend on the PWM resolution of a given table rate.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

from .frames import EventCode, Mode, NackReason

Q15_FULL = 32767
TABLE_CHUNK_SAMPLES = 28  # 2-byte index + 28 * 2 bytes = 58-byte payload


def duty_to_q15(duty: float, name: str = "duty", lo: float = -1.0, hi: float = 1.0) -> int:
    """Fraction of full duty -> q15, refusing values outside [lo, hi]."""
    value = float(duty)
    if not lo <= value <= hi:  # also refuses NaN
        raise ValueError(f"{name} = {value!r} outside the allowed range [{lo}, {hi}]")
    return round(value * Q15_FULL)


def q15_to_duty(q: int) -> float:
    """q15 -> fraction of full duty."""
    return q / Q15_FULL


def pack_hello(version: int) -> bytes:
    return struct.pack("<B", version)


def pack_limits(min_q15: int, max_q15: int, slew_q15_per_s: int, heartbeat_ms: int) -> bytes:
    return struct.pack("<hhIH", min_q15, max_q15, slew_q15_per_s, heartbeat_ms)


def pack_rate(rate_hz: int) -> bytes:
    return struct.pack("<H", rate_hz)


def pack_q15(value: int) -> bytes:
    return struct.pack("<h", value)


def pack_table_begin(kind: int, n_samples: int, table_crc: int) -> bytes:
    return struct.pack("<BHH", kind, n_samples, table_crc)


def pack_table_chunk(first: int, samples: list[int]) -> bytes:
    if not 1 <= len(samples) <= TABLE_CHUNK_SAMPLES:
        raise ValueError(f"chunk of {len(samples)} samples, 1..{TABLE_CHUNK_SAMPLES} allowed")
    return struct.pack(f"<H{len(samples)}h", first, *samples)


def pack_flag(flag: bool) -> bytes:
    return struct.pack("<B", 1 if flag else 0)


@dataclass(frozen=True)
class Ack:
    ref_type: int

    @classmethod
    def parse(cls, p: bytes) -> Ack:
        return cls(p[0] if p else 0xFF)


@dataclass(frozen=True)
class Nack:
    ref_type: int
    reason: int
    detail: int

    @classmethod
    def parse(cls, p: bytes) -> Nack:
        if len(p) != 4:
            raise ValueError(f"NACK payload of {len(p)} bytes, 4 expected")
        return cls(*struct.unpack("<BBH", p))

    @property
    def reason_name(self) -> str:
        try:
            return NackReason(self.reason).name
        except ValueError:
            return f"UNKNOWN_{self.reason}"


@dataclass(frozen=True)
class Hello:
    protocol: int
    fw_major: int
    fw_minor: int
    caps: int
    table_capacity: int
    eeprom_capacity: int
    rate_hz: int
    pwm_top: int
    reset_flags: int
    mode: int
    autostart_source: int  # 0 none, 1 EEPROM image, 2 SD card (PUMP.TBL)
    sd_status: int = 0  # PUMP.TBL result (protocol.sdtable.STATUS_NAMES); 0 without SD support

    @classmethod
    def parse(cls, p: bytes) -> Hello:
        if len(p) != 16:
            raise ValueError(f"HELLO payload of {len(p)} bytes, 16 expected")
        f = struct.unpack("<BBBBHHHHBBBB", p)
        return cls(*f)

    @property
    def autostarted(self) -> bool:
        """True when the firmware started playing at power-up without a host."""
        return self.autostart_source != 0

    @property
    def four_quadrant(self) -> bool:
        return bool(self.caps & 0x01)

    @property
    def chained_play_once(self) -> bool:
        """Firmware 1.1+: a play-once longer than one table plays as a chain of chunks."""
        return bool(self.caps & 0x08)

    @property
    def reset_cause(self) -> str:
        """MCUSR bits at boot: watchdog, brown-out, external (reset pin) or power-on."""
        names = [(0x08, "watchdog"), (0x04, "brown-out"), (0x02, "external"), (0x01, "power-on")]
        causes = [name for bit, name in names if self.reset_flags & bit]
        return "+".join(causes) if causes else "none"


@dataclass(frozen=True)
class Status:
    mode: int
    flags: int
    applied_q15: int
    offset_q15: int
    period_index: int
    tick: int
    micros: int
    play_len: int
    play_crc: int
    sample_index: int
    isr_max_cycles: int
    rx_bad_crc: int
    rx_bad_frame: int
    nacks_dropped: int  # NACKs of unreadable frames not sent (transmit buffer full)

    @classmethod
    def parse(cls, p: bytes) -> Status:
        if len(p) != 32:
            raise ValueError(f"STATUS payload of {len(p)} bytes, 32 expected")
        return cls(*struct.unpack("<BBhhIIIHHHHHHH", p))

    @property
    def mode_name(self) -> str:
        return Mode(self.mode).name if self.mode in Mode._value2member_map_ else str(self.mode)

    @property
    def heartbeat_tripped(self) -> bool:
        return bool(self.flags & 0x01)


@dataclass(frozen=True)
class PeriodEvent:
    index: int
    micros: int
    tick: int
    table_crc: int
    offset_q15: int
    mode: int

    @classmethod
    def parse(cls, p: bytes) -> PeriodEvent:
        if len(p) != 17:
            raise ValueError(f"PERIOD payload of {len(p)} bytes, 17 expected")
        return cls(*struct.unpack("<IIIHhB", p))


@dataclass(frozen=True)
class Event:
    code: int
    arg: int
    arg2: int

    @classmethod
    def parse(cls, p: bytes) -> Event:
        if len(p) != 7:
            raise ValueError(f"EVENT payload of {len(p)} bytes, 7 expected")
        return cls(*struct.unpack("<BHI", p))

    @property
    def name(self) -> str:
        try:
            return EventCode(self.code).name
        except ValueError:
            return f"EVENT_{self.code}"

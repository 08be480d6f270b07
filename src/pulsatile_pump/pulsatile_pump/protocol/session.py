"""Keeps the firmware in the state the host wants, across port loss and firmware resets (ROS-free).

The host side states what it wants (limits, a periodic table with its offset, a streamed duty,
a play-once programme, stop) and a worker thread brings the firmware there: it opens the port,
handshakes, applies what changed, polls STATUS as the heartbeat, and after a reconnect or a
firmware reset (the unsolicited boot HELLO) applies the limits and the armed table again.
Every NACK, CRC error and timeout is counted and reported through `on_diagnostic`.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import serial

from .chain import ChainFeed
from .frames import EventCode, Frame, Mode, MsgType, NackReason, TableKind
from .link import LinkError, LinkTimeout, NackError, PortLost, SerialLink
from .messages import Event, Hello, PeriodEvent, Status, q15_to_duty
from .sdtable import STATUS_NAMES
from .table import table_crc

MAX_CONSECUTIVE_TIMEOUTS = 3


def add_counts(totals: dict[str, object], counts: dict[str, object]) -> dict[str, object]:
    """Add a closed port's counters into the totals of the ports before it: numbers add, and
    per-kind tables (nacks, rx_errors by reason) add kind by kind, so the errors that made a
    port be dropped stay in `previous_ports`. Returns totals (changed in place)."""
    for key, value in counts.items():
        if isinstance(value, dict):
            table = totals.setdefault(key, {})
            add_counts(table, value)  # type: ignore[arg-type]
        elif isinstance(value, int | float) and not isinstance(value, bool):
            totals[key] = totals.get(key, 0) + value  # type: ignore[operator]
    return totals


@dataclass(frozen=True)
class Limits:
    """Limits the firmware enforces (q15 duty, q15 per second, ms)."""

    min_q15: int = 0
    max_q15: int = 32767
    slew_q15_per_s: int = 0
    heartbeat_ms: int = 500


@dataclass
class Desired:
    """What the host asked for; each item has a version so changes are applied once."""

    limits: Limits = field(default_factory=Limits)
    rate_hz: int = 1000
    mode: str = "stopped"  # stopped | periodic | stream | once
    table: tuple[int, ...] = ()
    offset_q15: int = 0
    duty_q15: int = 0
    once: tuple[int, ...] = ()
    versions: dict[str, int] = field(
        default_factory=lambda: {k: 0 for k in ("limits", "table", "offset", "duty", "once", "stop", "save")}
    )
    save_autostart: bool = False


class PumpSession:
    """Worker thread that owns the SerialLink and reconciles the firmware with `Desired`."""

    def __init__(
        self,
        port: str,
        baud: int,
        heartbeat_period_s: float = 0.1,
        on_period: Callable[[int, float, PeriodEvent], None] | None = None,
        on_status: Callable[[Status, float], None] | None = None,
        on_diagnostic: Callable[[str, str], None] | None = None,
        reconnect_period_s: float = 0.5,
    ) -> None:
        self.port = port
        self.baud = baud
        self.heartbeat_period_s = heartbeat_period_s
        self.reconnect_period_s = reconnect_period_s
        self.on_period = on_period
        self.on_status = on_status
        self.on_diagnostic = on_diagnostic
        self.desired = Desired()
        self.active = False
        self.hello: Hello | None = None
        self.last_status: Status | None = None
        self.connected = False
        self.reconnects = 0
        self.firmware_resets = 0
        self.diagnostics: deque[str] = deque(maxlen=20)
        self.counts: dict[str, int] = {}
        self.last_error = ""
        self.armed_crc: int | None = None
        self._applied: dict[str, int] = dict(self.desired.versions)
        self._lock = threading.Lock()
        self._wake = threading.Condition(self._lock)
        self._stop_done = threading.Event()
        self._thread: threading.Thread | None = None
        self._running = False
        self._link: SerialLink | None = None
        self._reset_seen = False
        self._lost = False
        self._micros_epoch = 0
        self._last_micros: int | None = None
        self._link_totals: dict[str, object] = {}
        self._inactive_stopped = False
        self._fw_rate: int | None = None
        self.chain: ChainFeed | None = None  # a play-once longer than the firmware's table
        self.chain_underruns = 0

    # -- host side ------------------------------------------------------------------------
    def start(self) -> None:
        self._running = True
        self._thread = threading.Thread(target=self._run, name="pp-session", daemon=True)
        self._thread.start()

    def shutdown(self, stop_first: bool = True, timeout_s: float = 1.0) -> None:
        """Stop the pump (duty 0) when connected, then close the port and end the thread."""
        if stop_first:
            self.request_stop(wait_s=timeout_s)
        with self._wake:
            self._running = False
            self._wake.notify_all()
        if self._thread is not None:
            self._thread.join(timeout=timeout_s + 1.0)
        self._close_link()

    def _bump(self, key: str) -> None:
        self.desired.versions[key] += 1
        self._wake.notify_all()

    def set_limits(self, limits: Limits, rate_hz: int) -> None:
        with self._wake:
            self.desired.limits = limits
            self.desired.rate_hz = rate_hz
            self._bump("limits")

    def set_active(self, active: bool) -> None:
        with self._wake:
            self.active = active
            if not active:
                self._stop_done.clear()
                self.desired.versions["stop"] += 1  # wakes the worker: duty 0 now
            if active:  # what was wanted before deactivation is applied again
                for key in ("limits", "table", "offset"):
                    self._applied[key] = -1
            self._wake.notify_all()

    def set_table(self, samples_q15: Sequence[int]) -> None:
        with self._wake:
            self.desired.table = tuple(samples_q15)
            self.desired.mode = "periodic"
            self._bump("table")

    def set_offset(self, offset_q15: int) -> None:
        with self._wake:
            self.desired.offset_q15 = offset_q15
            self._bump("offset")

    def set_duty(self, duty_q15: int) -> None:
        with self._wake:
            self.desired.duty_q15 = duty_q15
            self.desired.mode = "stream"
            self._bump("duty")

    def play_once(self, samples_q15: Sequence[int]) -> None:
        with self._wake:
            self.desired.once = tuple(samples_q15)
            self.desired.mode = "once"
            self._bump("once")

    def save(self, autostart: bool) -> None:
        with self._wake:
            self.desired.save_autostart = autostart
            self._bump("save")

    def request_stop(self, wait_s: float = 1.0) -> bool:
        """Duty 0 at once; True when the firmware acknowledged within wait_s."""
        with self._wake:
            self.desired.mode = "stopped"
            self._stop_done.clear()
            self._bump("stop")
        if not self.connected:
            return False
        return self._stop_done.wait(wait_s)

    def wait_stopped(self, wait_s: float = 1.0) -> bool:
        """After set_active(False): True once the firmware acknowledged duty 0."""
        return self.connected and self._stop_done.wait(wait_s)

    def link_counters(self) -> dict[str, object]:
        link = self._link
        now = link.counters.as_dict() if link else {}
        return {"current_port": now, "previous_ports": self._link_totals}

    # -- diagnostics ----------------------------------------------------------------------
    def _diag(self, kind: str, message: str) -> None:
        self.counts[kind] = self.counts.get(kind, 0) + 1
        self.last_error = f"{kind}: {message}"
        self.diagnostics.append(f"{time.strftime('%H:%M:%S')} {kind}: {message}")
        if self.on_diagnostic:
            self.on_diagnostic(kind, message)

    # -- worker ---------------------------------------------------------------------------
    def _close_link(self) -> None:
        link, self._link = self._link, None
        if link is not None:
            add_counts(self._link_totals, link.counters.as_dict())
            link.close()
        self.connected = False

    def _on_frame(self, frame: Frame) -> None:
        """Reader thread: unsolicited frames."""
        try:
            if frame.type == MsgType.PERIOD:
                ev = PeriodEvent.parse(frame.payload)
                if self.on_period:
                    self.on_period(ev.index, self._firmware_time_s(ev.micros), ev)
            elif frame.type == MsgType.EVENT:
                ev2 = Event.parse(frame.payload)
                if ev2.code == EventCode.HEARTBEAT_TIMEOUT:
                    self._diag("heartbeat_timeout", f"duty 0 after {ev2.arg2} ms of host silence")
                elif ev2.code == EventCode.SAVE_FAILED:
                    self._diag("eeprom", "EEPROM save failed verification")
                elif ev2.code == EventCode.TABLE_SWAPPED:
                    self.armed_crc = ev2.arg
                elif ev2.code in (EventCode.ONCE_STARTED, EventCode.CHAIN_NEXT, EventCode.CHAIN_UNDERRUN,
                                  EventCode.ONCE_DONE):
                    self._on_chain_event(ev2)
                self.diagnostics.append(f"{time.strftime('%H:%M:%S')} event {ev2.name} arg={ev2.arg}")
            elif frame.type == MsgType.HELLO_REPLY and frame.seq == 0:
                with self._wake:
                    self._reset_seen = True  # boot hello: the firmware has reset
                    self._wake.notify_all()
        except ValueError as exc:
            self._diag("bad_payload", f"{frame.type_name}: {exc}")

    def _on_chain_event(self, event: Event) -> None:
        """Reader thread: the chained play-once's progress; wakes the worker to feed it."""
        with self._wake:
            chain = self.chain
            if chain is None:
                return
            if event.code == EventCode.ONCE_STARTED:
                chain.on_started(1)
            elif event.code == EventCode.CHAIN_NEXT:
                chain.on_started(event.arg2)
            elif event.code == EventCode.ONCE_DONE:
                chain.on_done()
            else:
                chain.on_underrun(event.arg)
                self.chain_underruns += 1
            self._wake.notify_all()
        if event.code == EventCode.CHAIN_UNDERRUN:
            self._diag("chain_underrun", f"play-once chunk {event.arg} of {chain.chunks} ended before "
                       f"the next was committed: the firmware stopped (duty 0)")

    def _on_lost(self, exc: Exception) -> None:
        with self._wake:
            self._lost = True
            self._wake.notify_all()

    def _firmware_time_s(self, micros: int) -> float:
        """Unwraps the firmware's 32-bit microsecond clock (wraps every 71.6 min)."""
        if self._last_micros is not None and micros < self._last_micros - 2**31:
            self._micros_epoch += 1
        self._last_micros = micros
        return (self._micros_epoch * 2**32 + micros) * 1e-6

    def _connect(self) -> bool:
        link = SerialLink(self.port, self.baud, on_frame=self._on_frame, on_lost=self._on_lost)
        try:
            link.open()
        except (OSError, serial.SerialException) as exc:
            if self.connected or not self.last_error.startswith("port"):
                self._diag("port", f"cannot open {self.port}: {exc}")
            return False
        self._link = link
        self._lost = False
        try:
            self.hello = link.handshake(timeout_s=3.0)
        except LinkError as exc:
            self._diag("handshake", str(exc))
            self._close_link()
            return False
        self.connected = True
        self._reset_seen = False
        self._micros_epoch, self._last_micros = 0, None
        self.diagnostics.append(
            f"{time.strftime('%H:%M:%S')} connected: firmware {self.hello.fw_major}.{self.hello.fw_minor}, "
            f"reset cause {self.hello.reset_cause}, mode {Mode(self.hello.mode).name}"
        )
        return True

    def _resync(self) -> None:
        """After (re)connecting or a firmware reset: apply limits and the armed table again."""
        with self._wake:
            for key in ("limits", "table", "offset"):
                self._applied[key] = -1
            # A streamed duty or a play-once programme is not replayed after a reset.
            self._applied["duty"] = self.desired.versions["duty"]
            self._applied["once"] = self.desired.versions["once"]
            self._applied["save"] = self.desired.versions["save"]
            if self.desired.mode in ("stream", "once"):
                self.desired.mode = "stopped"
            self._end_chain()
            table = self.desired.table
            periodic = self.desired.mode == "periodic"
        self.armed_crc = None
        self._fw_rate = self.hello.rate_hz if self.hello else None
        status = self._link.status()
        self.last_status = status
        if periodic and table and status.mode == Mode.PERIODIC and status.play_crc == table_crc(table):
            # Still playing what we want (bridge restarted, firmware did not): keep it running.
            with self._wake:
                self._applied["table"] = self.desired.versions["table"]
                self._applied["offset"] = self.desired.versions["offset"]
            self.armed_crc = status.play_crc

    def _run(self) -> None:
        next_poll = 0.0
        connects = 0
        while self._running:
            try:
                if not self.connected:
                    if not self._connect():
                        with self._wake:
                            self._wake.wait(self.reconnect_period_s)
                        continue
                    connects += 1
                    self.reconnects = connects - 1
                    self._resync()
                    next_poll = 0.0
                if self._reset_seen:
                    self._reset_seen = False
                    self.firmware_resets += 1
                    self._diag("firmware_reset", "firmware sent its boot HELLO; restoring state")
                    self.hello = self._link.handshake(timeout_s=2.0)
                    self._micros_epoch, self._last_micros = 0, None
                    self._resync()
                self._apply_changes()
                self._feed_chain()
                now = time.monotonic()
                if now >= next_poll:
                    next_poll = now + self.heartbeat_period_s
                    self._poll_status()
                with self._wake:
                    if self._running and not self._lost and not self._reset_seen and not self._has_changes():
                        self._wake.wait(max(0.0, next_poll - time.monotonic()))
                if self._lost:
                    raise PortLost("reader thread lost the port")
            except PortLost as exc:
                self._diag("port_lost", str(exc))
                self._close_link()
            except LinkTimeout as exc:
                self._diag("timeout", str(exc))
                self._close_link()  # reopen: a firmware that does not answer 4 tries is gone
            except LinkError as exc:
                self._diag("link", str(exc))

    def _has_changes(self) -> bool:
        if self.chain is not None and self.active and self.chain.next_chunk() is not None:
            return True
        return any(self.desired.versions[k] != self._applied[k] for k in self.desired.versions)

    def _end_chain(self) -> None:
        """Stop feeding (a stop, another mode, a reset): the firmware's chain ends in an underrun
        or was already stopped; what was not committed is never sent."""
        if self.chain is not None and self.chain.state in ("feeding", "fed"):
            self.chain.state = "cancelled"

    def _feed_chain(self) -> None:
        """Upload the chained play-once's next chunk once the firmware has a buffer free for it."""
        with self._wake:
            chain = self.chain
            job = chain.next_chunk() if chain is not None and self.active else None
        if job is None:
            return
        piece, kind = job
        try:
            self._link.upload_table(piece, kind)
        except NackError as exc:
            if exc.nack.reason == NackReason.BUSY:
                return  # the chunk before has not started yet: STATUS or CHAIN_NEXT says when
            self._diag("nack_play_once", str(exc))
            with self._wake:
                chain.on_underrun(chain.started)
            return
        with self._wake:
            chain.on_committed()

    def _poll_status(self) -> None:
        status = self._link.status()
        self.last_status = status
        if status.mode == Mode.PERIODIC:
            self.armed_crc = status.play_crc
        if self.chain is not None:
            with self._wake:
                self.chain.on_status(status.mode == Mode.ONCE, status.flags)
        if self.on_status:
            self.on_status(status, self._firmware_time_s(status.micros))

    def _apply_changes(self) -> None:
        link = self._link
        with self._wake:
            d = self.desired
            versions = dict(d.versions)
            active = self.active
            mode, table, once = d.mode, d.table, d.once
            offset, duty, limits, rate = d.offset_q15, d.duty_q15, d.limits, d.rate_hz
        changed = {k for k, v in versions.items() if self._applied[k] != v}
        if not active:
            # Inactive (deactivated, error): the pump stays at duty 0, requests are not applied.
            if not self._inactive_stopped or "stop" in changed:
                self._guard(link.stop, "stop")
                self._inactive_stopped = True
                self._stop_done.set()
            self._applied.update(versions)
            return
        self._inactive_stopped = False
        if not changed:
            return
        if changed & {"stop", "table", "duty", "once"}:
            self._end_chain()
        if "stop" in changed:
            self._guard(link.stop, "stop")
            self._stop_done.set()
        if "limits" in changed:
            lim = limits
            args = (lim.min_q15, lim.max_q15, lim.slew_q15_per_s, lim.heartbeat_ms)
            self._guard(lambda: link.set_limits(*args), "limits")
            if self._fw_rate != rate:
                self._guard(link.stop, "stop")  # the firmware changes its sample clock only stopped
                if self._guard(lambda: link.set_rate(rate), "rate") is not None:
                    self._fw_rate = rate
                if mode == "periodic":
                    changed.add("table")
        if mode == "periodic" and table and "table" in changed:
            self._guard(lambda: link.offset(offset), "offset")
            if self._guard(lambda: link.upload_table(table, TableKind.PERIODIC), "table") is not None:
                self.armed_crc = table_crc(table)
        elif "offset" in changed:
            self._guard(lambda: link.offset(offset), "offset")
        if mode == "once" and once and "once" in changed:
            capacity = self.hello.table_capacity if self.hello else len(once)
            if len(once) <= capacity:
                with self._wake:
                    self.chain = None
                self._guard(lambda: link.upload_table(once, TableKind.ONCE), "play_once")
            else:  # longer than a table: chunk after chunk (the bridge refuses it without CAP_CHAIN)
                with self._wake:
                    self.chain = ChainFeed(once, capacity)
                self._feed_chain()
        if mode == "stream" and "duty" in changed:
            self._guard(lambda: link.duty(duty), "duty")
        if "save" in changed:
            self._guard(lambda: link.save(d.save_autostart), "save")
        for key in ("stop", "limits", "table", "offset", "once", "duty", "save"):
            self._applied[key] = versions[key]

    def _guard(self, op: Callable[[], object], what: str) -> object | None:
        """Run one request; a NACK is a diagnostic, port loss and timeouts propagate."""
        try:
            result = op()
            return True if result is None else result
        except NackError as exc:
            self._diag(f"nack_{what}", str(exc))
            return None

    # -- reporting ------------------------------------------------------------------------
    def summary(self) -> dict[str, object]:
        st, hello = self.last_status, self.hello
        out: dict[str, object] = {
            "connected": self.connected,
            "port": self.port,
            "active": self.active,
            "host_mode": self.desired.mode,
            "reconnects": self.reconnects,
            "firmware_resets": self.firmware_resets,
            "diagnostic_counts": dict(self.counts),
            "last_error": self.last_error,
            "recent": list(self.diagnostics)[-8:],
            "link": self.link_counters(),
            "armed_table_crc": self.armed_crc,
            "armed_table_samples": len(self.desired.table),
            "chain_underruns": self.chain_underruns,
        }
        if self.chain is not None:
            out["play_once"] = self.chain.as_dict()
        if hello:
            out["firmware"] = {
                "version": f"{hello.fw_major}.{hello.fw_minor}",
                "protocol": hello.protocol,
                "four_quadrant": hello.four_quadrant,
                "table_capacity": hello.table_capacity,
                "eeprom_capacity": hello.eeprom_capacity,
                "rate_hz": self._fw_rate or hello.rate_hz,
                "pwm_counts_per_period": 16_000_000 // (self._fw_rate or hello.rate_hz),
                "reset_cause": hello.reset_cause,
                "autostarted": hello.autostarted,
                "autostart_source": {0: "none", 1: "eeprom", 2: "sd_card"}.get(hello.autostart_source, "?"),
                "sd_status": STATUS_NAMES.get(hello.sd_status, str(hello.sd_status)),
            }
        if st:
            top = 16_000_000 // (self._fw_rate or (hello.rate_hz if hello else 1000))
            out["device"] = {
                "mode": st.mode_name,
                "flags": st.flags,
                "duty_applied": q15_to_duty(st.applied_q15),
                "offset": q15_to_duty(st.offset_q15),
                "period_index": st.period_index,
                "table_samples": st.play_len,
                "table_crc": st.play_crc,
                "sample_index": st.sample_index,
                "isr_max_cycles": st.isr_max_cycles,
                "isr_headroom": 1.0 - st.isr_max_cycles / top,
                "rx_bad_crc": st.rx_bad_crc,
                "rx_bad_frame": st.rx_bad_frame,
                "heartbeat_tripped": st.heartbeat_tripped,
            }
        return out

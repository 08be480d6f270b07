"""A pty-to-pty proxy that corrupts, drops and injects bytes on a serial link, and can vanish.

Sits between the host (which opens `link_path`, a symlink to a fresh pty) and the device
(the simavr harness pty, or a real /dev/ttyACM0 through pyserial semantics). Faults are seeded
so a failing run can be replayed. Counts every byte it corrupted, dropped or injected, so a
test can report errors injected against errors the protocol saw.
"""

from __future__ import annotations

import os
import select
import termios
import threading
import time
import tty
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np


@dataclass
class ProxyStats:
    """What the proxy did (bytes)."""

    forwarded_to_device: int = 0
    forwarded_to_host: int = 0
    corrupted: int = 0
    dropped: int = 0
    injected: int = 0
    vanished: int = 0
    events: list[tuple[float, str]] = field(default_factory=list)


def _raw_fd(path: str) -> int:
    fd = os.open(path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
    tty.setraw(fd)
    return fd


class SerialFaultProxy:
    """Forward bytes between `device_path` and a pty linked at `link_path`, with faults."""

    def __init__(
        self,
        device_path: str | Path,
        link_path: str | Path,
        *,
        byte_error_rate: float = 0.0,
        drop_rate: float = 0.0,
        to_device: bool = True,
        to_host: bool = True,
        seed: int = 0,
    ):
        for name, rate in (("byte_error_rate", byte_error_rate), ("drop_rate", drop_rate)):
            if not 0.0 <= rate <= 0.5:
                raise ValueError(f"{name} = {rate} is invalid: allowed [0, 0.5]")
        self.device_path = str(device_path)
        self.link_path = Path(link_path)
        self.byte_error_rate = byte_error_rate
        self.drop_rate = drop_rate
        self.fault_to_device = to_device
        self.fault_to_host = to_host
        self.stats = ProxyStats()
        self._rng = np.random.default_rng(seed)
        self._lock = threading.Lock()
        self._pending_garbage = b""
        self._stop = threading.Event()
        self._host_master: int | None = None
        self._device_fd: int | None = None
        self._thread: threading.Thread | None = None
        self._t0 = time.monotonic()

    # -- life cycle -----------------------------------------------------------------------

    def start(self) -> SerialFaultProxy:
        """Open both ends and forward in a background thread."""
        self._device_fd = _raw_fd(self.device_path)
        self._open_host_side()
        self._thread = threading.Thread(target=self._run, name="serial-fault-proxy", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop forwarding and close everything."""
        self._stop.set()
        if self._thread:
            self._thread.join(timeout=2.0)
        self._close_host_side()
        if self._device_fd is not None:
            os.close(self._device_fd)
            self._device_fd = None

    def __enter__(self) -> SerialFaultProxy:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _open_host_side(self) -> None:
        master, slave = os.openpty()
        tty.setraw(slave)
        attrs = termios.tcgetattr(slave)
        termios.tcsetattr(slave, termios.TCSANOW, attrs)
        os.set_blocking(master, False)
        slave_name = os.ttyname(slave)
        os.close(slave)  # the host opens it by name
        tmp = self.link_path.with_suffix(".tmp-link")
        tmp.unlink(missing_ok=True)
        tmp.symlink_to(slave_name)
        tmp.replace(self.link_path)
        with self._lock:
            self._host_master = master

    def _close_host_side(self) -> None:
        with self._lock:
            if self._host_master is not None:
                os.close(self._host_master)
                self._host_master = None
        self.link_path.unlink(missing_ok=True)

    # -- faults on demand ------------------------------------------------------------------

    def inject_garbage(self, count: int) -> None:
        """Send `count` random bytes to the device at once (a burst of line noise)."""
        with self._lock:
            self._pending_garbage += self._rng.integers(0, 256, count, dtype=np.uint8).tobytes()
        self._event(f"garbage {count} bytes")

    def vanish(self, duration_s: float) -> None:
        """The port disappears (USB unplug) for `duration_s`, then a new one appears."""
        self._event(f"vanish {duration_s:.2f} s")
        self.stats.vanished += 1
        self._close_host_side()
        time.sleep(duration_s)
        self._open_host_side()
        self._event("port back")

    def set_rates(self, byte_error_rate: float | None = None, drop_rate: float | None = None) -> None:
        """Change the fault rates while running."""
        if byte_error_rate is not None:
            self.byte_error_rate = byte_error_rate
        if drop_rate is not None:
            self.drop_rate = drop_rate

    def _event(self, text: str) -> None:
        self.stats.events.append((time.monotonic() - self._t0, text))

    # -- forwarding -------------------------------------------------------------------------

    def _mangle(self, data: bytes) -> bytes:
        """Drop and corrupt bytes at the configured rates (independent per byte)."""
        if not data or (self.byte_error_rate == 0.0 and self.drop_rate == 0.0):
            return data
        arr = np.frombuffer(data, dtype=np.uint8).copy()
        if self.byte_error_rate > 0.0:
            hit = self._rng.random(arr.size) < self.byte_error_rate
            if hit.any():
                flips = self._rng.integers(1, 256, int(hit.sum()), dtype=np.uint8)
                arr[hit] ^= flips  # never a no-op: the byte always changes
                self.stats.corrupted += int(hit.sum())
        if self.drop_rate > 0.0:
            keep = self._rng.random(arr.size) >= self.drop_rate
            self.stats.dropped += int((~keep).sum())
            arr = arr[keep]
        return arr.tobytes()

    @staticmethod
    def _write_all(fd: int, data: bytes) -> None:
        view = memoryview(data)
        deadline = time.monotonic() + 1.0
        while view and time.monotonic() < deadline:
            try:
                written = os.write(fd, view)
                view = view[written:]
            except BlockingIOError:
                time.sleep(0.0005)
            except OSError:
                return  # vanish() closed the port meanwhile: the bytes are lost, as on a pulled cable

    def _run(self) -> None:
        while not self._stop.is_set():
            with self._lock:
                host = self._host_master
                garbage, self._pending_garbage = self._pending_garbage, b""
            device = self._device_fd
            if garbage and device is not None:
                self._write_all(device, garbage)
                self.stats.injected += len(garbage)
            fds = [fd for fd in (host, device) if fd is not None]
            try:
                readable, _, _ = select.select(fds, [], [], 0.01)
            except (OSError, ValueError):
                continue
            for fd in readable:
                try:
                    data = os.read(fd, 4096)
                except (BlockingIOError, OSError):
                    continue  # EIO while the host has the port closed
                if not data:
                    continue
                if fd == device:
                    out = self._mangle(data) if self.fault_to_host else data
                    if host is not None:
                        self._write_all(host, out)
                        self.stats.forwarded_to_host += len(out)
                else:
                    out = self._mangle(data) if self.fault_to_device else data
                    self._write_all(device, out)
                    self.stats.forwarded_to_device += len(out)

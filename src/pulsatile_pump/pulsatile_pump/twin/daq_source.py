"""flow_sensor's reader of the twin's DAQ (source: twin): the NI source's interface, over a socket.

Like nidaqmx's reader it blocks until a block of `block_size` samples is there and hands back
(flow volts, sync volts or None); the sync channel is read only when `sync_channel` names one,
as on the NI DAQ. Everything after the read (calibration, DAQ-clock timestamps, sync edges) is
flow_sensor's own code, the same for both. `first_sample` is the DAQ's index of the block's
first sample: after an overrun it jumps, so the timestamps stay on the DAQ clock.
"""

from __future__ import annotations

import contextlib
import socket
import threading
from typing import Any

import numpy as np

from .server import BLOCK_HEADER, BLOCK_MAGIC


class TwinDaqSource:
    """Continuous acquisition from the twin's simulated DAQ (twin_socket), read in blocks."""

    def __init__(self, params: dict[str, Any]):
        self.block = int(params["block_size"])
        self.with_sync = bool(params["sync_channel"])
        self.address = str(params["twin_socket"])
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        try:
            self.sock.connect(self.address)  # OSError when no twin runs: configure fails with it
        except OSError:
            self.sock.close()
            raise
        self.sock.settimeout(0.2)
        self.first_sample = 0
        self._buffer = b""

    def start(self) -> None:
        self._buffer = b""
        self.sock.sendall(f"START {self.block}\n".encode())

    def _receive(self, size: int, stop: threading.Event) -> bytes | None:
        while len(self._buffer) < size:
            if stop.is_set():
                return None
            try:
                data = self.sock.recv(1 << 16)
            except TimeoutError:
                continue
            if not data:
                raise ConnectionError(f"the twin's DAQ at {self.address} closed")
            self._buffer += data
        out, self._buffer = self._buffer[:size], self._buffer[size:]
        return out

    def read(self, stop: threading.Event) -> tuple[np.ndarray, np.ndarray | None] | None:
        """The next block (blocks until the DAQ has it): (flow volts, sync volts or None)."""
        header = self._receive(BLOCK_HEADER.size, stop)
        if header is None:
            return None
        magic, first, n = BLOCK_HEADER.unpack(header)
        if magic != BLOCK_MAGIC:
            raise ConnectionError(f"the twin's DAQ sent {magic!r}, not a block")
        payload = self._receive(16 * n, stop)
        if payload is None:
            return None
        data = np.frombuffer(payload, dtype="<f8")
        self.first_sample = int(first)
        return data[:n].copy(), (data[n:].copy() if self.with_sync else None)

    def stop(self) -> None:
        with contextlib.suppress(OSError):
            self.sock.sendall(b"STOP\n")

    def close(self) -> None:
        self.sock.close()

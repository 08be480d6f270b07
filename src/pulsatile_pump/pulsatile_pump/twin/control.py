"""A controller connection to a running twin (server.py): its status and the fault hooks."""

from __future__ import annotations

import json
import socket
import time
from pathlib import Path


class TwinControl:
    """Commands on the twin's DAQ socket (not the reader): STATUS, GAP, MASK_SYNC, RESET."""

    def __init__(self, socket_path: str | Path, timeout_s: float = 10.0):
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self.sock.settimeout(timeout_s)
        self.sock.connect(str(socket_path))
        self._inbox = b""

    def status(self) -> dict:
        """Firmware time, cells, DAQ next index, samples lost, resets (one JSON line)."""
        self.sock.sendall(b"STATUS\n")
        while b"\n" not in self._inbox:
            data = self.sock.recv(4096)
            if not data:
                raise ConnectionError("the twin closed its socket")
            self._inbox += data
        line, self._inbox = self._inbox.split(b"\n", 1)
        return json.loads(line)

    def send(self, command: str) -> None:
        self.sock.sendall(command.encode() + b"\n")

    def wait_firmware_time(self, t_s: float, timeout_s: float = 600.0) -> dict:
        """Until the firmware's simulated clock reaches t_s (polling; the twin may run slower)."""
        deadline = time.monotonic() + timeout_s
        while True:
            status = self.status()
            if status["firmware_t_s"] >= t_s:
                return status
            if time.monotonic() > deadline:
                raise TimeoutError(f"firmware time {status['firmware_t_s']:.1f} s < {t_s} s")
            time.sleep(0.05)

    def close(self) -> None:
        self.sock.close()

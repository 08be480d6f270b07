"""The twin process: the firmware ELF in simavr, the plant, the DAQ, served to flow_sensor.

    python -m pulsatile_pump.twin.server --config config/twin.yaml --workdir DIR

makes DIR/tty (the firmware's serial port for arduino_bridge) and DIR/daq.sock (the DAQ, for
flow_sensor `source: twin`). The loop follows the harness's pin stream: each completed cell
of firmware time steps the plant, then the DAQ takes every sample whose time the plant has
reached. Nothing here looks at the wall clock: simavr keeps the firmware at most at real time
(twin.speed), and the plant and the DAQ follow the firmware's simulated time.

DAQ socket protocol (Unix stream, one reader, any number of controllers; text commands, one a
line): `START <block>` makes this connection the reader and starts acquisition, then blocks
arrive as b"DAQB" + <first index u64, n u32> + n float64 flow volts + n float64 sync volts
(little-endian); `STOP`; fault hooks `GAP <samples>`, `MASK_SYNC <pulses>`, `RESET` (the MCU,
as DTR or the watchdog would); `STATUS` answers one JSON line. What the reader got is logged
sample by sample in DIR/truth.f64: rows of (DAQ index, firmware time s, true flow l/min,
sensor output l/min before noise, measured volts, the SSR pin's duty), float64.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import selectors
import signal
import socket
import struct
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from ..core.paths import repo_root
from .config import TwinConfig
from .daq import DaqSamples, SimulatedDaq
from .pin_stream import F_CPU_HZ, PinIntegrator
from .plant import TwinPlant

BLOCK_MAGIC = b"DAQB"
BLOCK_HEADER = struct.Struct("<4sQI")
TRUTH_COLUMNS = ("daq_index", "firmware_t_s", "true_flow_lpm", "sensor_lpm", "volts", "duty")
BATCH_S = 0.005
"""Wall time between the loop's passes: ~5 cells per plant step instead of one (CPU), far below
the DAQ's block time (50 ms) and with the pipe (64 kB, ~2 s of stream) never full."""
MAX_PENDING_BYTES = 1 << 16
"""Blocks wait in the DAQ's buffer, not in the socket, while the reader is behind."""


def firmware_dir() -> Path:
    root = repo_root()
    if root is None or not (root / "firmware" / "harness" / "simharness.py").exists():
        raise FileNotFoundError("the twin needs the source checkout's firmware/ (make firmware)")
    return root / "firmware"


def load_simharness():
    """firmware/harness/simharness.py (the harness driver the firmware tests use)."""
    path = firmware_dir() / "harness" / "simharness.py"
    spec = importlib.util.spec_from_file_location("simharness", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("simharness", module)
    spec.loader.exec_module(module)
    return module


def read_truth(path: str | Path) -> dict[str, np.ndarray]:
    """The truth log as columns (see module docstring)."""
    data = np.fromfile(path, dtype="<f8")
    data = data[: data.size - data.size % len(TRUTH_COLUMNS)].reshape(-1, len(TRUTH_COLUMNS))
    return {name: data[:, k] for k, name in enumerate(TRUTH_COLUMNS)}


class _Client:
    def __init__(self, sock: socket.socket):
        self.sock = sock
        self.inbox = b""
        self.outbox = bytearray()
        self.block = 0


class TwinServer:
    """One twin: harness + plant + DAQ + the DAQ socket (see module docstring)."""

    def __init__(self, config: TwinConfig, workdir: Path):
        self.config = config
        self.workdir = Path(workdir)
        self.workdir.mkdir(parents=True, exist_ok=True)
        simharness = load_simharness()
        rig = config.rig()
        self.four_quadrant = config.firmware == "4q"
        self.pins = PinIntegrator(four_quadrant=self.four_quadrant)
        self.plant = TwinPlant(rig.plant, rig.config, config.clock.ratio)
        self.daq = SimulatedDaq(config.clock, config.daq)
        self.stream_read, stream_write = os.pipe()
        os.set_blocking(self.stream_read, False)
        elf = simharness.ELF_4Q if self.four_quadrant else simharness.ELF_1Q
        self.harness = simharness.SimHarness(self.workdir, elf=elf, link=self.workdir / "tty",
                                             speed=config.speed, pwm_stream_fd=stream_write)
        self._stream_write = stream_write
        self.socket_path = self.workdir / "daq.sock"
        self.truth = (self.workdir / "truth.f64").open("ab")
        self.selector = selectors.DefaultSelector()
        self.reader: _Client | None = None
        self.clients: list[_Client] = []
        self._partial = b""
        self._stop = False

    # -- set-up ---------------------------------------------------------------------------

    def start(self) -> None:
        self.harness.start()
        self.socket_path.unlink(missing_ok=True)
        self.listener = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self.listener.bind(str(self.socket_path))
        self.listener.listen(8)
        self.listener.setblocking(False)
        self.selector.register(self.listener, selectors.EVENT_READ, "accept")
        self.selector.register(self.stream_read, selectors.EVENT_READ, "pins")

    def close(self) -> None:
        self.harness.stop()
        for client in list(self.clients):
            self._drop_client(client)
        self.selector.close()
        self.listener.close()
        self.socket_path.unlink(missing_ok=True)
        os.close(self.stream_read)
        os.close(self._stream_write)
        self.truth.close()

    def request_stop(self, *_: object) -> None:
        self._stop = True

    # -- the loop -------------------------------------------------------------------------

    def run(self) -> None:
        began_wall, began_cells = time.monotonic(), self.plant.cells
        try:
            self._loop()
        finally:
            wall = time.monotonic() - began_wall
            firmware = (self.plant.cells - began_cells) * 1e-3
            # how fast the twin ran: firmware seconds per wall second (>= 1: at least real time)
            print(f"TWIN_SPEED firmware_s={firmware:.3f} wall_s={wall:.3f} lost={self.daq.lost}", flush=True)

    def _loop(self) -> None:
        while not self._stop and self.harness.running:
            time.sleep(BATCH_S)  # the pin stream waits in the pipe: a batch of cells per step
            for key, _ in self.selector.select(timeout=0.05):
                if key.data == "accept":
                    self._accept()
                elif key.data == "pins":
                    self._read_pins()
                else:
                    self._read_client(key.data)
            self._advance()
            self._flush_clients()

    def _read_pins(self) -> None:
        try:
            data = os.read(self.stream_read, 1 << 16)
        except BlockingIOError:
            return
        lines = (self._partial + data).split(b"\n")
        self._partial = lines.pop()
        for line in lines:
            self.pins.feed(line.decode("ascii", "replace"))

    def _advance(self) -> None:
        first, duty = self.pins.take_cells()
        if duty.size:
            if first != self.plant.cells:
                raise RuntimeError(f"twin: cell {first} after {self.plant.cells}: the pin stream skipped")
            self.plant.step(duty)
        self.daq.acquire(self.plant, self.pins)
        reader = self.reader
        while reader is not None and reader.block and len(reader.outbox) < MAX_PENDING_BYTES:
            block = self.daq.take(reader.block)
            if block is None:
                break
            reader.outbox += _encode(block)
            self.truth.write(np.column_stack([
                np.arange(block.first, block.first + block.volts.size, dtype=float), block.firmware_t_s,
                block.true_flow_lpm, block.sensor_lpm, block.volts, block.duty]).astype("<f8").tobytes())
        self.truth.flush()

    # -- clients --------------------------------------------------------------------------

    def _accept(self) -> None:
        try:
            sock, _ = self.listener.accept()
        except BlockingIOError:
            return
        sock.setblocking(False)
        client = _Client(sock)
        self.clients.append(client)
        self.selector.register(sock, selectors.EVENT_READ, client)

    def _drop_client(self, client: _Client) -> None:
        if client is self.reader:
            self.reader = None
            self.daq.stop()
        self.clients.remove(client)
        self.selector.unregister(client.sock)
        client.sock.close()

    def _read_client(self, client: _Client) -> None:
        try:
            data = client.sock.recv(4096)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            data = b""
        if not data:
            self._drop_client(client)
            return
        client.inbox += data
        while b"\n" in client.inbox:
            line, client.inbox = client.inbox.split(b"\n", 1)
            self._command(client, line.decode("ascii", "replace").split())

    def _command(self, client: _Client, words: list[str]) -> None:
        if not words:
            return
        verb, args = words[0].upper(), words[1:]
        now_s = self.pins.known_cycle / F_CPU_HZ
        if verb == "START" and args:
            if self.reader is not None and self.reader is not client:
                client.outbox += b'{"error": "the DAQ has a reader already"}\n'
                return
            self.reader, client.block = client, max(1, int(args[0]))
            self.daq.start(now_s)
        elif verb == "STOP":
            self.daq.stop()
        elif verb == "GAP" and args:
            self.daq.drop(int(args[0]))
        elif verb == "MASK_SYNC" and args:
            self.daq.mask_sync_pulses(int(args[0]))
        elif verb == "RESET":
            self.harness.reset_mcu()
        elif verb == "STATUS":
            status = {"firmware_t_s": now_s, "cells": self.plant.cells, "daq_next": self.daq.next_index,
                      "daq_lost": self.daq.lost, "daq_buffered": self.daq.buffered,
                      "resets": len(self.pins.resets), "reader": self.reader is not None}
            client.outbox += (json.dumps(status) + "\n").encode()

    def _flush_clients(self) -> None:
        for client in list(self.clients):
            if not client.outbox:
                continue
            try:
                sent = client.sock.send(client.outbox)
            except (BlockingIOError, InterruptedError):
                continue
            except OSError:
                self._drop_client(client)
                continue
            del client.outbox[:sent]


def _encode(block: DaqSamples) -> bytes:
    n = block.volts.size
    return (BLOCK_HEADER.pack(BLOCK_MAGIC, block.first, n) + block.volts.astype("<f8").tobytes()
            + block.sync_volts.astype("<f8").tobytes())


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="twin", description=__doc__.split("\n\n")[0])
    parser.add_argument("--config", default="", help="twin settings (default config/twin.yaml)")
    parser.add_argument("--workdir", required=True, help="folder of tty, daq.sock, truth.f64, harness logs")
    parser.add_argument("--firmware-clock-error-ppm", type=float, default=None,
                        help="override clock.firmware_clock_error_ppm")
    parser.add_argument("--seed", type=int, default=None, help="override daq.seed (sensor noise)")
    args = parser.parse_args(argv)
    config = TwinConfig.load(args.config or None)
    if args.firmware_clock_error_ppm is not None:
        clock = replace(config.clock, firmware_clock_error_ppm=args.firmware_clock_error_ppm)
        config = replace(config, clock=clock)
    if args.seed is not None:
        config = replace(config, daq=replace(config.daq, seed=args.seed))
    server = TwinServer(config, Path(args.workdir))
    signal.signal(signal.SIGTERM, server.request_stop)
    signal.signal(signal.SIGINT, server.request_stop)
    server.start()
    print(f"TWIN {server.harness.link} {server.socket_path}", flush=True)
    try:
        server.run()
    finally:
        server.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

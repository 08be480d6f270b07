"""Python driver of pp_harness (the simavr runner): start, reset, restart, and read its log.

Used by test/firmware and bench/firmware.py. Times from the log are simulated seconds
(CPU cycles / 16 MHz), the clock the firmware itself sees; judge timing from them, not from
the wall clock.
"""

from __future__ import annotations

import os
import signal
import subprocess
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

F_CPU = 16_000_000
FIRMWARE_DIR = Path(__file__).resolve().parents[1]
BUILD = FIRMWARE_DIR / "build"
ELF_1Q = BUILD / "fw-1q" / "pulsatile_pump.ino.elf"
ELF_4Q = BUILD / "fw-4q" / "pulsatile_pump.ino.elf"
ELF_CEILING_50 = BUILD / "fw-1q-ceil50" / "pulsatile_pump.ino.elf"
"""One-quadrant build with PP_DUTY_CEILING_Q15 = 16384 (50 % of the supply)."""
HARNESS = BUILD / "pp_harness"
CODEC_TEST = BUILD / "test_codec"


def build_firmware() -> None:
    """`make -C firmware` (quick when up to date); raises with the build output on failure."""
    proc = subprocess.run(["make", "-C", str(FIRMWARE_DIR)], capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise RuntimeError(f"make -C firmware failed:\n{proc.stdout}\n{proc.stderr}")


@dataclass(frozen=True)
class Out:
    """One change of the effective PWM output."""

    t_s: float
    ocr: int
    top: int
    connected: bool
    level: int

    @property
    def duty(self) -> float:
        """Duty fraction on the SSR pin (high time / period)."""
        if self.connected:
            return self.ocr / self.top if self.top else 0.0
        return float(self.level)


@dataclass
class Log:
    """Parsed harness log."""

    outs: list[Out]
    pins: dict[str, list[tuple[float, int]]]
    rx: list[float]
    tx: list[float]
    resets: list[tuple[float, str]]
    end_s: float
    ocr_writes: list[tuple[float, int]]

    def rising(self, pin: str) -> list[float]:
        return [t for t, level in self.pins.get(pin, []) if level == 1]

    def duty_at(self, t_s: float) -> float:
        duty = 0.0
        for out in self.outs:
            if out.t_s > t_s:
                break
            duty = out.duty
        return duty


def parse_log(path: Path) -> Log:
    outs: list[Out] = []
    pins: dict[str, list[tuple[float, int]]] = {}
    rx: list[float] = []
    tx: list[float] = []
    resets: list[tuple[float, str]] = []
    writes: list[tuple[float, int]] = []
    end = 0.0
    text = path.read_text() if path.exists() else ""
    for line in text.splitlines():
        f = line.split()
        if len(f) < 2 or not f[1].isdigit():
            continue
        t = int(f[1]) / F_CPU
        end = max(end, t)
        kind = f[0]
        if kind == "OUT" and len(f) == 6:
            outs.append(Out(t, int(f[2]), int(f[3]), f[4] == "1", int(f[5])))
        elif kind == "PIN" and len(f) == 4:
            pins.setdefault(f[2], []).append((t, int(f[3])))
        elif kind == "RX":
            rx.append(t)
        elif kind == "TX":
            tx.append(t)
        elif kind == "OCRW" and len(f) == 3:
            writes.append((t, int(f[2])))
        elif kind == "RESET":
            resets.append((t, f[2] if len(f) > 2 else "?"))
    return Log(outs, pins, rx, tx, resets, end, writes)


class SimHarness:
    """One pp_harness process: the real ELF in simavr with UART0 on a pty at `link`."""

    def __init__(self, workdir: Path, elf: Path = ELF_1Q, eeprom: Path | None = None,
                 link: Path | None = None, speed: float = 1.0, pwm_stream_fd: int | None = None) -> None:
        self.workdir = Path(workdir)
        self.elf = Path(elf)
        self.eeprom = eeprom if eeprom is not None else self.workdir / "eeprom.bin"
        self.link = link if link is not None else self.workdir / "tty"
        self.speed = speed
        self.pwm_stream_fd = pwm_stream_fd
        """Write end of a pipe for the twin's pin stream (--pwm-stream), or None."""
        self.proc: subprocess.Popen | None = None
        self._drainer: threading.Thread | None = None
        self.runs = 0
        self.log_path = self.workdir / "harness-0.log"

    def start(self) -> SimHarness:
        self.runs += 1
        self.log_path = self.workdir / f"harness-{self.runs}.log"
        cmd = [str(HARNESS), "--elf", str(self.elf), "--pty-link", str(self.link),
               "--log", str(self.log_path), "--eeprom", str(self.eeprom), "--speed", str(self.speed)]
        fds: tuple[int, ...] = ()
        if self.pwm_stream_fd is not None:
            cmd += ["--pwm-stream", f"/dev/fd/{self.pwm_stream_fd}"]
            fds = (self.pwm_stream_fd,)
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                                     pass_fds=fds)
        seen = []
        for line in self.proc.stdout:  # simavr prints "Loaded ..." lines first
            seen.append(line)
            if line.startswith("PTY") or len(seen) > 20:
                break
        if not seen or not seen[-1].startswith("PTY"):
            self.stop()
            raise RuntimeError(f"pp_harness did not start: {''.join(seen)!r}")
        # keep draining simavr's console output so the pipe never fills and blocks the simulation
        self._drainer = threading.Thread(target=self._drain, args=(self.proc.stdout,), daemon=True)
        self._drainer.start()
        return self

    @staticmethod
    def _drain(stream) -> None:
        try:
            for _ in stream:
                pass
        except (OSError, ValueError):
            pass

    def stop(self, kill: bool = False) -> None:
        """SIGTERM (EEPROM saved, link removed) or SIGKILL (like pulling the USB cable)."""
        proc, self.proc = self.proc, None
        if proc is None:
            return
        if proc.poll() is None:
            proc.send_signal(signal.SIGKILL if kill else signal.SIGTERM)
            try:
                proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        if self._drainer is not None:
            self._drainer.join(timeout=2)  # EOF once the process has exited
        if proc.stdout:
            proc.stdout.close()
        if kill and self.link.is_symlink():
            self.link.unlink()

    def restart(self) -> SimHarness:
        self.stop()
        return self.start()

    def reset_mcu(self) -> None:
        """Reset the AVR (as DTR does when a host opens the USB port); the pty stays."""
        if self.proc is not None:
            os.kill(self.proc.pid, signal.SIGUSR1)

    @property
    def running(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def log(self) -> Log:
        return parse_log(self.log_path)

    def wait_for(self, predicate: Callable[[Log], bool], timeout_s: float = 10.0, what: str = "") -> Log:
        """Poll the log until predicate(log) holds; the log is flushed every few ms of sim time."""
        deadline = time.monotonic() + timeout_s
        while True:
            log = self.log()
            if predicate(log):
                return log
            if time.monotonic() > deadline:
                raise TimeoutError(f"harness log: {what or predicate} not seen within {timeout_s} s")
            time.sleep(0.05)

    def wait_sim(self, seconds: float, timeout_s: float | None = None) -> Log:
        """Wait until `seconds` more of simulated time have passed."""
        start = self.log().end_s
        return self.wait_for(lambda lg: lg.end_s >= start + seconds, timeout_s or 5 + 4 * seconds,
                             f"{seconds} s of simulated time")

    def __enter__(self) -> SimHarness:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

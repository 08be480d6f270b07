"""The harness's pin stream (pp_harness --pwm-stream): the SSR pin's high time per PWM period,
the sync pin's edges, resets, on the firmware's simulated clock (CPU cycles at 16 MHz).

`PinIntegrator` turns it into the pin's duty on a fixed grid of firmware time (one cell =
`cell_cycles`, 1 ms by default), whatever the table rate: the high interval of each PWM period
(from BOTTOM, OCR + 1 counts long, as fast PWM drives it) is added to the cells it overlaps.
A cell is complete once the stream has told what happened up to its end.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

F_CPU_HZ = 16_000_000
CELL_CYCLES = 16_000
"""1 ms of firmware time: the plant's step on the firmware clock."""


@dataclass
class PinIntegrator:
    """Signed pin duty per cell (DIR high = reverse) and the sync pin's edges, from stream lines."""

    four_quadrant: bool = False
    cell_cycles: int = CELL_CYCLES
    known_cycle: int = 0
    """The stream has described the pins up to this cycle."""
    sync_edges: list[tuple[int, int]] = field(default_factory=lambda: [(0, 0)])
    resets: list[int] = field(default_factory=list)
    _high: dict[int, float] = field(default_factory=dict)
    _next_cell: int = 0

    def feed(self, line: str) -> None:
        parts = line.split()
        if not parts:
            return
        kind = parts[0]
        try:
            if kind == "W" and len(parts) == 5:
                start, cycles, high, direction = (int(p) for p in parts[1:])
                sign = -1.0 if (self.four_quadrant and direction) else 1.0
                self._add_high(start, start + high, sign)
                self.known_cycle = max(self.known_cycle, start + cycles)
            elif kind == "S" and len(parts) == 3:
                self.sync_edges.append((int(parts[1]), int(parts[2])))
            elif kind == "I" and len(parts) == 2:
                self.known_cycle = max(self.known_cycle, int(parts[1]))
            elif kind == "R" and len(parts) == 2:
                self.resets.append(int(parts[1]))
        except ValueError:
            return  # a line cut by a stopped harness

    def _add_high(self, begin: int, end: int, sign: float) -> None:
        cell = begin // self.cell_cycles
        while begin < end:
            cell_end = (cell + 1) * self.cell_cycles
            piece = min(end, cell_end) - begin
            self._high[cell] = self._high.get(cell, 0.0) + sign * piece
            begin += piece
            cell += 1

    def take_cells(self) -> tuple[int, np.ndarray]:
        """(index of the first cell, signed duty of every newly completed cell)."""
        first = self._next_cell
        last = self.known_cycle // self.cell_cycles
        if last <= first:
            return first, np.zeros(0)
        duty = np.array([self._high.pop(k, 0.0) for k in range(first, last)]) / self.cell_cycles
        self._next_cell = last
        return first, np.clip(duty, -1.0, 1.0)

    def sync_level(self, cycles: np.ndarray) -> np.ndarray:
        """The sync pin's level (0/1) at each cycle (the last edge at or before it)."""
        edges = np.array([c for c, _ in self.sync_edges], dtype=np.int64)
        levels = np.array([lv for _, lv in self.sync_edges], dtype=float)
        index = np.searchsorted(edges, np.asarray(cycles), side="right") - 1
        return levels[np.clip(index, 0, levels.size - 1)]

    def forget_sync_before(self, cycle: int) -> None:
        """Drop edges no sample will ask about again (keeps the level in force at `cycle`)."""
        keep = [k for k, (c, _) in enumerate(self.sync_edges) if c > cycle]
        first = max(0, (keep[0] if keep else len(self.sync_edges)) - 1)
        if first > 0:
            self.sync_edges = self.sync_edges[first:]

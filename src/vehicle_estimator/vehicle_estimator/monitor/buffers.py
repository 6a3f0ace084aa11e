"""Bounded histories for plotting and for the rules (ROS-free).

:class:`DecimatingBuffer` keeps a whole run in at most ``capacity`` rows: while there is room
every offered row is kept; when it is full, every second row is dropped and from then on only
every ``stride``-th offered row is kept (the stride doubles at each compaction). A 30-minute run
at 50 Hz (90 000 samples) ends with a stride of 64 and 700-1400 rows per series, so memory,
the data sent to a page and the page's drawing time stay bounded. Readers follow it with a
cursor: :meth:`DecimatingBuffer.since` returns only the rows added since the cursor, or all rows
with ``reset=True`` after a compaction.

:class:`TimeWindow` keeps the rows of the last ``window`` seconds of measurement time at full
rate (for the verdict, excitation and NIS), bounded by ``max_rows`` as well.
"""
from __future__ import annotations

import itertools
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

_ids = itertools.count(1)


@dataclass(frozen=True)
class Cursor:
    buffer: int = 0            # which buffer (a replaced buffer never matches)
    generation: int = -1
    count: int = 0


class DecimatingBuffer:
    def __init__(self, columns: Sequence[str], capacity: int = 2000) -> None:
        if capacity < 4 or capacity % 2:
            raise ValueError(f'capacity must be an even number >= 4, got {capacity}')
        self.columns = tuple(columns)
        self.capacity = int(capacity)
        self._data = np.empty((self.capacity, len(self.columns)))
        self.count = 0
        self.stride = 1
        self.generation = 0       # incremented at each compaction
        self.offered = 0          # rows offered since the start
        self.id = next(_ids)

    def append(self, row: Sequence[float]) -> bool:
        """Offer one row (in column order); returns whether it was kept."""
        k = self.offered
        self.offered += 1
        if k % self.stride:
            return False
        if self.count == self.capacity:
            half = self._data[0:self.capacity:2].copy()
            self._data[:half.shape[0]] = half
            self.count = half.shape[0]
            self.stride *= 2
            self.generation += 1
            if k % self.stride:
                return False
        self._data[self.count] = row
        self.count += 1
        return True

    def array(self) -> np.ndarray:
        return self._data[:self.count].copy()

    def columns_dict(self, rows: np.ndarray | None = None) -> dict[str, np.ndarray]:
        rows = self.array() if rows is None else rows
        return {c: rows[:, i].copy() for i, c in enumerate(self.columns)}

    def since(self, cursor: Cursor | None) -> tuple[np.ndarray, Cursor, bool]:
        """Rows added since ``cursor`` -> ``(rows, new cursor, reset)``; ``reset`` means the rows
        replace everything the reader had (first read, or the buffer was compacted)."""
        new = Cursor(self.id, self.generation, self.count)
        if cursor is None or cursor.buffer != self.id or cursor.generation != self.generation \
                or cursor.count > self.count:
            return self.array(), new, True
        return self._data[cursor.count:self.count].copy(), new, False

    def __len__(self) -> int:
        return self.count


class TimeWindow:
    """Rows ``(t, *values)`` of the last ``window`` seconds (by ``t``), at most ``max_rows``."""

    def __init__(self, window: float, max_rows: int = 20000) -> None:
        self.window = float(window)
        self._rows: deque[tuple[float, ...]] = deque(maxlen=max_rows)

    def append(self, t: float, *values: float) -> None:
        if self._rows and t < self._rows[-1][0]:
            self._rows.clear()        # time jumped back (a replay restarted, a bag looped): start over
        self._rows.append((t, *values))
        cutoff = t - self.window
        while self._rows and self._rows[0][0] < cutoff:
            self._rows.popleft()

    def arrays(self, width: int | None = None) -> np.ndarray:
        if not self._rows:
            return np.empty((0, width or 1))
        return np.array(self._rows, dtype=float)

    @property
    def last_time(self) -> float | None:
        return self._rows[-1][0] if self._rows else None

    def __len__(self) -> int:
        return len(self._rows)

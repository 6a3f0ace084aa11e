"""The smoother's stage of the replay (``replay --smooth``): between the filter and the table.

Each block of estimates is held until the streamed smoother (``filters.smoother.StreamSmoother``,
segment-wise with overlap) has released all its rows; it then goes on with the smoothed states,
parameters and their standard deviations, named as the forward ones with ``SUFFIX``. A new
segment of the timeline (a fresh filter) flushes the one before: the smoother's chain ends there.
Memory: the smoother's buffer (``window + lag`` steps) and the blocks waiting for it.
"""
from __future__ import annotations

import time
from collections import deque
from typing import Any

import numpy as np

from ..estimator import Estimator
from ..filters.smoother import StreamSmoother

SUFFIX = '_smooth'
LAG_S = 10.0               # default lag, s: each smoothed step has seen at least this much after it
WINDOW_LAGS = 4            # the buffer smoothed at once is this many lags long (plus the lag)


class SmoothStage:
    """``push`` (estimator, segment, block, the table's other arguments) -> the items now ready
    for the table, each (block, other arguments, smoothed columns); ``finish`` at the end."""

    def __init__(self, lag_s: float, T: float) -> None:
        self.lag = max(1, int(round(lag_s / T)))
        self.window = WINDOW_LAGS * self.lag
        self.segment: int | None = None
        self.est: Estimator | None = None
        self.smoother: StreamSmoother | None = None
        self.pending: deque[tuple[Any, tuple]] = deque()
        self.rows: list[tuple[np.ndarray, np.ndarray]] = []
        self.ready = 0
        self.seconds = 0.0         # spent smoothing (the replay's timing)

    def push(self, est: Estimator, segment: int, blk: Any, rest: tuple) -> list[tuple[Any, tuple, dict]]:
        out = self.finish() if segment != self.segment else []
        if self.smoother is None:
            self.segment, self.est, self.smoother = segment, est, StreamSmoother(self.lag, self.window)
        self.pending.append((blk, rest))
        t0 = time.perf_counter()
        self._take(self.smoother.push(blk.chi, blk.covariance, blk.prior))
        out += self._release()
        self.seconds += time.perf_counter() - t0
        return out

    def finish(self) -> list[tuple[Any, tuple, dict]]:
        """Every block still held, the segment's smoother run to its end."""
        if self.smoother is None:
            return []
        t0 = time.perf_counter()
        self._take(self.smoother.finish())
        out = self._release()
        self.smoother, self.segment = None, None
        self.seconds += time.perf_counter() - t0
        return out

    def _take(self, rows: tuple[np.ndarray, np.ndarray]) -> None:
        if len(rows[0]):
            self.rows.append(rows)
            self.ready += len(rows[0])

    def _release(self) -> list[tuple[Any, tuple, dict]]:
        out = []
        while self.pending and len(self.pending[0][0].nis) <= self.ready:
            blk, rest = self.pending.popleft()
            K = len(blk.nis)
            chi, P = np.concatenate([r[0] for r in self.rows]), np.concatenate([r[1] for r in self.rows])
            self.rows = [(chi[K:], P[K:])] if len(chi) > K else []
            self.ready -= K
            out.append((blk, rest, self._columns(chi[:K], P[:K])))
        return out

    def _columns(self, chi: np.ndarray, P: np.ndarray) -> dict[str, np.ndarray]:
        states, state_std, params, param_std = self.est.named(chi, P)
        cols = {f'{k}{SUFFIX}': v for k, v in (states | params).items()}
        cols |= {f'{k}{SUFFIX}_std': v for k, v in (state_std | param_std).items()}
        return cols

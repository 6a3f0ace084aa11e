"""The smoother's stage of the replay (``replay --smooth``): between the filter and the table.

Each block of estimates is held until the streamed smoother (``filters.smoother.StreamSmoother``,
segment-wise with overlap) has released all its rows; it then goes on with the smoothed states,
parameters, their standard deviations and covariances (``Smoothed``: the table's columns, named as
the forward ones with ``SUFFIX``, and the estimates bag's smoothed topics). A new
segment of the timeline (a fresh filter) flushes the one before: the smoother's chain ends there.
Memory: the smoother's buffer (``window + lag`` steps) and the blocks waiting for it.
"""
from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..estimator import Estimator
from ..filters.smoother import StreamSmoother

SUFFIX = '_smooth'
LAG_S = 10.0               # default lag, s: each smoothed step has seen at least this much after it
WINDOW_LAGS = 4            # the buffer smoothed at once is this many lags long (plus the lag)


@dataclass(frozen=True)
class Smoothed:
    """The smoother's estimates of a block's N steps, by name as the filter's (``Estimator.named``)."""

    states: dict[str, np.ndarray]          # (N,) each, with the sideslips
    state_std: dict[str, np.ndarray]
    parameters: dict[str, np.ndarray]      # the adapted ones
    parameter_std: dict[str, np.ndarray]
    covariance: np.ndarray                 # (N, n, n) P_k^s

    def columns(self) -> dict[str, np.ndarray]:
        """The table's columns: ``<name>_smooth`` and ``<name>_smooth_std``."""
        cols = {f'{k}{SUFFIX}': v for k, v in (self.states | self.parameters).items()}
        cols |= {f'{k}{SUFFIX}_std': v for k, v in (self.state_std | self.parameter_std).items()}
        return cols


class SmoothStage:
    """``push`` (estimator, segment, block, the table's other arguments) -> the items now ready
    for the sinks, each (block, other arguments, ``Smoothed``); ``finish`` at the end."""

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

    def push(self, est: Estimator, segment: int, blk: Any, rest: tuple) -> list[tuple[Any, tuple, Smoothed]]:
        out = self.finish() if segment != self.segment else []
        if self.smoother is None:
            self.segment, self.est, self.smoother = segment, est, StreamSmoother(self.lag, self.window)
        self.pending.append((blk, rest))
        t0 = time.perf_counter()
        self._take(self.smoother.push(blk.chi, blk.covariance, blk.prior))
        out += self._release()
        self.seconds += time.perf_counter() - t0
        return out

    def finish(self) -> list[tuple[Any, tuple, Smoothed]]:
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

    def _release(self) -> list[tuple[Any, tuple, Smoothed]]:
        out = []
        while self.pending and len(self.pending[0][0].nis) <= self.ready:
            blk, rest = self.pending.popleft()
            K = len(blk.nis)
            chi, P = np.concatenate([r[0] for r in self.rows]), np.concatenate([r[1] for r in self.rows])
            self.rows = [(chi[K:], P[K:])] if len(chi) > K else []
            self.ready -= K
            out.append((blk, rest, Smoothed(*self.est.named(chi[:K], P[:K]), P[:K])))
        return out

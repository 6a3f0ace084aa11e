"""The progress of a fleet run on stderr: logs done, skipped (complete from an earlier run),
failed, running, and the time left, estimated from the logs replayed so far."""
from __future__ import annotations

import time
from collections.abc import Callable

#: at most one line per this many seconds, besides the last
INTERVAL_S = 1.0


class Progress:
    def __init__(self, total: int, say: Callable[[str], None], clock: Callable[[], float] = time.monotonic) -> None:
        self.total, self.say, self.clock = total, say, clock
        self.t0 = clock()
        self.counts = {'done': 0, 'skipped': 0, 'failed': 0}
        self.shown = -INTERVAL_S

    @property
    def finished(self) -> int:
        return sum(self.counts.values())

    def eta(self) -> float | None:
        """Seconds left: the mean time of a replayed log so far times the logs left (skipped ones
        cost next to nothing and are not counted)."""
        worked = self.counts['done'] + self.counts['failed']
        if not worked:
            return None
        return (self.clock() - self.t0) / worked * (self.total - self.finished)

    def line(self, running: int) -> str:
        c, eta = self.counts, self.eta()
        left = '?' if eta is None else f'{eta:.0f} s'
        return (f'fleet: {self.finished}/{self.total} logs ({c["done"]} done, {c["skipped"]} skipped, '
                f'{c["failed"]} failed), {running} running, {self.clock() - self.t0:.0f} s, ETA {left}')

    def update(self, status: str, running: int) -> None:
        self.counts[status] += 1
        now = self.clock()
        if self.finished == self.total or now - self.shown >= INTERVAL_S:
            self.shown = now
            self.say(self.line(running))

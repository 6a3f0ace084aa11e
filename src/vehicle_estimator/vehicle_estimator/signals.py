"""SIGINT and SIGTERM for the command-line tools: the run stops, its partial outputs are removed,
and the exit status says which signal it was (128 + its number: 130, 143).

A signal that arrives inside compiled code (numba, numpy, matplotlib's C parts) can surface as
a ``SystemError`` or be swallowed by a library's ``except Exception``; the signal is therefore
also recorded, and a library call that is about to make its outputs final asks ``check()``
first. Outside ``interruptible()`` (the library used from Python) ``check()`` does nothing.
"""
from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager

_pending: list[int] = []      # the signals received inside interruptible()


class Interrupted(KeyboardInterrupt):
    """A SIGINT or SIGTERM stopped the run; ``status`` is the exit status it calls for."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum

    @property
    def status(self) -> int:
        return 128 + self.signum


def _handler(signum: int, _frame: object) -> None:
    _pending.append(signum)
    raise Interrupted(signum)


@contextmanager
def interruptible() -> Iterator[None]:
    """SIGINT and SIGTERM raise ``Interrupted`` in the main thread while inside."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {s: signal.signal(s, _handler) for s in (signal.SIGINT, signal.SIGTERM)}
    _pending.clear()
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        _pending.clear()


def received() -> int | None:
    """The first signal received inside ``interruptible()``, or None."""
    return _pending[0] if _pending else None


def check() -> None:
    """Raise ``Interrupted`` if a signal arrived, even one a library swallowed."""
    if _pending:
        raise Interrupted(_pending[0])

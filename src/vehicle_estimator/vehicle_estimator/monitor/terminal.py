"""Terminal view of a :class:`~.model.Monitor`: a live rich table on a terminal (works over SSH),
plain lines when the output is not a TTY (a pipe, a log file, CI)."""
from __future__ import annotations

import math
import sys
import threading
import time
from typing import IO

from .model import Monitor, Snapshot
from .rules import NOT_EXCITED, SETTLED

VERDICT_STYLE = {SETTLED: 'bold green', 'settling': 'yellow', NOT_EXCITED: 'magenta'}
HEALTH_STYLE = {'OK': 'green', 'WARN': 'yellow', 'ERROR': 'bold red', 'STALE': 'red', 'unknown': 'dim'}


def fmt(x: float, digits: int = 4) -> str:
    """``x`` with ``digits`` significant digits ('-' for NaN)."""
    if x is None or not math.isfinite(x):
        return '-' if x is None or math.isnan(x) else ('inf' if x > 0 else '-inf')
    if x == 0:
        return '0'
    mag = math.floor(math.log10(abs(x)))
    if -3 <= mag < 6:
        return f'{x:.{max(digits - 1 - mag, 0)}f}'
    return f'{x:.{digits - 1}e}'


def fmt_signed(x: float, digits: int = 3) -> str:
    s = fmt(x, digits)
    return s if s.startswith('-') or not math.isfinite(x) else '+' + s


def _nis_text(s: Snapshot) -> str:
    n = s.nis
    if not n.samples:
        return 'NIS -'
    where = {True: 'inside', False: 'OUTSIDE', None: '?'}[n.inside]
    return (f'mean NIS {n.mean:.2f} (dof {n.dof:.1f}; {100 * n.probability:.0f} % band {n.lower:.2f}-{n.upper:.2f}, '
            f'{n.samples} updates) {where}')


def _silent_text(s: Snapshot) -> str:
    if not s.silent:
        return 'none'
    return ', '.join(f'{t} ({"never heard" if math.isinf(a) else f"{a:.1f} s"})' for t, a in sorted(s.silent.items()))


def run_state_text(s: Snapshot) -> str:
    """``run ended (no data for 12.3 s)``, ``running`` or ``waiting for data``."""
    if s.run_ended:
        return f'run ended (no data for {s.ended:.1f} s)'
    return 'running' if s.has_data else 'waiting for data'


def status_lines(s: Snapshot, window: float) -> list[str]:
    """The non-parameter part of the view, as plain text lines. Once the run ended (every data
    topic silent), the first line says so, and health and timeouts are those of the diagnostics
    received while data flowed (a node whose inputs stopped reports them stale: not news)."""
    rate = f'{s.rate:.1f} Hz' if math.isfinite(s.rate) else '-'
    adapt = {True: 'on', False: 'OFF', None: '?'}[s.adapting]
    if s.run_ended:
        return [f'{run_state_text(s)}; filter health while running {s.health_running}; last update rate {rate} '
                f'(measurement time); adaptation {adapt}',
                _nis_text(s),
                f'excitation over the last {window:g} s: {s.excitation.describe()}',
                f'sensors timing out while running: {", ".join(s.timeouts_running) or "none"}']
    lines = [f'filter health {s.health}; update rate {rate} (measurement time), {s.rate_wall:.1f} msg/s received; '
             f'adaptation {adapt}',
             _nis_text(s),
             f'excitation over {window:g} s: {s.excitation.describe()}',
             f'sensors timing out: {", ".join(s.timeouts) if s.timeouts else "none"}; silent topics: {_silent_text(s)}']
    for d in s.diagnostics:
        if d.level:
            lines.append(f'diagnostics {d.level_name}: {d.name}: {d.message}')
    return lines


def parameter_line(s: Snapshot, row, window: float) -> str:
    v = row.verdict
    extra = f' (last excited: {row.last_excited})' if v.status == NOT_EXCITED and row.last_excited else ''
    truth = f' truth {fmt(row.truth)}' if math.isfinite(row.truth) else ''
    return (f't={s.t:8.2f} s  {row.name:<8} {fmt(row.value):>9} +-{fmt(2 * row.std, 3):>8} (2 sigma)  '
            f'change/{window:g}s {fmt_signed(row.change):>9}{truth}  {v.status}{extra}: {v.reason}')


def lines(s: Snapshot, window: float) -> list[str]:
    """One update of the line output: a line per parameter, then the status lines."""
    if not s.has_data:
        return [f'waiting for estimator messages ... silent topics: {_silent_text(s)}']
    out = [parameter_line(s, row, window) for row in s.parameters]
    out += [f't={s.t:8.2f} s  {line}' for line in status_lines(s, window)]
    return out


def renderable(s: Snapshot, window: float):
    """The rich view of one snapshot."""
    from rich.console import Group
    from rich.panel import Panel
    from rich.table import Table
    from rich.text import Text

    table = Table(title=f'parameter adaptation  t = {s.t:.2f} s', title_justify='left', expand=False,
                  header_style='bold')
    for col, just in (('parameter', 'left'), ('value', 'right'), ('+-2 sigma', 'right'),
                      (f'change {window:g} s', 'right'), ('truth', 'right'), ('verdict', 'left'), ('why', 'left')):
        table.add_column(col, justify=just, no_wrap=col != 'why', overflow='fold')
    for row in s.parameters:
        v = row.verdict
        status = Text(v.status, style=VERDICT_STYLE.get(v.status, ''))
        if v.status == NOT_EXCITED and row.last_excited:
            status.append(f' (was {row.last_excited})', style='dim')
        table.add_row(row.name, fmt(row.value), fmt(2 * row.std, 3), fmt_signed(row.change),
                      fmt(row.truth), status, Text(v.reason, style='dim'))
    if not s.parameters:
        table.add_row('-', '-', '-', '-', '-', Text('waiting for /estimator/parameters', style='dim'), '')
    body = status_lines(s, window)
    if s.run_ended:
        health = Text(body[0], style='bold')
    else:
        health = Text('filter health ')
        health.append(s.health, style=HEALTH_STYLE.get(s.health, ''))
        health.append(body[0][len(f'filter health {s.health}'):])
    nis = Text(body[1], style='red' if s.nis.inside is False else '')
    rest = [Text(b, style='yellow' if ('OUTSIDE' in b or 'WARN' in b or 'ERROR' in b) else '') for b in body[2:]]
    if (s.silent or s.timeouts) and not s.run_ended:
        rest[1].stylize('yellow')
    return Group(table, Panel(Group(health, nis, *rest), title='filter', title_align='left', expand=False))


class TerminalView:
    """Redraws the monitor's state: live on a TTY, as lines every ``interval`` seconds otherwise."""

    def __init__(self, monitor: Monitor, stream: IO[str] | None = None, interval: float = 2.0,
                 refresh: float = 4.0, force_terminal: bool | None = None) -> None:
        from rich.console import Console
        self.monitor = monitor
        self.stream = stream or sys.stdout
        self.console = Console(file=self.stream, force_terminal=force_terminal, highlight=False)
        self.interval = interval
        self.refresh = refresh
        self.window = monitor.settings.rule.window

    @property
    def live(self) -> bool:
        return self.console.is_terminal

    def _snapshot(self) -> Snapshot:
        return self.monitor.snapshot()

    def print_lines(self) -> None:
        for line in lines(self._snapshot(), self.window):
            self.stream.write(line + '\n')
        self.stream.flush()

    def run(self, stop: threading.Event, duration: float | None = None) -> None:
        """Until ``stop`` is set or ``duration`` seconds (wall time) have passed."""
        end = time.monotonic() + duration if duration else math.inf
        if self.live:
            from rich.live import Live
            with Live(renderable(self._snapshot(), self.window), console=self.console,
                      refresh_per_second=self.refresh, transient=False) as live:
                while not stop.is_set() and time.monotonic() < end:
                    stop.wait(min(1.0 / self.refresh, max(end - time.monotonic(), 0)))
                    live.update(renderable(self._snapshot(), self.window))
            return
        while not stop.is_set() and time.monotonic() < end:
            stop.wait(min(self.interval, max(end - time.monotonic(), 0)))
            self.print_lines()

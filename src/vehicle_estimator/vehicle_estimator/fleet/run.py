"""``fleet replay``: every log of a fleet through the single-log replay on the engine, into one
Parquet dataset (:mod:`.dataset`), then the per-vehicle parameter histories and the report."""
from __future__ import annotations

import os
import shutil
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from . import dataset as dsl
from .engine import cluster, run_tasks
from .manifest import LogSpec
from .tasks import STAGE_PREFIX, replay_log

#: verdicts of a log whose outputs are missing or cut short (the CLI exits with status 3)
BAD = ('failed', 'damaged')


@dataclass
class FleetRun:
    out: Path
    rows: list[dict[str, Any]]                  # the summary rows of this run's logs, by vehicle and log
    paths: dict[str, Path] = field(default_factory=dict)

    @property
    def bad(self) -> list[dict[str, Any]]:
        return [r for r in self.rows if r['verdict'] in BAD]


def replay_fleet(specs: list[LogSpec], out: str | os.PathLike, workers: int = 2, scheduler: str | None = None,
                 progress: Callable[[str], None] | None = None, report: bool = True) -> FleetRun:
    """Replay ``specs`` into the dataset under ``out`` (logs complete there with the same inputs
    are skipped); ``scheduler``: a Dask scheduler's address, else a local cluster of ``workers``."""
    out = Path(out).absolute()
    out.mkdir(parents=True, exist_ok=True)
    for p in out.glob(STAGE_PREFIX + '*'):          # left by a killed run
        shutil.rmtree(p, ignore_errors=True)
    say = progress or (lambda _msg: None)
    with cluster(scheduler, workers, tuple(sorted({s.config for s in specs}))) as client:
        rows = run_tasks(client, replay_log, specs, (str(out),), say)
    paths = {'parameters': write_parameters(out, rows)}
    if report:
        from .report import write_report
        paths.update(write_report(out, rows))
    return FleetRun(out, rows, paths)


def parameter_rows(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The parameter history rows of summary rows: per vehicle, logs by start time, then id."""
    def order(r: dict[str, Any]) -> tuple:
        return (r['vehicle'], r.get('start_ns') is None, r.get('start_ns') or 0, r['log'])
    out = []
    for r in sorted(rows, key=order):
        std = r.get('parameters_std') or {}
        for p, v in (r.get('parameters') or {}).items():
            out.append({'vehicle': r['vehicle'], 'log': r['log'], 'start_ns': r.get('start_ns'), 'parameter': p,
                        'value': v, 'std': std.get(p), 'verdict': r['verdict']})
    return out


def write_parameters(out: Path, rows: list[dict[str, Any]]) -> Path:
    """``parameters/vehicle=<id>/part-0.parquet`` of every vehicle of ``rows``, from the summary
    table (so the logs of earlier runs in the dataset count too)."""
    summary = dsl.read_table(out, dsl.SUMMARY)
    known = dsl.summary_rows(summary.select(['vehicle', 'log', 'start_ns', 'parameters', 'parameters_std',
                                                   'verdict']))
    for vehicle in sorted({r['vehicle'] for r in rows}):
        hist = parameter_rows([r for r in known if r['vehicle'] == vehicle])
        d = dsl.vehicle_dir(out, dsl.PARAMETERS, vehicle)
        d.mkdir(parents=True, exist_ok=True)
        dsl.write_rows(d / dsl.PART, hist, dsl.parameter_schema(), ('vehicle',))
    return out / dsl.PARAMETERS

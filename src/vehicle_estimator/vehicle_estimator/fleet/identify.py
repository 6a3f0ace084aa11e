"""``fleet identify``: Q, R, S of each vehicle pooled over all of its logs, with the spread of the
per-log matrices.

Each log is identified on a worker with the single-bag tool (``bags.identify.run`` with the
log's configuration and mapping); its residuals come back. A vehicle whose logs all carry ground
truth gets its matrices from the pooled residuals of all of them (``Residuals.pool``, then
``identification.identify``: what ``vehicle-estimator identify`` gives for the same bags); logs
without ground truth are identified together by the log-only design (``bags/log_design.py``) in
one task per vehicle. A log that cannot be identified is reported with its error; the vehicle is
pooled over the others.
"""
from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from . import dataset as dsl
from .engine import cluster, run_tasks
from .manifest import LogSpec
from .tasks import INPUT_ERRORS

NOISE_DIR = 'noise'          # <out>/noise/<vehicle>.yaml, the file the EKF node loads
SPREAD = 'noise_spread'      # <out>/noise_spread/vehicle=<id>/part-0.parquet: per-log diagonal entries


@dataclass
class VehicleNoise:
    vehicle: str
    noise: Any | None                 # NoiseMatrices pooled over the vehicle's logs, None if none could be
    logs: list[dict[str, Any]]        # per log: noise (or error), warnings
    error: str | None = None

    def spread(self) -> list[dict[str, Any]]:
        """Per diagonal entry of Q and R: the pooled value and the per-log minimum, median and
        maximum (relative spread (max - min) / pooled)."""
        ok = [r['noise'] for r in self.logs if r.get('noise') is not None]
        if self.noise is None or not ok:
            return []
        out = []
        for matrix, names in (('Q', self.noise.state_names), ('R', self.noise.sensor_names)):
            pooled = np.diag(getattr(self.noise, matrix))
            per_log = np.array([np.diag(getattr(n, matrix)) for n in ok])
            for i, name in enumerate(names):
                v = per_log[:, i]
                out.append({'matrix': matrix, 'name': name, 'pooled': float(pooled[i]), 'min': float(v.min()),
                            'median': float(np.median(v)), 'max': float(v.max()),
                            'relative_spread': float((v.max() - v.min()) / pooled[i]) if pooled[i] else None})
        return out


def identify_log(spec: LogSpec, parameters: tuple[str, ...]) -> dict[str, Any]:
    """One log through ``bags.identify.run``: its matrices and, with ground truth, residuals."""
    from .. import config as cfgmod
    from ..bags.identify import run as identify_bags
    from ..bags import mapping as mp
    row: dict[str, Any] = {'vehicle': spec.vehicle, 'log': spec.log, 'path': spec.path, 'status': 'done'}
    try:
        res = identify_bags([spec.path], parameters, config=cfgmod.load(spec.config),
                      mapping=mp.load(spec.mapping) if spec.mapping else None)
    except INPUT_ERRORS as exc:
        return {**row, 'status': 'failed', 'error': f'{type(exc).__name__}: {" ".join(str(exc).split())}'}
    truth = all(b.has_truth for b in res.bags)
    return {**row, 'noise': res.noise, 'residuals': res.residuals if truth else None, 'warnings': res.warnings,
            'error': None}


def identify_vehicle_logs(specs: list[LogSpec], parameters: tuple[str, ...]) -> Any:
    """The log-only design over all ``specs`` of one vehicle (logs without ground truth)."""
    from .. import config as cfgmod
    from ..bags.identify import run as identify_bags
    from ..bags import mapping as mp
    s = specs[0]
    return identify_bags([x.path for x in specs], parameters, config=cfgmod.load(s.config),
                   mapping=mp.load(s.mapping) if s.mapping else None).noise


def identify_fleet(specs: list[LogSpec], out: str | os.PathLike, parameters: Sequence[str] = (), workers: int = 2,
                   scheduler: str | None = None, progress: Callable[[str], None] | None = None) -> list[VehicleNoise]:
    """Per vehicle of ``specs``: pooled matrices (``out/noise/<vehicle>.yaml``) and the per-log
    spread (``out/noise_spread``)."""
    out = Path(out).absolute()
    say = progress or (lambda _msg: None)
    params = tuple(parameters)
    with cluster(scheduler, workers) as client:
        rows = run_tasks(client, identify_log, specs, (params,), say)
        results = []
        for vehicle in sorted({s.vehicle for s in specs}):
            logs = [r for r in rows if r['vehicle'] == vehicle]
            results.append(_pool(client, vehicle, logs, [s for s in specs if s.vehicle == vehicle], params))
    for v in results:
        _write(out, v)
    return results


def _pool(client: Any, vehicle: str, logs: list[dict[str, Any]], specs: list[LogSpec],
          params: tuple[str, ...]) -> VehicleNoise:
    from ..identification import Residuals, identify
    ok = [r for r in logs if r.get('noise') is not None]
    if not ok:
        return VehicleNoise(vehicle, None, logs, 'no log of the vehicle could be identified')
    if all(r['residuals'] is not None for r in ok):
        meta = {**ok[0]['noise'].meta, 'source': 'fleet identify', 'vehicle': vehicle,
                'bags': [Path(r['path']).name for r in ok]}
        return VehicleNoise(vehicle, identify(Residuals.pool([r['residuals'] for r in ok]), meta=meta), logs)
    good = [s for s in specs if any(r['log'] == s.log for r in ok)]
    try:
        return VehicleNoise(vehicle, client.submit(identify_vehicle_logs, good, params).result(), logs)
    except INPUT_ERRORS as exc:
        return VehicleNoise(vehicle, None, logs, f'{type(exc).__name__}: {exc}')


def _write(out: Path, v: VehicleNoise) -> None:
    import pyarrow as pa
    if v.noise is not None:
        (out / NOISE_DIR).mkdir(parents=True, exist_ok=True)
        v.noise.save(out / NOISE_DIR / f'{v.vehicle}.yaml')
    rows = []
    for r in v.logs:
        n = r.get('noise')
        for matrix, names in ((('Q', n.state_names), ('R', n.sensor_names)) if n is not None else ()):
            rows += [{'vehicle': v.vehicle, 'log': r['log'], 'matrix': matrix, 'name': name, 'value': float(x),
                      'error': None} for name, x in zip(names, np.diag(getattr(n, matrix)))]
        if n is None:
            rows.append({'vehicle': v.vehicle, 'log': r['log'], 'matrix': None, 'name': None, 'value': None,
                         'error': r.get('error')})
    d = dsl.vehicle_dir(out, SPREAD, v.vehicle)
    d.mkdir(parents=True, exist_ok=True)
    dsl.write_rows(d / dsl.PART, rows, pa.schema([
        ('vehicle', pa.string()), ('log', pa.string()), ('matrix', pa.string()), ('name', pa.string()),
        ('value', pa.float64()), ('error', pa.string())]), ('vehicle',))


def format_report(results: list[VehicleNoise]) -> str:
    lines = []
    for v in results:
        n_ok = sum(r.get('noise') is not None for r in v.logs)
        lines.append(f'vehicle {v.vehicle}: {n_ok} of {len(v.logs)} logs identified'
                     + (f'; {v.error}' if v.error else ''))
        lines += [f'  log {r["log"]}: {r["error"]}' for r in v.logs if r.get('error')]
        for e in v.spread():
            rel = '' if e['relative_spread'] is None else f'  spread {100 * e["relative_spread"]:.0f} %'
            lines.append(f'  {e["matrix"]}[{e["name"]:>16s}] pooled {e["pooled"]:.4g}  per log {e["min"]:.4g} .. '
                         f'{e["median"]:.4g} .. {e["max"]:.4g}{rel}')
    return '\n'.join(lines)

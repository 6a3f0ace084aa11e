"""The logs of a fleet run: a manifest (CSV or YAML) or paths and globs, each log with its vehicle,
configuration, mapping and noise file.

A manifest's rows name ``path``, ``vehicle``, ``config`` and optionally ``mapping`` and ``noise``
(CSV: a header line with these names; YAML: a list of mappings, or one under ``logs:``); paths
are relative to the manifest's folder; a cell left empty takes the command line's value. Without
a manifest every path or glob is a log of ``--vehicle`` (default: the name of the folder that
holds the bag). Paths are made absolute (the workers of a cluster see the same shared
folders, docs/fleet.md). A log's id is the name of its bag folder (or file, without ``.mcap``); vehicle
and log ids are folder names of the dataset (``vehicle=<id>/log=<id>``), so they are limited to
letters, digits and ``._-``.
"""
from __future__ import annotations

import csv
import glob
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from .errors import ManifestError

COLUMNS = ('path', 'vehicle', 'config', 'mapping', 'noise')
REQUIRED = ('path', 'vehicle', 'config')
ID = re.compile(r'^[A-Za-z0-9][A-Za-z0-9._-]*$')


@dataclass(frozen=True)
class LogSpec:
    """One log of the fleet and how it is replayed."""

    path: str
    vehicle: str
    config: str
    mapping: str | None = None
    noise: str | None = None

    @property
    def log(self) -> str:
        name = Path(self.path).name
        return name[:-len('.mcap')] if name.endswith('.mcap') else name


def load(inputs: list[str], manifest: str | None = None, config: str | None = None, mapping: str | None = None,
         noise: str | None = None, vehicle: str | None = None) -> list[LogSpec]:
    """The logs of ``manifest`` and of ``inputs`` (paths or globs), checked; sorted by vehicle and log."""
    defaults = {'config': config, 'mapping': mapping, 'noise': noise, 'vehicle': vehicle}
    rows = _manifest_rows(Path(manifest)) if manifest else []
    for pattern in inputs:
        found = sorted(glob.glob(pattern, recursive=True)) if glob.has_magic(pattern) else [pattern]
        if not found:
            raise ManifestError(f'{pattern}: no log matches')
        rows += [{'path': p} for p in found]
    if not rows:
        raise ManifestError('no logs given: name bags, globs or --manifest FILE')
    specs = [_spec(r, defaults, i) for i, r in enumerate(rows)]
    return _checked(specs)


def _manifest_rows(path: Path) -> list[dict[str, Any]]:
    try:
        text = path.read_text()
    except OSError as exc:
        raise ManifestError(f'manifest {path}: {exc.strerror or exc}') from None
    if path.suffix.lower() == '.csv':
        rows = [dict(r) for r in csv.DictReader(text.splitlines())]
        unknown = sorted(set(rows[0]) - set(COLUMNS)) if rows else []
    else:
        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise ManifestError(f'manifest {path}: not YAML: {exc}') from None
        rows = data.get('logs') if isinstance(data, dict) else data
        if not isinstance(rows, list) or not all(isinstance(r, dict) for r in rows):
            raise ManifestError(f'manifest {path}: expected a list of logs (path, vehicle, config, mapping, noise)')
        unknown = sorted({k for r in rows for k in r} - set(COLUMNS))
    if unknown:
        raise ManifestError(f'manifest {path}: unknown column(s) {unknown}; valid: {", ".join(COLUMNS)}')
    base = path.parent
    for r in rows:
        for k in ('path', 'config', 'mapping', 'noise'):
            if r.get(k):
                r[k] = str(base / str(r[k]).strip())
    return rows


def _spec(row: dict[str, Any], defaults: dict[str, str | None], i: int) -> LogSpec:
    vals = {k: (str(row[k]).strip() if row.get(k) not in (None, '') else defaults.get(k)) for k in COLUMNS}
    if not vals['vehicle'] and vals['path']:
        vals['vehicle'] = Path(vals['path']).resolve().parent.name
    missing = [k for k in REQUIRED if not vals[k]]
    if missing:
        raise ManifestError(f'log {i + 1} ({vals["path"] or "?"}): no {", ".join(missing)} (a manifest column or '
                            f'--{missing[0]})')
    from ..config import resolve_path
    vals['config'] = str(resolve_path(vals['config']).absolute())
    for k in ('path', 'mapping', 'noise'):          # absolute: the workers may run elsewhere
        vals[k] = str(Path(vals[k]).absolute()) if vals[k] else None
    return LogSpec(**vals)


def _checked(specs: list[LogSpec]) -> list[LogSpec]:
    seen: dict[tuple[str, str], str] = {}
    for s in specs:
        for what, value in (('vehicle', s.vehicle), ('log', s.log)):
            if not ID.match(value):
                raise ManifestError(f'{s.path}: {what} id {value!r} is not a folder name (letters, digits, ._-)')
        key = (s.vehicle, s.log)
        if key in seen:
            raise ManifestError(f'vehicle {s.vehicle}: two logs with the id {s.log} ({seen[key]}, {s.path}); '
                                f'rename one bag folder')
        seen[key] = s.path
    return sorted(specs, key=lambda s: (s.vehicle, s.log))

"""Learned parameters on disk: saved atomically, loaded to start a node or a replay from them.

The file is YAML: ``{format, saved_at, parameters: {name: {value, std}}}``. Writing goes to a
temporary file in the same folder, is flushed to disk, then renamed over the old file, so a crash
at any moment leaves either the old or the new file, never a partial one.
"""
from __future__ import annotations

import math
import os
import tempfile
import time
from collections.abc import Mapping
from pathlib import Path

import yaml

from .errors import ConfigError
from .model import PARAM_NAMES

FORMAT = 'vehicle_estimator/learned_parameters'


def save_parameters(path: str | os.PathLike, values: Mapping[str, float],
                    std: Mapping[str, float] | None = None) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    data = {'format': FORMAT, 'saved_at': time.strftime('%Y-%m-%dT%H:%M:%S%z'),
            'parameters': {k: {'value': float(v), 'std': float((std or {}).get(k, math.nan))}
                           for k, v in values.items()}}
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix='.tmp')
    try:
        with os.fdopen(fd, 'w') as fh:
            yaml.safe_dump(data, fh, sort_keys=False)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def load_parameters(path: str | os.PathLike) -> dict[str, float]:
    """Parameter values by name; clear errors for a missing, malformed or foreign file."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f'learned-parameter file {str(path)!r} does not exist')
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise ConfigError(f'{path}: not valid YAML ({exc})') from None
    if not isinstance(data, dict) or data.get('format') != FORMAT:
        raise ConfigError(f'{path}: not a learned-parameter file (expected format {FORMAT!r})')
    params = data.get('parameters')
    if not isinstance(params, dict):
        raise ConfigError(f'{path}: key parameters must be a mapping of name to value/std')
    out = {}
    for name, entry in params.items():
        if name not in PARAM_NAMES:
            raise ConfigError(f'{path}: unknown parameter {name!r}; valid names: {", ".join(PARAM_NAMES)}')
        value = entry.get('value') if isinstance(entry, dict) else None
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ConfigError(f'{path}: parameters.{name}.value must be a finite number, got {value!r}')
        out[name] = float(value)
    return out

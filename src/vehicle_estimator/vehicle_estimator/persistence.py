"""Learned parameters on disk: saved atomically, loaded to start a node or a replay from them.

The file is YAML: ``{format, saved_at, parameters: {name: {value, std}}}``, written atomically
(``yamlio.write_atomic``): a crash at any moment leaves the old or the new file.
"""
from __future__ import annotations

import math
import os
import time
from collections.abc import Mapping
from pathlib import Path

from .errors import ConfigError
from .model import PARAM_NAMES
from .model.parameters import valid_names_hint
from .yamlio import as_finite, brief, label, read_yaml, write_atomic

FORMAT = 'vehicle_estimator/learned_parameters'


def save_parameters(path: str | os.PathLike, values: Mapping[str, float],
                    std: Mapping[str, float] | None = None) -> Path:
    data = {'format': FORMAT, 'saved_at': time.strftime('%Y-%m-%dT%H:%M:%S%z'),
            'parameters': {k: {'value': float(v), 'std': float((std or {}).get(k, math.nan))}
                           for k, v in values.items()}}
    return write_atomic(path, data)


def load_parameters(path: str | os.PathLike) -> dict[str, float]:
    """Parameter values by name; clear errors for a missing, malformed or foreign file, and for
    a value that is not a finite number (the node clips the values to the configured bounds)."""
    data = read_yaml(path, 'learned-parameter file', ConfigError)
    if not isinstance(data, dict) or data.get('format') != FORMAT:
        raise ConfigError(f'{path}: not a learned-parameter file (expected format {FORMAT!r})')
    params = data.get('parameters')
    if not isinstance(params, dict):
        raise ConfigError(f'{path}: key parameters must be a mapping of name to value/std')
    out = {}
    for name, entry in params.items():
        if name not in PARAM_NAMES:
            raise ConfigError(f'{path}: unknown parameter {brief(name)}; {valid_names_hint(name)}')
        value = entry.get('value') if isinstance(entry, dict) else None
        x = as_finite(value)
        if not math.isfinite(x):
            raise ConfigError(f'{path}: parameters.{label(name)}.value must be a finite number, got {brief(value)}')
        out[name] = x
    return out

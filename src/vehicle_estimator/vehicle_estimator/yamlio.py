"""Reading and writing the project's YAML files: one place for the error messages and for the
atomic write (temporary file in the same folder, flushed to disk, then renamed over the old one,
so a crash at any moment leaves the old or the new file, never a partial one)."""
from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Any

import yaml


def read_yaml(path: str | os.PathLike, what: str, error: type[Exception]) -> Any:
    """The parsed content of ``path``; ``error`` names ``what`` for a missing or invalid file."""
    path = Path(path)
    if not path.is_file():
        raise error(f'{what} {str(path)!r} does not exist')
    try:
        return yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise error(f'{path}: not valid YAML ({exc})') from None


def write_atomic(path: str | os.PathLike, data: Any, **dump_options: Any) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix='.tmp')
    try:
        with os.fdopen(fd, 'w') as fh:
            yaml.safe_dump(data, fh, sort_keys=False, **dump_options)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path

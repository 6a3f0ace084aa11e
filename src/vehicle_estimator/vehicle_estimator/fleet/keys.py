"""The content hash of a log's inputs: what a rerun compares to skip a log that is complete.

SHA-256 over the bag's files (every byte, in name order), the configuration file, the noise file
it names (or the one given), the mapping file, the version of the package and the digest of the
compiled numerics' sources (``_numba_cache.sources_digest``): a changed log, configuration,
noise matrix, mapping or filter gives a new key, and the log is replayed again.
"""
from __future__ import annotations

import hashlib
from pathlib import Path

from .manifest import LogSpec

FORMAT = b'vehicle-estimator fleet 1'     # changes with the layout of the dataset
CHUNK = 1 << 20


def _update_file(h: 'hashlib._Hash', label: str, path: Path | None) -> None:
    h.update(label.encode() + b'\0')
    if path is None:
        h.update(b'-\0')
        return
    h.update(str(path.stat().st_size).encode() + b'\0')
    with open(path, 'rb') as fh:
        while block := fh.read(CHUNK):
            h.update(block)


def _bag_files(path: Path) -> list[Path]:
    if path.is_dir():
        return sorted(p for p in path.iterdir() if p.is_file())
    return [path]


def input_key(spec: LogSpec) -> str:
    """64 hex digits naming the log's inputs and the code that replays them (see the module)."""
    from .. import __version__
    from .. import config as cfgmod
    from .._numba_cache import sources_digest
    h = hashlib.sha256(FORMAT + b'\0' + __version__.encode() + b'\0' + sources_digest().encode() + b'\0')
    for f in _bag_files(Path(spec.path)):
        _update_file(h, f'bag/{f.name}', f)
    config = cfgmod.load(spec.config)
    _update_file(h, 'config', Path(spec.config))
    noise = Path(spec.noise) if spec.noise else config.noise_file
    _update_file(h, 'noise', Path(noise) if noise else None)
    _update_file(h, 'mapping', Path(spec.mapping) if spec.mapping else None)
    return h.hexdigest()

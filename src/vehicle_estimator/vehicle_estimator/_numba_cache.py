"""Where numba caches the compiled numerics: one directory per version of their sources.

numba's own cache notices a change only in the file of the cached function itself, not in the
files of the compiled functions it calls: ``filters/compiled.py`` calls ``model/kernel.py`` and
``model/tape.py``, so after an edit of the model (or a ``git pull`` that changes only the model)
the cached filter would keep running the old model. A cache directory named after a digest of
every source the compiled code is built from makes any such change recompile what depends on it.

Without numba (not installed: a platform without its wheels, a distribution without
python3-numba) :func:`njit` returns the function itself: the numerics run as the same functions in
plain Python, as under ``NUMBA_DISABLE_JIT=1``, with the same results, some hundred times slower
(a replay about as fast as real time; test/pip_install/test_without_numba.py).
"""
from __future__ import annotations

import functools
import hashlib
import os
import shutil
import time
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent
#: the sources of the compiled code, with every module their compiled functions call or read
#: constants from
SOURCES = ('model', 'filters', 'estimator.py', 'bags/_csv.py', 'bags/_walk.py')
KEEP = 4                         # versions kept in the cache root (most recently used)


def sources_digest(package: Path = PACKAGE) -> str:
    """16 hex digits of SHA-256 over the paths and contents of ``SOURCES`` below ``package``."""
    h = hashlib.sha256()
    for entry in SOURCES:
        path = package / entry
        for f in sorted(path.rglob('*.py')) if path.is_dir() else [path]:
            h.update(f.relative_to(package).as_posix().encode() + b'\0' + f.read_bytes() + b'\0')
    return h.hexdigest()[:16]


def user_cache_dir() -> Path:
    """The package's folder in the user's cache folder (``$XDG_CACHE_HOME`` or ``~/.cache``)."""
    return Path(os.environ.get('XDG_CACHE_HOME') or Path.home() / '.cache') / 'vehicle_estimator'


def cache_root() -> Path:
    """``$NUMBA_CACHE_DIR/vehicle_estimator`` where the user sets one, else ``numba/`` in
    :func:`user_cache_dir`."""
    if os.environ.get('NUMBA_CACHE_DIR'):
        return Path(os.environ['NUMBA_CACHE_DIR']) / 'vehicle_estimator'
    return user_cache_dir() / 'numba'


@functools.lru_cache(maxsize=None)
def versioned_cache_dir(root: Path | None = None) -> Path | None:
    """``<root>/numerics-<digest>``, made and marked as used now; the least recently used versions
    beyond ``KEEP`` are dropped. None where it cannot be made (numba's default place is used)."""
    try:
        root = cache_root() if root is None else root
        path = root / f'numerics-{sources_digest()}'
        path.mkdir(parents=True, exist_ok=True)
        os.utime(path)
        versions = sorted(root.glob('numerics-*'), key=lambda p: p.stat().st_mtime, reverse=True)
        for old in versions[KEEP:]:
            if time.time() - old.stat().st_mtime > 3600:       # not one another process has just made
                shutil.rmtree(old, ignore_errors=True)
    except (OSError, RuntimeError):       # no home folder, a read-only one
        return None
    return path


@functools.lru_cache(maxsize=None)
def have_numba() -> bool:
    """Whether numba can be imported (else the numerics run as plain Python)."""
    try:
        import numba  # noqa: F401
    except ImportError:
        return False
    return True


def jit_enabled() -> bool:
    """Whether the numerics run compiled: numba importable and ``NUMBA_DISABLE_JIT`` not set."""
    if not have_numba():
        return False
    import numba
    return not numba.config.DISABLE_JIT


def njit(*args, cache: bool = False, **options):
    """``numba.njit``; with ``cache=True`` the compiled code is cached in
    :func:`versioned_cache_dir` (numba's global configuration is left as it is). Without numba,
    the function itself."""
    if not have_numba():
        return args[0] if args and callable(args[0]) else (lambda func: func)
    import numba

    def wrap(func):
        dispatcher = numba.njit(**options)(func)
        if cache and hasattr(dispatcher, 'enable_caching'):     # not with NUMBA_DISABLE_JIT=1
            path, before = versioned_cache_dir(), numba.config.CACHE_DIR
            if path is not None:
                numba.config.CACHE_DIR = str(path)  # read once, when the function's cache is made
            try:
                dispatcher.enable_caching()
            finally:
                numba.config.CACHE_DIR = before
        return dispatcher

    return wrap(args[0]) if args and callable(args[0]) else wrap

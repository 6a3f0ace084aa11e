"""The tape as native code: its operations written out as straight-line C, compiled once per
structure with the machine's C compiler and cached on disk (the fast path of eq. (20), issue 8).

``tape.tape_linearise`` interprets the tape: every operation pays a dispatch on its opcode and
every tangent a loop of run-time length. Written out, each operation is a C statement and each
tangent column a statement of its own, and the compiler keeps values in registers: one
linearisation of the 9-state model takes ~1.2 us instead of ~4.2 us. The C code does the same
IEEE operations on the same operands in the same order as the interpreter, and is compiled
without contraction into fused multiply-adds (``-ffp-contract=off``), so the two give the same
bits (``test_native.py``). Nothing of the model is written here: the source is generated from
the tape, which is recorded from ``kernel.py``.

The shared object is kept under the user's cache folder (``native/``), named after a digest of
its source, flags and machine, so a structure is compiled once per machine (~1 s) and loaded in
milliseconds afterwards. Where no compiler is found, or the build fails, the interpreter is used
and a warning says why. The filter's option ``native: off`` (``EKFOptions.native``) never calls
this; ``VEHICLE_ESTIMATOR_CC`` (else ``CC``, else ``cc``) names the compiler.
"""
from __future__ import annotations

import contextlib
import ctypes
import dataclasses
import hashlib
import logging
import os
import platform
import shlex
import subprocess
import time
from pathlib import Path

from .._numba_cache import jit_enabled, user_cache_dir
from . import tape as tp
from .tape import Tape

log = logging.getLogger(__name__)

SYMBOL = 've_linearise'
FLAGS = ('-std=c99', '-O2', '-fPIC', '-shared', '-ffp-contract=off', '-fno-math-errno')
KEEP = 64                   # shared objects kept in the cache folder (most recently used)
_LOADED: dict[str, ctypes.CDLL] = {}      # never unloaded: compiled callers hold their addresses
_warned: set[str] = set()

_BINARY = {tp.OP_ADD: '+', tp.OP_SUB: '-', tp.OP_MUL: '*', tp.OP_DIV: '/'}
_UNARY = {tp.OP_SQRT: 'sqrt', tp.OP_ATAN: 'atan', tp.OP_SIN: 'sin', tp.OP_COS: 'cos'}


def c_source(tape: Tape) -> str:
    """The C function ``ve_linearise`` that does what ``tape_linearise`` does on ``tape``:
    ``val`` (n_out) and ``J`` (n_out, n, row-major, zeros included); returns 0 where a guard
    leaves the recorded branch."""
    code, const, start = tape.code, tape.const, tape.start
    n = tape.cols.size
    rows = max(tape.D.shape[0], 1)
    width: dict[int, int] = {}

    def v(i: int) -> str:
        return float(const[i]).hex() if i < start else f'v{i}'

    def d(r: int, j: int) -> str | None:
        """The tangent entry (row r, column j), None where it is structurally zero."""
        return f'd[{r}][{j}]' if r >= 0 and j < width[r] else None

    out = ['#include <math.h>',
           f'int {SYMBOL}(const double *chi, double steer, const double *w, const double *eta, double *val, double *J)',
           '{', f'    double d[{rows}][{n}];']
    for k in range(start, code.shape[0]):
        op, a, b, ra, rb, r, h = (int(x) for x in code[k])
        if op == tp.OP_GUARD_GE:
            out.append(f'    if (({v(a)} >= {v(b)}) != {int(const[k] != 0.0)}) return 0;')
            continue
        if op in _BINARY:
            value = f'{v(a)} {_BINARY[op]} {v(b)}'
        elif op in _UNARY:
            value = f'{_UNARY[op]}({v(a)})'
        elif op == tp.OP_NEG:
            value = f'-{v(a)}'
        elif op == tp.OP_CHI:
            value = f'chi[{a}]'
        elif op == tp.OP_ETA:
            value = f'eta[{a}]'
        elif op == tp.OP_STEER:
            value = 'steer'
        elif op == tp.OP_W:
            value = f'w[{a}]'
        else:
            raise tp.TapeError(f'opcode {op} has no C form')
        out.append(f'    const double v{k} = {value};')
        if r < 0:
            continue
        width[r] = h
        if op == tp.OP_DIV:
            out.append(f'    const double i{k} = 1.0 / {v(b)};')
        for j in range(h):
            out.append(f'    d[{r}][{j}] = {_tangent(op, k, j, h, v(a), v(b), d(ra, j), d(rb, j))};')
    for i, (node, r, h) in enumerate(tape.outputs):
        out.append(f'    val[{i}] = {v(int(node))};')
        for c in range(n):
            out.append(f'    J[{i * n + int(tape.cols[c])}] = {(d(int(r), c) if c < h else None) or "0.0"};')
    out += ['    return 1;', '}', '']
    return '\n'.join(out)


def _tangent(op: int, k: int, j: int, h: int, x: str, y: str, da: str | None, db: str | None) -> str:
    """Column j of the tangent of instruction k (the rules of ``tape_linearise``; a None operand
    tangent is zero and its term is left out, as the interpreter's variants do)."""
    if op == tp.OP_CHI:
        return '1.0' if j == h - 1 else '0.0'
    if op == tp.OP_MUL:
        terms = ([f'{da} * {y}'] if da else []) + ([f'{x} * {db}'] if db else [])
        return ' + '.join(terms) or '0.0'
    if op == tp.OP_ADD:
        return ' + '.join(t for t in (da, db) if t) or '0.0'
    if op == tp.OP_SUB:
        return f'{da} - {db}' if da and db else da or (f'-{db}' if db else '0.0')
    if op == tp.OP_DIV:
        if da and db:
            return f'({da} - v{k} * {db}) * i{k}'
        return f'{da} * i{k}' if da else (f'-v{k} * {db} * i{k}' if db else '0.0')
    if op == tp.OP_NEG:
        return f'-{da}' if da else '0.0'
    raise tp.TapeError(f'opcode {op} carries no tangent')


def cache_dir() -> Path:
    """``native/`` in the package's cache folder (``$XDG_CACHE_HOME`` or ``~/.cache``)."""
    return user_cache_dir() / 'native'


def compiler() -> list[str]:
    return shlex.split(os.environ.get('VEHICLE_ESTIMATOR_CC') or os.environ.get('CC') or 'cc')


def build(source: str) -> Path:
    """The shared object of ``source``: loaded from the cache, or compiled into it (atomically:
    processes that build the same structure at once each write their own file and rename it).
    Raises OSError or subprocess.SubprocessError where it cannot be had."""
    cc = compiler()
    key = hashlib.sha256('\0'.join([source, *cc, *FLAGS, platform.machine()]).encode()).hexdigest()[:20]
    folder = cache_dir()
    path = folder / f'linearise-{key}.so'
    if path.exists():
        with contextlib.suppress(OSError):      # marks it used; a read-only cache still serves
            os.utime(path)
        return path
    folder.mkdir(parents=True, exist_ok=True)
    tmp = folder / f'.{path.name}.{os.getpid()}'
    try:
        subprocess.run([*cc, *FLAGS, '-x', 'c', '-', '-o', str(tmp), '-lm'], input=source.encode(),
                       check=True, capture_output=True, timeout=300)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    _prune(folder)
    return path


def _prune(folder: Path) -> None:
    objects = sorted(folder.glob('linearise-*.so'), key=lambda p: p.stat().st_mtime, reverse=True)
    for old in objects[KEEP:]:
        if time.time() - old.stat().st_mtime > 3600:       # not one another process has just used
            old.unlink(missing_ok=True)


def address(path: Path) -> int:
    """The address of ``ve_linearise`` in the shared object at ``path`` (loaded once)."""
    key = str(path)
    if key not in _LOADED:
        _LOADED[key] = ctypes.CDLL(key)
    return ctypes.cast(getattr(_LOADED[key], SYMBOL), ctypes.c_void_p).value


def attach(tape: Tape) -> Tape:
    """``tape`` with its native code (``Tape.native``), or unchanged where native code is off or
    cannot be built (the interpreter then runs; a warning, once per reason, says why)."""
    if tape.code.shape[0] == 0 or not jit_enabled():       # the call by address needs compiled code (numba)
        return tape
    source = c_source(tape)
    try:
        path = build(source)
        try:
            entry = address(path)
        except OSError:                 # an object that does not load (damaged): built again, once
            path.unlink(missing_ok=True)
            entry = address(build(source))
    except (OSError, subprocess.SubprocessError) as exc:
        detail = exc.stderr.decode(errors='replace')[-500:] if getattr(exc, 'stderr', None) else str(exc)
        reason = f'{type(exc).__name__}: {detail}'
        if reason not in _warned:
            _warned.add(reason)
            log.warning('native linearisation unavailable (%s); using the tape interpreter, about 4x '
                        'slower per linearisation. It needs a C compiler (cc, or VEHICLE_ESTIMATOR_CC) and a '
                        'writable cache folder (%s; set XDG_CACHE_HOME to move it).', reason, cache_dir())
        return tape
    return dataclasses.replace(tape, native=entry)


"""How a call from Python hands the compiled sample (``compiled.py``) its arguments.

numba wraps every array it is handed in an object of its own, on every call: ~60 ns an array,
~20 ns a number (measured), ~2.7 us for the 36 arguments of a sample against ~8 us for the
sample itself. So the constants of ``compiled.ekf_step`` travel as one float64 and one int64
array, packed once per filter (``pack_constants``), and ``ekf_step_into`` writes its results into
two buffers (``step_buffers``). The compiled code takes both apart into views (``_view``) that
keep no reference count of their own (numba's slices cost ~15 ns each in reference counting):
the arrays that the call was handed keep the memory alive while it runs, and no such view is
returned to Python.

Called from Python (and everywhere without numba), ``unpack_constants`` and ``out_views`` are
plain Python with the same layout and give numpy views (slices); ``StepBuffers`` holds the
buffers of one ``ekf_step_into`` and the views of them that ``ExtendedKalmanFilter.step`` hands out.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from .._numba_cache import have_numba

if have_numba():
    from llvmlite import ir
    from numba import carray, types
    from numba.extending import intrinsic, overload, register_jitable
else:           # plain Python (``_numba_cache``): the numpy views of ``_view`` are all there is
    def register_jitable(func):
        return func


#: The constants of ``compiled.ekf_step`` after the sample's own arguments, in the order of its
#: signature, with their kind: ``f``/``i`` (in the float or the integer/boolean buffer) and
#: ``v``/``m``/``s`` (vector, matrix, number). ``pack_constants`` packs by it, ``unpack_constants``
#: is generated from it, and test_compiled checks the signature against it.
CONSTANTS = (('eta_base', 'fv'), ('adapted', 'iv'), ('opt', 'fv'), ('sens', 'fm'), ('Q', 'fm'), ('R', 'fm'),
             ('S', 'fm'), ('T', 'fs'), ('frozen', 'iv'), ('plo', 'fv'), ('phi', 'fv'), ('lower', 'fv'),
             ('upper', 'fv'), ('corr_mode', 'is'), ('gate', 'fs'), ('max_step_rho', 'fs'), ('max_sub', 'is'),
             ('p_max', 'fs'), ('limits', 'fv'), ('SRinv_all', 'fm'), ('Qdec_all', 'fm'), ('method', 'is'),
             ('input_rule', 'is'))
#: ``ekf_step``'s last constant, the tape (``compiled.tape_argument``), item by item
TAPE = (('code', 'im'), ('const', 'fv'), ('outputs', 'im'), ('cols', 'iv'), ('start', 'is'), ('V', 'fv'),
        ('D', 'fm'), ('native', 'is'))


def pack_constants(constants: Mapping[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """The constants of ``ekf_step`` by name (``CONSTANTS``, then ``tape``: the tape's items), as
    (C, I): the float arrays and numbers in C, the integer and boolean ones in I, which begins
    with a table of (offset, rows, columns), a row per constant, in its buffer."""
    names = [n for n, _ in CONSTANTS]
    if list(constants) != names + ['tape']:
        raise ValueError(f'constants {list(constants)}: expected {names + ["tape"]} (CONSTANTS)')
    items = [constants[n] for n in names] + list(constants['tape'])
    kinds = [k for _, k in CONSTANTS + TAPE]
    table = np.zeros((len(items), 3), np.int64)
    floats: list[np.ndarray] = []
    ints: list[np.ndarray] = [table.ravel()]
    offsets = [0, table.size]
    for i, (a, kind) in enumerate(zip(items, kinds)):
        a = np.atleast_1d(np.asarray(a))
        b = 0 if a.dtype.kind == 'f' else 1
        if b != (kind[0] == 'i') or a.ndim != (2 if kind[1] == 'm' else 1):
            raise ValueError(f'constant {i} ({(CONSTANTS + TAPE)[i][0]}): {a.dtype} {a.shape} is not of kind {kind}')
        rows, cols = (a.shape[0], 1) if a.ndim == 1 else a.shape
        table[i] = offsets[b], rows, cols
        offsets[b] += a.size
        (floats, ints)[b].append(a.ravel().astype(float if b == 0 else np.int64))
    return np.concatenate(floats), np.concatenate(ints)


def _view(buf, offset, shape):
    """``buf[offset:]`` as an array of ``shape`` (C order), a view."""
    return buf[offset:offset + math.prod(shape)].reshape(shape)


if have_numba():
    @intrinsic
    def _address(typingctx, buf, offset):
        """A pointer to ``buf[offset]`` of a C-contiguous array."""
        if not (isinstance(buf, types.Array) and buf.layout == 'C' and isinstance(offset, types.Integer)):
            return None
        sig = types.voidptr(buf, offset)

        def codegen(context, builder, signature, args):
            data = context.make_array(signature.args[0])(context, builder, args[0]).data
            return builder.bitcast(builder.gep(data, [args[1]]), ir.IntType(8).as_pointer())

        return sig, codegen

    @overload(_view)
    def _view_compiled(buf, offset, shape):
        def impl(buf, offset, shape):
            return carray(_address(buf, offset), shape, buf.dtype)

        return impl


@register_jitable
def _vector(buf, table, i):
    return _view(buf, table[3 * i], (table[3 * i + 1],))


@register_jitable
def _matrix(buf, table, i):
    return _view(buf, table[3 * i], (table[3 * i + 1], table[3 * i + 2]))


def _unpacker_source() -> str:
    """``unpack_constants`` as source, one view or number per entry of CONSTANTS and TAPE."""
    def item(i: int, kind: str) -> str:
        buf = 'C' if kind[0] == 'f' else 'I'
        return f'{buf}[I[{3 * i}]]' if kind[1] == 's' else f'_{"vector" if kind[1] == "v" else "matrix"}({buf}, I, {i})'
    n = len(CONSTANTS)
    rest = ', '.join(item(i, k) for i, (_, k) in enumerate(CONSTANTS))
    tape = ', '.join(item(n + j, k) for j, (_, k) in enumerate(TAPE))
    return (f'def unpack_constants(C, I):\n'
            f'    """The constants of ``ekf_step`` (CONSTANTS, then the tape), out of ``pack_constants``."""\n'
            f'    return ({rest}, ({tape}))\n')


def _unpacker():
    namespace = {'_vector': _vector, '_matrix': _matrix}
    exec(compile(_unpacker_source(), f'{__name__}.unpack_constants', 'exec'), namespace)    # noqa: S102
    return register_jitable(namespace['unpack_constants'])


unpack_constants = _unpacker()


def step_buffers(n: int, m: int) -> tuple[np.ndarray, np.ndarray]:
    """The buffers ``ekf_step_into`` writes, for n states and m sensors: (floats, booleans), in
    the parts that ``out_views`` names."""
    return np.empty(n + n * n + 2 * m + m * m + 12), np.empty(2 * m, np.bool_)


@register_jitable
def out_views(F, B, n, m):
    """The parts of ``step_buffers`` (F, B): chi_k(+) (n,), P_k(+) (n, n), [y_pred, innovation]
    (2, m), S_all (m, m), [used, rejected] (2, m) and the loads (3, 4)."""
    a = n
    b = a + n * n
    c = b + 2 * m
    d = c + m * m
    return (_view(F, 0, (n,)), _view(F, a, (n, n)), _view(F, b, (2, m)), _view(F, c, (m, m)),
            _view(B, 0, (2, m)), _view(F, d, (3, 4)))


class StepBuffers:
    """The buffers one compiled sample writes (``step_buffers``) and the arrays a StepResult
    hands out of them: views, made once per sample."""

    __slots__ = ('out', 'views')

    def __init__(self, n: int, m: int) -> None:
        self.out = step_buffers(n, m)
        X, PP, Yv, S, B, L = out_views(*self.out, n, m)
        #: chi_k(+), P_k(+), y_pred, innovation, S_all, used, rejected, Fz, Fz_std, alpha
        self.views = (X, PP, Yv[0], Yv[1], S, B[0], B[1], L[0], L[1], L[2])

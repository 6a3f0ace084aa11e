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
from collections.abc import Sequence

import numpy as np

from .._numba_cache import have_numba

if have_numba():
    from llvmlite import ir
    from numba import carray, types
    from numba.extending import intrinsic, overload, register_jitable
else:           # plain Python (``_numba_cache``): the numpy views of ``_view`` are all there is
    def register_jitable(func):
        return func


def pack_constants(constants: Sequence) -> tuple[np.ndarray, np.ndarray]:
    """``ekf_step``'s arguments after (chi, P, y, steer, w), the tape's items spread out, as
    (C, I): the float arrays and numbers in C, the integer and boolean ones in I, which begins
    with a table of (offset, rows, columns), a row per constant, in its buffer."""
    table = np.zeros((len(constants), 3), np.int64)
    floats: list[np.ndarray] = []
    ints: list[np.ndarray] = [table.ravel()]
    offsets = [0, table.size]
    for i, a in enumerate(constants):
        a = np.atleast_1d(np.asarray(a))
        rows, cols = (a.shape[0], 1) if a.ndim == 1 else a.shape
        b = 0 if a.dtype.kind == 'f' else 1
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


@register_jitable
def unpack_constants(C, I):
    """The arguments of ``ekf_step`` after (chi, P, y, steer, w), out of ``pack_constants``."""
    tape = (_matrix(I, I, 23), _vector(C, I, 24), _matrix(I, I, 25), _vector(I, I, 26), I[I[3 * 27]],
            _vector(C, I, 28), _matrix(C, I, 29), I[I[3 * 30]])
    return (_vector(C, I, 0), _vector(I, I, 1), _vector(C, I, 2), _matrix(C, I, 3), _matrix(C, I, 4),
            _matrix(C, I, 5), _matrix(C, I, 6), C[I[3 * 7]], _vector(I, I, 8), _vector(C, I, 9),
            _vector(C, I, 10), _vector(C, I, 11), _vector(C, I, 12), I[I[3 * 13]], C[I[3 * 14]],
            C[I[3 * 15]], I[I[3 * 16]], C[I[3 * 17]], _vector(C, I, 18), _matrix(C, I, 19),
            _matrix(C, I, 20), I[I[3 * 21]], I[I[3 * 22]], tape)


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

"""Forward-mode Jacobians of the kernel from a recorded tape (the fast path of eq. (20)).

The complex step evaluates the model once per state (n evaluations per Jacobian), and every one
of them recomputes the same transcendental functions of the same real parts. Here the kernel is
instead *traced* once per configuration: ``record`` runs the very functions of ``kernel.py``
(their Python code, not a copy) on :class:`_Node` objects that write each arithmetic operation
to a tape. ``tape_linearise`` then replays the tape in compiled code with a vector of n
tangents per value: one pass gives f, h, the tyre loads and all their Jacobian columns.

Nothing about derivatives is written here beyond the four arithmetic rules. The kernel's
elementary functions are written for the complex step as ``f(a) + (x - a) f'(a)`` with
``a = x.real``; on a node, ``.real`` is the same value without its tangent (as the real part of
a complex-step number carries no perturbation), so those forms give the derivative on the tape
exactly as they give the imaginary part for the complex step. A transcendental function applied
to a value that still carries a tangent is refused at recording time.

The tape holds the operations for one structure: the options, the sensor table and the adapted
set are fixed (their values decide loops and branches), while ``chi``, the inputs and the 23
parameters stay inputs. The kernel's one value-dependent branch (the two forms of the smoothed
``max(Fz, 0)``) is recorded as a guard; a sample that takes the other branch makes
``tape_linearise`` report ``ok = False`` and the caller falls back to the complex step.
"""
from __future__ import annotations

import types
from dataclasses import dataclass

import numpy as np
from numba import njit
from numba.core.registry import CPUDispatcher

from . import kernel

# opcodes
(OP_CONST, OP_CHI, OP_STEER, OP_W, OP_ETA, OP_ADD, OP_SUB, OP_MUL, OP_DIV, OP_NEG,
 OP_ATAN, OP_SIN, OP_COS, OP_SQRT, OP_GUARD_GE) = range(15)
_UNARY = {np.arctan: OP_ATAN, np.sin: OP_SIN, np.cos: OP_COS, np.sqrt: OP_SQRT}


class TapeError(ValueError):
    """The kernel did something the tape cannot record (a bug in the kernel's discipline)."""


class _Recorder:
    def __init__(self) -> None:
        self.op: list[int] = []
        self.a: list[int] = []
        self.b: list[int] = []
        self.ta: list[bool] = []        # operand a contributes its tangent
        self.tb: list[bool] = []
        self.grad: list[bool] = []      # the result carries a tangent
        self.const: list[float] = []
        self.value: list[float] = []    # values at the recording point (branch decisions only)

    def emit(self, op, a=-1, b=-1, ta=False, tb=False, grad=False, const=0.0, value=0.0) -> int:
        self.op.append(op)
        self.a.append(a)
        self.b.append(b)
        self.ta.append(ta)
        self.tb.append(tb)
        self.grad.append(grad)
        self.const.append(float(const))
        self.value.append(float(value))
        return len(self.op) - 1


class _Node:
    """A traced scalar: an index on the tape, whether this use carries the tangent, its value."""

    __slots__ = ('rec', 'i', 'grad', 'v')

    def __init__(self, rec: _Recorder, i: int, grad: bool, v: float) -> None:
        self.rec, self.i, self.grad, self.v = rec, i, grad, v

    # -- operands -----------------------------------------------------------------------
    def _lift(self, x) -> _Node:
        if isinstance(x, _Node):
            return x
        if isinstance(x, (bool, np.bool_)):
            raise TapeError('a boolean entered the arithmetic')
        c = float(x)
        return _Node(self.rec, self.rec.emit(OP_CONST, const=c, value=c), False, c)

    def _bin(self, op, other, value, swap=False):
        if op == OP_MUL and not isinstance(other, _Node) and float(other) == 0.0:
            return self._lift(0.0)         # the kernel's typed zeros (0.0 * u): no tangent
        a, b = (self._lift(other), self) if swap else (self, self._lift(other))
        grad = a.grad or b.grad
        i = self.rec.emit(op, a.i, b.i, a.grad, b.grad, grad, value=value)
        return _Node(self.rec, i, grad, value)

    def _val(self, other):
        return other.v if isinstance(other, _Node) else float(other)

    def __add__(self, o):
        return self._bin(OP_ADD, o, self.v + self._val(o))

    def __radd__(self, o):
        return self._bin(OP_ADD, o, self._val(o) + self.v, swap=True)

    def __sub__(self, o):
        return self._bin(OP_SUB, o, self.v - self._val(o))

    def __rsub__(self, o):
        return self._bin(OP_SUB, o, self._val(o) - self.v, swap=True)

    def __mul__(self, o):
        return self._bin(OP_MUL, o, self.v * self._val(o))

    def __rmul__(self, o):
        return self._bin(OP_MUL, o, self._val(o) * self.v, swap=True)

    def __truediv__(self, o):
        return self._bin(OP_DIV, o, self.v / self._val(o))

    def __rtruediv__(self, o):
        return self._bin(OP_DIV, o, self._val(o) / self.v, swap=True)

    def __neg__(self):
        i = self.rec.emit(OP_NEG, self.i, -1, self.grad, False, self.grad, value=-self.v)
        return _Node(self.rec, i, self.grad, -self.v)

    @property
    def real(self) -> _Node:
        return _Node(self.rec, self.i, False, self.v)

    def _unary(self, fn) -> _Node:
        if self.grad:
            raise TapeError(f'{fn.__name__} of a value with a tangent: the kernel must apply '
                            'elementary functions to x.real only (see kernel._atan)')
        v = float(fn(self.v))
        return _Node(self.rec, self.rec.emit(_UNARY[fn], self.i, value=v), False, v)

    def __ge__(self, o):
        other = self._lift(o)
        taken = self.v >= other.v
        self.rec.emit(OP_GUARD_GE, self.i, other.i, const=1.0 if taken else 0.0)
        return taken

    def __le__(self, o):
        return self._lift(o).__ge__(self)

    def __array_ufunc__(self, ufunc, method, *inputs, **kwargs):
        if method != '__call__' or kwargs:
            return NotImplemented
        if len(inputs) == 1 and ufunc in _UNARY:
            return inputs[0]._unary(ufunc)
        if len(inputs) == 1 and ufunc is np.negative:
            return -inputs[0]
        binary = {np.add: '__add__', np.subtract: '__sub__', np.multiply: '__mul__',
                  np.true_divide: '__truediv__', np.greater_equal: '__ge__', np.less_equal: '__le__'}
        if len(inputs) == 2 and ufunc in binary:
            x, y = inputs
            if isinstance(x, _Node):
                return getattr(x, binary[ufunc])(y)
            return getattr(y, '__r' + binary[ufunc][2:])(x) if ufunc not in (np.greater_equal, np.less_equal) \
                else getattr(y._lift(x), binary[ufunc])(y)
        return NotImplemented

    def __bool__(self):
        raise TapeError('a traced value decided a branch without a recorded comparison')

    def __float__(self):
        raise TapeError('a traced value was converted to float')


def _python_kernel() -> types.SimpleNamespace:
    """The kernel's functions as plain Python, calling each other (not the compiled versions)."""
    g = dict(vars(kernel))
    funcs = {k: v.py_func for k, v in g.items() if isinstance(v, CPUDispatcher)}
    for name, f in funcs.items():
        g[name] = types.FunctionType(f.__code__, g, name, f.__defaults__, f.__closure__)
    return types.SimpleNamespace(**{k: g[k] for k in funcs})


@dataclass(frozen=True)
class Tape:
    """The recorded operations of ``kernel.system_eval`` for one structure (see module doc)."""

    op: np.ndarray        # (K,) int64
    a: np.ndarray
    b: np.ndarray
    ta: np.ndarray        # (K,) tangent row of operand a in this use, -1 for none
    tb: np.ndarray
    row: np.ndarray       # (K,) tangent row of the result, -1 for none
    const: np.ndarray     # (K,) constants, input indices' data, guard outcomes
    outputs: np.ndarray   # (n + m + 8,) nodes of chidot, y, Fz, alpha
    n: int
    m: int
    n_rows: int

    def args(self) -> tuple:
        return (self.op, self.a, self.b, self.ta, self.tb, self.row, self.const, self.outputs, self.n_rows)


def record(n: int, adapted: np.ndarray, opt: np.ndarray, sens: np.ndarray, eta: np.ndarray,
           chi: np.ndarray | None = None, steer: float = 0.0, w: float | None = None) -> Tape:
    """Trace ``kernel.system_eval`` for this structure at a recording point (which only picks
    the recorded branch of the guards: any point with all loads positive gives the same tape)."""
    py = _python_kernel()
    rec = _Recorder()
    chi = np.r_[15.0, np.zeros(4), eta[adapted]] if chi is None else np.asarray(chi, dtype=float)
    w = float(chi[0]) if w is None else w
    X = np.empty(n, dtype=object)
    for i in range(n):
        X[i] = _Node(rec, rec.emit(OP_CHI, a=i, grad=True, value=chi[i]), True, float(chi[i]))
    E = np.empty(eta.size, dtype=object)
    for j in range(eta.size):
        E[j] = _Node(rec, rec.emit(OP_ETA, a=j, value=eta[j]), False, float(eta[j]))
    s = _Node(rec, rec.emit(OP_STEER, value=steer), False, float(steer))
    wn = _Node(rec, rec.emit(OP_W, value=w), False, float(w))
    m = sens.shape[0]
    chidot = np.empty(n, dtype=object)
    y = np.empty(m, dtype=object)
    t4 = np.empty((4, 4), dtype=object)
    py.system_eval(X, s, wn, E, np.asarray(adapted), np.asarray(opt, dtype=float), np.asarray(sens, dtype=float),
                   chidot, y, t4[0], t4[1], t4[2], t4[3])
    probe = _Node(rec, -1, False, 0.0)
    outputs = [probe._lift(v).i for v in (*chidot, *y, *t4[0], *t4[1])]
    return _compact(rec, outputs, n, m)


def _compact(rec: _Recorder, outputs: list[int], n: int, m: int) -> Tape:
    """Drop what no output or guard needs; number the tangent rows."""
    K = len(rec.op)
    need = np.zeros(K, bool)
    for i in outputs:
        need[i] = True
    for k in range(K - 1, -1, -1):
        if rec.op[k] == OP_GUARD_GE:
            need[k] = True
        if need[k]:
            for x in (rec.a[k], rec.b[k]):
                if x >= 0 and rec.op[k] not in (OP_CHI, OP_ETA):
                    need[x] = True
    keep = np.flatnonzero(need)
    new = -np.ones(K, np.int64)
    new[keep] = np.arange(keep.size)
    row = -np.ones(keep.size, np.int64)
    rows = 0
    for j, k in enumerate(keep):
        if rec.grad[k]:
            row[j] = rows
            rows += 1

    def remap(x, k):
        return x if rec.op[k] in (OP_CHI, OP_ETA) or x < 0 else int(new[x])
    op = np.array([rec.op[k] for k in keep], np.int64)
    a = np.array([remap(rec.a[k], k) for k in keep], np.int64)
    b = np.array([remap(rec.b[k], k) for k in keep], np.int64)
    ta = np.array([row[a[j]] if rec.ta[k] else -1 for j, k in enumerate(keep)], np.int64)
    tb = np.array([row[b[j]] if rec.tb[k] else -1 for j, k in enumerate(keep)], np.int64)
    const = np.array([rec.const[k] for k in keep])
    return Tape(op, a, b, ta, tb, row, const, new[np.array(outputs)], n, m, rows)


@njit(cache=True)
def tape_linearise(op, a, b, ta, tb, row, const, outputs, n_rows, chi, steer, w, eta):
    """Replay the tape with n tangents: (f, y, F, H, Fz, dFz/dchi, alpha, ok) at ``chi``."""
    K = op.size
    n = chi.size
    V = const.copy()                 # the constants' slots are final
    D = np.empty((n_rows, n))        # every row is written before it is read
    for k in range(K):
        o = op[k]
        r = row[k]
        if o == OP_MUL:
            x = V[a[k]]
            yv = V[b[k]]
            V[k] = x * yv
            if r >= 0:
                ra = ta[k]
                rb = tb[k]
                if ra >= 0 and rb >= 0:
                    for j in range(n):
                        D[r, j] = D[ra, j] * yv + x * D[rb, j]
                elif ra >= 0:
                    for j in range(n):
                        D[r, j] = D[ra, j] * yv
                else:
                    for j in range(n):
                        D[r, j] = x * D[rb, j]
        elif o == OP_ADD or o == OP_SUB:
            sgn = 1.0 if o == OP_ADD else -1.0
            V[k] = V[a[k]] + V[b[k]] if o == OP_ADD else V[a[k]] - V[b[k]]
            if r >= 0:
                ra = ta[k]
                rb = tb[k]
                if ra >= 0 and rb >= 0:
                    for j in range(n):
                        D[r, j] = D[ra, j] + sgn * D[rb, j]
                elif ra >= 0:
                    for j in range(n):
                        D[r, j] = D[ra, j]
                else:
                    for j in range(n):
                        D[r, j] = sgn * D[rb, j]
        elif o == OP_DIV:                     # (da - q db) / b
            yv = V[b[k]]
            q = V[a[k]] / yv
            V[k] = q
            if r >= 0:
                ra = ta[k]
                rb = tb[k]
                inv = 1.0 / yv
                if ra >= 0 and rb >= 0:
                    for j in range(n):
                        D[r, j] = (D[ra, j] - q * D[rb, j]) * inv
                elif ra >= 0:
                    for j in range(n):
                        D[r, j] = D[ra, j] * inv
                else:
                    for j in range(n):
                        D[r, j] = -q * D[rb, j] * inv
        elif o == OP_CONST:
            pass
        elif o == OP_SQRT:
            V[k] = np.sqrt(V[a[k]])
        elif o == OP_ATAN:
            V[k] = np.arctan(V[a[k]])
        elif o == OP_SIN:
            V[k] = np.sin(V[a[k]])
        elif o == OP_COS:
            V[k] = np.cos(V[a[k]])
        elif o == OP_NEG:
            V[k] = -V[a[k]]
            if r >= 0:
                ra = ta[k]
                for j in range(n):
                    D[r, j] = -D[ra, j]
        elif o == OP_ETA:
            V[k] = eta[a[k]]
        elif o == OP_CHI:
            V[k] = chi[a[k]]
            for j in range(n):
                D[r, j] = 0.0
            D[r, a[k]] = 1.0
        elif o == OP_STEER:
            V[k] = steer
        elif o == OP_W:
            V[k] = w
        elif o == OP_GUARD_GE:
            if (V[a[k]] >= V[b[k]]) != (const[k] != 0.0):
                return (np.empty(0), np.empty(0), np.empty((0, 0)), np.empty((0, 0)), np.empty(0),
                        np.empty((0, 0)), np.empty(0), False)
    m = outputs.size - n - 8
    val = np.empty(outputs.size)
    J = np.zeros((outputs.size, n))
    for i in range(outputs.size):
        k = outputs[i]
        val[i] = V[k]
        if row[k] >= 0:
            for j in range(n):
                J[i, j] = D[row[k], j]
    return (val[:n].copy(), val[n:n + m].copy(), J[:n].copy(), J[n:n + m].copy(), val[n + m:n + m + 4].copy(),
            J[n + m:n + m + 4].copy(), val[n + m + 4:].copy(), True)

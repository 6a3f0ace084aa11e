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
set are fixed (their values decide loops and branches), while ``chi``, the inputs and the
parameters stay inputs. The kernel's one value-dependent branch (the two forms of the smoothed
``max(Fz, 0)``) is recorded as a guard; a sample that takes the other branch makes
``tape_linearise`` report ``ok = False`` and the caller falls back to the complex step.

Where a C compiler is at hand the tape is also written out as C and compiled (``native.py``):
``tape_linearise`` then calls that code, with the same bits, and the interpreter here is the
fallback.
"""
from __future__ import annotations

import types
from dataclasses import dataclass

import numpy as np

from .._numba_cache import have_numba, njit
from . import kernel
from .observer import wheel_inputs

if have_numba():
    from ._ccall import call_linearise
else:               # no native code without numba (``native.attach``), so never called
    call_linearise = None

# opcodes
(OP_CONST, OP_CHI, OP_STEER, OP_W, OP_ETA, OP_ADD, OP_SUB, OP_MUL, OP_DIV, OP_NEG,
 OP_ATAN, OP_SIN, OP_COS, OP_SQRT, OP_GUARD_GE) = range(15)
_UNARY = {np.arctan: OP_ATAN, np.sin: OP_SIN, np.cos: OP_COS, np.sqrt: OP_SQRT}
_COMMUTATIVE = (OP_ADD, OP_MUL)


class TapeError(ValueError):
    """The kernel did something the tape cannot record (a bug in the kernel's discipline)."""


class _Recorder:
    def __init__(self) -> None:
        self.op: list[int] = []
        self.a: list[int] = []          # operand values (node indices; input index for OP_CHI/OP_ETA/OP_W)
        self.b: list[int] = []
        self.ta: list[int] = []         # nodes holding the operands' tangents, -1 for none
        self.tb: list[int] = []
        self.owns: list[bool] = []      # the instruction computes a tangent of its own
        self.const: list[float] = []
        self._seen: dict[tuple, int] = {}

    def emit(self, op, a=-1, b=-1, ta=-1, tb=-1, owns=False, const=0.0) -> int:
        """Append an instruction, or return the equal one already recorded (the kernel, written
        for a compiler that eliminates common subexpressions, repeats some)."""
        if op in _COMMUTATIVE and (a, ta) > (b, tb):
            a, b, ta, tb = b, a, tb, ta         # exact: IEEE + and * commute
        key = (op, float(const).hex()) if op == OP_CONST else (op, a, b, ta, tb, owns)
        if op != OP_GUARD_GE and key in self._seen:
            return self._seen[key]
        self.op.append(op)
        self.a.append(a)
        self.b.append(b)
        self.ta.append(ta)
        self.tb.append(tb)
        self.owns.append(owns)
        self.const.append(float(const))
        self._seen[key] = len(self.op) - 1
        return len(self.op) - 1


class _Node:
    """A traced scalar: the node of its value, the node holding its tangent (-1: none), and its
    value at the recording point (which only decides the recorded branch of a guard)."""

    __slots__ = ('rec', 'i', 't', 'v')

    def __init__(self, rec: _Recorder, i: int, t: int, v: float) -> None:
        self.rec, self.i, self.t, self.v = rec, i, t, v

    # -- operands -----------------------------------------------------------------------
    def _lift(self, x) -> _Node:
        if isinstance(x, _Node):
            return x
        if isinstance(x, (bool, np.bool_)):
            raise TapeError('a boolean entered the arithmetic')
        c = float(x)
        return _Node(self.rec, self.rec.emit(OP_CONST, const=c), -1, c)

    def _bin(self, op, other, value, swap=False):
        if not isinstance(other, _Node):
            c = float(other)
            if op == OP_MUL and c == 0.0:
                return self._lift(0.0)     # the kernel's typed zeros (0.0 * u): no tangent
            if (op == OP_MUL and c == 1.0) or (op == OP_DIV and c == 1.0 and not swap) or \
                    (op == OP_ADD and c == 0.0) or (op == OP_SUB and c == 0.0 and not swap):
                return self                # exact identities: x * 1, x / 1, x + 0, x - 0
        a, b = (self._lift(other), self) if swap else (self, self._lift(other))
        if op == OP_SUB and a.i == b.i and a.t >= 0 and b.t < 0:
            # x - x.real, the perturbation of a complex-step form: exactly 0, with x's tangent
            return _Node(self.rec, self._lift(0.0).i, a.t, 0.0)
        if op in (OP_ADD, OP_SUB) and (a.t >= 0) != (b.t >= 0) and (op == OP_ADD or a.t >= 0):
            # one side carries the tangent unchanged: share it instead of copying it
            return _Node(self.rec, self.rec.emit(op, a.i, b.i), a.t if a.t >= 0 else b.t, value)
        owns = a.t >= 0 or b.t >= 0
        i = self.rec.emit(op, a.i, b.i, a.t, b.t, owns)
        return _Node(self.rec, i, i if owns else -1, value)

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
        owns = self.t >= 0
        i = self.rec.emit(OP_NEG, self.i, -1, self.t, -1, owns)
        return _Node(self.rec, i, i if owns else -1, -self.v)

    @property
    def real(self) -> _Node:
        return _Node(self.rec, self.i, -1, self.v)

    def _unary(self, fn) -> _Node:
        if self.t >= 0:
            raise TapeError(f'{fn.__name__} of a value with a tangent: the kernel must apply '
                            'elementary functions to x.real only (see kernel._atan)')
        v = float(fn(self.v))
        return _Node(self.rec, self.rec.emit(_UNARY[fn], self.i), -1, v)

    def __ge__(self, o):
        other = self._lift(o)
        taken = self.v >= other.v
        self.rec.emit(OP_GUARD_GE, self.i, other.i, const=1.0 if taken else 0.0)
        return taken

    def __array_ufunc__(self, ufunc, method, *inputs, **kwargs):
        if method != '__call__' or kwargs:
            return NotImplemented
        if len(inputs) == 1 and ufunc in _UNARY:
            return inputs[0]._unary(ufunc)
        if len(inputs) == 1 and ufunc is np.negative:
            return -inputs[0]
        binary = {np.add: 'add', np.subtract: 'sub', np.multiply: 'mul', np.true_divide: 'truediv'}
        if len(inputs) == 2 and ufunc in binary:
            x, y = inputs
            if isinstance(x, _Node):
                return getattr(x, f'__{binary[ufunc]}__')(y)
            return getattr(y, f'__r{binary[ufunc]}__')(x)
        return NotImplemented

    def __bool__(self):
        raise TapeError('a traced value decided a branch without a recorded comparison')

    def __float__(self):
        raise TapeError('a traced value was converted to float')


def _python_kernel() -> types.SimpleNamespace:
    """The kernel's functions as plain Python, calling each other (not the compiled versions; under
    NUMBA_DISABLE_JIT=1 or without numba the kernel's functions are plain already)."""
    g = dict(vars(kernel))
    kinds: tuple[type, ...] = (types.FunctionType,)
    if have_numba():                    # without numba the kernel's functions are plain Python
        from numba.core.registry import CPUDispatcher
        kinds += (CPUDispatcher,)
    plain = {k: getattr(v, 'py_func', v) for k, v in g.items() if isinstance(v, kinds)}
    funcs = {k: f for k, f in plain.items() if f.__module__ == kernel.__name__}
    for name, f in funcs.items():
        g[name] = types.FunctionType(f.__code__, g, name, f.__defaults__, f.__closure__)
    return types.SimpleNamespace(**{k: g[k] for k in funcs})


@dataclass(frozen=True)
class Tape:
    """The recorded operations of ``kernel.system_eval`` for one structure (see module doc).

    ``code`` rows are (op, a, b, ta, tb, row, width): operand values, the tangent rows of the
    operands in this operation (-1: none), the row of the result's own tangent (-1: none or
    shared) and how many of its columns can be non-zero. Constants come first; ``start`` is the
    first instruction to run.

    Tangent columns are stored in the order ``cols`` (column c holds d/d chi[cols[c]]), the
    states most values depend on first, so that a tangent that depends on a few states is a
    short leading stretch of its row (``width``) and the rest of the row is never touched.
    ``V``, ``D``: the replay's work space (values, tangents), kept between calls: the constants'
    slots of ``V`` and the structurally zero tail of each row of ``D`` are written once, here. The
    compiled replay holds the GIL, so calls on one tape never overlap. ``native``: the address of
    the tape's generated C code (``model/native.py``), 0 where the interpreter runs."""

    code: np.ndarray      # (K, 7) int64
    const: np.ndarray     # (K,) constants (their slots are final), guard outcomes
    outputs: np.ndarray   # (n + m + 8, 3): value node, tangent row and its width, of chidot, y, Fz, alpha
    cols: np.ndarray      # (n,) the state of each tangent column
    start: int
    V: np.ndarray         # (K,) work space
    D: np.ndarray         # (rows, n) work space, zeros beyond each row's width
    native: int = 0

    def args(self) -> tuple:
        return (self.code, self.const, self.outputs, self.cols, self.start, self.V, self.D, self.native)


def record(n: int, adapted: np.ndarray, opt: np.ndarray, sens: np.ndarray, eta: np.ndarray) -> Tape:
    """Trace ``kernel.system_eval`` for this structure, recorded at straight running at 15 m/s
    (the point only picks the recorded branch of the guards: all loads positive)."""
    py = _python_kernel()
    rec = _Recorder()
    chi = np.r_[15.0, np.zeros(4), eta[adapted]]
    steer, w = 0.0, wheel_inputs(15.0)               # the values pick no branch
    X = np.empty(n, dtype=object)
    for i in range(n):
        k = rec.emit(OP_CHI, a=i, owns=True)
        X[i] = _Node(rec, k, k, float(chi[i]))
    E = np.empty(eta.size, dtype=object)
    for j in range(eta.size):
        E[j] = _Node(rec, rec.emit(OP_ETA, a=j), -1, float(eta[j]))
    s = _Node(rec, rec.emit(OP_STEER), -1, float(steer))
    wn = np.empty(kernel.N_W, dtype=object)
    for j in range(kernel.N_W):
        wn[j] = _Node(rec, rec.emit(OP_W, a=j), -1, float(w[j]))
    m = sens.shape[0]
    chidot = np.empty(n, dtype=object)
    y = np.empty(m, dtype=object)
    t4 = np.empty((4, 4), dtype=object)
    py.system_eval(X, s, wn, E, np.asarray(adapted), np.asarray(opt, dtype=float), np.asarray(sens, dtype=float),
                   chidot, y, t4[0], t4[1], t4[2], t4[3])
    probe = _Node(rec, -1, -1, 0.0)
    outputs = [probe._lift(v) for v in (*chidot, *y, *t4[0], *t4[1])]
    return _compact(rec, [(o.i, o.t) for o in outputs], n)


def _compact(rec: _Recorder, outputs: list[tuple[int, int]], n: int) -> Tape:
    """Keep what an output or a guard needs, constants first; number the tangent rows."""
    K = len(rec.op)
    need_v = np.zeros(K, bool)
    need_t = np.zeros(K, bool)
    for i, t in outputs:
        need_v[i] = True
        if t >= 0:
            need_t[t] = True
    leaf = (OP_CHI, OP_ETA, OP_W)
    for k in range(K - 1, -1, -1):
        if rec.op[k] == OP_GUARD_GE:
            need_v[k] = True
        if need_t[k]:
            need_v[k] = True                # the tangent rules use the values
            for t in (rec.ta[k], rec.tb[k]):
                if t >= 0:
                    need_t[t] = True
        if need_v[k] and rec.op[k] not in leaf:
            for x in (rec.a[k], rec.b[k]):
                if x >= 0:
                    need_v[x] = True
    keep = [k for k in range(K) if need_v[k] and rec.op[k] == OP_CONST] + \
           [k for k in range(K) if need_v[k] and rec.op[k] != OP_CONST]
    start = sum(1 for k in keep if rec.op[k] == OP_CONST)
    new = -np.ones(K, np.int64)
    new[keep] = np.arange(len(keep))
    rows = -np.ones(K, np.int64)
    n_rows = 0
    for k in keep:
        if rec.owns[k] and need_t[k]:
            rows[k] = n_rows
            n_rows += 1
    code = np.empty((len(keep), 7), np.int64)
    for j, k in enumerate(keep):
        op = rec.op[k]
        a = rec.a[k] if op in leaf or rec.a[k] < 0 else new[rec.a[k]]
        b = new[rec.b[k]] if rec.b[k] >= 0 else -1
        ta = rows[rec.ta[k]] if rec.ta[k] >= 0 and rows[k] >= 0 else -1
        tb = rows[rec.tb[k]] if rec.tb[k] >= 0 and rows[k] >= 0 else -1
        code[j] = (op, a, b, ta, tb, rows[k], 0)
    const = np.array([rec.const[k] for k in keep])
    out = np.array([(new[i], rows[t] if t >= 0 else -1, 0) for i, t in outputs], np.int64)
    cols = _order_columns(code, out, n, n_rows)
    return Tape(code, const, out, cols, start, const.copy(), np.zeros((n_rows, n)))


def _order_columns(code: np.ndarray, outputs: np.ndarray, n: int, n_rows: int) -> np.ndarray:
    """Which states each tangent row depends on (structurally); order the columns by how many
    rows need them and fill in the widths of ``code`` and ``outputs`` for that order."""
    deps = np.zeros((n_rows, n), bool)
    for op, a, _, ta, tb, r, _ in code:
        if r < 0:
            continue
        if op == OP_CHI:
            deps[r, a] = True
        for t in (ta, tb):
            if t >= 0:
                deps[r] |= deps[t]
    cols = np.argsort(-deps.sum(axis=0), kind='stable')
    ordered = deps[:, cols]
    width = np.where(ordered.any(axis=1), n - np.argmax(ordered[:, ::-1], axis=1), 0)
    for table, r_col, w_col in ((code, 5, 6), (outputs, 1, 2)):
        has = table[:, r_col] >= 0
        table[has, w_col] = width[table[has, r_col]]
    return cols.astype(np.int64)


@njit(cache=True, inline='always')
def tape_linearise(code, const, outputs, cols, start, V, D, native, chi, steer, w, eta):
    """Replay the tape with n tangents: (f, y, F, H, Fz, dFz/dchi, alpha, ok) at ``chi``, by its
    native code where it has one (``native``), else by interpreting it."""
    n = chi.size
    n_out = outputs.shape[0]
    m = n_out - n - 8
    if native != 0:
        val = np.empty(n_out)
        J = np.empty((n_out, n))
        ok = call_linearise(native, np.ascontiguousarray(chi), float(steer), np.ascontiguousarray(w),
                            np.ascontiguousarray(eta), val, J) != 0
    else:
        val, J, ok = _interpret(code, const, outputs, cols, start, V, D, chi, steer, w, eta)
    if not ok:
        return (np.empty(0), np.empty(0), np.empty((0, 0)), np.empty((0, 0)), np.empty(0), np.empty((0, 0)),
                np.empty(0), False)
    return (val[:n], val[n:n + m], J[:n], J[n:n + m], val[n + m:n + m + 4], J[n + m:n + m + 4], val[n + m + 4:],
            True)


@njit(cache=True, inline='always')
def _gather_outputs(outputs, cols, V, D, n):
    """The outputs' values and Jacobian rows (tangent columns back in state order)."""
    n_out = outputs.shape[0]
    val = np.empty(n_out)
    J = np.zeros((n_out, n))
    for i in range(n_out):
        val[i] = V[outputs[i, 0]]
        r = outputs[i, 1]
        for c in range(outputs[i, 2]):
            J[i, cols[c]] = D[r, c]
    return val, J


@njit(cache=True)
def _interpret(code, const, outputs, cols, start, V, D, chi, steer, w, eta):
    """The tape's operations one by one: (values, Jacobian rows of the outputs, ok). Values go
    into V and tangents into D, instruction by instruction from ``start`` (the constants before
    it are in V already); a failed guard (the sample left the recorded branch) stops the replay."""
    K = code.shape[0]
    for k in range(start, K):
        o = code[k, 0]
        r = code[k, 5]
        h = code[k, 6]
        if o == OP_MUL:
            x = V[code[k, 1]]
            yv = V[code[k, 2]]
            V[k] = x * yv
            if r >= 0:
                _tangent_mul(D, r, code[k, 3], code[k, 4], h, x, yv)
        elif o == OP_ADD:
            V[k] = V[code[k, 1]] + V[code[k, 2]]
            if r >= 0:
                ra = code[k, 3]
                rb = code[k, 4]
                for j in range(h):
                    D[r, j] = D[ra, j] + D[rb, j]
        elif o == OP_SUB:
            V[k] = V[code[k, 1]] - V[code[k, 2]]
            if r >= 0:
                _tangent_sub(D, r, code[k, 3], code[k, 4], h)
        elif o == OP_DIV:
            yv = V[code[k, 2]]
            q = V[code[k, 1]] / yv
            V[k] = q
            if r >= 0:
                _tangent_div(D, r, code[k, 3], code[k, 4], h, q, yv)
        elif o == OP_SQRT:
            V[k] = np.sqrt(V[code[k, 1]])
        elif o == OP_ATAN:
            V[k] = np.arctan(V[code[k, 1]])
        elif o == OP_SIN:
            V[k] = np.sin(V[code[k, 1]])
        elif o == OP_COS:
            V[k] = np.cos(V[code[k, 1]])
        elif o == OP_NEG:
            V[k] = -V[code[k, 1]]
            if r >= 0:
                ra = code[k, 3]
                for j in range(h):
                    D[r, j] = -D[ra, j]
        elif o == OP_ETA:
            V[k] = eta[code[k, 1]]
        elif o == OP_CHI:
            V[k] = chi[code[k, 1]]
            if r >= 0:
                D[r, h - 1] = 1.0             # the state's own column, the last of its width
        elif o == OP_STEER:
            V[k] = steer
        elif o == OP_W:
            V[k] = w[code[k, 1]]
        elif o == OP_GUARD_GE:
            if (V[code[k, 1]] >= V[code[k, 2]]) != (const[k] != 0.0):
                return np.empty(0), np.empty((0, 0)), False
    val, J = _gather_outputs(outputs, cols, V, D, chi.size)
    return val, J, True


@njit(cache=True, inline='always')
def _tangent_mul(D, r, ra, rb, h, x, yv):
    """d(x y) = dx y + x dy into row r (ra, rb: the operands' rows, -1 for none)."""
    if ra >= 0 and rb >= 0:
        for j in range(h):
            D[r, j] = D[ra, j] * yv + x * D[rb, j]
    elif ra >= 0:
        for j in range(h):
            D[r, j] = D[ra, j] * yv
    else:
        for j in range(h):
            D[r, j] = x * D[rb, j]


@njit(cache=True, inline='always')
def _tangent_sub(D, r, ra, rb, h):
    """d(a - b) = da - db into row r (ra -1: a without tangent)."""
    if ra >= 0:
        for j in range(h):
            D[r, j] = D[ra, j] - D[rb, j]
    else:
        for j in range(h):
            D[r, j] = -D[rb, j]


@njit(cache=True, inline='always')
def _tangent_div(D, r, ra, rb, h, q, yv):
    """d(a / b) = (da - q db) / b into row r, q = a / b (ra, rb: -1 for none)."""
    inv = 1.0 / yv
    if ra >= 0 and rb >= 0:
        for j in range(h):
            D[r, j] = (D[ra, j] - q * D[rb, j]) * inv
    elif ra >= 0:
        for j in range(h):
            D[r, j] = D[ra, j] * inv
    else:
        for j in range(h):
            D[r, j] = -q * D[rb, j] * inv

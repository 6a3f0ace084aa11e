"""Compiled CSV rows: Python's ``'%.10g'`` and ``'%d'``, byte for byte, for a block of rows.

``'%.10g' % x`` is the correctly rounded 10-significant-digit decimal of the binary value of x
(round half to even), printed fixed for decimal exponents -4..9 and with an exponent otherwise,
trailing zeros removed. Here the scaled value ``|x| * 10**k`` (k = 9 - exponent, 0 <= k <= 22,
where ``10**k`` is an exact double) is formed exactly as a sum of two doubles (Dekker's product),
so the rounding decision is exact. Values outside that range (|x| below 1e-13 or from 1e10 on)
are not handled here: the row block is then formatted by Python (``ok`` False), as are blocks
with integer columns that do not hold integers.
"""
from __future__ import annotations

import math

import numpy as np

from .._numba_cache import have_numba, njit

_POW10 = np.array([10.0 ** i for i in range(23)])     # exact doubles (10**22 < 2**53 * 2**22)
_SPLIT = 134217729.0                                  # 2**27 + 1


@njit(cache=True)
def _two_prod(a, b):
    p = a * b
    c = _SPLIT * a
    ah = c - (c - a)
    al = a - ah
    c = _SPLIT * b
    bh = c - (c - b)
    bl = b - bh
    err = ((ah * bh - p) + ah * bl + al * bh) + al * bl
    return p, err


@njit(cache=True)
def _put(buf, pos, s):
    for i in range(len(s)):
        buf[pos + i] = ord(s[i])
    return pos + len(s)


@njit(cache=True)
def _int(buf, pos, v):
    if v < 0:
        buf[pos] = 45            # '-'
        pos += 1
        v = -v
    u = np.uint64(v)
    n = 1
    t = u
    while t >= np.uint64(10):
        t //= np.uint64(10)
        n += 1
    for i in range(n - 1, -1, -1):
        buf[pos + i] = 48 + u % np.uint64(10)
        u //= np.uint64(10)
    return pos + n


@njit(cache=True, inline='always')
def _special(buf, pos, x):
    """'%.10g' % x of x nan, +-inf or +-0 into buf at pos; returns the new pos."""
    if x != x:
        return _put(buf, pos, 'nan')
    if x == np.inf:
        return _put(buf, pos, 'inf')
    if x == -np.inf:
        return _put(buf, pos, '-inf')
    if np.signbit(x):
        return _put(buf, pos, '-0')
    buf[pos] = 48
    return pos + 1


@njit(cache=True, inline='always')
def _exponent_estimate(a):
    """The decimal exponent of a (1e-13 <= a < 1e10), or one below, from its binary exponent."""
    e = int(np.floor((math.frexp(a)[1] - 1) * 0.30102999566398120))
    if e == -14:
        e = -13                                # the estimate's one below; 10**23 is not exact
    return e


@njit(cache=True, inline='always')
def _round_half_even(hi, lo, e):
    """The 10-digit integer D nearest to hi + lo (the exact scaled value, 1e9 <= hi <= 1e10),
    ties to even, and the exponent e (one up where D rounds to 10**10): (D, e)."""
    r = np.floor(hi)
    s = ((hi - r) - 0.5) + lo
    D = np.int64(r)
    if s > 0.0 or (s == 0.0 and D % 2 == 1):
        D += 1
    if D >= 10000000000:
        D = 1000000000
        e += 1
    return D, e


@njit(cache=True, inline='always')
def _ten_digits(D, digits):
    """The ten decimal digits of D (ASCII) into ``digits``; returns the index of the last one
    kept (trailing zeros dropped)."""
    u = np.uint32(D % 100000)               # two 5-digit halves: 32-bit unsigned divisions
    w = np.uint32(D // 100000)
    for i in range(9, 4, -1):
        digits[i] = 48 + u % np.uint32(10)
        u //= np.uint32(10)
        digits[i - 5] = 48 + w % np.uint32(10)
        w //= np.uint32(10)
    last = 9
    while last > 0 and digits[last] == 48:
        last -= 1
    return last


@njit(cache=True, inline='always')
def _fixed_notation(buf, pos, digits, last, e):
    """digits[:last + 1] with decimal exponent e (-4 <= e < 10) in fixed notation; the new pos."""
    if e >= 0:
        for i in range(e + 1):
            buf[pos] = digits[i]
            pos += 1
        if last > e:
            buf[pos] = 46                  # '.'
            pos += 1
            for i in range(e + 1, last + 1):
                buf[pos] = digits[i]
                pos += 1
        return pos
    buf[pos] = 48
    buf[pos + 1] = 46
    pos += 2
    for _ in range(-e - 1):
        buf[pos] = 48
        pos += 1
    for i in range(last + 1):
        buf[pos] = digits[i]
        pos += 1
    return pos


@njit(cache=True, inline='always')
def _exponent_notation(buf, pos, digits, last, e):
    """digits[:last + 1] with decimal exponent e as d.ddde+XX; the new pos."""
    buf[pos] = digits[0]
    pos += 1
    if last > 0:
        buf[pos] = 46
        pos += 1
        for i in range(1, last + 1):
            buf[pos] = digits[i]
            pos += 1
    buf[pos] = 101                         # 'e'
    buf[pos + 1] = 45 if e < 0 else 43
    pos += 2
    ee = -e if e < 0 else e
    if ee < 10:
        buf[pos] = 48
        pos += 1
    return _int(buf, pos, ee)


@njit(cache=True)
def _g10(buf, pos, x, pow10, digits):
    """'%.10g' % x into buf at pos; returns (new pos, ok)."""
    if x != x or x == np.inf or x == -np.inf or x == 0.0:
        return _special(buf, pos, x), True
    a = abs(x)
    if a < 1e-13 or a >= 1e10:
        return pos, False
    e = _exponent_estimate(a)
    hi = 0.0
    lo = 0.0
    for _ in range(3):
        k = 9 - e
        if k < 0 or k > 22:
            return pos, False
        hi, lo = _two_prod(a, pow10[k])
        if hi < 1e9:
            e -= 1
        elif hi > 1e10:
            e += 1
        else:
            break
    if hi < 1e9 or hi > 1e10:
        return pos, False
    D, e = _round_half_even(hi, lo, e)
    last = _ten_digits(D, digits)
    if x < 0:
        buf[pos] = 45
        pos += 1
    if -4 <= e < 10:
        return _fixed_notation(buf, pos, digits, last, e), True
    return _exponent_notation(buf, pos, digits, last, e), True


@njit(cache=True)
def _rows(arr, is_int, exact_col, exact, pow10):
    K, C = arr.shape
    buf = np.empty(K * (C * 24 + 1), np.uint8)
    digits = np.empty(10, np.uint8)
    pos = 0
    for i in range(K):
        for j in range(C):
            if j:
                buf[pos] = 44                  # ','
                pos += 1
            if j == exact_col:
                pos = _int(buf, pos, exact[i])
            elif is_int[j]:
                v = arr[i, j]
                if v != v or v != np.floor(v) or abs(v) > 9.0e15:
                    return buf[:0], False
                pos = _int(buf, pos, np.int64(v))
            else:
                pos, ok = _g10(buf, pos, arr[i, j], pow10, digits)
                if not ok:
                    return buf[:0], False
        buf[pos] = 10                          # '\n'
        pos += 1
    return buf[:pos], True


def format_rows(arr: np.ndarray, is_int: np.ndarray, exact_col: int, exact: np.ndarray) -> bytes | None:
    """The CSV lines of ``arr`` (``'%d'`` where ``is_int``, else ``'%.10g'``; column
    ``exact_col`` printed from the int64 ``exact`` instead), or None where Python must do it
    (always without numba: interpreted, this loop is slower than Python's formatting)."""
    if not have_numba():
        return None
    out, ok = _rows(np.ascontiguousarray(arr, dtype=np.float64), np.asarray(is_int, dtype=np.bool_), int(exact_col),
                    np.asarray(exact, dtype=np.int64), _POW10)
    return out.tobytes() if ok else None


def format_values(x: np.ndarray) -> list[str | None]:
    """``'%.10g' % v`` of each value (None where the compiled path declines); for tests."""
    out = []
    buf = np.empty(32, np.uint8)
    digits = np.empty(10, np.uint8)
    for v in np.asarray(x, dtype=np.float64).tolist():
        pos, ok = _g10(buf, 0, v, _POW10, digits)
        out.append(buf[:pos].tobytes().decode('ascii') if ok else None)
    return out

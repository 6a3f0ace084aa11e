"""Compiled walk over the records of a decompressed MCAP chunk (numba; used by mcapio's reader)."""
from __future__ import annotations

import numpy as np

from .._numba_cache import have_numba, njit

if not have_numba():        # interpreted, this walk is slower than mcapio's own record loop
    raise ImportError('the compiled record walker needs numba')


@njit(cache=True)
def walk_records(buf, partial):
    """Record boundaries of a chunk's records: op, body start, body end, and for message
    records channel id and log time. status 0: all records complete; 1: a record
    header is cut at ``where``; 2: a record of ``length`` bytes runs past the chunk at
    ``where``; 3: a message record's fixed fields run past the chunk. With ``partial``
    a cut record just ends the walk (status 0)."""
    n = buf.shape[0]
    cap = n // 9 + 1
    ops = np.empty(cap, np.uint8)
    starts = np.empty(cap, np.int64)
    ends = np.empty(cap, np.int64)
    chans = np.zeros(cap, np.int64)
    times = np.zeros(cap, np.uint64)
    k = 0
    p = 0
    status = 0
    where = 0
    length = np.uint64(0)
    while p < n:
        if p + 9 > n:
            if not partial:
                status, where = 1, p
            break
        op = buf[p]
        ln = np.uint64(0)
        for i in range(8):
            ln |= np.uint64(buf[p + 1 + i]) << np.uint64(8 * i)
        b = p + 9
        if ln > np.uint64(n - b):
            if not partial:
                status, where, length = 2, p, ln
            break
        e = b + np.int64(ln)
        if op == 0x05:
            if b + 22 > n:
                status, where = 3, p
                break
            chans[k] = np.int64(buf[b]) | (np.int64(buf[b + 1]) << 8)
            t = np.uint64(0)
            for i in range(8):
                t |= np.uint64(buf[b + 6 + i]) << np.uint64(8 * i)
            times[k] = t
        ops[k] = op
        starts[k] = b
        ends[k] = e
        k += 1
        p = e
    return ops[:k], starts[:k], ends[:k], chans[:k], times[:k], status, where, length

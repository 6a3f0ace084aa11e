"""Small dense linear algebra for the compiled filter: plain loops, no BLAS or LAPACK call overhead
and no exception machinery at these sizes (a few states and sensors)."""
from __future__ import annotations

import numpy as np

from .._numba_cache import njit


@njit(cache=True)
def matmul(A, B):
    """A @ B for small matrices (plain loops: no BLAS call overhead at these sizes)."""
    a, b = A.shape
    c = B.shape[1]
    C = np.zeros((a, c))
    for i in range(a):
        for k in range(b):
            aik = A[i, k]
            for j in range(c):
                C[i, j] += aik * B[k, j]
    return C


@njit(cache=True)
def sandwich(A, P):
    """A P A^T, symmetric by construction."""
    AP = matmul(A, P)
    a, b = A.shape
    C = np.empty((a, a))
    for i in range(a):
        for j in range(i + 1):
            v = 0.0
            for k in range(b):
                v += AP[i, k] * A[j, k]
            C[i, j] = v
            C[j, i] = v
    return C


@njit(cache=True)
def gather(A, rows, cols):
    """A[rows][:, cols]."""
    C = np.empty((rows.size, cols.size))
    for i in range(rows.size):
        for j in range(cols.size):
            C[i, j] = A[rows[i], cols[j]]
    return C


@njit(cache=True)
def cholesky(A):
    """Lower Cholesky factor of a small symmetric matrix, and whether it is positive definite
    (plain loops: no exception machinery, no LAPACK call overhead at these sizes)."""
    n = A.shape[0]
    L = np.zeros((n, n))
    for j in range(n):
        d = A[j, j]
        for k in range(j):
            d -= L[j, k] * L[j, k]
        if not d > 0.0:
            return L, False
        L[j, j] = np.sqrt(d)
        for i in range(j + 1, n):
            v = A[i, j]
            for k in range(j):
                v -= L[i, k] * L[j, k]
            L[i, j] = v / L[j, j]
    return L, True


@njit(cache=True)
def cho_solve(L, B):
    """Solve (L L^T) X = B for X, B of shape (n, k)."""
    n = L.shape[0]
    X = B.copy()
    k = X.shape[1]
    for c in range(k):
        for i in range(n):
            v = X[i, c]
            for j in range(i):
                v -= L[i, j] * X[j, c]
            X[i, c] = v / L[i, i]
        for i in range(n - 1, -1, -1):
            v = X[i, c]
            for j in range(i + 1, n):
                v -= L[j, i] * X[j, c]
            X[i, c] = v / L[i, i]
    return X

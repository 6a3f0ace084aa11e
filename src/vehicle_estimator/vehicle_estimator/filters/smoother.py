"""Extended Rauch-Tung-Striebel smoother over the forward pass of the EKF (issue 23).

The forward filter (``ekf.py``, ``compiled.py``) propagates the decorrelated model (18)

    chi_k+1 = phi(chi_k) + T S R^-1 [y_k - h(chi_k)] + w_k,    E(w w^T) = T^2 (Q - S R^-1 S^T)

whose noise w_k is uncorrelated with every sensor error: y_k is a known input of the step once
it is in, so the model is Markov in chi with the transition Jacobian Phi_d = Phi - T S R^-1 H.
The smoother therefore runs the standard RTS recursion backwards with the very Phi_d, chi_k+1(-)
and P_k+1(-) the forward pass used (``ekf.Priors``), so S enters exactly as it did forward:

    G_k      = P_k(+) Phi_d,k+1^T P_k+1(-)^-1
    chi_k^s  = chi_k(+) + G_k (chi_k+1^s - chi_k+1(-))
    P_k^s    = P_k(+) + G_k (P_k+1^s - P_k+1(-)) G_k^T

from chi_N^s = chi_N(+). Where sample k+1 was not propagated to (a reset, a re-initialisation, a
new segment: Phi_d is NaN there) the chain breaks and chi_k^s starts again from chi_k(+).

``StreamSmoother`` runs it segment-wise with overlap, so memory stays bounded on long logs:
with ``lag`` L and ``window`` W steps it buffers the forward pass until W + L steps are in, smooths
the buffer backwards from its last filtered step and releases all but the last L, which stay
for the next pass. A released step k is the exact RTS estimate given the samples up to the end
of its buffer: at least L, at most W + L - 1 samples after k (the log's last steps: fewer).
"""
from __future__ import annotations

import numpy as np

from .._numba_cache import njit
from ._linalg import matmul, sandwich
from .ekf import Priors


def gains(P_post: np.ndarray, prior: Priors) -> np.ndarray:
    """G_k = P_k(+) Phi_d,k+1^T P_k+1(-)^-1 for k < N-1, (N-1, n, n); NaN rows where the chain breaks."""
    Pf, Phi, Pp = P_post[:-1], prior.Phi[1:], prior.P[1:]
    G = np.full_like(Pf, np.nan)
    ok = np.isfinite(Phi).all(axis=(1, 2))
    if ok.any():      # G^T = P(-)^-1 Phi_d P(+), both P symmetric
        G[ok] = np.swapaxes(np.linalg.solve(Pp[ok], Phi[ok] @ Pf[ok]), 1, 2)
    return G


@njit(cache=True)
def _backward(chi_post, P_post, chi_prior, P_prior, G, chi_end, P_end):
    """The RTS recursion backwards from (chi_end, P_end) at the last row (see the module)."""
    N, n = chi_post.shape
    chi_s = np.empty_like(chi_post)
    P_s = np.empty_like(P_post)
    chi_s[N - 1] = chi_end
    P_s[N - 1] = P_end
    for k in range(N - 2, -1, -1):
        if not np.isfinite(G[k, 0, 0]):
            chi_s[k] = chi_post[k]
            P_s[k] = P_post[k]
            continue
        Gk = G[k]
        dP = P_s[k + 1] - P_prior[k + 1]
        GdG = sandwich(Gk, dP)
        for i in range(n):
            v = 0.0
            for j in range(n):
                v += Gk[i, j] * (chi_s[k + 1, j] - chi_prior[k + 1, j])
            chi_s[k, i] = chi_post[k, i] + v
            for j in range(n):
                P_s[k, i, j] = P_post[k, i, j] + GdG[i, j]
    return chi_s, P_s


def rts(chi_post: np.ndarray, P_post: np.ndarray, prior: Priors) -> tuple[np.ndarray, np.ndarray]:
    """The smoothed states (N, n) and covariances (N, n, n) of a forward pass held in memory:
    chi_k(+), P_k(+) and its ``Priors``."""
    chi_post = np.ascontiguousarray(chi_post, dtype=float)
    P_post = np.ascontiguousarray(P_post, dtype=float)
    if len(chi_post) == 0:
        return chi_post.copy(), P_post.copy()
    G = gains(P_post, prior)
    return _backward(chi_post, P_post, np.ascontiguousarray(prior.chi), np.ascontiguousarray(prior.P), G,
                     chi_post[-1].copy(), P_post[-1].copy())


class StreamSmoother:
    """``rts`` over a forward pass that arrives in blocks, segment-wise with overlap (see the
    module): ``push`` a block, get back the smoothed rows that are final, in order; ``finish``
    returns the rest. At most ``window + lag`` steps (plus one block) are held."""

    def __init__(self, lag: int, window: int) -> None:
        if lag < 0 or window < 1:
            raise ValueError(f'lag must be >= 0 and window >= 1 steps, got {lag}, {window}')
        self.lag, self.window = int(lag), int(window)
        self._parts: list[tuple[np.ndarray, np.ndarray, Priors]] = []
        self._held = 0

    def push(self, chi_post: np.ndarray, P_post: np.ndarray, prior: Priors) -> tuple[np.ndarray, np.ndarray]:
        self._parts.append((np.asarray(chi_post, float), np.asarray(P_post, float), prior))
        self._held += len(chi_post)
        if self._held < self.window + self.lag:
            return self._none()
        return self._release(self._held - self.lag)

    def finish(self) -> tuple[np.ndarray, np.ndarray]:
        """The rows still held, smoothed with the samples there are."""
        return self._release(self._held) if self._held else self._none()

    def _none(self) -> tuple[np.ndarray, np.ndarray]:
        if not self._parts:
            return np.empty((0, 0)), np.empty((0, 0, 0))
        n = self._parts[0][0].shape[1]
        return np.empty((0, n)), np.empty((0, n, n))

    def _release(self, count: int) -> tuple[np.ndarray, np.ndarray]:
        chi = np.concatenate([p[0] for p in self._parts])
        P = np.concatenate([p[1] for p in self._parts])
        prior = Priors.joined([p[2] for p in self._parts])
        chi_s, P_s = rts(chi, P, prior)
        self._parts = [(chi[count:], P[count:], prior[count:])] if count < len(chi) else []
        self._held = len(chi) - count
        return chi_s[:count], P_s[:count]

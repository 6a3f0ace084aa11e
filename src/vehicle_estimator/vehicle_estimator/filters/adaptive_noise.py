"""On-line estimation of R and of the vehicle states' part of Q from the innovations
(``noise.adaptive``; the equations and references are in docs/observer_model.md, "Adaptive
noise"). Used by ``Estimator``, the same rule live and offline.

Covariance matching (Mehra 1972; Mohamed & Schwarz 1999) in the recursive form of Sage & Husa
(1969) with a forgetting factor b = exp(-T / memory), per sensor j and per vehicle state i:

    R_jj  <- b R_jj + (1 - b) [min(nu_j^2, c1 S_jj) - (S_jj - R_jj)]       (S_jj - R_jj = (H P(-) H^T)_jj)
    Qd_ii <- b Qd_ii + (1 - b) [Qd_ii + (w dchi_i^2 - (P(-) - P(+))_ii) / T^2]

with nu the innovation, S = H P(-) H^T + R its covariance, dchi = chi(+) - chi(-) = K nu the
state correction, P(-) - P(+) = K S K^T its expected second moment, Qd the decorrelated
intensity Q - S R^-1 S^T, c1 the 99.99 % chi-square quantile of one dof (a reading beyond it
counts as that far: an outlier moves the estimate by a bounded step) and w = min(1, c_d / NIS)
for the sample's dof d. Each sample weighs as the information it carries: a reading
(R_jj / S_jj)^2 (var of its term 2 S_jj^2), divided by that weight's own forgotten mean so that
``prior`` and ``memory`` stay seconds of typical readings; a state min(1, T^2 Qd_ii /
(P(-) - P(+))_ii)^2. So the first samples of a run, whose P(-) is the initial covariance, say
little about either. Both fixed points are a consistent filter: E[nu_j^2] = S_jj and
E[dchi dchi^T] = K S K^T. The configured R is the start, weighted as ``prior`` seconds of data
and forgotten like them. The Q recursion is relative (Q_used plus an excess): any split of the
innovations' excess between R and Q that makes them consistent is a fixed point of both, as
lag-0 statistics cannot tell the two apart (Mehra 1972), and the path decides. So the
configured Q is a prior that is never forgotten, with the weight of a full memory (memory / T
samples): Q moves off it only by an excess that persists, about halfway to the value that
alone would make the filter consistent. Each estimate stays within [floor, ceiling] times its
configured value.

The estimates reach the filter every ``interval`` seconds as scalings of the configured
matrices, R = E R0 E, Q = D Q0 D, S = D S0 E (E, D diagonal; the parameter states' rows of D
are 1): the correlations, and the positive semi-definiteness of [[Q, S], [S^T, R]], are kept.
A sample adds nothing (and forgets nothing) while the filter is unusable: a reset, a divergence
and the monitor's window after it, a physically impossible state, or an input the guard
replaced. A divergence puts every estimate below its configured value back to it
(``recovered``). The prior state and covariance the filter had at each sample are recomputed
with its own propagation (``compiled._propagation``) from the previous posterior: the filter's
output does not carry them.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.stats import chi2

from .._numba_cache import njit
from ..model.observer import N_BASE_STATES
from ._arguments import unpack_constants
from .compiled import _propagation
from .noise import NoiseMatrices

#: the chi-square probability beyond which a reading (1 dof) or a sample (its dof) counts as an outlier
OUTLIER_PROBABILITY = 0.9999


@dataclass(frozen=True)
class AdaptiveOptions:
    R: bool = True                   # estimate R (per sensor)
    Q: bool = True                   # estimate the vehicle states' part of Q (per state)
    memory: float = 20.0             # s: the forgetting time constant, b = exp(-T / memory)
    prior: float = 2.0               # s of data the configured matrices count as at the start
    floor: float = 1e-4              # each variance at least floor x, at most ceiling x its configured value
    ceiling: float = 100.0
    interval: float = 1.0            # s between two updates of the filter's matrices

    def __post_init__(self) -> None:
        for key in ('memory', 'prior', 'floor', 'ceiling', 'interval'):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0):
                raise ValueError(f'{key} must be a positive number, got {v!r}')
        if not self.floor <= 1.0 <= self.ceiling:
            raise ValueError(f'floor ({self.floor:g}) must be at most 1 and ceiling ({self.ceiling:g}) at least 1')
        if not (self.R or self.Q):
            raise ValueError('R and Q are both off: set noise.adaptive to false instead')


@dataclass
class BlockStatistics:
    """What the adaptation reads of N samples of the filter (rows of ``BlockResult``)."""

    chi: np.ndarray                  # (N, n) chi_k(+)
    P: np.ndarray                    # (N, n, n) P_k(+)
    Y: np.ndarray                    # (N, m) the readings the filter had
    used: np.ndarray                 # (N, m)
    innovation: np.ndarray           # (N, m), NaN where not used
    innovation_var: np.ndarray       # (N, m) diagonal of S = H P(-) H^T + R
    nis: np.ndarray                  # (N,)
    dof: np.ndarray                  # (N,)
    U: np.ndarray                    # (N, N_INPUTS): model.system.INPUT_NAMES
    hold: np.ndarray                 # (N,) the sample adds nothing
    fresh: np.ndarray                # (N,) chi_k(-) was propagated from row k-1 (from the last row before, k = 0)


class NoiseAdapter:
    """The running estimates of one filter, from the configured matrices ``noise``."""

    def __init__(self, noise: NoiseMatrices, options: AdaptiveOptions) -> None:
        self.o = options
        self.base = noise
        T = noise.T
        self.b = math.exp(-T / options.memory)
        self.W = max(1, int(round(options.interval / T)))
        self.r0 = np.diag(noise.R).copy()
        nb = min(N_BASE_STATES, noise.n)
        Qdec = noise.Q - noise.S @ np.linalg.solve(noise.R, noise.S.T)
        self.qd0 = np.diag(Qdec)[:nb].copy()
        #: where a vehicle state's decorrelated intensity is zero it cannot be scaled: not estimated
        self.q_free = options.Q & (self.qd0 > 0.0)
        self.c1 = float(chi2.ppf(OUTLIER_PROBABILITY, 1))
        self.c_nis = np.r_[np.inf, chi2.ppf(OUTLIER_PROBABILITY, np.arange(1, noise.m + 1))]
        self.held_samples = 0
        self.samples = 0
        self.bound_samples = np.zeros(noise.m + nb, np.int64)     # samples at the floor or ceiling (R, then Q)
        self.reset()

    def reset(self) -> None:
        """Back to the configured matrices (a restart of the filter, not a recovery)."""
        w0, wq = self.o.prior / self.base.T, self.o.memory / self.base.T
        m, nq = len(self.r0), len(self.qd0)
        # R's prior is forgotten like data; Q's stays, with the weight of a full memory (see the module)
        self.num = np.r_[self.r0 * w0, np.zeros(nq)]
        self.den = np.r_[np.full(m, w0), np.zeros(nq)]
        # the running mean of each sensor's (R/S)^2, started at 1 (S = R) with the prior's weight
        self.share = np.r_[np.full(m, w0), np.full(m, w0)]
        self.keep_num = np.r_[np.zeros(m), self.qd0 * wq]
        self.keep_den = np.r_[np.zeros(m), np.full(nq, wq)]
        self.r_scale = np.ones(len(self.r0))
        self.q_scale = np.ones(len(self.qd0))
        self._n = 0
        self._last: tuple | None = None
        self._hold_left = 0

    def span(self) -> int:
        """Samples to the next update of the filter's matrices."""
        return self.W - self._n

    def recovered(self, hold_samples: int) -> NoiseMatrices:
        """The filter was re-initialised: nothing before it is a prior, and the next
        ``hold_samples`` add nothing (the monitor's window to judge it again). A diverged filter
        was overconfident, so every variance estimated below its configured value goes back to it
        (those above are kept: a configured matrix that was too small is what adaptation is for);
        returns the matrices to run with from now on."""
        self._last = None
        self._hold_left = int(hold_samples)
        configured = np.r_[self.r0, self.qd0]
        est = (self.keep_num + self.num) / (self.keep_den + self.den)
        low = est < configured
        self.num[low] = configured[low] * (self.keep_den[low] + self.den[low]) - self.keep_num[low]
        self.r_scale = np.maximum(self.r_scale, 1.0)
        self.q_scale = np.maximum(self.q_scale, 1.0)
        return self.matrices()

    def observe(self, s: BlockStatistics, C: np.ndarray, I: np.ndarray) -> NoiseMatrices | None:
        """The next N <= ``span()`` samples, run with the filter's packed constants ``C``, ``I``
        (``_arguments.pack_constants``); the matrices to use from the next sample on at the end
        of an interval, else None."""
        N = len(s.nis)
        if not N:
            return None
        s = BlockStatistics(*(np.ascontiguousarray(a) for a in vars(s).values()))     # as the compiled loop takes them
        hold = s.hold.copy()
        k = min(self._hold_left, N)
        hold[:k] = True
        self._hold_left -= k
        have = self._last is not None and bool(s.fresh[0])
        last = self._last or (s.chi[0], s.P[0], s.Y[0], s.used[0], 0.0, np.zeros(s.U.shape[1] - 1))
        lo, hi = self.o.floor * np.r_[self.r0, self.qd0], self.o.ceiling * np.r_[self.r0, self.qd0]
        free = np.r_[np.full(len(self.r0), self.o.R), self.q_free]
        at_bound = _accumulate(s.chi, s.P, s.Y, s.used, s.innovation, s.innovation_var, s.nis, s.dof,
                               np.ascontiguousarray(s.U[:, 0]), np.ascontiguousarray(s.U[:, 1:]), hold, s.fresh,
                               *last, have, self.r0 * self.r_scale, self.qd0 * self.q_scale, self.b, self.c1,
                               self.c_nis, self.num, self.den, self.keep_num, self.keep_den, self.share, lo, hi,
                               free, C, I)
        self.bound_samples += at_bound
        self.samples += N
        self.held_samples += int(hold.sum())
        self._last = (s.chi[-1], s.P[-1], s.Y[-1], s.used[-1], float(s.U[-1, 0]), s.U[-1, 1:].copy())
        self._n += N
        if self._n < self.W:
            return None
        self._n = 0
        est = (self.keep_num + self.num) / (self.keep_den + self.den)
        m = len(self.r0)
        self.r_scale = np.where(free[:m], est[:m] / self.r0, 1.0)
        self.q_scale = np.where(free[m:], est[m:] / np.where(self.q_free, self.qd0, 1.0), 1.0)
        return self.matrices()

    def matrices(self) -> NoiseMatrices:
        """The configured matrices scaled to the current estimates (see the module)."""
        nm = self.base
        e = np.sqrt(self.r_scale)
        d = np.ones(nm.n)
        d[:len(self.q_scale)] = np.sqrt(self.q_scale)
        return NoiseMatrices(nm.state_names, nm.sensor_names, nm.Q * np.outer(d, d), nm.R * np.outer(e, e),
                             nm.S * np.outer(d, e), nm.T, 'adapted', dict(nm.meta), nm.propagation)

    def summary(self) -> dict:
        """The adapted standard deviations against the configured ones, the share of held samples
        and of samples at a bound."""
        share = self.bound_samples / max(self.samples, 1)
        names = self.base.sensor_names + self.base.state_names[:len(self.qd0)]
        return {'sigma_ratio': {n: round(float(math.sqrt(v)), 4) for n, v in
                                zip(names, np.r_[self.r_scale, self.q_scale])},
                'held_share': round(self.held_samples / max(self.samples, 1), 4),
                'at_bound_share': {n: round(float(share[i]), 4) for i, n in enumerate(names) if share[i] > 0}}


@njit(cache=True)
def _accumulate(chi, P, Y, used, innov, S_diag, nis, dof, steer, w, hold, fresh, prev_chi, prev_P, prev_y, prev_used,
                prev_steer, prev_w, have_prev, R_diag, qd_diag, b, c1, c_nis, num, den, keep_num, keep_den, share, lo, hi,
                free, C, I):
    """The recursions of the module over N samples, in place on the running sums ``num``, ``den``
    (R's m entries, then the vehicle states'); ``R_diag``, ``qd_diag``: the matrices in effect.
    Returns, per entry, the samples whose estimate was held at ``lo`` or ``hi``."""
    (eta_base, adapted, opt, sens, Q, R, S, T, frozen, plo, phi, lower, upper, corr_mode, gate, max_step_rho, max_sub,
     p_max, limits, SRinv_all, Qdec_all, method, input_rule, tape) = unpack_constants(C, I)
    N, m = Y.shape
    nq = qd_diag.size
    at_bound = np.zeros(m + nq, np.int64)
    for k in range(N):
        ok_prev = have_prev if k == 0 else fresh[k]
        if k > 0:
            prev_chi, prev_P, prev_y, prev_used, prev_steer, prev_w = (chi[k - 1], P[k - 1], Y[k - 1], used[k - 1],
                                                                       steer[k - 1], w[k - 1])
        if hold[k] or dof[k] == 0:
            continue
        for j in range(m):
            if used[k, j] and free[j]:
                s = S_diag[k, j]
                x = min(innov[k, j] ** 2, c1 * s) - (s - R_diag[j])          # (H P(-) H^T)_jj = S_jj - R_jj
                g = (R_diag[j] / s) ** 2                  # var(x) = 2 S^2: x's information relative to S = R
                share[j] = b * share[j] + g
                share[m + j] = b * share[m + j] + 1.0
                _fold(num, den, keep_num, keep_den, j, x, g * share[m + j] / share[j], b, lo, hi, at_bound)
        if not ok_prev:
            continue
        x_prior, P_prior, _ = _propagation(prev_chi, prev_P, prev_y, prev_used, prev_steer, prev_w, steer[k], w[k],
                                        eta_base, adapted, opt, sens, Q, R, S, T, frozen, corr_mode, max_step_rho,
                                        max_sub, SRinv_all, Qdec_all, method, input_rule, tape)
        wk = min(1.0, c_nis[dof[k]] / nis[k]) if nis[k] > 0.0 else 1.0
        for i in range(nq):
            if free[m + i]:
                d = chi[k, i] - x_prior[i]
                dP = P_prior[i, i] - P[k, i, i]
                x = qd_diag[i] + (wk * d * d - dP) / (T * T)
                _fold(num, den, keep_num, keep_den, m + i, x, min(1.0, T * T * qd_diag[i] / dP) ** 2 if dP > 0.0
                      else 1.0, b, lo, hi, at_bound)
    return at_bound


@njit(cache=True)
def _fold(num, den, keep_num, keep_den, i, x, weight, b, lo, hi, at_bound):
    """One sample x with ``weight`` into the mean (keep_num[i] + num[i]) / (keep_den[i] + den[i])
    whose num, den are forgotten by b, held within [lo[i], hi[i]]."""
    num[i] = b * num[i] + weight * x
    den[i] = b * den[i] + weight
    d = keep_den[i] + den[i]
    if keep_num[i] + num[i] < lo[i] * d:
        num[i] = lo[i] * d - keep_num[i]
        at_bound[i] += 1
    elif keep_num[i] + num[i] > hi[i] * d:
        num[i] = hi[i] * d - keep_num[i]
        at_bound[i] += 1

"""Is the filter still consistent with its data? The verdict the node and the replay report, and
when to recover a diverged filter (used by ``Estimator``, the same rule live and offline).

Each sample gets one of three verdicts:

* ``consistent``;
* ``suspect``: the NIS summed over the last ``window`` seconds is beyond its ``probability``
  chi-square quantile (the innovations are larger than the filter's covariance says), or the
  state is physically impossible: the forward speed off the wheel speed by more than the tyres
  can slip (|u - w| > max(``slip_limit``, ``slip_fraction`` |w|)), a sideslip beyond
  ``max_sideslip``, or a lateral acceleration |r u| beyond ``max_lateral`` times mu g;
* ``diverged``: impossible for ``implausible_after`` seconds, or the NIS beyond its bound for
  ``diverge_after`` seconds: the filter does not come back by itself. The caller then
  re-initialises the vehicle states from the measurements (``Estimator.recover``); another
  divergence is declared ``holdoff`` seconds later at the earliest. A re-initialised filter stays
  ``suspect`` until its window holds enough samples to judge it: nothing has shown it right yet.

A block of samples is judged at once (numpy), with the window and the running counts carried
over from the previous block, so that a block and its samples one at a time give the same
verdicts.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from scipy.stats import chi2

CONSISTENT, SUSPECT, DIVERGED = 0, 1, 2
VERDICTS = ('consistent', 'suspect', 'diverged')
MAX_EVENTS = 20                  # the reasons kept (the counts are complete)


@dataclass(frozen=True)
class MonitorOptions:
    window: float = 2.0
    probability: float = 0.999
    diverge_after: float = 4.0
    implausible_after: float = 0.5
    holdoff: float = 2.0
    slip_limit: float = 3.0          # m/s
    slip_fraction: float = 0.3
    max_sideslip: float = 0.5        # rad
    max_lateral: float = 2.0         # times mu g


@dataclass
class Judgement:
    """The verdicts of a block; ``diverged``: the index of the first sample after which the filter
    must be recovered (None: none), the verdicts after it not judged yet."""

    verdict: np.ndarray              # (N,) CONSISTENT, SUSPECT, DIVERGED
    diverged: int | None
    reason: str = ''


class ConsistencyMonitor:
    def __init__(self, T: float, mu_g: float, options: MonitorOptions | None = None) -> None:
        self.o = options or MonitorOptions()
        self.T, self.mu_g = float(T), float(mu_g)
        self.W = max(1, int(round(self.o.window / T)))
        self.counts = dict.fromkeys(VERDICTS, 0)
        self.recoveries = 0
        self.events: deque[str] = deque(maxlen=MAX_EVENTS)
        self._bounds = np.zeros(1)    # chi2 quantile by whole dof (scipy's ppf costs ~1 ms a call)
        self.reset()

    def reset(self) -> None:
        """Forget the window and the running counts (a new filter: a restart or a recovery)."""
        self._nis = np.zeros(0)
        self._dof = np.zeros(0)
        self._bad_run = 0             # samples in a row with the NIS beyond its bound
        self._odd_run = 0             # samples in a row with an impossible state
        self._holdoff = 0
        self._unproven = False        # re-initialised, the window not yet full enough to judge
        self.verdict = CONSISTENT
        self.why = ''                 # what makes the last sample suspect

    def _bound(self, dof: np.ndarray) -> np.ndarray:
        """The NIS bound of each window's dof (at least 1): a table of chi2.ppf by whole dof, the
        dofs being sums of per-sample counts; a fractional one (never from the filter) is computed."""
        d = np.maximum(dof, 1.0)
        k = np.rint(d).astype(np.int64)
        if not np.array_equal(k, d):
            return chi2.ppf(self.o.probability, d)
        if k.max() >= len(self._bounds):
            self._bounds = chi2.ppf(self.o.probability, np.arange(max(2 * int(k.max()), 64), dtype=float))
        return self._bounds[k]

    def implausible(self, u: np.ndarray, v: np.ndarray, r: np.ndarray, w: np.ndarray) -> np.ndarray:
        o = self.o
        slip = np.abs(u - w) > np.maximum(o.slip_limit, o.slip_fraction * np.abs(w))
        fast = np.abs(u) > 3.0
        beta = fast & (np.abs(np.arctan2(v, np.abs(u))) > o.max_sideslip)
        lateral = np.abs(r * u) > o.max_lateral * self.mu_g
        return np.isfinite(w) & slip | beta | lateral

    def judge(self, nis: np.ndarray, dof: np.ndarray, u: np.ndarray, v: np.ndarray, r: np.ndarray,
              w: np.ndarray) -> Judgement:
        """The verdicts of N samples (their NIS and dof, the corrected u, v, r, the wheel speed w)."""
        nis, dof = np.asarray(nis, dtype=float), np.asarray(dof, dtype=float)
        N = len(nis)
        hist_n = len(self._nis)
        all_nis, all_dof = np.concatenate((self._nis, nis)), np.concatenate((self._dof, dof))
        cn, cd = np.cumsum(np.concatenate(([0.0], all_nis))), np.cumsum(np.concatenate(([0.0], all_dof)))
        end = np.arange(hist_n + 1, hist_n + N + 1)
        start = np.maximum(end - self.W, 0)
        s_nis, s_dof = cn[end] - cn[start], cd[end] - cd[start]
        full = (end - start) >= self.W // 2
        bound = np.where(s_dof > 0, self._bound(s_dof), np.inf)
        bad = full & (s_nis > bound)
        odd = self.implausible(np.asarray(u, float), np.asarray(v, float), np.asarray(r, float), np.asarray(w, float))
        bad_run = _runs(bad, self._bad_run)
        odd_run = _runs(odd, self._odd_run)
        hold = np.maximum(self._holdoff - np.arange(N), 0)
        div = (hold == 0) & ((odd_run >= self.o.implausible_after / self.T) | (bad_run >= self.o.diverge_after / self.T))
        unproven = ~full & self._unproven
        verdict = np.where(bad | odd | unproven, SUSPECT, CONSISTENT)
        first = int(np.argmax(div)) if div.any() else None
        reason = ''
        if first is not None:
            verdict[first] = DIVERGED
            verdict[first + 1:] = CONSISTENT
            if odd[first]:
                reason = (f'physically impossible for {odd_run[first] * self.T:.1f} s (u {u[first]:.3g} m/s against '
                          f'the wheel speed {w[first]:.3g}, v {v[first]:.3g} m/s, r {r[first]:.3g} rad/s)')
            else:
                reason = (f'NIS beyond its {100 * self.o.probability:g} % bound for {bad_run[first] * self.T:.1f} s '
                          f'({s_nis[first]:.3g} over {self.o.window:g} s for {s_dof[first]:.0f} dof)')
        keep = N if first is None else first + 1
        was = np.concatenate(([self.verdict], verdict[:keep - 1])) if keep else np.zeros(0)
        onset = np.flatnonzero((verdict[:keep] == SUSPECT) & (was != SUSPECT) & ~unproven[:keep])
        seen = sum(self.counts.values())           # samples judged before this block: the events' times
        if onset.size:                  # the first onset of the block (the counts have them all)
            k = int(onset[0])
            self.events.append(f'{(seen + k) * self.T:.2f} s: suspect: {self._why(odd, bad, unproven, k)}')
        if first is not None:
            self.events.append(f'{(seen + first) * self.T:.2f} s: diverged: {reason}')
            self.recoveries += 1
        for code, name in enumerate(VERDICTS):
            self.counts[name] += int(np.count_nonzero(verdict[:keep] == code))
        if first is None:
            tail_n, tail_d = all_nis[-self.W:], all_dof[-self.W:]
            self._nis, self._dof = tail_n.copy(), tail_d.copy()
            self._bad_run, self._odd_run = int(bad_run[-1]), int(odd_run[-1])
            self._holdoff = int(max(self._holdoff - N, 0))
            self._unproven = self._unproven and not (N and full[-1])
            self.verdict = int(verdict[-1]) if N else self.verdict
            self.why = self._why(odd, bad, unproven, N - 1) if N and self.verdict == SUSPECT else ''
        else:
            self.reset()
            self._holdoff = int(math.ceil(self.o.holdoff / self.T))
            self._unproven = True
            self.verdict = DIVERGED
            self.why = reason
        return Judgement(verdict, first, reason)

    def _why(self, odd: np.ndarray, bad: np.ndarray, unproven: np.ndarray, k: int) -> str:
        if odd[k]:
            return 'physically impossible state'
        if bad[k]:
            return f'NIS beyond its {100 * self.o.probability:g} % bound'
        return 're-initialised, not judged yet'

    def summary(self) -> dict:
        total = max(sum(self.counts.values()), 1)
        return {'verdict': VERDICTS[self.verdict], 'samples': dict(self.counts),
                'suspect_share': self.counts['suspect'] / total, 'recoveries': self.recoveries,
                'events': list(self.events)}


def _runs(flag: np.ndarray, carry: int) -> np.ndarray:
    """The length of the run of True ending at each sample, continuing a run of ``carry``."""
    out = np.empty(len(flag), dtype=np.int64)
    run = carry
    for k, f in enumerate(flag):
        run = run + 1 if f else 0
        out[k] = run
    return out


#: the per-step quantile at which ``clipped_nis`` clips
CLIP_PROBABILITY = 0.99


def clipped_nis(nis: np.ndarray, dof: np.ndarray, p: float = CLIP_PROBABILITY) -> tuple[float, float]:
    """(sum of min(NIS_k, q_k), its expectation for a consistent filter) over steps with dof_k > 0,
    q_k the chi-square(dof_k) quantile p: E[min(X, q)] = d F_{d+2}(q) + q (1 - F_d(q)) for X ~
    chi-square(d). Their ratio is 1 for a filter whose Q, R fit the data, as the mean NIS over
    its dof is, but a few steps that the model does not describe at all (a wheel spinning, a
    kerb) count no more than q: it is the robust figure of the noise design's calibration."""
    dof = np.asarray(dof, dtype=np.int64)
    used = dof > 0
    d = dof[used]
    q = chi2.ppf(p, d)
    got = float(np.minimum(np.asarray(nis, dtype=float)[used], q).sum())
    return got, float((d * chi2.cdf(q, d + 2) + q * chi2.sf(q, d)).sum())

"""Maximum-likelihood (prediction-error) fit of vehicle parameters over a whole log (issue 23).

For fixed parameters eta the non-adaptive EKF turns the log into innovations nu_k with
covariances S_k (its used sensors); for Gaussian errors their likelihood is the likelihood of
the data (the prediction-error decomposition), so

    J(eta) = 1/2 sum_k [ log det S_k + nu_k^T S_k^-1 nu_k + m_k log 2 pi ]

is minimised over the chosen parameters with scipy's bounded L-BFGS-B in scaled coordinates
theta = eta / eta_start (a parameter that starts at 0, a sensor's offset, in units of
``ZERO_START_UNIT`` of its physical range: eta = (theta - 1) unit). The filter is the configured
one (``Estimator.run_block``: the compiled block path, the input guard, the consistency monitor),
without adapted parameters and with its noise matrices held (no adaptive noise). Its 1 sigma
follows from the Hessian of J at the optimum (central differences): cov = H^-1, the
Cramer-Rao bound. A sample the filter had to discard (a reset or a recovery) counts as
``DISCARD_NIS`` per sensor, so that a parameter set cannot gain likelihood by diverging.

Identifiability: the eigenvalues of the Hessian in relative coordinates (for a parameter that
starts at 0, relative to its value or at least its unit) give the 1 sigma along each principal
direction; a direction with more than ``FLAT_RSD`` of relative 1 sigma is flat (the log does not
determine that combination), pairs correlated beyond ``STRONG_CORRELATION`` are named.
"""
from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from ..model import PARAM_NAMES
from ..model.parameters import SPECS, valid_names_hint
from .errors import FitError

#: per sensor, what a discarded sample costs in J (chi-square 1 dof at 99.99 %, squared innovations)
DISCARD_NIS = 15.1
FLAT_RSD = 0.1               # relative 1 sigma beyond which a principal direction is flat
STRONG_CORRELATION = 0.95
HESSIAN_STEP = 2e-3          # relative step of the central differences
SEARCH_RANGE = (0.25, 4.0)   # the search box about the start value (times), within the physical bounds
AT_BOUND = 1e-6              # a fitted value this close to its search box's edge (of the box's width) ended there
ZERO_START_UNIT = 0.01       # of a parameter's physical range: its coordinate's unit when it starts at 0


@dataclass
class Segment:
    """The filter's inputs over one segment of the log's timeline."""

    Y: np.ndarray          # (N, m), NaN where missing
    steer: np.ndarray      # (N,)
    w: np.ndarray          # (N,)
    w_free: np.ndarray | None = None     # (N,), NaN where not given


@dataclass
class FitResult:
    names: tuple[str, ...]
    start: np.ndarray
    values: np.ndarray
    std: np.ndarray
    covariance: np.ndarray
    correlation: np.ndarray
    nll_start: float
    nll: float
    steps: int
    evaluations: int
    converged: bool
    message: str
    identifiability: dict = field(default_factory=dict)
    slices: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)   # name -> (values, J - J_min)

    def as_dict(self) -> dict:
        """For the report (fit.yaml)."""
        return {'parameters': {n: {'value': float(v), 'std': float(s), 'start': float(s0),
                                   'relative_std': float(s / abs(v)) if v else math.inf}
                               for n, v, s, s0 in zip(self.names, self.values, self.std, self.start)},
                'correlation': {a: {b: round(float(self.correlation[i, j]), 4) for j, b in enumerate(self.names)}
                                for i, a in enumerate(self.names)},
                'negative_log_likelihood': {'start': float(self.nll_start), 'optimum': float(self.nll)},
                'steps': self.steps, 'evaluations': self.evaluations, 'converged': self.converged,
                'optimizer': self.message, 'identifiability': self.identifiability}


class Likelihood:
    """J(eta) of the configured non-adaptive filter over ``segments`` (see the module)."""

    def __init__(self, config, noise, segments: Sequence[Segment], names: Sequence[str]) -> None:
        unknown = [n for n in names if n not in PARAM_NAMES]
        if unknown or not names:
            raise FitError(f'parameters {unknown or "(none)"}: '
                           f'{valid_names_hint(unknown[0]) if unknown else "name at least one"}')
        if len(set(names)) != len(names):
            raise FitError(f'parameters listed twice: {list(names)}')
        # fixed parameters and fixed noise matrices: J is then a function of the parameters alone
        self.config = dataclasses.replace(config, adapted=[], adaptation_gate=None, adaptive_noise=None)
        self.noise = noise
        self.segments = [s for s in segments if len(s.w)]
        if not self.segments:
            raise FitError('the log has no steps to fit to')
        self.names = tuple(names)
        self.index = np.array([PARAM_NAMES.index(n) for n in names])
        self.start = np.asarray(config.eta, dtype=float)[self.index].copy()
        width = np.array([SPECS[n].upper - SPECS[n].lower for n in names])
        #: the unit of each coordinate theta: the start value, or a share of the range for a start at 0
        self.unit = np.where(self.start != 0.0, self.start, ZERO_START_UNIT * width)
        self.evaluations = 0
        self._made: list | None = None
        self.steps = sum(len(s.w) for s in self.segments)

    def values(self, theta: np.ndarray) -> np.ndarray:
        """The parameter values at the scaled coordinates ``theta`` (1 at the start)."""
        theta = np.asarray(theta, dtype=float)
        return np.where(self.start != 0.0, theta * self.start, (theta - 1.0) * self.unit)

    def coordinates(self, values: np.ndarray) -> np.ndarray:
        """The scaled coordinates of parameter ``values`` (``values``' inverse)."""
        values = np.asarray(values, dtype=float)
        return np.where(self.start != 0.0, values / self.unit, values / self.unit + 1.0)

    def eta(self, values: np.ndarray) -> np.ndarray:
        eta = np.array(self.config.eta, dtype=float)
        eta[self.index] = values
        return eta

    def __call__(self, values: np.ndarray) -> float:
        """J at the parameter values (in the units of the configuration)."""
        self.evaluations += 1
        total = 0.0
        for seg, est in zip(self.segments, self._estimators(values)):
            blk = est.run_block(seg.Y, seg.steer, seg.w, w_free=seg.w_free)
            dof = np.asarray(blk.dof)
            c = dof > 0
            total += 0.5 * float(np.sum(blk.logdet[c] + blk.nis[c] + dof[c] * math.log(2 * math.pi)))
            discarded = ~c & np.isfinite(seg.Y).any(axis=1)
            total += 0.5 * DISCARD_NIS * float(np.isfinite(seg.Y[discarded]).sum())
        return total

    def _estimators(self, values: np.ndarray) -> list:
        """One filter per segment at ``values``, restarted: built once and given the new
        parameters in place (the recorded model takes them at run time), except where mu is
        fitted, which the input guard and the consistency monitor read when they are made."""
        from ..estimator import Estimator
        eta = self.eta(values)
        if self._made is None or 'mu' in self.names:
            cfg = dataclasses.replace(self.config, eta=eta)
            self._made = [Estimator(cfg, self.noise) for _ in self.segments]
        for est in self._made:
            est.system.eta[:] = eta
            est.ekf.parameters_changed()
            est.reset()
        return self._made

    def bounds(self) -> list[tuple[float, float]]:
        """The search box in scaled coordinates: ``SEARCH_RANGE`` about the start, within the
        physical bounds; for a parameter that may take either sign (roll steer, camber, Ixz, E,
        ...) its whole physical range, which a box about the start could not cross zero in."""
        box = []
        for n, s in zip(self.names, self.start):
            spec = SPECS[n]
            if spec.lower < 0.0 < spec.upper or s == 0.0:
                box.append((spec.lower, spec.upper))
            else:
                lo, hi = sorted((SEARCH_RANGE[0] * s, SEARCH_RANGE[1] * s))
                box.append((max(lo, spec.lower), min(hi, spec.upper)))
        lo, hi = (self.coordinates(np.array(b)) for b in zip(*box))
        return [tuple(sorted(pair)) for pair in zip(lo.tolist(), hi.tolist())]


def hessian(fun: Callable[[np.ndarray], float], x: np.ndarray, step: float, f0: float) -> np.ndarray:
    """Central-difference Hessian of ``fun`` at ``x`` (steps ``step`` in every coordinate)."""
    n = len(x)
    H = np.empty((n, n))
    e = np.eye(n) * step
    for i in range(n):
        H[i, i] = (fun(x + e[i]) - 2.0 * f0 + fun(x - e[i])) / step ** 2
        for j in range(i):
            H[i, j] = H[j, i] = (fun(x + e[i] + e[j]) - fun(x + e[i] - e[j]) - fun(x - e[i] + e[j])
                                 + fun(x - e[i] - e[j])) / (4.0 * step ** 2)
    return H


def identifiability(names: Sequence[str], H_rel: np.ndarray) -> dict:
    """The verdict from the Hessian in relative coordinates (theta = eta / eta_fit): its condition
    number, the flat principal directions and the strongly correlated pairs."""
    lam, vec = np.linalg.eigh(0.5 * (H_rel + H_rel.T))
    with np.errstate(divide='ignore', invalid='ignore'):
        rsd = np.where(lam > 0, 1.0 / np.sqrt(lam), np.inf)
        cov = np.linalg.pinv(H_rel)
        d = np.sqrt(np.abs(np.diag(cov)))
        corr = cov / np.outer(d, d)
    flat = []
    for k in np.flatnonzero(rsd > FLAT_RSD):
        v = vec[:, k] / np.max(np.abs(vec[:, k]))
        flat.append({'relative_std': float(rsd[k]),
                     'direction': {n: round(float(c), 3) for n, c in zip(names, v) if abs(c) >= 0.05}})
    pairs = [{'parameters': [names[i], names[j]], 'correlation': round(float(corr[i, j]), 4)}
             for i in range(len(names)) for j in range(i) if abs(corr[i, j]) > STRONG_CORRELATION]
    cond = float(lam.max() / lam.min()) if lam.min() > 0 else math.inf
    verdict = 'identifiable' if not flat and not pairs and math.isfinite(cond) else (
        'not identifiable' if not math.isfinite(cond) or len(flat) == len(names) else 'weakly identifiable')
    return {'verdict': verdict, 'condition_number': cond, 'flat_directions': flat, 'strong_correlations': pairs,
            'principal_relative_std': [float(r) for r in rsd]}


def fit(likelihood: Likelihood, slice_points: int = 9, maxiter: int = 100) -> FitResult:
    """Minimise J (see the module); the Hessian, the identifiability verdict and slices of J
    through the optimum along each parameter (``slice_points`` each, over +-3 sigma, at least
    +-5 %)."""
    from scipy.optimize import minimize
    s0, unit = likelihood.start, likelihood.unit

    def scaled(theta: np.ndarray) -> float:
        return likelihood(likelihood.values(theta))

    theta0 = np.ones(len(s0))
    j0 = scaled(theta0)
    res = minimize(scaled, theta0, method='L-BFGS-B', bounds=likelihood.bounds(),
                   options={'maxiter': maxiter, 'eps': 1e-6})
    theta = np.asarray(res.x, dtype=float)
    j_opt = float(res.fun)
    H = hessian(scaled, theta, HESSIAN_STEP, j_opt)
    values = likelihood.values(theta)
    # d(eta / eta_fit) / d theta; a start at 0 (an offset, which may be 0): relative to at least its unit
    rel = np.where(s0 != 0.0, theta, np.maximum(np.abs(values), unit) / unit)
    H_rel = H * np.outer(rel, rel)              # d2 J / d(eta / eta_fit)^2
    cov = np.linalg.pinv(H) * np.outer(unit, unit)
    std = np.sqrt(np.abs(np.diag(cov)))
    with np.errstate(divide='ignore', invalid='ignore'):
        corr = cov / np.outer(std, std)
    box = np.sort(np.array([likelihood.values(b) for b in np.array(likelihood.bounds()).T]).T, axis=1)
    ident = identifiability(likelihood.names, H_rel)
    _mark_at_bound(ident, likelihood.names, values, box)
    out = FitResult(likelihood.names, s0.copy(), values, std, cov, corr, j0, j_opt, likelihood.steps, 0,
                    bool(res.success), str(res.message), ident)
    for i, name in enumerate(likelihood.names):
        half = max(3.0 * std[i], 0.05 * abs(values[i]))
        grid = np.clip(values[i] + np.linspace(-half, half, slice_points), box[i].min(), box[i].max())
        out.slices[name] = (grid, np.array([likelihood(_at(values, i, g)) - j_opt for g in grid]))
    out.evaluations = likelihood.evaluations
    return out


def _mark_at_bound(ident: dict, names: Sequence[str], values: np.ndarray, box: np.ndarray) -> None:
    """A fitted value on its search box's edge is no optimum (the likelihood may fall beyond it,
    and the Hessian's sigma there means nothing): named in ``ident['at_search_bound']`` and the
    verdict says so."""
    width = box[:, 1] - box[:, 0]
    edge = [{'parameter': n, 'value': float(v), 'search_box': [float(lo), float(hi)]}
            for n, v, (lo, hi), w in zip(names, values, box, width)
            if min(v - lo, hi - v) <= AT_BOUND * w]
    ident['at_search_bound'] = edge
    if edge:
        ident['verdict'] = 'at its search bound'


def _at(values: np.ndarray, i: int, value: float) -> np.ndarray:
    v = values.copy()
    v[i] = value
    return v

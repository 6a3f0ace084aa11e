"""Continuous-discrete extended Kalman filter with correlated model/sensor noise (Sec. 3.2).

One sample k is ``predict`` (propagation (18) from the previous sample k-1 to this one, with the
inputs of the interval between them) then ``update`` (sensor correction (19) at the prior
chi_k(-)): the model is propagated only once sample k has arrived, so it sees the steer and wheel
speed at both ends of the interval and adds no latency. The correlation S between the model
error over the interval and the sensor error at k-1 is handled by decorrelation (Gelb 1974):

    chi_k(-) = phi(chi_k-1(+)) + T S R^-1 [y_k-1 - h(chi_k-1(+))]       (``correlation='full'``)
    P_k(-)   = Phi_d P Phi_d^T + T^2 (Q - S R^-1 S^T),   Phi_d = Phi - T S R^-1 H

with phi the propagation of ``propagation.py`` (RK4 by default, the paper's Euler step (21) as
an option) and Phi its transition matrix: the discrete form of (18) with G = F - S R^-1 H. The
printed (18) propagates the state with f alone while using G in the covariance; that form is
available as ``correlation='paper'`` and ``'none'`` ignores S. The decorrelating state term is
what makes P the covariance of the filter that is actually run, so it is the default.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal, Protocol

import numpy as np
import scipy.linalg
from scipy.stats import chi2

from . import compiled, propagation
from ._arguments import StepBuffers, pack_constants
from .errors import FilterDivergedError, MeasurementError, NoiseMatrixError
from .jacobian import METHODS
from .noise import NoiseMatrices
from ..model import kernel
from ..model.observer import N_BASE_STATES
from ..model.system import INPUT_NAMES, full_inputs


class System(Protocol):
    n: int
    m: int
    state_names: tuple[str, ...]
    lower: np.ndarray
    upper: np.ndarray

    def evaluate(self, chi: np.ndarray, inputs: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...


@dataclass(frozen=True)
class EKFOptions:
    """Filter choices. ``discretisation``, ``inputs``: the propagation over a sample
    (``propagation.py``): RK4 with the inputs linear over the interval (the default), or the
    paper's Euler step (21) with the inputs held from the start of the sample (``'euler'``,
    ``'held'``: the filter as printed). ``max_step_rho``: sub-steps are added when T times the
    stiffness of F exceeds it (low speed makes the tyre lag stiff); the stiffness is estimated
    as twice the largest diagonal entry of F, which bounds its spectral radius to within ~30 %
    on this model (an eigenvalue solve would cost as much as the rest of the sample). At the
    paper's 18 m/s one step is taken."""

    T: float = 0.02
    discretisation: Literal['euler', 'rk4'] = 'rk4'
    inputs: Literal['interval', 'held'] = 'interval'
    correlation: Literal['full', 'paper', 'none'] = 'full'
    #: 'forward': forward mode on the recorded kernel (model/tape.py), one pass for all columns;
    #: 'complex_step': one complex evaluation per column; 'central_difference': the paper's
    jacobian: Literal['forward', 'complex_step', 'central_difference'] = 'forward'
    #: forward mode as native code (model/native.py): 'auto' where a C compiler is at hand (else
    #: the tape's interpreter, with a warning), 'off' always the interpreter (no compiler called)
    native: Literal['auto', 'off'] = 'auto'
    gate_probability: float | None = None      # per-sensor NIS gate (1 dof); None: no gating
    max_step_rho: float = 0.5
    max_substeps: int = 64
    reset_on_divergence: bool = True
    good_state_interval: int = 10
    state_lower: tuple[float, ...] = (-100.0, -50.0, -20.0, -20.0, -1.5)
    state_upper: tuple[float, ...] = (100.0, 50.0, 20.0, 20.0, 1.5)
    p_max: float = 1e12                         # covariance diagonal beyond which P has exploded
    #: 'auto': the compiled sample (filters/compiled.py) where it applies (forward mode or the
    #: complex step on an ObserverSystem), else the Python reference; 'reference' forces the
    #: Python path.
    backend: Literal['auto', 'reference'] = 'auto'

    def __post_init__(self) -> None:
        choices = {'discretisation': tuple(propagation.METHODS), 'inputs': tuple(propagation.INPUTS),
                   'correlation': ('full', 'paper', 'none'),
                   'jacobian': ('forward', *METHODS), 'native': ('auto', 'off'), 'backend': ('auto', 'reference')}
        for key, valid in choices.items():
            if getattr(self, key) not in valid:
                raise ValueError(f'{key} must be one of {", ".join(valid)}, got {getattr(self, key)!r}')
        if not self.T > 0:
            raise ValueError(f'T must be positive, got {self.T}')
        if self.gate_probability is not None and not 0.0 < self.gate_probability < 1.0:
            raise ValueError(f'gate_probability must be in (0, 1) or None, got {self.gate_probability}')


@dataclass(slots=True)
class StepResult:
    """What one sample produced; the state is the corrected chi_k(+) (REP-103 axes)."""

    chi: np.ndarray
    P: np.ndarray
    y_pred: np.ndarray            # h(chi_k(-))
    innovation: np.ndarray        # y - h(chi_k(-)), NaN where not used
    innovation_cov: np.ndarray    # H P H^T + R (all sensors)
    used: np.ndarray              # bool per sensor: finite and accepted by the gate
    rejected: np.ndarray          # bool per sensor: finite but rejected by the gate
    nis: float                    # normalised innovation squared of the used sensors
    dof: int
    event: str | None = None      # reset reason, if any
    #: (Fz, Fz_std, alpha) at chi, P where the compiled sample had them from its propagation
    #: linearisation (see ``compiled.load_statistics``); None otherwise
    loads: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
    #: (chi_k(-), P_k(-), Phi_d) of the reference path's propagation, None where none was run
    prior: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
    logdet: float = 0.0           # log det of the used sensors' innovation covariance

    @property
    def std(self) -> np.ndarray:
        return np.sqrt(np.maximum(self.P.diagonal(), 0.0))


@dataclass
class Priors:
    """What the smoother (``smoother.py``) needs of the forward pass besides chi_k(+), P_k(+):
    row k is the propagation into sample k, chi_k(-), P_k(-) = Phi_d P_k-1(+) Phi_d^T + Q_d, with
    Phi_d = Phi - T S R^-1 H (18). Phi_d is NaN where sample k was not propagated to (the first
    sample, a reset, a re-initialisation): there the chain of the smoother breaks."""

    chi: np.ndarray               # (N, n)
    P: np.ndarray                 # (N, n, n)
    Phi: np.ndarray               # (N, n, n)

    @staticmethod
    def empty(N: int, n: int) -> Priors:
        return Priors(np.empty((N, n)), np.empty((N, n, n)), np.empty((N, n, n)))

    def __getitem__(self, sl: slice) -> Priors:
        return Priors(self.chi[sl], self.P[sl], self.Phi[sl])

    @staticmethod
    def joined(parts: Sequence[Priors]) -> Priors:
        return Priors(*(np.concatenate([getattr(p, f) for p in parts]) for f in ('chi', 'P', 'Phi')))


@dataclass
class BlockResult:
    """What ``ExtendedKalmanFilter.run`` produced for N samples: row k is sample k's StepResult."""

    chi: np.ndarray               # (N, n) corrected chi_k(+)
    P: np.ndarray                 # (N, n, n)
    y_pred: np.ndarray            # (N, m)
    innovation: np.ndarray        # (N, m), NaN where not used
    innovation_var: np.ndarray    # (N, m) diagonal of H P H^T + R
    used: np.ndarray              # (N, m) bool
    rejected: np.ndarray          # (N, m) bool
    nis: np.ndarray               # (N,)
    dof: np.ndarray               # (N,) int
    loads: tuple[np.ndarray, np.ndarray, np.ndarray]   # Fz, Fz_std, alpha (N, 4); NaN where not at hand
    events: list[tuple[int, str]]
    logdet: np.ndarray | None = None    # (N,) log det of the used sensors' innovation covariance
    prior: Priors | None = None         # with ``run(..., keep_prior=True)``

    @property
    def std(self) -> np.ndarray:
        return np.sqrt(np.maximum(np.diagonal(self.P, axis1=1, axis2=2), 0.0))


#: the reset reasons a filter keeps (``FilterCounters.reset_reasons``)
MAX_REASONS = 20


@dataclass
class FilterCounters:
    steps: int = 0
    measurements_used: int = 0
    measurements_nonfinite: int = 0
    measurements_rejected: int = 0
    measurements_out_of_range: int = 0
    resets: int = 0
    reset_reasons: list[str] = field(default_factory=list)


class ExtendedKalmanFilter:
    """Adaptive EKF on a :class:`System`; parameter states are part of ``system``."""

    def __init__(self, system: System, noise: NoiseMatrices, chi0: np.ndarray, P0: np.ndarray,
                 options: EKFOptions | None = None) -> None:
        self.system = system
        self.options = options or EKFOptions()
        if tuple(noise.state_names) != tuple(system.state_names) or noise.m != system.m:
            raise NoiseMatrixError(
                f'noise matrices are for states {list(noise.state_names)} and sensors {list(noise.sensor_names)}, '
                f'the filter has states {list(system.state_names)} and {system.m} sensors; '
                f'use NoiseMatrices.select() with the configured names')
        rule = propagation.name(self.options)
        if noise.propagation is not None and noise.propagation != rule:
            raise NoiseMatrixError(
                f'noise matrices were identified for the {noise.propagation} propagation, the filter propagates '
                f'{rule} (filter.discretisation/inputs): their model errors are not this filter\'s; identify them '
                f'again with the filter\'s settings')
        if not math.isclose(noise.T, self.options.T, rel_tol=1e-9):
            raise NoiseMatrixError(f'noise matrices are for a sample time of {noise.T} s, the filter samples every '
                                   f'{self.options.T} s')
        self.noise = noise
        self.Q, self.R, self.S = noise.Q, noise.R, noise.S
        self.walk_held = np.zeros(system.n - N_BASE_STATES, dtype=bool)
        self._jac = METHODS['complex_step' if self.options.jacobian == 'forward' else self.options.jacobian]
        self._gate = (None if self.options.gate_probability is None
                      else float(chi2.ppf(self.options.gate_probability, 1)))
        n = system.n
        self._lower = np.maximum(system.lower, np.r_[self.options.state_lower, np.full(n - N_BASE_STATES, -np.inf)])
        self._upper = np.minimum(system.upper, np.r_[self.options.state_upper, np.full(n - N_BASE_STATES, np.inf)])
        self.frozen = np.zeros(n, dtype=bool)
        self._constants = None     # of the compiled sample, packed on first use (_compiled_constants)
        self.chi0 = np.array(chi0, dtype=float)
        self.P0 = np.array(P0, dtype=float)
        opt = self.options
        self._compiled = (opt.backend == 'auto' and opt.jacobian in ('forward', 'complex_step')
                          and all(hasattr(system, a) for a in ('eta', 'adapted_index', 'opt', 'sens', 'recorded_tape')))
        self._corr_code = {'none': compiled.CORR_NONE, 'full': compiled.CORR_FULL,
                           'paper': compiled.CORR_PAPER}[opt.correlation]
        if self.chi0.shape != (n,) or self.P0.shape != (n, n):
            raise ValueError(f'chi0 must have shape ({n},) and P0 ({n}, {n})')
        self.reset()

    @property
    def jacobians(self) -> str:
        """How the Jacobians (20) are had, in words (for logs and diagnostics)."""
        if self.options.jacobian != 'forward' or not hasattr(self.system, 'recorded_tape'):
            return self.options.jacobian.replace('_', ' ')
        native = self.options.native == 'auto' and self.system.tape.native
        return 'forward mode, ' + ('native code' if native else 'tape interpreter')

    # -- state handling -----------------------------------------------------------------
    def reset(self, chi: np.ndarray | None = None, P: np.ndarray | None = None) -> None:
        self.chi = (self.chi0 if chi is None else np.asarray(chi, dtype=float)).copy()
        self.P = (self.P0 if P is None else np.asarray(P, dtype=float)).copy()
        self._good = (self.chi.copy(), self.P.copy())
        self._prev: tuple[float, np.ndarray, np.ndarray, np.ndarray] | None = None     # steer, w (N_W,), y, used
        self.last_prior: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None    # of the last ``predict``
        self.counters = FilterCounters()

    def reinitialise(self, chi: np.ndarray, P: np.ndarray) -> None:
        """Start again from ``chi``, ``P`` (the prior of the next sample, which is not propagated
        to), keeping the counters: a recovery."""
        self.chi = np.array(chi, dtype=float)
        self.P = np.array(P, dtype=float)
        self._good = (self.chi.copy(), self.P.copy())
        self._prev = None

    @property
    def propagates(self) -> bool:
        """Whether the next sample is propagated from the last one (not after a start or a reset)."""
        return self._prev is not None

    @property
    def gate_threshold(self) -> float:
        """The per-sensor NIS threshold (chi-square, 1 dof) of the gate; inf without gating."""
        return float('inf') if self._gate is None else self._gate

    def freeze(self, mask: np.ndarray) -> None:
        """Hold the states where ``mask`` is True (e.g. the parameter states, to stop
        adaptation): their gain rows are zeroed and they get no process noise."""
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != (self.system.n,):
            raise ValueError(f'freeze mask must have {self.system.n} entries')
        if np.array_equal(mask, self.frozen):
            return
        self.frozen = mask.copy()
        self._constants = None

    def parameters_changed(self) -> None:
        """The system's parameters (``system.eta``) were changed in place: the compiled sample
        takes them from its packed constants, which are packed again at the next sample."""
        self._constants = None

    def hold_walk(self, mask: np.ndarray) -> None:
        """Hold the random walks of the adapted parameters where ``mask`` is True: their process
        noise (and its correlation with the measurement noise) is zero, their gain is not
        (``filters.adaptation``)."""
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != self.walk_held.shape:
            raise ValueError(f'walk mask must have {len(self.walk_held)} entries')
        if np.array_equal(mask, self.walk_held):
            return
        self.walk_held = mask.copy()
        self._held_noise()

    def set_noise(self, noise: NoiseMatrices) -> None:
        """Use ``noise`` (the same states, sensors and sample time) from the next sample on: the
        matrices of an on-line estimate (``filters.adaptive_noise``), the walks held as they are."""
        if (noise.state_names, noise.sensor_names) != (self.noise.state_names, self.noise.sensor_names) or not \
                math.isclose(noise.T, self.noise.T, rel_tol=1e-12):
            raise NoiseMatrixError('set_noise: the matrices must be for the filter\'s states, sensors and T')
        self.noise = noise
        self.R = noise.R
        self._held_noise()

    def _held_noise(self) -> None:
        """Q and S of ``noise`` without the held walks (``hold_walk``)."""
        idx = N_BASE_STATES + np.flatnonzero(self.walk_held)
        self.Q, self.S = self.noise.Q.copy(), self.noise.S.copy()
        self.Q[idx, :] = 0.0
        self.Q[:, idx] = 0.0
        self.S[idx, :] = 0.0
        self._constants = None

    def _health(self) -> str | None:
        """Reason why (chi, P) is unusable, or None."""
        if not (np.all(np.isfinite(self.chi)) and np.all(np.isfinite(self.P))):
            return 'non-finite state or covariance'
        d = np.diag(self.P)
        if d.min() <= 0.0:
            return 'covariance lost positive-definiteness (non-positive variance)'
        if d.max() > self.options.p_max:
            return f'covariance exploded (max variance {d.max():.3g})'
        bad = np.flatnonzero((self.chi < self._lower) | (self.chi > self._upper))
        if bad.size:
            i = int(bad[0])
            return (f'state {self.system.state_names[i]} = {self.chi[i]:.4g} left its bounds '
                    f'[{self._lower[i]:.4g}, {self._upper[i]:.4g}]')
        try:
            np.linalg.cholesky(self.P)
        except np.linalg.LinAlgError:
            return 'covariance lost positive-definiteness'
        return None

    def _restore(self, reason: str) -> str:
        if not self.options.reset_on_divergence:
            raise FilterDivergedError(reason)
        self.chi, self.P = self._good[0].copy(), self._good[1].copy()
        self._prev = None               # the restored state is taken as the prior of the next sample
        self.counters.resets += 1
        self.counters.reset_reasons.append(reason)
        del self.counters.reset_reasons[:-MAX_REASONS]      # the count is complete, the reasons the last ones
        return f'reset to last good state: {reason}'

    def _clip_parameters(self) -> None:
        lo, hi = self.system.lower[N_BASE_STATES:], self.system.upper[N_BASE_STATES:]
        self.chi[N_BASE_STATES:] = np.clip(self.chi[N_BASE_STATES:], lo, hi)

    def _linearise(self, chi: np.ndarray, inputs: np.ndarray):
        lin = None
        if self.options.jacobian == 'forward' and hasattr(self.system, 'linearise'):
            lin = self.system.linearise(chi, inputs, native=self.options.native == 'auto')
        (f, y), (F, H) = lin or self._jac(lambda c: self.system.evaluate(c, inputs), chi)
        return f, y, F, H

    # -- the two steps ------------------------------------------------------------------
    def update(self, y: np.ndarray, inputs: np.ndarray) -> StepResult:
        """Sensor correction (19) with the Joseph form of the covariance update; the sample
        (readings, inputs, the sensors used) is kept for the next ``predict``."""
        y = np.asarray(y, dtype=float)
        if y.shape != (self.system.m,):
            raise MeasurementError(f'expected {self.system.m} measurements, got shape {y.shape}')
        inputs = sample_inputs(inputs)
        _, y_pred, _, H = self._linearise(self.chi, inputs)
        P = self.P
        Sall = H @ P @ H.T + self.R
        e_all = y - y_pred
        finite = np.isfinite(y)
        used = finite.copy()
        if self._gate is not None:
            d2 = np.where(finite, e_all, 0.0) ** 2 / np.diag(Sall)
            used &= d2 <= self._gate
        rejected = finite & ~used
        self.counters.measurements_nonfinite += int((~finite).sum())
        self.counters.measurements_rejected += int(rejected.sum())
        self.counters.measurements_used += int(used.sum())
        nis = logdet = 0.0
        if used.any():
            Hv, e = H[used], e_all[used]
            Rv = self.R[np.ix_(used, used)]
            Sv = Sall[np.ix_(used, used)]
            try:
                cho = scipy.linalg.cho_factor(Sv)
            except (np.linalg.LinAlgError, ValueError):
                raise FilterDivergedError('innovation covariance lost positive-definiteness') from None
            K = scipy.linalg.cho_solve(cho, Hv @ P).T          # P H^T S^-1
            K[self.frozen] = 0.0                                 # Joseph form stays exact
            self.chi = self.chi + K @ e
            IKH = np.eye(self.system.n) - K @ Hv
            self.P = IKH @ P @ IKH.T + K @ Rv @ K.T
            self.P = 0.5 * (self.P + self.P.T)
            nis = float(e @ scipy.linalg.cho_solve(cho, e))
            logdet = 2.0 * float(np.sum(np.log(np.diag(cho[0]))))
            self._clip_parameters()
        innovation = np.where(used, e_all, np.nan)
        self._prev = (float(inputs[0]), inputs[1:].copy(), y.copy(), used)
        return StepResult(chi=self.chi.copy(), P=self.P.copy(), y_pred=y_pred, innovation=innovation,
                          innovation_cov=Sall, used=used, rejected=rejected, nis=nis, dof=int(used.sum()),
                          logdet=logdet)

    def predict(self, inputs: np.ndarray) -> None:
        """Propagation (18) from the sample of the last ``update`` to the one of ``inputs``
        (nothing before the first update): the state by ``propagation.propagate_state``'s rule,
        RK4 or Euler, with the inputs linear over the interval or held; the covariance with the
        transition matrix of that rule, both decorrelated from the last sample's sensor errors."""
        if self._prev is None:
            return
        opt, T, n = self.options, self.options.T, self.system.n
        steer0, w0, y0, used0 = self._prev
        u0 = np.r_[steer0, w0]
        u1 = sample_inputs(inputs) if opt.inputs == 'interval' else u0
        f, y_post, F, H = self._linearise(self.chi, u0)
        nsub = propagation.substeps(F, T, opt.max_step_rho, opt.max_substeps)
        h = T / nsub

        def fun(chi, a):                  # f with the inputs a fraction a of the way to u1
            return self.system.evaluate(chi, u0 + a * (u1 - u0))[0]

        chi = self.chi
        hF = h * F
        if opt.discretisation == 'euler':
            for s in range(nsub):          # (21), at the mean input of the step for interval inputs
                k = f if s == 0 and opt.inputs == 'held' else fun(chi, (s + 0.5) / nsub)
                chi = chi + h * k
            step = np.eye(n) + hF
        else:
            for s in range(nsub):
                a = s / nsub
                k1 = f if s == 0 else fun(chi, a)
                k2 = fun(chi + 0.5 * h * k1, a + 0.5 / nsub)
                k3 = fun(chi + 0.5 * h * k2, a + 0.5 / nsub)
                k4 = fun(chi + h * k3, a + 1.0 / nsub)
                chi = chi + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
            # the Jacobian of the RK4 step for F held: the Taylor series of e^(hF) to fourth order
            step = sum(np.linalg.matrix_power(hF, j) / math.factorial(j) for j in range(5))
        Phi = np.linalg.matrix_power(step, nsub)
        Qbar = self.Q.copy()
        if opt.correlation != 'none' and used0.any():
            Sv, Rv = self.S[:, used0], self.R[np.ix_(used0, used0)]
            SRinv = np.linalg.solve(Rv, Sv.T).T
            SRinv[self.frozen] = 0.0
            Phi = Phi - T * SRinv @ H[used0]
            Qbar = self.Q - SRinv @ Sv.T
            if opt.correlation == 'full':
                chi = chi + T * SRinv @ (y0[used0] - y_post[used0])
        Qbar = 0.5 * (Qbar + Qbar.T)
        Qbar[self.frozen, :] = 0.0
        Qbar[:, self.frozen] = 0.0
        P = Phi @ self.P @ Phi.T + T * T * Qbar
        self.chi = chi
        self.P = 0.5 * (P + P.T)
        self._clip_parameters()
        self.last_prior = (self.chi.copy(), self.P.copy(), Phi)

    def _in_range(self, y: np.ndarray) -> np.ndarray:
        """``y`` (m,) or (N, m) with readings beyond the sensors' physical range replaced by NaN
        (counted)."""
        y = np.asarray(y, dtype=float)
        limits = self._limits()
        if y.shape[-1:] != limits.shape:
            return y
        bad = np.abs(y) > limits
        if bad.any():
            y = np.where(bad, np.nan, y)
            self.counters.measurements_out_of_range += int(bad.sum())
        return y

    def step(self, y: np.ndarray, inputs: np.ndarray) -> StepResult:
        """One sample: propagate from the previous sample to this one, then correct with ``y``;
        the result (and the filter's chi, P afterwards) is chi_k(+), P_k(+).

        A prior, propagation or correction that leaves the filter unusable (see ``_health``)
        restores the last good state, and the result carries the reason in ``event``."""
        if self._compiled:
            return self._step_compiled(y, inputs)        # the range check is in the compiled sample
        y = self._in_range(y)
        # Non-finite intermediate values are caught by the health check, not by warnings.
        with np.errstate(all='ignore'):
            return self._step(y, inputs)

    def _step(self, y: np.ndarray, inputs: np.ndarray) -> StepResult:
        """``predict`` then ``update``, with the health check after each: a stage that leaves
        the filter unusable restores the last good state and discards the sample."""
        reason = self._health()
        self.last_prior = None
        if reason is None and self._prev is not None:
            self.predict(inputs)
            reason = self._health()
        res = None
        if reason is None:
            try:
                res = self.update(y, inputs)
            except FilterDivergedError as exc:
                reason = str(exc)
            else:
                reason = self._health()
                res.prior = self.last_prior
        elif np.shape(y) == (self.system.m,):
            self.counters.measurements_nonfinite += int(np.count_nonzero(~np.isfinite(y)))
        event = None
        if reason is not None:
            event = self._restore(reason)
            res = self._discarded(res or self._empty_result())
        elif self.counters.steps % self.options.good_state_interval == 0:
            self._good = (self.chi.copy(), self.P.copy())
        self.counters.steps += 1
        res.event = event
        return res

    def _discarded(self, res: StepResult) -> StepResult:
        """A sample whose result was thrown away by a reset: no sensor counts as used."""
        res.chi, res.P = self.chi.copy(), self.P.copy()
        res.loads = None
        res.used = np.zeros(self.system.m, bool)
        res.innovation = np.full(self.system.m, np.nan)
        res.nis, res.dof = 0.0, 0
        return res

    def _empty_result(self) -> StepResult:
        m = self.system.m
        return StepResult(chi=self.chi.copy(), P=self.P.copy(), y_pred=np.full(m, np.nan),
                          innovation=np.full(m, np.nan), innovation_cov=np.full((m, m), np.nan),
                          used=np.zeros(m, bool), rejected=np.zeros(m, bool), nis=0.0, dof=0)

    _REASONS = {
        compiled.INNOVATION_NOT_PD: 'innovation covariance lost positive-definiteness',
        compiled.NON_FINITE: 'non-finite state or covariance',
        compiled.NON_POSITIVE_VARIANCE: 'covariance lost positive-definiteness (non-positive variance)',
        compiled.P_NOT_PD: 'covariance lost positive-definiteness',
    }

    def _limits(self) -> np.ndarray:
        """The sensors' physical ranges (inf where the system has none)."""
        limits = getattr(self.system, 'measurement_limits', None)
        if limits is None or np.shape(limits) != (self.system.m,):
            return np.full(self.system.m, np.inf)
        return np.asarray(limits, dtype=float)

    def _constant_arguments(self) -> dict:
        """The constants of ``compiled.ekf_step`` by name (``_arguments.CONSTANTS``, then the tape)."""
        o, sysm = self.options, self.system
        SRinv, Qdec = compiled.decorrelation(self.Q, self.R, self.S)
        SRinv[self.frozen] = 0.0
        return dict(eta_base=sysm.eta, adapted=sysm.adapted_index, opt=sysm.opt, sens=sysm.sens, Q=self.Q, R=self.R,
                    S=self.S, T=o.T, frozen=self.frozen, plo=sysm.lower[N_BASE_STATES:],
                    phi=sysm.upper[N_BASE_STATES:], lower=self._lower, upper=self._upper, corr_mode=self._corr_code,
                    gate=self._gate or 0.0, max_step_rho=o.max_step_rho, max_sub=o.max_substeps, p_max=o.p_max,
                    limits=self._limits(), SRinv_all=SRinv, Qdec_all=Qdec,
                    method=propagation.METHODS[o.discretisation], input_rule=propagation.INPUTS[o.inputs],
                    tape=compiled.tape_argument(sysm, o.jacobian, o.native))

    def _previous(self) -> tuple:
        """The previous sample as ``compiled.ekf_step`` takes it: (y, used, steer, w, propagate)."""
        if self._prev is None:
            m = self.system.m
            return np.zeros(m), np.zeros(m, np.bool_), 0.0, np.zeros(kernel.N_W), False
        steer, w, y, used = self._prev
        return y, used, steer, w, True

    def packed_constants(self) -> tuple[np.ndarray, np.ndarray]:
        """The constants of the compiled sample as they are now (``_arguments.pack_constants``)."""
        return self._compiled_constants()

    def _compiled_constants(self) -> tuple[np.ndarray, np.ndarray]:
        """``_constant_arguments`` packed (``_arguments.pack_constants``), on first use after ``freeze``."""
        if self._constants is None:
            self._constants = pack_constants(self._constant_arguments())
        return self._constants

    def _step_compiled(self, y: np.ndarray, inputs: np.ndarray) -> StepResult:
        """The same sample as the reference path, in one compiled call (filters/compiled.py)."""
        y = np.array(y, dtype=float)        # a C-contiguous copy of its own: kept as the previous sample
        if y.shape != (self.system.m,):
            raise MeasurementError(f'expected {self.system.m} measurements, got shape {y.shape}')
        u = sample_inputs(inputs)
        steer, w = float(u[0]), np.ascontiguousarray(u[1:])
        sysm = self.system
        buf = StepBuffers(sysm.n, sysm.m)       # new arrays: a result handed out is never overwritten
        nis, status, index, (n_used, n_rejected, n_nonfinite, n_out) = compiled.ekf_step_into(
            *buf.out, self.chi, self.P, y, steer, w, *self._previous(), *(self._constants or self._compiled_constants()))
        chi, P, y_pred, innovation, Sall, used, rejected, Fz, Fz_std, alpha = buf.views
        c = self.counters
        c.measurements_out_of_range += n_out
        c.measurements_nonfinite += n_nonfinite
        c.measurements_rejected += n_rejected
        c.measurements_used += n_used
        event = None
        if status == compiled.OK:
            self.chi, self.P = chi, P
            self._prev = (steer, w, y, used.copy())
            if c.steps % self.options.good_state_interval == 0:
                self._good = (chi.copy(), P.copy())
        else:
            if status == compiled.EXPLODED:
                reason = f'covariance exploded (max variance {np.nanmax(np.diag(P)):.3g})'
            elif status == compiled.OUT_OF_BOUNDS:
                i = int(index)
                reason = (f'state {sysm.state_names[i]} = {chi[i]:.4g} left its bounds '
                          f'[{self._lower[i]:.4g}, {self._upper[i]:.4g}]')
            else:
                reason = self._REASONS[int(status)]
            event = self._restore(reason)
            chi, P = self.chi.copy(), self.P.copy()
        c.steps += 1
        # positional, in the field order (chi, P, y_pred, innovation, innovation_cov, used, rejected,
        # nis, dof, event, loads): keywords cost the dataclass 0.4 us, measured on this path
        res = StepResult(chi, P, y_pred, innovation, Sall, used, rejected, nis, n_used, event,
                         None if event else (Fz, Fz_std, alpha))
        return self._discarded(res) if event else res

    def run(self, Y: np.ndarray, inputs: np.ndarray, keep_prior: bool = False) -> BlockResult:
        """``step`` over the rows of ``Y`` (N, m) with ``inputs`` (N, 2 or N_INPUTS: ``sample_inputs``):
        the same numbers, the same counters and events, but the healthy samples run in one compiled loop
        (``compiled.ekf_run``); a sample that needs a reset goes through ``step``.
        ``keep_prior``: the result carries each sample's propagation (``Priors``, for the smoother).

        All inputs are checked first: a non-finite one raises before any sample is run."""
        Y = np.asarray(Y, dtype=float)
        U = np.asarray(inputs, dtype=float)
        N, m, n = len(Y), self.system.m, self.system.n
        if Y.shape != (N, m) or U.ndim != 2 or U.shape[0] != N or U.shape[1] not in (2, kernel.N_INPUTS):
            raise MeasurementError(f'expected ({N}, {m}) measurements and ({N}, 2) or ({N}, {kernel.N_INPUTS}) '
                                   f'inputs, got {Y.shape}, {U.shape}')
        U = full_inputs(U.T).T
        bad = np.flatnonzero(~np.isfinite(U).all(axis=1))
        if bad.size:
            raise MeasurementError(f'inputs must be finite {list(INPUT_NAMES)}; row {int(bad[0])} is {U[bad[0]]}')
        prior = Priors.empty(N if keep_prior else 0, n)
        out = (np.empty((N, n)), np.empty((N, n, n)), np.empty((N, m)), np.empty((N, m)), np.empty((N, m)),
               np.zeros((N, m), bool), np.zeros((N, m), bool), np.empty(N), np.full((N, 4), np.nan),
               np.full((N, 4), np.nan), np.full((N, 4), np.nan), np.zeros(N), prior.chi, prior.P, prior.Phi)
        events: list[tuple[int, str]] = []
        Y = self._in_range(Y)
        steer, w = np.ascontiguousarray(U[:, 0]), np.ascontiguousarray(U[:, 1:])
        k = 0
        while k < N:
            if self._compiled:
                k = self._run_compiled(Y, steer, w, k, out)
                if k == N:
                    break
            r = self.step(Y[k], U[k])
            self._store_step(out, k, r, keep_prior)
            if r.event:
                events.append((k, r.event))
            k += 1
        return BlockResult(chi=out[0], P=out[1], y_pred=out[2], innovation=out[3], innovation_var=out[4],
                           used=out[5], rejected=out[6], nis=out[7], dof=out[5].sum(axis=1), loads=out[8:11],
                           events=events, logdet=out[11], prior=prior if keep_prior else None)

    def _run_compiled(self, Y: np.ndarray, steer: np.ndarray, w: np.ndarray, k: int, out: tuple) -> int:
        """``compiled.ekf_run`` from row k while the samples are healthy; the filter and its
        counters brought up to the row it stopped before, which it returns."""
        stop, chi, P, good_chi, good_P, good_set = compiled.ekf_run(
            self.chi, self.P, Y, steer, w, k, self.counters.steps, self.options.good_state_interval,
            out, *self._previous(), *self._compiled_constants())
        c = self.counters
        c.measurements_nonfinite += int(np.count_nonzero(~np.isfinite(Y[k:stop])))
        c.measurements_rejected += int(out[6][k:stop].sum())
        c.measurements_used += int(out[5][k:stop].sum())
        c.steps += stop - k
        self.chi, self.P = chi, P
        if stop > k:
            self._prev = (float(steer[stop - 1]), w[stop - 1].copy(), Y[stop - 1].copy(), out[5][stop - 1].copy())
        if good_set:
            self._good = (good_chi, good_P)
        return stop

    @staticmethod
    def _store_step(out: tuple, k: int, r: StepResult, keep_prior: bool) -> None:
        """Row k of ``run``'s arrays from a sample of the Python path."""
        for arr, val in zip(out[:8], (r.chi, r.P, r.y_pred, r.innovation, np.diag(r.innovation_cov),
                                      r.used, r.rejected, r.nis)):
            arr[k] = val
        if r.loads is not None:
            for arr, val in zip(out[8:11], r.loads):
                arr[k] = val
        out[11][k] = r.logdet
        if keep_prior:          # a discarded sample (a reset) or one not propagated to breaks the chain
            prior = r.prior if r.prior is not None and not r.event else (r.chi, r.P, np.full_like(r.P, np.nan))
            for arr, val in zip(out[12:], prior):
                arr[k] = val


@dataclass
class FilterHistory:
    """Time histories of a filter run (corrected estimates chi_k(+))."""

    state_names: tuple[str, ...]
    sensor_names: tuple[str, ...]
    chi: np.ndarray        # (N, n)
    std: np.ndarray        # (N, n)
    y_pred: np.ndarray     # (N, m)
    innovation: np.ndarray
    innovation_std: np.ndarray
    nis: np.ndarray        # (N,)
    dof: np.ndarray
    events: list[tuple[int, str]]

    def state(self, name: str) -> np.ndarray:
        return self.chi[:, self.state_names.index(name)]

    def state_std(self, name: str) -> np.ndarray:
        return self.std[:, self.state_names.index(name)]


def sample_inputs(inputs) -> np.ndarray:
    """One sample's inputs, (steer, w) or INPUT_NAMES' (N_INPUTS,), checked finite, as the latter."""
    u = np.asarray(inputs, dtype=float)
    if u.shape not in ((2,), (kernel.N_INPUTS,)) or not np.all(np.isfinite(u)):
        raise MeasurementError(f'inputs must be finite [steer, w] or {list(INPUT_NAMES)}, got {inputs}')
    return full_inputs(u)


def run_filter(ekf: ExtendedKalmanFilter, measurements: np.ndarray, inputs: np.ndarray,
               sensor_names: Sequence[str] | None = None) -> FilterHistory:
    """Run ``ekf`` over (N, m) measurements and (N, 2) inputs (``ExtendedKalmanFilter.run``)."""
    r = ekf.run(measurements, inputs)
    m = ekf.system.m
    return FilterHistory(tuple(ekf.system.state_names), tuple(sensor_names or range(m)), r.chi, r.std, r.y_pred,
                         r.innovation, np.sqrt(r.innovation_var), r.nis, r.dof, r.events)

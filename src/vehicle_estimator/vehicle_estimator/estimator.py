"""The configured estimator: named inputs in, named estimates out.

This is what the ROS nodes, the replay and the experiments call; it holds no numerics of its
own beyond assembling the filter from a configuration and naming its results.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from ._numba_cache import njit
from .config import EstimatorConfig
from .filters import ExtendedKalmanFilter, MeasurementError, NoiseMatrices, StepResult
from .filters.ekf import BlockResult, Priors
from .filters import compiled
from .filters.adaptation import AdaptationGate, Decision
from .filters.adaptive_noise import BlockStatistics, NoiseAdapter
from .filters.consistency import CONSISTENT, DIVERGED, VERDICTS, ConsistencyMonitor
from .filters.plausibility import InputGuard
from .model import BodyPoint, ObserverSystem, param_index
from .yamlio import brief
from .model.observer import N_BASE_STATES, wheel_inputs

STATE_FIELDS = ('u', 'v', 'p', 'r', 'roll')
#: a parameter is settled when its 1 sigma is at most this share of its value
SETTLED_RSD = 0.15
#: a restart's steady turn (``Estimator._settle_turn``): Newton steps, the forward differences and
#: the largest step in (v, roll) (m/s, rad), the largest roll it may end at (rad)
SETTLE_STEPS = 8
SETTLE_DIFF = np.array([1e-4, 1e-5])
SETTLE_MAX_STEP = np.array([0.5, 0.05])
SETTLE_MAX_ROLL = 0.2
#: the sideslip angles of an estimate: at the reference point O on the roll axis below the CoG
#: (atan2(v, u): ISO 8855's vehicle sideslip, what optical sensors and most simulators give), and
#: at the CoG, whose lateral velocity has the roll term v - h p; ``sideslip`` is the configured one
SIDESLIP_FIELDS = ('sideslip_ref', 'sideslip_cog')


@dataclass
class Estimate:
    """Estimates at one sample (REP-103 axes, SI units)."""

    states: dict[str, float]          # u, v, p, r, roll, sideslip (configured point), sideslip_ref, sideslip_cog
    state_std: dict[str, float]
    parameters: dict[str, float]
    parameter_std: dict[str, float]
    Fz: np.ndarray                    # fl, fr, rl, rr, N
    Fz_std: np.ndarray
    alpha: np.ndarray                 # slip angles (tan), fl, fr, rl, rr
    sensor_names: tuple[str, ...]
    measured: np.ndarray
    predicted: np.ndarray
    innovation: np.ndarray
    innovation_std: np.ndarray
    used: np.ndarray
    rejected: np.ndarray
    nis: float
    dof: int
    covariance: np.ndarray
    state_names: tuple[str, ...]
    adapting: bool
    event: str | None
    consistency: str = 'consistent'   # the monitor's verdict (filters/consistency.py)


@dataclass
class EstimateBlock:
    """Estimates at N samples (``Estimator.run_block``): row k is what ``step`` gives for sample k."""

    states: dict[str, np.ndarray]         # (N,) each: u, v, p, r, roll, sideslip, sideslip_ref, sideslip_cog
    state_std: dict[str, np.ndarray]
    parameters: dict[str, np.ndarray]
    parameter_std: dict[str, np.ndarray]
    Fz: np.ndarray                        # (N, 4)
    Fz_std: np.ndarray
    alpha: np.ndarray
    sensor_names: tuple[str, ...]
    measured: np.ndarray                  # (N, m)
    predicted: np.ndarray
    innovation: np.ndarray
    innovation_std: np.ndarray
    used: np.ndarray
    rejected: np.ndarray
    nis: np.ndarray                       # (N,)
    dof: np.ndarray
    covariance: np.ndarray                # (N, n, n)
    state_names: tuple[str, ...]
    adapting: np.ndarray                  # (N,) bool
    events: list[tuple[int, str]]
    consistency: np.ndarray               # (N,) the monitor's verdict codes (consistency.VERDICTS)
    logdet: np.ndarray | None = None      # (N,) log det of the used sensors' innovation covariance
    prior: Priors | None = None           # each sample's propagation, with ``run_block(..., keep_prior=True)``
    chi: np.ndarray | None = None         # (N, n) the filter's state chi_k(+)

    def __len__(self) -> int:
        return len(self.nis)

    def estimate(self, k: int) -> Estimate:
        """Sample k as an :class:`Estimate`."""
        ev = dict(self.events).get(k)
        return Estimate(states={n: float(v[k]) for n, v in self.states.items()},
                        state_std={n: float(v[k]) for n, v in self.state_std.items()},
                        parameters={n: float(v[k]) for n, v in self.parameters.items()},
                        parameter_std={n: float(v[k]) for n, v in self.parameter_std.items()},
                        Fz=self.Fz[k], Fz_std=self.Fz_std[k], alpha=self.alpha[k], sensor_names=self.sensor_names,
                        measured=self.measured[k], predicted=self.predicted[k], innovation=self.innovation[k],
                        innovation_std=self.innovation_std[k], used=self.used[k], rejected=self.rejected[k],
                        nis=float(self.nis[k]), dof=int(self.dof[k]), covariance=self.covariance[k],
                        state_names=self.state_names, adapting=bool(self.adapting[k]), event=ev,
                        consistency=VERDICTS[int(self.consistency[k])])


@njit(cache=True)
def sideslip(chi: np.ndarray, P: np.ndarray, x: np.ndarray, y: np.ndarray, z: np.ndarray,
             u_min: float) -> tuple[np.ndarray, np.ndarray]:
    """Sideslip of the body point (x, y, z) from the reference point O (ahead, left, up) and its
    first-order std for states (N, n), covariances (N, n, n); x, y, z (N,) each.

    The point moves at (u - y r, v + x r - z p) in body axes (O's velocity plus the body's
    rotation, pitch left out): the CoG, h above O, has v - h p. The speed is regularised as in (8);
    the std is the states' (u, v, p, r), without the point's own (an adapted b, c or h)."""
    N = chi.shape[0]
    beta = np.empty(N)
    std = np.empty(N)
    g = np.empty(4)
    for k in range(N):
        u, v, p, r = chi[k, 0], chi[k, 1], chi[k, 2], chi[k, 3]
        up = u - y[k] * r
        vp = v + x[k] * r - z[k] * p
        ureg = np.sqrt(up * up + u_min * u_min)
        beta[k] = np.arctan2(vp, ureg)
        den = ureg * ureg + vp * vp
        d_up = -vp / den * up / ureg              # d beta / d up
        d_vp = ureg / den
        g[0], g[1], g[2], g[3] = d_up, d_vp, -z[k] * d_vp, x[k] * d_vp - y[k] * d_up
        var = 0.0
        for i in range(4):
            for j in range(4):
                var += g[i] * P[k, i, j] * g[j]
        std[k] = np.sqrt(max(var, 0.0))
    return beta, std


class Estimator:
    def __init__(self, config: EstimatorConfig, noise: NoiseMatrices | None = None,
                 sideslip_points: Mapping[str, BodyPoint] | None = None) -> None:
        """``sideslip_points``: further sideslips to estimate, by name, each at its body point
        (the replay's at a reference sensor's point: ``sideslip_at_truth``)."""
        self.config = config
        self.sideslip_points = dict(sideslip_points or {})
        self.system = ObserverSystem(config.sensors, config.adapted_names, config.eta, config.model)
        for i, a in enumerate(config.adapted, start=N_BASE_STATES):
            self.system.lower[i] = a.lower
            self.system.upper[i] = a.upper
        nm = config.load_noise() if noise is None else config.select_noise(noise)
        self.noise = nm
        std = [config.initial_state_std[k] for k in STATE_FIELDS] + [a.std for a in config.adapted]
        self.P0 = np.diag(np.square(std))
        chi0 = self.system.initial_state(0.0, [a.initial for a in config.adapted])
        self.ekf = ExtendedKalmanFilter(self.system, nm, chi0, self.P0, config.filter)
        mu_g = float(config.eta[param_index('mu')]) * config.model.g
        self.monitor = ConsistencyMonitor(config.filter.T, mu_g)
        self.guard = InputGuard(config.filter.T, mu_g, self.system.m, config.input_limits)
        T = config.filter.T
        self.gate = None if config.adaptation_gate is None else AdaptationGate(
            self.system.adapted, T, T * T * np.diag(nm.Q)[N_BASE_STATES:], [a.std for a in config.adapted],
            self.system.lower[N_BASE_STATES:], self.system.upper[N_BASE_STATES:], config.adaptation_gate)
        #: on-line estimates of R and Q (``noise.adaptive``), started from ``noise``; None: off
        self.adapter = None if config.adaptive_noise is None else NoiseAdapter(nm, config.adaptive_noise)
        #: per adapted parameter, (value, std) when it last was settled while the filter was consistent
        self.settled: dict[str, tuple[float, float]] = {}
        #: the floor of |value| in the settled test: the prior std for one configured at 0 (an offset)
        self._settle_floor = np.array([a.std if config.eta[param_index(a.name)] == 0.0 else 0.0
                                       for a in config.adapted])
        self._edited = False        # the gate set the filter's state back since its last sample
        self.started = False
        self._start_parameters: dict[str, float] = {}
        self.adapting = True

    @property
    def sensor_names(self) -> tuple[str, ...]:
        return self.system.sensors.names

    def reset(self, u0: float | None = None, parameters: dict[str, float] | None = None) -> None:
        """Back to the configured initial state, optionally with learned ``parameters``.

        With ``u0`` the filter restarts now at that speed; without, it restarts at the first
        sample, from that sample's wheel speed, and still with ``parameters``."""
        self._start_parameters = dict(parameters or {})
        chi0 = self.ekf.chi0.copy()
        if u0 is not None:
            chi0[0] = u0
        for name, value in self._start_parameters.items():
            if name in self.system.adapted:
                chi0[N_BASE_STATES + self.system.adapted.index(name)] = value
        self.ekf.reset(chi0, self.P0)
        self.monitor.reset()
        self.guard.reset()
        if self.adapter is not None:
            self.adapter.reset()
            self.ekf.set_noise(self.noise)
        self._restart_gate()
        self.started = u0 is not None

    def _first_speed(self, w: float) -> float:
        """The speed the filter starts at: the first sample's wheel speed, which has nothing
        before it to be held in its place (``filters.plausibility``)."""
        if not self.guard.plausible_speed(float(w)):
            raise MeasurementError(f'inputs must be finite and plausible at the first sample: wheel speed '
                                   f'{brief(w)} m/s')
        return float(w)

    def set_adaptation(self, enabled: bool) -> None:
        self.adapting = bool(enabled)
        self._apply_masks()

    def _apply_masks(self) -> None:
        """The parameters' gains and walks as ``adapting`` and the adaptation gate have them."""
        mask = np.zeros(self.system.n, dtype=bool)
        mask[N_BASE_STATES:] = (not self.adapting) | (self.gate is not None and self.gate.held)
        self.ekf.freeze(mask)
        if self.gate is not None:
            self.ekf.hold_walk(~self.gate.walking)

    def _restart_gate(self) -> None:
        if self.gate is not None:
            self.gate.reset()
        self._apply_masks()

    def _gate_observe(self, chi: np.ndarray, std: np.ndarray) -> None:
        """The gate's decision at the end of a window, applied from the next sample on."""
        params = slice(N_BASE_STATES, None)          # the adapted parameters
        d: Decision | None = None if self.gate is None else self.gate.observe(chi[:, params], std[:, params])
        if d is None:
            return
        if d.reverts:
            chi1, P1 = self.ekf.chi.copy(), self.ekf.P.copy()
            for i in d.reverts:
                a, j = self.config.adapted[i], N_BASE_STATES + i
                value, sd = self.settled.get(a.name, (a.initial, a.std))
                P1[j, :] = P1[:, j] = 0.0
                chi1[j], P1[j, j] = value, sd * sd
            self.ekf.chi, self.ekf.P = chi1, P1
            self._edited = True
        self._apply_masks()

    def step(self, measurements: np.ndarray, steer: float, w: float, with_load_std: bool = True, *,
             w_free: float | None = None) -> Estimate:
        """One sample: ``measurements`` in the configured sensor order (NaN where missing); ``w``
        the driven axle's wheels' speed, ``w_free`` the free axle's (None or NaN: not given, its
        braking slip inferred; ``model.observer.wheel_inputs``)."""
        if not self.started:
            self.reset(u0=self._first_speed(w), parameters=self._start_parameters)
        Y, S, W = self.guard.apply(np.asarray(measurements, dtype=float)[None], [steer], [w])
        free = float(self.guard.free_wheels([np.nan if w_free is None else w_free])[0])
        y, inputs = Y[0], np.r_[S[0], wheel_inputs(float(W[0]), free)]
        fresh = self.ekf.propagates
        res = self.ekf.step(y, inputs)
        chi = res.chi
        j = self.monitor.judge([res.nis], [res.dof], chi[:1], chi[1:2], chi[3:4], inputs[1:2])
        self._track_settled(chi[None], res.std[None], j.verdict)
        noise = self._noise_observe(lambda: BlockStatistics(
            chi[None], res.P[None], y[None], res.used[None], res.innovation[None], np.diag(res.innovation_cov)[None],
            np.array([res.nis]), np.array([res.dof]), inputs[None], self._held(
                chi[None], inputs[None], j.verdict, (S[0], W[0]) != (steer, w), [(0, res.event)] if res.event else []),
            np.array([fresh])))
        if j.diverged is not None:
            res.event = self._recover(y, inputs, j.reason, res.event)
        else:
            self._gate_observe(chi[None], res.std[None])
        if noise is not None:
            self.ekf.set_noise(noise)
        est = self._estimate(res, y, inputs, with_load_std)
        est.consistency = VERDICTS[int(j.verdict[0])]
        return est

    def run_block(self, measurements: np.ndarray, steer: np.ndarray, w: np.ndarray,
                  keep_prior: bool = False, *, w_free: np.ndarray | None = None) -> EstimateBlock:
        """``step`` over N samples (rows of ``measurements``), healthy samples in one compiled
        loop: the same numbers as N calls of ``step``, without N Python round trips.
        ``keep_prior``: with each sample's propagation (``filters.ekf.Priors``, for the smoother)."""
        if len(w) and not self.started:
            self.reset(u0=self._first_speed(np.asarray(w, dtype=float)[0]), parameters=self._start_parameters)
        raw = np.column_stack([np.asarray(steer, dtype=float), np.asarray(w, dtype=float)])
        Y, steer, w = self.guard.apply(np.asarray(measurements, dtype=float).reshape(len(w), -1), steer, w)
        if w_free is not None:
            w_free = self.guard.free_wheels(w_free)
        bad = np.flatnonzero(~(np.isfinite(steer) & np.isfinite(w)))
        if bad.size:                       # before any sample is run (the runs end at the gate's windows)
            raise MeasurementError(f'inputs must be finite [steer, w]; row {int(bad[0])} is '
                                   f'{[float(steer[bad[0]]), float(w[bad[0]])]}')
        U = np.column_stack([steer, wheel_inputs(w, w_free).T])
        r, verdict = self._run_judged(Y, U, (U[:, :2] != raw).any(axis=1), keep_prior)
        N, names = len(U), self.system.state_names
        Fz, Fz_std, alpha = (a.copy() for a in r.loads)
        for k in np.flatnonzero(np.isnan(Fz[:, 0])):       # samples reset: loads at the restored state
            Fz[k], Fz_std[k], alpha[k] = self._loads_at(r.chi[k], r.P[k], U[k], True)
        states, state_std, parameters, parameter_std = self.named(r.chi, r.P)
        return EstimateBlock(
            states=states, state_std=state_std, parameters=parameters, parameter_std=parameter_std, Fz=Fz,
            Fz_std=Fz_std, alpha=alpha, sensor_names=self.sensor_names, measured=Y, predicted=r.y_pred,
            innovation=r.innovation, innovation_std=np.sqrt(r.innovation_var), used=r.used, rejected=r.rejected,
            nis=r.nis, dof=r.dof, covariance=r.P, state_names=names, adapting=np.full(N, self.adapting),
            events=r.events, consistency=verdict, logdet=r.logdet, prior=r.prior, chi=r.chi)

    def named(self, chi: np.ndarray, P: np.ndarray) -> tuple[dict[str, np.ndarray], ...]:
        """(states with the sideslips, their std, adapted parameters, their std) by name, for
        states (N, n) and covariances (N, n, n): the filter's or the smoother's."""
        std = np.sqrt(np.maximum(np.diagonal(P, axis1=1, axis2=2), 0.0))
        beta, beta_std = self._sideslips(chi, P)
        adapted = list(enumerate(self.system.adapted, start=N_BASE_STATES))
        return ({k: chi[:, i] for i, k in enumerate(STATE_FIELDS)} | beta,
                {k: std[:, i] for i, k in enumerate(STATE_FIELDS)} | beta_std,
                {p: chi[:, i] for i, p in adapted}, {p: std[:, i] for i, p in adapted})

    def _run_judged(self, Y: np.ndarray, U: np.ndarray, replaced: np.ndarray,
                    keep_prior: bool = False) -> tuple[BlockResult, np.ndarray]:
        """``ekf.run`` over the samples, judged by the monitor: where the filter diverged at sample
        k it is recovered (``_recover``) and the samples after k are run again from there. The
        runs end at the adaptation gate's windows, where it decides, and at the noise adapter's
        intervals (``replaced``: the samples whose inputs the guard replaced)."""
        parts, verdicts, a, N = [], [], 0, len(U)
        while a < N or not parts:
            b = min(N, a + (N if self.gate is None else self.gate.span()),
                    a + (N if self.adapter is None else self.adapter.span()))
            fresh = self.ekf.propagates
            r = self.ekf.run(Y[a:b], U[a:b], keep_prior)
            if keep_prior and self._edited and len(r.nis):
                r.prior.Phi[0] = np.nan         # propagated from a state the gate set back: the chain breaks
            self._edited = False
            j = self.monitor.judge(r.nis, r.dof, r.chi[:, 0], r.chi[:, 1], r.chi[:, 3], U[a:b, 1])
            stop = len(r.nis) if j.diverged is None else j.diverged + 1
            self._track_settled(r.chi[:stop], r.std[:stop], j.verdict[:stop])
            noise = self._noise_observe(lambda: _statistics(r, stop, Y[a:a + stop], U[a:a + stop], fresh, self._held(
                r.chi[:stop], U[a:a + stop], j.verdict[:stop], replaced[a:a + stop], r.events)))
            events = [(k + a, e) for k, e in r.events if k < stop]
            if j.diverged is not None:
                k = j.diverged
                ev = self._recover(Y[a + k], U[a + k], j.reason, dict(r.events).get(k))
                events = [(i, e) for i, e in events if i != a + k] + [(a + k, ev)]
            else:
                self._gate_observe(r.chi, r.std)
            if noise is not None:
                self.ekf.set_noise(noise)
            parts.append(_sliced(r, stop, events))
            verdicts.append(j.verdict[:stop])
            a += stop
            if not N:
                break
        return _joined(parts), np.concatenate(verdicts)

    def _held(self, chi: np.ndarray, U: np.ndarray, verdict: np.ndarray, replaced, events) -> np.ndarray:
        """The samples the noise adaptation skips: a divergence, a physically impossible state, an
        input the guard replaced, a reset of the filter."""
        held = (verdict == DIVERGED) | self.monitor.implausible(chi[:, 0], chi[:, 1], chi[:, 3], U[:, 1])
        held |= np.asarray(replaced, dtype=bool)
        for k, _ in events:
            if k < len(held):
                held[k] = True
        return held

    def _noise_observe(self, statistics) -> NoiseMatrices | None:
        """The noise adapter's update from ``statistics()`` (a ``BlockStatistics``), before the
        filter's masks change; None without adaptation or inside an interval."""
        if self.adapter is None:
            return None
        return self.adapter.observe(statistics(), *self.ekf.packed_constants())

    def _track_settled(self, chi: np.ndarray, std: np.ndarray, verdict: np.ndarray) -> None:
        """Remember each adapted parameter's last value and std at which it was settled (1 sigma at
        most ``SETTLED_RSD`` of its value; of its prior std for one configured at 0, a sensor's
        offset, whose value may be 0) while the filter was consistent."""
        for i, (a, floor) in enumerate(zip(self.config.adapted, self._settle_floor), start=N_BASE_STATES):
            ok = (verdict == CONSISTENT) & (std[:, i] <= SETTLED_RSD * np.maximum(np.abs(chi[:, i]), floor))
            if ok.any():
                k = int(np.flatnonzero(ok)[-1])
                self.settled[a.name] = (float(chi[k, i]), float(std[k, i]))

    def _recover(self, y: np.ndarray, inputs: np.ndarray, reason: str, event: str | None) -> str:
        """Re-initialise a diverged filter from the measurements of this sample: each adapted
        parameter back to its last settled value (std as then), else to its configured initial
        value and std; u from the wheel speed, p and r from the gyros where there are (r from the
        lateral acceleration at the CoG over u where there is no yaw gyro: ``_lateral_at_cog``),
        v and the roll angle at the model's steady turn for them (``_settle_turn``, from the
        linear tyres' ``_steady_lateral_velocity`` and roll 0), with the initial covariance (a
        wider one only makes the first corrections after a restart overshoot further; see
        docs/faults.md). The next sample is not propagated to."""
        chi, P = self.ekf.chi.copy(), self.P0.copy()
        w = float(inputs[1])
        kinds = {s.kind: j for j, s in reversed(list(enumerate(self.system.sensors.sensors)))}

        def read(kind: str) -> float:
            j = kinds.get(kind)
            return float(y[j]) if j is not None and np.isfinite(y[j]) else math.nan

        for i, a in enumerate(self.config.adapted, start=N_BASE_STATES):
            value, sd = self.settled.get(a.name, (a.initial, a.std))
            chi[i] = value
            P[i, i] = sd * sd
        r = read('gyro_z')
        if not math.isfinite(r):
            ay = self._lateral_at_cog(y, chi)
            r = ay / w if math.isfinite(ay) and abs(w) > 1.0 else 0.0
        p = read('gyro_x')
        v = self._steady_lateral_velocity(chi, w, r)
        chi[:N_BASE_STATES] = [w, v, p if math.isfinite(p) else 0.0, r, 0.0]
        self._settle_turn(chi, inputs)
        self.ekf.reinitialise(chi, P)
        self._restart_gate()
        if self.adapter is not None:
            self.ekf.set_noise(self.adapter.recovered(self.monitor.W))
        what = f'diverged: {reason}; vehicle states re-initialised from the measurements'
        return what if event is None else f'{event}; {what}'

    def _settle_turn(self, chi: np.ndarray, inputs: np.ndarray) -> None:
        """v and the roll angle of ``chi`` (in place) at the model's own steady turn for its u, p, r
        and this sample's inputs: v-dot = p-dot = 0, by Newton's method (forward differences) from
        the linear tyres' v and roll 0, which the model's accelerations do not balance: from there
        the accelerometers' first corrections throw roll and v off, the more so without gyros.
        Left as they are where Newton's method does not settle on a plausible turn (a
        standstill, a saturated axle)."""
        u = float(chi[0])
        if abs(u) < 1.0:
            return
        inputs = np.asarray(inputs, dtype=float)

        def residual(z: np.ndarray) -> np.ndarray:
            c = chi.copy()
            c[1], c[4] = z
            d = self.system.derivatives(c, inputs)
            return np.array([d[1], d[2]])

        z = np.array([chi[1], chi[4]])
        for _ in range(SETTLE_STEPS):
            f0 = residual(z)
            J = np.column_stack([(residual(z + dz) - f0) / h for dz, h in zip(np.diag(SETTLE_DIFF), SETTLE_DIFF)])
            try:
                step = np.clip(np.linalg.solve(J, -f0), -SETTLE_MAX_STEP, SETTLE_MAX_STEP)
            except np.linalg.LinAlgError:
                return
            z = z + step
            if np.all(np.abs(step) <= SETTLE_DIFF):
                break
        else:
            return
        plausible = abs(z[1]) <= SETTLE_MAX_ROLL and abs(z[0]) <= math.tan(self.monitor.o.max_sideslip) * abs(u)
        if np.all(np.isfinite(z)) and plausible:
            chi[1], chi[4] = z

    def _lateral_at_cog(self, y: np.ndarray, chi: np.ndarray) -> float:
        """The lateral accelerometers' reading at the CoG: with two or more along the car, their
        line (a_y = a_y,cog + x r', x from the CoG) at x = 0, so that the yaw acceleration a
        sensor at an axle feels is not read as yaw rate (at 7 m/s, b r' is as large as u r);
        with one (or all within 0.1 m of each other), the first one's reading; NaN without."""
        sensors = self.system.sensors.sensors
        eta = self.system.parameters_of(chi)
        at = {'front': float(eta[param_index('b')]), 'rear': -float(eta[param_index('c')]), 'cog': 0.0}
        pts = [(at[s.axle] + s.x, float(y[j])) for j, s in enumerate(sensors)
               if s.kind == 'accel_y' and np.isfinite(y[j])]
        if not pts:
            return math.nan
        x, a = np.array(pts).T
        if np.ptp(x) < 0.1:
            return float(a[0])
        return float(np.polyfit(x, a, 1)[1])              # the line's value at x = 0

    def _steady_lateral_velocity(self, chi: np.ndarray, u: float, r: float) -> float:
        """v (REP-103) in the steady turn at speed u and yaw rate r: the rear axle carries
        m u r b / L at the slip angle (c r - v) / u of its linear tyres. v = 0 instead gives the
        rear tyres the slip c r / u, saturated at low speed (8 deg at 6 m/s and 0.65 rad/s), where
        the correction's linearisation then sends v the wrong way. (u r, not the lateral
        accelerometer: in one sample it carries its noise and the roll's g sin(phi).)"""
        eta = self.system.parameters_of(chi)
        m, b, c, C_r = (float(eta[param_index(n)]) for n in ('m', 'b', 'c', 'C_alpha_r'))
        return r * (c - m * b * u * u / (2.0 * C_r * (b + c)))

    def _sideslips(self, chi: np.ndarray, P: np.ndarray) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
        """``sideslip`` (at ``config.sideslip_point``), ``sideslip_ref``, ``sideslip_cog`` and those
        of ``sideslip_points`` for states (N, n), with their std."""
        e = {n: self._parameter(chi, n) for n in ('b', 'c', 'h', 'hf', 'hr')}
        zero = np.zeros(len(chi))
        at = {'sideslip_ref': (zero, zero, zero), 'sideslip_cog': (zero, zero, e['h'])}
        point = self.config.sideslip_point
        points = self.sideslip_points | ({'sideslip': point} if isinstance(point, BodyPoint) else {})
        at |= {name: pt.from_O(e['b'], e['c'], e['h'], e['hf'], e['hr']) for name, pt in points.items()}
        beta, std = {}, {}
        for name, (x, y, z) in at.items():
            beta[name], std[name] = sideslip(chi, P, x, y, z, self.system.options.u_min)
        if not isinstance(point, BodyPoint):
            same = 'sideslip_ref' if point == 'reference' else 'sideslip_cog'
            beta['sideslip'], std['sideslip'] = beta[same], std[same]
        order = ['sideslip', 'sideslip_ref', 'sideslip_cog', *self.sideslip_points]
        return {k: beta[k] for k in order}, {k: std[k] for k in order}

    def _parameter(self, chi: np.ndarray, name: str) -> np.ndarray:
        """A parameter at states (N, n): adapted or configured."""
        if name in self.system.adapted:
            return chi[:, N_BASE_STATES + self.system.adapted.index(name)]
        return np.full(len(chi), self.system.eta[param_index(name)])

    def _loads(self, res: StepResult, inputs: np.ndarray, with_std: bool):
        return res.loads if res.loads is not None else self._loads_at(res.chi, res.P, inputs, with_std)

    def _loads_at(self, chi: np.ndarray, P: np.ndarray, inputs: np.ndarray, with_std: bool):
        if not with_std:
            out = self.system.outputs(chi, inputs)
            return out.Fz, np.full(4, np.nan), out.alpha
        s, o = self.system, self.config.filter
        return compiled.loads(chi, float(inputs[0]), np.ascontiguousarray(inputs[1:]), P, s.eta, s.adapted_index,
                              s.opt, s.sens, compiled.tape_argument(s, o.jacobian, o.native))

    def _estimate(self, res: StepResult, y: np.ndarray, inputs: np.ndarray, with_load_std: bool) -> Estimate:
        chi, P = res.chi, res.P
        std = res.std.tolist()
        x = chi.tolist()
        names = self.system.state_names
        states = dict(zip(STATE_FIELDS, x))
        state_std = dict(zip(STATE_FIELDS, std))
        beta, beta_std = self._sideslips(chi[None], P[None])
        states.update((k, float(v[0])) for k, v in beta.items())
        state_std.update((k, float(v[0])) for k, v in beta_std.items())
        Fz, Fz_std, alpha = self._loads(res, inputs, with_load_std)
        params = dict(zip(self.system.adapted, x[N_BASE_STATES:]))
        pstd = dict(zip(self.system.adapted, std[N_BASE_STATES:]))
        return Estimate(states=states, state_std=state_std, parameters=params, parameter_std=pstd,
                        Fz=Fz, Fz_std=Fz_std, alpha=alpha, sensor_names=self.sensor_names, measured=y,
                        predicted=res.y_pred, innovation=res.innovation,
                        innovation_std=np.sqrt(res.innovation_cov.diagonal()), used=res.used,
                        rejected=res.rejected, nis=res.nis, dof=res.dof, covariance=P, state_names=names,
                        adapting=self.adapting, event=res.event)


_BLOCK_FIELDS = ('chi', 'P', 'y_pred', 'innovation', 'innovation_var', 'used', 'rejected', 'nis', 'dof', 'logdet')


def _statistics(r: BlockResult, stop: int, Y: np.ndarray, U: np.ndarray, fresh: bool,
                held: np.ndarray) -> BlockStatistics:
    """The first ``stop`` samples of ``r`` as the noise adapter reads them."""
    after_event = np.zeros(stop, dtype=bool)
    for k, _ in r.events:
        if k + 1 < stop:
            after_event[k + 1] = True
    fresh_k = ~after_event
    fresh_k[0] = fresh
    return BlockStatistics(r.chi[:stop], r.P[:stop], Y, r.used[:stop], r.innovation[:stop], r.innovation_var[:stop],
                           r.nis[:stop], r.dof[:stop], U, held, fresh_k)


def _sliced(r: BlockResult, stop: int, events: list[tuple[int, str]]) -> BlockResult:
    return BlockResult(**{f: getattr(r, f)[:stop] for f in _BLOCK_FIELDS},
                       loads=tuple(a[:stop] for a in r.loads), events=events,
                       prior=None if r.prior is None else r.prior[:stop])


def _joined(parts: list[BlockResult]) -> BlockResult:
    if len(parts) == 1:
        return parts[0]
    return BlockResult(**{f: np.concatenate([getattr(p, f) for p in parts]) for f in _BLOCK_FIELDS},
                       loads=tuple(np.concatenate([p.loads[i] for p in parts]) for i in range(3)),
                       events=[e for p in parts for e in p.events],
                       prior=None if parts[0].prior is None else Priors.joined([p.prior for p in parts]))

"""Linear time-invariant Kalman filter baseline of Sec. 3.1.

The linear model is the observer model linearised about straight running at a constant speed
u0: the reduced state z = [r, v, p, roll] (REP-103), u held constant, and the tyres reduced to
their cornering stiffness (the slope of the magic formula at zero slip, B C D C_alpha). The
Jacobians of the nonlinear model at that point are exactly the linear equations (2), (4), (5)
with linear tyre multipliers of the slips (8). Exponential (zero-order hold) discretisation
gives A, B, C, D of (12); the gain is time-invariant, from the algebraic Riccati equation (14)
with the cross covariance S, and the filter runs in the predictor form (13).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from ..model.system import ObserverSystem
from .errors import FilterError, NoiseMatrixError
from .jacobian import complex_step
from .noise import NoiseMatrices

LINEAR_STATES: tuple[str, ...] = ('r', 'v', 'p', 'roll')
_STATE_INDEX = np.array([3, 1, 2, 4])     # positions of r, v, p, roll in [u, v, p, r, roll]


@dataclass
class LinearModel:
    """z_{k+1} = A z_k + B delta_k, y_k = y0 + C z_k + D delta_k (eq. (12))."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    y0: np.ndarray
    u0: float
    T: float
    Ac: np.ndarray
    Bc: np.ndarray
    state_names: tuple[str, ...] = LINEAR_STATES

    @property
    def state_index(self) -> np.ndarray:
        return _STATE_INDEX

    @classmethod
    def from_system(cls, system: ObserverSystem, u0: float, T: float = 0.02) -> LinearModel:
        if system.n != 5:
            raise FilterError('the linear model is built from the observer without parameter states')
        x0 = np.array([u0, 0.0, 0.0, 0.0, 0.0])
        # Jacobians w.r.t. [x, steer] at straight running with free-rolling wheels (w = u0).
        def fn(batch):
            x, d = batch[:5], batch[5]
            inputs = np.stack([d, np.full(d.shape, u0, dtype=batch.dtype)])
            return system.evaluate(x, inputs)
        (f0, y0), (J, Hj) = complex_step(fn, np.r_[x0, 0.0])
        idx = _STATE_INDEX
        Ac, Bc = J[np.ix_(idx, idx)], J[idx, 5]
        C, D = Hj[:, idx], Hj[:, 5]
        # Zero-order-hold discretisation through the augmented matrix exponential.
        M = np.zeros((5, 5))
        M[:4, :4], M[:4, 4] = Ac, Bc
        E = scipy.linalg.expm(M * T)
        return cls(A=E[:4, :4], B=E[:4, 4], C=C, D=D, y0=y0, u0=float(u0), T=T, Ac=Ac, Bc=Bc)


def riccati_gain(A: np.ndarray, C: np.ndarray, Q: np.ndarray, R: np.ndarray, S: np.ndarray,
                 tol: float = 1e-12, max_iter: int = 100000) -> tuple[np.ndarray, np.ndarray]:
    """Steady-state P and predictor gain K of (14), (15) by fixed-point iteration.

    P = G P G^T - G P C^T (C P C^T + R)^-1 C P G^T + Q-bar,  K = (A P C^T + S)(C P C^T + R)^-1,
    with G = A - S R^-1 C and Q-bar = Q - S R^-1 S^T.
    """
    SRinv = np.linalg.solve(R, S.T).T
    G = A - SRinv @ C
    Qbar = Q - SRinv @ S.T
    P = np.array(Qbar, dtype=float)
    for _ in range(max_iter):
        W = C @ P @ C.T + R
        P_new = G @ P @ G.T - G @ P @ C.T @ np.linalg.solve(W, C @ P @ G.T) + Qbar
        P_new = 0.5 * (P_new + P_new.T)
        if np.max(np.abs(P_new - P)) <= tol * max(1.0, np.max(np.abs(P_new))):
            P = P_new
            break
        P = P_new
    else:
        raise FilterError('Riccati iteration did not converge (is (A, C) detectable?)')
    K = (A @ P @ C.T + S) @ np.linalg.inv(C @ P @ C.T + R)
    return P, K


class LinearKalmanFilter:
    """Predictor-form filter (13): z_{k+1} = (A - K C) z_k + (B - K D) delta_k + K (y_k - y0)."""

    def __init__(self, model: LinearModel, noise: NoiseMatrices) -> None:
        if tuple(noise.state_names) != model.state_names:
            raise NoiseMatrixError(f'linear filter needs noise matrices for states {list(model.state_names)}, '
                                   f'got {list(noise.state_names)}')
        if noise.m != len(model.y0):
            raise NoiseMatrixError(f'noise matrices are for {noise.m} sensors, the model has {len(model.y0)}')
        self.model = model
        self.noise = noise
        self.P, self.K = riccati_gain(model.A, model.C, noise.Q, noise.R, noise.S)
        self.z = np.zeros(4)

    def step(self, y: np.ndarray, delta: float) -> np.ndarray:
        """Return the current estimate z_k (predicted from data up to k-1) and advance with y_k."""
        mdl = self.model
        z = self.z
        y_pred = mdl.y0 + mdl.C @ z + mdl.D * delta
        self.z = mdl.A @ z + mdl.B * delta + self.K @ (y - y_pred)
        return z

    def run(self, measurements: np.ndarray, delta: np.ndarray) -> np.ndarray:
        """Estimates (N, 4) of [r, v, p, roll] over a record."""
        out = np.empty((len(delta), 4))
        for k in range(len(delta)):
            out[k] = self.step(measurements[k], delta[k])
        return out

    def sensors(self, z: np.ndarray, delta: np.ndarray) -> np.ndarray:
        return self.model.y0 + z @ self.model.C.T + np.outer(delta, self.model.D)


class SpeedScheduledFilter:
    """The linear baseline a user would write for a log: the model of ``LinearModel`` rebuilt at
    the current speed (the wheel-speed input w, in steps of ``speed_step``), a Kalman filter with
    a time-varying gain, readings that are missing skipped, on the EKF's timeline. Its noise is
    the EKF's for these states (``noise``: 5-state matrices of the one-sample model errors;
    the discrete process noise T^2 Q, the cross covariance T S), so that the two differ only in
    the model: linear tyres, no speed state, no load transfer.

    ``step(y, steer, w)`` propagates from the previous sample (predict, with its inputs and the
    decorrelation of S) and corrects with ``y``; it returns z_k(+) = [r, v, p, roll] and its std."""

    def __init__(self, system: ObserverSystem, noise: NoiseMatrices, T: float, speed_step: float = 0.5,
                 P0: np.ndarray | None = None) -> None:
        if system.n != 5:
            raise FilterError('the linear baseline is built from the observer without parameter states')
        idx = [noise.state_names.index(s) for s in LINEAR_STATES]
        self.system, self.T, self.speed_step = system, float(T), float(speed_step)
        self.Q = T * T * noise.Q[np.ix_(idx, idx)]
        self.S = T * noise.S[idx]
        self.R = noise.R
        self._models: dict[int, LinearModel] = {}
        self.P0 = np.diag([0.05, 0.2, 0.1, 0.02]) ** 2 if P0 is None else np.asarray(P0, dtype=float)
        self.reset()

    def reset(self) -> None:
        self.z = np.zeros(4)
        self.P = self.P0.copy()
        self._prev: tuple[LinearModel, float, np.ndarray, np.ndarray] | None = None

    def model(self, w: float) -> LinearModel:
        """The model at the speed bin of ``w`` (at least 1 m/s: the slips diverge at standstill)."""
        key = int(round(max(abs(w), 1.0) / self.speed_step))
        if key not in self._models:
            self._models[key] = LinearModel.from_system(self.system, key * self.speed_step * np.sign(w or 1.0), self.T)
        return self._models[key]

    def step(self, y: np.ndarray, steer: float, w: float) -> tuple[np.ndarray, np.ndarray]:
        if self._prev is not None:
            mdl, delta, e, used = self._prev
            A, B = mdl.A, mdl.B
            Q, G, corr = self.Q, mdl.A, np.zeros(4)
            if used.any():
                Su, Ru = self.S[:, used], self.R[np.ix_(used, used)]
                SRinv = np.linalg.solve(Ru, Su.T).T
                G = A - SRinv @ mdl.C[used]
                Q = self.Q - SRinv @ Su.T
                corr = SRinv @ e
            self.z = A @ self.z + B * delta + corr
            self.P = G @ self.P @ G.T + 0.5 * (Q + Q.T)
        mdl = self.model(w)
        y = np.asarray(y, dtype=float)
        used = np.isfinite(y)
        e = np.zeros(0)
        if used.any():
            C = mdl.C[used]
            e = y[used] - (mdl.y0[used] + C @ self.z + mdl.D[used] * steer)
            Sm = C @ self.P @ C.T + self.R[np.ix_(used, used)]
            K = np.linalg.solve(Sm, C @ self.P).T
            self.z = self.z + K @ e
            IKC = np.eye(4) - K @ C
            self.P = IKC @ self.P @ IKC.T + K @ self.R[np.ix_(used, used)] @ K.T
            e = y[used] - (mdl.y0[used] + C @ self.z + mdl.D[used] * steer)
        self._prev = (mdl, float(steer), e, used)
        return self.z.copy(), np.sqrt(np.maximum(np.diag(self.P), 0.0))

"""Noise matrices Q, R, S from a reference run (Secs. 4.1, 4.3, 4.5).

Residuals, evaluated at the true states and (for parameter states) the true parameters:

* extended filter: omega_k = (chi_k+1 - phi(chi_k)) / T, the error over one sample of the very
  propagation phi the filter runs (``filters.propagation``: RK4 with the inputs of the interval
  by default, or the Euler step (21), where omega_k = (x_k+1 - x_k) / T - f(x_k, eta_k, u_k)),
  so that the filter's one-sample prediction error is T omega_k and Q = E(omega omega^T) is what
  it experiences; for a parameter state omega_a,k = (eta_a,k+1 - eta_a,k) / T, the rate of the
  perturbation of Sec. 4.3; v_k = y_k - h(x_k, eta_k, u_k);
* linear filter: omega_k = z_{k+1} - A z_k - B delta_k and v_k = y_k - y0 - C z_k - D delta_k (eq. (12)).

and E(e_k e_k^T) of eq. (16) over the run. The second moment (not the covariance about the mean)
is used, as printed, so that a bias of the model counts as error; ``center=True`` subtracts
the means instead.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..filters import propagation
from ..filters.compiled import model_errors, tape_argument
from ..filters.ekf import EKFOptions
from ..filters.linear_kf import LinearModel
from ..filters.noise import NoiseMatrices
from ..model.system import ObserverSystem
from .errors import ReferenceRunError
from .reference import ReferenceRun


@dataclass
class Residuals:
    state_names: tuple[str, ...]
    sensor_names: tuple[str, ...]
    omega: np.ndarray      # (K, n)
    v: np.ndarray          # (K, m)
    T: float
    propagation: str | None = None      # the rule omega was formed with (``propagation.name``)

    def second_moments(self, center: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        e = np.hstack([self.omega, self.v])
        if center:
            e = e - e.mean(axis=0)
        M = e.T @ e / len(e)
        n = self.omega.shape[1]
        return M[:n, :n], M[n:, n:], M[:n, n:]

    def rms(self) -> tuple[np.ndarray, np.ndarray]:
        return np.sqrt(np.mean(self.omega ** 2, axis=0)), np.sqrt(np.mean(self.v ** 2, axis=0))

    @staticmethod
    def pool(items: Sequence[Residuals]) -> Residuals:
        """Residuals of several runs as one sample (for identification from several bags)."""
        first = items[0]
        for r in items[1:]:
            if (r.state_names, r.sensor_names, r.T, r.propagation) != (first.state_names, first.sensor_names,
                                                                       first.T, first.propagation):
                raise ReferenceRunError('pooled runs must have the same states, sensors, sample time and propagation')
        return Residuals(first.state_names, first.sensor_names, np.vstack([r.omega for r in items]),
                         np.vstack([r.v for r in items]), first.T, first.propagation)


def _true_extended_state(run: ReferenceRun, system: ObserverSystem) -> np.ndarray:
    missing = [n for n in system.adapted if n not in run.eta]
    if missing:
        raise ReferenceRunError(
            f'reference run has no true values of adapted parameter(s) {missing}; '
            f'run the identification scenario with these parameters perturbed (known: {sorted(run.eta)})')
    cols = [run.states] + [np.asarray(run.eta[n])[:, None] for n in system.adapted]
    return np.hstack(cols)


def ekf_residuals(run: ReferenceRun, system: ObserverSystem, options: EKFOptions | None = None) -> Residuals:
    """omega, omega_a and v of the extended filter's model along ``run``: omega_k is the error of
    the propagation the filter runs with ``options`` (``filters.propagation``; default: the
    default ``EKFOptions`` at the run's sample time) over [t_k, t_k+1], divided by T."""
    if not run.T > 0:
        raise ReferenceRunError(f'sample time must be positive, got {run.T}')
    options = options or EKFOptions(T=run.T)
    if abs(options.T - run.T) > 1e-9 * run.T:
        raise ReferenceRunError(f'the filter samples every {options.T} s, the reference run every {run.T} s')
    chi = _true_extended_state(run, system)                       # (N, n)
    y = run.measurements(system.sensors.names)
    _, h = system.evaluate(chi.T, run.inputs.T)
    omega = model_errors(np.ascontiguousarray(chi), np.ascontiguousarray(run.inputs), run.T,
                         propagation.METHODS[options.discretisation], propagation.INPUTS[options.inputs],
                         options.max_step_rho, options.max_substeps, system.eta, system.adapted_index, system.opt,
                         system.sens, tape_argument(system, 'forward'))     # (N - 1, n), parameter rows: rates
    v = (y - h.T)[:-1]                                             # v_k with omega_k over [t_k, t_k+1]
    if not (np.all(np.isfinite(omega)) and np.all(np.isfinite(v))):
        raise ReferenceRunError('non-finite residuals: check the sensor channels of the reference run')
    return Residuals(system.state_names, system.sensors.names, omega, v, run.T, propagation.name(options))


def identify(residuals: Residuals, center: bool = False, meta: dict | None = None) -> NoiseMatrices:
    """Q, R, S of eq. (16) (and the parameter blocks of eq. (23)) from residuals."""
    Q, R, S = residuals.second_moments(center)
    return NoiseMatrices(residuals.state_names, residuals.sensor_names, Q, R, S, residuals.T,
                         kind='identified', meta=dict(meta or {}), propagation=residuals.propagation)


def nominal(residuals: Residuals, lambda_mod: float, n_model_states: int = 5,
            meta: dict | None = None) -> NoiseMatrices:
    """Nominal diagonal matrices of Sec. 4.5: Q_ii = lambda_mod mean(omega_i^2) for the model
    states, mean(omega_a^2) for parameter states, R_jj = lambda_mod mean(v_j^2), S = 0."""
    if not lambda_mod > 0:
        raise ValueError(f'lambda_mod must be positive, got {lambda_mod}')
    ms_w = np.mean(residuals.omega ** 2, axis=0)
    ms_v = np.mean(residuals.v ** 2, axis=0)
    q = ms_w.copy()
    q[:n_model_states] *= lambda_mod
    n, m = len(q), len(ms_v)
    return NoiseMatrices(residuals.state_names, residuals.sensor_names, np.diag(q), np.diag(lambda_mod * ms_v),
                         np.zeros((n, m)), residuals.T, kind='nominal',
                         meta={'lambda_mod': lambda_mod, **(meta or {})}, propagation=residuals.propagation)


def linear_residuals(run: ReferenceRun, model: LinearModel, sensor_names: Sequence[str]) -> Residuals:
    """omega_k, v_k of the linear model (12) along ``run`` (discrete-time residuals)."""
    z = run.states[:, model.state_index]                           # (N, 4)
    delta = run.inputs[:, 0]
    y = run.measurements(sensor_names)
    omega = z[1:] - z[:-1] @ model.A.T - np.outer(delta[:-1], model.B)
    v = (y - model.y0 - z @ model.C.T - np.outer(delta, model.D))[:-1]
    return Residuals(model.state_names, tuple(sensor_names), omega, v, run.T)

"""The observer as a state-space system for the filter: states, parameter states and sensors.

The extended state of Sec. 3.3 is chi = [u, v, p, r, roll, eta_a] (REP-103 axes), where
``eta_a`` is any subset of the 23 parameters, chosen by name. Parameter states are random walks
(f_a = 0, eq. (22)). Inputs are ``[steer, w]``: front road-wheel angle (rad, positive left) and
front wheel speed (m/s).
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .observer import STATE_NAMES, STATE_SIGN, ModelEvaluation, ModelOptions, evaluate_sae
from .parameters import PARAM_INDEX, PARAM_NAMES, SPECS, default_parameters, param_index
from .sensors import SensorSet

INPUT_NAMES: tuple[str, ...] = ('steer', 'w')
_H, _HF, _HR = PARAM_INDEX['h'], PARAM_INDEX['hf'], PARAM_INDEX['hr']


@dataclass
class SystemOutputs:
    """Model quantities at one extended state, REP-103 axes."""

    xdot: np.ndarray       # (5,)
    y: np.ndarray          # (m,) predicted sensors
    Fz: np.ndarray         # (4,) fl, fr, rl, rr
    alpha: np.ndarray      # (4,) slip angles (tan), positive -> force to the left
    Fy: np.ndarray         # (4,) tyre lateral forces, REP-103 (positive left)
    Fx: np.ndarray         # (4,) tyre longitudinal forces


class ObserverSystem:
    """f_chi and h of eqs. (17), (22) for a chosen sensor set and parameter-state subset."""

    def __init__(self, sensors: SensorSet, adapted: Sequence[str] = (),
                 eta: np.ndarray | None = None, options: ModelOptions | None = None) -> None:
        self.sensors = sensors
        self.options = options or ModelOptions()
        self.eta = default_parameters() if eta is None else np.array(eta, dtype=float)
        if self.eta.shape != (len(PARAM_NAMES),):
            raise ValueError(f'eta must have {len(PARAM_NAMES)} entries, got shape {self.eta.shape}')
        self.adapted: tuple[str, ...] = tuple(adapted)
        self.adapted_index = np.array([param_index(n) for n in self.adapted], dtype=int)
        if len(set(self.adapted)) != len(self.adapted):
            raise ValueError(f'adapted parameters listed twice: {self.adapted}')
        self.state_names: tuple[str, ...] = STATE_NAMES + self.adapted
        self.n = len(self.state_names)
        self.m = len(sensors)
        self.lower = np.concatenate([np.full(5, -np.inf), [SPECS[n].lower for n in self.adapted]])
        self.upper = np.concatenate([np.full(5, np.inf), [SPECS[n].upper for n in self.adapted]])
        self._h_moves_cog_only = 'h' in self.adapted and self.options.h_geometry == 'fixed_roll_centres'
        if self._h_moves_cog_only and ('hf' in self.adapted or 'hr' in self.adapted):
            raise ValueError("adapting h with hf or hr needs ModelOptions(h_geometry='paper')")

    def initial_state(self, u0: float, eta_a0: Sequence[float] | None = None) -> np.ndarray:
        chi = np.zeros(self.n)
        chi[0] = u0
        chi[5:] = self.eta[self.adapted_index] if eta_a0 is None else eta_a0
        return chi

    def parameters_of(self, chi: np.ndarray) -> np.ndarray:
        """Full parameter vector(s) with the adapted entries taken from ``chi`` (n,) or (n, N)."""
        if chi.ndim == 1:
            eta = self.eta.astype(chi.dtype)
        else:
            eta = np.repeat(self.eta.astype(chi.dtype)[:, None], chi.shape[1], axis=1)
        eta[self.adapted_index] = chi[5:]
        if self._h_moves_cog_only:
            # the roll centres stay where the configuration put them (ModelOptions.h_geometry)
            dh = chi[5 + self.adapted.index('h')] - self.eta[_H]
            eta[_HF] = self.eta[_HF] + dh
            eta[_HR] = self.eta[_HR] + dh
        return eta

    def _evaluate(self, chi, inputs) -> tuple[ModelEvaluation, np.ndarray, np.ndarray]:
        x_sae = chi[:5] * STATE_SIGN.reshape((5,) + (1,) * (chi.ndim - 1))
        eta = self.parameters_of(chi)
        ev = evaluate_sae(x_sae, eta, -inputs[0], inputs[1], self.options)
        return ev, x_sae, eta

    def evaluate(self, chi: np.ndarray, inputs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(chi_dot, y)`` for extended state(s) ``chi`` of shape (n,) or (n, N), real or complex."""
        ev, x_sae, eta = self._evaluate(chi, inputs)
        y = self.sensors.measure_sae(x_sae, ev.xdot, eta, self.options.g)
        sign = STATE_SIGN.reshape((5,) + (1,) * (chi.ndim - 1))
        chidot = np.concatenate([ev.xdot * sign, np.zeros_like(chi[5:])])
        return chidot, y

    def derivatives(self, chi: np.ndarray, inputs: np.ndarray) -> np.ndarray:
        return self.evaluate(chi, inputs)[0]

    def outputs(self, chi: np.ndarray, inputs: np.ndarray) -> SystemOutputs:
        """Derivatives, sensors and tyre quantities at one extended state (REP-103)."""
        ev, x_sae, eta = self._evaluate(chi, inputs)
        y = self.sensors.measure_sae(x_sae, ev.xdot, eta, self.options.g)
        sign = STATE_SIGN.reshape((5,) + (1,) * (chi.ndim - 1))
        return SystemOutputs(xdot=ev.xdot * sign, y=y, Fz=ev.Fz, alpha=-ev.alpha,
                             Fy=-ev.Fty, Fx=ev.Ftx)

    def simulate(self, chi0: np.ndarray, inputs: np.ndarray, T: float, substeps: int = 4) -> np.ndarray:
        """Open-loop run of the model (no sensor feedback) with RK4, inputs held over each sample;
        returns (N, n) states at the sample times."""
        N = len(inputs)
        out = np.empty((N, self.n))
        chi = np.array(chi0, dtype=float)
        h = T / substeps
        for k in range(N):
            out[k] = chi
            u = inputs[k]
            for _ in range(substeps):
                k1 = self.derivatives(chi, u)
                k2 = self.derivatives(chi + 0.5 * h * k1, u)
                k3 = self.derivatives(chi + 0.5 * h * k2, u)
                k4 = self.derivatives(chi + h * k3, u)
                chi = chi + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        return out

"""The observer as a state-space system for the filter: states, parameter states and sensors.

The extended state of Sec. 3.3 is chi = [u, v, p, r, roll, eta_a] (REP-103 axes), where
``eta_a`` is any subset of the parameters (``parameters.PARAM_NAMES``), chosen by name. Parameter states are random walks
(f_a = 0, eq. (22)). Inputs are ``[steer, w]``: front road-wheel angle (rad, positive left) and
the driven wheels' speed (m/s; ``ModelOptions.driven_axle``).
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from . import kernel, native
from .observer import STATE_NAMES, ModelOptions, wheel_inputs
from .parameters import PARAM_NAMES, SPECS, default_parameters, param_index
from .sensors import SensorSet
from .tape import Tape, record, tape_linearise
from .observer import N_BASE_STATES

#: the inputs of one sample: the steer (REP-103, rad) and the wheel-speed inputs (``kernel.N_W``:
#: ``observer.wheel_inputs``); a pair (steer, w) stands for the free axle's wheels not given
INPUT_NAMES: tuple[str, ...] = ('steer', 'w', 'w_free', 'w_free_given')


def full_inputs(inputs) -> np.ndarray:
    """``inputs`` (2 or ``kernel.N_INPUTS`` rows, each a sample or a column of them) in
    INPUT_NAMES' rows: a pair (steer, w) gains the free axle's wheels as not given."""
    u = np.asarray(inputs)
    u = u if u.dtype.kind in 'fc' else u.astype(float)
    if u.shape[0] == kernel.N_INPUTS:
        return u
    if u.shape[0] != 2:
        raise ValueError(f'inputs: (steer, w) or {INPUT_NAMES}, got {u.shape[0]} rows')
    return np.concatenate([u[:1], wheel_inputs(u[1])])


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
        self.lower = np.concatenate([np.full(N_BASE_STATES, -np.inf), [SPECS[n].lower for n in self.adapted]])
        self.upper = np.concatenate([np.full(N_BASE_STATES, np.inf), [SPECS[n].upper for n in self.adapted]])
        if ('h' in self.adapted and self.options.h_geometry == 'fixed_roll_centres'
                and ('hf' in self.adapted or 'hr' in self.adapted)):
            raise ValueError("adapting h with hf or hr needs ModelOptions(h_geometry='paper')")
        if 'C_alpha' in self.adapted and set(self.adapted) & {'C_alpha_f', 'C_alpha_r'}:
            raise ValueError('adapting C_alpha (both axles) with C_alpha_f or C_alpha_r: adapt either the one or '
                             'the two')
        self.measurement_limits = sensors.limits
        self._opt = self.options.vector(sensors.accelerometer_model == 'paper')
        self._sens = sensors.table()
        self._recorded: Tape | None = None
        self._tape: Tape | None = None

    @property
    def opt(self) -> np.ndarray:
        """The model options as the compiled kernel takes them (``ModelOptions.vector``)."""
        return self._opt

    @property
    def sens(self) -> np.ndarray:
        """The sensor table as the compiled kernel takes it (``SensorSet.table``)."""
        return self._sens

    @property
    def recorded_tape(self) -> Tape:
        """The kernel recorded for this structure (forward-mode Jacobians, ``model/tape.py``), run
        by the tape's interpreter."""
        if self._recorded is None:
            self._recorded = record(self.n, self.adapted_index, self._opt, self._sens, self.eta)
        return self._recorded

    @property
    def tape(self) -> Tape:
        """``recorded_tape`` with its native code where a C compiler is at hand (``model/native.py``)."""
        if self._tape is None:
            self._tape = native.attach(self.recorded_tape)
        return self._tape

    def linearise(self, chi: np.ndarray, inputs: np.ndarray, native: bool = True):
        """``(f, y), (F, H)`` at ``chi`` by forward mode on the tape, as native code where
        ``native`` and a compiler allow (None where the sample leaves the tape's recorded branch;
        the caller then uses the complex step)."""
        tape = self.tape if native else self.recorded_tape
        u = full_inputs(inputs)
        f, y, F, H, _, _, _, ok = tape_linearise(*tape.args(), np.asarray(chi, dtype=float),
                                                 float(u[0]), np.ascontiguousarray(u[1:]), self.eta)
        return ((f, y), (F, H)) if ok else None

    def initial_state(self, u0: float, eta_a0: Sequence[float] | None = None) -> np.ndarray:
        chi = np.zeros(self.n)
        chi[0] = u0
        chi[N_BASE_STATES:] = self.eta[self.adapted_index] if eta_a0 is None else eta_a0
        return chi

    def parameters_of(self, chi: np.ndarray) -> np.ndarray:
        """Full parameter vector with the adapted entries taken from ``chi`` (n,)."""
        return kernel.full_parameters(np.asarray(chi), self.eta, self.adapted_index, self._opt)

    def _batch(self, chi, inputs):
        chi = np.asarray(chi)
        single = chi.ndim == 1
        C = chi.reshape(self.n, -1)
        dt = np.result_type(C, np.asarray(inputs), np.float64)
        U = full_inputs(np.asarray(inputs).reshape(len(inputs), -1)).astype(dt)
        U = np.broadcast_to(U, (kernel.N_INPUTS, C.shape[1]))
        out = kernel.system_eval_batch(np.ascontiguousarray(C, dtype=dt), np.ascontiguousarray(U),
                                       self.eta, self.adapted_index, self._opt, self._sens)
        return (tuple(o[:, 0] for o in out) if single else out)

    def evaluate(self, chi: np.ndarray, inputs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(chi_dot, y)`` for extended state(s) ``chi`` of shape (n,) or (n, N), real or complex."""
        chidot, y, *_ = self._batch(chi, inputs)
        return chidot, y

    def derivatives(self, chi: np.ndarray, inputs: np.ndarray) -> np.ndarray:
        return self.evaluate(chi, inputs)[0]

    def outputs(self, chi: np.ndarray, inputs: np.ndarray) -> SystemOutputs:
        """Derivatives, sensors and tyre quantities at extended state(s) (REP-103)."""
        chidot, y, Fz, alpha, Ftx, Fty = self._batch(chi, inputs)
        return SystemOutputs(xdot=chidot[:N_BASE_STATES], y=y, Fz=Fz, alpha=-alpha, Fy=-Fty, Fx=Ftx)

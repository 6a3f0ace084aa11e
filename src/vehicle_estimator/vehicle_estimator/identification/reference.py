"""A reference run: true states, inputs, sensors and (time-varying) true parameters."""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..model import kernel
from ..model.observer import STATE_NAMES, wheel_inputs
from ..model.system import INPUT_NAMES, full_inputs
from .errors import ReferenceRunError

MIN_SAMPLES = 50


@dataclass
class ReferenceRun:
    """Sampled every ``T``; states and sensors in REP-103 axes, SI units.

    ``states``: (N, 5) true [u, v, p, r, roll] of the observer's reference point;
    ``inputs``: (N, 2) [steer, w] or (N, N_INPUTS) (``model.system.INPUT_NAMES``: the free axle's
    wheels as well), kept as the latter; ``sensors``: name -> (N,) measured values;
    ``eta``: parameter name -> (N,) true values (those that vary, or that are known).
    """

    T: float
    states: np.ndarray
    inputs: np.ndarray
    sensors: dict[str, np.ndarray]
    eta: dict[str, np.ndarray] = field(default_factory=dict)
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.states = np.asarray(self.states, dtype=float)
        self.inputs = np.asarray(self.inputs, dtype=float)
        N = len(self.states)
        if self.states.shape != (N, 5):
            raise ReferenceRunError(f'states must have shape (N, 5) for {STATE_NAMES}, got {self.states.shape}')
        if self.inputs.ndim != 2 or self.inputs.shape[0] != N or self.inputs.shape[1] not in (2, kernel.N_INPUTS):
            raise ReferenceRunError(f'inputs must have shape (N, 2) [steer, w] or (N, {kernel.N_INPUTS}) '
                                    f'{list(INPUT_NAMES)}, got {self.inputs.shape}')
        self.inputs = np.ascontiguousarray(full_inputs(self.inputs.T).T)
        if N < MIN_SAMPLES:
            raise ReferenceRunError(f'reference run too short: {N} samples, need at least {MIN_SAMPLES}')
        for name, arr in list(self.sensors.items()) + list(self.eta.items()):
            if np.shape(arr) != (N,):
                raise ReferenceRunError(f'channel {name!r} has shape {np.shape(arr)}, expected ({N},)')
        if not (np.all(np.isfinite(self.states)) and np.all(np.isfinite(self.inputs))):
            raise ReferenceRunError('reference states or inputs contain non-finite values')

    @property
    def N(self) -> int:
        return len(self.states)

    def measurements(self, names: Sequence[str]) -> np.ndarray:
        missing = [n for n in names if n not in self.sensors]
        if missing:
            raise ReferenceRunError(f'reference run lacks sensor channel(s) {missing}; it has {sorted(self.sensors)}')
        return np.column_stack([np.asarray(self.sensors[n], dtype=float) for n in names])

    @classmethod
    def from_sim(cls, sim: Any, wheels: Sequence[str] = ('wheel_speed_fl', 'wheel_speed_fr'),
                 free_wheels: Sequence[str] | None = None) -> ReferenceRun:
        """From a source-simulator result (``vehicle_source_sim.SimResult``, duck-typed); the input
        w is the mean of ``wheels``, the driven ones (``model.driven_axle``), w_free that of
        ``free_wheels`` where given."""
        truth: Mapping[str, np.ndarray] = sim.truth
        states = np.column_stack([truth[k] for k in STATE_NAMES])
        w = np.mean([sim.sensors[k] for k in wheels], axis=0)
        free = None if free_wheels is None else np.mean([sim.sensors[k] for k in free_wheels], axis=0)
        inputs = np.column_stack([sim.sensors['steer'], wheel_inputs(w, free).T])
        sensors = {k: np.asarray(v, dtype=float) for k, v in sim.sensors.items()}
        eta = {k: np.asarray(v, dtype=float) for k, v in getattr(sim, 'eta_true', {}).items()}
        return cls(T=float(sim.T), states=states, inputs=inputs, sensors=sensors, eta=eta,
                   meta={'scenario': getattr(sim, 'scenario', None), 'seed': getattr(sim, 'seed', None)})

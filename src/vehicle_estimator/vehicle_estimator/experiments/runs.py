"""Running the filters over a recorded or simulated run, with everything the figures need."""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from ..filters import (EKFOptions, ExtendedKalmanFilter, FilterHistory, LinearKalmanFilter, LinearModel,
                       NoiseMatrices, run_filter)
from ..filters import propagation
from ..identification import ReferenceRun
from ..model import STATE_NAMES, ModelOptions, ObserverSystem, SensorSet

DEFAULT_STATE_STD = (0.5, 0.2, 0.1, 0.05, 0.02)


@dataclass
class EKFRun:
    t: np.ndarray
    history: FilterHistory
    y_post: np.ndarray        # (N, m) sensors predicted at the corrected states
    Fz: np.ndarray            # (N, 4)
    sensor_names: tuple[str, ...]
    adapted: tuple[str, ...]

    def state(self, name: str) -> np.ndarray:
        return self.history.state(name)

    def std(self, name: str) -> np.ndarray:
        return self.history.state_std(name)


@dataclass
class LinearRun:
    t: np.ndarray
    z: np.ndarray             # (N, 4) [r, v, p, roll]
    y: np.ndarray             # (N, m)
    sensor_names: tuple[str, ...]

    def state(self, name: str) -> np.ndarray:
        return self.z[:, ('r', 'v', 'p', 'roll').index(name)]


def batch_outputs(system: ObserverSystem, chi: np.ndarray, inputs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sensors and vertical loads along a trajectory, in one vectorised evaluation."""
    out = system.outputs(chi.T, inputs.T)
    return out.y.T, out.Fz.T


def run_ekf(run: ReferenceRun, noise: NoiseMatrices, sensors: Sequence[str],
            adapted: Mapping[str, tuple[float, float]] | None = None, eta: np.ndarray | None = None,
            options: EKFOptions | None = None, model_options: ModelOptions | None = None,
            accelerometer_model: str = 'specific_force',
            state_std: Sequence[float] = DEFAULT_STATE_STD) -> EKFRun:
    """The EKF over ``run``: ``adapted`` maps parameter name -> (initial value, initial std)."""
    adapted = dict(adapted or {})
    names = tuple(adapted)
    system = ObserverSystem(SensorSet.from_names(sensors, accelerometer_model=accelerometer_model), names,
                            eta, model_options)
    nm = noise.select(system.state_names, tuple(sensors))
    chi0 = system.initial_state(float(run.inputs[0, 1]), [adapted[n][0] for n in names])
    P0 = np.diag(np.square(list(state_std) + [adapted[n][1] for n in names]))
    ekf = ExtendedKalmanFilter(system, nm, chi0, P0, options or EKFOptions(T=run.T))
    hist = run_filter(ekf, run.measurements(sensors), run.inputs, sensors)
    y_post, Fz = batch_outputs(system, hist.chi, run.inputs)
    return EKFRun(np.arange(run.N) * run.T, hist, y_post, Fz, tuple(sensors), names)


def run_open_loop(run: ReferenceRun, sensors: Sequence[str], eta: np.ndarray | None = None,
                  model_options: ModelOptions | None = None, options: EKFOptions | None = None) -> EKFRun:
    """The EKF's model simulated from the true initial state without sensor feedback, with the
    filter's propagation (``options``; default ``EKFOptions`` at the run's sample time)."""
    system = ObserverSystem(SensorSet.from_names(sensors), (), eta, model_options)
    chi = propagation.simulate(system, run.states[0], run.inputs, options or EKFOptions(T=run.T))
    y, Fz = batch_outputs(system, chi, run.inputs)
    N, n = chi.shape
    hist = FilterHistory(STATE_NAMES, tuple(sensors), chi, np.zeros_like(chi), y, np.full_like(y, np.nan),
                         np.full_like(y, np.nan), np.zeros(N), np.zeros(N, int), [])
    return EKFRun(np.arange(N) * run.T, hist, y, Fz, tuple(sensors), ())


def run_linear(run: ReferenceRun, model: LinearModel, noise: NoiseMatrices, sensors: Sequence[str]) -> LinearRun:
    kf = LinearKalmanFilter(model, noise.select(model.state_names, tuple(sensors)))
    delta = run.inputs[:, 0]
    z = kf.run(run.measurements(sensors), delta)
    return LinearRun(np.arange(run.N) * run.T, z, kf.sensors(z, delta), tuple(sensors))

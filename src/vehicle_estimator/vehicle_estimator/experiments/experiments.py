"""The experiments of Secs. 4.2-4.6, each a function returning its runs and metrics."""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..identification import ReferenceRun
from ..model import FOUR_ACCELEROMETERS, default_parameters, param_index
from .design import ALL_SENSORS, NoiseDesign, simulate
from .runs import EKFRun, run_ekf, run_linear, run_open_loop

STATE_KEYS = ('u', 'v', 'p', 'r', 'roll')
SENSOR_KEYS = FOUR_ACCELEROMETERS
WITH_ROLL = FOUR_ACCELEROMETERS + ('roll_rate',)
COG_START = {'h': 0.7, 'b': 0.2}
MULTI_START = {'m': 100.0, 'Ixx': 100.0, 'Izz': 100.0, 'b': 0.5}
#: Initial standard deviation of a parameter started at a guess (Secs. 4.4, 4.6), relative to
#: the guess: the guess is known to its order of magnitude only. (A wider prior, e.g. "any
#: passenger car", lets the first corrections jump far outside the linearisation's validity
#: and the multi-parameter run diverges; measured in docs/reproduction.md.)
GUESS_REL_STD = 1.0
#: C_alpha starts at its nominal value (Sec. 4.3), known to lambda = 20 %.
C_ALPHA_REL_STD = 0.2


def start_at(guess: dict[str, float]) -> dict[str, tuple[float, float]]:
    return {k: (v, GUESS_REL_STD * abs(v)) for k, v in guess.items()}


def rms(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.mean((np.asarray(a) - np.asarray(b)) ** 2)))


@dataclass
class Case:
    """A test run with its truth."""

    sim: Any
    run: ReferenceRun

    @classmethod
    def make(cls, scenario: str, seed: int, T: float, duration: float | None = None) -> Case:
        """``duration``: s, None for the scenario's own length (the paper's)."""
        sim = simulate(scenario, seed, T=T, duration=duration)
        return cls(sim, ReferenceRun.from_sim(sim))

    @property
    def duration(self) -> float:
        """s from the first sample to the last (the scenario's duration)."""
        return round(float(self.sim.t[-1] - self.sim.t[0]), 6)

    def truth(self, name: str) -> np.ndarray:
        return np.asarray(self.sim.truth[name])

    def sensor_true(self, name: str) -> np.ndarray:
        return np.asarray(self.sim.sensors_clean[name])

    def eta(self, name: str) -> float:
        """The true value of parameter ``name`` in the observer's parametrisation: the source's
        observer equivalent, except h, which the observer measures from its own roll-axis
        height h0 (Table 1's 0.3 m): the CoG height above ground h + h0 is what both share."""
        value = float(np.mean(self.sim.eta_true[name]))
        if name == 'h':
            value += float(np.mean(self.sim.eta_true['h0'])) - float(default_parameters()[param_index('h0')])
        return value


def state_rms(case: Case, est: EKFRun) -> dict[str, float]:
    out = {k: rms(est.state(k), case.truth(k)) for k in STATE_KEYS}
    for i, s in enumerate(est.sensor_names):
        if s in SENSOR_KEYS:
            out[s] = rms(est.y_post[:, i], case.sensor_true(s))
    return out


def settling_time(t: np.ndarray, x: np.ndarray, target: float, tol: float = 0.1, window: float = 1.0) -> float:
    """First time after which the trailing ``window``-second mean of ``x`` stays within
    ``tol`` of ``target`` (relative) to the end of the run; inf if it never settles. The mean
    keeps the random-walk jitter of a parameter state from hiding its convergence."""
    T = float(t[1] - t[0])
    n = max(1, int(round(window / T)))
    c = np.cumsum(np.r_[0.0, x])
    mean = (c[n:] - c[:-n]) / n                    # mean over samples [k - n + 1, k]
    bad = np.flatnonzero(np.abs(mean - target) > tol * abs(target))
    if bad.size == 0:
        return float(t[n - 1])
    if bad[-1] == len(mean) - 1:
        return float('inf')
    return float(t[bad[-1] + n])


def final(x: np.ndarray, T: float, window: float = 1.0) -> float:
    return float(np.mean(x[-int(round(window / T)):]))


def adapted_summary(case: Case, est: EKFRun, T: float) -> dict[str, dict[str, float]]:
    out = {}
    for name in est.adapted:
        truth = case.eta(name)
        x = est.state(name)
        value = final(x, T)
        out[name] = {'truth': truth, 'final': value, 'final_std': float(est.std(name)[-1]),
                     'rel_error': (value - truth) / truth, 'settling_time': settling_time(est.t, x, truth)}
    return out


# -- Sec. 4.2 -------------------------------------------------------------------------------
@dataclass
class NonAdaptive:
    case: Case
    ekf: EKFRun
    linear: Any
    open_loop: EKFRun
    rms: dict[str, dict[str, float]] = field(default_factory=dict)


def non_adaptive(nd: NoiseDesign, seed: int) -> NonAdaptive:
    case = Case.make('step_steer', seed, nd.design.T)
    ekf = run_ekf(case.run, nd.ekf, FOUR_ACCELEROMETERS, options=nd.design.options())
    lin = run_linear(case.run, nd.linear_model, nd.linear, FOUR_ACCELEROMETERS)
    ol = run_open_loop(case.run, FOUR_ACCELEROMETERS, options=nd.design.options())
    i2 = FOUR_ACCELEROMETERS.index('ay_front')
    s2 = case.sensor_true('ay_front')
    res = NonAdaptive(case, ekf, lin, ol)
    for label, run, y in (('ekf', ekf, ekf.y_post), ('linear', lin, lin.y), ('open_loop', ol, ol.y_post)):
        res.rms[label] = {k: rms(run.state(k), case.truth(k)) for k in ('v', 'r', 'p', 'roll')}
        res.rms[label]['s2'] = rms(y[:, i2], s2)
    fz_true = np.column_stack([case.truth(f'Fz_{w}') for w in ('fl', 'fr', 'rl', 'rr')])
    res.rms['ekf']['Fz'] = rms(ekf.Fz, fz_true)
    res.rms['open_loop']['Fz'] = rms(ol.Fz, fz_true)
    return res


# -- Sec. 4.3 -------------------------------------------------------------------------------
@dataclass
class CAlpha:
    base: NonAdaptive
    ekf: EKFRun
    summary: dict[str, dict[str, float]]
    rms_v_adapted: float
    rms_v_fixed: float


def c_alpha(nd: NoiseDesign, base: NonAdaptive) -> CAlpha:
    lam = nd.design.lambda_default
    start = {'C_alpha': (35000.0, C_ALPHA_REL_STD * 35000.0)}
    ekf = run_ekf(base.case.run, nd.for_parameters(('C_alpha',), lam), FOUR_ACCELEROMETERS, start,
                  options=nd.design.options())
    return CAlpha(base, ekf, adapted_summary(base.case, ekf, nd.design.T),
                  rms(ekf.state('v'), base.case.truth('v')), base.rms['ekf']['v'])


# -- Sec. 4.4 -------------------------------------------------------------------------------
@dataclass
class CogResult:
    lam: float
    sensors: tuple[str, ...]
    ekf: EKFRun
    summary: dict[str, dict[str, float]]
    rms: dict[str, float]


def cog_run(nd: NoiseDesign, case: Case, lam: float, sensors: Sequence[str], noise=None) -> CogResult:
    noise = nd.for_parameters(('h', 'b'), lam) if noise is None else noise
    ekf = run_ekf(case.run, noise, sensors, start_at(COG_START), options=nd.design.options())
    return CogResult(lam, tuple(sensors), ekf, adapted_summary(case, ekf, nd.design.T), state_rms(case, ekf))


def cog_identification(nd: NoiseDesign, seed: int, duration: float | None = None) -> tuple[Case, list[CogResult]]:
    case = Case.make('cog_identification', seed, nd.design.T, duration)
    out = [cog_run(nd, case, lam, sensors) for sensors in (FOUR_ACCELEROMETERS, WITH_ROLL)
           for lam in nd.design.lambdas]
    return case, out


# -- Sec. 4.5 -------------------------------------------------------------------------------
def nominal_matrices(nd: NoiseDesign, case: Case) -> dict[str, CogResult]:
    lam = nd.design.lambda_default
    out = {}
    for lm in nd.design.lambda_mods:
        out[f'nominal {lm}'] = cog_run(nd, case, lam, FOUR_ACCELEROMETERS, nd.nominal(('h', 'b'), lam, lm))
    out['identified'] = cog_run(nd, case, lam, FOUR_ACCELEROMETERS)
    return out


# -- Sec. 4.6 -------------------------------------------------------------------------------
@dataclass
class MultiResult:
    label: str
    ekf: EKFRun
    summary: dict[str, dict[str, float]]
    events: int


def multi_parameter(nd: NoiseDesign, seed: int, duration: float | None = None) -> tuple[Case, list[MultiResult]]:
    names = tuple(MULTI_START)
    lam = nd.design.lambda_default
    case = Case.make('multi_parameter', seed, nd.design.T, duration)
    start = start_at(MULTI_START)
    runs = [('identified', nd.for_parameters(names, lam))]
    runs += [(f'nominal {lm}', nd.nominal(names, lam, lm)) for lm in nd.design.lambda_mods]
    out = []
    for label, noise in runs:
        ekf = run_ekf(case.run, noise, ALL_SENSORS, start, options=nd.design.options())
        out.append(MultiResult(label, ekf, adapted_summary(case, ekf, nd.design.T), len(ekf.history.events)))
    return case, out


def parameter_sets() -> list[tuple[str, ...]]:
    return [('C_alpha',), ('h', 'b'), tuple(MULTI_START)]

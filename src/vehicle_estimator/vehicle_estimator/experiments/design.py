"""Observer design of Sec. 4.1: noise matrices from the reference (noise-identification) run."""
from __future__ import annotations

from dataclasses import dataclass, field

from ..filters import EKFOptions, LinearModel, NoiseMatrices
from ..identification import ReferenceRun, Residuals, ekf_residuals, identify, linear_residuals, nominal
from ..model import FOUR_ACCELEROMETERS, ObserverSystem, SensorSet

ALL_SENSORS: tuple[str, ...] = FOUR_ACCELEROMETERS + ('roll_rate', 'yaw_rate')


@dataclass(frozen=True)
class Design:
    """Seeds and settings of the reproduction; every number of the report follows from these."""

    identification_seed: int = 1          # the 15 s noise_identification run
    test_seed: int = 101                  # independent test inputs
    repeat_seeds: tuple[int, ...] = (101, 102, 103, 104, 105)
    #: relative drift per minute of a parameter state (Sec. 4.3's lambda, read as the random walk
    #: of ``filters.noise.random_walk``; the identification run is perturbed by the same rule)
    lambdas: tuple[float, ...] = (0.05, 0.1, 0.2, 0.5)
    lambda_default: float = 0.2
    lambda_mods: tuple[float, ...] = (0.5, 0.05)
    linear_u0: float = 18.0
    T: float = 0.02
    #: the filter's propagation over a sample (``filters.propagation``); ('euler', 'held') is the
    #: filter as printed, eq. (21) with the inputs held from the start of the sample
    discretisation: str = 'rk4'
    inputs: str = 'interval'
    #: s: the adaptive runs (Secs. 4.4-4.6) last the paper's 10 s and this long as well
    long_run: float = 60.0

    def options(self) -> EKFOptions:
        """The filter options of every EKF of the design (and of the residuals of its matrices)."""
        return EKFOptions(T=self.T, discretisation=self.discretisation, inputs=self.inputs)


@dataclass
class NoiseDesign:
    design: Design
    ekf: NoiseMatrices                               # 5 states, ALL_SENSORS, unperturbed run
    linear: NoiseMatrices                            # [r, v, p, roll], four accelerometers
    linear_model: LinearModel
    adaptive: dict[tuple[tuple[str, ...], float], NoiseMatrices] = field(default_factory=dict)
    residuals: dict[tuple[tuple[str, ...], float], Residuals] = field(default_factory=dict)
    reference: ReferenceRun | None = None

    def for_parameters(self, names: tuple[str, ...], lam: float) -> NoiseMatrices:
        return self.adaptive[(tuple(names), lam)]

    def nominal(self, names: tuple[str, ...], lam: float, lambda_mod: float) -> NoiseMatrices:
        return nominal(self.residuals[(tuple(names), lam)], lambda_mod)


def simulate(scenario: str, seed: int, perturb: dict[str, float] | None = None, T: float = 0.02,
             duration: float | None = None):
    import vehicle_source_sim as vss
    return vss.simulate(scenario, seed=seed, perturb=perturb, T=T, duration=duration)


def identify_noise(design: Design, parameter_sets: list[tuple[str, ...]]) -> NoiseDesign:
    """Q, R, S for the linear and extended filters, and for each parameter set and lambda the
    extended matrices of eq. (23) from the same reference run with those parameters perturbed."""
    ref = ReferenceRun.from_sim(simulate('noise_identification', design.identification_seed, T=design.T))
    base = ObserverSystem(SensorSet.from_names(ALL_SENSORS))
    res0 = ekf_residuals(ref, base, design.options())
    lin_sys = ObserverSystem(SensorSet.from_names(FOUR_ACCELEROMETERS))
    lm = LinearModel.from_system(lin_sys, design.linear_u0, design.T)
    lin = identify(linear_residuals(ref, lm, FOUR_ACCELEROMETERS), meta={'filter': 'linear', 'u0': design.linear_u0})
    nd = NoiseDesign(design, identify(res0, meta={'filter': 'ekf', 'seed': design.identification_seed}), lin, lm,
                     reference=ref)
    nd.residuals[((), 0.0)] = res0
    nd.adaptive[((), 0.0)] = nd.ekf
    for names in parameter_sets:
        lams = design.lambdas if names == ('h', 'b') else (design.lambda_default,)
        for lam in lams:
            run = ReferenceRun.from_sim(simulate('noise_identification', design.identification_seed,
                                                 {n: lam for n in names}, design.T))
            system = ObserverSystem(SensorSet.from_names(ALL_SENSORS), names)
            res = ekf_residuals(run, system, design.options())
            nd.residuals[(names, lam)] = res
            nd.adaptive[(names, lam)] = identify(res, meta={'filter': 'ekf', 'lambda': lam,
                                                            'seed': design.identification_seed,
                                                            'perturbed': list(names)})
    return nd

"""Noise matrices for a log without ground truth, from the log and the configured vehicle
(``vehicle-estimator identify LOG --config CONFIG``): the design a user has when there is no
reference run of his car.

* **A reference run of a vehicle like the configured one**: the source simulator drives a
  vehicle derived from the configuration (``SourceParams.like_observer``) through the
  noise-identification manoeuvre, and every configured sensor is read noise-free at its
  configured place on the body (``vehicle_source_sim.specific_force_at``), and its input w is
  what the logs' is (``w_source``): the driven wheels' speed, or the vehicle's speed where the
  mapping reads w from a vehicle speed alone, so that the drive slip such a w cannot show is in
  the model error too. Its residuals along
  the configured observer (with the default slip point, ``STAND_IN_SLIP_POINT``, whatever the
  configuration's),
  with the filter's own propagation, give Q (the model error), S (its
  correlation with the sensor-equation error) and R_model (the sensor-equation error: what the
  observer's sensor equations miss, e.g. pitch in a longitudinal accelerometer).
* **Q less correlated than the stand-in's**: each state's model error gets an independent share
  ``INDEPENDENT_SHARE`` of its variance, Q + g diag(Q). The stand-in differs from the observer
  by one mechanism above all (its lateral forces drive v, p and the roll together: their errors
  correlate to 0.996 and more), which would tell the filter that some combinations of them are
  exactly predictable; a foreign vehicle's model error has more mechanisms (docs/accuracy.md).
* **R from the log itself**: R = R_model + diag(floor^2), each sensor's white-noise floor
  (``identification.noise_floor``, the spectrum above half the Nyquist frequency: sensor noise
  and the vibration the model does not describe).
* **Parameter states**: the random walk of their configured ``drift`` (``DEFAULT_DRIFT`` per
  minute where none is set; none for one configured at 0, a sensor's offset).
* **A consistency check, and one scale**: a trial replay of the logs gives the mean NIS; where
  it is outside its 95 % band, the model part (Q, S, R_model) is scaled by c, found by
  bisection on log c within ``SCALE_RANGE``, so that the mean NIS equals its degrees of freedom;
  where no scale in the range does that, a few steps the model does not describe set the mean
  (a wheel spinning: the race car leaving the pits, docs/accuracy.md), and c is the scale at
  which the NIS clipped at its 99 % quantile per step does (``calibrate``).
* **The steering report's latency**: the trial replay with the design, the steering input read
  0-100 ms earlier than its stamps (``steer_latency``); where another latency than the mapped
  one lowers the mean NIS by 30 % or more the report says which, for the mapping's
  ``time.latency`` (``latency_check``; identify runs it on a design with a reference too). The
  design is for the mapping as given; a steering input on a topic of the sensors is not checked.
"""
from __future__ import annotations

import dataclasses
import math
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from ..config import EstimatorConfig
from ..filters import NoiseMatrices
from ..filters.consistency import CLIP_PROBABILITY
from ..filters.noise import random_walk
from ..identification import ReferenceRun, ekf_residuals
from ..identification.noise_floor import noise_floor
from ..model import PARAM_NAMES, ObserverSystem
from .errors import IdentifyError

DEFAULT_DRIFT = 0.2             # per minute, for parameter states without a configured drift
SCALE_RANGE = (1e-2, 1e2)       # of the model-error scale c
FLOOR_RANGE = (0.7, 1.4)        # of the noise floors' variance scale k
SCALE_STEPS = 10                # bisection steps on log10 c (a factor 10^(4/2^10) at the end)
REFERENCE_SEED = 1              # of the simulated noise-identification run
STAND_IN_SLIP_POINT = 'roll_axis'   # the slip point the stand-in's residuals are taken with
#: what the stand-in's input w is, by ``w_source``
W_SOURCES = {'driven_wheels': "driven wheels' speed", 'vehicle_speed': 'speed u (a vehicle speed)'}
INDEPENDENT_SHARE = 0.05        # of each state's model-error variance, added uncorrelated to the stand-in's
SHORT_MOVING_S = 10.0           # s of the logs while the car moves, below which the Q scale is uncertain


class Trial(NamedTuple):
    """A trial replay's consistency over its steps while the car moves (``trial_nis``)."""

    mean_nis: float
    dof: float                  # mean degrees of freedom
    inside: bool                # the mean NIS inside its 95 % band
    clipped: float              # the clipped NIS ratio (``consistency.clipped_nis``)
    steps: int
    recoveries: int = 0         # times the consistency monitor found it diverged and restarted it

    @property
    def ratio(self) -> float:
        """The mean NIS over its degrees of freedom."""
        return self.mean_nis / self.dof


@dataclass
class LogDesign:
    noise: NoiseMatrices
    floors: dict[str, float]                 # 1-sigma noise floor per sensor
    scale: float                             # c, the factor of the reference's model error
    #: (c, its trial replay) of each scale tried
    trials: list[tuple[float, Trial]] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    floor_scale: float = 1.0                 # k, the factor of the noise floors' variance
    #: the steering latency check (``steer_latency``): best, its NIS per dof, the NIS as mapped
    latency: tuple[float, float, float] | None = None

    def report(self) -> list[str]:
        lines = ['Log-only design (no ground truth): Q, S and the sensor-equation part of R from a simulated vehicle '
                 'like the configured one (noise-identification manoeuvre, the configured sensors at their places), '
                 f'Q with an independent {INDEPENDENT_SHARE:.0%} of each state\'s variance added; '
                 'R adds each sensor\'s noise floor from the logs (spectrum above half the Nyquist frequency)',
                 f'  the simulated vehicle\'s input w: its {W_SOURCES[self.noise.meta.get("w", "driven_wheels")]} '
                 f'({self.noise.meta.get("driven_axle", "front")} axle driven), as the mapping reads the logs\' w',
                 '  noise floor (1 sigma) per sensor:']
        lines += [f'    {s:>12s}  {v:.4g}' for s, v in self.floors.items()]
        n, d = self.trials[0][1][:2]
        scaled_by = (self.scale, self.floor_scale) != (1.0, 1.0)
        lines.append(f'  trial replay: mean NIS {n:.3f} for {d:.2f} degrees of freedom'
                     + (f'; outside its 95 % band, so the noise floors were scaled by k = {self.floor_scale:.3g} and the '
                        f'model part by c = {self.scale:.3g} (NIS {self.trials[-1][1].mean_nis:.3f})' if scaled_by
                        else ' (inside its 95 % band)'))
        if self.latency is not None:
            lines.append(latency_line(self.latency))
        return lines


def sensor_floors(data: Sequence[dict[str, np.ndarray]], sensors: Sequence[str], T: float) -> dict[str, float]:
    """The noise floor of each sensor, pooled over logs (mean of the variances, by samples)."""
    out = {}
    for s in sensors:
        var = [(noise_floor(d[s], T) ** 2, len(d[s])) for d in data if s in d and len(d[s])]
        var = [(v, n) for v, n in var if math.isfinite(v)]
        out[s] = math.sqrt(sum(v * n for v, n in var) / sum(n for _, n in var)) if var else math.nan
    return out


def w_source(mapping) -> str:
    """What the logs' input w is: ``vehicle_speed`` where the mapping reads it from a vehicle
    speed alone (``w: {from: vehicle_speed, ...}``), else ``driven_wheels``."""
    w = getattr(mapping, 'w', None)
    if w is not None and w.fallback is not None and not (w.direct or w.axle):
        return 'vehicle_speed'
    return 'driven_wheels'


def reference_run(config: EstimatorConfig, T: float, w_from: str = 'driven_wheels',
                  free_wheels: bool = False) -> ReferenceRun:
    """The noise-identification manoeuvre of a source vehicle like the configured one (its driven
    axle too), with every configured sensor read noise-free at its configured place and w from
    its driven wheels or, with ``w_from='vehicle_speed'``, its speed u; with ``free_wheels``
    (the logs map ``w_free``) the other axle's wheels as the input w_free."""
    import vehicle_source_sim as vss
    eq = {n: float(config.eta[i]) for i, n in enumerate(PARAM_NAMES)}
    rear_drive = config.model.driven_axle == 'rear'
    try:
        params = dataclasses.replace(vss.SourceParams.like_observer(eq), drive_split=0.0 if rear_drive else 1.0)
    except vss.ConfigError as exc:
        raise IdentifyError(f'no source vehicle can be derived from the configuration ({exc})') from None
    sim = vss.simulate('noise_identification', seed=REFERENCE_SEED, params=params, T=T)
    front, rear = ('wheel_speed_fl', 'wheel_speed_fr'), ('wheel_speed_rl', 'wheel_speed_rr')
    run = ReferenceRun.from_sim(sim, rear if rear_drive else front,
                                (front if rear_drive else rear) if free_wheels else None)
    axle_x = {'front': params.b, 'rear': -params.c, 'cog': 0.0}
    axis_z = {'front': params.h_rc_f, 'rear': params.h_rc_r, 'cog': params.roll_axis_height}
    signals = {'gyro_x': sim.truth['p'], 'gyro_z': sim.truth['r'], 'speed': sim.truth['u']}
    sensors = {}
    for s in config.sensors.sensors:
        if s.kind in signals:
            sensors[s.name] = np.asarray(signals[s.kind], dtype=float)
            continue
        point = (axle_x[s.axle] + s.x, s.y, axis_z[s.axle] + s.z - params.h_cg)
        sensors[s.name] = vss.specific_force_at(sim, point)[:, 0 if s.kind == 'accel_x' else 1]
    inputs = run.inputs if w_from == 'driven_wheels' else np.column_stack([run.inputs[:, 0], sim.truth['u']])
    return ReferenceRun(T, run.states, inputs, sensors, meta={'source': 'like the configured vehicle', 'w': w_from})


def initial_noise(config: EstimatorConfig, floors: dict[str, float], T: float,
                  w_from: str = 'driven_wheels', free_wheels: bool = False) -> NoiseMatrices:
    """Q, S, R_model from ``reference_run``, R_model + the floors, parameter states by their drift."""
    bad = [s for s, v in floors.items() if not (math.isfinite(v) and v > 0)]
    if bad:
        raise IdentifyError(f'no noise floor for sensor(s) {", ".join(bad)}: each needs at least 4 s of finite '
                            f'samples in the logs')
    # the configured slip point describes the user's vehicle, not the simulated stand-in: with a
    # multi-body model's cog, the stand-in's residuals put the difference between the two in Q
    options = dataclasses.replace(config.model, slip_point=STAND_IN_SLIP_POINT)
    system = ObserverSystem(config.sensors, (), config.eta, options)
    Q, R_model, S = ekf_residuals(reference_run(config, T, w_from, free_wheels), system,
                                  config.filter).second_moments()
    Q = decorrelate(Q, INDEPENDENT_SHARE)
    names = config.sensors.names
    floor_var = [floors[s] ** 2 for s in names]
    nm = NoiseMatrices(config.state_names[:5], names, Q, R_model + np.diag(floor_var), S, T, kind='log-only',
                       meta={'noise_floor_variance': floor_var, 'independent_share': INDEPENDENT_SHARE,
                             'w': w_from, 'w_free': free_wheels, 'driven_axle': config.model.driven_axle},
                       propagation=f'{config.filter.discretisation}/{config.filter.inputs}')
    eta = dict(zip(PARAM_NAMES, config.eta))
    for a in config.adapted:
        # one configured at 0 (a sensor's offset) without a drift is a constant, as in the filter
        default = DEFAULT_DRIFT if eta[a.name] != 0.0 else 0.0
        drift = default if a.drift is None else a.drift
        nm = nm.with_random_walk(a.name, random_walk(drift, a.drift_scale(eta[a.name]), T))
    return nm


def decorrelate(Q: np.ndarray, g: float) -> np.ndarray:
    """Q with an independent share g of each state's model-error variance added: Q + g diag(Q)."""
    return Q + g * np.diag(np.diag(Q))


def scaled(nm: NoiseMatrices, c: float = 1.0, k: float = 1.0) -> NoiseMatrices:
    """``nm`` with its model part times c (Q and S of the model states, R less the noise floors)
    and the noise floors' variance times k (the parameter states' drift stays)."""
    Q, S = nm.Q.copy(), nm.S.copy()
    Q[:5, :5] *= c
    S[:5] *= c
    floors = np.diag(nm.meta['noise_floor_variance'])
    R = c * (nm.R - floors) + k * floors
    return NoiseMatrices(nm.state_names, nm.sensor_names, Q, R, S, nm.T, nm.kind,
                         {**nm.meta, 'model_scale': c, 'floor_scale': k}, nm.propagation)


def _bisect(f: Callable[[float], float], lo: float, hi: float) -> float | None:
    """The root of the falling f on [lo, hi] (log10 scales), or None where f does not change sign."""
    f_lo, f_hi = f(lo), f(hi)
    if f_lo <= 0.0 or f_hi >= 0.0:
        return None
    for _ in range(SCALE_STEPS):
        mid = 0.5 * (lo + hi)
        if f(mid) > 0.0:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def calibrate(nm: NoiseMatrices, nis_of: Callable[[NoiseMatrices], tuple[float, float, bool, float, int]]
              ) -> LogDesign:
    """``nm`` as it is where ``nis_of`` (``trial_nis``, a ``Trial`` or its fields) finds it
    consistent with the logs. Else the noise floors are
    scaled first, within ``FLOOR_RANGE`` (what their estimate and the white-noise reading leave
    open), then the model part within ``SCALE_RANGE``, to the scale at which the mean NIS equals
    its degrees of freedom (the NIS falls as either grows: the filter expects larger
    innovations). Where no scale
    brings it there and the range's bound leaves it outside its band (a few steps the model does
    not describe at all set the mean, and past a point more model error only makes the
    linearisation worse), the scale is the one at which the clipped NIS ratio is 1
    (``consistency.clipped_nis``), not the bound."""
    trials = []

    def run(c: float, k: float) -> Trial:
        out = Trial(*nis_of(scaled(nm, c, k)))
        trials.append((c, out))
        return out

    n0, d0, inside = run(1.0, 1.0)[:3]
    if inside:
        return _diverged(LogDesign(nm, {}, 1.0, trials))
    logk = _bisect(lambda x: run(1.0, 10.0 ** x).ratio - 1.0, *(math.log10(v) for v in FLOOR_RANGE))
    if logk is not None:
        return _diverged(LogDesign(scaled(nm, 1.0, 10.0 ** logk), {}, 1.0, trials, floor_scale=10.0 ** logk))
    k = FLOOR_RANGE[1] if n0 > d0 else FLOOR_RANGE[0]
    logs = [math.log10(v) for v in SCALE_RANGE]
    logc = _bisect(lambda x: run(10.0 ** x, k).ratio - 1.0, *logs)
    warnings = []
    if logc is None and not run(10.0 ** logs[1 if n0 > d0 else 0], k).inside:      # outside its band at the bound
        robust = _bisect(lambda x: run(10.0 ** x, k).clipped - 1.0, *logs)
        if robust is not None:
            warnings.append(f'the mean NIS ({n0:.2f} for {d0:.2f} degrees of freedom) cannot be brought to its degrees '
                            f'of freedom by scaling the model error {SCALE_RANGE[0]:g}-{SCALE_RANGE[1]:g}x: a few steps the '
                            f'model does not describe set it (a wheel spinning or locked, a kerb, a spin); the model '
                            f'error is scaled to the NIS clipped at its {CLIP_PROBABILITY:.0%} quantile per step instead '
                            f'(c = {10.0 ** robust:.3g}); the replay\'s suspect steps show where')
            logc = robust
    if logc is None:
        logc = math.log10(SCALE_RANGE[1] if n0 > d0 else SCALE_RANGE[0])
        warnings.append(f'the mean NIS ({n0:.2f} for {d0:.2f} degrees of freedom) cannot be brought to its degrees of '
                        f'freedom by scaling the model error {SCALE_RANGE[0]:g}-{SCALE_RANGE[1]:g}x: the model or the '
                        f'sensor noise does not fit this log; check the vehicle parameters and sensor positions')
    c = 10.0 ** logc
    if not warnings and not 0.2 <= c <= 5.0:
        warnings.append(f'the model error of the simulated vehicle had to be scaled by {c:.3g} to fit the log: '
                        f'check the configured vehicle parameters and sensor positions')
    return _diverged(LogDesign(scaled(nm, c, k), {}, c, trials, warnings, floor_scale=k))


def _diverged(out: LogDesign) -> LogDesign:
    """``out`` with a warning where its last trial replay, the one nearest the chosen scale,
    diverged: its mean NIS then counts the restarted filter, and the matrices fit a run the
    filter did not follow."""
    n = out.trials[-1][1].recoveries
    if n:
        out.warnings.append(f'the trial replay with the design diverged and was restarted {n} time(s): the NIS it '
                            f'is calibrated on is that of a filter that lost the car; check the configuration and '
                            f'the mapping (the replay\'s summary.yaml consistency.monitor_events says where)')
    return out


def design(bags: Sequence[str], config: EstimatorConfig, mapping, data: Sequence[dict[str, np.ndarray]],
           T: float) -> LogDesign:
    """The log-only matrices for ``bags`` (their sensor samples ``data``) and ``config``, and
    the check of the steering report's latency (``latency_check``)."""
    floors = sensor_floors(data, config.sensors.names, T)
    nm = initial_noise(config, floors, T, w_source(mapping), getattr(mapping, 'w_free', None) is not None)
    out = calibrate(nm, lambda candidate: trial_nis(bags, config, mapping, candidate))
    out.floors = floors
    out.latency, found = latency_check(bags, config, mapping, out.noise)
    out.warnings = found + out.warnings
    moving = out.trials[0][1].steps * T
    logged = sum(len(next(iter(d.values()), ())) for d in data) * T
    if moving < SHORT_MOVING_S <= logged:              # a short log is warned of as such (identify)
        out.warnings.append(f'the car moved for only {moving:.1f} s of the logs (< {SHORT_MOVING_S:.0f} s at 1 m/s or '
                            f'more, the steps the NIS is calibrated on): the Q scale will be uncertain')
    return out


def trial_nis(bags: Sequence[str], config: EstimatorConfig, mapping, noise: NoiseMatrices
              ) -> Trial:
    """The replays of ``bags`` with ``noise``, over their steps while the car moves."""
    from .replay import replay
    nis = dof = steps = clipped = 0.0
    recoveries = 0
    with tempfile.TemporaryDirectory(prefix='vehicle-estimator-identify-') as tmp:
        for i, bag in enumerate(bags):
            res = replay(bag, config, f'{tmp}/{i}', mapping=mapping, noise=noise, csv=False, plots=False)
            c = res.summary['consistency']
            recoveries += int(c.get('recoveries', 0))
            if c.get('steps'):
                nis += c['mean_nis'] * c['steps']
                dof += c['mean_dof'] * c['steps']
                clipped += c['clipped_nis_ratio'] * c['mean_dof'] * c['steps']    # weighted by its dof
                steps += c['steps']
    if not steps:
        raise IdentifyError('no step of the logs had a sensor to correct with while the car moved (at 1 m/s or '
                            'more): nothing to check the matrices by')
    from scipy.stats import chi2
    lo, hi = (chi2.ppf(q, dof) / steps for q in (0.025, 0.975))
    return Trial(nis / steps, dof / steps, bool(lo <= nis / steps <= hi), clipped / dof, int(steps), recoveries)


def latency_check(bags: Sequence[str], config: EstimatorConfig, mapping, noise: NoiseMatrices
                  ) -> tuple[tuple[float, float, float] | None, list[str]]:
    """``steer_latency`` for the mapping's steering topic with ``noise``, and the warning where
    another latency than the mapped one lowers the mean NIS below ``LATENCY_GAIN`` of it;
    (None, []) without a mapping or for a steering input on a topic of the sensors (reading it
    earlier would move them too)."""
    topic = None if mapping is None else mapping.steer.topic
    if topic is None or any(src.topic == topic for src in mapping.sensors.values()):
        return None, []
    found = steer_latency(lambda s: trial_nis(bags, config, _with_latency(mapping, topic, s), noise).ratio,
                          mapping.latency.get(topic, 0.0))
    best, at_best, as_mapped = found
    if not at_best < LATENCY_GAIN * as_mapped:
        return found, []
    return found, [f'the steering report ({topic}) looks {1e3 * best:.0f} ms late: read that much earlier than its '
                   f'stamps, the logs give a mean NIS {as_mapped / at_best:.3g}x lower with these matrices (which are '
                   f'for the mapping as given, and may have been scaled up to cover the delay: the other warnings '
                   f'may be its). If it is stamped on receipt, add  latency: {{{topic}: {best:.3f}}}  to the '
                   f'mapping\'s time: section (time.latency, the delay from the time it was measured, s) and identify '
                   f'again: a late steering input biases the sideslip and the adapted cornering stiffnesses']


#: steering latencies (s) the trial replay is tried with (``steer_latency``): a steering report
#: on a CAN bus, stamped on receipt, is typically 10-50 ms late
LATENCY_GRID = (0.0, 0.02, 0.04, 0.06, 0.08, 0.1)
#: the NIS ratio (best latency / as mapped) below which the report says the mapping's is wrong: a
#: design identified on the late log itself has absorbed part of the error (the race car's, 40 ms
#: late: 0.56), one from elsewhere not (0.02)
LATENCY_GAIN = 0.7


def steer_latency(nis_at: Callable[[float], float], mapped: float) -> tuple[float, float, float]:
    """(the steering latency whose trial replay has the lowest mean NIS per dof, that NIS, the NIS
    at the ``mapped`` latency): the best of ``LATENCY_GRID`` (and ``mapped``), refined by a
    parabola through it and its neighbours and tried there."""
    grid = sorted(set(LATENCY_GRID) | {mapped})
    nis = [nis_at(s) for s in grid]
    i = int(np.argmin(nis))
    best, at_best = grid[i], nis[i]
    if 0 < i < len(grid) - 1:
        (x0, x1, x2), (y0, y1, y2) = grid[i - 1:i + 2], nis[i - 1:i + 2]
        den = (x0 - x1) * (x0 - x2) * (x1 - x2)
        a = (x2 * (y1 - y0) + x1 * (y0 - y2) + x0 * (y2 - y1)) / den
        b = (x2 * x2 * (y0 - y1) + x1 * x1 * (y2 - y0) + x0 * x0 * (y1 - y2)) / den
        if a > 0:
            vertex = round(float(np.clip(-b / (2 * a), x0, x2)), 3)
            at_vertex = nis_at(vertex)
            if at_vertex < at_best:
                best, at_best = vertex, at_vertex
    return best, at_best, nis[grid.index(mapped)]


def latency_line(found: tuple[float, float, float]) -> str:
    """The report's line of a ``steer_latency`` result."""
    best, at_best, mapped = found
    return (f'  steering latency: the trial replay\'s mean NIS per degree of freedom is lowest, {at_best:.3g}, with '
            f'the steering report read {1e3 * best:.0f} ms early ({mapped:.3g} as mapped; tried '
            f'0-{1e3 * LATENCY_GRID[-1]:.0f} ms)')


def _with_latency(mapping, topic: str, seconds: float):
    """``mapping`` with ``topic`` read ``seconds`` earlier than its stamps."""
    return dataclasses.replace(mapping, latency={**mapping.latency, topic: seconds})

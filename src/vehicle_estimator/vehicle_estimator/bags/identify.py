"""Noise matrices Q, R, S from recorded bags (the offline QRS identifier).

A bag with sensor inputs and ground truth gives reference runs (``identification.ReferenceRun``)
on the replay's timeline (the same sampling rules); their residuals along the observer model
(``identification.ekf_residuals``) are pooled over all bags and turned into Q, R, S by
``identification.identify`` -- exactly what ``experiments.design.identify_noise`` does in memory,
so a simulator bag gives the matrices of the run it was written from, bit for bit.

Parameter blocks: with ``parameters`` (e.g. h, b) the true parameter time series of
``/vehicle/true_parameters`` become the extra states; lambda is read from the bag's run
description (``sim-to-bag --perturb``). Nominal matrices (Sec. 4.5, ``lambda_mod``) are built
from the residuals of reference bags with ground truth, for logs that have none; those logs
fix the sensor set and are checked against the reference (sample time, sensor noise floor).
"""
from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from .. import interface as itf
from ..config import EstimatorConfig
from ..errors import ConfigError
from ..filters import EKFOptions, NoiseMatrices
from ..identification import ReferenceRun, ReferenceRunError, Residuals, ekf_residuals, identify, nominal
from ..identification.reference import MIN_SAMPLES
from ..model import PAPER_SENSORS, STATE_NAMES, ModelOptions, ObserverSystem, SensorSet, wheel_inputs
from . import mapping as mp
from .bagfile import open_bag
from .errors import IdentifyError
from .extract import load_channels
from .simbag import read_description

ALL_SENSORS: tuple[str, ...] = ('ax_front', 'ay_front', 'ax_rear', 'ay_rear', 'roll_rate', 'yaw_rate')
SHORT_RUN_S = 10.0             # below this a warning says the matrices will be noisy
NONSTATIONARY_RMS_RATIO = 1.5  # max/min RMS of a sensor residual over the four quarters of the data
NONSTATIONARY_MEAN_SHIFT = 0.5  # max - min of the quarter means, in units of the overall RMS


@dataclass
class BagRuns:
    """Reference runs found in one bag."""

    path: str
    runs: list[ReferenceRun]
    sensors: tuple[str, ...]                 # sensor channels present
    has_truth: bool
    description: dict[str, Any]
    T: float
    steps: int
    warnings: list[str] = field(default_factory=list)
    sensor_data: dict[str, np.ndarray] = field(default_factory=dict)   # for logs without truth

    @property
    def samples(self) -> int:
        return sum(r.N for r in self.runs)


@dataclass
class Identification:
    noise: NoiseMatrices
    residuals: Residuals
    bags: list[BagRuns]
    warnings: list[str]
    report: str
    lam: float | dict[str, float] | None
    lambda_mod: float | None


def _sample_time(stamps: np.ndarray) -> float:
    d = np.diff(np.unique(stamps))
    if not len(d):
        raise IdentifyError('fewer than two samples on the step topic')
    return float(np.median(d)) / 1e9


def bag_runs(path: str | os.PathLike, parameters: Sequence[str] = (), sensors: Sequence[str] = ALL_SENSORS,
             mapping: mp.BagMapping | None = None, T: float | None = None, input_timeout: float = 0.5,
             driven_axle: str = 'front') -> BagRuns:
    """Reference runs (contiguous stretches where truth, inputs and sensors are all present);
    without a mapping, w from the suite's topics for ``driven_axle``'s wheels."""
    bag = open_bag(path)
    topics = set(bag.topics)
    warnings: list[str] = []
    present, mapping = _sensor_mapping(bag, topics, sensors, mapping, warnings, driven_axle)
    truth_names = [f'truth.{k}' for k in STATE_NAMES]
    has_truth = all(n[6:] in mapping.truth and mapping.truth[n[6:]].topic in topics for n in truth_names)
    ch = load_channels(bag, mapping, parameters if has_truth else (), optional=('truth.',))
    warnings += ch.warnings
    desc = read_description(bag.custom_data)
    step_stamps = ch.topics[mapping.step_on].stamps
    if T is None:
        T = float(desc['T']) if 'T' in desc else _sample_time(step_stamps)
    tl = ch.timeline(mapping.step_on, T, input_timeout, mapping.time_jump, mapping.interpolate)
    warnings += [w for w in tl.warnings if w not in warnings]
    runs: list[ReferenceRun] = []
    sensor_data: dict[str, list[np.ndarray]] = {s: [] for s in present}
    if parameters and has_truth and not mapping.true_parameters:
        raise IdentifyError(f'{bag.path}: no true parameter topic ({itf.TOPIC_TRUE_PARAMETERS}) for the parameter '
                            f'blocks of {", ".join(parameters)}; write the identification run with these '
                            f'parameters perturbed (vehicle-estimator sim-to-bag noise_identification '
                            f'--perturb {",".join(f"{p}=0.2" for p in parameters)})')
    for seg in tl.segments:
        ok = _segment_complete(bag, seg, present, truth_names if has_truth else None, parameters, mapping, desc)
        for a, b in _complete_stretches(ok, seg.stamps, int(round(T * 1e9))):
            if b - a < MIN_SAMPLES:
                warnings.append(f'{bag.path}: segment {seg.index}: a stretch of {b - a} samples (< {MIN_SAMPLES}) '
                                f'with every channel present was left out')
                continue
            run = _stretch(bag, seg, slice(a, b), T, present, truth_names if has_truth else None, parameters,
                           sensor_data, warnings)
            if run is not None:
                runs.append(run)
    return BagRuns(str(bag.path), runs, present, has_truth, desc, T, tl.steps, warnings,
                   {s: np.concatenate(x) if x else np.zeros(0) for s, x in sensor_data.items()})


def _sensor_mapping(bag: Any, topics: set[str], sensors: Sequence[str], mapping: mp.BagMapping | None,
                    warnings: list[str], driven_axle: str = 'front') -> tuple[tuple[str, ...], mp.BagMapping]:
    """The sensors of ``sensors`` the bag has (a warning names the others; none is an error) and
    the mapping reduced to them (the default mapping of the bag's topics where none is given)."""
    if mapping is None:
        present = [s for s in sensors if s in itf.SENSOR_CHANNELS and itf.SENSOR_CHANNELS[s].topic in topics]
        mapping = mp.default(topics, tuple(present) or tuple(sensors[:1]), driven_axle)
    present = tuple(s for s in sensors if s in mapping.sensors and mapping.sensors[s].topic in topics)
    missing = [s for s in sensors if s not in present]
    if missing:
        warnings.append(f'{bag.path}: missing sensor channel(s) {", ".join(missing)}: identified without them')
    if not present:
        raise IdentifyError(f'{bag.path}: none of the sensors {", ".join(sensors)} is in the bag; it contains:\n'
                            + bag.describe())
    kinds = {s: PAPER_SENSORS[s].kind if s in PAPER_SENSORS else 'accel_x' for s in present}
    mapping = replace(mapping, sensors={s: mapping.sensors[s] for s in present}).for_sensors(present, kinds)
    return present, mapping


def _segment_complete(bag: Any, seg: Any, present: Sequence[str], truth_names: Sequence[str] | None,
                      parameters: Sequence[str], mapping: mp.BagMapping, desc: dict[str, Any]) -> np.ndarray:
    """Per step of a timeline segment: inputs, sensors and (``truth_names``, unless None) truth and
    true parameters all finite. A parameter without any true value is an error."""
    v = seg.values
    cols = [v[f'sensor.{s}'] for s in present]
    need = [v['input.steer'], v['input.w']] + cols
    if truth_names is not None:
        need += [v[n] for n in truth_names]
        for p in parameters:
            arr = v.get(f'param.{p}')
            if arr is None or not np.isfinite(arr).any():
                raise IdentifyError(
                    f'{bag.path}: no true values of parameter {p!r} on {mapping.true_parameters} '
                    f'(it carries: {", ".join(desc.get("true_parameters", [])) or "unknown"}); write the '
                    f'identification run with {p} perturbed (sim-to-bag --perturb {p}=0.2)')
            need.append(arr)
    return np.all(np.isfinite(np.vstack(need)), axis=0) if need else np.ones(len(seg.stamps), bool)


def _complete_stretches(ok: np.ndarray, stamps: np.ndarray, T_ns: int) -> list[tuple[int, int]]:
    """(start, end) of the contiguous stretches of a segment: all present (``ok``) and no gap in
    time over 1.5 samples."""
    gaps = np.diff(stamps) > int(1.5 * T_ns)
    brk = np.flatnonzero(~ok)
    starts = np.concatenate([[0], np.flatnonzero(gaps) + 1])
    cuts = sorted(set(starts.tolist()) | set(brk.tolist()) | set((brk + 1).tolist()) | {len(ok)})
    return [(a, b) for a, b in zip(cuts[:-1], cuts[1:]) if b > a and ok[a:b].all()]


def _stretch(bag: Any, seg: Any, sl: slice, T: float, present: Sequence[str], truth_names: Sequence[str] | None,
             parameters: Sequence[str], sensor_data: dict[str, list[np.ndarray]],
             warnings: list[str]) -> ReferenceRun | None:
    """One complete stretch: its sensor samples into ``sensor_data`` and, with truth, its
    reference run (None without truth, or where the run is refused: a warning says why)."""
    v = seg.values
    for s in present:
        sensor_data[s].append(v[f'sensor.{s}'][sl])
    if truth_names is None:
        return None
    states = np.column_stack([v[n][sl] for n in truth_names])
    inputs = np.column_stack([v['input.steer'][sl], wheel_inputs(v['input.w'][sl], v['input.w_free'][sl]).T])
    sens = {s: v[f'sensor.{s}'][sl] for s in present}
    eta = {p: v[f'param.{p}'][sl] for p in parameters}
    try:
        return ReferenceRun(T, states, inputs, sens, eta, meta={'bag': str(bag.path), 'segment': seg.index})
    except ReferenceRunError as exc:
        warnings.append(f'{bag.path}: segment {seg.index}: {exc}')
        return None


def _lambda_of(bags: Sequence[BagRuns], parameters: Sequence[str]) -> float | dict[str, float] | None:
    lams: dict[str, set[float]] = {p: set() for p in parameters}
    for b in bags:
        pert = b.description.get('perturb') or {}
        for p in parameters:
            if p in pert:
                lams[p].add(float(pert[p]))
    vals = {p: sorted(v) for p, v in lams.items()}
    if not parameters or any(not v for v in vals.values()):
        return None
    if any(len(v) > 1 for v in vals.values()):
        raise IdentifyError(f'pooled bags were perturbed with different lambdas: {vals}; pool bags of one lambda')
    single = {p: v[0] for p, v in vals.items()}
    return next(iter(single.values())) if len(set(single.values())) == 1 else single


def default_name(parameters: Sequence[str], lam: Any, lambda_mod: float | None) -> str:
    name = 'ekf'
    if parameters:
        name += '_' + '_'.join(parameters)
        if isinstance(lam, float):
            name += f'_lambda{lam}'
    if lambda_mod is not None:
        name += f'_nominal{lambda_mod}'
    return name + '.yaml'


@dataclass
class Setting:
    """What the residuals are formed with: the sensors, the adapted parameters, the observer
    and the filter's propagation (from a configuration, or the built-in vehicle)."""

    sensors: tuple[str, ...]
    parameters: tuple[str, ...]
    config: EstimatorConfig | None
    propagation: str

    def system(self, used: Sequence[str]) -> ObserverSystem:
        if self.config is None:
            return ObserverSystem(SensorSet.from_names(used), self.parameters)
        c = self.config
        return ObserverSystem(c.sensors, self.parameters, c.eta, c.model)

    def options(self, T: float) -> EKFOptions:
        discretisation, _, inputs = self.propagation.partition('/')
        if self.config is None:
            return EKFOptions(T=T, discretisation=discretisation, inputs=inputs)
        if not math.isclose(self.config.filter.T, T, rel_tol=1e-6):
            raise IdentifyError(f'{self.config.source}: filter.T = {self.config.filter.T} s, but the bags sample every '
                                f'{T:g} s')
        return self.config.filter


def setting(config: EstimatorConfig | None, sensors: Sequence[str], parameters: Sequence[str],
            propagation: str | None, mapping: mp.BagMapping | None) -> Setting:
    """The ``Setting`` of an identification; with ``config`` its sensors (with the mapping's
    positions), adapted parameters and propagation unless given."""
    if config is None:
        if mapping is not None and (mapping.w.axle == 'rear' or (mapping.w_free and mapping.w_free.axle == 'front')):
            raise IdentifyError(f"{mapping.source}: w reads the rear wheels or w_free the front ones; the built-in "
                                f"vehicle drives the front axle: give your configuration (--config) with "
                                f"model.driven_axle: rear")
        propagation = propagation or 'rk4/interval'
        discretisation, _, inputs = propagation.partition('/')
        try:
            EKFOptions(discretisation=discretisation, inputs=inputs)
        except ValueError as exc:
            raise IdentifyError(f'propagation {propagation!r}: {exc}') from None
        return Setting(tuple(sensors), tuple(parameters), None, propagation)
    from .replay import configure
    if mapping is not None:
        config = configure(config, mapping.for_sensors(config.sensors.names,
                                                      {s.name: s.kind for s in config.sensors.sensors}))
    own = f'{config.filter.discretisation}/{config.filter.inputs}'
    if propagation not in (None, own):
        raise IdentifyError(f'--propagation {propagation} contradicts the configuration\'s filter ({own})')
    return Setting(config.sensors.names, tuple(parameters) or config.adapted_names, config, own)


def _with_model(nm: NoiseMatrices, st: Setting) -> NoiseMatrices:
    """``nm`` with the model options its residuals were formed with in its ``meta['model']``
    (``EstimatorConfig.noise_caveats`` compares a filter's with them)."""
    nm.meta['model'] = asdict(st.config.model if st.config is not None else ModelOptions())
    return nm


def _caveats(st: Setting, mapping: mp.BagMapping | None) -> list[str]:
    """What the configuration and the mapping leave out that the vehicle surely has."""
    return ((st.config.caveats() if st.config is not None else [])
            + (mapping.w.caveats(mapping.source) if mapping is not None else []))


def run(bags: Sequence[str | os.PathLike], parameters: Sequence[str] = (), sensors: Sequence[str] = ALL_SENSORS,
        lambda_mod: float | None = None, reference: Sequence[str | os.PathLike] = (), lam: float | None = None,
        mapping: mp.BagMapping | None = None, center: bool = False, T: float | None = None,
        reference_mapping: mp.BagMapping | None = None, propagation: str | None = None,
        config: EstimatorConfig | None = None) -> Identification:
    """Identify (or, with ``lambda_mod``, build nominal) noise matrices from bags. ``mapping``
    applies to ``bags``, ``reference_mapping`` to ``reference`` (None: the suite's own topics).
    ``propagation``: the filter's ``discretisation/inputs`` the model errors are formed with (the
    filter that loads the matrices must propagate so). ``config``: the user's configuration
    (vehicle, sensors and positions, model options, propagation), which every residual is formed
    with; logs without ground truth then get the log-only design (``log_design``)."""
    st = setting(config, sensors, parameters, propagation, mapping)
    if T is None and st.config is not None:
        T = st.config.filter.T                  # the filter's steps on the step topic, as the replay takes them
    if not bags and not reference:
        raise IdentifyError('no bags given')
    axle = st.config.model.driven_axle if st.config is not None else 'front'
    logs = [bag_runs(b, st.parameters, st.sensors, mapping, T, driven_axle=axle) for b in bags]
    refs = [bag_runs(b, st.parameters, st.sensors, reference_mapping, T, driven_axle=axle) for b in reference]
    warnings = _caveats(st, mapping) + [w for b in logs + refs for w in b.warnings]
    with_truth = [b for b in logs + refs if b.has_truth]
    without = [b for b in logs + refs if not b.has_truth]
    Ts = sorted({round(b.T, 9) for b in logs + refs})
    if len(Ts) > 1:
        raise IdentifyError(f'bags have different sample times {Ts} s; identify them separately')
    if lambda_mod is None and without and st.config is not None and not with_truth:
        return _log_only(without, st, mapping, Ts[0], warnings)
    if lambda_mod is None and without:
        raise IdentifyError(
            f'no ground truth ({itf.TOPIC_GROUND_TRUTH} or a truth mapping) in {", ".join(b.path for b in without)}; '
            f'identified matrices need it. For a log without ground truth give your configuration (--config: R from '
            f'the log, Q from your vehicle) or build nominal matrices from a reference run: --lambda-mod 0.5 '
            f'--reference bags/noise_identification_seed1')
    if not with_truth:
        raise IdentifyError('none of the bags has ground truth; nominal matrices need a reference run with it: give '
                            '--reference BAG (e.g. bags/noise_identification_seed1)')
    used = _used_sensors(st, logs + refs, warnings)
    system = st.system(used)
    res_list = []
    for b in with_truth:
        for r in b.runs:
            try:
                res_list.append(ekf_residuals(r, system, st.options(r.T)))
            except ReferenceRunError as exc:
                raise IdentifyError(f'{b.path}: {exc}') from None
    if not res_list:
        raise IdentifyError(f'no stretch of at least {MIN_SAMPLES} samples with truth, inputs and every sensor '
                            f'in {", ".join(b.path for b in with_truth)}')
    pooled = Residuals.pool(res_list)
    duration = len(pooled.v) * pooled.T
    if duration < SHORT_RUN_S:
        warnings.append(f'only {duration:.1f} s of data (< {SHORT_RUN_S:.0f} s): the matrices will be noisy; the '
                        f'paper identifies from a 15 s run')
    lam_found = _lambda_of(with_truth, st.parameters)
    if lam is not None:
        lam_found = float(lam)
    elif st.parameters and lam_found is None:
        warnings.append('lambda of the parameter perturbation is unknown (no run description in the bag); '
                        'give --lambda to record it')
    meta = _meta(with_truth, st, lam_found)
    if lambda_mod is None:
        nm = identify(pooled, center=center, meta=meta)
    else:
        nm = nominal(pooled, lambda_mod, meta=meta)
        for b in without:
            warnings += _noise_floor_check(b, pooled)
    warnings += _stationarity(pooled)
    extra = []
    checked = [b.path for b in logs if b.has_truth]
    if lambda_mod is None and st.config is not None and checked:
        from . import log_design
        try:
            found, late = log_design.latency_check(checked, st.config, mapping, nm)
        except ConfigError as exc:       # the configuration adapts a parameter these matrices do not have
            found, late, extra = None, [], [f'  steering latency: not checked ({exc})']
        warnings += late
        extra = [log_design.latency_line(found)] if found else extra
    report = format_report(nm, pooled, logs + refs, warnings, lambda_mod, extra)
    return Identification(_with_model(nm, st), pooled, logs + refs, warnings, report, lam_found, lambda_mod)


def _used_sensors(st: Setting, bags: Sequence[BagRuns], warnings: list[str]) -> tuple[str, ...]:
    """The sensor set: present in every bag (with a configuration, every configured sensor)."""
    used = tuple(s for s in st.sensors if all(s in b.sensors for b in bags))
    if st.config is not None and used != st.sensors:
        missing = [s for s in st.sensors if s not in used]
        raise IdentifyError(f'configured sensor(s) {", ".join(missing)} not in every bag: map them (--mapping) or '
                            f'leave them out of the configuration')
    if not used:
        raise IdentifyError('no sensor channel is present in every bag')
    dropped = [s for s in st.sensors if s not in used and all(s not in w for w in warnings)]
    if dropped:
        warnings.append(f'sensor(s) {", ".join(dropped)} not in every bag: identified without them')
    return used


def _meta(bags: Sequence[BagRuns], st: Setting, lam: Any) -> dict[str, Any]:
    meta: dict[str, Any] = {'filter': 'ekf', 'source': 'bags', 'bags': [Path(b.path).name for b in bags]}
    seeds = sorted({b.description.get('seed') for b in bags if 'seed' in b.description})
    if seeds:
        meta['seed'] = seeds[0] if len(seeds) == 1 else seeds
    if st.config is not None:
        meta['config'] = st.config.source
    if st.parameters:
        meta['perturbed'] = list(st.parameters)
        if lam is not None:
            meta['lambda'] = lam
    return meta


def _log_only(logs: Sequence[BagRuns], st: Setting, mapping: mp.BagMapping | None, T: float,
              warnings: list[str]) -> Identification:
    """``log_design.design`` for logs without ground truth, with its report."""
    from . import log_design
    _used_sensors(st, logs, warnings)
    seconds = {b.path: len(next(iter(b.sensor_data.values()), ())) * T for b in logs}
    duration = sum(seconds.values())
    if duration < SHORT_RUN_S:
        warnings.append(f'only {duration:.1f} s of log (< {SHORT_RUN_S:.0f} s): the noise floors and the Q scale '
                        f'will be uncertain')
    d = log_design.design([b.path for b in logs], st.config, mapping, [b.sensor_data for b in logs], T)
    warnings += d.warnings
    nm = d.noise
    nm.meta.update({'filter': 'ekf', 'source': 'log-only', 'bags': [Path(b.path).name for b in logs],
                    'config': st.config.source, 'noise_floor': d.floors})
    lines = [f'Noise matrices: log-only; states {", ".join(nm.state_names)}; sensors {", ".join(nm.sensor_names)}; '
             f'T = {T:g} s']
    lines += [f'  {b.path}: {seconds[b.path]:.1f} s with every channel; ground truth: no' for b in logs]
    lines += d.report()
    lines.append('Warnings: ' + ('none' if not warnings else ''))
    lines += [f'  - {w}' for w in warnings]
    empty = Residuals(nm.state_names, nm.sensor_names, np.zeros((0, nm.n)), np.zeros((0, nm.m)), T, nm.propagation)
    return Identification(_with_model(nm, st), empty, list(logs), warnings, '\n'.join(lines), None, None)


def _noise_floor_check(log: BagRuns, ref: Residuals) -> list[str]:
    """A log's sensor noise (first differences / sqrt 2, which removes the slow signal) against
    the reference residual RMS the nominal R is scaled from."""
    out = []
    _, v_rms = ref.rms()
    for j, s in enumerate(ref.sensor_names):
        y = log.sensor_data.get(s)
        if y is None or len(y) < MIN_SAMPLES:
            out.append(f'{log.path}: sensor {s}: too short to check its noise ({0 if y is None else len(y)} samples)')
            continue
        floor = float(np.std(np.diff(y)) / math.sqrt(2))
        if floor > 2 * v_rms[j]:
            out.append(f'{log.path}: sensor {s}: noise floor {floor:.3g} is {floor / v_rms[j]:.1f}x the reference '
                       f'residual RMS {v_rms[j]:.3g}: the nominal R is likely too small for this log')
    return out


def _stationarity(res: Residuals) -> list[str]:
    out = []
    n = len(res.v)
    if n < 4 * MIN_SAMPLES:
        return out
    q = np.array_split(np.arange(n), 4)
    for j, s in enumerate(res.sensor_names):
        x = res.v[:, j]
        rms = np.array([np.sqrt(np.mean(x[i] ** 2)) for i in q])
        mean = np.array([np.mean(x[i]) for i in q])
        total = float(np.sqrt(np.mean(x ** 2)))
        ratio = float(rms.max() / max(rms.min(), 1e-300))
        shift = float((mean.max() - mean.min()) / max(total, 1e-300))
        if ratio > NONSTATIONARY_RMS_RATIO or shift > NONSTATIONARY_MEAN_SHIFT:
            out.append(f'sensor {s}: residual not stationary over the run (quarter RMS {", ".join(f"{r:.3g}" for r in rms)}; '
                       f'quarter means {", ".join(f"{m:.3g}" for m in mean)}): check for drift, bias steps or dropouts')
    return out


def _cond(M: np.ndarray) -> float:
    try:
        return float(np.linalg.cond(M))
    except np.linalg.LinAlgError:
        return math.inf


def format_report(nm: NoiseMatrices, res: Residuals, bags: Sequence[BagRuns], warnings: Sequence[str],
                  lambda_mod: float | None, extra: Sequence[str] = ()) -> str:
    lines = []
    kind = 'nominal (lambda_mod = %g)' % lambda_mod if lambda_mod is not None else 'identified'
    lines.append(f'Noise matrices: {kind}; states {", ".join(nm.state_names)}; sensors {", ".join(nm.sensor_names)}; '
                 f'T = {nm.T:g} s')
    for b in bags:
        d = b.description
        what = f'{d.get("scenario")} seed {d.get("seed")}' if d else 'recorded log'
        pert = d.get('perturb') if d else None
        lines.append(f'  {b.path}: {what}{" perturb " + str(pert) if pert else ""}; {len(b.runs)} run(s), '
                     f'{b.samples} samples ({b.samples * b.T:.1f} s); ground truth: {"yes" if b.has_truth else "no"}')
    w_rms, v_rms = res.rms()
    lines.append(f'Residuals: {len(res.v)} samples pooled')
    lines.append('  model error RMS (omega, state units/s):')
    for n, r in zip(res.state_names, w_rms):
        lines.append(f'    {n:>10s}  {r:.4g}')
    lines.append('  sensor error RMS (v, sensor units):')
    for n, r in zip(res.sensor_names, v_rms):
        lines.append(f'    {n:>10s}  {r:.4g}')
    Q, R, S = res.second_moments()
    dq, dr = np.sqrt(np.clip(np.diag(Q), 1e-300, None)), np.sqrt(np.clip(np.diag(R), 1e-300, None))
    corr = S / np.outer(dq, dr)
    lines.append('  correlation of model and sensor errors, S_ij / sqrt(Q_ii R_jj) (identified S):')
    lines.append('    ' + ' ' * 10 + ''.join(f'{s[:9]:>10s}' for s in res.sensor_names))
    for i, n in enumerate(res.state_names):
        lines.append(f'    {n:>10s}' + ''.join(f'{c:10.3f}' for c in corr[i]))
    strong = [(res.state_names[i], res.sensor_names[j], corr[i, j]) for i in range(corr.shape[0])
              for j in range(corr.shape[1]) if abs(corr[i, j]) >= 0.3]
    if strong:
        lines.append('    strong (|rho| >= 0.3): ' + ', '.join(f'{a}/{b} {c:+.2f}' for a, b, c in strong))
    joint = np.block([[nm.Q, nm.S], [nm.S.T, nm.R]])
    lines.append(f'  condition numbers: Q {_cond(nm.Q):.3g}, R {_cond(nm.R):.3g}, [[Q, S], [S^T, R]] {_cond(joint):.3g}')
    lines += extra
    if warnings:
        lines.append('Warnings:')
        lines += [f'  - {w}' for w in warnings]
    else:
        lines.append('Warnings: none')
    return '\n'.join(lines)

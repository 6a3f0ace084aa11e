"""Estimator configuration: YAML under ``config/``, validated at start-up.

Every error names the bad key (as a dotted path) and the valid choices. See
``config/estimator.yaml`` for a documented example of every key.

Numbers must be finite and within bounds: ``model.fz_iterations`` at most
``MAX_FZ_ITERATIONS``, ``filter.max_substeps`` from 1 to ``MAX_SUBSTEPS``, ``filter.T`` at most
``MAX_T`` s, an ``adapt.<name>.drift`` at most ``MAX_DRIFT``, and an initial standard deviation
(``adapt.<name>.std``, ``initial_state_std``) whose variance stays below the filter's divergence
limit (``EKFOptions.p_max``), or the filter would reset at every step.
"""
from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .errors import ConfigError
from .filters import EKFOptions, NoiseMatrices, NoiseMatrixError
from .filters.noise import random_walk
from .filters.adaptation import GateOptions
from .filters.adaptive_noise import AdaptiveOptions
from .filters.plausibility import LIMIT_KEYS, InputLimits
from .model import (PAPER_SENSORS, PARAM_NAMES, SPECS, STATE_NAMES, BodyPoint, ModelError, ModelOptions, SensorSet,
                    parameter_vector)
from .model.parameters import NAMES_LISTED_IN, valid_names_hint
from .yamlio import brief, label, names, read_yaml

TOP_KEYS = ('vehicle', 'model', 'sensors', 'accelerometer_model', 'adapt', 'noise', 'filter',
            'initial_state_std', 'input_timeout', 'sideslip_point', 'input_limits', 'adaptation_gate')
GATE_KEYS = ('window', 'min_information', 'bound_hold')
#: where the estimate's ``sideslip`` is taken: the reference point O or the CoG (``estimator.sideslip``)
SIDESLIP_POINTS = ('reference', 'cog')
MODEL_KEYS = ('g', 'u_min', 'fz_eps', 'fz_iterations', 'roll_inertia', 'fx_yaw_moment', 'slip_point',
              'driven_axle', 'pitch_load_transfer', 'differential')
FILTER_KEYS = ('T', 'discretisation', 'inputs', 'correlation', 'jacobian', 'native', 'gate_probability',
               'max_step_rho', 'max_substeps', 'reset_on_divergence')
ADAPT_KEYS = ('initial', 'std', 'drift', 'lower', 'upper')
NOISE_KEYS = ('file', 'adaptive')
ADAPTIVE_KEYS = ('R', 'Q', 'memory', 'prior', 'floor', 'ceiling', 'interval')
DEFAULT_STATE_STD = {'u': 0.5, 'v': 0.2, 'p': 0.1, 'r': 0.05, 'roll': 0.02}
#: bounds of the loop counts and of the sample time (see the module)
MAX_FZ_ITERATIONS = 100
MAX_SUBSTEPS = 1024
MAX_T = 1.0
#: relative drift per minute (adapt.<name>.drift): 100 = 10 000 % per minute
MAX_DRIFT = 100.0
#: the largest noise.adaptive time (s) and ceiling, and 1 / the smallest floor
MAX_ADAPTIVE = 1e5
#: the longest text value (a name, a path)
MAX_TEXT = 4096


@dataclass
class AdaptedParameter:
    name: str
    initial: float
    std: float
    #: relative drift per minute (1 sigma, of ``drift_scale``); overrides the noise file's random
    #: walk (``filters.noise.random_walk``)
    drift: float | None = None
    lower: float = -np.inf
    upper: float = np.inf

    def drift_scale(self, value: float) -> float:
        """What the relative drift is relative to: the configured vehicle ``value``, or for a
        parameter configured at 0 (a sensor's offset), which has no size of its own, its prior std."""
        return abs(float(value)) or self.std


@dataclass
class EstimatorConfig:
    eta: np.ndarray
    model: ModelOptions
    sensors: SensorSet
    adapted: list[AdaptedParameter]
    filter: EKFOptions
    noise_file: Path | None
    initial_state_std: dict[str, float]
    input_timeout: float = 0.5
    #: 'reference', 'cog' or a body point (an optical sensor's): where ``sideslip`` is
    sideslip_point: str | BodyPoint = 'reference'
    input_limits: InputLimits = field(default_factory=InputLimits)
    #: when the adapted parameters adapt (filters/adaptation.py); None: always
    adaptation_gate: GateOptions | None = field(default_factory=GateOptions)
    #: on-line estimation of R and of Q's vehicle states (filters/adaptive_noise.py); None: off
    adaptive_noise: AdaptiveOptions | None = None
    source: str = '<dict>'
    raw: dict[str, Any] = field(default_factory=dict)

    @property
    def adapted_names(self) -> tuple[str, ...]:
        return tuple(a.name for a in self.adapted)

    def caveats(self) -> list[str]:
        """What the configuration leaves out that its vehicle surely has (warned about by the
        replay, identify and the node): a rear drive whose front wheels never brake."""
        out = []
        brs = float(self.eta[PARAM_NAMES.index('brake_share_rear')])
        if self.model.driven_axle == 'rear' and brs == 0.0:
            out.append(f"{self.source}: model.driven_axle is rear and vehicle.brake_share_rear 0: the front wheels never "
                       f"brake in the model (their braking is inferred from the rears' slip by that share); set it, the "
                       f"rear brakes' torque over the front's (0.25 for 80 % of the braking on the front)")
        return out

    def noise_caveats(self, noise: NoiseMatrices | None) -> list[str]:
        """Noise matrices identified with other model options than this configuration's (their
        ``meta['model']``, written by ``identify``): their Q is another model's error."""
        theirs = (noise.meta.get('model') if noise is not None else None) or {}
        ours = asdict(self.model)
        diff = sorted(k for k, v in theirs.items() if k in ours and ours[k] != v) if isinstance(theirs, dict) else []
        if not diff:
            return []
        were, are = (', '.join(f'{k}: {d[k]}' for k in diff) for d in (theirs, ours))
        return [f"{self.source}: its noise matrices were identified with model {were}, this configuration has "
                f"{are}: their Q describes another model's error; identify them again with this configuration"]

    @property
    def state_names(self) -> tuple[str, ...]:
        return STATE_NAMES + self.adapted_names

    def load_noise(self) -> NoiseMatrices:
        """The noise matrices for exactly the configured states and sensors (``select_noise``)."""
        if self.noise_file is None:
            raise ConfigError(f'{self.source}: noise.file is not set; identify matrices with '
                              f'`vehicle-estimator identify` or give a file')
        try:
            return self.select_noise(NoiseMatrices.load(self.noise_file))
        except NoiseMatrixError as exc:
            raise ConfigError(f'{self.source}: noise.file: {exc}') from None

    def select_noise(self, nm: NoiseMatrices) -> NoiseMatrices:
        """``nm`` for the configured states and sensors, with the random walk of every adapted
        parameter that sets ``drift`` (``NoiseMatrices.with_random_walk``): such a parameter
        needs no block in the file. One configured at 0 (a sensor's offset) without a drift and
        without a block in the file is a constant."""
        drift = {}
        for a in self.adapted:
            value = float(self.eta[PARAM_NAMES.index(a.name)])
            if a.drift is not None or (value == 0.0 and a.name not in nm.state_names):
                drift[a.name] = random_walk(a.drift or 0.0, a.drift_scale(value), nm.T)
        from_file = tuple(n for n in self.state_names if n not in drift or n in nm.state_names)
        nm = nm.select(from_file, self.sensors.names)
        for name, q in drift.items():
            nm = nm.with_random_walk(name, q)
        return nm.select(self.state_names, self.sensors.names)


def _check_keys(section: Any, valid: tuple[str, ...], where: str) -> Mapping:
    if section is None:
        return {}
    if not isinstance(section, Mapping):
        raise ConfigError(f'{where}: expected a mapping with keys {", ".join(valid)}, got {type(section).__name__}')
    bad = [k for k in section if k not in valid]
    if bad:
        raise ConfigError(f'{where}: unknown key(s) {names(bad)}; valid keys: {", ".join(valid)}')
    return section


def _number(value: Any, where: str, positive: bool = False, upper: float | None = None) -> float:
    """``value`` as a finite float (> 0 with ``positive``, <= ``upper`` where given)."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ConfigError(f'{where}: expected a number, got {brief(value)}')
    try:
        x = float(value)
    except OverflowError:                        # an int beyond the float range
        x = np.inf
    if not np.isfinite(x) or (positive and x <= 0):
        raise ConfigError(f'{where}: expected a {"positive " if positive else ""}finite number, got {brief(value)}')
    if upper is not None and x > upper:
        raise ConfigError(f'{where}: {brief(value)} is too large; at most {upper:g}')
    return x


def _integer(value: Any, where: str, lower: int, upper: int) -> int:
    """``value`` as an int in [lower, upper] (an integral float is taken)."""
    x = _number(value, where)
    if x != int(x) or not lower <= x <= upper:
        raise ConfigError(f'{where}: expected an integer from {lower} to {upper}, got {brief(value)}')
    return int(x)


def _scalars(section: Mapping, where: str, integers: Mapping[str, tuple[int, int]] | None = None) -> dict:
    """``section`` checked to hold only what an options class takes (null, true/false, a finite
    number, a short text), so that no unbounded value reaches its messages; the keys of
    ``integers`` as ints within their bounds."""
    out = {}
    for key, v in section.items():
        at = f'{where}.{label(key)}'
        if key in (integers or {}):
            v = _integer(v, at, *integers[key])
        elif isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool):
            v = _number(v, at)
        elif isinstance(v, str):
            if len(v) > MAX_TEXT:
                raise ConfigError(f'{at}: longer than {MAX_TEXT} characters: {brief(v)}')
        elif v is not None and not isinstance(v, bool):
            raise ConfigError(f'{at}: expected a number, a name, true/false or null, got {type(v).__name__}')
        out[key] = v
    return out


def _variance_fits(std: float, where: str, p_max: float) -> None:
    """An initial standard deviation whose variance the filter would take as divergence."""
    if not std * std < p_max:
        raise ConfigError(f'{where} = {std:g}: its variance ({std * std:g}) exceeds the limit {p_max:g} '
                          f'beyond which the filter counts as diverged (at most {np.sqrt(p_max):g})')


def _parameter_values(section: Mapping, where: str) -> dict[str, float]:
    """The vehicle parameters of ``section``, each a finite number (their ranges are checked by
    ``model.parameter_vector``)."""
    out = {}
    for k, v in section.items():
        if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
            raise ConfigError(f'{where}: parameter {label(k)!r} must be a number, got {brief(v)}')
        out[k] = _number(v, f'{where}.{label(k)}')
    return out


def _sensor_entries(section: Any, where: str) -> Any:
    """The ``sensors`` section with every entry checked to hold short names and finite numbers
    only (``_scalars``); its structure is checked by ``SensorSet``."""
    if isinstance(section, Mapping):
        items = list(section.items())
    elif isinstance(section, list):
        items = list(enumerate(section))
    else:
        raise ConfigError(f'{where}: expected a list of sensor names or a mapping of name to kind/axle/x/y/z, '
                          f'got {type(section).__name__}')
    out = []
    for key, entry in items:
        if isinstance(key, str) and len(key) > 100:
            raise ConfigError(f'{where}: sensor name {brief(key)} is longer than 100 characters')
        at = f'{where}.{label(key)}' if isinstance(section, Mapping) else f'{where}[{key}]'
        if isinstance(entry, str):
            if len(entry) > 100:
                raise ConfigError(f'{at}: sensor name {brief(entry)} is longer than 100 characters')
        elif isinstance(entry, Mapping):
            entry = _scalars(entry, at)
            if isinstance(entry.get('name'), str) and len(entry['name']) > 100:
                raise ConfigError(f'{at}: sensor name {brief(entry["name"])} is longer than 100 characters')
        elif entry is not None:
            raise ConfigError(f'{at}: expected a sensor name or a mapping of kind/axle/x/y/z, '
                              f'got {type(entry).__name__}')
        out.append((key, entry))
    return dict(out) if isinstance(section, Mapping) else [e for _, e in out]


def from_dict(data: Any, source: str = '<dict>', base_dir: str | os.PathLike | None = None) -> EstimatorConfig:
    """Validate a configuration mapping (see ``config/estimator.yaml``)."""
    top = _check_keys(data, TOP_KEYS, source)
    eta = _vehicle(top.get('vehicle'), source)
    model = _model_options(top.get('model'), source)
    sensors = _sensor_set(top, source)
    adapted = _adapted_parameters(top.get('adapt') or {}, source, eta)
    options = _filter_options(top.get('filter'), source)
    noise_file = _noise_file(top.get('noise'), source, base_dir)
    adaptive = _adaptive_options(top.get('noise'), f'{source}: noise.adaptive', options.T)
    state_std = _initial_state_std(top.get('initial_state_std'), source, options.p_max)
    for a in adapted:
        _variance_fits(a.std, f'{source}: adapt.{a.name}.std', options.p_max)
    timeout = _number(top.get('input_timeout', 0.5), f'{source}: input_timeout', positive=True)
    limits = _input_limits(top.get('input_limits'), source)
    gate = _gate_options(top.get('adaptation_gate'), f'{source}: adaptation_gate', options.T)
    point = _sideslip_point(top.get('sideslip_point', 'reference'), f'{source}: sideslip_point')
    return EstimatorConfig(eta=eta, model=model, sensors=sensors, adapted=adapted, filter=options,
                           noise_file=noise_file, initial_state_std=state_std, input_timeout=timeout,
                           sideslip_point=point, input_limits=limits, adaptation_gate=gate,
                           adaptive_noise=adaptive, source=source,
                           raw=dict(top))


def _vehicle(section: Any, source: str) -> np.ndarray:
    """``vehicle``: the parameter vector eta (defaults for the parameters not given)."""
    try:
        vehicle = _check_keys(section, PARAM_NAMES, f'{source}: vehicle')
        return parameter_vector(_parameter_values(vehicle, f'{source}: vehicle'))
    except ModelError as exc:
        raise ConfigError(f'{source}: vehicle: {exc}') from None


def _model_options(section: Any, source: str) -> ModelOptions:
    """``model``: the options of the observer model."""
    model_sec = _check_keys(section, MODEL_KEYS, f'{source}: model')
    model_sec = _scalars(model_sec, f'{source}: model', {'fz_iterations': (0, MAX_FZ_ITERATIONS)})
    try:
        return ModelOptions(**model_sec)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f'{source}: model: {exc}') from None


def _sideslip_point(value: Any, where: str) -> str | BodyPoint:
    """``sideslip_point``: one of SIDESLIP_POINTS or a body point {axle, x, y, z} (sensors')."""
    if isinstance(value, Mapping):
        try:
            return BodyPoint.from_mapping(_scalars(value, where))
        except (ModelError, TypeError) as exc:
            raise ConfigError(f'{where}: {exc}') from None
    if value not in SIDESLIP_POINTS:
        raise ConfigError(f'{where}: {brief(value)}; valid choices: {", ".join(SIDESLIP_POINTS)} or a point '
                          f'{{axle, x, y, z}}')
    return value


def _sensor_set(top: Mapping, source: str) -> SensorSet:
    """``sensors`` (names or a mapping of name to kind/axle/x/y/z; the paper's four
    accelerometers by default) with ``accelerometer_model``."""
    sensors_sec = top.get('sensors', list(PAPER_SENSORS)[:4])
    acc_model = top.get('accelerometer_model', 'specific_force')
    sensors_sec = _sensor_entries(sensors_sec, f'{source}: sensors')
    if not isinstance(acc_model, str) or len(acc_model) > MAX_TEXT:
        raise ConfigError(f"{source}: accelerometer_model: expected 'specific_force' or 'paper', "
                          f"got {brief(acc_model)}")
    try:
        if isinstance(sensors_sec, list) and all(isinstance(s, str) for s in sensors_sec):
            return SensorSet.from_names(sensors_sec, accelerometer_model=acc_model)
        return SensorSet.from_config(sensors_sec, accelerometer_model=acc_model)
    except (ModelError, AttributeError, TypeError) as exc:
        raise ConfigError(f'{source}: sensors: {exc}') from None


def _adapted_parameters(section: Any, source: str, eta: np.ndarray) -> list[AdaptedParameter]:
    """``adapt``: the adapted parameters, in the order given."""
    if not isinstance(section, Mapping):
        raise ConfigError(f'{source}: adapt: expected a mapping of parameter name to settings '
                          f'({NAMES_LISTED_IN} lists the names)')
    return [_adapted_parameter(name, entry, f'{source}: adapt.{label(name)}', eta) for name, entry in section.items()]


def _adapted_parameter(name: Any, entry: Any, where: str, eta: np.ndarray) -> AdaptedParameter:
    """One entry of ``adapt``: bounds, initial value, standard deviation and drift, each with
    its default (the parameter's range, vehicle value, 20 % of it, none)."""
    if name not in SPECS:
        raise ConfigError(f'{where}: unknown parameter; {valid_names_hint(name)}')
    entry = _check_keys(entry, ADAPT_KEYS, where)
    spec = SPECS[name]
    lower = _number(entry.get('lower', spec.lower), f'{where}.lower')
    upper = _number(entry.get('upper', spec.upper), f'{where}.upper')
    if not lower < upper:
        raise ConfigError(f'{where}: lower ({lower}) must be below upper ({upper})')
    initial = _number(entry.get('initial', float(eta[PARAM_NAMES.index(name)])), f'{where}.initial')
    if not lower <= initial <= upper:
        raise ConfigError(f'{where}.initial = {initial} is outside [{lower}, {upper}]')
    std = _number(entry.get('std', 0.2 * abs(initial) or 1.0), f'{where}.std', positive=True)
    drift = entry.get('drift')
    if drift is not None:
        drift = _number(drift, f'{where}.drift', upper=MAX_DRIFT)
        if drift < 0:
            raise ConfigError(f'{where}.drift = {drift}: a relative drift per minute must be >= 0')
    return AdaptedParameter(name, initial, std, drift, lower, upper)


def _filter_options(section: Any, source: str) -> EKFOptions:
    """``filter``: the EKF's options."""
    filter_sec = _check_keys(section, FILTER_KEYS, f'{source}: filter')
    filter_sec = _scalars(filter_sec, f'{source}: filter', {'max_substeps': (1, MAX_SUBSTEPS)})
    if 'T' in filter_sec:
        _number(filter_sec['T'], f'{source}: filter.T', upper=MAX_T)
    try:
        return EKFOptions(**filter_sec)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f'{source}: filter: {exc}') from None


def _noise_file(section: Any, source: str, base_dir: str | os.PathLike | None) -> Path | None:
    """``noise.file``: the noise matrices' file (relative to ``base_dir``), or None."""
    noise_sec = _check_keys(section, NOISE_KEYS, f'{source}: noise')
    if not noise_sec.get('file'):
        return None
    if not isinstance(noise_sec['file'], str) or len(noise_sec['file']) > MAX_TEXT:
        raise ConfigError(f'{source}: noise.file: expected a path, got {brief(noise_sec["file"])}')
    noise_file = Path(noise_sec['file'])
    if not noise_file.is_absolute() and base_dir is not None:
        noise_file = Path(base_dir) / noise_file
    return noise_file


def _adaptive_options(section: Any, where: str, T: float) -> AdaptiveOptions | None:
    """``noise.adaptive``: absent or false (off), true (the defaults) or a mapping of ``ADAPTIVE_KEYS``."""
    value = section.get('adaptive', False) if isinstance(section, Mapping) else False
    if value is False or value is None:
        return None
    if value is True:
        value = {}
    sec = _scalars(_check_keys(value, ADAPTIVE_KEYS, where), where)
    for key in ('R', 'Q'):
        if not isinstance(sec.get(key, True), bool):
            raise ConfigError(f'{where}.{key}: expected true or false, got {brief(sec[key])}')
    for key in ('memory', 'prior', 'interval', 'ceiling'):
        if key in sec:
            _number(sec[key], f'{where}.{key}', positive=True, upper=MAX_ADAPTIVE)
    if 'floor' in sec and not _number(sec['floor'], f'{where}.floor', positive=True) >= 1.0 / MAX_ADAPTIVE:
        raise ConfigError(f'{where}.floor: {brief(sec["floor"])} is too small; at least {1.0 / MAX_ADAPTIVE:g}')
    try:
        o = AdaptiveOptions(**sec)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f'{where}: {exc}') from None
    if o.interval < T:
        raise ConfigError(f'{where}.interval: {o.interval:g} s is shorter than one sample of {T:g} s')
    return o


def _initial_state_std(section: Any, source: str, p_max: float) -> dict[str, float]:
    """``initial_state_std``: each base state's initial standard deviation (defaults
    ``DEFAULT_STATE_STD``), each with a variance below the divergence limit ``p_max``."""
    std_sec = _check_keys(section, STATE_NAMES, f'{source}: initial_state_std')
    state_std = {k: _number(std_sec.get(k, v), f'{source}: initial_state_std.{k}', positive=True)
                 for k, v in DEFAULT_STATE_STD.items()}
    for k, v in state_std.items():
        _variance_fits(v, f'{source}: initial_state_std.{k}', p_max)
    return state_std


def _input_limits(section: Any, source: str) -> InputLimits:
    """``input_limits``: the plausibility limits of the inputs."""
    limits_sec = _check_keys(section, LIMIT_KEYS, f'{source}: input_limits')
    limits_sec = _scalars(limits_sec, f'{source}: input_limits')
    try:
        return InputLimits(**limits_sec)
    except ValueError as exc:
        raise ConfigError(f'{source}: input_limits: {exc}') from None


def _gate_options(section: Any, where: str, T: float) -> GateOptions | None:
    """``adaptation_gate``: absent (the defaults), false (off) or a mapping of ``GATE_KEYS``."""
    if section is False:
        return None
    sec = _check_keys(section, GATE_KEYS, where)
    d = GateOptions()
    window = _number(sec.get('window', d.window), f'{where}.window', positive=True, upper=600.0)
    if window < 2 * T:
        raise ConfigError(f'{where}.window: {window:g} s is shorter than two samples of {T:g} s')
    return GateOptions(window=window,
                       min_information=_number(sec.get('min_information', d.min_information),
                                               f'{where}.min_information', positive=True, upper=1e6),
                       bound_hold=_number(sec.get('bound_hold', d.bound_hold), f'{where}.bound_hold', positive=True,
                                          upper=3600.0))


def load(path: str | os.PathLike) -> EstimatorConfig:
    path = Path(path)
    data = read_yaml(path, 'configuration file', ConfigError)
    return from_dict(data, str(path), base_dir=path.parent)


#: the ROS package whose share folder holds config/ and launch/ once installed (colcon, setup.py)
PACKAGE = 'vehicle_estimator'


def share_directory() -> Path | None:
    """``<prefix>/share/vehicle_estimator`` of an installed package: from the ament index
    (``AMENT_PREFIX_PATH``, as after ``source install/setup.bash``) when ament_index_python is
    importable and knows the package, else the prefix this module is installed under
    (``<prefix>/lib/pythonX.Y/site-packages/vehicle_estimator``); None when neither holds one."""
    try:
        from ament_index_python.packages import get_package_share_directory
        return Path(get_package_share_directory(PACKAGE))
    except Exception:  # not installed, no AMENT_PREFIX_PATH, package unknown: fall back silently
        pass
    here = Path(__file__).resolve()
    if len(here.parents) > 4 and here.parents[1].name == 'site-packages':
        share = here.parents[4] / 'share' / PACKAGE
        if (share / 'package.xml').is_file():
            return share
    return None


def resolve_path(text: str | os.PathLike) -> Path:
    """Absolute as given; relative: to the working directory, else to the source tree's root,
    else to the installed package's share folder (``config/estimator.yaml`` is
    ``<prefix>/share/vehicle_estimator/config/estimator.yaml``). A path found nowhere is returned
    as given (relative to the working directory)."""
    path = Path(text).expanduser()
    if path.is_absolute() or path.exists():
        return path
    for parent in Path(__file__).resolve().parents:
        if (parent / path).exists() and (parent / 'config').is_dir():
            return parent / path
    share = share_directory()
    if share is not None and (share / path).exists():
        return share / path
    return path

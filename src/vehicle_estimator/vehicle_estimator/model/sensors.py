"""Sensor models of eq. (10), generalised to any set of accelerometers, gyros and speed.

Positions are given in REP-103 body axes relative to a reference that moves with the adapted
parameters, as in the paper: ``axle: front`` places the sensor ``x`` metres ahead of the front
axle, whose distance from the CoG is the parameter ``b`` (``rear``: behind by ``c``; ``cog``:
relative to the CoG). ``z`` is the height above the roll axis at that axle (the roll centre;
for ``cog``: above the reference point O), ``y`` the offset to the left.

A rigid body cannot roll about an inclined axis without yawing, so the kinematics use the
sensor's height above O (z plus the roll centre's height above O, h - h_f at the front): the
front pair of the paper sits 0.197 m and the rear pair 0.597 m above O.

Accelerometers measure specific force, as a real one does: the acceleration of their point of
the rolling body minus gravity, in body axes. For a sensor on the roll axis at rest with the
body rolled by ``phi`` (right side down) the lateral reading is ``+g sin(phi)`` in REP-103.
``accelerometer_model='paper'`` gives eq. (10) as printed (no gravity, no centripetal term of
the sensor's distance from the CoG, lever arm z above the roll axis).
"""
from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from .errors import SensorConfigError

SensorKind = Literal['accel_x', 'accel_y', 'gyro_x', 'gyro_z', 'speed']
SENSOR_KINDS: tuple[str, ...] = ('accel_x', 'accel_y', 'gyro_x', 'gyro_z', 'speed')
AXLES: tuple[str, ...] = ('front', 'rear', 'cog')
#: REP-103 sign of each kind relative to the SAE quantity computed internally.
_KIND_SIGN = {'accel_x': 1.0, 'accel_y': -1.0, 'gyro_x': 1.0, 'gyro_z': -1.0, 'speed': 1.0}
_UNITS = {'accel_x': 'm/s^2', 'accel_y': 'm/s^2', 'gyro_x': 'rad/s', 'gyro_z': 'rad/s', 'speed': 'm/s'}
#: Physical range of each kind: a reading beyond it is a broken sensor, not a vehicle state, and
#: is skipped like a NaN (10 g; 20 rad/s; 150 m/s). A sensor's ``limit`` overrides it.
DEFAULT_LIMITS = {'accel_x': 100.0, 'accel_y': 100.0, 'gyro_x': 20.0, 'gyro_z': 20.0, 'speed': 150.0}


@dataclass(frozen=True)
class Sensor:
    name: str
    kind: SensorKind
    axle: Literal['front', 'rear', 'cog'] = 'cog'
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    limit: float | None = None

    def __post_init__(self) -> None:
        if self.kind not in SENSOR_KINDS:
            raise SensorConfigError(
                f'sensor {self.name!r}: unknown kind {self.kind!r}; valid kinds: {", ".join(SENSOR_KINDS)}')
        if self.axle not in AXLES:
            raise SensorConfigError(
                f'sensor {self.name!r}: unknown axle {self.axle!r}; valid choices: {", ".join(AXLES)}')
        for key in ('x', 'y', 'z'):
            value = getattr(self, key)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
                raise SensorConfigError(f'sensor {self.name!r}: position {key} must be a finite number, got {value!r}')

        if self.limit is not None and (isinstance(self.limit, bool) or not isinstance(self.limit, (int, float))
                                       or not self.limit > 0):
            raise SensorConfigError(f'sensor {self.name!r}: limit must be a positive number, got {self.limit!r}')

    @property
    def unit(self) -> str:
        return _UNITS[self.kind]

    @property
    def range_limit(self) -> float:
        return float(DEFAULT_LIMITS[self.kind] if self.limit is None else self.limit)


@dataclass(frozen=True)
class BodyPoint:
    """A point of the body placed as a sensor is (the module's docstring): ``x`` ahead of
    ``axle`` (``cog``: of the reference point O below the CoG), ``y`` to the left, ``z`` above the
    roll axis there. Where an optical sideslip sensor sits (``sideslip_point``, a mapping's
    ``truth.sideslip.position``)."""

    axle: Literal['front', 'rear', 'cog'] = 'cog'
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0

    def __post_init__(self) -> None:
        if self.axle not in AXLES:
            raise SensorConfigError(f'unknown axle {self.axle!r}; valid choices: {", ".join(AXLES)}')
        for key in ('x', 'y', 'z'):
            value = getattr(self, key)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
                raise SensorConfigError(f'position {key} must be a finite number, got {value!r}')

    @classmethod
    def from_mapping(cls, entry: Mapping) -> BodyPoint:
        """From ``{axle, x, y, z}`` (each optional)."""
        unknown = sorted(set(entry) - {'axle', 'x', 'y', 'z'})
        if unknown:
            raise SensorConfigError(f'unknown key(s) {", ".join(map(str, unknown))}; valid: axle, x, y, z')
        if not entry:
            raise SensorConfigError('empty: give the point as axle, x, y, z (the reference point O is axle: cog, '
                                    'x: 0, z: 0)')
        return cls(**{str(k): v for k, v in entry.items()})

    def from_O(self, b: np.ndarray, c: np.ndarray, h: np.ndarray, hf: np.ndarray, hr: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(x ahead of O, y, z above O) for the parameters b, c, h, hf, hr (arrays: one per
        state), as the sensor model (10) places a sensor."""
        if self.axle == 'front':
            return self.x + b, np.full_like(b, self.y), self.z + h - hf
        if self.axle == 'rear':
            return self.x - c, np.full_like(b, self.y), self.z + h - hr
        return np.full_like(b, self.x), np.full_like(b, self.y), np.full_like(b, self.z)


#: The paper's sensors: two accelerometer pairs, front pair 0.3 m and rear pair 0.5 m above the
#: roll axis over the axles, and the roll- and yaw-rate gyros of Secs. 4.4 and 4.6.
PAPER_SENSORS: dict[str, Sensor] = {
    'ax_front': Sensor('ax_front', 'accel_x', 'front', 0.0, 0.0, 0.3),
    'ay_front': Sensor('ay_front', 'accel_y', 'front', 0.0, 0.0, 0.3),
    'ax_rear': Sensor('ax_rear', 'accel_x', 'rear', 0.0, 0.0, 0.5),
    'ay_rear': Sensor('ay_rear', 'accel_y', 'rear', 0.0, 0.0, 0.5),
    'roll_rate': Sensor('roll_rate', 'gyro_x'),
    'yaw_rate': Sensor('yaw_rate', 'gyro_z'),
    'speed': Sensor('speed', 'speed'),
}
FOUR_ACCELEROMETERS: tuple[str, ...] = ('ax_front', 'ay_front', 'ax_rear', 'ay_rear')


class SensorSet:
    """An ordered set of sensors and their measurement function h of eq. (17)."""

    def __init__(self, sensors: Iterable[Sensor],
                 accelerometer_model: Literal['specific_force', 'paper'] = 'specific_force') -> None:
        self.sensors: tuple[Sensor, ...] = tuple(sensors)
        if not self.sensors:
            raise SensorConfigError('the sensor set is empty; at least one sensor is needed')
        names = [s.name for s in self.sensors]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise SensorConfigError(f'duplicate sensor names: {", ".join(dup)}')
        if accelerometer_model not in ('specific_force', 'paper'):
            raise SensorConfigError(
                f"accelerometer_model must be 'specific_force' or 'paper', got {accelerometer_model!r}")
        self.accelerometer_model = accelerometer_model
        self.names: tuple[str, ...] = tuple(names)
        self.sign = np.array([_KIND_SIGN[s.kind] for s in self.sensors])
        self.limits = np.array([s.range_limit for s in self.sensors])

    @classmethod
    def from_names(cls, names: Sequence[str], **kw) -> SensorSet:
        """A set of the standard sensors (:data:`PAPER_SENSORS`) by name."""
        unknown = [n for n in names if n not in PAPER_SENSORS]
        if unknown:
            raise SensorConfigError(
                f'unknown sensor(s) {", ".join(map(repr, unknown))}; standard sensors: {", ".join(PAPER_SENSORS)}')
        return cls([PAPER_SENSORS[n] for n in names], **kw)

    @classmethod
    def from_config(cls, entries: Mapping[str, Mapping] | Sequence[Mapping], **kw) -> SensorSet:
        """Sensors from configuration: ``{name: {kind, axle, x, y, z}}`` or a list with ``name``."""
        items = entries.items() if isinstance(entries, Mapping) else ((e.get('name'), e) for e in entries)
        sensors = []
        for name, entry in items:
            if not isinstance(name, str) or not name:
                raise SensorConfigError(f'every sensor needs a name, got {name!r}')
            if entry is None and name in PAPER_SENSORS:
                sensors.append(PAPER_SENSORS[name])
                continue
            if not isinstance(entry, Mapping):
                raise SensorConfigError(f'sensor {name!r}: expected a mapping of kind/axle/x/y/z, got {entry!r}')
            allowed = {'name', 'kind', 'axle', 'x', 'y', 'z', 'limit'}
            bad = sorted(set(entry) - allowed)
            if bad:
                raise SensorConfigError(
                    f'sensor {name!r}: unknown key(s) {", ".join(bad)}; valid keys: {", ".join(sorted(allowed))}')
            base = PAPER_SENSORS.get(name)
            if 'kind' not in entry and base is None:
                raise SensorConfigError(f'sensor {name!r}: missing key kind; valid kinds: {", ".join(SENSOR_KINDS)}')
            fields = {k: entry.get(k, getattr(base, k) if base else (0.0 if k in 'xyz' else 'cog'))
                      for k in ('kind', 'axle', 'x', 'y', 'z')}
            fields['limit'] = entry.get('limit')
            sensors.append(Sensor(name=name, **fields))
        return cls(sensors, **kw)

    def __len__(self) -> int:
        return len(self.sensors)

    def table(self) -> np.ndarray:
        """The sensor set as the compiled kernel reads it (``kernel.S_*`` columns)."""
        kinds = {k: i for i, k in enumerate(SENSOR_KINDS)}
        axles = {a: i for i, a in enumerate(AXLES)}
        return np.array([[kinds[s.kind], axles[s.axle], s.x, s.y, s.z, _KIND_SIGN[s.kind]]
                         for s in self.sensors], dtype=float)

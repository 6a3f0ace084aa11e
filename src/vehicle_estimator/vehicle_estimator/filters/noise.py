"""Noise matrices Q, R, S of eq. (16) with the state and sensor names they belong to.

Units (see ``docs/observer_model.md``, "From residuals to intensities"): ``Q`` and ``S`` are
second moments of the model errors omega_k = (chi_k+1 - phi(chi_k)) / T of one sample of the
filter's propagation phi (state units per second) and ``R`` of the sensor residuals v_k, sampled
every ``T``: the discrete process noise of one sample is ``T^2 Q`` (the continuous intensity
``Q_c = T Q``). ``propagation`` names the rule phi the residuals were formed with
(``filters.propagation``, e.g. ``'rk4/interval'``); a filter that propagates otherwise refuses
the matrices.
"""
from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..yamlio import brief, read_yaml, write_atomic
from .errors import NoiseMatrixError

FORMAT = 'vehicle_estimator/noise_matrices'
VERSION = 1
#: s: the time over which an adapted parameter's ``drift`` is stated (``random_walk``)
DRIFT_HORIZON = 60.0
#: the largest magnitude of an entry of Q, R or S: the product of two stays finite (the checks
#: below and the filter multiply them); no physical second moment comes near it
MAX_ENTRY = 1e150
#: the most states or sensors a file may name, and the longest name
MAX_NAMES, MAX_NAME_LENGTH = 256, 100


def random_walk(drift: float, scale: float, T: float) -> float:
    """Q_aa of a parameter state that drifts by ``drift * scale`` (one standard deviation) per
    ``DRIFT_HORIZON``: a random walk of intensity q = (drift scale)^2 / 60 s, i.e. the variance
    T q per sample, which is T^2 Q_aa in the units of Q. The simulator's ``perturb={name: drift}``
    moves its parameters by the same rule, so matrices identified on a perturbed run carry it."""
    return (drift * scale) ** 2 / (DRIFT_HORIZON * T)


@dataclass
class NoiseMatrices:
    state_names: tuple[str, ...]
    sensor_names: tuple[str, ...]
    Q: np.ndarray
    R: np.ndarray
    S: np.ndarray
    T: float = 0.02
    kind: str = 'identified'
    meta: dict[str, Any] = field(default_factory=dict)
    propagation: str | None = None          # 'rk4/interval', 'euler/held', ...; None: not recorded

    def __post_init__(self) -> None:
        self.state_names = tuple(self.state_names)
        self.sensor_names = tuple(self.sensor_names)
        self.Q = np.asarray(self.Q, dtype=float)
        self.R = np.asarray(self.R, dtype=float)
        self.S = np.asarray(self.S, dtype=float)
        self.validate()

    @property
    def n(self) -> int:
        return len(self.state_names)

    @property
    def m(self) -> int:
        return len(self.sensor_names)

    def validate(self) -> None:
        n, m = self.n, self.m
        try:
            T = float(self.T)
        except (TypeError, ValueError, OverflowError):
            T = math.nan
        if not (math.isfinite(T) and T > 0):
            raise NoiseMatrixError(f'sample time T must be a positive finite number, got {brief(self.T)}')
        for name, mat, shape in (('Q', self.Q, (n, n)), ('R', self.R, (m, m)), ('S', self.S, (n, m))):
            if mat.shape != shape:
                raise NoiseMatrixError(f'{name} has shape {mat.shape}, expected {shape} for states '
                                       f'{list(self.state_names)} and sensors {list(self.sensor_names)}')
            if not np.all(np.isfinite(mat)):
                raise NoiseMatrixError(f'{name} contains non-finite entries')
            if mat.size and np.abs(mat).max() > MAX_ENTRY:
                raise NoiseMatrixError(f'{name} has an entry of magnitude {np.abs(mat).max():.3g}, beyond '
                                       f'{MAX_ENTRY:.0e}')
        for name, mat in (('Q', self.Q), ('R', self.R)):
            if not np.allclose(mat, mat.T, rtol=1e-9, atol=1e-12 * max(1.0, np.abs(mat).max())):
                raise NoiseMatrixError(f'{name} is not symmetric')
        try:
            np.linalg.cholesky(self.R)
        except np.linalg.LinAlgError:
            raise NoiseMatrixError('R is not positive definite') from None
        # The joint second moment [[Q, S], [S', R]] must be positive semi-definite, i.e.
        # Q - S R^-1 S' >= 0, or the decorrelated intensity Q-bar of (18) is indefinite.
        # Every step is checked to be finite first: NaN compares false and would pass.
        with np.errstate(over='ignore', invalid='ignore'):
            Qbar = self.Q - self.S @ np.linalg.solve(self.R, self.S.T)
        if not np.all(np.isfinite(Qbar)):
            raise NoiseMatrixError('Q - S R^-1 S^T overflows: S is too large for R')
        if n == 0:
            return
        lam = np.linalg.eigvalsh(0.5 * (Qbar + Qbar.T))
        lam_Q = np.linalg.eigvalsh(self.Q)
        if not (np.all(np.isfinite(lam)) and np.all(np.isfinite(lam_Q))):
            raise NoiseMatrixError('the eigenvalues of Q or of Q - S R^-1 S^T are not finite')
        scale = max(1e-300, np.abs(lam_Q).max())
        if lam.min() < -1e-8 * scale:
            raise NoiseMatrixError(
                f'[[Q, S], [S^T, R]] is not positive semi-definite (min eigenvalue of Q - S R^-1 S^T '
                f'is {lam.min():.3g})')

    def select(self, state_names: Sequence[str], sensor_names: Sequence[str]) -> NoiseMatrices:
        """The sub-blocks for a set of states and sensors (a marginal of the joint moment)."""
        missing_x = [s for s in state_names if s not in self.state_names]
        missing_y = [s for s in sensor_names if s not in self.sensor_names]
        if missing_x or missing_y:
            parts = []
            if missing_x:
                parts.append(f'states {missing_x} (file has {list(self.state_names)})')
            if missing_y:
                parts.append(f'sensors {missing_y} (file has {list(self.sensor_names)})')
            raise NoiseMatrixError('noise matrices do not cover the configured ' + ' and '.join(parts))
        ix = [self.state_names.index(s) for s in state_names]
        iy = [self.sensor_names.index(s) for s in sensor_names]
        return NoiseMatrices(tuple(state_names), tuple(sensor_names), self.Q[np.ix_(ix, ix)],
                             self.R[np.ix_(iy, iy)], self.S[np.ix_(ix, iy)], self.T, self.kind, dict(self.meta),
                             self.propagation)

    def with_random_walk(self, name: str, Q_aa: float) -> NoiseMatrices:
        """These matrices with the parameter state ``name`` a random walk of ``Q_aa`` (see
        ``random_walk``) that is correlated with no other state and no sensor (f_a = 0, (22));
        the state is appended where it is not one yet."""
        names = self.state_names if name in self.state_names else self.state_names + (name,)
        n, i = len(names), names.index(name)
        Q = np.zeros((n, n))
        Q[:self.n, :self.n] = self.Q
        S = np.zeros((n, self.m))
        S[:self.n] = self.S
        Q[i, :] = Q[:, i] = S[i, :] = 0.0
        Q[i, i] = Q_aa
        return NoiseMatrices(names, self.sensor_names, Q, self.R, S, self.T, self.kind, dict(self.meta),
                             self.propagation)

    def without_correlation(self) -> NoiseMatrices:
        return NoiseMatrices(self.state_names, self.sensor_names, self.Q, self.R, np.zeros_like(self.S),
                             self.T, self.kind, dict(self.meta), self.propagation)

    # -- files ----------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        return {
            'format': FORMAT, 'version': VERSION, 'kind': self.kind, 'T': float(self.T),
            **({'propagation': self.propagation} if self.propagation else {}),
            'units': 'Q, S: second moments of the one-sample model errors (state units/s); R: of sensor residuals; '
                     'process noise of one sample T^2 Q',
            'states': list(self.state_names), 'sensors': list(self.sensor_names),
            'Q': self.Q.tolist(), 'R': self.R.tolist(), 'S': self.S.tolist(),
            'meta': _plain(self.meta),
        }

    def save(self, path: str | os.PathLike) -> Path:
        """Write atomically (temporary file, then rename) so a crash keeps the old file."""
        return write_atomic(path, self.to_dict(), default_flow_style=None, width=200)

    @classmethod
    def from_dict(cls, data: Any, source: str = '<dict>') -> NoiseMatrices:
        if not isinstance(data, dict):
            raise NoiseMatrixError(f'{source}: expected a mapping, got {type(data).__name__}')
        if data.get('format') != FORMAT:
            raise NoiseMatrixError(f'{source}: not a noise-matrix file (format {brief(data.get("format"))}, '
                                   f'expected {FORMAT!r})')
        missing = [k for k in ('states', 'sensors', 'Q', 'R', 'S') if k not in data]
        if missing:
            raise NoiseMatrixError(f'{source}: missing key(s) {", ".join(missing)}')
        for key in ('states', 'sensors'):
            v = data[key]
            if (not isinstance(v, list) or len(v) > MAX_NAMES
                    or not all(isinstance(x, str) and 0 < len(x) <= MAX_NAME_LENGTH for x in v)):
                raise NoiseMatrixError(f'{source}: {key}: expected a list of at most {MAX_NAMES} names, got '
                                       f'{brief(v)}')
        T = data.get('T', 0.02)
        if isinstance(T, bool) or not isinstance(T, (int, float)):
            raise NoiseMatrixError(f'{source}: T: expected a number, got {brief(T)}')
        for key in ('kind', 'propagation'):
            if data.get(key) is not None and (not isinstance(data[key], str) or len(data[key]) > MAX_NAME_LENGTH):
                raise NoiseMatrixError(f'{source}: {key}: expected a name, got {brief(data[key])}')
        if data.get('meta') is not None and not isinstance(data['meta'], dict):
            raise NoiseMatrixError(f'{source}: meta: expected a mapping, got {type(data["meta"]).__name__}')
        try:
            return cls(data['states'], data['sensors'], np.array(data['Q'], dtype=float),
                       np.array(data['R'], dtype=float), np.array(data['S'], dtype=float),
                       float(T), str(data.get('kind', 'identified')), dict(data.get('meta') or {}),
                       None if data.get('propagation') is None else str(data['propagation']))
        except NoiseMatrixError as exc:
            raise NoiseMatrixError(f'{source}: {exc}') from None
        except OverflowError:
            raise NoiseMatrixError(f'{source}: malformed matrix (a number beyond the float range)') from None
        except (TypeError, ValueError) as exc:
            raise NoiseMatrixError(f'{source}: malformed matrix ({" ".join(str(exc).split())[:200]})') from None

    @classmethod
    def load(cls, path: str | os.PathLike) -> NoiseMatrices:
        return cls.from_dict(read_yaml(path, 'noise-matrix file', NoiseMatrixError), str(path))


def _plain(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    return obj

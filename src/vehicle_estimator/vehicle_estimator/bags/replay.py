"""Offline replay: a bag through the EKF as fast as the CPU allows, driven only by message times.

Outputs in the ``out`` folder:

* ``estimates/``: rosbag2 folder (MCAP) with every estimator output topic of the EKF node,
  built by ``interface.estimate_message_columns`` (row k is ``interface.estimate_messages`` of
  step k: ``/estimator/state``, ``/estimator/parameters``,
  ``/estimator/tyre_loads``, ``/estimator/innovations``), stamped with the step times; with
  ``smooth`` also the smoothed state and parameters (``interface.SMOOTHED_TYPES``), written as
  the smoother releases them (later than the forward ones, each topic in time order);
* ``estimates.csv``: one row per step (states, standard deviations, parameters, tyre loads,
  innovations, inputs, and ground truth where the bag has it);
* ``estimates.parquet`` (``parquet=True``, ``replay --format parquet``): the same rows, typed
  (:mod:`.parquet`);
* ``summary.yaml``: what was read, the timing rules applied (counts of dropped, skipped,
  decimated messages; segments), RMS errors against ground truth, warnings, timings;
* ``states.png``, ``parameters.png``, ``tyre_loads.png``, ``innovations.png`` (2-sigma bands).

The bag is streamed (read, decoded, put on the timeline, filtered and written in batches, see
:mod:`.stream`), so memory does not grow with the length of the log.

Nothing depends on the wall clock, so the same bag, configuration and mapping give
bit-identical ``estimates/`` and ``estimates.csv`` (``summary.yaml`` records timings, too).
A bag that ends early or is damaged is replayed up to the damage: the outputs are complete and
valid for that part, and the error is reported in ``read_error`` (the CLI exits with status 3).

The outputs are all or nothing: written to a staging folder inside ``out`` and moved into place
when complete, the old ones (``overwrite``) replaced only then. An error, a signal or a kill
leaves the previous outputs as they were.
"""
from __future__ import annotations

import math
import os
import shutil
import tempfile
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from .. import config as cfgmod
from .. import interface as itf
from .. import signals
from ..config import EstimatorConfig
from ..estimator import Estimator, sideslip
from ..filters import NoiseMatrices
from ..filters.consistency import VERDICTS, clipped_nis
from ..filters.linear_kf import SpeedScheduledFilter
from ..filters.plausibility import GuardCounters
from ..model import PARAM_NAMES, STATE_NAMES, BodyPoint, ObserverSystem
from . import mapping as mp
from ._csv import format_rows
from .bagfile import OutputBag, open_bag
from .cdr import BatchEncoder
from .errors import BagDataError, BagError, BagReadError
from .extract import ChannelPlan, channel_rule, plan_channels
from .plots import PLOT_FILES, plot_all
from .smooth import SUFFIX as SMOOTH
from .smooth import Smoothed, SmoothStage
from .stream import StreamTimeline, block_inputs
from .typestores import estimator_typestore

OUTPUT_TOPICS = (itf.TOPIC_STATE, itf.TOPIC_PARAMETERS, itf.TOPIC_TYRE_LOADS, itf.TOPIC_INNOVATIONS)
SMOOTHED_TOPICS = tuple(itf.SMOOTHED_TYPES)      # with smooth (the order of smoothed_message_columns)
BLOCK = 2000          # steps run through the filter, serialised and written at a time (at most)
STATE_KEYS = ('u', 'v', 'p', 'r', 'roll', 'sideslip', 'sideslip_ref', 'sideslip_cog')
#: the estimate column a truth channel is compared with, where the names differ: the truth's
#: ``sideslip`` is at the reference point (mapping.TRUTH_QUANTITIES)
TRUTH_ESTIMATE = {'sideslip': 'sideslip_ref'}
#: the estimate's sideslip at the point where the truth's was measured (a mapping's
#: ``truth.sideslip.position``: an optical sensor's), the column it is then compared with
AT_TRUTH = 'sideslip_at_truth'
#: m/s: below it the car stands. A sideslip is compared with the truth's only where it moves (the
#: truth's u, else the estimate's): at standstill atan2(v, u) is a reference's noise, up to 180
#: deg. The NIS is summed only where it moves (the estimate's u): at standstill the model is
#: right and its NIS below its dof, which says nothing of a design for driving (a minute of it
#: made a log-only design trust its sensors more, and its sideslip error 1.5x, docs/accuracy.md)
MOVING_SPEED = 1.0
#: the columns of the linear baseline (``replay(baseline='linear')``), ``linear_<name>``; its
#: ``sideslip`` is at the reference point, as the truth's
BASELINE_KEYS = ('v', 'p', 'r', 'roll', 'sideslip', 'sideslip_cog')
BASELINES = ('linear',)
WHEELS = ('front_left', 'front_right', 'rear_left', 'rear_right')


@dataclass
class ReplayResult:
    out: Path
    summary: dict[str, Any]
    table: dict[str, np.ndarray]
    read_error: BagReadError | None = None
    paths: dict[str, Path] = field(default_factory=dict)

    @property
    def steps(self) -> int:
        return int(self.summary['steps']['estimated'])


def configure(config: EstimatorConfig, mapping: mp.BagMapping) -> EstimatorConfig:
    """The configuration with the sensor positions of the mapping applied, once its w is known
    to be read from the configured driven axle's wheels (and its w_free from the other's)."""
    axle = mapping.w.axle
    free = None if mapping.w_free is None else mapping.w_free.axle
    if free == config.model.driven_axle:
        raise mp.MappingError(f"{mapping.source}: w_free reads the {free} wheels, which {config.source} drives "
                              f"(model.driven_axle): w_free is the other axle's")
    if axle not in (None, config.model.driven_axle):
        given = 'driven_axle' in (config.raw.get('model') or {})
        raise mp.MappingError(f"{mapping.source}: w reads the {axle} wheels, but {config.source} drives the "
                              f"{config.model.driven_axle} axle (model.driven_axle{'' if given else ', front where not set'}"
                              f"): w is the driven wheels' speed; map {' and '.join(mp.AXLE_WHEELS[config.model.driven_axle])} "
                              f"or set model.driven_axle: {axle}")
    if not mapping.positions:
        return config
    raw = dict(config.raw)
    sec = raw.get('sensors')
    names = config.sensors.names
    entries: dict[str, Any] = {}
    for s in config.sensors.sensors:
        entries[s.name] = {'kind': s.kind, 'axle': s.axle, 'x': s.x, 'y': s.y, 'z': s.z}
    if isinstance(sec, dict):
        for k, v in sec.items():
            if isinstance(v, dict) and k in entries:
                entries[k].update(v)
    for name, pos in mapping.positions.items():
        if name in entries:
            entries[name].update(pos)
    raw['sensors'] = {n: entries[n] for n in names}
    if config.noise_file is not None:
        raw['noise'] = {'file': str(config.noise_file)}
    return cfgmod.from_dict(raw, f'{config.source} + {mapping.source} (sensor positions)')


def _gate(config: EstimatorConfig, noise: NoiseMatrices | None) -> float:
    """The per-sensor NIS gate the filter applies (as the EKF node reports it)."""
    est = Estimator(config, noise)
    threshold = getattr(est.ekf, 'gate_threshold', None)
    if threshold is not None:
        return float(threshold)
    p = config.filter.gate_probability
    if p is None:
        return math.inf
    from scipy.stats import chi2
    return float(chi2.ppf(p, 1))


class _Table:
    """Per-step rows of numbers, built column-wise per block of steps: appended to the CSV,
    folded into the RMS sums and kept for the caller (every row with ``keep``, else only the
    rows plotted: every k-th step, at most ``MAX_POINTS`` rows, k doubling as the log grows), so
    memory does not grow with the log. The CSV is written with the candidate ground-truth
    columns; those that turn out empty at the end (a truth topic without messages, a true
    parameter never given) are dropped then, rewriting the file (rare)."""

    def __init__(self, sensors: tuple[str, ...], params: tuple[str, ...], truth_names: list[str],
                 param_truth: list[str], csv_path: Path | None, keep: bool, max_points: int,
                 baseline: bool = False, parquet_path: Path | None = None, smooth: bool = False,
                 at_truth: bool = False) -> None:
        self.sensors = sensors
        self.params = params
        #: the estimates' state columns; with ``at_truth`` the sideslip at the truth's point too
        self.state_keys = STATE_KEYS + ((AT_TRUTH,) if at_truth else ())
        compared = {'sideslip': AT_TRUTH, 'linear_sideslip': f'linear_{AT_TRUTH}'} if at_truth else TRUTH_ESTIMATE
        cols = ['t', 'stamp_ns', 'segment', 'steer', 'w', 'w_free']
        cols += [f'y_{s}' for s in sensors]
        cols += list(self.state_keys) + [f'{k}_std' for k in self.state_keys]
        cols += list(params) + [f'{p}_std' for p in params]
        cols += [f'fz_{w}' for w in WHEELS] + [f'fz_{w}_std' for w in WHEELS]
        cols += [f'innov_{s}' for s in sensors] + [f'innov_{s}_std' for s in sensors]
        cols += [f'accepted_{s}' for s in sensors] + ['nis', 'dof', 'reset', 'verdict']
        self.baseline_keys = (BASELINE_KEYS + ((AT_TRUTH,) if at_truth else ())) if baseline else ()
        self.baseline = [f'linear_{k}' for k in self.baseline_keys]
        cols += self.baseline
        smoothed = [f'{k}{SMOOTH}' for k in (*self.state_keys, *params)] if smooth else []
        self.smooth = smoothed + [f'{k}_std' for k in smoothed]
        cols += self.smooth
        self.n_base = len(cols)
        cols += [f'true_{n}' for n in truth_names] + [f'true_{p}' for p in param_truth]
        self.columns = cols
        index = {c: i for i, c in enumerate(cols)}
        pairs = [k for k in STATE_KEYS if k in truth_names] + [f'fz_{w}' for w in WHEELS if f'fz_{w}' in truth_names]
        pairs += list(param_truth)
        #: truth channel -> the estimate column it is compared with, where their names differ
        self.compared = compared
        if self.baseline:
            pairs += [f'linear_{k}' for k in BASELINE_KEYS if k in truth_names]
        self.pairs = [(c, index[compared.get(c, c)], index[f'true_{c.removeprefix("linear_")}']) for c in pairs]
        smoothed_truth = ([k for k in STATE_KEYS if k in truth_names] + list(param_truth)) if smooth else []
        self.pairs += [(f'{c}{SMOOTH}', index[f'{compared.get(c, c)}{SMOOTH}'], index[f'true_{c}'])
                       for c in smoothed_truth]
        pairs += [f'{c}{SMOOTH}' for c in smoothed_truth]
        self.sq = dict.fromkeys(pairs, 0.0)
        self.n = dict.fromkeys(pairs, 0)
        # a sideslip is compared only where the vehicle moves (the truth's u, else the estimate's)
        self.slow = dict.fromkeys((c for c in pairs if 'sideslip' in c), 0)
        self.speed_cols = (index['true_u'] if 'u' in truth_names else index['u'], index['u'])
        self.nis_sum, self.dof_sum, self.nis_steps = 0.0, 0, 0     # over the steps with a correction
        self.clipped = np.zeros(2)           # consistency.clipped_nis: the sum and its expectation
        self.standing_steps = 0              # steps with a correction, at standstill (MOVING_SPEED)
        self.finite = np.zeros(len(sensors), np.int64)               # steps with a finite reading, per sensor
        # per sensor over the steps that used it: the innovations and their ratio to the predicted 1 sigma
        self.innov_sum, self.z_sum = np.zeros(len(sensors)), np.zeros(len(sensors))
        self.innov_n = np.zeros(len(sensors), np.int64)
        self.last_params: dict[str, float] = {}
        self.last_std: dict[str, float] = {}
        ints = {'stamp_ns', 'segment', 'dof', 'reset', 'verdict'} | {c for c in cols if c.startswith('accepted_')}
        self.fmts = ['%d' if c in ints else '%.10g' for c in cols]
        self.fmt = ','.join(self.fmts) + '\n'
        self.kept: list[np.ndarray] = []
        self.kept_idx: list[np.ndarray] = []
        self.n_kept = 0
        self.keep = keep
        self.max_points = max(1, max_points)
        self.stride = 1
        self.count = 0
        self.t0_ns: int | None = None
        self.csv_path = csv_path
        self.csv_tmp = None
        self.fh = None
        if csv_path is not None:
            self.csv_tmp = csv_path.with_suffix('.csv.tmp')
            self.fh = open(self.csv_tmp, 'wb')   # noqa: SIM115 - closed in close()
            self.fh.write((','.join(cols) + '\n').encode())
        self.is_int = np.array([f == '%d' for f in self.fmts])
        self.parquet = None
        if parquet_path is not None:
            from .parquet import ParquetTable
            self.parquet = ParquetTable(parquet_path, cols)
        self.seconds_csv = 0.0
        self.dropped: list[str] = []

    def add(self, blk: Any, stamps: np.ndarray, seg: int, steer: np.ndarray, w: np.ndarray, w_free: np.ndarray,
            Y: np.ndarray, truth: np.ndarray | None, base: dict[str, np.ndarray] | None = None,
            smooth: Smoothed | None = None) -> None:
        """A block of steps: its rows (``columns``), the running sums, the files, the plotted rows."""
        if not len(stamps):
            return
        if self.t0_ns is None:
            self.t0_ns = int(stamps[0])
        arr = self._rows(blk, stamps, seg, steer, np.column_stack([w, w_free]), Y, truth, base, smooth)
        self._accumulate(arr, blk, Y)
        self._write(arr, stamps)
        self._keep(arr)

    def _rows(self, blk: Any, stamps: np.ndarray, seg: int, steer: np.ndarray, wheels: np.ndarray, Y: np.ndarray,
              truth: np.ndarray | None, base: dict[str, np.ndarray] | None,
              smooth: Smoothed | None) -> np.ndarray:
        K, m = len(stamps), len(self.sensors)
        arr = np.empty((K, len(self.columns)))
        # seconds since the first step: '%.10g' keeps microseconds for hours of log, where the
        # absolute epoch time (stamp_ns holds it exactly) would print to the second
        arr[:, 0] = (np.asarray(stamps, dtype=np.int64) - self.t0_ns) / 1e9
        arr[:, 1] = stamps
        arr[:, 2] = seg
        arr[:, 3] = steer
        arr[:, 4:6] = wheels            # (K, 2): w, w_free
        c = 6
        arr[:, c:c + m] = Y
        c += m
        for block in ([blk.states[k] for k in self.state_keys], [blk.state_std[k] for k in self.state_keys],
                      [blk.parameters[p] for p in self.params], [blk.parameter_std[p] for p in self.params]):
            for col in block:
                arr[:, c] = col
                c += 1
        arr[:, c:c + 4] = blk.Fz
        arr[:, c + 4:c + 8] = blk.Fz_std
        c += 8
        arr[:, c:c + m] = np.asarray(blk.measured) - np.asarray(blk.predicted)
        arr[:, c + m:c + 2 * m] = blk.innovation_std
        arr[:, c + 2 * m:c + 3 * m] = blk.used
        c += 3 * m
        arr[:, c] = blk.nis
        arr[:, c + 1] = blk.dof
        reset = np.zeros(K)
        for k, why in blk.events:
            if why:
                reset[k] = 1
        arr[:, c + 2] = reset
        arr[:, c + 3] = blk.consistency          # the monitor's verdict: consistency.VERDICTS' index
        for j, k in enumerate(self.baseline_keys):
            arr[:, c + 4 + j] = base[k]
        smoothed = smooth.columns() if self.smooth else {}
        for j, k in enumerate(self.smooth, start=c + 4 + len(self.baseline)):
            arr[:, j] = smoothed[k]
        if truth is not None:
            arr[:, self.n_base:] = truth
        return arr

    def _accumulate(self, arr: np.ndarray, blk: Any, Y: np.ndarray) -> None:
        """The summary's running sums: finite readings, NIS and dof, squared errors against truth."""
        self.finite += np.isfinite(np.asarray(Y, dtype=float).reshape(len(arr), len(self.sensors))).sum(axis=0)
        self.last_params.update({p: float(blk.parameters[p][-1]) for p in self.params})
        self.last_std.update({p: float(blk.parameter_std[p][-1]) for p in self.params})
        truth_u, est_u = (arr[:, i] for i in self.speed_cols)
        dof = np.where(np.abs(est_u) >= MOVING_SPEED, np.asarray(blk.dof), 0)
        corrected = dof > 0
        self.standing_steps += int(np.count_nonzero(np.asarray(blk.dof)) - corrected.sum())
        self.nis_sum += float(np.sum(np.asarray(blk.nis)[corrected]))
        self.dof_sum += int(np.sum(dof))
        self.nis_steps += int(corrected.sum())
        self.clipped += clipped_nis(blk.nis, dof)
        innov = np.asarray(blk.measured, dtype=float) - np.asarray(blk.predicted, dtype=float)
        std = np.asarray(blk.innovation_std, dtype=float)
        used = (np.asarray(blk.used) != 0) & np.isfinite(innov) & (std > 0)
        self.innov_sum += np.where(used, innov, 0.0).sum(axis=0)
        self.z_sum += np.where(used, innov / np.where(used, std, 1.0), 0.0).sum(axis=0)
        self.innov_n += used.sum(axis=0)
        moving = np.abs(np.where(np.isfinite(truth_u), truth_u, est_u)) >= MOVING_SPEED
        for name, i, j in self.pairs:
            d = arr[:, i] - arr[:, j]
            ok = np.isfinite(d)
            if name in self.slow:
                self.slow[name] += int((ok & ~moving).sum())
                ok &= moving
            self.sq[name] += float(np.sum(d[ok] ** 2))
            self.n[name] += int(ok.sum())

    def _write(self, arr: np.ndarray, stamps: np.ndarray) -> None:
        t = time.perf_counter()
        if self.fh is not None:
            self.fh.write(_csv_lines(arr, self.is_int, self.fmt, stamps))
        if self.parquet is not None:
            self.parquet.write(arr, stamps)
        self.seconds_csv += time.perf_counter() - t

    def _keep(self, arr: np.ndarray) -> None:
        """The rows kept for the plots: all, or every ``stride``-th, thinned to ``max_points``."""
        K = len(arr)
        idx = np.arange(self.count, self.count + K)
        self.count += K
        if self.keep:
            self.kept.append(arr)
            return
        sel = idx % self.stride == 0
        self.kept.append(arr[sel])
        self.kept_idx.append(idx[sel])
        self.n_kept += int(sel.sum())
        while self.n_kept > 2 * self.max_points:
            self._thin(2)

    def _thin(self, factor: int) -> None:
        self.stride *= factor
        arr, idx = np.vstack(self.kept), np.concatenate(self.kept_idx)
        sel = idx % self.stride == 0
        self.kept, self.kept_idx = [arr[sel]], [idx[sel]]
        self.n_kept = int(sel.sum())

    def close(self, drop: list[str]) -> Path | None:
        """Finish the CSV (and the Parquet file) without the (all-NaN) columns ``drop``."""
        self.dropped = list(drop)
        if self.parquet is not None:
            t = time.perf_counter()
            self.parquet.close(drop)
            self.seconds_csv += time.perf_counter() - t
        if self.fh is not None:
            self.fh.close()
            self.fh = None
            if drop:
                t = time.perf_counter()
                _drop_columns(self.csv_tmp, [self.columns.index(c) for c in drop])
                self.seconds_csv += time.perf_counter() - t
            os.replace(self.csv_tmp, self.csv_path)
            return self.csv_path
        return None

    def abort(self) -> None:
        if self.parquet is not None:
            self.parquet.abort()
        if self.fh is not None:
            self.fh.close()
            self.fh = None
        if self.csv_tmp is not None and self.csv_tmp.exists():
            self.csv_tmp.unlink()

    def table(self) -> dict[str, np.ndarray]:
        if not self.keep and self.n_kept > self.max_points:
            self._thin(-(-self.n_kept // self.max_points))
        arr = np.vstack(self.kept) if self.kept else np.zeros((0, len(self.columns)))
        return {c: arr[:, i] for i, c in enumerate(self.columns) if c not in self.dropped}

    def missing(self) -> dict[str, float]:
        """The share of the steps without a finite reading, per sensor."""
        return {s: float(1.0 - n / self.count) if self.count else 0.0 for s, n in zip(self.sensors, self.finite)}

    def final_parameters(self, config: EstimatorConfig) -> dict[str, tuple[float, float, float]]:
        """(value at the last step, lower, upper bound) of each adapted parameter."""
        bounds = {a.name: (a.lower, a.upper) for a in config.adapted}
        return {p: (float(v), *bounds[p]) for p, v in self.last_params.items() if p in bounds}

    def consistency(self) -> dict[str, Any]:
        """The mean NIS over the corrected steps while the car moves (``MOVING_SPEED``) against its
        95 % chi-square band (a filter whose Q, R fit the log has its mean NIS inside)."""
        n = self.nis_steps
        if not n:
            return {'steps': 0, 'steps_standing': self.standing_steps}
        from scipy.stats import chi2
        lo, hi = (float(chi2.ppf(q, self.dof_sum)) / n for q in (0.025, 0.975))
        mean = self.nis_sum / n
        return {'steps': n, 'steps_standing': self.standing_steps, 'mean_nis': mean, 'mean_dof': self.dof_sum / n,
                'band_95': [lo, hi],
                'inside_band': bool(lo <= mean <= hi), 'clipped_nis_ratio': float(self.clipped[0] / self.clipped[1]),
                'innovation_means': self.innovation_means()}

    def innovation_means(self) -> dict[str, dict[str, float]]:
        """Per sensor, the mean innovation (the sensor's unit) and its mean ratio to the predicted
        1 sigma: a consistent filter's are white, zero-mean, so a mean far from 0 is an offset the
        model does not have (a sensor bias, a mounting tilt, a road's crossfall)."""
        return {s: {'mean': float(self.innov_sum[j] / n), 'normalised': float(self.z_sum[j] / n), 'steps': int(n)}
                for j, (s, n) in enumerate(zip(self.sensors, self.innov_n)) if n}

    def rms(self) -> dict[str, Any]:
        """Per truth channel (``linear_`` the baseline's, ``_smooth`` the smoother's): the RMS error,
        its samples and the estimate column it compares with."""
        gone = {c[len('true_'):] for c in self.dropped}
        compared = {name: self.columns[i] for name, i, _ in self.pairs}
        out = {c: {'rms': float(np.sqrt(self.sq[c] / self.n[c])), 'samples': int(self.n[c]), 'estimate': compared[c]}
               for c in self.sq if self.n[c] and c not in gone}
        for c in out.keys() & self.slow.keys():
            out[c]['left_out_below_min_speed'] = self.slow[c]
        return out


#: the share of the steps the filter may be suspect, and the share of a channel's readings that
#: may be missing, before a replay warns
SUSPECT_SHARE = 0.05
MISSING_SHARE = 0.5


def _health(estimators: list[Estimator], table: _Table, config: EstimatorConfig) -> dict[str, Any]:
    """The filter's health over the replay (every segment's estimator): the consistency
    monitor's verdicts and recoveries, the inputs rejected and readings frozen, the readings
    missing per channel, parameters that ended at a bound; ``warnings`` for what is degraded."""
    warnings: list[str] = []
    samples = dict.fromkeys(VERDICTS, 0)
    recoveries, guard, events = 0, GuardCounters(), []
    for est in estimators:
        s = est.monitor.summary()
        for k, n in s['samples'].items():
            samples[k] += n
        recoveries += s['recoveries']
        events += s['events']
        for k in vars(guard):
            setattr(guard, k, getattr(guard, k) + getattr(est.guard.counters, k))
    steps = max(sum(samples.values()), 1)
    if recoveries:
        warnings.append(f'the filter diverged {recoveries} time(s) and was re-initialised from the measurements '
                        f'(summary.yaml filter_events): its estimates before each are not to be trusted')
    if samples['suspect'] > SUSPECT_SHARE * steps:
        warnings.append(f'the filter was suspect for {100 * samples["suspect"] / steps:.0f} % of the steps (NIS beyond '
                        f'its 99.9 % bound over 2 s, or a physically impossible state)')
    c = table.consistency()
    if c.get('steps') and not c['inside_band']:
        warnings.append(f'mean NIS {c["mean_nis"]:.3g} for {c["mean_dof"]:.2f} degrees of freedom is outside its 95 % band '
                        f'[{c["band_95"][0]:.3g}, {c["band_95"][1]:.3g}]: the noise matrices do not fit this log '
                        f'({"larger" if c["mean_nis"] > c["band_95"][1] else "smaller"} innovations than expected)')
    lim = config.input_limits
    for n, what in ((guard.steer_rejected, f'steer reading(s) beyond {lim.steer} rad rejected'),
                    (guard.w_rejected, f'wheel-speed reading(s) changing faster than {lim.wheel_accel} mu g rejected'),
                    (guard.w_free_rejected, f'free-axle wheel-speed reading(s) beyond {lim.speed} m/s taken as not '
                                            f'given (its braking slip inferred there)'),
                    (guard.readings_frozen, f'sensor reading(s) repeated for {lim.frozen_after} s or more, taken as '
                                            f'missing')):
        if n:
            warnings.append(f'{n} {what}')
    missing = table.missing()
    for s, share in missing.items():
        if share >= 1.0:
            warnings.append(f'sensor {s}: no finite reading at any step')
        elif share > MISSING_SHARE:
            warnings.append(f'sensor {s}: {100 * share:.0f} % of the steps without a finite reading')
    adaptation = _adaptation(estimators)
    for name, a in adaptation.items():
        if a['bound_hits']:
            warnings.append(f'parameter {name} reached a bound {a["bound_hits"]} time(s): set back to its last settled '
                            f'value and held each time (summary.yaml consistency.adaptation)')
    for name, (value, lo, hi) in table.final_parameters(config).items():
        for bound, side in ((lo, 'lower'), (hi, 'upper')):
            if math.isfinite(bound) and abs(value - bound) <= 1e-3 * max(abs(bound), hi - lo if math.isfinite(hi - lo) else 1.0):
                warnings.append(f'parameter {name} ended at its {side} bound {bound:g}: the data pushed it beyond')
    noise = _adaptive_noise(estimators)
    for name in noise.get('at_bound_share', {}):
        warnings.append(f'the adapted noise of {name} reached its floor or ceiling (summary.yaml consistency.'
                        f'adaptive_noise): the configured matrix is far off for it, or the sensor is faulty')
    return {'verdicts': samples, 'recoveries': recoveries, 'monitor_events': events[-20:],
            **({'adaptive_noise': noise} if noise else {}),
            'inputs_rejected': {'steer': guard.steer_rejected, 'w': guard.w_rejected, 'w_free': guard.w_free_rejected},
            'readings_frozen': guard.readings_frozen, 'missing_share': missing, 'adaptation': adaptation,
            'warnings': warnings}


def _adaptive_noise(estimators: list[Estimator]) -> dict[str, Any]:
    """The last segment's adapted noise (``noise.adaptive``; filters/adaptive_noise.py), {} without."""
    adapters = [e.adapter for e in estimators if e.adapter is not None]
    return adapters[-1].summary() if adapters else {}


def _adaptation(estimators: list[Estimator]) -> dict[str, dict[str, Any]]:
    """Per adapted parameter over every segment: the share of the gate's windows with its walk
    held, its bound hits (filters/adaptation.py)."""
    gates = [e.gate for e in estimators if e.gate is not None]
    if not gates:
        return {}
    windows = max(sum(g.windows for g in gates), 1)
    return {n: {'walk_held_share': round(sum(int(g.walk_held_windows[i]) for g in gates) / windows, 4),
                'bound_hits': sum(int(g.bound_hits[i]) for g in gates)} for i, n in enumerate(gates[0].names)}


def _topic_warnings(counts: dict[str, int], tl: StreamTimeline) -> list[str]:
    """A mapped topic without messages, or most of whose stamps were dropped (equal, out of
    order, going back); wheels of the driven axle that disagree (``interface.wheels_disagree``)."""
    out = []
    for t, n in sorted(counts.items()):
        st = tl.order_stats.get(t)
        dropped = (st.duplicates + st.out_of_order) if st else 0
        if not n:
            out.append(f'{t}: no messages in the bag')
        elif dropped > MISSING_SHARE * n:
            out.append(f'{t}: {dropped} of its {n} messages dropped for their stamps (equal to or before the '
                       f'previous one): check the stamps (time.source in the mapping)')
    split = sum(s.wheels_disagree for s in tl.segments)
    if split:
        out.append(f'the driven wheels\' speeds disagreed by more than max({itf.WHEELS_DISAGREE_SPEED:g} m/s, '
                   f'{100 * itf.WHEELS_DISAGREE_FRACTION:.0f} %) at {split} step(s) (a locked or spinning wheel): w, '
                   f'their mean, is not the axle\'s speed there, and the model\'s longitudinal slip is wrong')
    return out


def _baseline(config: EstimatorConfig, noise: NoiseMatrices) -> SpeedScheduledFilter:
    """The linear baseline for ``config``, with the EKF's noise for its states."""
    system = ObserverSystem(config.sensors, (), config.eta, config.model)
    return SpeedScheduledFilter(system, noise.select(STATE_NAMES, config.sensors.names), config.filter.T)


def _baseline_block(filt: SpeedScheduledFilter, config: EstimatorConfig, Y: np.ndarray, steer: np.ndarray,
                    w: np.ndarray, truth_point: BodyPoint | None = None) -> dict[str, np.ndarray]:
    """``filt`` over a block: v, p, r, roll and the sideslip at the reference point, at the CoG
    and at ``truth_point`` if given (with the configured geometry, and the wheel speed as the
    forward speed)."""
    z = np.array([filt.step(Y[k], float(steer[k]), float(w[k]))[0] for k in range(len(w))]).reshape(-1, 4)
    r, v, p, roll = z.T
    e = [np.full(len(w), float(config.eta[PARAM_NAMES.index(n)])) for n in ('b', 'c', 'h', 'hf', 'hr')]
    points = {'sideslip': BodyPoint(), 'sideslip_cog': BodyPoint(z=float(e[2][0]))}
    points |= {AT_TRUTH: truth_point} if truth_point is not None else {}
    chi = np.column_stack([np.asarray(w, dtype=float), v, p, r])          # u, v, p, r as the filter's states
    P = np.zeros((len(w), 4, 4))
    return {'v': v, 'p': p, 'r': r, 'roll': roll,
            **{k: sideslip(chi, P, *pt.from_O(*e), config.model.u_min)[0] for k, pt in points.items()}}


def _csv_lines(arr: np.ndarray, is_int: np.ndarray, fmt: str, stamps: np.ndarray) -> bytes:
    """CSV lines of a block: ``fmt % row`` per row (``%d`` / ``%.10g``; column 1, stamp_ns, printed
    from the exact int64 stamps, which float64 rounds for epoch times), compiled where it can be
    (the same bytes, see ``_csv``), else by Python."""
    out = format_rows(arr, is_int, 1, stamps)
    if out is not None:
        return out
    rows = arr.tolist()
    for r, s in zip(rows, np.asarray(stamps).tolist()):
        r[1] = s
    return ''.join([fmt % tuple(r) for r in rows]).encode()


def _drop_columns(path: Path, drop: list[int]) -> None:
    """Rewrite a CSV file without the columns ``drop`` (line by line: flat memory)."""
    gone = set(drop)
    tmp = path.with_suffix('.drop.tmp')
    with open(path) as src, open(tmp, 'w') as dst:
        for line in src:
            f = line.rstrip('\n').split(',')
            dst.write(','.join(x for i, x in enumerate(f) if i not in gone) + '\n')
    os.replace(tmp, path)


class _Outputs:
    """Encodes and writes the four output topics of blocks of estimates (and the smoothed ones),
    column-wise; ``types``: topic -> message type."""

    def __init__(self, outbag: OutputBag, store: Any, types: dict[str, str], bounds: dict[str, tuple[float, float]],
                 gate: float) -> None:
        self.outbag = outbag
        self.store = store
        self.types = types
        self.bounds = bounds
        self.gate = gate
        self.encoders: dict[str, tuple[tuple, BatchEncoder]] = {}
        self.seconds_build = 0.0
        self.seconds_write = 0.0

    def write(self, blk: Any, stamps: np.ndarray) -> None:
        if not len(stamps):
            return
        t0 = time.perf_counter()
        cols = itf.estimate_message_columns(blk, stamps, self.bounds, self.gate)
        self.seconds_build += time.perf_counter() - t0
        self._encode_write(OUTPUT_TOPICS, cols, stamps)

    def write_smoothed(self, blk: Any, smoothed: Smoothed, stamps: np.ndarray) -> None:
        """The smoothed state and parameters of a block's steps (``interface.smoothed_message_columns``)."""
        if not len(stamps):
            return
        t0 = time.perf_counter()
        cols = itf.smoothed_message_columns(blk, smoothed, stamps, self.bounds)
        self.seconds_build += time.perf_counter() - t0
        self._encode_write(SMOOTHED_TOPICS, cols, stamps)

    def _encode_write(self, topics: tuple[str, ...], cols: dict[str, dict], stamps: np.ndarray) -> None:
        t0 = time.perf_counter()
        rows = []
        for t in topics:
            sig = _layout_key(cols[t])
            have = self.encoders.get(t)
            if have is None or have[0] != sig:
                have = self.encoders[t] = (sig, BatchEncoder.for_columns(self.store, self.types[t], cols[t]))
            rows.append(have[1].encode_columns(cols[t], len(stamps)))
        self.outbag.write_rows(topics, np.asarray(stamps, dtype=np.int64), rows)
        self.seconds_write += time.perf_counter() - t0


def _layout_key(v: Any) -> Any:
    """What fixes a column-wise message's byte layout: its strings and sequence lengths."""
    if isinstance(v, dict):
        return tuple((k, _layout_key(x)) for k, x in v.items())
    if isinstance(v, (list, tuple)):
        return (len(v), *(_layout_key(x) for x in v))
    if isinstance(v, str):
        return v
    if isinstance(v, np.ndarray) and v.ndim > 1:
        return v.shape[1:]
    return None


def replay(bag_path: str | os.PathLike, config: EstimatorConfig | dict | str | os.PathLike, out: str | os.PathLike,
           mapping: mp.BagMapping | str | os.PathLike | None = None, noise: NoiseMatrices | str | None = None,
           csv: bool = True, plots: bool = True, overwrite: bool = False, keep_table: bool = True,
           progress: Callable[[str], None] | None = None, batch_messages: int = 20000,
           block_steps: int = BLOCK, baseline: str | None = None, parquet: bool = False,
           smooth: float | None = None) -> ReplayResult:
    """Replay ``bag_path`` through the EKF configured by ``config``; outputs under ``out``.

    The bag is streamed: read and decoded in batches of about ``batch_messages`` messages, the
    steps released by the timeline as soon as they are final, run through the filter and
    written in blocks of at most ``block_steps`` steps, so memory does not grow with the log
    (the outputs do not depend on either size). ``keep_table``: the result's ``table`` holds
    every step (memory grows with the log); False keeps only the rows plotted (at most
    ``plots.MAX_POINTS``), for long logs. ``baseline='linear'``: the linear speed-scheduled
    Kalman filter (``filters.linear_kf.SpeedScheduledFilter``) on the same timeline, with the
    EKF's noise for its states; its estimates and RMS errors beside the EKF's (``linear_*``).
    ``parquet``: the per-step table also as ``estimates.parquet``, typed (:mod:`.parquet`).
    ``smooth`` (a lag, s): the RTS smoother over the filter's pass (``bags/smooth.py``), its
    estimates and RMS errors beside the filter's (``*_smooth``, ``*_smooth_std``; in the
    estimates bag ``interface.SMOOTHED_TYPES``)."""
    if baseline not in (None, *BASELINES):
        raise BagError(f'baseline {baseline!r}: valid choices: {", ".join(BASELINES)}')
    if smooth is not None and not (math.isfinite(smooth) and smooth > 0):
        raise BagError(f'smoother lag {smooth!r} s: must be a positive number of seconds')
    t_start = time.perf_counter()
    say = progress or (lambda _msg: None)
    if isinstance(config, dict):
        config = cfgmod.from_dict(config, '<dict>')
    elif not isinstance(config, EstimatorConfig):
        config = cfgmod.load(config)
    if isinstance(noise, (str, os.PathLike)):
        noise = NoiseMatrices.load(noise)
    bag = open_bag(bag_path)
    topics = set(bag.topics)
    if mapping is None:
        bm = mp.default(topics, config.sensors.names, config.model.driven_axle)
    elif isinstance(mapping, mp.BagMapping):
        bm = mapping
    else:
        bm = mp.load(mapping)
    kinds = {s.name: s.kind for s in config.sensors.sensors}
    bm = bm.for_sensors(config.sensors.names, kinds)
    config = configure(config, bm)
    adapted = list(config.adapted_names)
    out = Path(out)
    plan = plan_channels(bag, bm, adapted, optional=('truth.', 'param.'))
    stage = _prepare_out(out, overwrite)
    try:
        opt = _RunOptions(csv, plots, keep_table, batch_messages, block_steps, baseline, parquet, smooth)
        summary, tab, read_error, paths = _replay_into(stage, bag_path, bag, config, bm, plan, noise, opt, say, t_start)
        signals.check()             # a signal a library swallowed: not made final
        _publish(stage, out)
    except BagError:
        raise
    except OSError as exc:                # a full disk, a folder made read-only meanwhile
        raise BagError(f'replay stopped: {exc.strerror or exc}{f" ({exc.filename})" if exc.filename else ""}; '
                       f'nothing written to {out}') from exc
    finally:
        shutil.rmtree(stage, ignore_errors=True)
    return ReplayResult(out, summary, tab, read_error, {k: out / p.relative_to(stage) for k, p in paths.items()})


@dataclass(frozen=True)
class _RunOptions:
    csv: bool
    plots: bool
    keep_table: bool
    batch_messages: int
    block_steps: int
    baseline: str | None
    parquet: bool = False
    smooth: float | None = None


def _replay_into(stage: Path, bag_path: str | os.PathLike, bag: Any, config: EstimatorConfig, bm: mp.BagMapping,
                 plan: ChannelPlan, noise: NoiseMatrices | None, opt: _RunOptions, say: Callable[[str], None],
                 t_start: float) -> tuple[dict[str, Any], dict[str, np.ndarray], BagReadError | None, dict[str, Path]]:
    """The replay with its outputs written under ``stage``: (summary, table, read error, paths)."""
    run = _Replay(stage, bag_path, bag, config, bm, plan, noise, opt)
    read, warnings = run.read()
    return run.finish(read, warnings, say, t_start)


class _Replay:
    """One replay, a pipeline: the bag read in batches (``read``), each batch decoded and fed to
    the timeline (``decode``), the released steps through the filter into the sinks: output bag,
    table and CSV (``run``); then the summary and plots (``finish``)."""

    def __init__(self, stage: Path, bag_path: str | os.PathLike, bag: Any, config: EstimatorConfig,
                 bm: mp.BagMapping, plan: ChannelPlan, noise: NoiseMatrices | None, opt: _RunOptions) -> None:
        from .plots import MAX_POINTS            # read at the call (tests lower it)
        self.stage, self.bag_path, self.bag, self.config, self.bm, self.plan = stage, bag_path, bag, config, bm, plan
        self.noise, self.opt = noise, opt
        self.chan_topic = {name: topic for topic, chans in plan.by_topic.items() for name in chans}
        info = bag.topics
        self.tl = StreamTimeline({name: (topic, channel_rule(name)) for name, topic in self.chan_topic.items()},
                                 plan.by_topic, bm.step_on, config.filter.T, config.input_timeout, bm.time_jump,
                                 expected={t: info[t].count for t in plan.by_topic}, interpolate=bm.interpolate)
        adapted = list(config.adapted_names)
        self.truth_names = [k for k in mp.TRUTH_QUANTITIES if f'truth.{k}' in self.chan_topic]
        #: where the truth's sideslip was measured, if not at O
        self.truth_point = bm.truth_positions.get('sideslip') if 'sideslip' in self.truth_names else None
        self.param_truth = [p for p in adapted if f'param.{p}' in self.chan_topic]
        self.truth_chans = [f'truth.{n}' for n in self.truth_names] + [f'param.{p}' for p in self.param_truth]
        self.sensor_chans = [f'sensor.{s}' for s in config.sensors.names]
        store = estimator_typestore()
        bounds = {a.name: (a.lower, a.upper) for a in config.adapted}
        self.table = _Table(config.sensors.names, tuple(adapted), self.truth_names, self.param_truth,
                            stage / 'estimates.csv' if opt.csv else None, opt.keep_table, MAX_POINTS,
                            opt.baseline is not None, stage / PARQUET_NAME if opt.parquet else None,
                            opt.smooth is not None, self.truth_point is not None)
        self.smoother = None if opt.smooth is None else SmoothStage(opt.smooth, config.filter.T)
        types = {t: itf.MESSAGE_TYPES[t] for t in OUTPUT_TOPICS} | (itf.SMOOTHED_TYPES if self.smoother else {})
        self.outbag = OutputBag(stage / 'estimates', types, store,
                                custom_data={'vehicle_estimator': yaml.safe_dump(
                                    {'source': 'vehicle-estimator replay', 'bag': str(Path(bag_path)),
                                     'config': config.source, 'mapping': bm.source}, sort_keys=True)})
        self.writer = _Outputs(self.outbag, store, types, bounds, _gate(config, noise))
        self.events: list[dict[str, Any]] = []
        self.counts = dict.fromkeys(plan.by_topic, 0)
        self.bad = dict.fromkeys(plan.by_topic, 0)
        self.decoded = dict.fromkeys(plan.by_topic, 0)
        self.first_bad: dict[str, str] = {}
        self.implausible: dict[str, int] = {}
        self.finite = dict.fromkeys(self.truth_chans, False)
        self.timing = dict.fromkeys(('decode', 'timeline', 'filter', 'table', 'sink'), 0.0)
        self.segment, self.est, self.base, self.steps = -1, None, None, 0
        self.estimators: list[Estimator] = []

    def read(self) -> tuple[Any, list[str]]:
        """The bag through the pipeline: (read result, warnings); the outputs removed on failure."""
        plan, tl, ok_end = self.plan, self.tl, False
        try:
            t0 = time.perf_counter()
            read = self.bag.read(plan.needed, sink=self.sink, batch_messages=self.opt.batch_messages)
            self.t_read = time.perf_counter() - t0 - self.timing['sink']
            t1 = time.perf_counter()
            blocks = tl.finish()
            self.timing['timeline'] += time.perf_counter() - t1
            self.run(blocks)
            self.tabulate(self.smoother.finish() if self.smoother else [])
            noise = self.estimators[0].noise if self.estimators else None
            warnings = (list(self.bag.notes) + self.config.caveats() + self.config.noise_caveats(noise)
                        + self.bm.w.caveats(self.bm.source)
                        + plan.warnings + plan.final_warnings(self.counts, self.bad, self.first_bad, self.implausible))
            if read.error is not None:
                warnings.append(str(read.error))
            if read.error is None and self.steps == 0:
                _no_steps(self.bm, tl, self.counts, self.decoded, plan)
            ok_end = True
        finally:
            if not ok_end:
                self.outbag.abort()
                self.table.abort()
                shutil.rmtree(self.stage / 'estimates', ignore_errors=True)
        return read, warnings

    def sink(self, batch) -> None:
        t = time.perf_counter()
        try:
            self.decode(batch)          # an error here passes the reader unchanged (not bag damage)
            t1 = time.perf_counter()
            blocks = self.tl.advance()
            self.timing['timeline'] += time.perf_counter() - t1
            self.run(blocks)
        finally:
            self.timing['sink'] += time.perf_counter() - t

    def decode(self, batch) -> None:
        """A batch's messages decoded into channel values and fed to the timeline."""
        plan, timing = self.plan, self.timing
        t = time.perf_counter()
        for topic, tm in batch.items():
            if topic not in plan.decoders or not len(tm):
                continue
            dec = plan.decoders[topic]
            before = len(dec.failed)
            values, stamps, ok = dec.decode(tm.datas)
            self.counts[topic] += len(tm)
            nbad = int((~ok).sum())
            st = plan.times(topic, stamps, tm.log_times)
            if nbad:
                self.bad[topic] += nbad
                self.first_bad.setdefault(topic, dec.failed[before][1] if len(dec.failed) > before else '?')
                values, st = values[ok], st[ok]
            self.decoded[topic] += len(st)
            chans = plan.channel_values(topic, values, self.implausible)
            for name, val in chans.items():
                if name in self.finite and not self.finite[name]:
                    self.finite[name] = bool(np.isfinite(val).any())
            t1 = time.perf_counter()
            timing['decode'] += t1 - t
            self.tl.feed(topic, st, chans, len(tm))
            t = time.perf_counter()
            timing['timeline'] += t - t1

    def run(self, blocks) -> None:
        """Released steps through the filter (a fresh one per segment) into the sinks."""
        config, timing, block_steps = self.config, self.timing, self.opt.block_steps
        for sb in blocks:
            if sb.segment != self.segment:
                points = {AT_TRUTH: self.truth_point} if self.truth_point else None
                self.segment, self.est = sb.segment, Estimator(config, self.noise, points)
                self.estimators.append(self.est)
                self.base = _baseline(config, self.est.noise) if self.opt.baseline else None
            v = sb.values
            for a in range(0, len(sb.stamps), block_steps):
                b = min(a + block_steps, len(sb.stamps))
                stamps = sb.stamps[a:b]
                Y, steer, w, w_free = block_inputs(sb, self.sensor_chans, a, b)
                t0 = time.perf_counter()
                blk = self.est.run_block(Y, steer, w, keep_prior=self.smoother is not None, w_free=w_free)
                timing['filter'] += time.perf_counter() - t0
                self.writer.write(blk, stamps)
                t0 = time.perf_counter()
                truth = np.column_stack([v[c][a:b] for c in self.truth_chans]) if self.truth_chans else None
                base = None if self.base is None else _baseline_block(self.base, config, Y, steer, w, self.truth_point)
                for k, why in blk.events:
                    if why:
                        self.events.append({'segment': sb.segment, 'stamp_ns': int(stamps[k]), 'event': str(why)})
                timing['table'] += time.perf_counter() - t0
                rest = (stamps, sb.segment, steer, w, w_free, Y, truth, base)
                self.tabulate([(blk, rest, None)] if self.smoother is None else
                              self.smoother.push(self.est, sb.segment, blk, rest))
                self.steps += b - a

    def tabulate(self, items: list[tuple[Any, tuple, Smoothed | None]]) -> None:
        """Blocks into the table and CSV; with ``--smooth`` their smoothed estimates also into the
        estimates bag, as they come (bounded memory: the forward ones of later steps are in it
        already, which MCAP allows across topics)."""
        for blk, rest, smooth in items:
            if smooth is not None:
                self.writer.write_smoothed(blk, smooth, rest[0])
            t0 = time.perf_counter()
            self.table.add(blk, *rest, smooth)
            self.timing['table'] += time.perf_counter() - t0

    def finish(self, read: Any, warnings: list[str], say: Callable[[str], None], t_start: float
               ) -> tuple[dict[str, Any], dict[str, np.ndarray], BagReadError | None, dict[str, Path]]:
        """Close the outputs; the summary (warnings, health, timing) and the plots."""
        table, tl, timing = self.table, self.tl, self.timing
        t2 = time.perf_counter()
        self.outbag.close()
        t_close = time.perf_counter() - t2
        drop = [f'true_{n}' for n in self.truth_names if not self.decoded[self.chan_topic[f'truth.{n}']]]
        drop += [f'true_{p}' for p in self.param_truth if not self.finite[f'param.{p}']]
        csv_path = table.close(drop)
        say(f'read {read.messages} messages ({sum(self.counts.values())} on mapped topics) in {self.t_read:.2f} s, '
            f'decoded in {timing["decode"]:.2f} s, {self.steps} steps')
        tab = table.table()
        paths = {'bag': self.stage / 'estimates'}
        if csv_path is not None:
            paths['csv'] = csv_path
        if self.opt.parquet:
            paths['parquet'] = self.stage / PARQUET_NAME
        warnings += tl.warnings + _topic_warnings(self.counts, tl)
        health = _health(self.estimators, table, self.config)
        warnings += health.pop('warnings')
        summary = _summary(self.bag_path, self.config, self.bm, self.plan, read, tl, self.counts, self.bad,
                           table.count, table.rms(), self.events, warnings)
        summary['consistency'] = {**table.consistency(), **health}
        summary['parameters'] = {p: {'final': v, 'std': table.last_std[p]} for p, v in table.last_params.items()}
        t4 = time.perf_counter()
        if self.opt.plots and len(tab['t']):
            paths.update(plot_all(tab, table, self.stage))
        t_plots = time.perf_counter() - t4
        summary['timing'] = self._timing(summary, t_close, t_plots, t_start)
        paths['summary'] = _write_yaml(self.stage / 'summary.yaml', summary)
        return summary, tab, read.error, paths

    def _timing(self, summary: dict[str, Any], t_close: float, t_plots: float, t_start: float) -> dict[str, Any]:
        timing, writer, table = self.timing, self.writer, self.table
        duration = float(summary['steps']['duration_s'])
        total = time.perf_counter() - t_start
        out = {k: round(v, 4) for k, v in {
            'read_s': self.t_read, 'decode_s': timing['decode'], 'timeline_s': timing['timeline'],
            'filter_s': timing['filter'], 'smooth_s': self.smoother.seconds if self.smoother else 0.0,
            'build_messages_s': writer.seconds_build,
            'encode_write_s': writer.seconds_write + t_close, 'table_s': timing['table'] - table.seconds_csv,
            'csv_s': table.seconds_csv, 'plots_s': t_plots,
            'total_s': total}.items()}
        out['real_time_factor'] = round(duration / total, 1) if total > 0 else None
        return out


STAGE_PREFIX = '.replay-'      # the folders of a run in progress inside --out
PARQUET_NAME = 'estimates.parquet'    # the per-step table with parquet=True (bags/parquet.py)
OUTPUT_NAMES = ('estimates', 'estimates.csv', PARQUET_NAME, 'summary.yaml', *PLOT_FILES)   # replaced by --force


def _prepare_out(out: Path, overwrite: bool) -> Path:
    """A staging folder inside ``out`` for the new outputs; ``out`` must be empty but for old
    outputs (with ``overwrite``) and the staging folders of runs that were killed."""
    if out.exists() and not out.is_dir():
        raise BagError(f'--out {out} is a file, not a folder')
    if out.is_dir():
        for p in out.glob(STAGE_PREFIX + '*'):
            shutil.rmtree(p, ignore_errors=True)          # left by a killed run
        if any(out.iterdir()) and not overwrite:
            raise BagError(f'output folder {out} is not empty; remove it or pass --force (replaces the old outputs '
                           f'once the new ones are complete)')
    try:
        out.mkdir(parents=True, exist_ok=True)
        return Path(tempfile.mkdtemp(prefix=STAGE_PREFIX, dir=out))
    except OSError as exc:
        raise BagError(f'cannot write the outputs to {out}: {exc.strerror or exc}') from None


def _publish(stage: Path, out: Path) -> None:
    """The staged outputs into ``out``, replacing the old ones: these go aside first and are
    deleted last, so that a failure leaves the old or the new outputs, not a mix."""
    old = Path(tempfile.mkdtemp(prefix=STAGE_PREFIX + 'old-', dir=out))
    for name in OUTPUT_NAMES:
        if (out / name).exists():
            os.replace(out / name, old / name)
    for p in list(stage.iterdir()):
        os.replace(p, out / p.name)
    shutil.rmtree(old, ignore_errors=True)


def _no_steps(bm: mp.BagMapping, tl: StreamTimeline, counts: dict[str, int], decoded: dict[str, int],
              plan: ChannelPlan) -> None:
    if decoded.get(bm.step_on, 0) == 0:
        raise BagDataError(f'step topic {bm.step_on} has no messages that decode; nothing to replay')
    skipped = sum(s.skipped for s in tl.segments)
    inputs = {name: decoded[topic] for topic, chans in plan.by_topic.items() for name in chans
              if name == 'steer' or name.startswith('w.')}
    raise BagDataError(f'no step had fresh inputs ({skipped} steps skipped): steer and w must be newer than '
                       f'input_timeout at the steps on {bm.step_on}; input messages: {inputs}')


def _summary(bag_path, config, bm, plan: ChannelPlan, read, tl: StreamTimeline, counts, bad, steps: int, errors,
             events, warnings) -> dict[str, Any]:
    segs = tl.segments
    duration = sum(float(s.last - s.first) / 1e9 + config.filter.T for s in segs if s.steps)
    with_steps = [s for s in segs if s.steps]
    topics = {}
    order_stats = tl.order_stats
    info = plan.bag.topics
    for t, n in sorted(counts.items()):
        st = order_stats.get(t)
        topics[t] = {'type': info[t].type, 'messages': int(n),
                     'undecodable': int(bad.get(t, 0)), 'time': plan.stamp_source.get(t),
                     'duplicates': st.duplicates if st else 0, 'out_of_order': st.out_of_order if st else 0,
                     'backward_jumps': st.jumps if st else 0,
                     'beyond_last_segment': st.beyond_last_segment if st else 0}
        if plan.latency_ns.get(t):
            topics[t]['latency_s'] = plan.latency_ns[t] / 1e9
    return {
        'bag': str(bag_path), 'config': config.source, 'mapping': bm.source,
        'sensors': list(config.sensors.names), 'adapted': list(config.adapted_names),
        'step_topic': bm.step_on, 'filter_T': config.filter.T,
        'read': {'messages': int(read.messages), 'bytes': int(read.bytes_read),
                 'error': None if read.error is None else str(read.error)},
        'topics': topics,
        'steps': {'estimated': int(steps), 'skipped_no_input': int(sum(s.skipped for s in segs)),
                  'decimated': int(sum(s.decimated for s in segs)), 'segments': len(segs),
                  'wheels_disagree': int(sum(s.wheels_disagree for s in segs)),
                  'first_stamp_ns': with_steps[0].first if steps else None,
                  'last_stamp_ns': with_steps[-1].last if steps else None, 'duration_s': round(duration, 6)},
        'filter_events': events,
        'rms_vs_truth': errors,
        'truth_positions': {k: asdict(p) for k, p in bm.truth_positions.items()},
        'warnings': list(dict.fromkeys(warnings)),
    }


def _write_yaml(path: Path, data: dict[str, Any]) -> Path:
    tmp = path.with_suffix('.yaml.tmp')
    tmp.write_text(yaml.safe_dump(data, sort_keys=False, width=120))
    os.replace(tmp, path)
    return path

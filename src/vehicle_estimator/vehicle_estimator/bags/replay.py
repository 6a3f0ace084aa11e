"""Offline replay: a bag through the EKF as fast as the CPU allows, driven only by message times.

Outputs in the ``out`` folder:

* ``estimates/``: rosbag2 folder (MCAP) with every estimator output topic of the EKF node,
  built by ``interface.estimate_messages`` (``/estimator/state``, ``/estimator/parameters``,
  ``/estimator/tyre_loads``, ``/estimator/innovations``), stamped with the step times;
* ``estimates.csv``: one row per step (states, standard deviations, parameters, tyre loads,
  innovations, inputs, and ground truth where the bag has it);
* ``summary.yaml``: what was read, the timing rules applied (counts of dropped, skipped,
  decimated messages; segments), RMS errors against ground truth, warnings, timings;
* ``states.png``, ``parameters.png``, ``tyre_loads.png``, ``innovations.png`` (2-sigma bands).

Nothing depends on the wall clock, so the same bag, configuration and mapping give
bit-identical ``estimates/`` and ``estimates.csv`` (``summary.yaml`` records timings, too).
A bag that ends early or is damaged is replayed up to the damage: the outputs are complete and
valid for that part, and the error is reported in ``read_error`` (the CLI exits with status 3).
"""
from __future__ import annotations

import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from .. import config as cfgmod
from .. import interface as itf
from ..config import EstimatorConfig
from ..estimator import Estimate, Estimator
from ..filters import NoiseMatrices
from . import mapping as mp
from .bagfile import OutputBag, open_bag
from .cdr import BatchEncoder
from .errors import BagDataError, BagError, BagReadError
from .extract import load_channels
from .timeline import Timeline
from .typestores import writer_typestore

OUTPUT_TOPICS = (itf.TOPIC_STATE, itf.TOPIC_PARAMETERS, itf.TOPIC_TYRE_LOADS, itf.TOPIC_INNOVATIONS)
BLOCK = 2000          # steps serialised and written at a time
STATE_KEYS = ('u', 'v', 'p', 'r', 'roll', 'sideslip')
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
    """The configuration with the sensor positions of the mapping applied."""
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
    """Per-step rows of numbers: collected as tuples per block (cheap), then appended to the CSV,
    folded into the RMS sums and thinned for the plots, so memory does not grow with the log
    (unless the whole table is kept for the caller)."""

    def __init__(self, sensors: tuple[str, ...], params: tuple[str, ...], truth_names: list[str],
                 param_truth: list[str], csv_path: Path | None, keep: bool, stride: int) -> None:
        self.sensors = sensors
        self.params = params
        cols = ['t', 'stamp_ns', 'segment', 'steer', 'w']
        cols += [f'y_{s}' for s in sensors]
        cols += list(STATE_KEYS) + [f'{k}_std' for k in STATE_KEYS]
        cols += list(params) + [f'{p}_std' for p in params]
        cols += [f'fz_{w}' for w in WHEELS] + [f'fz_{w}_std' for w in WHEELS]
        cols += [f'innov_{s}' for s in sensors] + [f'innov_{s}_std' for s in sensors]
        cols += [f'accepted_{s}' for s in sensors] + ['nis', 'dof', 'reset']
        cols += [f'true_{n}' for n in truth_names] + [f'true_{p}' for p in param_truth]
        self.columns = cols
        index = {c: i for i, c in enumerate(cols)}
        pairs = [k for k in STATE_KEYS if k in truth_names] + [f'fz_{w}' for w in WHEELS if f'fz_{w}' in truth_names]
        pairs += list(param_truth)
        self.pairs = [(c, index[c], index[f'true_{c}']) for c in pairs]
        self.sq = dict.fromkeys(pairs, 0.0)
        self.n = dict.fromkeys(pairs, 0)
        ints = {'stamp_ns', 'segment', 'dof', 'reset'} | {c for c in cols if c.startswith('accepted_')}
        self.fmt = ['%d' if c in ints else '%.10g' for c in cols]
        self.rows: list[tuple] = []
        self.kept: list[np.ndarray] = []
        self.keep = keep
        self.stride = max(1, stride)
        self.count = 0
        self.csv_path = csv_path
        self.csv_tmp = None
        self.fh = None
        if csv_path is not None:
            self.csv_tmp = csv_path.with_suffix('.csv.tmp')
            self.fh = open(self.csv_tmp, 'w')   # noqa: SIM115 - closed in close()
            self.fh.write(','.join(cols) + '\n')
        self.seconds_csv = 0.0

    def add(self, e: Estimate, stamp: int, seg: int, steer: float, w: float, y: np.ndarray, truth: tuple) -> None:
        s, sd = e.states, e.state_std
        self.rows.append((
            stamp / 1e9, stamp, seg, steer, w, *y.tolist(),
            s['u'], s['v'], s['p'], s['r'], s['roll'], s['sideslip'],
            sd['u'], sd['v'], sd['p'], sd['r'], sd['roll'], sd['sideslip'],
            *[e.parameters[p] for p in self.params], *[e.parameter_std[p] for p in self.params],
            *e.Fz.tolist(), *e.Fz_std.tolist(),
            *(e.measured - e.predicted).tolist(), *e.innovation_std.tolist(), *e.used.tolist(),
            e.nis, e.dof, 1 if e.event else 0, *truth))

    def flush(self) -> None:
        if not self.rows:
            return
        arr = np.array(self.rows, dtype=np.float64)
        self.rows = []
        for c, i, j in self.pairs:
            d = arr[:, i] - arr[:, j]
            ok = np.isfinite(d)
            self.sq[c] += float(np.sum(d[ok] ** 2))
            self.n[c] += int(ok.sum())
        if self.fh is not None:
            t = time.perf_counter()
            np.savetxt(self.fh, arr, fmt=self.fmt, delimiter=',')
            self.seconds_csv += time.perf_counter() - t
        if self.keep:
            self.kept.append(arr)
        else:
            idx = np.arange(self.count, self.count + len(arr))
            self.kept.append(arr[idx % self.stride == 0])
        self.count += len(arr)

    def close(self) -> Path | None:
        self.flush()
        if self.fh is not None:
            self.fh.close()
            self.fh = None
            os.replace(self.csv_tmp, self.csv_path)
            return self.csv_path
        return None

    def table(self) -> dict[str, np.ndarray]:
        arr = np.vstack(self.kept) if self.kept else np.zeros((0, len(self.columns)))
        return {c: arr[:, i] for i, c in enumerate(self.columns)}

    def rms(self) -> dict[str, Any]:
        return {c: {'rms': float(np.sqrt(self.sq[c] / self.n[c])), 'samples': int(self.n[c])}
                for c in self.sq if self.n[c]}


def replay(bag_path: str | os.PathLike, config: EstimatorConfig | dict | str | os.PathLike, out: str | os.PathLike,
           mapping: mp.BagMapping | str | os.PathLike | None = None, noise: NoiseMatrices | str | None = None,
           csv: bool = True, plots: bool = True, overwrite: bool = False, keep_table: bool = True,
           progress: Callable[[str], None] | None = None) -> ReplayResult:
    """Replay ``bag_path`` through the EKF configured by ``config``; outputs under ``out``.

    ``keep_table``: the result's ``table`` holds every step (memory grows with the log); False
    keeps only the rows plotted (at most ``plots.MAX_POINTS``), for long logs."""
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
        bm = mp.default(topics, config.sensors.names)
    elif isinstance(mapping, mp.BagMapping):
        bm = mapping
    else:
        bm = mp.load(mapping)
    kinds = {s.name: s.kind for s in config.sensors.sensors}
    bm = bm.for_sensors(config.sensors.names, kinds)
    config = configure(config, bm)
    adapted = list(config.adapted_names)
    out = Path(out)
    _prepare_out(out, overwrite)

    ch = load_channels(bag, bm, adapted, optional=('truth.', 'param.'))
    say(f'read {ch.read.messages} messages ({sum(ch.messages.values())} on mapped topics) in '
        f'{ch.seconds_read:.2f} s, decoded in {ch.seconds_decode:.2f} s')
    tl = ch.timeline(bm.step_on, config.filter.T, config.input_timeout, bm.time_jump)
    if ch.read.error is None and tl.steps == 0:
        _no_steps(bm, ch, tl)
    truth_names = [k for k in mp.TRUTH_QUANTITIES if f'truth.{k}' in ch.channels and len(ch.channels[f'truth.{k}'][1])]
    param_truth = [p for p in adapted if f'param.{p}' in ch.channels and np.isfinite(ch.channels[f'param.{p}'][1]).any()]

    from .plots import MAX_POINTS
    t_filter = t_encode = t_build = 0.0
    store = writer_typestore()
    bounds = {a.name: (a.lower, a.upper) for a in config.adapted}
    gate = _gate(config, noise)
    table = _Table(config.sensors.names, tuple(adapted), truth_names, param_truth,
                   out / 'estimates.csv' if csv else None, keep_table, -(-tl.steps // MAX_POINTS))
    outbag = OutputBag(out / 'estimates', {t: itf.MESSAGE_TYPES[t] for t in OUTPUT_TOPICS}, store,
                       custom_data={'vehicle_estimator': yaml.safe_dump(
                           {'source': 'vehicle-estimator replay', 'bag': str(Path(bag_path)),
                            'config': config.source, 'mapping': bm.source}, sort_keys=True)})
    encoders: dict[str, BatchEncoder] | None = None
    events: list[dict[str, Any]] = []
    try:
        for seg in tl.segments:
            est = Estimator(config, noise)
            v = seg.values
            Y = np.column_stack([v[f'sensor.{s}'] for s in config.sensors.names]) if len(seg.stamps) else \
                np.zeros((0, len(config.sensors.names)))
            steer, w = v['input.steer'], v['input.w']
            truth_cols = [v[f'truth.{n}'] for n in truth_names] + [v[f'param.{p}'] for p in param_truth]
            truth_all = np.column_stack(truth_cols) if truth_cols and len(seg.stamps) else None
            pending: list[dict[str, dict]] = []
            pend_stamps: list[int] = []
            for a in range(0, len(seg.stamps), BLOCK):       # Python lists per block only
                b = min(a + BLOCK, len(seg.stamps))
                stamps, steer_l, w_l = seg.stamps[a:b].tolist(), steer[a:b].tolist(), w[a:b].tolist()
                truth_rows = truth_all[a:b].tolist() if truth_all is not None else None
                Yb = Y[a:b]
                for k, stamp in enumerate(stamps):
                    t0 = time.perf_counter()
                    e = est.step(Yb[k], steer_l[k], w_l[k])
                    t1 = time.perf_counter()
                    try:
                        msgs = itf.estimate_messages(e, stamp, bounds, gate)
                    except OverflowError:       # an absurd innovation (NIS beyond float range)
                        msgs = None
                        events.append({'segment': seg.index, 'stamp_ns': int(stamp),
                                       'event': 'output messages not written: innovation overflow'})
                    t_build += time.perf_counter() - t1
                    t_filter += t1 - t0
                    if msgs is not None:
                        pending.append(msgs)
                        pend_stamps.append(stamp)
                    table.add(e, stamp, seg.index, steer_l[k], w_l[k], Yb[k],
                              tuple(truth_rows[k]) if truth_rows else ())
                    if e.event:
                        events.append({'segment': seg.index, 'stamp_ns': int(stamp), 'event': str(e.event)})
                t2 = time.perf_counter()
                encoders = _write(outbag, store, encoders, pending, pend_stamps)
                t_encode += time.perf_counter() - t2
                pending, pend_stamps = [], []
                table.flush()
    finally:
        t2 = time.perf_counter()
        outbag.close()
        t_encode += time.perf_counter() - t2
        csv_path = table.close()
    tab = table.table()
    paths = {'bag': out / 'estimates'}
    if csv_path is not None:
        paths['csv'] = csv_path
    summary = _summary(bag_path, config, bm, ch, tl, table.count, table.rms(), events)
    t4 = time.perf_counter()
    if plots and len(tab['t']):
        from .plots import plot_all
        paths.update(plot_all(tab, table, out))
    t_plots = time.perf_counter() - t4
    duration = float(summary['steps']['duration_s'])
    total = time.perf_counter() - t_start
    summary['timing'] = {k: round(v, 4) for k, v in {
        'read_s': ch.seconds_read, 'decode_s': ch.seconds_decode, 'filter_s': t_filter,
        'build_messages_s': t_build, 'encode_write_s': t_encode, 'csv_s': table.seconds_csv, 'plots_s': t_plots,
        'total_s': total}.items()}
    summary['timing']['real_time_factor'] = round(duration / total, 1) if total > 0 else None
    paths['summary'] = _write_yaml(out / 'summary.yaml', summary)
    return ReplayResult(out, summary, tab, ch.read.error, paths)


def _prepare_out(out: Path, overwrite: bool) -> None:
    if out.exists() and any(out.iterdir()):
        if not overwrite:
            raise BagError(f'output folder {out} is not empty; remove it or pass --force')
        import shutil
        for name in ('estimates', 'estimates.csv', 'summary.yaml', 'states.png', 'parameters.png',
                     'tyre_loads.png', 'innovations.png'):
            p = out / name
            if p.is_dir():
                shutil.rmtree(p)
            elif p.exists():
                p.unlink()
    out.mkdir(parents=True, exist_ok=True)


def _no_steps(bm: mp.BagMapping, ch, tl: Timeline) -> None:
    n_step = len(ch.topics[bm.step_on].stamps)
    if n_step == 0:
        raise BagDataError(f'step topic {bm.step_on} has no messages that decode; nothing to replay')
    skipped = sum(s.skipped for s in tl.segments)
    inputs = {k: len(v[1]) for k, v in ch.channels.items() if k == 'steer' or k.startswith('w.')}
    raise BagDataError(f'no step had fresh inputs ({skipped} steps skipped): steer and w must be newer than '
                       f'input_timeout at the steps on {bm.step_on}; input messages: {inputs}')


def _write(outbag: OutputBag, store: Any, encoders: dict[str, BatchEncoder] | None,
           pending: list[dict[str, dict]], stamps: list[int]) -> dict[str, BatchEncoder] | None:
    if not pending:
        return encoders
    if encoders is None:
        encoders = {t: BatchEncoder(store, itf.MESSAGE_TYPES[t], pending[0][t]) for t in OUTPUT_TOPICS}
    st = np.asarray(stamps, dtype=np.int64)
    blocks, own = [], {}
    for t in OUTPUT_TOPICS:
        rows, o = encoders[t].encode([m[t] for m in pending])
        blocks.append(rows)
        own[t] = o
    if not any(own.values()):
        outbag.write_rows(OUTPUT_TOPICS, st, blocks)
        return encoders
    # some message differs from the template (e.g. a new parameter list): write one by one
    for k in range(len(pending)):
        for j, t in enumerate(OUTPUT_TOPICS):
            outbag.write(t, int(st[k]), own[t].get(k) or blocks[j][k].tobytes())
    return encoders


def _summary(bag_path, config, bm, ch, tl: Timeline, steps: int, errors, events) -> dict[str, Any]:
    stamps = np.concatenate([s.stamps for s in tl.segments]) if tl.segments else np.zeros(0, np.int64)
    duration = sum(float(s.stamps[-1] - s.stamps[0]) / 1e9 + config.filter.T for s in tl.segments if len(s.stamps))
    topics = {}
    for t, n in sorted(ch.messages.items()):
        st = tl.order_stats.get(t)
        topics[t] = {'type': ch.types.get(t), 'messages': int(n),
                     'undecodable': int(ch.undecodable.get(t, 0)), 'time': ch.stamp_source.get(t),
                     'duplicates': st.duplicates if st else 0, 'out_of_order': st.out_of_order if st else 0,
                     'backward_jumps': st.jumps if st else 0,
                     'beyond_last_segment': st.beyond_last_segment if st else 0}
    return {
        'bag': str(bag_path), 'config': config.source, 'mapping': bm.source,
        'sensors': list(config.sensors.names), 'adapted': list(config.adapted_names),
        'step_topic': bm.step_on, 'filter_T': config.filter.T,
        'read': {'messages': int(ch.read.messages), 'bytes': int(ch.read.bytes_read),
                 'error': None if ch.read.error is None else str(ch.read.error)},
        'topics': topics,
        'steps': {'estimated': int(steps), 'skipped_no_input': int(sum(s.skipped for s in tl.segments)),
                  'decimated': int(sum(s.decimated for s in tl.segments)), 'segments': len(tl.segments),
                  'first_stamp_ns': int(stamps[0]) if steps else None,
                  'last_stamp_ns': int(stamps[steps - 1]) if steps else None, 'duration_s': round(duration, 6)},
        'filter_events': events,
        'rms_vs_truth': errors,
        'warnings': list(dict.fromkeys(tl.warnings)),
    }


def _write_yaml(path: Path, data: dict[str, Any]) -> Path:
    tmp = path.with_suffix('.yaml.tmp')
    tmp.write_text(yaml.safe_dump(data, sort_keys=False, width=120))
    os.replace(tmp, path)
    return path

"""What a worker does with one log: the single-log replay (``bags.replay``, unchanged) into a
staging folder, its per-step table and summary moved into the dataset's partitions of the log.

Runs on the workers of the engine, and stands alone (a plain function of the log's spec and the
run's folder), so it is also what a single replay with the same inputs gives: the per-step
partition is the ``estimates.parquet`` of ``replay --format parquet``. Nothing in a task depends
on the others or on the order they run in.
"""
from __future__ import annotations

import math
import os
import shutil
import tempfile
import traceback
from pathlib import Path
from typing import Any

from ..bags.errors import BagError
from ..errors import ConfigError
from ..filters import NoiseMatrixError
from . import dataset as dsl
from .keys import input_key
from .manifest import LogSpec

STAGE_PREFIX = '.fleet-'
#: a log whose replay raised one of these is complete (the same inputs fail the same way again);
#: any other exception (a worker's disk full, a bug) leaves it to be retried by the next run
INPUT_ERRORS = (BagError, ConfigError, NoiseMatrixError)


def replay_log(spec: LogSpec, root: str) -> dict[str, Any]:
    """The log replayed into the dataset under ``root`` (or found complete there): its summary
    row, with ``status`` (done, skipped, failed) beside it for the progress display."""
    root_p = Path(root)
    try:
        key = input_key(spec)
    except (OSError, *INPUT_ERRORS):
        key = ''             # the replay below says what is wrong; without a key it is retried next time
    done = completed(root_p, spec, key)
    if done is not None:
        return {**done, 'status': 'skipped'}
    stage = Path(tempfile.mkdtemp(prefix=STAGE_PREFIX, dir=_made(root_p)))
    try:
        row = full_row(_replay_into(spec, key, stage))
        _publish(root_p, spec, stage, row)
        return {**row, 'status': 'failed' if row['verdict'] == 'failed' else 'done'}
    finally:
        shutil.rmtree(stage, ignore_errors=True)


def _made(root: Path) -> Path:
    root.mkdir(parents=True, exist_ok=True)
    return root


def _replay_into(spec: LogSpec, key: str, stage: Path) -> dict[str, Any]:
    """The summary row of the replay into ``stage/replay``; a failure not caused by the inputs
    gets no key (the next run retries it)."""
    from ..bags.replay import replay
    try:
        res = replay(spec.path, spec.config, stage / 'replay', mapping=spec.mapping, noise=spec.noise, csv=False,
                     parquet=True, plots=False, keep_table=False)
    except INPUT_ERRORS as exc:
        return failed_row(spec, key, exc)
    except Exception as exc:        # noqa: BLE001 - isolated: the log's row says what, the others go on
        return failed_row(spec, '', exc, traceback.format_exc(limit=3))
    return summary_row(spec, key, res.summary, res.paths['parquet'], res.read_error)


def _publish(root: Path, spec: LogSpec, stage: Path, row: dict[str, Any]) -> None:
    """The log's partitions into the dataset: steps and replay first, the summary row last (a log
    is complete when its summary row carries the current key)."""
    rep = stage / 'replay'
    parts = []
    if (rep / 'estimates.parquet').exists():
        (stage / dsl.STEPS).mkdir()
        os.replace(rep / 'estimates.parquet', stage / dsl.STEPS / dsl.PART)
        parts.append((dsl.STEPS, stage / dsl.STEPS))
    if rep.exists():
        parts.append((dsl.REPLAYS, rep))
    (stage / dsl.SUMMARY).mkdir()
    dsl.write_rows(stage / dsl.SUMMARY / dsl.PART, [row], dsl.summary_schema(), ('vehicle', 'log'))
    parts.append((dsl.SUMMARY, stage / dsl.SUMMARY))
    for table in (dsl.SUMMARY, dsl.STEPS, dsl.REPLAYS):     # an old summary goes first: no stale commit point
        _remove(dsl.log_dir(root, table, spec.vehicle, spec.log), stage)
    for table, src in parts:
        dst = dsl.log_dir(root, table, spec.vehicle, spec.log)
        dst.parent.mkdir(parents=True, exist_ok=True)
        os.replace(src, dst)


def _remove(path: Path, stage: Path) -> None:
    if path.exists():
        gone = stage / f'old-{path.parent.parent.name}'
        os.replace(path, gone)
        shutil.rmtree(gone, ignore_errors=True)


def completed(root: Path, spec: LogSpec, key: str) -> dict[str, Any] | None:
    """The log's summary row where it is complete with inputs of ``key``, else None."""
    import pyarrow.parquet as pq
    f = dsl.log_dir(root, dsl.SUMMARY, spec.vehicle, spec.log) / dsl.PART
    if not f.exists():
        return None
    try:
        rows = dsl.summary_rows(pq.read_table(f))
    except Exception:               # noqa: BLE001 - unreadable: replayed again
        return None
    if len(rows) != 1 or not key or rows[0]['input_key'] != key:
        return None
    rows[0] = full_row({**rows[0], 'vehicle': spec.vehicle, 'log': spec.log})
    has_steps = (dsl.log_dir(root, dsl.STEPS, spec.vehicle, spec.log) / dsl.PART).exists()
    return rows[0] if has_steps or rows[0]['verdict'] == 'failed' else None


def full_row(row: dict[str, Any]) -> dict[str, Any]:
    """``row`` with every field of the summary table (None where it has none), as read back."""
    return {name: row.get(name) for name in dsl.summary_schema().names}


def _base_row(spec: LogSpec, key: str) -> dict[str, Any]:
    return {'vehicle': spec.vehicle, 'log': spec.log, 'path': str(spec.path), 'config': str(spec.config),
            'mapping': spec.mapping, 'input_key': key}


def failed_row(spec: LogSpec, key: str, exc: BaseException, trace: str = '') -> dict[str, Any]:
    """The row of a log that gave no outputs: its error, in one line (the traceback's last
    frames too where it was not a known input error)."""
    where = f' [{trace.strip().splitlines()[-2].strip()}]' if trace.count('\n') > 1 else ''
    msg = ' '.join(str(exc).split()) or type(exc).__name__
    return {**_base_row(spec, key), 'verdict': 'failed', 'error': f'{type(exc).__name__}: {msg}{where}',
            'warnings': [], 'n_warnings': 0}


def summary_row(spec: LogSpec, key: str, s: dict[str, Any], steps_file: Path, read_error: Any) -> dict[str, Any]:
    """The summary table's row of a replay (``summary.yaml`` in one row; final parameters and
    their sigma from the last step)."""
    st, c = s['steps'], s['consistency']
    band = c.get('band_95') or [math.nan, math.nan]
    verdicts = c.get('verdicts') or {}
    value, std = final_parameters(steps_file, s['adapted'])
    verdict = 'damaged' if read_error is not None else 'degraded' if s['warnings'] else 'ok'
    return {**_base_row(spec, key), 'verdict': verdict, 'error': None if read_error is None else str(read_error),
            'warnings': list(s['warnings']), 'n_warnings': len(s['warnings']),
            'start_ns': st['first_stamp_ns'], 'duration_s': st['duration_s'], 'steps': st['estimated'],
            'segments': st['segments'], 'skipped_no_input': st['skipped_no_input'], 'messages': s['read']['messages'],
            'mean_nis': c.get('mean_nis'), 'mean_dof': c.get('mean_dof'), 'nis_band_low': band[0],
            'nis_band_high': band[1], 'nis_inside_band': c.get('inside_band'),
            'suspect_share': verdicts.get('suspect', 0) / max(sum(verdicts.values()), 1),
            'recoveries': c.get('recoveries'), 'rms': {k: v['rms'] for k, v in s['rms_vs_truth'].items()},
            'parameters': value, 'parameters_std': std}


def final_parameters(steps_file: Path, names: list[str]) -> tuple[dict[str, float], dict[str, float]]:
    """(value, sigma) of each adapted parameter at the last step (the last row group only)."""
    import pyarrow.parquet as pq
    pf = pq.ParquetFile(steps_file)
    if not pf.metadata.num_rows or not names:
        return {}, {}
    last = pf.read_row_group(pf.num_row_groups - 1, columns=[*names, *(f'{p}_std' for p in names)])
    row = last.slice(last.num_rows - 1).to_pylist()[0]
    return {p: row[p] for p in names if p in row}, {p: row[f'{p}_std'] for p in names if f'{p}_std' in row}

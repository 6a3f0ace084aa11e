"""The layout and tables of a fleet run's Parquet dataset, named once.

Under the run's folder::

    steps/vehicle=<id>/log=<id>/part-0.parquet     per-step estimates (bags/parquet.py: the replay CSV's columns, typed)
    summary/vehicle=<id>/log=<id>/part-0.parquet   one row per log (summary_schema), written last: a log's commit point
    parameters/vehicle=<id>/part-0.parquet         per-vehicle parameter histories across logs (parameter_schema)
    replays/vehicle=<id>/log=<id>/                 the rest of the single-log replay: estimates/ (MCAP), summary.yaml
    report.png, report.html                        the overview (fleet/report.py)

Hive partitioning (``vehicle=``, ``log=``): ``pyarrow.dataset.dataset(folder, partitioning='hive')``
and other Parquet readers (DuckDB, Spark, pandas) read each table with its partition columns,
which the files themselves do not hold (the folder names do).
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any

STEPS, SUMMARY, PARAMETERS, REPLAYS = 'steps', 'summary', 'parameters', 'replays'
PART = 'part-0.parquet'
#: verdicts of a log, worst first: no outputs (an error), replayed up to damage, warnings, clean
VERDICTS = ('failed', 'damaged', 'degraded', 'ok')


def log_dir(root: Path, table: str, vehicle: str, log: str) -> Path:
    return root / table / f'vehicle={vehicle}' / f'log={log}'


def vehicle_dir(root: Path, table: str, vehicle: str) -> Path:
    return root / table / f'vehicle={vehicle}'


def summary_schema() -> Any:
    """One row per log: what was read, the NIS consistency, RMS against truth, final parameters."""
    import pyarrow as pa
    f64, i64, s, fmap = pa.float64(), pa.int64(), pa.string(), pa.map_(pa.string(), pa.float64())
    return pa.schema([
        ('vehicle', s), ('log', s), ('path', s), ('config', s), ('mapping', s), ('input_key', s),
        ('verdict', s), ('error', s), ('warnings', pa.list_(s)), ('n_warnings', i64),
        ('start_ns', i64), ('duration_s', f64), ('steps', i64), ('segments', i64), ('skipped_no_input', i64),
        ('messages', i64),
        ('mean_nis', f64), ('mean_dof', f64), ('nis_band_low', f64), ('nis_band_high', f64),
        ('nis_inside_band', pa.bool_()), ('suspect_share', f64), ('recoveries', i64),
        ('rms', fmap), ('parameters', fmap), ('parameters_std', fmap)])


def parameter_schema() -> Any:
    """Per vehicle, one row per (log, adapted parameter), logs in the order of their start."""
    import pyarrow as pa
    return pa.schema([('vehicle', pa.string()), ('log', pa.string()), ('start_ns', pa.int64()),
                      ('parameter', pa.string()), ('value', pa.float64()), ('std', pa.float64()),
                      ('verdict', pa.string())])


def write_rows(path: Path, rows: list[dict[str, Any]], schema: Any, keys: tuple[str, ...]) -> Path:
    """``rows`` as the Parquet file ``path`` (a temporary file renamed), without the partition
    columns ``keys``: the folder names hold them (two places would conflict for readers)."""
    import pyarrow as pa
    import pyarrow.parquet as pq
    tmp = path.with_name(path.name + '.tmp')
    pq.write_table(pa.Table.from_pylist(rows, schema=schema).drop_columns(list(keys)), tmp)
    os.replace(tmp, path)
    return path


def read_table(root: str | Path, table: str) -> Any:
    """A table of the dataset (partition columns included), its files' schemas unified (logs
    without ground truth lack the ``true_*`` columns)."""
    import pyarrow as pa
    import pyarrow.dataset as ds
    import pyarrow.parquet as pq
    files = sorted((Path(root) / table).rglob('*.parquet'))
    if not files:
        return None
    schema = pa.unify_schemas([pq.read_schema(f) for f in files])
    keys = [k for k in ('vehicle', 'log') if f'{k}=' in str(files[0].relative_to(Path(root) / table))]
    part = ds.partitioning(pa.schema([(k, pa.string()) for k in keys]), flavor='hive')
    full = pa.unify_schemas([pa.schema([(k, pa.string()) for k in keys]), schema])
    return ds.dataset([str(f) for f in files], schema=full, partitioning=part,
                      partition_base_dir=str(Path(root) / table)).to_table()

MAP_FIELDS = ('rms', 'parameters', 'parameters_std')


def summary_rows(table: Any) -> list[dict[str, Any]]:
    """The rows of a summary table as dicts, its map columns as dicts (Arrow gives pairs)."""
    rows = table.to_pylist()
    for r in rows:
        for k in MAP_FIELDS:
            if r.get(k) is not None:
                r[k] = dict(r[k])
    return rows

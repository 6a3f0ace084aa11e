"""The replay's per-step table as a Parquet file (``replay --format parquet``; the fleet's dataset,
:mod:`vehicle_estimator.fleet`): the columns of ``estimates.csv`` (``replay._Table.columns``), typed.

The types are named here once: ``stamp_ns`` int64 (exact epoch nanoseconds, which the float
table rounds), ``segment`` and ``dof`` int32, ``accepted_<sensor>`` and ``reset`` bool, every
other column float64 (the numbers themselves, not the CSV's ten significant digits). Written
block by block (one row group per block of steps: memory does not grow with the log) into a
temporary file renamed when complete. Needs pyarrow (the ``[fleet]`` extra).
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from .errors import BagError

INT64_COLUMNS = ('stamp_ns',)
INT32_COLUMNS = ('segment', 'dof', 'verdict')
BOOL_PREFIXES = ('accepted_',)
BOOL_COLUMNS = ('reset',)
COMPRESSION = 'zstd'


def _pyarrow() -> tuple[Any, Any]:
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        raise BagError('Parquet output needs pyarrow: pip install "vehicle_estimator[fleet]"') from None
    return pa, pq


def column_type(name: str) -> Any:
    """The Arrow type of a per-step column."""
    pa, _ = _pyarrow()
    if name in INT64_COLUMNS:
        return pa.int64()
    if name in INT32_COLUMNS:
        return pa.int32()
    if name in BOOL_COLUMNS or name.startswith(BOOL_PREFIXES):
        return pa.bool_()
    return pa.float64()


def schema(columns: list[str]) -> Any:
    pa, _ = _pyarrow()
    return pa.schema([pa.field(c, column_type(c), nullable=False) for c in columns])


class ParquetTable:
    """The per-step rows of a replay, appended block by block to ``path`` (see the module)."""

    def __init__(self, path: Path, columns: list[str]) -> None:
        pa, pq = _pyarrow()
        self.path, self.columns = path, list(columns)
        self.tmp = path.with_suffix('.parquet.tmp')
        self.schema = schema(self.columns)
        self.writer = pq.ParquetWriter(self.tmp, self.schema, compression=COMPRESSION)

    def write(self, arr: np.ndarray, stamps: np.ndarray) -> None:
        """A block of rows (``arr``: one column per entry of ``columns``; ``stamps`` the exact
        int64 stamps of column ``stamp_ns``)."""
        pa, _ = _pyarrow()
        cols = []
        for i, f in enumerate(self.schema):
            if f.name == 'stamp_ns':
                cols.append(pa.array(np.asarray(stamps, dtype=np.int64)))
            elif pa.types.is_boolean(f.type):
                cols.append(pa.array(arr[:, i] != 0))
            else:
                cols.append(pa.array(arr[:, i].astype(f.type.to_pandas_dtype())))
        self.writer.write_table(pa.Table.from_arrays(cols, schema=self.schema))

    def close(self, drop: list[str]) -> Path:
        """Finish the file without the columns ``drop`` (copied row group by row group: rare)."""
        self.writer.close()
        if drop:
            _, pq = _pyarrow()
            keep = [c for c in self.columns if c not in drop]
            src = pq.ParquetFile(self.tmp)
            tmp2 = self.path.with_suffix('.drop.tmp')
            with pq.ParquetWriter(tmp2, schema(keep), compression=COMPRESSION) as w:
                for i in range(src.num_row_groups):
                    w.write_table(src.read_row_group(i, columns=keep))
            os.replace(tmp2, self.tmp)
        os.replace(self.tmp, self.path)
        return self.path

    def abort(self) -> None:
        self.writer.close()
        self.tmp.unlink(missing_ok=True)

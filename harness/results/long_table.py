"""A long-format table held as its columns' arrays, written to parquet without building a pandas frame.

``Trajectory.to_table()`` gives a :class:`LongTable`; ``RunFolder.save_case`` writes it with :func:`parquet_bytes`.
The bytes are those ``LongTable.to_frame().to_parquet(path, index=False)`` writes (pandas' writer: the same schema,
column order, types, pandas metadata, row groups and writer options), so a stored trajectory does not depend on
which path wrote it; only the arrays' conversion skips pandas (the long frame and ``Table.from_pandas`` were 3.3 ms
of a 15,000-row case's 5.8 ms).

A column is one of:

- a ``str``: the same text on every row (plant, engine);
- a ``tuple`` of str: repeated in turn down the rows (the joint names, once per tick);
- a 1-D numpy array of one value per row (float NaN is stored as null, as pandas does).
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    import pandas as pd
    import pyarrow as pa

#: pandas' parquet compression (``DataFrame.to_parquet``'s default), the one writer option it passes
COMPRESSION = "snappy"

#: column signature -> the arrow schema pandas gives such a frame (types and pandas metadata), per process
_SCHEMAS: dict[tuple, "pa.Schema"] = {}


@dataclass(frozen=True)
class LongTable:
    """``rows`` rows of the ``columns`` (name -> a str, a tuple of str or a (rows,) array; see the module
    docstring), in their order."""

    rows: int
    columns: dict[str, Any]

    def __len__(self) -> int:
        return self.rows

    def to_frame(self) -> "pd.DataFrame":
        """The table as the pandas DataFrame it stands for (a str column as pandas broadcasts a scalar, a tuple
        column as an object array of its names repeated)."""
        import pandas as pd

        return pd.DataFrame({name: self._materialised(value) for name, value in self.columns.items()})

    def head(self, rows: int) -> "LongTable":
        """The first ``rows`` rows."""
        rows = min(rows, self.rows)
        cut = {name: value if isinstance(value, (str, tuple)) else value[:rows] for name, value in self.columns.items()}
        return LongTable(rows, cut)

    def _materialised(self, value: Any) -> Any:
        if isinstance(value, tuple):
            return np.tile(np.array(value, dtype=object), -(-self.rows // max(len(value), 1)))[: self.rows]
        return value

    def to_arrow(self) -> "pa.Table":
        """The arrow table pandas' writer would build from :meth:`to_frame` (schema and pandas metadata included)."""
        import pyarrow as pa

        schema = _schema(self)
        arrays = [_array(self.columns[field.name], field.type, self.rows) for field in schema]
        return pa.Table.from_arrays(arrays, schema=schema)


def _signature(table: LongTable) -> tuple:
    """What the arrow schema of a table depends on: its columns' names, kinds and dtypes."""
    return tuple(
        (name, "str" if isinstance(value, (str, tuple)) else (value.dtype.str, value.ndim))
        for name, value in table.columns.items()
    )


def _schema(table: LongTable) -> "pa.Schema":
    """The schema (and pandas metadata) ``Table.from_pandas`` gives this table's frame, read once per column
    signature from its first row through pandas itself."""
    key = _signature(table)
    if key not in _SCHEMAS:
        import pyarrow as pa

        _SCHEMAS[key] = pa.Table.from_pandas(table.head(1).to_frame(), preserve_index=False).schema
    return _SCHEMAS[key]


def _array(value: Any, kind: "pa.DataType", rows: int) -> "pa.Array":
    import pyarrow as pa

    if isinstance(value, (str, tuple)) and kind in (pa.large_string(), pa.string()):
        names = [value] if isinstance(value, str) else list(value)
        encoded = [name.encode("utf-8") for name in names]
        whole, part = divmod(rows, len(encoded))
        offsets = np.zeros(rows + 1, dtype=np.int64)
        if len(encoded) == 1:
            offsets[1:] = np.arange(1, rows + 1, dtype=np.int64) * len(encoded[0])
        else:
            lengths = np.tile(np.array([len(text) for text in encoded], dtype=np.int64), whole + 1)[:rows]
            np.cumsum(lengths, out=offsets[1:])
        data = b"".join(encoded) * whole + b"".join(encoded[:part])
        if kind == pa.string():
            offsets = offsets.astype(np.int32)
        return pa.Array.from_buffers(kind, rows, [None, pa.py_buffer(offsets), pa.py_buffer(data)])
    if isinstance(value, (str, tuple)):  # a text type of another pandas: let arrow convert the values
        return pa.array(LongTable(rows, {"column": value})._materialised(value), type=kind, from_pandas=True)
    return pa.array(value, type=kind, from_pandas=True)


def parquet_bytes(table: "LongTable | pd.DataFrame") -> bytes:
    """The parquet file of ``table`` as pandas' ``to_parquet(path, index=False)`` writes it (a DataFrame goes
    through pandas; a LongTable is converted from its arrays, to the same bytes)."""
    if not isinstance(table, LongTable):
        buffer = io.BytesIO()
        table.to_parquet(buffer, index=False)
        return buffer.getvalue()
    if table.rows == 0:
        return parquet_bytes(table.to_frame())
    import pyarrow as pa
    import pyarrow.parquet as pq

    sink = pa.BufferOutputStream()
    pq.write_table(table.to_arrow(), sink, compression=COMPRESSION)
    return sink.getvalue().to_pybytes()


def read_frame(data: bytes, columns: list[str]) -> "pd.DataFrame":
    """``columns`` of a parquet file's content as pandas reads them (``pd.read_parquet``)."""
    import pandas as pd

    return pd.read_parquet(io.BytesIO(data), columns=columns)


def read_positions(data: bytes) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """(t (K,) s, q (K, n) rad, joint names) of a long-format trajectory file's content, read by pyarrow alone
    (the values ``pd.read_parquet`` gives: a null, which pandas stores for NaN, reads back as NaN)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    # ParquetFile, not pq.read_table: that goes through pyarrow.dataset, whose import takes pandas with it (0.33 s
    # for a process's first read), and it reads a trajectory in 1.25 ms against 1.0 ms
    table = pq.ParquetFile(pa.BufferReader(data)).read(columns=["t", "joint", "q"])
    t = table.column("t").to_numpy()
    n = int(np.count_nonzero(t == t[0])) if len(t) else 0  # rows of the first tick: one per joint
    joints = table.column("joint").slice(0, n).to_pylist()
    q = table.column("q").to_numpy()
    return t[::n] if n else t, q.reshape(-1, max(n, 1)), joints

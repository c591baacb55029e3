"""DIR/results.parquet: one row per finished case, rewritten atomically as cases finish (resumable).

The file is rewritten whole (to a temporary name, then `os.replace`) at most every `flush_every_s` and at
the end: a sweep killed at any moment leaves the last complete file, never a torn one, and a few hundred
rows cost milliseconds to write. A re-run reads it back and skips every case id already in it.
Columns are inferred per column; one whose rows mix types (a number in one case, a list in another) or
holds lists is stored as JSON text, so every summary field survives whatever its shape.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any

RESULTS_FILE = "results.parquet"


def _arrow() -> tuple[Any, Any]:
    from mavformation.sweep import require_distributed  # noqa: PLC0415

    require_distributed()
    import pyarrow as pa  # noqa: PLC0415 - the `distributed` extra
    import pyarrow.parquet as pq  # noqa: PLC0415

    return pa, pq


def read_rows(path: Path) -> list[dict[str, Any]]:
    """The rows of a results file (JSON text columns decoded back), [] if there is none."""
    if not path.exists():
        return []
    _, pq = _arrow()
    table = pq.read_table(path)
    encoded = set(json.loads((table.schema.metadata or {}).get(b"json_columns", b"[]")))
    rows: list[dict[str, Any]] = table.to_pylist()
    for row in rows:
        for name in encoded:
            if row.get(name) is not None:
                row[name] = json.loads(row[name])
    return rows


def write_rows(path: Path, rows: list[dict[str, Any]]) -> None:
    pa, pq = _arrow()
    names = list(dict.fromkeys(name for row in rows for name in row))
    columns, encoded = [], []
    for name in names:
        values = [row.get(name) for row in rows]
        try:
            if any(isinstance(v, list | tuple) for v in values):
                raise TypeError("lists are stored as JSON")
            columns.append(pa.array(values))
        except (TypeError, pa.ArrowInvalid, pa.ArrowTypeError):
            columns.append(pa.array([None if v is None else json.dumps(v) for v in values], pa.string()))
            encoded.append(name)
    table = pa.Table.from_arrays(columns, names=names, metadata={"json_columns": json.dumps(encoded)})
    tmp = path.with_name(path.name + ".tmp")
    pq.write_table(table, tmp)
    os.replace(tmp, path)


class ResultStore:
    """The rows so far (read back from `folder`) plus those added, flushed to the results file."""

    def __init__(self, folder: Path, flush_every_s: float = 2.0) -> None:
        self.path = folder / RESULTS_FILE
        self.rows = read_rows(self.path)
        self._flush_every_s = flush_every_s
        self._flushed = time.monotonic()
        self._dirty = False

    def done_ids(self) -> set[str]:
        return {str(row["case_id"]) for row in self.rows}

    def add(self, row: dict[str, Any]) -> None:
        self.rows.append(row)
        self._dirty = True
        if time.monotonic() - self._flushed >= self._flush_every_s:
            self.flush()

    def flush(self) -> None:
        if self._dirty:
            write_rows(self.path, self.rows)
            self._dirty = False
        self._flushed = time.monotonic()

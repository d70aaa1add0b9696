"""Campaign results: flat rows, the crash-safe row log of a run, and `results.parquet`.

- `flatten(summary)`: nested keys joined with dots (`mse.x`, `step_time_ms.outer.p99`); whatever
  keys the flight summary has (nothing here lists them); lists become JSON text.
- `RowLog` (`DIR/flights.jsonl`): one JSON line per finished flight, flushed and synced as it
  arrives, so a killed campaign loses no finished flight; `--resume` reads it (a torn last line is
  dropped) and runs only the missing indices.
- `write_parquet(rows, path)`: one row per flight, sorted by index; leading columns `campaign`,
  `index`, `mission`, `controller`, `seed`, `draw`, `outcome`, `outcome_detail`, then every other
  column in name order. The type of a column is decided by its values (bool, int64, float64, string),
  so the same rows give the same file whatever order they arrived in.
- `TIMING_PREFIXES`: the columns that measure time (step times, wall time, the engine's `task.*`);
  everything else is a pure function of the flight and is equal between runs.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterable, Mapping
from pathlib import Path

import numpy as np

LEADING = ("campaign", "index", "mission", "controller", "seed", "draw", "outcome", "outcome_detail")
TIMING_PREFIXES = ("step_time_ms.", "wall_time_s", "real_time_factor", "task.")


def flatten(summary: Mapping, prefix: str = "") -> dict:
    """The nested summary as one level of dotted keys (numpy scalars as Python numbers)."""
    out: dict = {}
    for key, value in summary.items():
        name = f"{prefix}.{key}" if prefix else str(key)
        if isinstance(value, Mapping):
            out.update(flatten(value, name))
        elif isinstance(value, (list, tuple, np.ndarray)):
            out[name] = json.dumps(np.asarray(value).tolist() if isinstance(value, np.ndarray) else list(value))
        elif isinstance(value, np.generic):
            out[name] = value.item()
        else:
            out[name] = value
    return out


def is_timing(column: str) -> bool:
    """True for the columns that measure time (they differ between runs of the same flight)."""
    return column.startswith(TIMING_PREFIXES)


class RowLog:
    """The finished flights of a campaign run, one JSON line each (see module docstring)."""

    def __init__(self, path: Path):
        self.path = path

    def load(self) -> dict[int, dict]:
        """The rows by index; a torn last line (the process died while writing it) is removed."""
        if not self.path.exists():
            return {}
        rows, good = {}, []
        for line in self.path.read_text(encoding="utf-8").splitlines(keepends=True):
            if not line.endswith("\n"):
                break
            try:
                row = json.loads(line)
            except json.JSONDecodeError:
                break
            rows[int(row["index"])] = row
            good.append(line)
        text = "".join(good)
        if text != self.path.read_text(encoding="utf-8"):
            self.path.write_text(text, encoding="utf-8")
        return rows

    def append(self, row: dict) -> None:
        """Add one row, on disk before this returns."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with open(self.path, "a", encoding="utf-8") as f:
            f.write(json.dumps(row, sort_keys=True) + "\n")
            f.flush()
            os.fsync(f.fileno())


def columns(rows: Iterable[dict]) -> list[str]:
    """The column order of the results (see module docstring)."""
    names = set()
    for row in rows:
        names.update(row)
    return [c for c in LEADING if c in names] + sorted(names - set(LEADING))


def _column_type(values: list):
    import pyarrow as pa

    present = [v for v in values if v is not None]
    if not present:
        return pa.float64()
    if all(isinstance(v, bool) for v in present):
        return pa.bool_()
    if all(isinstance(v, int) and not isinstance(v, bool) for v in present):
        return pa.int64()
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in present):
        return pa.float64()
    return pa.string()


def _cell(value, kind):
    import pyarrow as pa

    if value is None:
        return None
    if kind == pa.string() and not isinstance(value, str):
        return json.dumps(value)
    if kind == pa.float64():
        return float(value)
    return value


def table(rows: Iterable[dict]):
    """The rows as a `pyarrow.Table` (sorted by index, typed per column)."""
    import pyarrow as pa

    rows = sorted(rows, key=lambda r: int(r["index"]))
    arrays, fields = [], []
    for name in columns(rows):
        values = [row.get(name) for row in rows]
        kind = _column_type(values)
        arrays.append(pa.array([_cell(v, kind) for v in values], type=kind))
        fields.append(pa.field(name, kind))
    return pa.Table.from_arrays(arrays, schema=pa.schema(fields))


def write_parquet(rows: Iterable[dict], path: Path) -> None:
    """`results.parquet`: one row per flight (written to a temporary name, then renamed)."""
    import pyarrow.parquet as pq

    tmp = path.with_name(path.name + ".part")
    pq.write_table(table(rows), tmp)
    os.replace(tmp, path)


def read_rows(path: Path) -> list[dict]:
    """The rows of a `results.parquet` as dicts (NaN kept as NaN, nulls as None)."""
    import pyarrow.parquet as pq

    return pq.read_table(path).to_pylist()


def ok(row: Mapping) -> bool:
    """True if the flight completed."""
    return row.get("outcome") == "completed"


def number(row: Mapping, column: str) -> float:
    """The row's value as a float (NaN when missing or null)."""
    value = row.get(column)
    return float(value) if isinstance(value, (int, float)) and not isinstance(value, bool) else math.nan

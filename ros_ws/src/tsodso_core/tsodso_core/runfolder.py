"""Run folders ``runs/<name>-<timestamp>/``: created once, appended row by row, never overwritten.

Every writer flushes each row, so a run that crashes or is interrupted keeps all it had written;
JSON files are written to a temporary name and renamed, so they are either old or complete.
"""

from __future__ import annotations

import csv
import datetime as dt
import json
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any


def new_run_dir(out_dir: str | Path, name: str, now: dt.datetime | None = None) -> Path:
    """Create a fresh run folder ``<out_dir>/<name>-YYYYmmdd-HHMMSS[-k]`` and return it."""
    stamp = (now or dt.datetime.now()).strftime("%Y%m%d-%H%M%S")
    base = Path(out_dir) / f"{name}-{stamp}"
    candidate, k = base, 1
    while True:
        try:
            candidate.mkdir(parents=True, exist_ok=False)
            return candidate
        except FileExistsError:
            k += 1
            candidate = base.with_name(f"{base.name}-{k}")


def _plain(value: Any) -> Any:
    """JSON-safe version of numpy scalars/arrays and non-finite floats (as null)."""
    if hasattr(value, "tolist"):
        value = value.tolist()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, dt.date):
        return value.isoformat()
    return value


def write_json(path: str | Path, data: Mapping[str, Any]) -> None:
    """Write ``data`` as indented JSON atomically (temporary file, then rename)."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(_plain(data), indent=2) + "\n")
    os.replace(tmp, path)


class CsvAppender:
    """Append rows to a CSV with a fixed header, flushing each batch so nothing is lost."""

    def __init__(self, path: str | Path, columns: Sequence[str]) -> None:
        self.path = Path(path)
        self.columns = list(columns)
        fresh = not self.path.exists() or self.path.stat().st_size == 0
        self._file = self.path.open("a", newline="")
        self._writer = csv.writer(self._file)
        if fresh:
            self._writer.writerow(self.columns)
            self._file.flush()

    def write_rows(self, rows: Sequence[Sequence[Any]]) -> None:
        for row in rows:
            if len(row) != len(self.columns):
                raise ValueError(
                    f"{self.path.name}: row has {len(row)} values for {len(self.columns)} columns"
                )
        self._writer.writerows(rows)
        self._file.flush()

    def close(self) -> None:
        self._file.close()

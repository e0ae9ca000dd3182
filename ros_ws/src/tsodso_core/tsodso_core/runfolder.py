"""Run folders ``runs/<name>-<timestamp>/``: created once, appended row by row, never overwritten.

Every writer flushes each row, so a run that crashes or is interrupted keeps all it had written;
JSON files are written to a temporary name and renamed, so they are either old or complete.
"""

from __future__ import annotations

import csv
import datetime as dt
import fcntl
import io
import json
import math
import os
import tempfile
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np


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


def atomic_write_bytes(path: str | Path, data: bytes, mode: int = 0o644) -> Path:
    """Write ``data`` to ``path`` atomically: a temporary file in the same folder, then rename.

    Readers see the old file or the complete new one, never a partial write; the folder is
    created if needed. This is the one atomic writer of the workspace (JSON, states, checkpoints,
    caches).
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.chmod(tmp, mode)  # mkstemp makes 0600
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return target


def write_json(path: str | Path, data: Mapping[str, Any], indent: int | None = 2) -> Path:
    """Write ``data`` as JSON atomically (numpy values and non-finite floats made plain)."""
    text = json.dumps(_plain(data), indent=indent) + "\n"
    return atomic_write_bytes(path, text.encode())


def keep_csv_rows(
    path: str | Path, columns: Sequence[str], keep: Callable[[dict[str, str]], bool]
) -> None:
    """Keep the rows of a CSV that ``keep`` accepts (a resumed run drops the rows its checkpoint
    does not cover), atomically; a file written before ``columns`` gained a column is rewritten
    with today's header (the new column empty in its old rows), so appended rows line up."""
    target = Path(path)
    if not target.is_file() or target.stat().st_size == 0:
        return
    with target.open(newline="") as fh:
        reader = csv.DictReader(fh)
        rows = list(reader)
    kept = [r for r in rows if keep(r)]
    if len(kept) == len(rows) and reader.fieldnames == list(columns):
        return
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(columns), lineterminator="\n")
    w.writeheader()
    w.writerows(kept)
    atomic_write_bytes(target, buf.getvalue().encode())


class FolderBusyError(RuntimeError):
    """Another process holds the folder's lock (:class:`FolderLock`)."""


class FolderLock:
    """An exclusive, non-blocking ``flock`` on a folder itself (no lock file is left behind):
    one writer at a time for a folder that a later run appends to (``scripts/evaluate --out``),
    where two at once would each write the days the other lacks. Released on ``release`` or
    when the process ends, however it ends."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._fd = os.open(self.path, os.O_RDONLY | os.O_DIRECTORY)
        try:
            fcntl.flock(self._fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(self._fd)
            raise FolderBusyError(f"{self.path} is being written by another process") from None

    def release(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)  # closing the descriptor drops its flock
            self._fd = -1

    def __enter__(self) -> FolderLock:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


class CsvAppender:
    """Append rows to a CSV with a fixed header, safely from several processes.

    Each batch is written under an exclusive lock and flushed, so an interrupted run keeps every
    row it wrote and hosts sharing one ``ev.csv`` never interleave. The header is written once, by
    whichever writer finds the file empty.
    """

    def __init__(self, path: str | Path, columns: Sequence[str]) -> None:
        self.path = Path(path)
        self.columns = list(columns)
        self._file = self.path.open("a", newline="")

    def write_rows(self, rows: Sequence[Sequence[Any]]) -> None:
        for row in rows:
            if len(row) != len(self.columns):
                raise ValueError(
                    f"{self.path.name}: row has {len(row)} values for {len(self.columns)} columns"
                )
        buf = io.StringIO()
        csv.writer(buf, lineterminator="\n").writerows(csv_cells(rows))
        fcntl.flock(self._file, fcntl.LOCK_EX)
        try:
            if self.path.stat().st_size == 0:
                self._file.write(",".join(self.columns) + "\n")
            self._file.write(buf.getvalue())
            self._file.flush()
        finally:
            fcntl.flock(self._file, fcntl.LOCK_UN)

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> CsvAppender:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def csv_cells(rows: Sequence[Sequence[Any]]) -> list[list[Any]]:
    """Rows as :class:`CsvAppender` writes their cells (floats as their shortest round-trip
    text), so a copy kept elsewhere (JSON) appends later to the very same bytes."""
    return [[_cell(v) for v in row] for row in rows]


def _cell(value: Any) -> Any:
    """Floats (numpy included) in their shortest round-trip form; everything else as is."""
    if isinstance(value, float | np.floating):
        return repr(float(value))
    return value

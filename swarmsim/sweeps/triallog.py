"""trials.csv: the append-only, fsync'ed log of every trial attempt, and reading it back."""

from __future__ import annotations

import csv
import errno
import io
import os
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from swarmsim.sweeps.tasks import (
    ID_COLUMNS,
    RESULT_COLUMNS,
    STATUS_COLUMNS,
    SweepError,
    Task,
    task_digests,
)


def trial_columns(meta_keys: Sequence[str], result_columns: Mapping[str, type] = RESULT_COLUMNS) -> list[str]:
    """The header of trials.csv: the meta keys, digest, seed, attempt, results, status, error."""
    cols = [*meta_keys, *ID_COLUMNS, *result_columns, *STATUS_COLUMNS]
    if len(set(cols)) != len(cols):
        raise ValueError(f"meta keys clash with the fixed trial columns: {sorted(meta_keys)}")
    return cols


def _csv_line(values: Sequence[Any]) -> str:
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow(values)
    return buf.getvalue()


def _parse_line(line: str) -> list[str] | None:
    try:
        rows = list(csv.reader([line]))
    except csv.Error:
        return None
    return rows[0] if len(rows) == 1 else None


def read_trials(path: str | os.PathLike, columns: Sequence[str] | None = None,
                repair: bool = False) -> list[dict[str, str]]:
    """The complete rows of trials.csv as dicts of strings (missing file: []).

    A torn last line (no trailing newline, or a wrong number of fields) is never parsed;
    with ``repair=True`` it is truncated away. A header other than ``columns`` or a
    malformed line before the last raises :class:`SweepError` (the file is not touched).
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        return []
    # Offsets of complete lines (each ends in a newline); bytes after the last are torn.
    starts, offset = [], 0
    while True:
        nl = data.find(b"\n", offset)
        if nl < 0:
            break
        starts.append((offset, nl))
        offset = nl + 1
    keep = offset
    if not starts:
        if repair and data:
            _truncate(path, 0)
        return []
    header = _parse_line(data[starts[0][0]:starts[0][1]].decode("utf-8", errors="replace"))
    if columns is not None and header != list(columns):
        raise SweepError(f"{path} has other columns than this sweep writes "
                         f"(another experiment or version?); use another output folder")
    parsed = []
    for i, (a, b) in enumerate(starts[1:], start=1):
        fields = _parse_line(data[a:b].decode("utf-8", errors="replace"))
        if fields is None or len(fields) != len(header):
            if i == len(starts) - 1:  # a torn last line that happens to end in a newline
                keep = a
                break
            raise SweepError(f"{path} line {i + 1} is malformed (expected {len(header)} fields); "
                             "fix or remove that line")
        parsed.append(dict(zip(header, fields)))
    if repair and keep != len(data):
        _truncate(path, keep)
    return parsed


def _truncate(path: Path, size: int) -> None:
    with open(path, "r+b") as f:
        f.truncate(size)
        f.flush()
        os.fsync(f.fileno())


class _TrialLog:
    """trials.csv open for appending, locked against a second sweep writing the same file."""

    def __init__(self, path: Path, columns: Sequence[str], fsync: bool = True):
        self.path, self.columns, self.fsync = path, list(columns), fsync
        path.parent.mkdir(parents=True, exist_ok=True)
        for _ in range(10):
            self._fd = os.open(path, os.O_RDWR | os.O_APPEND | os.O_CREAT, 0o644)
            try:
                import fcntl

                fcntl.flock(self._fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except ImportError:  # pragma: no cover - not POSIX
                break
            except OSError as exc:
                os.close(self._fd)
                if exc.errno in (errno.EAGAIN, errno.EACCES, errno.EWOULDBLOCK):
                    raise SweepError(f"another sweep is writing {path}") from None
                raise
            # Locked, but is it still the file at ``path``? A sweep that lost the lock to us may have
            # removed an empty log between our open and our lock (runner.nothing_left_if_stopped).
            try:
                same = os.path.samestat(os.fstat(self._fd), os.stat(path))
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(self._fd)
        else:
            raise SweepError(f"{path} kept being replaced while this sweep opened it; allowed: one sweep at a "
                             f"time in a folder")
        try:
            self.rows = read_trials(path, self.columns, repair=True)
            if os.fstat(self._fd).st_size == 0:
                self._write(_csv_line(self.columns))
        except BaseException:
            os.close(self._fd)
            raise

    def _write(self, text: str) -> None:
        data = text.encode("utf-8")
        try:
            while data:
                n = os.write(self._fd, data)
                data = data[n:]
            if self.fsync:
                os.fsync(self._fd)
        except OSError as exc:  # a full disk: a torn last line, which the next run repairs
            if exc.errno is None:
                raise
            raise type(exc)(exc.errno, exc.strerror, str(self.path)) from None

    def append(self, row: Mapping[str, Any]) -> None:
        self._write(_csv_line([_cell(row.get(c, "")) for c in self.columns]))

    def close(self) -> None:
        os.close(self._fd)


def _cell(v: Any) -> str:
    if isinstance(v, (float, np.floating)):
        return repr(float(v))
    if isinstance(v, (bool, np.bool_)):
        return str(bool(v))
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    return " ".join(str(v).split()) if isinstance(v, str) else str(v)


def _parse_value(text: str, kind: type):
    if kind is float:
        return float(text) if text else float("nan")
    if kind is int:
        return int(text) if text else None
    return text


def final_records(tasks: Sequence[Task], rows: Iterable[Mapping[str, str]],
                  result_columns: Mapping[str, type] = RESULT_COLUMNS) -> list[dict]:
    """One record per task (task order) from trials.csv rows, or None where not recorded.

    A record is the task's meta plus digest, seed, status (ok | failed), error, attempts
    (rows recorded for that trial) and the typed result columns (NaN for a failed trial).
    """
    by_key: dict[tuple[str, int], list[Mapping[str, str]]] = {}
    for row in rows:
        try:
            key = (row["digest"], int(row["seed"]))
        except (KeyError, ValueError):
            continue
        by_key.setdefault(key, []).append(row)
    out = []
    for task, digest in zip(tasks, task_digests(tasks)):
        key = (digest, int(task.seed))
        found = by_key.get(key)
        if not found:
            out.append(None)
            continue
        ok = next((r for r in found if r.get("status") == "ok"), None)
        rec = {**task.meta, "digest": key[0], "seed": key[1], "attempts": len(found)}
        if ok is not None:
            rec.update(status="ok", error="")
            rec.update((c, _parse_value(ok.get(c, ""), t)) for c, t in result_columns.items())
        else:
            rec.update(status="failed", error=found[-1].get("error", ""))
            rec.update((c, float("nan") if t is float else None) for c, t in result_columns.items())
        out.append(rec)
    return out


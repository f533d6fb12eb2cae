"""The sweep engine: many independent trials, resumable and lossless, on any executor.

A *task* is ``Task(config, seed, meta)``: one call ``trial_fn(config, seed)`` plus the
metadata columns that describe it in ``trials.csv``. A trial is identified by
``(config.digest(), seed)``; :func:`run_sweep` runs every task not yet recorded in
``trials.csv`` and appends one complete line per finished attempt (written with a single
``write`` on an ``O_APPEND`` descriptor, then flushed and fsync'ed), so the file is a
lossless log that survives Ctrl-C and SIGKILL:

* On start, a torn last line (no trailing newline, or a wrong number of fields: the sweep
  was killed while writing it) is truncated away, never parsed, and that trial is redone.
* A trial with a row of status ``ok`` is done. A trial that raised is written with status
  ``failed`` and a one-line ``Type: message [file:line in function]`` and retried once;
  a trial with ``max_attempts`` (2) failed rows is done, as failed. Counts carry across
  runs, so a trial that failed once before a kill gets exactly one more attempt on resume
  (``retry_failed=True`` gives recorded failures fresh attempts).
* Results are read back from ``trials.csv`` (:func:`final_records`), so a run that was
  killed and resumed summarises to exactly what an uninterrupted run gives (the summaries
  are order-independent: :func:`mean_ci` sums with :func:`math.fsum`).

Executors (:func:`make_engine`): :class:`ProcessPoolEngine` (``concurrent.futures``
process pool, workers ignore SIGINT so only the parent handles Ctrl-C; a worker that dies
breaks the pool, which is rebuilt and the trials that were in flight are re-run one at a
time to find the culprit, which alone is charged the attempt), :class:`DaskEngine` (a
``distributed.Client`` on ``tcp://HOST:PORT``) and :class:`SerialEngine` (this process,
for debugging). All three are used the same way: ``submit(fn, *args)`` returns a future,
and :class:`Completions` yields futures as they finish (``add_done_callback`` into a
queue), so the sweep loop is one code path.

Seeds: :func:`derive_seed` maps a base seed and a key (ints and strings, e.g.
``(case, row, k)``) to a 63-bit seed through :class:`numpy.random.SeedSequence`; it
depends on nothing else (not the worker count, the engine, the order of completion or
the number of trials), so trial k always gets the same seed.
"""

from __future__ import annotations

import concurrent.futures as cf
import csv
import dataclasses
import errno
import hashlib
import importlib
import io
import math
import multiprocessing
import os
import queue
import re
import select
import signal
import sys
import tempfile
import threading
import time
import traceback
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from swarmsim.config import SimConfig

__all__ = [
    "DEFAULT_TRIAL_FN",
    "RESULT_COLUMNS",
    "SUMMARY_METRICS",
    "Task",
    "SweepResult",
    "SweepError",
    "SweepInterrupted",
    "derive_seed",
    "resolve_trial_fn",
    "trial_columns",
    "run_sweep",
    "read_trials",
    "final_records",
    "summarize",
    "mean_ci",
    "make_engine",
    "SerialEngine",
    "ProcessPoolEngine",
    "DaskEngine",
    "Completions",
    "atomic_write_text",
    "atomic_write_csv",
    "atomic_savefig",
]

#: The trial function used when none is given ("module:function").
DEFAULT_TRIAL_FN = "swarmsim.simulation:run_trial"

#: Columns taken from a trial's result, with their types: the keys of ``result["metrics"]``
#: and the top-level scalars of :func:`swarmsim.simulation.run_trial`'s return value.
RESULT_COLUMNS: dict[str, type] = {
    "avg_time": float,
    "avg_error": float,
    "false_register_pct": float,
    "registered": int,
    "true_found": int,
    "false_registers": int,
    "time_per_registration": float,
    "sim_steps": int,
    "sim_time": float,
    "wall_seconds": float,
}

#: Result columns summarised by :func:`summarize` (wall_seconds is not: it differs between runs).
SUMMARY_METRICS = ("avg_time", "avg_error", "false_register_pct", "registered", "true_found",
                   "false_registers", "time_per_registration", "sim_time")

ID_COLUMNS = ("digest", "seed", "attempt")
STATUS_COLUMNS = ("status", "error")
MAX_ATTEMPTS = 2
_ERROR_MAX_CHARS = 500


class SweepError(RuntimeError):
    """The sweep cannot run or go on (unreadable trials.csv, lost cluster, ...)."""


class SweepInterrupted(KeyboardInterrupt):
    """Ctrl-C (or SIGTERM, where the caller maps it) stopped the sweep; trials.csv is intact."""

    def __init__(self, done: int, total: int, path: Path, cause: BaseException | None = None):
        super().__init__(f"interrupted with {done} of {total} trials recorded in {path}")
        self.done, self.total, self.path, self.cause = done, total, path, cause


class Task(NamedTuple):
    """One trial: ``trial_fn(config, seed)``; ``meta`` fills the leading columns of trials.csv."""

    config: SimConfig
    seed: int
    meta: dict


@dataclasses.dataclass
class SweepResult:
    """What :func:`run_sweep` did, and the final record of every task (in task order)."""

    records: list[dict]
    total: int
    skipped: int  # already done before this run
    attempts: int  # attempts run now (retries included)
    ok: int
    failed: int  # tasks whose final status is failed
    path: Path
    foreign: int = 0  # trials in trials.csv that are not among these tasks


# --------------------------------------------------------------------------
# seeds and trial functions
# --------------------------------------------------------------------------
def _key_word(part: int | str) -> int:
    if isinstance(part, (bool, np.bool_)):
        raise TypeError("seed key parts must be ints or strings, not bool")
    if isinstance(part, (int, np.integer)):
        if part < 0:
            raise ValueError(f"seed key ints must be >= 0 (got {part})")
        return int(part)
    if isinstance(part, str):
        return int.from_bytes(hashlib.sha256(part.encode()).digest()[:8], "little")
    raise TypeError(f"seed key parts must be ints or strings (got {type(part).__name__})")


def derive_seed(base_seed: int, *key: int | str) -> int:
    """The seed of the trial named by ``key`` under ``base_seed``.

    Rule: ``SeedSequence(base_seed, spawn_key=words).generate_state(1, uint64)[0] >> 1``
    where each key part becomes one word: a non-negative int as itself, a string as the
    first 8 bytes (little-endian) of its SHA-256. The result is an int in [0, 2**63).
    Example: trial k of row "4*" of case 1 is ``derive_seed(base, 1, "4*", k)``.
    """
    if isinstance(base_seed, bool) or not isinstance(base_seed, (int, np.integer)) or base_seed < 0:
        raise ValueError(f"base seed must be an integer >= 0 (got {base_seed!r})")
    words = tuple(_key_word(p) for p in key)
    state = np.random.SeedSequence(int(base_seed), spawn_key=words).generate_state(1, np.uint64)
    return int(state[0]) >> 1


_RESOLVED: dict[str, Callable] = {}


def resolve_trial_fn(spec: str | Callable) -> Callable:
    """A callable from ``"package.module:function"`` (imported here), or the callable itself."""
    if callable(spec):
        return spec
    if not isinstance(spec, str) or spec.count(":") != 1:
        raise ValueError(f"trial function must be 'module:function' (got {spec!r})")
    fn = _RESOLVED.get(spec)
    if fn is None:
        module_name, _, attr = spec.partition(":")
        if not module_name or not attr:
            raise ValueError(f"trial function must be 'module:function' (got {spec!r})")
        obj: Any = importlib.import_module(module_name)
        for part in attr.split("."):
            obj = getattr(obj, part)
        if not callable(obj):
            raise ValueError(f"{spec} is not callable")
        fn = _RESOLVED[spec] = obj
    return fn


def format_error(exc: BaseException) -> str:
    """``Type: message [file:line in function]`` on one line (innermost frame), at most 500 chars."""
    msg = " ".join(str(exc).split())
    text = f"{type(exc).__name__}: {msg}" if msg else type(exc).__name__
    frames = traceback.extract_tb(exc.__traceback__) if exc.__traceback__ is not None else []
    if frames:
        f = frames[-1]
        text += f" [{os.path.basename(f.filename)}:{f.lineno} in {f.name}]"
    return text[:_ERROR_MAX_CHARS]


def _execute(trial_fn: str | Callable, config: SimConfig, seed: int,
             columns: Mapping[str, type] = RESULT_COLUMNS) -> dict:
    """Run one trial where it is scheduled; never raises an Exception (KeyboardInterrupt passes).

    Returns ``{"ok": True, "values": {column: value}}`` or ``{"ok": False, "error": str}``.
    """
    start = time.perf_counter()
    try:
        result = resolve_trial_fn(trial_fn)(config, seed)
        wall = time.perf_counter() - start
        if not isinstance(result, Mapping):
            raise TypeError(f"trial function returned {type(result).__name__}, not a dict")
        flat = dict(result.get("metrics", {}))
        flat.update((k, v) for k, v in result.items() if k != "metrics")
        flat.setdefault("wall_seconds", wall)
        missing = [c for c in columns if c not in flat]
        if missing:
            raise ValueError(f"trial result lacks {', '.join(missing)}")
        values = {}
        for name, kind in columns.items():
            v = flat[name]
            values[name] = float("nan") if v is None and kind is float else kind(v)
        return {"ok": True, "values": values}
    except (Exception, SystemExit) as exc:  # noqa: BLE001 - every trial error is data
        return {"ok": False, "error": format_error(exc)}


# --------------------------------------------------------------------------
# executors
# --------------------------------------------------------------------------
class Completions:
    """Futures of any kind (concurrent.futures or distributed), yielded as they finish.

    ``add(future)`` may be called while iterating; :meth:`next` waits at most ``poll``
    seconds at a time, so Ctrl-C is handled promptly.
    """

    def __init__(self, poll: float = 0.2):
        self._done: queue.SimpleQueue = queue.SimpleQueue()
        self._pending: set = set()
        self.poll = poll

    def add(self, future) -> None:
        self._pending.add(future)
        future.add_done_callback(self._done.put)

    def __len__(self) -> int:
        return len(self._pending)

    def next(self):
        while True:
            try:
                fut = self._done.get(timeout=self.poll)
            except queue.Empty:
                continue
            if fut in self._pending:
                self._pending.discard(fut)
                return fut

    def __iter__(self) -> Iterator:
        while self._pending:
            yield self.next()

    def pending(self) -> list:
        return list(self._pending)


class SerialEngine:
    """Runs each trial in this process when submitted (``--workers 0``): for debugging."""

    capacity = 1
    window = 1
    name = "this process"

    def submit(self, fn, *args) -> cf.Future:
        fut: cf.Future = cf.Future()
        fut.set_running_or_notify_cancel()
        try:
            fut.set_result(fn(*args))
        except Exception as exc:  # noqa: BLE001
            fut.set_exception(exc)
        return fut

    def is_pool_crash(self, exc: BaseException) -> bool:
        return False

    def cancel(self, futures: Iterable) -> None:
        pass

    def close(self, abort: bool = False) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close(abort=exc[0] is not None)


def _worker_init(parent_pid: int | None = None) -> None:
    # Ctrl-C goes to the whole process group; only the parent should react to it.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if parent_pid:
        threading.Thread(target=_exit_with_parent, args=(parent_pid,), daemon=True,
                         name="swarmsim-parent-watch").start()


def _exit_with_parent(pid: int) -> None:
    """Exit this worker when the sweep's process dies (SIGKILL leaves no one to stop us)."""
    try:
        fd = os.pidfd_open(pid)  # Linux >= 5.3: readable once the process has exited
        select.select([fd], [], [])
    except (AttributeError, OSError):
        while True:
            time.sleep(1.0)
            try:
                os.kill(pid, 0)
            except ProcessLookupError:
                break
            except PermissionError:
                pass
    os._exit(1)


def default_workers() -> int:
    """CPUs this process may run on (``os.sched_getaffinity``), else ``os.cpu_count()``."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def default_start_method() -> str:
    """``forkserver`` where available (fork-safe with threads in the parent), else ``spawn``."""
    return "forkserver" if "forkserver" in multiprocessing.get_all_start_methods() else "spawn"


class ProcessPoolEngine:
    """A ``concurrent.futures.ProcessPoolExecutor`` that is rebuilt when a worker dies.

    start_method: "forkserver" (default on Linux), "spawn" or "fork". The parent has
    threads (progress bar, the pool's own manager thread), so plain fork risks deadlocks.
    preload: modules the forkserver imports once, so each worker starts with them loaded.
    """

    name = "process pool"

    def __init__(self, workers: int | None = None, start_method: str | None = None,
                 preload: Sequence[str] = ()):
        self.workers = workers or default_workers()
        self.capacity = self.workers
        self.start_method = start_method or default_start_method()
        self._ctx = multiprocessing.get_context(self.start_method)
        if self.start_method == "forkserver" and preload:
            self._ctx.set_forkserver_preload(list(preload))
        self._pool: cf.ProcessPoolExecutor | None = None
        self.restarts = 0

    def _new_pool(self) -> cf.ProcessPoolExecutor:
        return cf.ProcessPoolExecutor(max_workers=self.workers, mp_context=self._ctx,
                                      initializer=_worker_init, initargs=(os.getpid(),))

    def submit(self, fn, *args) -> cf.Future:
        if self._pool is None:
            self._pool = self._new_pool()
        try:
            return self._pool.submit(fn, *args)
        except cf.process.BrokenProcessPool:
            self._discard_pool()
            self.restarts += 1
            self._pool = self._new_pool()
            return self._pool.submit(fn, *args)

    def is_pool_crash(self, exc: BaseException) -> bool:
        return isinstance(exc, cf.process.BrokenProcessPool)

    def cancel(self, futures: Iterable) -> None:
        for f in futures:
            f.cancel()

    def _discard_pool(self, abort: bool = False) -> None:
        pool, self._pool = self._pool, None
        if pool is None:
            return
        if abort:
            # Running trials would otherwise finish first (minutes); stop them now.
            for proc in list(getattr(pool, "_processes", {}).values()):
                try:
                    proc.terminate()
                except Exception:  # noqa: BLE001 - already gone
                    pass
        pool.shutdown(wait=True, cancel_futures=True)

    def close(self, abort: bool = False) -> None:
        self._discard_pool(abort=abort)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close(abort=exc[0] is not None)


_CLUSTER_RE = re.compile(r"^tcp://(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9](?:[A-Za-z0-9.-]*[A-Za-z0-9])?):(\d{1,5})$")


def check_cluster_address(address: str) -> str:
    """Return ``address`` if it reads ``tcp://HOST:PORT`` (port 1-65535), else raise ValueError."""
    m = _CLUSTER_RE.match(address)
    if not m or not 1 <= int(m.group(2)) <= 65535:
        raise ValueError(f"{address!r} is not an address of the form tcp://HOST:PORT (port 1-65535)")
    return address


class DaskEngine:
    """Trials on a Dask ``distributed`` cluster; workers need swarmsim (and the trial module)."""

    name = "Dask cluster"

    def __init__(self, address: str | None = None, client=None, timeout: float = 10.0):
        from distributed import Client

        if client is None:
            check_cluster_address(address)
            self._client, self._owned = Client(address, timeout=timeout, set_as_default=False), True
        else:
            self._client, self._owned = client, False
        self.address = address or client.scheduler.address
        nthreads = self._client.nthreads()
        self.capacity = max(1, sum(nthreads.values()))

    def submit(self, fn, *args):
        return self._client.submit(fn, *args, pure=False)

    def is_pool_crash(self, exc: BaseException) -> bool:
        return False

    def cancel(self, futures: Iterable) -> None:
        futures = list(futures)
        if futures:
            try:
                self._client.cancel(futures)
            except Exception:  # noqa: BLE001 - the cluster may be gone already
                pass

    def close(self, abort: bool = False) -> None:
        if self._owned:
            try:
                self._client.close(timeout=5)
            except Exception:  # noqa: BLE001
                pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close(abort=exc[0] is not None)


def make_engine(workers: int | None = None, cluster: str | None = None, **kwargs):
    """The executor for ``--workers N`` (0: this process) or ``--cluster tcp://HOST:PORT``."""
    if cluster:
        return DaskEngine(cluster, **kwargs)
    if workers == 0:
        return SerialEngine()
    return ProcessPoolEngine(workers, **kwargs)


def _is_cancellation(exc: BaseException) -> bool:
    import asyncio

    return isinstance(exc, (cf.CancelledError, asyncio.CancelledError)) or type(exc).__name__ in (
        "FutureCancelledError", "CancelledError")


# --------------------------------------------------------------------------
# trials.csv
# --------------------------------------------------------------------------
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
        self._fd = os.open(path, os.O_RDWR | os.O_APPEND | os.O_CREAT, 0o644)
        try:
            import fcntl

            fcntl.flock(self._fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except ImportError:  # pragma: no cover - not POSIX
            pass
        except OSError as exc:
            os.close(self._fd)
            if exc.errno in (errno.EAGAIN, errno.EACCES, errno.EWOULDBLOCK):
                raise SweepError(f"another sweep is writing {path}") from None
            raise
        try:
            self.rows = read_trials(path, self.columns, repair=True)
            if os.fstat(self._fd).st_size == 0:
                self._write(_csv_line(self.columns))
        except BaseException:
            os.close(self._fd)
            raise

    def _write(self, text: str) -> None:
        data = text.encode("utf-8")
        while data:
            n = os.write(self._fd, data)
            data = data[n:]
        if self.fsync:
            os.fsync(self._fd)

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
    for task in tasks:
        key = (task.config.digest(), int(task.seed))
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


# --------------------------------------------------------------------------
# the sweep
# --------------------------------------------------------------------------
def _progress_bar(progress, total: int, initial: int, desc: str):
    """A tqdm bar on stderr (off when stderr is not a TTY), a callable, or None."""
    if progress is True:
        from tqdm.auto import tqdm

        return tqdm(total=total, initial=initial, desc=desc, unit="trial", file=sys.stderr,
                    disable=not sys.stderr.isatty(), dynamic_ncols=True, smoothing=0.05,
                    postfix={"failed": 0})
    return None


def run_sweep(tasks: Sequence[Task], out_csv: str | os.PathLike,
              trial_fn: str | Callable = DEFAULT_TRIAL_FN, executor=None,
              progress: bool | Callable[[int, int, int], None] | None = None, *,
              max_attempts: int = MAX_ATTEMPTS, retry_failed: bool = False,
              result_columns: Mapping[str, type] = RESULT_COLUMNS, fsync: bool = True,
              window: int | None = None, fail_fast: int | None = 10,
              desc: str = "trials") -> SweepResult:
    """Run every task not yet done in ``out_csv`` (trials.csv) and return all final records.

    tasks: ``Task(config, seed, meta)``; every meta has the same keys, which lead the CSV.
    trial_fn: ``"module:function"`` (resolved in the worker) or a picklable callable
        ``fn(config, seed) -> dict`` shaped like :func:`swarmsim.simulation.run_trial`.
    executor: an engine from :func:`make_engine` (the caller closes it), or None for a
        process pool over all CPUs (closed here).
    progress: True for a tqdm bar on stderr (trials done, failures, ETA; hidden when
        stderr is not a TTY), a callable ``progress(done, failed, total)`` called after
        every recorded trial, or None.
    window: futures in flight at once (default twice the executor's capacity), so a
        Ctrl-C or crash loses at most that many running trials.
    fail_fast: stop with :class:`SweepError` when this many attempts have failed and none
        has succeeded in this run (a broken trial function would otherwise mark every
        trial failed); the failures stay recorded, ``retry_failed=True`` reruns them.

    Raises :class:`SweepInterrupted` on Ctrl-C after cancelling what is pending (trials.csv
    stays complete), :class:`SweepError` if trials.csv cannot be used or the cluster is lost.
    """
    tasks = list(tasks)
    out_csv = Path(out_csv)
    if not tasks:
        raise ValueError("no tasks")
    meta_keys = list(tasks[0].meta)
    for t in tasks:
        if list(t.meta) != meta_keys:
            raise ValueError(f"every task needs the same meta keys {meta_keys} (got {list(t.meta)})")
    columns = trial_columns(meta_keys, result_columns)
    keys = [(t.config.digest(), int(t.seed)) for t in tasks]
    if len(set(keys)) != len(keys):
        raise ValueError("two tasks share a (config digest, seed): each trial must be unique")
    if max_attempts < 1:
        raise ValueError("max_attempts must be >= 1")

    log = _TrialLog(out_csv, columns, fsync=fsync)
    owned = executor is None
    engine = ProcessPoolEngine() if owned else executor
    try:
        ok_keys, failures = set(), {}
        for row in log.rows:
            try:
                k = (row["digest"], int(row["seed"]))
            except (KeyError, ValueError):
                continue
            if row.get("status") == "ok":
                ok_keys.add(k)
            elif not retry_failed:
                failures[k] = failures.get(k, 0) + 1
        task_keys = set(keys)
        foreign = len((ok_keys | set(failures)) - task_keys)
        todo: list[tuple[int, int]] = []  # (task index, attempt)
        done_before = 0
        for i, k in enumerate(keys):
            if k in ok_keys or failures.get(k, 0) >= max_attempts:
                done_before += 1
            else:
                todo.append((i, failures.get(k, 0) + 1))
        todo.reverse()  # pop() from the end = task order

        bar = _progress_bar(progress, len(tasks), done_before, desc)
        n_done, n_failed_final, n_attempts, n_ok_now = done_before, 0, 0, 0
        completions = Completions()
        in_flight: dict[Any, tuple[int, int, bool]] = {}
        suspects: list[tuple[int, int]] = []  # in flight when a worker died
        limit = window or getattr(engine, "window", None) or max(2, 2 * int(getattr(engine, "capacity", 1)))

        def record(i: int, attempt: int, outcome: dict) -> bool:
            """Append the attempt's row; True if the trial is now done."""
            nonlocal n_done, n_failed_final, n_ok_now
            task = tasks[i]
            row = {**task.meta, "digest": keys[i][0], "seed": keys[i][1], "attempt": attempt}
            if outcome["ok"]:
                row.update(outcome["values"], status="ok", error="")
            else:
                row.update(status="failed", error=outcome["error"])
            log.append(row)
            n_ok_now += bool(outcome["ok"])
            if fail_fast and not n_ok_now and n_attempts >= fail_fast:
                raise SweepError(f"the first {n_attempts} trial attempts all failed (last: {outcome['error']}); "
                                 "stopped. Fix the cause and rerun with --retry-failed (retry_failed=True)")
            finished = outcome["ok"] or attempt >= max_attempts
            if finished:
                n_done += 1
                n_failed_final += 0 if outcome["ok"] else 1
                if bar is not None:
                    if not outcome["ok"]:
                        bar.set_postfix(failed=n_failed_final, refresh=False)
                    bar.update(1)
                elif callable(progress):
                    progress(n_done, n_failed_final, len(tasks))
            return finished

        def submit(i: int, attempt: int, alone: bool = False) -> None:
            fut = engine.submit(_execute, trial_fn, tasks[i].config, tasks[i].seed, result_columns)
            in_flight[fut] = (i, attempt, alone)
            completions.add(fut)

        try:
            while todo or suspects or in_flight:
                if suspects:
                    if not in_flight:  # a worker died: re-run its suspects one at a time
                        submit(*suspects.pop(), alone=True)
                else:
                    while todo and len(in_flight) < limit:
                        submit(*todo.pop())
                fut = completions.next()
                i, attempt, alone = in_flight.pop(fut)
                exc = cf.CancelledError() if fut.cancelled() else fut.exception()
                if exc is None:
                    outcome = fut.result()
                elif engine.is_pool_crash(exc) and not alone:
                    suspects.append((i, attempt))  # not charged: maybe another trial's crash
                    continue
                elif _is_cancellation(exc):
                    raise SweepError(f"the executor cancelled a trial ({format_error(exc)}); "
                                     "rerun the same command to resume")
                else:
                    outcome = {"ok": False, "error": format_error(exc)}
                n_attempts += 1
                if not record(i, attempt, outcome):
                    (suspects if alone else todo).append((i, attempt + 1))
        except KeyboardInterrupt as exc:
            engine.cancel(list(in_flight))
            if isinstance(engine, ProcessPoolEngine):
                engine.close(abort=True)  # else running trials would finish first
            raise SweepInterrupted(n_done, len(tasks), out_csv, cause=exc) from None
        except BaseException:
            engine.cancel(list(in_flight))
            raise
        finally:
            if bar is not None:
                bar.close()
    finally:
        log.close()
        if owned:
            engine.close()

    records = final_records(tasks, read_trials(out_csv, columns), result_columns)
    n_ok = sum(1 for r in records if r is not None and r["status"] == "ok")
    n_failed = sum(1 for r in records if r is not None and r["status"] == "failed")
    return SweepResult(records=records, total=len(tasks), skipped=done_before, attempts=n_attempts,
                       ok=n_ok, failed=n_failed, path=out_csv, foreign=foreign)



# --------------------------------------------------------------------------
# summaries and atomic outputs
# --------------------------------------------------------------------------
def mean_ci(values: Iterable[float], confidence: float = 0.95) -> tuple[float, float, int]:
    """(mean, half-width of the Student-t confidence interval, n) of the finite values.

    NaN values (e.g. the average time of a trial with no registration) are left out; the
    half-width is NaN for n < 2 and the mean NaN for n = 0. Sums use math.fsum, so the
    result does not depend on the order of the values.
    """
    xs = [float(v) for v in values if v is not None and math.isfinite(float(v))]
    n = len(xs)
    if n == 0:
        return float("nan"), float("nan"), 0
    mean = math.fsum(xs) / n
    if n < 2:
        return mean, float("nan"), 1
    from scipy.stats import t

    var = math.fsum((x - mean) ** 2 for x in xs) / (n - 1)
    half = float(t.ppf(0.5 + confidence / 2, n - 1)) * math.sqrt(var / n)
    return mean, half, n


def summarize(records: Sequence[Mapping | None], group_by: Sequence[str],
              metrics: Sequence[str] = SUMMARY_METRICS) -> list[dict]:
    """Per configuration (records sharing ``group_by`` values and digest), in first-seen order.

    Each row: the group_by values, digest, ``trials`` (records), ``done`` (recorded),
    ``ok``, ``failed``, then per metric ``<m>_mean``, ``<m>_ci95`` and ``<m>_n`` (the
    finite values used) over the ok trials; plus ``false_register_pct_pooled`` (100 *
    all false registers / all registrations) when those columns are present.
    """
    groups: dict[tuple, list[Mapping | None]] = {}
    heads: dict[tuple, Mapping] = {}
    for rec in records:
        if rec is None:
            continue
        key = (*(rec[k] for k in group_by), rec["digest"])
        groups.setdefault(key, []).append(rec)
        heads.setdefault(key, rec)
    rows = []
    for key, recs in groups.items():
        ok = [r for r in recs if r["status"] == "ok"]
        row: dict[str, Any] = {k: heads[key][k] for k in group_by}
        row.update(digest=key[-1], trials=len(recs), ok=len(ok), failed=len(recs) - len(ok))
        for m in metrics:
            mean, half, n = mean_ci(r.get(m) for r in ok)
            row[f"{m}_mean"], row[f"{m}_ci95"], row[f"{m}_n"] = mean, half, n
        if ok and "false_registers" in ok[0] and "registered" in ok[0]:
            total = sum(int(r["registered"] or 0) for r in ok)
            false = sum(int(r["false_registers"] or 0) for r in ok)
            row["false_register_pct_pooled"] = 100.0 * false / total if total else float("nan")
        rows.append(row)
    return rows


def _atomic_replace(path: Path, write: Callable[[Path], None]) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp's 0600 -> what open() would give
        write(Path(tmp))
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` to a temporary file beside ``path``, then rename it into place."""
    _atomic_replace(Path(path), lambda tmp: tmp.write_text(text, encoding="utf-8"))


def atomic_write_csv(path: str | os.PathLike, columns: Sequence[str], rows: Iterable[Mapping]) -> None:
    """A CSV (floats as repr, NaN as ``nan``, missing as empty) written atomically."""
    lines = [_csv_line(columns)]
    lines += [_csv_line([_cell(r.get(c, "")) if r.get(c) is not None else "" for c in columns]) for r in rows]
    atomic_write_text(path, "".join(lines))


def atomic_savefig(fig, path: str | os.PathLike, **kwargs) -> None:
    """``fig.savefig`` (format from the suffix) to a temporary file, then rename into place."""
    fmt = Path(path).suffix.lstrip(".") or "png"
    _atomic_replace(Path(path), lambda tmp: fig.savefig(tmp, format=fmt, **kwargs))

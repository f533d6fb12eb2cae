"""What a sweep runs: tasks, their trial function, and the outcome of one attempt."""

from __future__ import annotations

import dataclasses
import importlib
import os
import time
import traceback
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, NamedTuple

from swarmsim.config import SimConfig

#: The trial function used when none is given ("module:function").
DEFAULT_TRIAL_FN = "swarmsim.loop.simulation:run_trial"

#: Columns taken from a trial's result, with their types: the keys of ``result["metrics"]``
#: and the top-level scalars of :func:`swarmsim.loop.simulation.run_trial`'s return value
#: (``swarmsim.analysis.metrics`` defines each metric; later metrics follow the first seven).
RESULT_COLUMNS: dict[str, type] = {
    "avg_time": float,
    "avg_error": float,
    "false_register_pct": float,
    "registered": int,
    "true_found": int,
    "false_registers": int,
    "time_per_registration": float,
    "time_last_per_registration": float,
    "time_all_found": float,
    "found_fraction": float,
    "duplicates": int,
    "wall_band_found_pct": float,
    "interior_found_pct": float,
    "sim_steps": int,
    "sim_time": float,
    "wall_seconds": float,
}

#: Result columns summarised by :func:`summarize` (wall_seconds is not: it differs between runs).
SUMMARY_METRICS = ("avg_time", "avg_error", "false_register_pct", "registered", "true_found",
                   "false_registers", "time_per_registration", "sim_time", "time_last_per_registration",
                   "time_all_found", "found_fraction", "duplicates", "wall_band_found_pct", "interior_found_pct")

ID_COLUMNS = ("digest", "seed", "attempt")
STATUS_COLUMNS = ("status", "error")
MAX_ATTEMPTS = 2
#: The largest counts the sweep commands' flags take. A sweep's task list is built in memory
#: before its first trial (about 0.6 kB and 15 us a trial), so an unbounded count would grow
#: memory until the process is killed, with no bar shown. 100000 trials per row, grid point or
#: candidate is 1000 times the paper's 100; the full tables at that count, 1.8 million trials,
#: build in about 30 s and 1 GB, and no command may ask for more than MAX_SWEEP_TRIALS in all.
MAX_TRIALS = 100_000
MAX_SWEEP_TRIALS = 2_000_000
#: Worker processes: a pool starts one per trial in flight, up to this many.
MAX_WORKERS = 1024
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


def task_digests(tasks) -> list[str]:
    """``task.config.digest()`` of each task. The tasks of a sweep share a few config objects
    (one per row or grid point) and a digest hashes the whole config, so each object is hashed
    once: a list of a million tasks is keyed in a second, not in minutes."""
    memo: dict[int, str] = {}
    out = []
    for task in tasks:
        digest = memo.get(id(task.config))
        if digest is None:
            digest = memo[id(task.config)] = task.config.digest()
        out.append(digest)
    return out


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


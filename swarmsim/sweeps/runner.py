"""The sweep loop: every task not yet recorded, on any engine, with retries and a progress bar."""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import os
import sys
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from swarmsim.sweeps.engines import Completions, ProcessPoolEngine, _is_cancellation
from swarmsim.sweeps.tasks import (
    DEFAULT_TRIAL_FN,
    MAX_ATTEMPTS,
    RESULT_COLUMNS,
    SweepError,
    SweepInterrupted,
    SweepResult,
    Task,
    _execute,
    format_error,
    task_digests,
)
from swarmsim.sweeps.triallog import (
    _TrialLog,
    final_records,
    read_trials,
    trial_columns,
)
from swarmsim.ui import signals


def progress_bar(total: int, desc: str, unit: str = "trial", initial: int = 0, **kwargs):
    """A tqdm bar on stderr, hidden when stderr is not a TTY (a log file, a test, a pipe): the
    sweeps' bar, and the benchmarks' (their rounds, worlds or trials)."""
    from tqdm.auto import tqdm

    return tqdm(total=total, initial=initial, desc=desc, unit=unit, file=sys.stderr,
                disable=not sys.stderr.isatty(), dynamic_ncols=True, smoothing=0.05, **kwargs)


def _progress_bar(progress, total: int, initial: int, desc: str):
    """A tqdm bar on stderr (off when stderr is not a TTY), a callable, or None."""
    if progress is True:
        return progress_bar(total, desc, initial=initial, postfix={"failed": 0})
    return None


def run_sweep(tasks: Sequence[Task], out_csv: str | os.PathLike,
              trial_fn: str | Callable = DEFAULT_TRIAL_FN, executor=None,
              progress: bool | Callable[[int, int, int], None] | None = None, *,
              max_attempts: int = MAX_ATTEMPTS, retry_failed: bool = False,
              result_columns: Mapping[str, type] = RESULT_COLUMNS, fsync: bool = True,
              window: int | None = None, fail_fast: int | None = 10,
              desc: str = "trials", fail_fast_flag: str | None = None) -> SweepResult:
    """Run every task not yet done in ``out_csv`` (trials.csv) and return all final records.

    tasks: ``Task(config, seed, meta)``; every meta has the same keys, which lead the CSV.
    trial_fn: ``"module:function"`` (resolved in the worker) or a picklable callable
        ``fn(config, seed) -> dict`` shaped like :func:`swarmsim.loop.simulation.run_trial`.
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
        0 or None: never stop; every failure is recorded and the sweep goes on to the end.
    fail_fast_flag: the command-line flag that set ``fail_fast``, named in the error.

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
    keys = [(digest, int(t.seed)) for digest, t in zip(task_digests(tasks), tasks)]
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
                by = f"{fail_fast_flag} {fail_fast}" if fail_fast_flag else f"fail_fast={fail_fast}"
                never = f" ({fail_fast_flag} 0 never stops)" if fail_fast_flag else ""
                raise SweepError(f"stopped by {by}: the first {n_attempts} trial attempts all failed (last: "
                                 f"{outcome['error']}); fix the cause and rerun with "
                                 f"{'--retry-failed' if fail_fast_flag else 'retry_failed=True'}{never}")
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
                    lost = getattr(engine, "lost", lambda: None)()
                    raise SweepError(f"{lost or f'the executor cancelled a trial ({format_error(exc)})'}; every trial "
                                     f"recorded before is kept; rerun the same command to resume")
                else:
                    outcome = {"ok": False, "error": format_error(exc)}
                n_attempts += 1
                if not record(i, attempt, outcome):
                    (suspects if alone else todo).append((i, attempt + 1))
        except KeyboardInterrupt as exc:
            from swarmsim.ui import signals  # noqa: PLC0415 - the CLIs' signal handling

            signals.acknowledge()  # handled here: the clean-up below is not interrupted again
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




def report_stopped_sweep(prefix: str, exc: BaseException, recorded: Sequence[os.PathLike | str]) -> int:
    """The one stderr line of a sweep command that Ctrl-C or SIGTERM stopped, and its exit
    status (130 / 143). ``exc`` is the sweep's :class:`SweepInterrupted`, or the interruption
    that came between sweeps or while the outputs were written; ``recorded`` are the trial
    logs of the command's sweeps that ran to their end (kept for the rerun that resumes)."""
    sweep = exc if isinstance(exc, SweepInterrupted) else None
    status = signals.exit_status(sweep.cause or sweep if sweep else exc)
    what = signals.describe(status)
    earlier = ", ".join(map(str, recorded))
    if sweep is not None and sweep.path.exists():
        line = f"{what} {' '.join(str(sweep).split()).removeprefix('interrupted ')}; rerun the same command to resume"
    elif sweep is not None and earlier:
        line = (f"{what} before a trial of {sweep.path} was recorded; the trials in {earlier} are kept; "
                "rerun the same command to resume")
    elif sweep is not None:
        line = f"{what} before any trial was recorded; nothing was written"
    elif earlier:
        line = f"{what} while writing the outputs; every trial run is recorded in {earlier}; rerun the same command to finish"
    else:
        line = f"{what} before the sweep started; nothing was written"
    print(f"{prefix}: {line}", file=sys.stderr)
    return status


def report_write_failure(prefix: str, exc: OSError) -> int:
    """One line for an output a sweep could not write while it ran (a full disk, a folder made
    read-only), and exit status 1: every trial recorded before stays in trials.csv (a torn last
    line is repaired when the sweep resumes)."""
    what = exc.filename or "an output"
    print(f"{prefix}: error: cannot write {what} ({exc.strerror or type(exc).__name__}); every trial recorded "
          f"before is kept; free space or fix the folder, then rerun the same command to resume", file=sys.stderr)
    return 1


def _remove_if_unheld_and_empty(log: Path, columns: Sequence[str] | None) -> None:
    """Remove ``log`` if it holds no trial and no other sweep holds its lock. Two sweeps started
    at once into one folder both find no log; the one that loses the lock must not remove the
    log the other has just created and is writing (it did: the winner's trials went to an
    unlinked file, and it ended 0 with an empty summary)."""
    fd = os.open(log, os.O_RDWR)
    try:
        try:
            import fcntl

            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except ImportError:  # pragma: no cover - not POSIX: no lock to ask
            pass
        except OSError:
            return  # another sweep writes it
        if not read_trials(log, columns):
            log.unlink()
    finally:
        os.close(fd)


@contextlib.contextmanager
def nothing_left_if_stopped(log: Path, columns: Sequence[str] | None = None):
    """Around a sweep into ``log``: makes its folder, and if the sweep stops (Ctrl-C, an error)
    before it records a trial, removes the log it created and the folder it made, so that an
    interrupted command that ran nothing writes nothing."""
    log = Path(log)
    created, fresh = not log.parent.exists(), not log.exists()
    try:
        log.parent.mkdir(parents=True, exist_ok=True)
        yield
    except BaseException:
        try:
            if fresh and log.exists():
                _remove_if_unheld_and_empty(log, columns)
        except (OSError, SweepError):
            pass
        if created:
            try:
                log.parent.rmdir()
            except OSError:
                pass
        raise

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

from swarmsim.sweeps.engines import (
                                     Completions,
                                     DaskEngine,
                                     ProcessPoolEngine,
                                     SerialEngine,
                                     check_cluster_address,
                                     default_workers,
                                     make_engine,
)
from swarmsim.sweeps.files import atomic_savefig, atomic_write_csv, atomic_write_text, folder_problem, output_problem
from swarmsim.sweeps.runner import progress_bar, run_sweep
from swarmsim.sweeps.seeds import derive_seed
from swarmsim.sweeps.stats import mean_ci, summarize
from swarmsim.sweeps.tasks import (
                                     DEFAULT_TRIAL_FN,
                                     MAX_SWEEP_TRIALS,
                                     MAX_TRIALS,
                                     MAX_WORKERS,
                                     RESULT_COLUMNS,
                                     SUMMARY_METRICS,
                                     SweepError,
                                     SweepInterrupted,
                                     SweepResult,
                                     Task,
                                     format_error,
                                     resolve_trial_fn,
)
from swarmsim.sweeps.triallog import final_records, read_trials, trial_columns

__all__ = [
    "check_cluster_address",
    "default_workers",
    "format_error",
    "DEFAULT_TRIAL_FN",
    "MAX_SWEEP_TRIALS",
    "MAX_TRIALS",
    "MAX_WORKERS",
    "RESULT_COLUMNS",
    "SUMMARY_METRICS",
    "Task",
    "SweepResult",
    "SweepError",
    "SweepInterrupted",
    "derive_seed",
    "resolve_trial_fn",
    "trial_columns",
    "progress_bar",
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
    "folder_problem",
    "output_problem",
]

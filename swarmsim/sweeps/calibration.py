"""Calibrate the paper preset's open values against Table 1's row 4*: ``python -m swarmsim.sweeps.calibration``.

The paper gives the form of its filters and its stabilisation but not their thresholds. The
``paper`` preset (``swarmsim.presets``) fixes the paper's rules and leaves these open values:

- the CUSUM thresholds Ū and L̄ (Eq. 9), in the log-likelihood units of Eq. 6 (σ²/2B each);
- the Kalman Q (Eq. 2), as a factor on (max |g'| x step length)^2, Section 2.1's definition;
- the stabilisation rule of Section 4 ("if the estimated position of the target stabilizes"):
  the ``window`` of consecutive estimates that must agree within ``tolerance`` (the register's
  least size stays at the 3 samples a fit needs: a larger one is this project's own rule);
- where each solution of Eq. 19 starts (``locating.warm_start``): from the register's
  f-weighted centre, or from the swarm's previous estimate.

Each candidate of a grid over them runs ``--trials`` trials of case 1 row 4* (20 targets,
50 time units, 4 swarms of 8, divide) and is scored by

    loss = sum over (fleet-wide time per registration, average error, false registers %)
           of log(ours / paper)^2,

all three together, on the same seeds for every candidate. ``--windows`` and ``--tolerances`` replace the
stabilisation rule's part of the grid, ``--entry-thresholds`` and ``--exit-thresholds`` (Ū and |L̄|, in
log-likelihood units) the thresholds' part; Q's and the start's stay. ``--config FILE`` starts every
candidate from other readings of the paper's rules (e.g. ``[locating] fresh_data = true``, or
``reset_on_return = true``), so that a reading is calibrated as the preset's own was, never only
checked at the preset's values; the keys the grid or the row sets may not be given. The ``--top`` best are run again
on ``--confirm`` fresh seeds and the best of those is the answer, printed as the preset's
values. Trials go through the sweep runner (``trials.csv`` and ``confirm.csv`` in ``--out``,
resumable: rerun the same command after a kill). Nothing here is checked against any other row:
that is the tables sweep's job (``python -m swarmsim.experiments tables --preset paper``).

Bounds: at most 10000 candidates in the grid and 100000 trials per candidate (``--trials``,
``--confirm``), at most 2000000 trials in either stage. Exit status: 0 done, 1 the sweep could
not go on (every first attempt failed, an unusable trials.csv), 2 bad input (one line, nothing
written), 130 Ctrl-C, 143 SIGTERM (the trials recorded so far are kept; rerun to resume).
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import sys
from pathlib import Path

from swarmsim.config import SimConfig, first_key_set, with_overrides
from swarmsim.presets import PAPER_RULES, _merge
from swarmsim.schema import SEED_SPEC, Bounds, OneLineParser, Spec, arg_type, count_arg, spec_of
from swarmsim.sweeps.engines import ProcessPoolEngine, default_workers
from swarmsim.sweeps.files import atomic_write_csv, atomic_write_text, output_folder_arg, sweep_outputs_problem
from swarmsim.sweeps.runner import nothing_left_if_stopped, report_stopped_sweep, report_write_failure, run_sweep
from swarmsim.sweeps.seeds import derive_seed
from swarmsim.sweeps.stats import mean_ci
from swarmsim.sweeps.tables import paper_rows, table_config
from swarmsim.sweeps.tasks import (MAX_SWEEP_TRIALS, MAX_TRIALS, MAX_WORKERS, RESULT_COLUMNS, SweepError,
                                   SweepInterrupted, Task)
from swarmsim.sweeps.triallog import trial_columns
from swarmsim.ui import signals

PROG = "python -m swarmsim.sweeps.calibration"
SIGMA = 10.0 ** (-10.5 / 20.0)
LLR = SIGMA**2 / (2 * 0.1)
#: The grid (values in the units of the module docstring).
GRID = {
    "U_llr": (6.0, 8.0, 10.0),
    "L_llr": (4.5, 6.0, 8.0),
    "Q_factor": (1.0, 4.0),
    "window": (6, 8, 10, 12, 15),
    "tolerance": (0.01, 0.015, 0.02, 0.03),
    "warm_start": (False, True),
}
#: A CUSUM threshold of the grid, Ū or |L̄| (``U_llr``, ``L_llr``), as ``--entry-thresholds`` and
#: ``--exit-thresholds`` take it: no config field holds it in these units.
THRESHOLD_UNITS = Spec("threshold", "float", False, Bounds(gt=0.0, le=1e4, unit="log-likelihood units"))
METRICS = ("time_per_registration", "avg_error", "false_register_pct")
#: The most candidates a grid may have (the default grid has 720): each is a config built before
#: the first trial.
MAX_CANDIDATES = 10_000
#: The logs in --out (appended, resumable) and the files written from them at the end.
LOGS = {"grid": "trials.csv", "confirm": "confirm.csv"}
OUTPUTS = ("calibration.csv", "calibration.json")
TASK_META = ("stage", "candidate", "trial")
PAPER_KEYS = {"time_per_registration": "avg_time", "avg_error": "avg_error", "false_register_pct": "false_register_pct"}


def candidate_overrides(c: dict, reading: dict | None = None) -> dict:
    """The config values of one candidate: the paper's rules, ``reading``'s values (``--config``)
    and the candidate's open values, each over the one before."""
    from swarmsim.loop.simulation import filter_params

    rules = _merge(PAPER_RULES, reading or {})
    base = with_overrides(SimConfig(), rules)
    q = filter_params(base).Q * c["Q_factor"]
    return _merge(rules, {"filters": {"U_bar": c["U_llr"] * LLR, "L_bar": -c["L_llr"] * LLR, "Q": q},
                                "locating": {"window": c["window"], "tolerance": c["tolerance"],
                                             "warm_start": bool(c["warm_start"])}})


def candidates(grid: dict = GRID) -> list[dict]:
    keys = list(GRID)
    return [dict(zip(keys, values)) for values in itertools.product(*(grid[k] for k in keys))]


def parse_values(text: str, key: str | Spec) -> tuple:
    """``"3,4,6"`` -> (3, 4, 6): each item parsed and range-checked by the config field ``key``'s
    own declaration (or by the :class:`~swarmsim.schema.Spec` given; ``schema.arg_type``);
    ValueError naming the bad part and what is allowed."""
    spec = key if isinstance(key, Spec) else spec_of(SimConfig, key)
    one = arg_type(spec)
    plural = spec.allowed().replace("an integer", "integers", 1).replace("a finite number", "numbers", 1)
    values = []
    for part in text.split(","):
        try:
            values.append(one(part.strip()))
        except argparse.ArgumentTypeError as e:
            raise ValueError(f"{str(e).partition('; allowed: ')[0]}; allowed: a comma-separated list of {plural}") from None
    return tuple(dict.fromkeys(values))


def _label(c: dict) -> str:
    return ",".join(f"{k}={c[k]:g}" for k in GRID)


def tasks_for(cands: list[dict], trials: int, base_seed: int, stage: str, reading: dict | None = None) -> list[Task]:
    row = table_config(SimConfig(), 1, "4*")
    tasks = []
    for c in cands:
        cfg = with_overrides(row, candidate_overrides(c, reading))
        for k in range(trials):
            tasks.append(Task(cfg, derive_seed(base_seed, "calibration", stage, k), {"stage": stage,
                                                                                    "candidate": _label(c),
                                                                                    "trial": k}))
    return tasks


def score(records: list[dict], paper: dict) -> dict[str, dict]:
    """Per candidate: the three metrics' means and the loss."""
    by: dict[str, list[dict]] = {}
    for r in records:
        if r is not None and r["status"] == "ok":
            by.setdefault(r["candidate"], []).append(r)
    out = {}
    for label, recs in by.items():
        means = {m: mean_ci(r[m] for r in recs)[0] for m in METRICS}
        loss = sum(math.log(max(means[m], 1e-3) / paper[PAPER_KEYS[m]]) ** 2 for m in METRICS)
        out[label] = {**means, "loss": loss, "n": len(recs)}
    return out


def _size_problem(search: dict, args) -> str | None:
    """Why the grid or a stage is too large to build its task list (one line), or None."""
    n = math.prod(len(search[k]) for k in GRID)
    if n > MAX_CANDIDATES:
        sizes = " x ".join(f"{len(search[k])} {k}" for k in GRID)
        return (f"argument --windows/--tolerances/--entry-thresholds/--exit-thresholds: the grid has "
                f"{sizes} = {n} candidates; allowed: at most {MAX_CANDIDATES}")
    for flag, count, trials in (("--trials", n, args.trials), ("--top/--confirm", min(args.top, n), args.confirm)):
        if count * trials > MAX_SWEEP_TRIALS:
            return (f"argument {flag}: {count} candidates x {trials} trials is {count * trials} trials; "
                    f"allowed: at most {MAX_SWEEP_TRIALS} trials in a stage")
    return None


#: Keys a --config file may not set: the grid's own, and the row's (Table 1's row 4*).
GRID_KEYS = ("filters.U_bar", "filters.L_bar", "filters.Q", "locating.window", "locating.tolerance",
             "locating.warm_start")


def reading_problem(reading: dict) -> str | None:
    """Why a --config file's values cannot be calibrated (one line), or None. Its ``preset`` key,
    if any, must be the paper's; the candidates' configs are checked by their declarations."""
    from swarmsim.config import ConfigError
    from swarmsim.sweeps.tables import ROW_KEYS

    preset = reading.pop("preset", "paper")
    if preset != "paper":
        return f"--config: preset {preset!r}; allowed: \"paper\" or no preset key (this calibrates the paper preset)"
    key = first_key_set(reading, (*GRID_KEYS, *ROW_KEYS))
    if key is not None:
        return (f"--config: key {key!r} is set by each candidate of the calibration; allowed: any key but "
                f"{', '.join((*GRID_KEYS, *ROW_KEYS))}")
    try:
        with_overrides(table_config(SimConfig(), 1, "4*"), _merge(PAPER_RULES, reading)).validate()
    except ConfigError as e:
        return f"--config: {e}"
    return None


def _sweep(tasks: list[Task], path: Path, engine, args, desc: str):
    with nothing_left_if_stopped(path):  # a Ctrl-C at once writes nothing, as in the tables command
        return run_sweep(tasks, path, executor=engine, progress=not args.quiet, desc=desc)


def main(argv=None) -> int:
    """Entry point; returns the exit status (0 done, 1 the sweep could not go on, 2 bad input,
    130 Ctrl-C, 143 SIGTERM)."""
    with signals.handled():
        return _main(argv)


def _main(argv) -> int:
    p = OneLineParser(prog=PROG, description=__doc__.split("\n\n")[0])
    p.add_argument("--trials", type=count_arg(1, MAX_TRIALS), default=40,
                   help=f"trials per candidate in the grid, at most {MAX_TRIALS} (default 40)")
    p.add_argument("--top", type=count_arg(1, MAX_CANDIDATES), default=5,
                   help="candidates confirmed on fresh seeds (default 5)")
    p.add_argument("--confirm", type=count_arg(1, MAX_TRIALS), default=100,
                   help=f"trials per confirmed candidate, at most {MAX_TRIALS} (default 100)")
    p.add_argument("--seed", type=arg_type(SEED_SPEC), default=0, help="base seed (default 0)")
    p.add_argument("--workers", type=count_arg(1, MAX_WORKERS), default=None,
                   help=f"worker processes, at most {MAX_WORKERS} (default: the CPUs available)")
    p.add_argument("--out", type=output_folder_arg, default="results/calibration", help="output folder (default results/calibration)")
    p.add_argument("--windows", default=",".join(map(str, GRID["window"])),
                   help="the stabilisation windows of the grid, comma-separated (default %(default)s)")
    p.add_argument("--tolerances", default=",".join(f"{t:g}" for t in GRID["tolerance"]),
                   help="the stabilisation tolerances of the grid, comma-separated (default %(default)s)")
    p.add_argument("--entry-thresholds", default=",".join(f"{u:g}" for u in GRID["U_llr"]),
                   help="the CUSUM entry thresholds Ū of the grid, in log-likelihood units, comma-separated "
                        "(default %(default)s)")
    p.add_argument("--exit-thresholds", default=",".join(f"{u:g}" for u in GRID["L_llr"]),
                   help="the CUSUM exit thresholds |L̄| of the grid, in log-likelihood units, comma-separated "
                        "(default %(default)s)")
    p.add_argument("--config", metavar="FILE",
                   help="TOML file of config values every candidate starts from, over the paper's rules: a "
                        "reading of the paper to calibrate (e.g. [locating] fresh_data = true); the grid's keys "
                        "and the row's may not be set, and a preset key must be \"paper\"")
    p.add_argument("--quiet", action="store_true")
    args = p.parse_args(argv)
    from swarmsim.ui.experiments import UsageError, load_overrides

    try:
        reading = load_overrides(args.config)
    except UsageError as e:
        p.error(str(e))
    problem = reading_problem(reading)
    if problem:
        p.error(problem)
    search = dict(GRID)
    for flag, key, spec in (("--windows", "window", "locating.window"),
                            ("--tolerances", "tolerance", "locating.tolerance"),
                            ("--entry-thresholds", "U_llr", THRESHOLD_UNITS),
                            ("--exit-thresholds", "L_llr", THRESHOLD_UNITS)):
        try:
            search[key] = parse_values(getattr(args, flag[2:].replace("-", "_")), spec)
        except ValueError as e:
            p.error(f"argument {flag}: {e}")
    problem = _size_problem(search, args)
    if problem:
        p.error(problem)
    out = Path(args.out)
    problem = sweep_outputs_problem(out, {name: trial_columns(TASK_META, RESULT_COLUMNS) for name in LOGS.values()},
                                    OUTPUTS)
    if problem:
        p.error(f"argument --out: {problem}")
    paper = next(r for r in paper_rows() if r["case"] == 1 and r["row"] == "4*")
    cands = candidates(search)
    recorded: list[Path] = []
    try:
        with ProcessPoolEngine(args.workers or default_workers()) as engine:
            grid = _sweep(tasks_for(cands, args.trials, args.seed, "grid", reading), out / LOGS["grid"], engine, args,
                          "calibration: grid")
            recorded.append(grid.path)
            scores = score(grid.records, paper)
            best = sorted(scores, key=lambda k: scores[k]["loss"])[:args.top]
            chosen = [c for c in cands if _label(c) in best]
            confirm = _sweep(tasks_for(chosen, args.confirm, args.seed, "confirm", reading), out / LOGS["confirm"], engine,
                             args, "calibration: confirm")
            recorded.append(confirm.path)
        confirmed = score(confirm.records, paper)
        winner = min(confirmed, key=lambda k: confirmed[k]["loss"])
        rows = [{"stage": "grid", "candidate": k, **v} for k, v in sorted(scores.items(), key=lambda kv: kv[1]["loss"])]
        rows += [{"stage": "confirm", "candidate": k, **v}
                 for k, v in sorted(confirmed.items(), key=lambda kv: kv[1]["loss"])]
        atomic_write_csv(out / OUTPUTS[0], ["stage", "candidate", *METRICS, "loss", "n"], rows)
        c = next(c for c in cands if _label(c) == winner)
        result = {"paper_row": {k: paper[PAPER_KEYS[k]] for k in METRICS}, "chosen": c,
                  "confirmed": confirmed[winner], "reading": reading,
                  "preset_values": candidate_overrides(c, reading)}
        atomic_write_text(out / OUTPUTS[1], json.dumps(result, indent=1, default=float))
    except SweepInterrupted as e:
        return report_stopped_sweep(PROG, e, recorded)
    except SweepError as e:
        print(f"{PROG}: error: {' '.join(str(e).split())}", file=sys.stderr)
        return 1
    except OSError as e:
        if signals.interrupted() is not None:
            return report_stopped_sweep(PROG, e, recorded)
        return report_write_failure(PROG, e)
    except (KeyboardInterrupt, Exception) as e:
        # An extension may turn a KeyboardInterrupt into another error (pybind11's ImportError).
        if not isinstance(e, KeyboardInterrupt) and signals.interrupted() is None:
            raise
        return report_stopped_sweep(PROG, e, recorded)
    print(json.dumps(result, default=float))
    return 0


if __name__ == "__main__":
    # The entry of python -m swarmsim.experiments: a signal during start-up is one line too, and
    # the exit status survives an interruption handled inside an extension's code.
    raise SystemExit(signals.entry(PROG, lambda: main))

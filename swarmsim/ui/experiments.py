"""``python -m swarmsim.experiments tables|scaling``: the command line of the paper's experiments.

The experiments themselves (tasks, trial functions, summaries, figures) are
:mod:`swarmsim.sweeps.tables` and :mod:`swarmsim.sweeps.scaling`; this module parses the
flags, checks every input before anything is written, runs the sweeps and maps
outcomes to exit statuses: 0 every trial ok, 1 the sweep could not go on (an unusable
trials.csv, a lost cluster, or ``--fail-fast N``: the first N attempts all failed), 2 bad input,
3 finished with failed trials (recorded in the CSV; the last line counts them), 130 Ctrl-C,
143 SIGTERM. Every failure is one stderr line.
"""

from __future__ import annotations

import argparse
import dataclasses
import re
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path

from swarmsim.config import PRESET_NAMES, ConfigError, SimConfig, apply_preset, first_key_set, with_overrides
from swarmsim.schema import OneLineParser, arg_type, count_arg, spec_of
from swarmsim.ui import signals
from swarmsim.sweeps import (
    DEFAULT_TRIAL_FN,
    MAX_SWEEP_TRIALS,
    MAX_TRIALS,
    MAX_WORKERS,
    RESULT_COLUMNS,
    DaskEngine,
    ProcessPoolEngine,
    SerialEngine,
    SweepError,
    SweepInterrupted,
    SweepResult,
    Task,
    check_cluster_address,
    default_workers,
    resolve_trial_fn,
    run_sweep,
    trial_columns,
)
from swarmsim.sweeps import scaling as scaling_experiment
from swarmsim.sweeps.files import output_folder_arg, read_toml_file, sweep_outputs_problem
from swarmsim.sweeps.runner import nothing_left_if_stopped, report_stopped_sweep, report_write_failure
from swarmsim.sweeps import tables as tables_experiment
from swarmsim.sweeps.scaling import (DEFAULT_TARGET_MARGIN, DETECTION_COLUMNS, DETECTION_META, DETECTION_TRIAL_FN,
                                     DIAMETER_COLUMNS, DIAMETER_META, DIAMETER_TRIAL_FN, GRIDS,
                                     DEFAULT_CALIBRATION_TIME, DEFAULT_CALIBRATION_TRIALS, DEFAULT_CAP, DEFAULT_POINTS,
                                     DEFAULT_WARMUP, MAX_POINTS, RESERVED_KEYS, SCALING_OUTPUTS,
                                     calibration_tasks, detection_tasks, grid_points, scaling_base, scaling_summary,
                                     write_scaling_outputs)
from swarmsim.sweeps.tables import (PAPER_SETUP, ROW_KEYS, ROW_LABELS, parse_rows, table_outputs, table_tasks,
                                    write_table_outputs)

PROG = "python -m swarmsim.experiments"
COMMANDS = ("tables", "scaling")  # subcommands of build_parser


#: --fail-fast's default: a sweep whose first 10 attempts all fail stops.
DEFAULT_FAIL_FAST = 10
#: Exit status of a sweep that ran to its end with some trials failed (recorded in the CSV).
EXIT_FAILED_TRIALS = 3


class UsageError(ValueError):
    """Bad command-line input: reported as one line, exit status 2."""

# --------------------------------------------------------------------------
# command line
# --------------------------------------------------------------------------
class _OneLineParser(OneLineParser):
    """The one-line errors name the flag alone, and a missing command lists the commands."""

    def one_line(self, message: str) -> str:
        message = re.sub(r"^argument (\S+?)(/\S+)?: ", r"\1: ", super().one_line(message))
        if message.endswith("required: COMMAND"):
            message += f"; allowed: {', '.join(COMMANDS)}"
        return message


def _cases_arg(text: str) -> list[int]:
    allowed = "comma-separated case numbers from 1,2"
    parts = [p.strip() for p in text.split(",")]
    if not parts or any(p not in ("1", "2") for p in parts):
        raise argparse.ArgumentTypeError(f"{text!r} is not allowed; allowed: {allowed}")
    return sorted(set(int(p) for p in parts))


def _rows_arg(text: str) -> list[str]:
    try:
        return parse_rows(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def _cluster_arg(text: str) -> str:
    try:
        return check_cluster_address(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(f"{e}; allowed: tcp://HOST:PORT of a Dask scheduler") from None


def add_sweep_arguments(p: argparse.ArgumentParser, default_out: str = "results",
                        default_preset: str = PRESET_NAMES[0]) -> None:
    """The flags every sweep experiment shares (--trials is the experiment's own)."""
    other = next(name for name in PRESET_NAMES if name != default_preset)
    words = {"swarmsim": "this project's", "paper": "the paper's, as it states it"}
    p.add_argument("--preset", choices=PRESET_NAMES, default=None,
                   help=f"the algorithm: {default_preset} (default, {words[default_preset]}) or {other} "
                        f"({words[other]}); --config values override it")
    p.add_argument("--out", type=output_folder_arg, default=None, metavar="DIR",
                   help=f"output folder; nothing is written outside it (default: {default_out}, or "
                        f"{default_out}-{other} with --preset {other})")
    p.set_defaults(default_out=default_out, default_preset=default_preset)
    tables = ", ".join(f"[{f.name}]" for f in dataclasses.fields(SimConfig)
                       if dataclasses.is_dataclass(f.default_factory))  # MISSING for plain fields: not one
    p.add_argument("--config", metavar="FILE",
                   help=f"TOML file overriding model parameters for the whole sweep (top-level keys and {tables} "
                        f"tables; python -m swarmsim.config lists every key)")
    p.add_argument("--workers", type=count_arg(0, MAX_WORKERS, " (0: run trials in this process)"),
                   metavar="N", help=f"worker processes, at most {MAX_WORKERS} (default: the CPUs available, here "
                                     f"{default_workers()}; 0: run in this process, for debugging)")
    p.add_argument("--cluster", type=_cluster_arg, metavar="tcp://HOST:PORT",
                   help="run the trials on this Dask scheduler instead of local processes "
                        "(its workers need swarmsim installed)")
    p.add_argument("--seed", type=count_arg(0, None), default=0, metavar="BASE",
                   help="base seed; trial k of a row always gets the same seed derived from it (default: 0)")
    p.add_argument("--retry-failed", action="store_true",
                   help="give trials recorded as failed two fresh attempts")
    p.add_argument("--fail-fast", type=count_arg(0, None, " (0: never stop)"), default=DEFAULT_FAIL_FAST,
                   metavar="N", help="stop (exit status 1) when the first N trial attempts of a sweep all fail, "
                                     "a sign of a broken install or trial function; 0: never stop, record every "
                                     "failure and go on (default: %(default)s)")
    p.add_argument("--trial-fn", default=DEFAULT_TRIAL_FN, metavar="MODULE:FUNCTION",
                   help="the trial function fn(config, seed) -> dict, importable on every worker "
                        "(default: %(default)s)")
    p.add_argument("--quiet", action="store_true", help="no progress bar and no closing message")


def build_parser() -> argparse.ArgumentParser:
    parser = _OneLineParser(prog=PROG, description="Sweeps that reproduce the paper's experiments.",
                            allow_abbrev=False)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND",
                                parser_class=_OneLineParser)
    t = sub.add_parser("tables", allow_abbrev=False, formatter_class=argparse.RawDescriptionHelpFormatter,
                       help="Tables 1-2 and Figures 4-5 (Section 5)",
                       description=tables_experiment.__doc__)
    t.add_argument("--trials", type=count_arg(1, MAX_TRIALS), default=100, metavar="N",
                   help=f"trials per row, at most {MAX_TRIALS} (default: %(default)s, as in the paper)")
    t.add_argument("--cases", type=_cases_arg, default=[1, 2], metavar="1,2",
                   help="cases to run: 1 (20 targets, time limit 50), 2 (5 targets, time limit 200); default both")
    t.add_argument("--rows", type=_rows_arg, default=list(ROW_LABELS), metavar="LABELS",
                   help=f"rows to run, comma-separated from {','.join(ROW_LABELS)}: the swarm count, "
                        "* for divide-and-conquer, e.g. 4*,4,16 (quote it in a shell); default all")
    add_sweep_arguments(t)
    t.set_defaults(handler=_tables_command)
    add_scaling_parser(sub)
    return parser


def load_overrides(path: str | None) -> dict:
    """The TOML file's contents (``{}`` for None); UsageError naming --config otherwise."""
    if path is None:
        return {}
    try:
        return read_toml_file(path)
    except ValueError as e:
        raise UsageError(f"--config: {e}") from None


def resolve_preset_and_out(args, overrides: dict) -> dict:
    """The overrides with the preset (--preset, which wins over the file's ``preset`` key), and
    ``args.out`` set to its default for that preset when not given."""
    default = getattr(args, "default_preset", PRESET_NAMES[0])
    if args.preset is not None:
        overrides = {**overrides, "preset": args.preset}
    overrides.setdefault("preset", default)
    preset = overrides["preset"]
    if args.out is None:
        args.out = args.default_out if preset == default else f"{args.default_out}-{preset}"
    return overrides


def base_config(overrides: dict, reserved: Sequence[str] = ()) -> SimConfig:
    """The paper's setup with ``overrides`` applied (a ``preset`` key first); ``reserved`` dotted
    keys may not be set."""
    key = first_key_set(overrides, reserved)
    if key is not None:
        raise UsageError(f"--config: key {key!r} is set by each row of this experiment; "
                         f"allowed: any key but {', '.join(reserved)}")
    try:
        setup = with_overrides(SimConfig(), PAPER_SETUP)
        preset = overrides.get("preset")
        if preset is not None:
            setup = apply_preset(setup, preset)
        cfg = with_overrides(setup, {k: v for k, v in overrides.items() if k != "preset"})
    except ConfigError as e:
        raise UsageError(f"--config: {e}") from None
    return cfg


def _validate(tasks: Sequence[Task], flags: Mapping[str, str] | None = None) -> None:
    """UsageError for the first task config off its declarations, naming the flag that set the
    value (``flags``: dotted config key -> flag) or else --config."""
    seen = set()
    for task in tasks:
        if id(task.config) in seen:
            continue
        seen.add(id(task.config))
        try:
            task.config.validate()
        except ConfigError as e:
            keys = [k for k in (e.key, *e.related) if k]
            # Every flag a rule between fields involves: --arena 1 leaves no room for the default margin.
            named = list(dict.fromkeys(flags[k] for k in keys if flags and k in flags))
            raise UsageError(f"{'/'.join(named) or '--config'}: {e}") from None


def _check_trial_fn(spec: str) -> None:
    try:
        resolve_trial_fn(spec)
    except Exception as e:  # noqa: BLE001 - any import failure is a usage error here
        if signals.interrupted():  # Ctrl-C inside the import, turned into an ImportError by it
            raise KeyboardInterrupt() from None
        raise UsageError(f"--trial-fn: cannot use {spec!r} ({type(e).__name__}: {e}); "
                         "allowed: an importable MODULE:FUNCTION") from None


def _make_engine(args):
    if args.cluster:
        if args.workers is not None:
            raise UsageError("--workers: not allowed with --cluster (the cluster's workers run the trials)")
        try:
            return DaskEngine(args.cluster)
        except Exception as e:  # noqa: BLE001 - connection failures of any kind
            raise UsageError(f"--cluster: cannot connect to {args.cluster} ({type(e).__name__}: {e}); "
                             "allowed: the tcp://HOST:PORT of a running Dask scheduler") from None
    if args.workers == 0:
        return SerialEngine()
    preload = [args.trial_fn.partition(":")[0]] if isinstance(args.trial_fn, str) else []
    return ProcessPoolEngine(args.workers or default_workers(), preload=preload)


def check_outputs(out: Path, logs: Mapping[str, Sequence[str] | None], outputs: Sequence[str] = ()) -> None:
    """UsageError unless the command can write its files in ``out`` (see
    :func:`swarmsim.sweeps.files.sweep_outputs_problem`): found before the sweep, not after it."""
    problem = sweep_outputs_problem(out, logs, outputs)
    if problem:
        raise UsageError(f"--out: {problem}")


def run_cli_sweep(args, tasks: Sequence[Task], desc: str, *, trial_fn: str | None = None,
                  result_columns: dict[str, type] = RESULT_COLUMNS, csv_name: str = "trials.csv",
                  outputs: Sequence[str] = ()) -> SweepResult:
    """Run ``tasks`` for a CLI command: checks, engine, progress bar, signals; raises UsageError.

    Everything that can be wrong with the input is checked before ``args.out`` is created.
    ``trial_fn`` (default ``args.trial_fn``), ``result_columns`` and ``csv_name`` (the log in
    ``args.out``) let one command run several sweeps (e.g. ``scaling``: diameters.csv, trials.csv);
    ``outputs`` names the files the command writes in ``args.out`` from the records afterwards.
    """
    trial_fn = trial_fn or args.trial_fn
    _validate(tasks)
    _check_trial_fn(trial_fn)
    out = Path(args.out)
    trials_csv = out / csv_name
    columns = trial_columns(list(tasks[0].meta), result_columns)
    check_outputs(out, {csv_name: columns}, outputs)
    with _make_engine(args) as engine, nothing_left_if_stopped(trials_csv, columns):
        result = run_sweep(tasks, trials_csv, trial_fn=trial_fn, executor=engine,
                           progress=not args.quiet, retry_failed=args.retry_failed, desc=desc,
                           result_columns=result_columns, fail_fast=args.fail_fast,
                           fail_fast_flag="--fail-fast")
    args.recorded = [*getattr(args, "recorded", []), result]
    return result


def _tables_command(args) -> int:
    overrides = resolve_preset_and_out(args, load_overrides(args.config))
    base = base_config(overrides, reserved=ROW_KEYS)
    tasks = table_tasks(base, args.cases, args.rows, args.trials, args.seed)
    result = run_cli_sweep(args, tasks, desc="tables", outputs=table_outputs(args.cases))
    written = write_table_outputs(args.out, result.records, args.cases, args.trials, args.seed, overrides)
    if not args.quiet:
        ran = f"{result.total - result.skipped} run now, {result.skipped} already done"
        print(f"{result.total} trials ({ran}); wrote "
              + ", ".join(str(p) for p in [result.path, *written]), file=sys.stderr)
        if result.foreign:
            print(f"note: {result.path} also holds {result.foreign} trials of other rows or settings "
                  "(kept, not summarised)", file=sys.stderr)
    return _failed_trials_status(args, [result])


def _failed_trials_status(args, results: Sequence[SweepResult]) -> int:
    """0, or EXIT_FAILED_TRIALS with a last line counting the failed trials (printed even with --quiet)."""
    failed = sum(r.failed for r in results)
    if not failed:
        return 0
    total = sum(r.total for r in results)
    where = ", ".join(f"{r.failed} in {r.path}" for r in results if r.failed)
    print(f"{PROG} {args.command}: finished with {failed} of {total} trials failed ({where}; their errors are in "
          "the error column; --retry-failed reruns them); exit status 3", file=sys.stderr)
    return EXIT_FAILED_TRIALS


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit status (0 ok, 1 sweep error or --fail-fast, 2 bad input,
    3 finished with failed trials, 130 interrupted, 143 terminated)."""
    with signals.handled():
        return _main(argv)


def _main(argv: Sequence[str] | None) -> int:
    command, args = "?", None
    try:
        parser = build_parser()
        try:
            args = parser.parse_args(argv)
        except SystemExit as e:  # bad flags (one line already printed) or --help
            return e.code if isinstance(e.code, int) else 2
        command = args.command
        return args.handler(args)
    except UsageError as e:
        print(f"{PROG} {command}: error: {_one_line(e)}", file=sys.stderr)
        return 2
    except SweepInterrupted as e:
        return report_stopped_sweep(f"{PROG} {command}", e, [r.path for r in getattr(args, "recorded", [])])
    except SweepError as e:
        print(f"{PROG} {command}: error: {_one_line(e)}", file=sys.stderr)
        return 1
    except OSError as e:  # an output that could not be written once the sweep ran (the checks came first)
        if signals.interrupted() is not None:
            return report_stopped_sweep(f"{PROG} {command}", e, [r.path for r in getattr(args, "recorded", [])])
        return report_write_failure(f"{PROG} {command}", e)
    except (KeyboardInterrupt, Exception) as e:
        # An extension may turn a KeyboardInterrupt into another error (pybind11's ImportError).
        if not isinstance(e, KeyboardInterrupt) and signals.interrupted() is None:
            raise
        recorded = getattr(args, "recorded", []) if command != "?" else []
        return report_stopped_sweep(f"{PROG} {command}", e, [r.path for r in recorded])


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())




# --------------------------------------------------------------------------
# command line (a subcommand of python -m swarmsim.experiments)
# --------------------------------------------------------------------------
def add_scaling_parser(sub) -> argparse.ArgumentParser:
    """Add the ``scaling`` subcommand to ``sub`` (the experiments' subparsers)."""
    s = sub.add_parser("scaling", allow_abbrev=False, formatter_class=argparse.RawDescriptionHelpFormatter,
                       help="Figures 7 and 10: time to detection against swarm diameter (Section 6)",
                       description=scaling_experiment.__doc__)
    field = lambda key, **kw: arg_type(spec_of(SimConfig, key), **kw)  # noqa: E731 - ranges of the config's fields
    s.add_argument("--rs", type=field("sensor.rs"), default=3.0, metavar="R",
                   help="target sensing radius r_s, sensor.rs's range (default: %(default)s, as in Figure 7)")
    s.add_argument("--agents", type=field("n_agents", tighten={"ge": 2}), default=16, metavar="N",
                   help="agents in the swarm, n_agents's range but >= 2 (default: %(default)s, as in Figure 7)")
    s.add_argument("--trials", type=count_arg(1, MAX_TRIALS), default=200, metavar="N",
                   help=f"detection trials per grid point, at most {MAX_TRIALS} (default: %(default)s)")
    s.add_argument("--consensus", type=field("locating.consensus", scale=100.0, unit="%"),
                   default=0.25, metavar="PCT", help="percent of the swarm at b = 1 that switches (default: 25)")
    s.add_argument("--grid", choices=GRIDS, default="diagonal",
                   help="diagonal: C_r and l_r together along 2-12 x 0.2-0.7; full: their product (default: diagonal)")
    s.add_argument("--points", type=count_arg(2, MAX_POINTS), metavar="K",
                   help=f"points on the diagonal (default 11), or per side of the full grid (default 6); at most "
                        f"{MAX_POINTS}, and the grid's points x (--trials + --calibration-trials) at most "
                        f"{MAX_SWEEP_TRIALS}")
    s.add_argument("--cap", type=field("duration"), default=DEFAULT_CAP,
                   metavar="T", help="time cap of a detection trial, duration's range (default: %(default)s)")
    s.add_argument("--warmup", type=field("start.warmup"), default=DEFAULT_WARMUP,
                   metavar="T", help="time each detection trial flocks with its sensors at 0 before the clock "
                                     "starts; a trial lasts T + --cap (default: %(default)s)")
    s.add_argument("--arena", type=field("arena_size"), default=20.0, metavar="L",
                   help="arena side, arena_size's range (default: %(default)s)")
    s.add_argument("--target-margin", type=field("sensor.target_margin"),
                   default=DEFAULT_TARGET_MARGIN, metavar="M",
                   help="targets keep this distance from the walls; A_field = (L - 2M)^2 "
                        "(default: %(default)s, A_field = 256)")
    s.add_argument("--calibration-trials", type=count_arg(1, MAX_TRIALS),
                   default=DEFAULT_CALIBRATION_TRIALS, metavar="N",
                   help=f"target-free runs per grid point measuring D, at most {MAX_TRIALS} (default: %(default)s)")
    s.add_argument("--calibration-time", type=field("duration"),
                   default=DEFAULT_CALIBRATION_TIME, metavar="T",
                   help="length of a calibration run; D is averaged over its second half (default: %(default)s)")
    # Section 6 is about the paper's algorithm: its preset by default (our homing in on sensing
    # agents, above all, would detect the targets Eq. 22 says a wide swarm misses).
    add_sweep_arguments(s, default_out="results/scaling", default_preset="paper")
    s.set_defaults(handler=_scaling_command, trial_fn=DETECTION_TRIAL_FN)
    return s


#: The config keys the scaling flags set (a value off its range names the flag, not --config).
SCALING_FLAGS = {"sensor.rs": "--rs", "n_agents": "--agents", "locating.consensus": "--consensus",
                 "arena_size": "--arena", "sensor.target_margin": "--target-margin"}
DETECTION_FLAGS = {**SCALING_FLAGS, "duration": "--warmup/--cap", "start.warmup": "--warmup"}
CALIBRATION_FLAGS = {**SCALING_FLAGS, "duration": "--calibration-time"}


def _check_sweep_size(args) -> None:
    """UsageError when the two sweeps together would ask for more than MAX_SWEEP_TRIALS trials,
    before the grid or a task is built."""
    side = DEFAULT_POINTS[args.grid] if args.points is None else args.points
    points = side * side if args.grid == "full" else side
    each = args.trials + args.calibration_trials
    if points * each > MAX_SWEEP_TRIALS:
        grid = f"{side} x {side} = {points}" if args.grid == "full" else str(points)
        raise UsageError(f"--points/--trials/--calibration-trials: {grid} grid points x ({args.trials} + "
                         f"{args.calibration_trials}) trials is {points * each} trials; allowed: at most "
                         f"{MAX_SWEEP_TRIALS} trials in all")


def _scaling_command(args) -> int:
    started = time.perf_counter()
    _check_sweep_size(args)
    overrides = resolve_preset_and_out(args, load_overrides(args.config))
    base = scaling_base(base_config(overrides, reserved=RESERVED_KEYS), args.rs, args.agents,
                        args.consensus, args.cap, args.arena, args.target_margin, args.warmup)
    points = grid_points(args.grid, args.points)
    det = detection_tasks(base, points, args.trials, args.seed)
    cal = calibration_tasks(base, points, args.calibration_trials, args.calibration_time, args.seed)
    _validate(det, DETECTION_FLAGS)
    _validate(cal, CALIBRATION_FLAGS)
    _check_trial_fn(args.trial_fn)
    out = Path(args.out)
    check_outputs(out, {"diameters.csv": trial_columns(list(DIAMETER_META), DIAMETER_COLUMNS),
                                   "trials.csv": trial_columns(list(DETECTION_META), DETECTION_COLUMNS)},
                  SCALING_OUTPUTS)
    cal_result = run_cli_sweep(args, cal, desc="scaling: diameters", trial_fn=DIAMETER_TRIAL_FN,
                               result_columns=DIAMETER_COLUMNS, csv_name="diameters.csv", outputs=SCALING_OUTPUTS)
    det_result = run_cli_sweep(args, det, desc="scaling: detection", result_columns=DETECTION_COLUMNS,
                               outputs=SCALING_OUTPUTS)
    summary = scaling_summary(cal_result.records, det_result.records, points, rs=args.rs,
                              p=args.consensus, arena=args.arena, cap=args.cap, agents=args.agents,
                              trials=args.trials, calibration_trials=args.calibration_trials,
                              calibration_time=args.calibration_time, grid=args.grid, base_seed=args.seed,
                              overrides=overrides, target_margin=args.target_margin, warmup=args.warmup)
    written = write_scaling_outputs(out, summary)
    if not args.quiet:
        for result in (cal_result, det_result):
            ran = f"{result.total - result.skipped} run now, {result.skipped} already done"
            print(f"{result.path}: {result.total} trials ({ran})", file=sys.stderr)
        t = summary["totals"]
        fmt = lambda x: "n/a" if x is None else f"{x:.3g}"
        above = summary["above_bound"]
        print(f"detected {t['detected']}/{t['ok']} within the cap {args.cap:g} (after a {args.warmup:g} warm-up; "
              f"{above['detected']} of the {above['trials']} trials with D above the bound); D_opt: simulated "
              f"{fmt(summary['D_opt_sim'])}, theory {fmt(summary['D_opt_theory'])}; tau {fmt(summary['tau'])}; "
              f"{time.perf_counter() - started:.0f} s; wrote " + ", ".join(str(p) for p in written),
              file=sys.stderr)
    return _failed_trials_status(args, [cal_result, det_result])

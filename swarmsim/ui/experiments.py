"""``python -m swarmsim.experiments tables|scaling``: the command line of the paper's experiments.

The experiments themselves (tasks, trial functions, summaries, figures) are
:mod:`swarmsim.sweeps.tables` and :mod:`swarmsim.sweeps.scaling`; this module parses the
flags, checks every input before anything is written, runs the sweeps and maps
interruptions to exit statuses (0, 2 bad input, 130 Ctrl-C, 143 SIGTERM).
"""

from __future__ import annotations

import argparse
import math
import re
import signal
import sys
import time
import tomllib
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

from swarmsim.config import ConfigError, SimConfig, with_overrides
from swarmsim.sweeps import (
    DEFAULT_TRIAL_FN,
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
    read_trials,
    resolve_trial_fn,
    run_sweep,
    trial_columns,
)
from swarmsim.sweeps import scaling as scaling_experiment
from swarmsim.sweeps import tables as tables_experiment
from swarmsim.sweeps.scaling import (DEFAULT_TARGET_MARGIN, DETECTION_COLUMNS, DETECTION_META, DETECTION_TRIAL_FN,
                                     DIAMETER_COLUMNS, DIAMETER_META, DIAMETER_TRIAL_FN, GRIDS,
                                     DEFAULT_CALIBRATION_TIME, DEFAULT_CALIBRATION_TRIALS, DEFAULT_CAP, DEFAULT_WARMUP,
                                     RESERVED_KEYS,
                                     calibration_tasks, detection_tasks, grid_points, scaling_base, scaling_summary,
                                     write_scaling_outputs)
from swarmsim.sweeps.tables import PAPER_SETUP, ROW_KEYS, ROW_LABELS, parse_rows, table_tasks, write_table_outputs

PROG = "python -m swarmsim.experiments"
COMMANDS = ("tables", "scaling")  # subcommands of build_parser


class UsageError(ValueError):
    """Bad command-line input: reported as one line, exit status 2."""

# --------------------------------------------------------------------------
# command line
# --------------------------------------------------------------------------
class _OneLineParser(argparse.ArgumentParser):
    """argparse whose errors are one stderr line naming the flag (no usage block), exit 2."""

    def error(self, message: str):  # noqa: D401 - argparse API
        message = re.sub(r"^argument (\S+?)(/\S+)?: ", r"\1: ", message)
        if message.endswith("required: COMMAND"):
            message += f"; allowed: {', '.join(COMMANDS)}"
        self.exit(2, f"{self.prog}: error: {message}\n")


def _int_arg(minimum: int, allowed: str) -> Callable[[str], int]:
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer; allowed: {allowed}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"{text!r} is not allowed; allowed: {allowed}")
        return value
    return parse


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


def add_sweep_arguments(p: argparse.ArgumentParser, default_out: str = "results") -> None:
    """The flags every sweep experiment shares (--trials is the experiment's own)."""
    p.add_argument("--out", default=default_out, metavar="DIR",
                   help="output folder; nothing is written outside it (default: %(default)s)")
    p.add_argument("--config", metavar="FILE",
                   help="TOML file overriding model parameters for the whole sweep "
                        "(top-level keys and [swarm], [search], [sensor], [filters], [locating] tables)")
    p.add_argument("--workers", type=_int_arg(0, "an integer >= 0 (0: run trials in this process)"),
                   metavar="N", help=f"worker processes (default: the CPUs available, here {default_workers()}; "
                                     "0: run in this process, for debugging)")
    p.add_argument("--cluster", type=_cluster_arg, metavar="tcp://HOST:PORT",
                   help="run the trials on this Dask scheduler instead of local processes "
                        "(its workers need swarmsim installed)")
    p.add_argument("--seed", type=_int_arg(0, "an integer >= 0"), default=0, metavar="BASE",
                   help="base seed; trial k of a row always gets the same seed derived from it (default: 0)")
    p.add_argument("--retry-failed", action="store_true",
                   help="give trials recorded as failed two fresh attempts")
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
    t.add_argument("--trials", type=_int_arg(1, "an integer >= 1"), default=100, metavar="N",
                   help="trials per row (default: %(default)s, as in the paper)")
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
        with open(path, "rb") as f:
            return tomllib.load(f)
    except FileNotFoundError:
        raise UsageError(f"--config: no such file {path!r}; allowed: a readable TOML file") from None
    except (OSError, UnicodeDecodeError) as e:
        raise UsageError(f"--config: cannot read {path!r} ({e}); allowed: a readable TOML file") from None
    except tomllib.TOMLDecodeError as e:
        raise UsageError(f"--config: {path!r} is not valid TOML ({e})") from None


def base_config(overrides: dict, reserved: Sequence[str] = ()) -> SimConfig:
    """The paper's setup with ``overrides`` applied; ``reserved`` dotted keys may not be set."""
    for key in reserved:
        section, _, name = key.rpartition(".")
        table = overrides.get(section, {}) if section else overrides
        if isinstance(table, dict) and name in table:
            raise UsageError(f"--config: key {key!r} is set by each row of this experiment; "
                             f"allowed: any key but {', '.join(reserved)}")
    try:
        cfg = with_overrides(with_overrides(SimConfig(), PAPER_SETUP), overrides)
    except ConfigError as e:
        raise UsageError(f"--config: {e}") from None
    return cfg


def _validate(tasks: Sequence[Task]) -> None:
    seen = set()
    for task in tasks:
        if id(task.config) in seen:
            continue
        seen.add(id(task.config))
        try:
            task.config.validate()
        except ConfigError as e:
            raise UsageError(f"--config: {e}") from None


def _check_trial_fn(spec: str) -> None:
    try:
        resolve_trial_fn(spec)
    except Exception as e:  # noqa: BLE001 - any import failure is a usage error here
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


class _Terminated(KeyboardInterrupt):
    pass


def _raise_terminated(signum, frame):
    raise _Terminated()


def run_cli_sweep(args, tasks: Sequence[Task], desc: str, *, trial_fn: str | None = None,
                  result_columns: dict[str, type] = RESULT_COLUMNS, csv_name: str = "trials.csv") -> SweepResult:
    """Run ``tasks`` for a CLI command: checks, engine, progress bar, signals; raises UsageError.

    Everything that can be wrong with the input is checked before ``args.out`` is created.
    ``trial_fn`` (default ``args.trial_fn``), ``result_columns`` and ``csv_name`` (the log in
    ``args.out``) let one command run several sweeps (e.g. ``scaling``: diameters.csv, trials.csv).
    """
    trial_fn = trial_fn or args.trial_fn
    _validate(tasks)
    _check_trial_fn(trial_fn)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out: {str(out)!r} exists and is not a folder; allowed: a folder path")
    trials_csv = out / csv_name
    try:
        read_trials(trials_csv, trial_columns(list(tasks[0].meta), result_columns))
    except SweepError as e:
        raise UsageError(f"--out: {e}") from None
    engine = _make_engine(args)
    try:  # SIGTERM stops the sweep as Ctrl-C does (only possible in the main thread)
        previous = signal.signal(signal.SIGTERM, _raise_terminated)
    except ValueError:
        previous = None
    try:
        with engine:
            out.mkdir(parents=True, exist_ok=True)
            return run_sweep(tasks, trials_csv, trial_fn=trial_fn, executor=engine,
                             progress=not args.quiet, retry_failed=args.retry_failed, desc=desc,
                             result_columns=result_columns)
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def _tables_command(args) -> int:
    overrides = load_overrides(args.config)
    base = base_config(overrides, reserved=ROW_KEYS)
    tasks = table_tasks(base, args.cases, args.rows, args.trials, args.seed)
    result = run_cli_sweep(args, tasks, desc="tables")
    written = write_table_outputs(args.out, result.records, args.cases, args.trials, args.seed, overrides)
    if not args.quiet:
        ran = f"{result.total - result.skipped} run now, {result.skipped} already done"
        failed = f", {result.failed} FAILED (see trials.csv)" if result.failed else ""
        print(f"{result.total} trials ({ran}){failed}; wrote "
              + ", ".join(str(p) for p in [result.path, *written]), file=sys.stderr)
        if result.foreign:
            print(f"note: {result.path} also holds {result.foreign} trials of other rows or settings "
                  "(kept, not summarised)", file=sys.stderr)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit status (0, 2 bad input, 130 interrupted, 143 terminated)."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as e:  # bad flags (one line already printed) or --help
        return e.code if isinstance(e.code, int) else 2
    try:
        return args.handler(args)
    except UsageError as e:
        print(f"{PROG} {args.command}: error: {e}", file=sys.stderr)
        return 2
    except SweepInterrupted as e:
        status = 143 if isinstance(e.cause, _Terminated) else 130
        print(f"{PROG} {args.command}: {e}; rerun the same command to resume", file=sys.stderr)
        return status
    except _Terminated:
        print(f"{PROG} {args.command}: terminated before the sweep started", file=sys.stderr)
        return 143
    except KeyboardInterrupt:
        print(f"{PROG} {args.command}: interrupted", file=sys.stderr)
        return 130
    except SweepError as e:
        print(f"{PROG} {args.command}: error: {e}", file=sys.stderr)
        return 1




# --------------------------------------------------------------------------
# command line (a subcommand of python -m swarmsim.experiments)
# --------------------------------------------------------------------------
def _float_arg(test, allowed: str):
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number; allowed: {allowed}") from None
        if not math.isfinite(value) or not test(value):
            raise argparse.ArgumentTypeError(f"{text!r} is not allowed; allowed: {allowed}")
        return value
    return parse


def add_scaling_parser(sub) -> argparse.ArgumentParser:
    """Add the ``scaling`` subcommand to ``sub`` (the experiments' subparsers)."""
    s = sub.add_parser("scaling", allow_abbrev=False, formatter_class=argparse.RawDescriptionHelpFormatter,
                       help="Figures 7 and 10: time to detection against swarm diameter (Section 6)",
                       description=scaling_experiment.__doc__)
    s.add_argument("--rs", type=_float_arg(lambda v: v > 0, "a finite number > 0"), default=3.0, metavar="R",
                   help="target sensing radius r_s (default: %(default)s, as in Figure 7)")
    s.add_argument("--agents", type=_int_arg(2, "an integer >= 2"), default=16, metavar="N",
                   help="agents in the swarm (default: %(default)s, as in Figure 7)")
    s.add_argument("--trials", type=_int_arg(1, "an integer >= 1"), default=200, metavar="N",
                   help="detection trials per grid point (default: %(default)s)")
    s.add_argument("--consensus", type=_float_arg(lambda v: 0 < v <= 100, "a percentage in (0, 100]"),
                   default=25.0, metavar="PCT", help="percent of the swarm at b = 1 that switches (default: 25)")
    s.add_argument("--grid", choices=GRIDS, default="diagonal",
                   help="diagonal: C_r and l_r together along 2-12 x 0.2-0.7; full: their product (default: diagonal)")
    s.add_argument("--points", type=_int_arg(2, "an integer >= 2"), metavar="K",
                   help="points on the diagonal (default 11), or per side of the full grid (default 6)")
    s.add_argument("--cap", type=_float_arg(lambda v: v > 0, "a finite number > 0"), default=DEFAULT_CAP,
                   metavar="T", help="time cap of a detection trial (default: %(default)s)")
    s.add_argument("--warmup", type=_float_arg(lambda v: v >= 0, "a finite number >= 0"), default=DEFAULT_WARMUP,
                   metavar="T", help="time each detection trial flocks with its sensors at 0 before the clock "
                                     "starts; a trial lasts T + --cap (default: %(default)s)")
    s.add_argument("--arena", type=_float_arg(lambda v: v > 0, "a finite number > 0"), default=20.0, metavar="L",
                   help="arena side (default: %(default)s)")
    s.add_argument("--target-margin", type=_float_arg(lambda v: v >= 0, "a finite number >= 0"),
                   default=DEFAULT_TARGET_MARGIN, metavar="M",
                   help="targets keep this distance from the walls; A_field = (L - 2M)^2 "
                        "(default: %(default)s, A_field = 256)")
    s.add_argument("--calibration-trials", type=_int_arg(1, "an integer >= 1"),
                   default=DEFAULT_CALIBRATION_TRIALS, metavar="N",
                   help="target-free runs per grid point measuring D (default: %(default)s)")
    s.add_argument("--calibration-time", type=_float_arg(lambda v: v > 0, "a finite number > 0"),
                   default=DEFAULT_CALIBRATION_TIME, metavar="T",
                   help="length of a calibration run; D is averaged over its second half (default: %(default)s)")
    add_sweep_arguments(s, default_out="results/scaling")
    s.set_defaults(handler=_scaling_command, trial_fn=DETECTION_TRIAL_FN)
    return s


def _precheck(out: Path, name: str, meta: Sequence[str], columns: Mapping[str, type]) -> None:
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out: {str(out)!r} exists and is not a folder; allowed: a folder path")
    try:
        read_trials(out / name, trial_columns(list(meta), columns))
    except SweepError as e:
        raise UsageError(f"--out: {e}") from None


def _scaling_command(args) -> int:
    started = time.perf_counter()
    overrides = load_overrides(args.config)
    base = scaling_base(base_config(overrides, reserved=RESERVED_KEYS), args.rs, args.agents,
                        args.consensus / 100.0, args.cap, args.arena, args.target_margin, args.warmup)
    points = grid_points(args.grid, args.points)
    det = detection_tasks(base, points, args.trials, args.seed)
    cal = calibration_tasks(base, points, args.calibration_trials, args.calibration_time, args.seed)
    _validate(det + cal)
    _check_trial_fn(args.trial_fn)
    out = Path(args.out)
    _precheck(out, "diameters.csv", DIAMETER_META, DIAMETER_COLUMNS)
    _precheck(out, "trials.csv", DETECTION_META, DETECTION_COLUMNS)
    cal_result = run_cli_sweep(args, cal, desc="scaling: diameters", trial_fn=DIAMETER_TRIAL_FN,
                               result_columns=DIAMETER_COLUMNS, csv_name="diameters.csv")
    det_result = run_cli_sweep(args, det, desc="scaling: detection", result_columns=DETECTION_COLUMNS)
    summary = scaling_summary(cal_result.records, det_result.records, points, rs=args.rs,
                              p=args.consensus / 100.0, arena=args.arena, cap=args.cap, agents=args.agents,
                              trials=args.trials, calibration_trials=args.calibration_trials,
                              calibration_time=args.calibration_time, grid=args.grid, base_seed=args.seed,
                              overrides=overrides, target_margin=args.target_margin, warmup=args.warmup)
    written = write_scaling_outputs(out, summary)
    if not args.quiet:
        for result in (cal_result, det_result):
            ran = f"{result.total - result.skipped} run now, {result.skipped} already done"
            failed = f", {result.failed} FAILED (see {result.path.name})" if result.failed else ""
            print(f"{result.path}: {result.total} trials ({ran}){failed}", file=sys.stderr)
        t = summary["totals"]
        fmt = lambda x: "n/a" if x is None else f"{x:.3g}"
        above = summary["above_bound"]
        print(f"detected {t['detected']}/{t['ok']} within the cap {args.cap:g} (after a {args.warmup:g} warm-up; "
              f"{above['detected']} of the {above['trials']} trials with D above the bound); D_opt: simulated "
              f"{fmt(summary['D_opt_sim'])}, theory {fmt(summary['D_opt_theory'])}; tau {fmt(summary['tau'])}; "
              f"{time.perf_counter() - started:.0f} s; wrote " + ", ".join(str(p) for p in written),
              file=sys.stderr)
    return 0

"""Run one simulation: ``python -m swarmsim.run --arena 20`` (every flag optional).

Defaults are the paper's case 1: arena 20, 32 agents in 4 swarms, divide-and-conquer,
20 targets, 50 time units. Writes a Rerun recording (``--rrd``, default
results/run_seed<SEED>.rrd) and, with ``--summary``, a JSON summary. Bad input (a flag, a
config value: every range comes from the declarations in swarmsim/config.py; an output path
that cannot be written, or --summary and --rrd on one path) gets a one-line error and exit
status 2 before anything is created; outputs are written to temporary files and renamed into
place only when complete (an existing device or FIFO, /dev/null say, is written in place, once
complete, and never replaced by a file). Ctrl-C exits 130, SIGTERM 143, in one line, leaving no partial file.

Faults (issue 8): ``--fail-agents K@T``, ``--sensor-dropout P``, ``--noise FAMILY`` (see
``swarmsim.config.FaultParams``). A run whose numbers go bad (non-finite state or control,
a MuJoCo warning: ``swarmsim.loop.guards``) stops with a one-line error naming the quantity, the
agent and the time, exit status 1; its summary then records ``status: failed`` and the error
instead of metrics, and no recording is left behind. ``--replay SUMMARY.json`` reruns a run
from its summary (its config and seed, under the same swarmsim and MuJoCo versions) and
checks that it gives the same summary (wall_seconds apart): exit 0 if it does, 1 if not.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import stat
import sys
from pathlib import Path


from swarmsim.config import PRESET_NAMES, ConfigError, SimConfig, apply_preset, field_value, with_overrides
from swarmsim.schema import SEED_SPEC, OneLineParser, arg_type, check_value, iter_specs, spec_of
from swarmsim.testbed import cli as testbed_cli
from swarmsim.world.assembly import VehicleError, Vehicle, builtin_vehicles

PROG = "python -m swarmsim.run"


#: The flags that set one config field: (flag, dotted config key, help). Each flag's type, range
#: and "allowed" text come from the field's declaration in swarmsim/config.py (swarmsim.schema).
FIELD_FLAGS = (
    ("--arena", "arena_size", "arena side L"),
    ("--agents", "n_agents", "number of agents N"),
    ("--swarms", "n_swarms", "number of swarms, a divisor of --agents"),
    ("--policy", "search.policy", "divide-and-conquer regions or roam the whole arena"),
    ("--duration", "duration", "time limit"),
    ("--vehicle", "vehicle", "the vehicle of every agent"),
    ("--targets", "n_targets", "number of targets M"),
    ("--rs", "sensor.rs", "sensing radius r_s"),
    ("--consensus", "locating.consensus", "percent of a swarm at b = 1 that starts locating"),
    ("--solver", "locating.solver", "solver of Eq. 19: kernel (the compiled Levenberg-Marquardt, the only one)"),
    ("--psnr", "sensor.psnr_db", "peak signal-to-noise ratio in dB"),
    ("--mu", "search.mu", "Lévy exponent of Eq. 13"),
    ("--sensor-dropout", "faults.sensor_dropout", "each reading is lost with this probability, per agent per step"),
)
#: Flags in another unit than their field: flag -> (scale, unit); --consensus is in percent.
FLAG_UNITS = {"--consensus": (100.0, "%")}
#: The flags that set several fields at once, and those fields.
COMPOSITE_FLAGS = {"--fail-agents": ("faults.fail_agents", "faults.fail_time"),
                   "--noise": ("faults.noise", "faults.noise_nu")}
FLAG_OF_KEY = {key: flag for flag, key, _ in FIELD_FLAGS} | {
    key: flag for flag, keys in COMPOSITE_FLAGS.items() for key in keys}

FAIL_ALLOWED = "K@T with an integer K >= 0 (below the agents per swarm) and a time T >= 0, e.g. 2@10"
NOISE_ALLOWED = "gaussian, student-t:NU with a number NU > 2 (e.g. student-t:3), or laplace"


def _field_spec(key: str):
    return spec_of(SimConfig, key)


def _fail_spec(text: str) -> tuple[int, float]:
    """``K@T`` -> (K, T): K agents of every swarm fail at time T (ranges: faults.fail_agents, fail_time)."""
    k_text, at, t_text = text.partition("@")
    try:
        k, t = int(k_text), float(t_text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not K@T; allowed: {FAIL_ALLOWED}") from None
    for key, value in (("faults.fail_agents", k), ("faults.fail_time", t)):
        problem = check_value(_field_spec(key), value)
        if not at or problem:
            raise argparse.ArgumentTypeError(f"{text!r} is out of range ({problem or 'no @T'}); allowed: {FAIL_ALLOWED}")
    return k, t


def _noise_spec(text: str) -> tuple[str, float | None]:
    """``gaussian`` | ``student-t:NU`` | ``laplace`` -> (family, nu or None) (faults.noise, noise_nu)."""
    family, colon, nu_text = text.partition(":")
    if family in ("gaussian", "laplace") and not colon:
        return family, None
    if family == "student-t" and colon:
        try:
            nu = float(nu_text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r}: NU is not a number; allowed: {NOISE_ALLOWED}") from None
        nu_spec = _field_spec("faults.noise_nu")
        if check_value(nu_spec, nu) is None:
            return family, nu
        raise argparse.ArgumentTypeError(f"{text!r}: NU must be {nu_spec.allowed()} for a finite variance; "
                                         f"allowed: {NOISE_ALLOWED}")
    if family == "student-t":
        raise argparse.ArgumentTypeError(f"{text!r} needs its degrees of freedom NU; allowed: {NOISE_ALLOWED}")
    raise argparse.ArgumentTypeError(f"{text!r} is not a noise family; allowed: {NOISE_ALLOWED}")


def _dest(flag: str) -> str:
    return flag.lstrip("-").replace("-", "_")


def build_parser() -> argparse.ArgumentParser:
    from swarmsim.scenarios import SCENARIOS

    p = OneLineParser(prog=PROG, description=__doc__.split("\n\n")[0])
    d = SimConfig()
    p.add_argument("--preset", choices=PRESET_NAMES, default=None,
                   help="the algorithm: swarmsim (default, this project's) or paper (the paper's, as it states it); "
                        "explicit flags and --config values override it")
    p.add_argument("--scenario", choices=sorted(SCENARIOS), default=None,
                   help="base set-up: " + "; ".join(f"{k}: {f.__doc__.splitlines()[0].rstrip('.')}"
                                                     for k, f in sorted(SCENARIOS.items())))
    for flag, key, text in FIELD_FLAGS:
        spec = _field_spec(key)
        scale, unit = FLAG_UNITS.get(flag, (1.0, None))
        default = field_value(d, key)
        shown = f"{default * scale:g}" if isinstance(default, float) else default
        help_text = f"{text}: {spec.allowed(scale, unit)} (default {shown})"
        if spec.bounds.choices is not None:
            p.add_argument(flag, choices=spec.bounds.choices, help=help_text)
        elif spec.kind == "str":
            p.add_argument(flag, help=help_text)
        else:
            p.add_argument(flag, type=arg_type(spec, scale=scale, unit=unit), help=help_text)
    p.add_argument("--seed", type=arg_type(SEED_SPEC), default=None, help="seed of every random draw (default 0)")
    p.add_argument("--fail-agents", type=_fail_spec, metavar="K@T",
                   help="at time T, the last K agents of every swarm fail: no actuation, no readings, no vote; "
                        "they stay as obstacles (default: none)")
    p.add_argument("--noise", type=_noise_spec, metavar="FAMILY",
                   help="sensor noise family at the PSNR's variance: gaussian, student-t:NU (NU > 2) or laplace "
                        "(default gaussian)")
    p.add_argument("--replay", type=Path, metavar="SUMMARY",
                   help="rerun the run a --summary JSON records (its config and seed) and check the summary is "
                        "the same; takes no model flags")
    p.add_argument("--config", type=Path, help="TOML file overriding any model parameter (sections = SimConfig sub-configs)")
    p.add_argument("--summary", type=Path, help="write a JSON summary here")
    p.add_argument("--rrd", type=Path, help="Rerun recording path (default results/run_seed<SEED>.rrd; with "
                                             "--replay, none unless given)")
    p.add_argument("--no-rrd", action="store_true", help="do not record")
    p.add_argument("--spawn", action="store_true", help="open the recording in a Rerun viewer when the run ends")
    p.add_argument("--list-vehicles", action="store_true", help="list the built-in vehicles and exit")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    testbed_cli.add_arguments(p)  # --controller, --node, --realtime, --testbed, ... (issue 16)
    return p


def _set(cfg, key: str, value):
    """``cfg`` with the dotted ``key`` set to ``value`` (nested ``dataclasses.replace``)."""
    head, _, rest = key.partition(".")
    return dataclasses.replace(cfg, **{head: _set(getattr(cfg, head), rest, value) if rest else value})


def _flag_values(args: argparse.Namespace) -> dict[str, object]:
    """Dotted config key -> value, for every model flag given."""
    values = {}
    for flag, key, _ in FIELD_FLAGS:
        value = getattr(args, _dest(flag))
        if value is not None:
            values[key] = value
    if args.fail_agents is not None:
        values["faults.fail_agents"], values["faults.fail_time"] = args.fail_agents
    if args.noise is not None:
        family, nu = args.noise
        values["faults.noise"] = family
        if nu is not None:
            values["faults.noise_nu"] = nu
    return values


def _toml_keys(data: dict, prefix: str = "") -> set[str]:
    keys = set()
    for k, v in data.items():
        keys.add(prefix + k)
        if isinstance(v, dict):
            keys |= _toml_keys(v, f"{prefix}{k}.")
    return keys


def config_from_args(args: argparse.Namespace, parser: argparse.ArgumentParser) -> SimConfig:
    """The scenario, then the preset (--preset, else the TOML's ``preset`` key), then the --config
    TOML, then the flags; every error one line naming its source."""
    from swarmsim.scenarios import SCENARIOS

    cfg = SCENARIOS[args.scenario or "case1"]()
    if args.preset is not None:
        cfg = apply_preset(cfg, args.preset)
    toml_keys: set[str] = set()
    if args.config is not None:
        from swarmsim.sweeps.files import read_toml_file

        where = f"argument --config: {args.config}"
        try:
            data = read_toml_file(args.config)
        except ValueError as exc:
            parser.error(f"argument --config: {exc}")
        toml_keys = _toml_keys(data)
        if args.preset is not None:  # the flag names the preset; the file's other keys still apply
            data.pop("preset", None)
        try:
            cfg = with_overrides(cfg, data)
        except ConfigError as exc:
            parser.error(f"{where}: {exc}")
    flags = _flag_values(args)
    for key, value in flags.items():
        cfg = _set(cfg, key, value)
    cfg = testbed_cli.apply_config(args, parser, cfg, toml_keys)
    try:
        cfg.validate()
    except ConfigError as exc:
        parser.error(f"{_source(exc, flags, toml_keys, args)}: {exc}")
    try:
        Vehicle.load(cfg.vehicle)
    except VehicleError as exc:
        parser.error(f"{_vehicle_source(cfg, flags, toml_keys, args)}: {exc}")
    return cfg


def _vehicle_source(cfg: SimConfig, flags: dict, toml_keys: set[str], args: argparse.Namespace) -> str:
    """What chose ``cfg.vehicle``, in the order :func:`config_from_args` applies them."""
    if "vehicle" in flags:
        return "argument --vehicle"
    if cfg.testbed.resolved().vehicle and (args.testbed is not None or {"testbed.profile", "testbed.vehicle"} & toml_keys):
        if "testbed.vehicle" in toml_keys:  # the profile's vehicle was taken
            return f"argument --config: {args.config}: testbed.vehicle"
        return "argument --testbed" if args.testbed is not None else f"argument --config: {args.config}: testbed.profile"
    if "vehicle" in toml_keys:
        return f"argument --config: {args.config}: vehicle"
    return f"argument --scenario: {args.scenario or 'case1'}"


def _source(exc: ConfigError, flags: dict, toml_keys: set[str], args: argparse.Namespace) -> str:
    """What set the field(s) a ConfigError is about: a flag, the --config file, or the scenario."""
    keys = [k for k in (exc.key, *exc.related) if k]
    for key in keys:
        if key in flags:
            return f"argument {FLAG_OF_KEY[key]}"
    for key in keys:
        if key in toml_keys:
            return f"argument --config: {args.config}"
    return f"argument --scenario: {args.scenario or 'case1'}"


#: The flags that set the model or the seed: a replay takes all of them from its summary.
MODEL_FLAGS = ("scenario", "preset", "seed", "config", *(_dest(flag) for flag, _, _ in FIELD_FLAGS),
               *(_dest(flag) for flag in COMPOSITE_FLAGS), "testbed")
#: Keys a summary needs to be replayed.
REPLAY_KEYS = ("version", "mujoco_version", "config", "seed")


def _versions() -> dict:
    import mujoco

    from swarmsim import __version__

    return {"version": __version__, "mujoco_version": mujoco.__version__}


def _minor(version: str) -> str:
    return ".".join(str(version).split(".")[:2])


def replay_from_summary(args: argparse.Namespace, parser: argparse.ArgumentParser) -> tuple[SimConfig, int, dict]:
    """(config, seed, the recorded summary) of ``--replay``; one-line exit-2 errors for anything unusable."""
    from swarmsim.config import from_dict

    given = [f"--{name.replace('_', '-')}" for name in MODEL_FLAGS if getattr(args, name) is not None]
    if given:
        parser.error(f"argument --replay: not allowed with {', '.join(given)}; a replay takes its whole "
                     "configuration and seed from the summary (allowed with it: --summary, --rrd, --no-rrd, "
                     "--spawn, --quiet)")
    if getattr(args, "realtime", False):  # paced by the wall clock, a run's commands arrive when they may
        parser.error("argument --realtime: not allowed with --replay; a replay must step as the recorded run did "
                     "(allowed with it: --summary, --rrd, --no-rrd, --spawn, --quiet, --controller, --node)")
    path = args.replay
    if args.summary is not None and _same_file(args.summary, path):
        parser.error(f"argument --summary: {args.summary} is the summary --replay checks, which the replay would "
                     "overwrite; allowed: another path")
    fail = lambda why: parser.error(f"argument --replay: {path} {why}")  # noqa: E731
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        fail("does not exist")
    except (IsADirectoryError, PermissionError, UnicodeDecodeError) as exc:
        fail(f"cannot be read ({type(exc).__name__})")
    try:
        recorded = json.loads(text)
    except json.JSONDecodeError as exc:
        fail(f"is not valid JSON ({exc})")
    except RecursionError:  # json's decoder recurses once per nesting level
        fail("is nested too deeply to be a run summary (a JSON object written by --summary)")
    if not isinstance(recorded, dict):
        fail("is not a run summary (a JSON object written by --summary)")
    missing = [k for k in REPLAY_KEYS if k not in recorded]
    if missing:
        fail(f"is not a replayable summary: missing key{'s' if len(missing) > 1 else ''} {', '.join(missing)}")
    here = _versions()
    if recorded["version"] != here["version"]:
        fail(f"was written by swarmsim {recorded['version']!r}, this is swarmsim {here['version']}; "
             f"allowed: a summary written by swarmsim {here['version']}")
    if not isinstance(recorded["mujoco_version"], str) or _minor(recorded["mujoco_version"]) != _minor(here["mujoco_version"]):
        fail(f"was written with MuJoCo {recorded['mujoco_version']!r}, this is MuJoCo {here['mujoco_version']}; "
             f"allowed: a summary written with MuJoCo {_minor(here['mujoco_version'])}.x")
    seed = recorded["seed"]
    if check_value(SEED_SPEC, seed) is not None:
        fail(f"has a bad seed {seed!r}; allowed: {SEED_SPEC.allowed()} (as --seed)")
    if not isinstance(recorded["config"], dict):
        fail("has a bad config (not a JSON object)")
    try:
        cfg = from_dict(recorded["config"])
        cfg.validate()
        Vehicle.load(cfg.vehicle)
    except (ConfigError, VehicleError, TypeError, ValueError) as exc:
        fail(f"has a config that cannot be run: {exc}")
    # A missing key would silently take today's default: the run would not be the one recorded.
    missing = [spec.key for spec in iter_specs(SimConfig) if not _has_key(recorded["config"], spec.key)]
    if missing:
        fail(f"has a config that cannot be run: it lacks {', '.join(missing)}; allowed: a config naming every "
             "field, as --summary writes it")
    return cfg, seed, recorded


def _has_key(table: dict, dotted: str) -> bool:
    for part in dotted.split("."):
        if not isinstance(table, dict) or part not in table:
            return False
        table = table[part]
    return True


def _same_file(a: Path, b: Path) -> bool:
    """True if ``a`` and ``b`` name one file (through links, hard links and relative paths)."""
    try:
        return os.path.samefile(a, b)
    except OSError:  # either does not exist (yet): not the same file, unless both paths resolve alike
        return os.path.realpath(a) == os.path.realpath(b)


def _comparable(summary: dict) -> dict:
    """A summary as JSON gives it back, without the keys a replay may change: wall_seconds, and
    mujoco_version (whose patch level may differ; the minor version is checked first)."""
    return {k: v for k, v in json.loads(json.dumps(summary)).items() if k not in ("wall_seconds", "mujoco_version")}


def failure_summary(cfg: SimConfig, seed: int, error: BaseException, wall_seconds: float) -> dict:
    """The summary of a run that stopped on a numerical failure: the error instead of metrics."""
    return {**_versions(), "status": "failed", "error": str(error), "config": cfg.to_dict(), "seed": seed,
            "sim_time": getattr(error, "time", None), "wall_seconds": wall_seconds}


def summary_dict(result, cfg: SimConfig) -> dict:
    m = result.metrics
    return {
        **_versions(),
        "status": "ok",
        "config": cfg.to_dict(),
        "seed": result.seed,
        "sim_steps": result.sim_steps,
        "sim_time": result.sim_time,
        "wall_seconds": result.wall_seconds,
        "final_positions": result.final_positions.tolist(),
        "swarm_of_agent": result.swarm_of_agent.tolist(),
        "targets": result.targets.tolist(),
        "metrics": {**{k: v if isinstance(v, int) else _json_number(v) for k, v in m.scalars().items()},
                    "registrations": m.registrations},
    }


def _json_number(x: float):
    return None if x is None or not math.isfinite(x) else x


class Outputs:
    """The run's output files, checked before it starts: each may be written, they differ, and
    the folders created for them are removed again when the run leaves nothing in them."""

    def __init__(self, parser: argparse.ArgumentParser):
        self.parser = parser
        self.created: list[Path] = []  # folders made here, parents first

    def _fail(self, message: str):
        self.discard()
        self.parser.error(message)

    def check(self, flag: str, path: Path) -> None:
        """Make ``path``'s folder if needed and prove a file can be created in it (a probe file, so
        the answer is the file system's own: read-only mounts, permissions, a root user)."""
        from swarmsim.sweeps.files import written_in_place

        allowed = "allowed: a file path in a writable folder, or a device or FIFO (written in place)"
        if path.is_dir():
            self._fail(f"argument {flag}: {path} is a directory; {allowed}")
        if written_in_place(path):  # nothing is created beside it: the file itself must take writes
            if stat.S_ISSOCK(os.stat(path).st_mode):
                self._fail(f"argument {flag}: {path} is a socket; {allowed}")
            if not os.access(path, os.W_OK):
                self._fail(f"argument {flag}: cannot write to {path} (permission denied); {allowed}")
            return
        missing = []
        folder = path.parent
        while not folder.exists() and folder != folder.parent:
            missing.append(folder)
            folder = folder.parent
        if not folder.is_dir():
            self._fail(f"argument {flag}: {path}: {folder} is not a folder; {allowed}")
        for new in reversed(missing):
            try:
                new.mkdir()
            except FileExistsError:
                continue
            except OSError as exc:
                self._fail(f"argument {flag}: cannot create the folder {new} ({exc.strerror or type(exc).__name__}); "
                           f"{allowed}")
            self.created.append(new)
        probe = path.parent / f".{path.name}.probe{os.getpid()}"
        try:
            os.close(os.open(probe, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600))
            probe.unlink()
        except OSError as exc:
            self._fail(f"argument {flag}: cannot write in {path.parent} ({exc.strerror or type(exc).__name__}); "
                       f"{allowed}")

    def check_all(self, summary: Path | None, rrd: Path | None, inputs: dict[str, Path | None] | None = None) -> None:
        """``inputs``: the files the run reads (flag -> path), which no output may replace."""
        if summary is not None and rrd is not None and os.path.realpath(summary) == os.path.realpath(rrd):
            self._fail(f"argument --summary/--rrd: {rrd} would be both the summary and the recording (--rrd's "
                       "default is results/run_seed<SEED>.rrd); allowed: two different paths, or --no-rrd")
        for out_flag, out in (("--summary", summary), ("--rrd", rrd)):
            for in_flag, source in (inputs or {}).items():
                # Regular files only, and the node's state file, which the node writes when it may not
                # exist yet: a device such as /dev/null is read and written in place.
                if out is not None and source is not None and (os.path.isfile(source) or in_flag == "--node-state") \
                        and _same_file(out, source):
                    self._fail(f"argument {out_flag}: {out} is the {in_flag} file this run reads, which it would "
                               f"overwrite; allowed: another path")
        for flag, path in (("--summary", summary), ("--rrd", rrd)):
            if path is not None:
                self.check(flag, path)

    def discard(self) -> None:
        """Remove the folders made by :meth:`check` that are still empty (deepest first)."""
        for folder in reversed(self.created):
            try:
                folder.rmdir()
            except OSError:
                pass
        self.created = []


def main(argv: list[str] | None = None) -> int:
    """The command line: 0 done, 1 numerical failure or a replay that differs, 2 bad input,
    130 Ctrl-C, 143 SIGTERM (each failure one stderr line; nothing partial left behind)."""
    from swarmsim.ui import signals

    with signals.handled():
        try:
            return _main(argv)
        except (KeyboardInterrupt, Exception) as exc:
            # An extension may turn a KeyboardInterrupt into another error (pybind11's ImportError).
            if not isinstance(exc, KeyboardInterrupt) and signals.interrupted() is None:
                raise
            status = signals.exit_status(exc)
            what = signals.describe(status)
            sys.stderr.write(f"{PROG}: {what}; no partial output was left behind\n")
            return status


def _main(argv: list[str] | None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    testbed_cli.check_flags(args, parser)
    if args.no_rrd and (args.rrd is not None or args.spawn):
        parser.error(f"argument --no-rrd: not allowed with {'--rrd' if args.rrd is not None else '--spawn'}, "
                     f"which {'names a recording' if args.rrd is not None else 'opens the recording'}; allowed: "
                     f"one of them")
    if args.list_vehicles:
        others = [f"--{k.replace('_', '-')}" for k, v in vars(args).items()
                  if k not in ("list_vehicles", "quiet") and v != parser.get_default(k)]
        if others:  # it lists and exits: they would be ignored (a --config file never even read)
            parser.error(f"argument --list-vehicles: not allowed with {', '.join(others)}; allowed: "
                         f"--list-vehicles alone (or with --quiet)")
        vehicles = {name: Vehicle.load(name) for name in builtin_vehicles()}
        width = max(map(len, vehicles)), max(len(v.adapter) for v in vehicles.values())
        for name, v in vehicles.items():
            print(f"{name:{width[0]}s}  {v.adapter:{width[1]}s}  {v.description}")
        return 0
    recorded = None
    if args.replay is not None:
        cfg, seed, recorded = replay_from_summary(args, parser)
    else:
        cfg = config_from_args(args, parser)
        seed = 0 if args.seed is None else args.seed
    # A replay records only where --rrd says: its default path is the recorded run's own recording.
    default_rrd = None if args.replay is not None else Path("results") / f"run_seed{seed}.rrd"
    rrd = None if args.no_rrd else (args.rrd or default_rrd)
    outputs = Outputs(parser)
    inputs = {"--config": args.config, "--replay": args.replay, "--node-state": args.node_state,
              "--vehicle": Vehicle.load(cfg.vehicle).path}
    outputs.check_all(args.summary, rrd, inputs)

    import mujoco

    # MuJoCo's own warning handler prints a multi-line WARNING and appends to MUJOCO_LOG.TXT in
    # the working directory; the numerical guard reports every warning itself, in one line.
    previous_handler = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(lambda message: None)
    try:
        return _run(args, cfg, seed, recorded, rrd)
    finally:
        mujoco.set_mju_user_warning(previous_handler)
        outputs.discard()  # only folders still empty: those of a run that wrote nothing


def _run(args: argparse.Namespace, cfg: SimConfig, seed: int, recorded: dict | None, rrd: Path | None) -> int:
    """The run of :func:`main` once its input is good: 0 done, 1 numerical failure or a replay that differs."""
    import time

    from swarmsim.loop.guards import NumericalError
    from swarmsim.ui import signals
    from swarmsim.sweeps.files import atomic_write_text, written_in_place
    from swarmsim.ui.live import partial_path, run_with_recording

    started = time.perf_counter()
    controller = None
    try:
        controller = testbed_cli.make_controller(args)  # the controller node's link, or None (in-process)
        result = run_with_recording(cfg, seed, rrd, spawn=args.spawn, progress=not args.quiet and sys.stderr.isatty(),
                                    controller=controller)
    except KeyboardInterrupt:
        signals.acknowledge()  # handled (main's one line): the clean-up below is not interrupted again
        raise
    except OSError as exc:  # the recording could not be written (a full disk): the run kept nothing
        if exc.filename is None:
            raise
        sys.stderr.write(f"{PROG}: error: cannot write {exc.filename or 'the recording'} "
                         f"({exc.strerror or type(exc).__name__}); nothing was kept\n")
        return 1
    except (NumericalError, testbed_cli.TestbedError) as exc:
        summary = failure_summary(cfg, seed, exc, time.perf_counter() - started)
        if args.summary is not None:
            atomic_write_text(args.summary, json.dumps(summary, indent=1))
        differs = ""
        if recorded is not None and _comparable(summary) != _comparable(recorded):
            differs = f" (and the replay differs from {args.replay}, status {recorded.get('status', 'ok')!r})"
        sys.stderr.write(f"{PROG}: error: {exc}{differs}\n")
        return 1
    finally:
        if rrd is not None:  # a run that did not complete leaves no partial recording
            partial_path(rrd).unlink(missing_ok=True)
        testbed_cli.close_controller(controller)
    if args.summary is not None:
        try:  # from the summary's first line on: a signal now must not leave the recording alone either
            summary = summary_dict(result, cfg)
            atomic_write_text(args.summary, json.dumps(summary, indent=1))
        except BaseException as exc:
            # A recording without the summary asked for is not the run's output; a device keeps what it took.
            if rrd is not None and not written_in_place(rrd):
                rrd.unlink(missing_ok=True)
            if not isinstance(exc, OSError):
                raise
            sys.stderr.write(f"{PROG}: error: cannot write --summary {args.summary} "
                             f"({exc.strerror or type(exc).__name__}); nothing was kept\n")
            return 1
    else:
        summary = summary_dict(result, cfg)
    m = result.metrics
    print(f"sim_time {result.sim_time:.2f} in {result.wall_seconds:.1f} s wall; registered {m.registered} "
          f"(true targets found {m.true_found}/{len(result.targets)}, false {m.false_registers}); "
          f"avg time {m.avg_time:.3f}, avg error {m.avg_error:.3f}, false {m.false_register_pct:.1f}%")
    if rrd is not None:
        print(f"recording: {rrd}")
    if args.summary is not None:
        print(f"summary: {args.summary}")
    if recorded is not None:
        ours, theirs = _comparable(summary), _comparable(recorded)
        if ours != theirs:
            keys = sorted(k for k in ours.keys() | theirs.keys() if ours.get(k) != theirs.get(k))
            sys.stderr.write(f"{PROG}: error: replay of {args.replay} differs from the recorded summary in: "
                             f"{', '.join(keys)}\n")
            return 1
        print(f"replay: the summary is identical to {args.replay} (apart from wall_seconds)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

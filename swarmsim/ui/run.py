"""Run one simulation: ``python -m swarmsim.run --arena 20`` (every flag optional).

Defaults are the paper's case 1: arena 20, 32 agents in 4 swarms, divide-and-conquer,
20 targets, 50 time units. Writes a Rerun recording (``--rrd``, default
results/run_seed<SEED>.rrd) and, with ``--summary``, a JSON summary. Bad input gets a
one-line error and exit status 2 before anything is created; outputs are written to
temporary files and renamed into place only when complete.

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
import sys
import tomllib
from pathlib import Path


from swarmsim.config import POLICIES, SOLVERS, ConfigError, SimConfig, with_overrides
from swarmsim.testbed import cli as testbed_cli
from swarmsim.world.assembly import VehicleError, Vehicle, builtin_vehicles

PROG = "python -m swarmsim.run"


class OneLineParser(argparse.ArgumentParser):
    """argparse that reports errors as one line (no usage block) and exits 2."""

    def error(self, message: str):  # noqa: D401 - argparse API
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        raise SystemExit(2)


def _number(kind, test, allowed):
    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number; allowed: {allowed}") from None
        if isinstance(value, float) and not math.isfinite(value) or not test(value):
            raise argparse.ArgumentTypeError(f"{text!r} is out of range; allowed: {allowed}")
        return value
    return parse


FAIL_ALLOWED = "K@T with an integer K >= 0 (below the agents per swarm) and a time T >= 0, e.g. 2@10"
NOISE_ALLOWED = "gaussian, student-t:NU with a number NU > 2 (e.g. student-t:3), or laplace"


def _fail_spec(text: str) -> tuple[int, float]:
    """``K@T`` -> (K, T): K agents of every swarm fail at time T."""
    k_text, at, t_text = text.partition("@")
    try:
        k, t = int(k_text), float(t_text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not K@T; allowed: {FAIL_ALLOWED}") from None
    if not at or k < 0 or not (math.isfinite(t) and t >= 0):
        raise argparse.ArgumentTypeError(f"{text!r} is out of range; allowed: {FAIL_ALLOWED}")
    return k, t


def _noise_spec(text: str) -> tuple[str, float | None]:
    """``gaussian`` | ``student-t:NU`` | ``laplace`` -> (family, nu or None)."""
    family, colon, nu_text = text.partition(":")
    if family in ("gaussian", "laplace") and not colon:
        return family, None
    if family == "student-t" and colon:
        try:
            nu = float(nu_text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r}: NU is not a number; allowed: {NOISE_ALLOWED}") from None
        if math.isfinite(nu) and nu > 2:
            return family, nu
        raise argparse.ArgumentTypeError(f"{text!r}: NU must be > 2 for a finite variance; allowed: {NOISE_ALLOWED}")
    if family == "student-t":
        raise argparse.ArgumentTypeError(f"{text!r} needs its degrees of freedom NU; allowed: {NOISE_ALLOWED}")
    raise argparse.ArgumentTypeError(f"{text!r} is not a noise family; allowed: {NOISE_ALLOWED}")


# (flag, destination in SimConfig, parser, help); every flag defaults to the scenario's value.
def build_parser() -> argparse.ArgumentParser:
    from swarmsim.scenarios import SCENARIOS

    p = OneLineParser(prog=PROG, description=__doc__.split("\n\n")[0])
    d = SimConfig()
    num = _number
    p.add_argument("--scenario", choices=sorted(SCENARIOS), default=None,
                   help="base set-up: " + "; ".join(f"{k}: {f.__doc__.splitlines()[0]}" for k, f in sorted(SCENARIOS.items())))
    p.add_argument("--arena", type=num(float, lambda v: v > 0, "a number > 0"), help=f"arena side L (default {d.arena_size:g})")
    p.add_argument("--agents", type=num(int, lambda v: v >= 1, "an integer >= 1"), help=f"number of agents N (default {d.n_agents})")
    p.add_argument("--swarms", type=num(int, lambda v: v >= 1, "an integer >= 1 dividing --agents"), help=f"number of swarms (default {d.n_swarms})")
    p.add_argument("--policy", choices=POLICIES, help=f"divide-and-conquer regions or roam the whole arena (default {d.search.policy})")
    p.add_argument("--duration", type=num(float, lambda v: v > 0, "a number > 0"), help=f"time limit (default {d.duration:g})")
    p.add_argument("--seed", type=num(int, lambda v: v >= 0, "an integer >= 0"), default=None, help="seed of every random draw (default 0)")
    p.add_argument("--vehicle", help=f"built-in vehicle name or path to a vehicle .xml (default {d.vehicle})")
    p.add_argument("--targets", type=num(int, lambda v: v >= 0, "an integer >= 0"), help=f"number of targets M (default {d.n_targets})")
    p.add_argument("--rs", type=num(float, lambda v: v > 0, "a number > 0"), help=f"sensing radius r_s (default {d.sensor.rs:g})")
    p.add_argument("--consensus", type=num(float, lambda v: 0 < v <= 100, "a percentage in (0, 100]"),
                   help=f"percent of a swarm at b = 1 that starts locating (default {100 * d.locating.consensus:g})")
    p.add_argument("--solver", choices=SOLVERS,
                   help=f"solver of Eq. 19: the numba kernel or scipy's least_squares (default {d.locating.solver})")
    p.add_argument("--psnr", type=num(float, lambda v: True, "a number (dB)"), help=f"peak signal-to-noise ratio in dB (default {d.sensor.psnr_db:g})")
    p.add_argument("--mu", type=num(float, lambda v: 1 < v < 3, "a number in the open interval (1, 3)"), help=f"Lévy exponent of Eq. 13 (default {d.search.mu:g})")
    p.add_argument("--fail-agents", type=_fail_spec, metavar="K@T",
                   help="at time T, the last K agents of every swarm fail: no actuation, no readings, no vote; "
                        "they stay as obstacles (default: none)")
    p.add_argument("--sensor-dropout", type=num(float, lambda v: 0 <= v < 1, "a probability in [0, 1)"), metavar="P",
                   help="each reading is lost with probability P, per agent per step (default 0)")
    p.add_argument("--noise", type=_noise_spec, metavar="FAMILY",
                   help="sensor noise family at the PSNR's variance: gaussian, student-t:NU (NU > 2) or laplace "
                        "(default gaussian)")
    p.add_argument("--replay", type=Path, metavar="SUMMARY",
                   help="rerun the run a --summary JSON records (its config and seed) and check the summary is "
                        "the same; takes no model flags")
    p.add_argument("--config", type=Path, help="TOML file overriding any model parameter (sections = SimConfig sub-configs)")
    p.add_argument("--summary", type=Path, help="write a JSON summary here")
    p.add_argument("--rrd", type=Path, help="Rerun recording path (default results/run_seed<SEED>.rrd)")
    p.add_argument("--no-rrd", action="store_true", help="do not record")
    p.add_argument("--spawn", action="store_true", help="open the recording in a Rerun viewer when the run ends")
    p.add_argument("--list-vehicles", action="store_true", help="list the built-in vehicles and exit")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    testbed_cli.add_arguments(p)  # --controller, --node, --realtime, --testbed, ... (issue 16)
    return p


def config_from_args(args: argparse.Namespace, parser: argparse.ArgumentParser) -> SimConfig:
    from swarmsim.scenarios import SCENARIOS

    cfg = SCENARIOS[args.scenario or "case1"]()
    if args.config is not None:
        try:
            cfg = with_overrides(cfg, tomllib.loads(args.config.read_text()))
        except FileNotFoundError:
            parser.error(f"argument --config: file {args.config} does not exist")
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
            parser.error(f"argument --config: {args.config} is not valid TOML ({exc})")
        except ConfigError as exc:
            parser.error(f"argument --config: {exc}")
    pick = lambda flag, current: current if flag is None else flag
    n_agents, n_swarms = pick(args.agents, cfg.n_agents), pick(args.swarms, cfg.n_swarms)
    if n_agents % n_swarms:
        parser.error(f"argument --swarms: {n_swarms} does not divide --agents {n_agents}; allowed: a divisor of {n_agents}")
    start = cfg.start
    if start.centres and len(start.centres) != n_swarms:
        start = dataclasses.replace(start, centres=())
    cfg = dataclasses.replace(
        cfg, arena_size=pick(args.arena, cfg.arena_size), n_agents=n_agents, n_swarms=n_swarms,
        duration=pick(args.duration, cfg.duration), n_targets=pick(args.targets, cfg.n_targets),
        vehicle=pick(args.vehicle, cfg.vehicle), start=start,
        search=dataclasses.replace(cfg.search, policy=pick(args.policy, cfg.search.policy), mu=pick(args.mu, cfg.search.mu)),
        sensor=dataclasses.replace(cfg.sensor, rs=pick(args.rs, cfg.sensor.rs), psnr_db=pick(args.psnr, cfg.sensor.psnr_db)),
        locating=dataclasses.replace(cfg.locating, consensus=cfg.locating.consensus if args.consensus is None else args.consensus / 100.0,
                                     solver=pick(args.solver, cfg.locating.solver)))
    cfg = dataclasses.replace(cfg, faults=_faults_from_args(args, parser, cfg))
    cfg = testbed_cli.apply_config(args, parser, cfg)
    try:
        cfg.validate()
        Vehicle.load(cfg.vehicle)
    except ConfigError as exc:
        parser.error(str(exc))
    except VehicleError as exc:
        parser.error(f"argument --vehicle: {exc}")
    return cfg


def _faults_from_args(args: argparse.Namespace, parser: argparse.ArgumentParser, cfg: SimConfig):
    faults = cfg.faults
    if args.fail_agents is not None:
        k, t = args.fail_agents
        per = cfg.agents_per_swarm
        if k >= per:
            parser.error(f"argument --fail-agents: K={k} is not below the {per} agents per swarm (a swarm must keep "
                         f"one); allowed: {FAIL_ALLOWED.replace('below the agents per swarm', f'below {per}')}")
        faults = dataclasses.replace(faults, fail_agents=k, fail_time=t)
    if args.sensor_dropout is not None:
        faults = dataclasses.replace(faults, sensor_dropout=args.sensor_dropout)
    if args.noise is not None:
        family, nu = args.noise
        faults = dataclasses.replace(faults, noise=family, noise_nu=faults.noise_nu if nu is None else nu)
    return faults


#: The flags that set the model or the seed: a replay takes all of them from its summary.
MODEL_FLAGS = ("scenario", "arena", "agents", "swarms", "policy", "duration", "seed", "vehicle", "targets", "rs",
               "consensus", "solver", "psnr", "mu", "fail_agents", "sensor_dropout", "noise", "config", "testbed")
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
    path = args.replay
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
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        fail(f"has a bad seed {seed!r}; allowed: an integer >= 0")
    if not isinstance(recorded["config"], dict):
        fail("has a bad config (not a JSON object)")
    try:
        cfg = from_dict(recorded["config"])
        cfg.validate()
        Vehicle.load(cfg.vehicle)
    except (ConfigError, VehicleError, TypeError, ValueError) as exc:
        fail(f"has a config that cannot be run: {exc}")
    return cfg, seed, recorded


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
        "metrics": {"avg_time": _json_number(m.avg_time), "avg_error": _json_number(m.avg_error),
                    "false_register_pct": _json_number(m.false_register_pct), "registered": m.registered,
                    "true_found": m.true_found, "false_registers": m.false_registers,
                    "time_per_registration": _json_number(m.time_per_registration),
                    "registrations": m.registrations},
    }


def _json_number(x: float):
    return None if x is None or not math.isfinite(x) else x


def write_atomic(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    tmp.write_text(text)
    os.replace(tmp, path)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    testbed_cli.check_flags(args, parser)
    if args.list_vehicles:
        for name in builtin_vehicles():
            v = Vehicle.load(name)
            print(f"{name:12s} {v.adapter:12s} {v.description}")
        return 0
    recorded = None
    if args.replay is not None:
        cfg, seed, recorded = replay_from_summary(args, parser)
    else:
        cfg = config_from_args(args, parser)
        seed = 0 if args.seed is None else args.seed
    for flag, path in (("--summary", args.summary), ("--rrd", args.rrd)):
        if path is not None and path.exists() and path.is_dir():
            parser.error(f"argument {flag}: {path} is a directory; allowed: a file path")

    import mujoco

    # MuJoCo's own warning handler prints a multi-line WARNING and appends to MUJOCO_LOG.TXT in
    # the working directory; the numerical guard reports every warning itself, in one line.
    previous_handler = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(lambda message: None)
    try:
        return _run(args, cfg, seed, recorded)
    finally:
        mujoco.set_mju_user_warning(previous_handler)


def _run(args: argparse.Namespace, cfg: SimConfig, seed: int, recorded: dict | None) -> int:
    """The run of :func:`main` once its input is good: 0 done, 1 numerical failure or a replay that differs."""
    import time

    from swarmsim.loop.guards import NumericalError
    from swarmsim.ui.live import run_with_recording

    rrd = None if args.no_rrd else (args.rrd or Path("results") / f"run_seed{seed}.rrd")
    started = time.perf_counter()
    controller = None
    try:
        controller = testbed_cli.make_controller(args)  # the controller node's link, or None (in-process)
        result = run_with_recording(cfg, seed, rrd, spawn=args.spawn, progress=not args.quiet and sys.stderr.isatty(),
                                    controller=controller)
    except (NumericalError, testbed_cli.TestbedError) as exc:
        summary = failure_summary(cfg, seed, exc, time.perf_counter() - started)
        if args.summary is not None:
            write_atomic(args.summary, json.dumps(summary, indent=1))
        differs = ""
        if recorded is not None and _comparable(summary) != _comparable(recorded):
            differs = f" (and the replay differs from {args.replay}, status {recorded.get('status', 'ok')!r})"
        sys.stderr.write(f"{PROG}: error: {exc}{differs}\n")
        return 1
    finally:
        testbed_cli.close_controller(controller)
    summary = summary_dict(result, cfg)
    if args.summary is not None:
        write_atomic(args.summary, json.dumps(summary, indent=1))
    if recorded is not None:
        ours, theirs = _comparable(summary), _comparable(recorded)
        if ours != theirs:
            keys = sorted(k for k in ours.keys() | theirs.keys() if ours.get(k) != theirs.get(k))
            sys.stderr.write(f"{PROG}: error: replay of {args.replay} differs from the recorded summary in: "
                             f"{', '.join(keys)}\n")
            return 1
        print(f"replay: the summary is identical to {args.replay} (apart from wall_seconds)")
    m = result.metrics
    print(f"sim_time {result.sim_time:.2f} in {result.wall_seconds:.1f} s wall; registered {m.registered} "
          f"(true targets found {m.true_found}/{len(result.targets)}, false {m.false_registers}); "
          f"avg time {m.avg_time:.3f}, avg error {m.avg_error:.3f}, false {m.false_register_pct:.1f}%")
    if rrd is not None:
        print(f"recording: {rrd}")
    if args.summary is not None:
        print(f"summary: {args.summary}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

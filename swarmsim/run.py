"""Run one simulation: ``python -m swarmsim.run --arena 20`` (every flag optional).

Defaults are the paper's case 1: arena 20, 32 agents in 4 swarms, divide-and-conquer,
20 targets, 50 time units. Writes a Rerun recording (``--rrd``, default
results/run_seed<SEED>.rrd) and, with ``--summary``, a JSON summary. Bad input gets a
one-line error and exit status 2 before anything is created; outputs are written to
temporary files and renamed into place only when complete.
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

import numpy as np

from swarmsim.config import POLICIES, ConfigError, SimConfig, with_overrides
from swarmsim.world import VehicleError, Vehicle, builtin_vehicles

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


# (flag, destination in SimConfig, parser, help); every flag defaults to the scenario's value.
def build_parser() -> argparse.ArgumentParser:
    from swarmsim.scenarios import SCENARIOS

    p = OneLineParser(prog=PROG, description=__doc__.split("\n\n")[0])
    d = SimConfig()
    num = _number
    p.add_argument("--scenario", choices=sorted(SCENARIOS), default="case1",
                   help="base set-up: " + "; ".join(f"{k}: {f.__doc__.splitlines()[0]}" for k, f in sorted(SCENARIOS.items())))
    p.add_argument("--arena", type=num(float, lambda v: v > 0, "a number > 0"), help=f"arena side L (default {d.arena_size:g})")
    p.add_argument("--agents", type=num(int, lambda v: v >= 1, "an integer >= 1"), help=f"number of agents N (default {d.n_agents})")
    p.add_argument("--swarms", type=num(int, lambda v: v >= 1, "an integer >= 1 dividing --agents"), help=f"number of swarms (default {d.n_swarms})")
    p.add_argument("--policy", choices=POLICIES, help=f"divide-and-conquer regions or roam the whole arena (default {d.search.policy})")
    p.add_argument("--duration", type=num(float, lambda v: v > 0, "a number > 0"), help=f"time limit (default {d.duration:g})")
    p.add_argument("--seed", type=num(int, lambda v: v >= 0, "an integer >= 0"), default=0, help="seed of every random draw (default 0)")
    p.add_argument("--vehicle", help=f"built-in vehicle name or path to a vehicle .xml (default {d.vehicle})")
    p.add_argument("--targets", type=num(int, lambda v: v >= 0, "an integer >= 0"), help=f"number of targets M (default {d.n_targets})")
    p.add_argument("--rs", type=num(float, lambda v: v > 0, "a number > 0"), help=f"sensing radius r_s (default {d.sensor.rs:g})")
    p.add_argument("--consensus", type=num(float, lambda v: 0 < v <= 100, "a percentage in (0, 100]"),
                   help=f"percent of a swarm at b = 1 that starts locating (default {100 * d.locating.consensus:g})")
    p.add_argument("--psnr", type=num(float, lambda v: True, "a number (dB)"), help=f"peak signal-to-noise ratio in dB (default {d.sensor.psnr_db:g})")
    p.add_argument("--mu", type=num(float, lambda v: 1 < v < 3, "a number in the open interval (1, 3)"), help=f"Lévy exponent of Eq. 13 (default {d.search.mu:g})")
    p.add_argument("--config", type=Path, help="TOML file overriding any model parameter (sections = SimConfig sub-configs)")
    p.add_argument("--summary", type=Path, help="write a JSON summary here")
    p.add_argument("--rrd", type=Path, help="Rerun recording path (default results/run_seed<SEED>.rrd)")
    p.add_argument("--no-rrd", action="store_true", help="do not record")
    p.add_argument("--spawn", action="store_true", help="open the recording in a Rerun viewer when the run ends")
    p.add_argument("--list-vehicles", action="store_true", help="list the built-in vehicles and exit")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    return p


def config_from_args(args: argparse.Namespace, parser: argparse.ArgumentParser) -> SimConfig:
    from swarmsim.scenarios import SCENARIOS

    cfg = SCENARIOS[args.scenario]()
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
        locating=dataclasses.replace(cfg.locating, consensus=cfg.locating.consensus if args.consensus is None else args.consensus / 100.0))
    try:
        cfg.validate()
        Vehicle.load(cfg.vehicle)
    except ConfigError as exc:
        parser.error(str(exc))
    except VehicleError as exc:
        parser.error(f"argument --vehicle: {exc}")
    return cfg


def summary_dict(result, cfg: SimConfig) -> dict:
    from swarmsim import __version__

    m = result.metrics
    return {
        "version": __version__,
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
    if args.list_vehicles:
        for name in builtin_vehicles():
            v = Vehicle.load(name)
            print(f"{name:12s} {v.adapter:12s} {v.description}")
        return 0
    cfg = config_from_args(args, parser)
    for flag, path in (("--summary", args.summary), ("--rrd", args.rrd)):
        if path is not None and path.exists() and path.is_dir():
            parser.error(f"argument {flag}: {path} is a directory; allowed: a file path")

    from swarmsim.live import run_with_recording

    rrd = None if args.no_rrd else (args.rrd or Path("results") / f"run_seed{args.seed}.rrd")
    result = run_with_recording(cfg, args.seed, rrd, spawn=args.spawn, progress=not args.quiet and sys.stderr.isatty())
    if args.summary is not None:
        write_atomic(args.summary, json.dumps(summary_dict(result, cfg), indent=1))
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

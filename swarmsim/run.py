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


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog=PROG, description=__doc__.split("\n\n")[0],
                      formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    d = SimConfig()
    p.add_argument("--arena", type=_number(float, lambda v: v > 0, "a number > 0"), default=d.arena_size, help="arena side L")
    p.add_argument("--agents", type=_number(int, lambda v: v >= 1, "an integer >= 1"), default=d.n_agents, help="number of agents N")
    p.add_argument("--swarms", type=_number(int, lambda v: v >= 1, "an integer >= 1 dividing --agents"), default=d.n_swarms, help="number of swarms")
    p.add_argument("--policy", choices=POLICIES, default=d.search.policy, help="divide-and-conquer regions or roam the whole arena")
    p.add_argument("--duration", type=_number(float, lambda v: v > 0, "a number > 0"), default=d.duration, help="time limit")
    p.add_argument("--seed", type=_number(int, lambda v: v >= 0, "an integer >= 0"), default=0, help="seed of every random draw")
    p.add_argument("--vehicle", default=d.vehicle, help="built-in vehicle name or path to a vehicle .xml")
    p.add_argument("--targets", type=_number(int, lambda v: v >= 0, "an integer >= 0"), default=d.n_targets, help="number of targets M")
    p.add_argument("--rs", type=_number(float, lambda v: v > 0, "a number > 0"), default=d.sensor.rs, help="sensing radius r_s")
    p.add_argument("--consensus", type=_number(float, lambda v: 0 < v <= 100, "a percentage in (0, 100]"),
                   default=100 * d.locating.consensus, help="percent of a swarm at b = 1 that starts locating")
    p.add_argument("--psnr", type=_number(float, lambda v: True, "a number (dB)"), default=d.sensor.psnr_db, help="peak signal-to-noise ratio in dB")
    p.add_argument("--mu", type=_number(float, lambda v: 1 < v < 3, "a number in the open interval (1, 3)"), default=d.search.mu, help="Lévy exponent of Eq. 13")
    p.add_argument("--config", type=Path, help="TOML file overriding any model parameter (sections = SimConfig sub-configs)")
    p.add_argument("--summary", type=Path, help="write a JSON summary here")
    p.add_argument("--rrd", type=Path, help="Rerun recording path (default results/run_seed<SEED>.rrd)")
    p.add_argument("--no-rrd", action="store_true", help="do not record")
    p.add_argument("--spawn", action="store_true", help="also stream to a Rerun viewer it starts")
    p.add_argument("--list-vehicles", action="store_true", help="list the built-in vehicles and exit")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    return p


def config_from_args(args: argparse.Namespace, parser: argparse.ArgumentParser) -> SimConfig:
    cfg = SimConfig()
    if args.config is not None:
        try:
            cfg = with_overrides(cfg, tomllib.loads(args.config.read_text()))
        except FileNotFoundError:
            parser.error(f"argument --config: file {args.config} does not exist")
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
            parser.error(f"argument --config: {args.config} is not valid TOML ({exc})")
        except ConfigError as exc:
            parser.error(f"argument --config: {exc}")
    if args.agents % args.swarms:
        parser.error(f"argument --swarms: {args.swarms} does not divide --agents {args.agents}; allowed: a divisor of {args.agents}")
    cfg = dataclasses.replace(
        cfg, arena_size=args.arena, n_agents=args.agents, n_swarms=args.swarms, duration=args.duration,
        n_targets=args.targets, vehicle=args.vehicle,
        search=dataclasses.replace(cfg.search, policy=args.policy, mu=args.mu),
        sensor=dataclasses.replace(cfg.sensor, rs=args.rs, psnr_db=args.psnr),
        locating=dataclasses.replace(cfg.locating, consensus=args.consensus / 100.0))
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

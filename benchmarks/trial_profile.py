"""Where a whole trial's time goes, set-up included, and what the world's compile cache saves.

    python benchmarks/trial_profile.py            # 60 case-1 trials of the default world
    python benchmarks/trial_profile.py --trials 20

Profiles ``run_trial`` (seeds 100 ..) with the standard library's cProfile (the compiled loop
is one call of the numba function ``run_steps`` from ``Simulation._advance``, so the profiler's
per-call cost does not touch it, and its time counts as ``_advance``'s own) and prints the share
of the total in: the loop, building the simulation (of which building the
world), and computing the metrics. Then the cost of compiling the default world from its
specs (``swarmsim.world.assembly._compile_world``) against copying the compiled model, which is what
``build_world`` does for every world after the first. The last line printed is JSON.
"""

from __future__ import annotations

import copy
import cProfile
import json
import os
import platform
import pstats
import statistics
import time

from swarmsim.config import SimConfig
from swarmsim.loop.simulation import run_trial
from swarmsim.world.assembly import Vehicle, _compile_world
from swarmsim.schema import OneLineParser
from swarmsim.sweeps.runner import progress_bar

#: (label, file suffix, function name) of the parts reported; cumulative time of each.
PARTS = [("the loop (Simulation._advance: compiled run_steps, refills)", "simulation.py", "_advance"),
         ("building the simulation (Simulation.__init__)", "simulation.py", "__init__"),
         ("  of which the world (build_world)", "assembly.py", "build_world"),
         ("computing the metrics (compute_metrics)", "metrics.py", "compute_metrics")]


def profile_trials(cfg: SimConfig, trials: int) -> dict:
    run_trial(cfg, 0)  # kernels loaded, world compiled: the steady state of a sweep worker
    profiler = cProfile.Profile()
    profiler.enable()
    for seed in range(100, 100 + trials):
        run_trial(cfg, seed)
    profiler.disable()
    stats = pstats.Stats(profiler).stats
    total = sum(tt for (_, _, _), (_, _, tt, _, _) in stats.items())
    shares = {}
    for label, suffix, name in PARTS:
        shares[label] = sum(ct for (file, _, func), (_, _, _, ct, _) in stats.items()
                            if file.endswith(suffix) and func == name) / total
    return {"total_s": total, "shares": shares}


def compile_vs_copy(cfg: SimConfig, rounds: int) -> tuple[float, float]:
    vehicle = Vehicle.load(cfg.vehicle)
    compiles, copies = [], []
    for _ in range(rounds):
        t0 = time.perf_counter()
        model, _ = _compile_world(cfg.arena_size, cfg.n_agents, vehicle, cfg.timestep, True)
        t1 = time.perf_counter()
        copy.copy(model)
        copies.append(time.perf_counter() - t1)
        compiles.append(t1 - t0)
    return statistics.median(compiles), statistics.median(copies)


def main(argv=None) -> dict:
    p = OneLineParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--trials", type=int, default=60)
    p.add_argument("--rounds", type=int, default=20, help="rounds of the compile-vs-copy timing")
    args = p.parse_args(argv)
    if args.trials < 1 or args.rounds < 1:
        p.error("--trials and --rounds must be integers >= 1")
    cfg = SimConfig()
    with progress_bar(2, "trial_profile", unit="part") as bar:  # the profiled trials, the compile timing
        prof = profile_trials(cfg, args.trials)
        bar.update()
        compile_s, copy_s = compile_vs_copy(cfg, args.rounds)
        bar.update()
    print(f"{args.trials} case-1 trials of the default world, one process: {prof['total_s']:.2f} s profiled")
    for label, share in prof["shares"].items():
        print(f"  {label:<48} {100 * share:5.1f}%")
    print(f"compile the default world from its specs: {1e3 * compile_s:.1f} ms; copy the compiled model: "
          f"{1e3 * copy_s:.2f} ms (medians of {args.rounds})")
    result = {"trials": args.trials, "total_s": round(prof["total_s"], 3),
              "shares": {k.strip(): round(v, 4) for k, v in prof["shares"].items()},
              "compile_ms": round(1e3 * compile_s, 2), "copy_ms": round(1e3 * copy_s, 3),
              "cpus": os.cpu_count(), "machine": platform.machine()}
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    from _cli import run  # benchmarks/_cli.py: one line and 130 / 143 on a signal

    run(main)

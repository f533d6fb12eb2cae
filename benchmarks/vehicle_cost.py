"""Search performance and step cost of every built-in vehicle (issue 6).

    python benchmarks/vehicle_cost.py                    # 20 seeds, 2 workers, 3 timing rounds
    python benchmarks/vehicle_cost.py --seeds 5 --rounds 1 --vehicles microcar

For each vehicle, on the paper's case 1 (``SimConfig()`` defaults: arena 20, 4 swarms of 8
under divide-and-conquer, 20 targets, 50 time units) with only ``vehicle`` changed:

(a) the three metrics of Section 5 (average time to register a target, average error of
    true registrations, percentage of false registrations), mean and 95% Student-t CI over
    seeds 0..N-1, run with ``swarmsim.loop.simulation.run_trial`` on a
    ``concurrent.futures.ProcessPoolExecutor`` (2 workers by default);
(b) the step cost: CPU time per physics step of the full loop (``Simulation.run``, the
    compiled loop every vehicle uses: sensing, filters, controller, adapter, ``mj_step``) over
    the whole duration without early end, divided by the bare ``mj_step`` cost of the same
    world with zero controls, from the same initial state, for the same number of steps (one
    ``nstep`` call); the worlds of seeds 0..``--timing-seeds``-1 timed together (a trial's cost
    depends on its seed), floor and loop back to back in each of ``--rounds`` rounds, the ratio
    the median of the rounds' ratios (``benchmarks/step_cost.py``'s ``interleaved``), in this
    process, one vehicle after the other, after the sweep.

The last line printed is JSON.
"""

from __future__ import annotations

import dataclasses
import os
import platform
import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import mujoco

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout's packages first
sys.path.insert(1, str(Path(__file__).resolve().parent))
import step_cost as step_cost_module  # noqa: E402  (the floor, loop and replay measurements)
from _cli import print_json  # noqa: E402
from swarmsim.config import SimConfig
from swarmsim.loop.simulation import run_trial
from swarmsim.sweeps import mean_ci
from swarmsim.world.assembly import Vehicle, VehicleError, builtin_vehicles
from swarmsim.schema import OneLineParser, count_arg
from swarmsim.sweeps.runner import progress_bar

METRICS = ("avg_time", "avg_error", "false_register_pct")


def step_cost(cfg: SimConfig, seeds: list[int], rounds: int, bar=None) -> dict:
    """benchmarks/step_cost.py's interleaved measurement for this vehicle: the loop
    (``Simulation.run``, the compiled loop every vehicle uses, whole duration, no early end), the
    floor (bare mj_step, zero controls, same world and start, as many steps) and the loop's own
    trajectory replayed through bare mj_step (its physics without the algorithm), back to back in
    each round; the ratios are medians of the rounds' ratios."""
    m = step_cost_module.interleaved(cfg, seeds, rounds, bar)
    return {"floor_us_per_step": m["floor_cpu"], "loop_us_per_step": m["loop_cpu"],
            "replay_us_per_step": m["replay_cpu"], "step_cost_ratio": m["ratio_cpu"],
            "replay_ratio": m["replay_ratio_cpu"], "floor_wall_us": m["floor"], "loop_wall_us": m["loop"],
            "step_cost_ratio_wall": m["ratio"], "step_cost_ratio_by_seed": m["ratio_by_seed"]}


def main(argv=None) -> dict:
    p = OneLineParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seeds", type=count_arg(0, 100_000, " (0: timing only)"), default=20,
                   help="seeds 0..N-1 per vehicle, at most 100000 (default 20; 0: timing only)")
    p.add_argument("--workers", type=count_arg(1, 1024), default=2, help="process pool size (default 2)")
    p.add_argument("--rounds", type=count_arg(1, 1000), default=3, help="timing rounds per measurement (default 3)")
    p.add_argument("--timing-seeds", type=count_arg(1, 1000), default=5,
                   help="world seeds 0..N-1 timed together in each round of the step cost (default 5)")
    p.add_argument("--vehicles", nargs="+", default=None, help="vehicles (default: every built-in)")
    args = p.parse_args(argv)
    vehicles = args.vehicles or list(builtin_vehicles())
    for v in vehicles:  # a bad name fails here, not in a worker
        try:
            Vehicle.load(v)
        except VehicleError as e:
            p.error(f"argument --vehicles: {' '.join(str(e).split())}")
    base = SimConfig()
    configs = {v: dataclasses.replace(base, vehicle=v) for v in vehicles}
    seeds = list(range(args.seeds))

    bar = progress_bar(len(vehicles) * (len(seeds) + args.rounds * args.timing_seeds), "vehicle_cost", unit="run")
    t0 = time.perf_counter()
    trials = {}
    if seeds:
        with ProcessPoolExecutor(max_workers=args.workers) as pool:
            futures = {(v, s): pool.submit(run_trial, configs[v], s) for v in vehicles for s in seeds}
            for f in futures.values():
                f.add_done_callback(lambda _: bar.update())
            trials = {key: f.result() for key, f in futures.items()}
    sweep_seconds = time.perf_counter() - t0

    report = {}
    for v in vehicles:
        rows = [trials[(v, s)]["metrics"] for s in seeds]
        entry = {}
        for metric in METRICS if rows else ():
            mean, half, n = mean_ci(r[metric] for r in rows)
            entry[metric] = {"mean": mean, "ci95": half, "n": n}
        entry["true_found_mean"] = statistics.fmean(r["true_found"] for r in rows) if rows else float("nan")
        entry["false_registers_total"] = sum(r["false_registers"] for r in rows)
        entry.update(step_cost(configs[v], list(range(args.timing_seeds)), args.rounds, bar))
        report[v] = entry
    bar.close()

    which = f"seeds 0-{args.seeds - 1}" if args.seeds else "timing only"
    print(f"case 1 (arena {base.arena_size:g}, {base.n_swarms} x {base.agents_per_swarm}, {base.search.policy}, "
          f"{base.n_targets} targets, T = {base.duration:g}, dt = {base.timestep:g}); {which}; "
          f"{args.workers} workers, sweep {sweep_seconds:.0f} s")
    print(f"{'vehicle':12s} {'avg time':>16s} {'avg error':>16s} {'false %':>14s} {'found/20':>9s} "
          f"{'floor us':>9s} {'loop us':>8s} {'ratio':>6s} {'replay us':>9s} {'replay ratio':>12s}")
    for v, e in report.items():
        cell = lambda m, f: f"{e[m]['mean']:{f}} +- {e[m]['ci95']:{f}}" if m in e else "-"
        print(f"{v:12s} {cell('avg_time', '.3f'):>16s} {cell('avg_error', '.3f'):>16s} "
              f"{cell('false_register_pct', '.2f'):>14s} {e['true_found_mean']:9.2f} "
              f"{e['floor_us_per_step']:9.1f} {e['loop_us_per_step']:8.1f} {e['step_cost_ratio']:6.2f} "
              f"{e['replay_us_per_step']:9.1f} {e['replay_ratio']:12.2f}")
    out = {"config": "case1 SimConfig() defaults", "seeds": args.seeds, "workers": args.workers, "rounds": args.rounds,
           "timing_seeds": args.timing_seeds,
           "machine": {"cpu_count": os.cpu_count(), "platform": platform.platform(),
                       "mujoco": mujoco.__version__},
           "sweep_seconds": sweep_seconds, "vehicles": report}
    print_json(out)
    return out


if __name__ == "__main__":
    from _cli import run  # benchmarks/_cli.py: one line and 130 / 143 on a signal

    run(main)

"""What the locating phases of whole runs achieve, and how often a swarm locates again where it
has just located for nothing (README, "Beyond the paper": leaving an unresolved site).

    python benchmarks/locating_phases.py                 # 30 case-1 trials (seeds 0-29), 2 workers
    python benchmarks/locating_phases.py --seeds 10 --workers 1

For three configurations of the default preset's case 1 (``SimConfig()``: 4 swarms of 8 under
divide, 20 targets, 50 time units) run for the whole duration (``Simulation.step``, no early
end: a run whose targets cannot all be registered spends its tail this way too):

- ``default preset``;
- ``unresolved site not left`` (``locating.leave_unresolved = false``);
- ``0.5.0's rules`` (also ``beside_radius = duplicate_radius``: a target found beside a
  re-examined registration held to 0.5, not 0.3).

Each locating phase is classified by what changed in the registrations over the step it ended
in: *registered* (a registration added), *moved* (one moved, none added) or *nothing*; a phase
that starts with the swarm's centre within r_s + its radius of where the same swarm's previous
phase ended with *nothing* is a *repeat*. Printed per configuration: phases, their outcomes,
repeats and the swarm-time spent in them, the true registrations per run, and the share of the
repeats that changed anything. The last line printed is JSON.
"""

from __future__ import annotations

import json
import math
import os
import platform
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout's packages first

from swarmsim.analysis.metrics import compute_metrics  # noqa: E402
from swarmsim.config import SimConfig, with_overrides  # noqa: E402
from swarmsim.loop.simulation import Simulation  # noqa: E402
from swarmsim.schema import OneLineParser  # noqa: E402
from swarmsim.sweeps.runner import progress_bar  # noqa: E402

CONFIGS = {
    "default preset": {},
    "unresolved site not left": {"locating": {"leave_unresolved": False}},
    "0.5.0's rules": {"locating": {"leave_unresolved": False, "beside_radius": SimConfig().locating.duplicate_radius}},
}
OUTCOMES = ("registered", "moved", "nothing")


def phases_of_run(overrides: dict, seed: int) -> dict:
    """One whole run's locating phases: counts by outcome, repeats (and their outcomes and
    swarm-time), and the run's true registrations."""
    cfg = with_overrides(SimConfig(), overrides)
    sim = Simulation(cfg, seed)
    rs = cfg.sensor.rs
    st = sim.own_controller.state
    n_swarms = st.phase.shape[0]
    phase = st.phase.copy()
    registered, version = int(st.n_registered[0]), int(st.reg_version[0])
    empty_end = [None] * n_swarms  # centre where the swarm's last phase ended with nothing changed
    repeat = [False] * n_swarms
    started = [0.0] * n_swarms
    out = {"phases": 0, **dict.fromkeys(OUTCOMES, 0), "repeats": 0, "repeat_time": 0.0,
           **{f"repeat_{o}": 0 for o in OUTCOMES}}
    for _ in range(sim.n_control_steps):
        t = sim.time
        sim.step()
        st = sim.own_controller.state
        added = int(st.n_registered[0]) > registered
        changed = int(st.reg_version[0]) != version
        for s in range(n_swarms):
            if st.phase[s] and not phase[s]:
                out["phases"] += 1
                started[s] = t
                site = empty_end[s]
                repeat[s] = site is not None and math.dist(st.centre[s], site) <= rs + float(st.radius[s])
                out["repeats"] += repeat[s]
            elif phase[s] and not st.phase[s]:
                outcome = "registered" if added else "moved" if changed else "nothing"
                out[outcome] += 1
                if repeat[s]:
                    out[f"repeat_{outcome}"] += 1
                    out["repeat_time"] += t - started[s]
                empty_end[s] = tuple(st.centre[s]) if outcome == "nothing" else None
        phase = st.phase.copy()
        registered, version = int(st.n_registered[0]), int(st.reg_version[0])
    out["true_found"] = compute_metrics(sim.controller.registrations, sim.targets, rs, sim.time,
                                        cfg.arena_size).true_found
    return out


def _job(args: tuple) -> tuple[str, dict]:
    name, seed = args
    return name, phases_of_run(CONFIGS[name], seed)


def main(argv=None) -> dict:
    p = OneLineParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seeds", type=int, default=30, help="seeds 0..N-1 per configuration (default 30)")
    p.add_argument("--workers", type=int, default=2, help="process pool size (default 2)")
    args = p.parse_args(argv)
    if args.seeds < 1 or args.workers < 1:
        p.error("--seeds and --workers must be integers >= 1")
    jobs = [(name, seed) for name in CONFIGS for seed in range(args.seeds)]
    results = []
    with ProcessPoolExecutor(args.workers) as pool, progress_bar(len(jobs), "locating_phases") as bar:
        for result in pool.map(_job, jobs):
            results.append(result)
            bar.update()
    report = {}
    for name in CONFIGS:
        runs = [r for n, r in results if n == name]
        total = {k: sum(r[k] for r in runs) for k in runs[0]}
        total["true_found_per_run"] = total.pop("true_found") / len(runs)
        report[name] = total
    print(f"case 1 (SimConfig()), seeds 0-{args.seeds - 1}, whole duration ({SimConfig().duration:g}), no early end; "
          f"{args.workers} workers")
    print(f"{'configuration':26s} {'phases':>6s} {'registered':>10s} {'moved':>6s} {'nothing':>7s} {'repeats':>7s} "
          f"{'changed':>7s} {'repeat time':>11s} {'found/run':>9s}")
    for name, r in report.items():
        changed = r["repeat_registered"] + r["repeat_moved"]
        print(f"{name:26s} {r['phases']:6d} {r['registered']:10d} {r['moved']:6d} {r['nothing']:7d} "
              f"{r['repeats']:7d} {changed:7d} {r['repeat_time']:11.1f} {r['true_found_per_run']:9.2f}")
    out = {"seeds": args.seeds, "configs": report, "cpus": os.cpu_count(), "machine": platform.machine()}
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    from _cli import run  # benchmarks/_cli.py: one line and 130 / 143 on a signal

    run(main)

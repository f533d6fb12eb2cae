"""Metric impact of the physics timestep / control interval on the default run (case 1).

    python benchmarks/timestep_eval.py                       # seeds 0..9
    python benchmarks/timestep_eval.py --seeds 20 --out timestep.json
    python benchmarks/timestep_eval.py --seeds 2 --duration 5 # a quick look

Runs seeds 0..N-1 (``--seeds``, default 10) of SimConfig() (``--duration`` overrides its
duration, 50) for each (timestep, control_interval) in CONFIGS on ``--workers`` worker
processes (default 2), each trial a ``Simulation(cfg, seed).run()`` (early end included);
prints a Markdown table of the paper's metrics (mean ± standard error over seeds; nan with
one seed) and the CPU cost per trial and per simulated time unit (each trial's own process
CPU time). ``--out FILE`` also writes every trial's row as JSON. Changing either setting is
a model change: per-seed trajectories differ, so compare the distributions. The last line
printed is JSON: the per-configuration means.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import platform
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # this checkout's packages first

from swarmsim.config import SimConfig  # noqa: E402
from swarmsim.loop.simulation import Simulation  # noqa: E402
from swarmsim.schema import OneLineParser, arg_type, count_arg, spec_of  # noqa: E402
from swarmsim.sweeps.files import atomic_write_text, folder_problem, output_problem  # noqa: E402
from swarmsim.sweeps.runner import progress_bar  # noqa: E402
from swarmsim.sweeps.tasks import MAX_TRIALS, MAX_WORKERS  # noqa: E402

CONFIGS = [(0.01, 5), (0.02, 2), (0.02, 3), (0.025, 2), (0.05, 1), (0.01, 10), (0.02, 5)]


def one(args):
    dt, ci, seed, duration = args
    cfg = dataclasses.replace(SimConfig(), timestep=dt, control_interval=ci)
    if duration is not None:
        cfg = dataclasses.replace(cfg, duration=duration)
    c0 = time.process_time()
    r = Simulation(cfg, seed).run()
    cpu = time.process_time() - c0
    m = r.metrics
    return dict(dt=dt, ci=ci, seed=seed, avg_time=m.avg_time, avg_error=m.avg_error, false_pct=m.false_register_pct,
                registered=m.registered, true_found=m.true_found, false_registers=m.false_registers,
                sim_time=r.sim_time, sim_steps=r.sim_steps, cpu=cpu)


def _mean_se(v) -> str:
    v = np.array([x for x in v if x == x], float)
    return f"{v.mean():6.3f} ± {v.std(ddof=1) / math.sqrt(len(v)):5.3f}" if len(v) > 1 else "nan"


def _mean(v) -> float | None:
    v = [x for x in v if x == x]
    return round(float(np.mean(v)), 4) if v else None


def main(argv=None) -> dict:
    p = OneLineParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seeds", type=count_arg(1, MAX_TRIALS), default=10, metavar="N",
                   help="seeds 0..N-1 per configuration")
    p.add_argument("--out", default=None, metavar="FILE", help="write every trial's row as JSON to FILE")
    p.add_argument("--duration", type=arg_type(spec_of(SimConfig, "duration")), default=None, help="override SimConfig.duration (default 50)")
    p.add_argument("--workers", type=count_arg(1, MAX_WORKERS), default=2, help="worker processes")
    args = p.parse_args(argv)
    if args.out is not None:  # found now, not after every trial has run
        out = Path(args.out)
        problem = folder_problem(out.parent) or output_problem(out)
        if problem:
            p.error(f"argument --out: {problem}; allowed: a file path in a folder where files can be written")
    for dt, ci in CONFIGS:  # a bad override fails here, not in a worker
        cfg = dataclasses.replace(SimConfig(), timestep=dt, control_interval=ci)
        if args.duration is not None:
            cfg = dataclasses.replace(cfg, duration=args.duration)
        cfg.validate()

    Simulation(dataclasses.replace(SimConfig(), duration=1.0), 0).run()  # kernels loaded before the workers fork
    jobs = [(dt, ci, s, args.duration) for dt, ci in CONFIGS for s in range(args.seeds)]
    rows = []
    with ProcessPoolExecutor(args.workers) as ex, progress_bar(len(jobs), "timestep_eval") as bar:
        for row in ex.map(one, jobs):
            rows.append(row)
            bar.update()
    if args.out:
        atomic_write_text(args.out, json.dumps(rows))

    duration = args.duration if args.duration is not None else SimConfig().duration
    print(f"SimConfig() case 1, duration {duration}, seeds 0..{args.seeds - 1}, {args.workers} workers, "
          f"{os.cpu_count()} CPUs")
    print("| timestep | control_interval | control dt | avg_time | avg_error | false % | true found | registered "
          "| CPU s / trial | CPU µs per sim time unit |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    summary = []
    for dt, ci in CONFIGS:
        rs = [r for r in rows if r["dt"] == dt and r["ci"] == ci]
        cpu = float(np.mean([r["cpu"] for r in rs]))
        per_t = 1e6 * sum(r["cpu"] for r in rs) / sum(r["sim_time"] for r in rs)
        print(f"| {dt} | {ci} | {dt * ci:.2f} | {_mean_se([r['avg_time'] for r in rs])} | "
              f"{_mean_se([r['avg_error'] for r in rs])} | {_mean_se([r['false_pct'] for r in rs])} | "
              f"{np.mean([r['true_found'] for r in rs]):.1f} | {np.mean([r['registered'] for r in rs]):.1f} | "
              f"{cpu:.3f} | {per_t:.0f} |")
        summary.append({"timestep": dt, "control_interval": ci, "avg_time": _mean([r["avg_time"] for r in rs]),
                        "avg_error": _mean([r["avg_error"] for r in rs]),
                        "false_pct": _mean([r["false_pct"] for r in rs]),
                        "true_found": _mean([r["true_found"] for r in rs]),
                        "registered": _mean([r["registered"] for r in rs]), "cpu_s_per_trial": round(cpu, 4),
                        "cpu_us_per_sim_time": round(per_t, 1)})
    result = {"configs": summary, "seeds": args.seeds, "duration": duration, "workers": args.workers,
              "cpus": os.cpu_count(), "machine": platform.machine()}
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    from _cli import run  # benchmarks/_cli.py: one line and 130 / 143 on a signal

    run(main)

"""Metric impact of the physics timestep / control interval on the default run (case 1).

    python benchmarks/timestep_eval.py [N_SEEDS [OUT.json]]

Runs seeds 0..N-1 (default 10) of SimConfig() for each (timestep, control_interval) in
CONFIGS on two worker processes; prints a Markdown table of the paper's metrics (mean ±
standard error over seeds) and the CPU cost per simulated time unit. Changing either is a
model change: per-seed trajectories differ, so compare the distributions.
"""
import dataclasses, json, math, sys, time
from concurrent.futures import ProcessPoolExecutor
import numpy as np
from swarmsim.config import SimConfig
from swarmsim.loop.simulation import Simulation

CONFIGS = [(0.01, 5), (0.02, 2), (0.02, 3), (0.025, 2), (0.05, 1), (0.01, 10), (0.02, 5)]

def one(args):
    dt, ci, seed = args
    cfg = dataclasses.replace(SimConfig(), timestep=dt, control_interval=ci)
    c0 = time.process_time()
    r = Simulation(cfg, seed).run()
    cpu = time.process_time() - c0
    m = r.metrics
    return dict(dt=dt, ci=ci, seed=seed, avg_time=m.avg_time, avg_error=m.avg_error, false_pct=m.false_register_pct,
                registered=m.registered, true_found=m.true_found, false_registers=m.false_registers,
                sim_time=r.sim_time, sim_steps=r.sim_steps, cpu=cpu)

if __name__ == "__main__":
    seeds = range(int(sys.argv[1]) if len(sys.argv) > 1 else 10)
    Simulation(dataclasses.replace(SimConfig(), duration=1.0), 0).run()
    jobs = [(dt, ci, s) for dt, ci in CONFIGS for s in seeds]
    with ProcessPoolExecutor(2) as ex:
        rows = list(ex.map(one, jobs))
    if len(sys.argv) > 2:
        json.dump(rows, open(sys.argv[2], "w"))
    def ms(v):
        v = np.array([x for x in v if x == x], float)
        return f"{v.mean():6.3f} ± {v.std(ddof=1) / math.sqrt(len(v)):5.3f}" if len(v) > 1 else "nan"
    print("| timestep | control_interval | control dt | avg_time | avg_error | false % | true found | registered | CPU s / trial | CPU µs per sim time unit |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for dt, ci in CONFIGS:
        rs = [r for r in rows if r["dt"] == dt and r["ci"] == ci]
        cpu = np.mean([r["cpu"] for r in rs]); per_t = 1e6 * sum(r["cpu"] for r in rs) / sum(r["sim_time"] for r in rs)
        print(f"| {dt} | {ci} | {dt * ci:.2f} | {ms([r['avg_time'] for r in rs])} | {ms([r['avg_error'] for r in rs])} | "
              f"{ms([r['false_pct'] for r in rs])} | {np.mean([r['true_found'] for r in rs]):.1f} | {np.mean([r['registered'] for r in rs]):.1f} | {cpu:.3f} | {per_t:.0f} |")

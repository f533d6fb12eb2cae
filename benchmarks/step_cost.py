"""Cost per physics step of the whole simulation loop against the bare MuJoCo floor.

    python benchmarks/step_cost.py                # default world (SimConfig defaults)
    python benchmarks/step_cost.py --rounds 7 --trials 5
    python benchmarks/step_cost.py --reference    # the readable numpy reference path
    python benchmarks/step_cost.py --compare-reference  # fast path, then the reference, same process
    python benchmarks/step_cost.py --numba-compile  # also numba's first-call compile vs cached
    python benchmarks/step_cost.py --timestep 0.025 --control-interval 2   # another time discretisation
    python benchmarks/step_cost.py --no-guard     # without the numerical guard (its cost: the difference)

Measures, for the default 32-agent world and one seed:

(a) the floor: ``mj_step`` with zero controls on the same world, from the same initial
    state, for the same number of physics steps as (b) (one ``nstep`` call; the loop's call
    pattern of ``control_interval`` steps per call is printed beside it);
(b) the full loop as the sweeps run it: the compiled loop (``swarmsim.loop.stepper``:
    read state, sensor field + noise, filters, consensus, locating, steering, force law,
    adapter, guard, write controls, ``mj_step``) for the whole trial duration, no early
    end, no Rerun; and beside it the per-step loop, ``Simulation.step`` repeated (what a
    run with a per-step callback, e.g. a Rerun recording, uses);

each the median of ``--rounds`` rounds from a freshly built simulation, and their ratio, in
wall-clock time and in this process's CPU time (the machine is shared: CPU time is the
steadier number). Also the time the loop spends inside ``mj_step`` itself, which exceeds the
floor when the flocked agents touch.
Then trials per minute on one core for the paper's case 1 (duration 50, 20 targets) and
case 2 (duration 200, 5 targets), from ``--trials`` timed ``run_trial`` calls (build
included, early end included).

Then the same for a batch of ``--batch`` B trials (seeds seed .. seed + B - 1) run together on
``--threads`` T threads of this process (``swarmsim.loop.batch``: each trial its own MjData, the
compiled loop releasing the GIL): the floor is those B MjData stepped with zero controls on
the same T threads, the full loop the B compiled trials; per trial-step = wall (or this
process's CPU, all threads) / (B x physics steps); trials per minute per process and per
thread, from ``run_batch`` of B trials per case. ``--batch 0`` skips it. The last line printed
is JSON.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor

import mujoco

from swarmsim.loop.batch import run_batch
from swarmsim.loop.stepper import run_compiled
from swarmsim.config import SimConfig
from swarmsim.loop.simulation import Simulation, run_trial

#: --no-guard: time the loop without the numerical guard (swarmsim.loop.guards), to measure its cost.
GUARD = True


def _fresh(cfg: SimConfig, seed: int, reference: bool) -> Simulation:
    return Simulation(cfg, seed, fast=not reference, guard=GUARD)


def floor_us(cfg: SimConfig, seed: int, n_steps: int, rounds: int, per_call: int | None = None) -> tuple[float, float]:
    """Median (wall, CPU) µs per physics step of bare mj_step, zero controls, from the trial's initial state."""
    sim = Simulation(cfg, seed)
    m, d = sim.world.model, sim.world.data
    qpos, qvel, act_time = d.qpos.copy(), d.qvel.copy(), d.time
    out, cpu = [], []
    for _ in range(rounds):
        mujoco.mj_resetData(m, d)
        d.qpos[:] = qpos
        d.qvel[:] = qvel
        d.time = act_time
        d.ctrl[:] = 0.0
        mujoco.mj_forward(m, d)
        t0, c0 = time.perf_counter(), time.process_time()
        if per_call is None:
            mujoco.mj_step(m, d, nstep=n_steps)
        else:
            for _ in range(n_steps // per_call):
                mujoco.mj_step(m, d, nstep=per_call)
        out.append((time.perf_counter() - t0) / n_steps * 1e6)
        cpu.append((time.process_time() - c0) / n_steps * 1e6)
    return statistics.median(out), statistics.median(cpu)


def compiled_loop_us(cfg: SimConfig, seed: int, rounds: int) -> tuple[float, float, int]:
    """Median (wall, CPU) µs per physics step of the compiled loop (swarmsim.loop.stepper) over
    the whole duration (no early end)."""
    out, cpu = [], []
    steps = 0
    for _ in range(rounds):
        sim = _fresh(cfg, seed, False)
        t0, c0 = time.perf_counter(), time.process_time()
        run_compiled(sim, early_end=False)
        out.append((time.perf_counter() - t0) / sim.sim_steps * 1e6)
        cpu.append((time.process_time() - c0) / sim.sim_steps * 1e6)
        steps = sim.sim_steps
    return statistics.median(out), statistics.median(cpu), steps


def loop_us(cfg: SimConfig, seed: int, rounds: int, reference: bool = False) -> tuple[float, float, float, int]:
    """Median (wall, CPU, wall inside mj_step) µs per physics step of Simulation.step over the
    whole duration (no early end). The last is the loop's own physics, contacts as they occur."""
    out, cpu, phys = [], [], []
    steps = 0
    for _ in range(rounds):
        sim = _fresh(cfg, seed, reference)
        n = sim.n_control_steps
        world_step, in_step = sim.world.step, [0.0]

        def timed_step(nstep, _step=world_step, _acc=in_step):
            t = time.perf_counter()
            _step(nstep)
            _acc[0] += time.perf_counter() - t

        sim.world.step = timed_step
        t0, c0 = time.perf_counter(), time.process_time()
        for _ in range(n):
            sim.step()
        out.append((time.perf_counter() - t0) / sim.sim_steps * 1e6)
        cpu.append((time.process_time() - c0) / sim.sim_steps * 1e6)
        phys.append(in_step[0] / sim.sim_steps * 1e6)
        steps = sim.sim_steps
    return statistics.median(out), statistics.median(cpu), statistics.median(phys), steps


def trials_per_minute(cfg: SimConfig, seeds: list[int], reference: bool = False) -> tuple[float, float]:
    """(trials per minute on one core, mean seconds per trial) from timed trials, build included."""
    walls = []
    for seed in seeds:
        t0 = time.perf_counter()
        if reference:
            _fresh(cfg, seed, True).run()
        else:
            run_trial(cfg, seed)
        walls.append(time.perf_counter() - t0)
    mean = statistics.fmean(walls)
    return 60.0 / mean, mean


def _threaded(fn, items, threads: int) -> tuple[float, float]:
    """(wall, this process's CPU) seconds of fn over items on ``threads`` threads."""
    t0, c0 = time.perf_counter(), time.process_time()
    with ThreadPoolExecutor(threads) as pool:
        list(pool.map(fn, items))
    return time.perf_counter() - t0, time.process_time() - c0


def batch_us(cfg: SimConfig, seeds: list[int], rounds: int, threads: int) -> dict:
    """Median (wall, CPU) µs per trial-step of the floor and of the compiled loop for a batch of
    trials on ``threads`` threads (see the module docstring)."""
    floor, floor_cpu, loop, loop_cpu = [], [], [], []
    n_steps = 0
    for _ in range(rounds):
        sims = [_fresh(cfg, seed, False) for seed in seeds]
        n_steps = sims[0].n_control_steps * cfg.control_interval
        for sim in sims:
            sim.world.data.ctrl[:] = 0.0
            mujoco.mj_forward(sim.world.model, sim.world.data)
        w, c = _threaded(lambda sim, n=n_steps: mujoco.mj_step(sim.world.model, sim.world.data, nstep=n), sims,
                         threads)
        floor.append(w / (len(sims) * n_steps) * 1e6)
        floor_cpu.append(c / (len(sims) * n_steps) * 1e6)
        sims = [_fresh(cfg, seed, False) for seed in seeds]
        w, c = _threaded(lambda sim: run_compiled(sim, early_end=False), sims, threads)
        steps = sum(sim.sim_steps for sim in sims)
        loop.append(w / steps * 1e6)
        loop_cpu.append(c / steps * 1e6)
    f, fc, lp, lc = (statistics.median(x) for x in (floor, floor_cpu, loop, loop_cpu))
    return {"floor_us": round(f, 2), "floor_cpu_us": round(fc, 2), "loop_us": round(lp, 2),
            "loop_cpu_us": round(lc, 2), "ratio": round(lp / f, 3), "ratio_cpu": round(lc / fc, 3)}


def batch_trials_per_minute(cfg: SimConfig, seeds: list[int], threads: int) -> float:
    """Trials per minute of the process running ``run_batch`` of the seeds, build included."""
    t0 = time.perf_counter()
    run_batch([(cfg, seed) for seed in seeds], threads=threads)
    return 60.0 * len(seeds) / (time.perf_counter() - t0)


def measure_batch(cfg: SimConfig, seed: int, rounds: int, batch: int, threads: int) -> dict:
    seeds = list(range(seed, seed + batch))
    r = batch_us(cfg, seeds, rounds, threads)
    tseeds = list(range(100, 100 + batch))
    tpm1 = batch_trials_per_minute(dataclasses.replace(cfg, duration=50.0, n_targets=20), tseeds, threads)
    tpm2 = batch_trials_per_minute(dataclasses.replace(cfg, duration=200.0, n_targets=5), tseeds, threads)
    r.update({"B": batch, "threads": threads,
              "case1_trials_per_min": round(tpm1, 1), "case1_trials_per_min_per_thread": round(tpm1 / threads, 1),
              "case2_trials_per_min": round(tpm2, 1), "case2_trials_per_min_per_thread": round(tpm2 / threads, 1)})
    return r


def _batch_table(r: dict) -> list[tuple[str, str]]:
    tag = f"[batch B={r['B']}, {r['threads']} threads]"
    return [
        (f"{tag} floor: B MjData, zero controls", f"{r['floor_us']:8.2f} µs/trial-step  (CPU {r['floor_cpu_us']:.2f})"),
        (f"{tag} full loop: B compiled trials", f"{r['loop_us']:8.2f} µs/trial-step  (CPU {r['loop_cpu_us']:.2f})"),
        (f"{tag} ratio loop / floor", f"{r['ratio']:8.2f} x      (CPU {r['ratio_cpu']:.2f} x)"),
        (f"{tag} case 1, B trials", f"{r['case1_trials_per_min']:8.1f} trials/min "
                                    f"({r['case1_trials_per_min_per_thread']:.1f} per thread)"),
        (f"{tag} case 2, B trials", f"{r['case2_trials_per_min']:8.1f} trials/min "
                                    f"({r['case2_trials_per_min_per_thread']:.1f} per thread)"),
    ]


_COMPILE_PROBE = r"""
import time, json, dataclasses
t0 = time.perf_counter()
from swarmsim.config import SimConfig, StartParams
from swarmsim.loop.simulation import Simulation
t1 = time.perf_counter()
# Swarms start on targets: every kernel (sensing, filters, steering, forces, locating) runs.
cfg = dataclasses.replace(SimConfig(), duration=5.0, n_targets=4, start=StartParams(
    centres=((5.0, 5.0), (15.0, 5.0), (5.0, 15.0), (15.0, 15.0)),
    targets=((5.2, 5.1), (14.8, 5.2), (5.1, 14.9), (15.2, 14.8))))
Simulation(cfg, 0).run()
t2 = time.perf_counter()
Simulation(cfg, 0).run()
t3 = time.perf_counter()
print(json.dumps({"import_s": t1 - t0, "first_run_s": t2 - t1, "second_run_s": t3 - t2}))
"""


def numba_compile_times() -> dict:
    """Cost of the numba kernels' first calls: with an empty cache (compile) and a filled one (load).

    Each is a fresh process: import, then a short run that calls every kernel, minus the same
    run repeated in that process (kernels ready).
    """
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        runs = []
        for _ in range(2):
            res = subprocess.run([sys.executable, "-c", _COMPILE_PROBE], env=env, capture_output=True, text=True,
                                 check=True)
            runs.append(json.loads(res.stdout.strip().splitlines()[-1]))
    cold, warm = runs
    return {"numba_first_call_cold_s": cold["first_run_s"] - cold["second_run_s"],
            "numba_first_call_cached_s": warm["first_run_s"] - warm["second_run_s"],
            "import_cold_s": cold["import_s"], "import_cached_s": warm["import_s"]}


def measure(cfg: SimConfig, seed: int, rounds: int, trials: int, reference: bool) -> dict:
    warm = _fresh(cfg, seed, reference)  # kernels loaded, caches hot
    for _ in range(200):
        warm.step()
    step_loop, step_cpu, loop_phys, n_steps = loop_us(cfg, seed, rounds, reference)
    if reference:  # the readable path has no compiled loop: the figures are Simulation.step's
        loop, loop_cpu = step_loop, step_cpu
    else:
        run_compiled(_fresh(cfg, seed, False), early_end=False)  # compiled, loaded
        loop, loop_cpu, _ = compiled_loop_us(cfg, seed, rounds)
    floor, floor_cpu = floor_us(cfg, seed, n_steps, rounds)
    floor_looped, _ = floor_us(cfg, seed, n_steps, rounds, per_call=cfg.control_interval)
    seeds = list(range(100, 100 + trials))
    tpm1, s1 = trials_per_minute(dataclasses.replace(cfg, duration=50.0, n_targets=20), seeds, reference)
    tpm2, s2 = trials_per_minute(dataclasses.replace(cfg, duration=200.0, n_targets=5), seeds, reference)
    return {
        "floor_us": round(floor, 2), "loop_us": round(loop, 2), "ratio": round(loop / floor, 3),
        "floor_cpu_us": round(floor_cpu, 2), "loop_cpu_us": round(loop_cpu, 2), "ratio_cpu": round(loop_cpu / floor_cpu, 3),
        "step_loop_us": round(step_loop, 2), "step_loop_cpu_us": round(step_cpu, 2),
        "step_loop_ratio": round(step_loop / floor, 3),
        "floor_nstep_per_control_us": round(floor_looped, 2), "mj_step_in_step_loop_us": round(loop_phys, 2),
        "overhead_us_per_control_step": round((loop - floor) * cfg.control_interval, 1),
        "physics_steps": n_steps,
        "case1_trials_per_min": round(tpm1, 1), "case1_s_per_trial": round(s1, 3),
        "case2_trials_per_min": round(tpm2, 1), "case2_s_per_trial": round(s2, 3),
    }


def _table(name: str, r: dict, cfg: SimConfig, trials: int) -> list[tuple[str, str]]:
    return [
        (f"[{name}] floor: bare mj_step, zero controls", f"{r['floor_us']:8.2f} µs/step  (CPU {r['floor_cpu_us']:.2f})"),
        (f"[{name}] floor: nstep={cfg.control_interval} per call", f"{r['floor_nstep_per_control_us']:8.2f} µs/step"),
        (f"[{name}] full loop: " + ("Simulation.step" if name == "reference" else "compiled (Simulation.run)"),
         f"{r['loop_us']:8.2f} µs/step  (CPU {r['loop_cpu_us']:.2f})"),
        (f"[{name}] ratio loop / floor", f"{r['ratio']:8.2f} x      (CPU {r['ratio_cpu']:.2f} x)"),
        (f"[{name}] per-step loop: Simulation.step repeated", f"{r['step_loop_us']:8.2f} µs/step  "
                                                              f"(ratio {r['step_loop_ratio']:.2f} x)"),
        (f"[{name}]   of which inside mj_step (contacts as flocked)", f"{r['mj_step_in_step_loop_us']:8.2f} µs/step"),
        (f"[{name}] work beyond the floor per control step", f"{r['overhead_us_per_control_step']:8.1f} µs"),
        (f"[{name}] case 1 (duration 50, 20 targets), {trials} trials",
         f"{r['case1_trials_per_min']:8.1f} trials/min/core ({r['case1_s_per_trial']:.3f} s each)"),
        (f"[{name}] case 2 (duration 200, 5 targets), {trials} trials",
         f"{r['case2_trials_per_min']:8.1f} trials/min/core ({r['case2_s_per_trial']:.3f} s each)"),
    ]


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--rounds", type=int, default=5, help="rounds per median")
    p.add_argument("--trials", type=int, default=4, help="timed trials per case for trials/minute")
    p.add_argument("--timestep", type=float, default=None, help="override SimConfig.timestep")
    p.add_argument("--control-interval", type=int, default=None, help="override SimConfig.control_interval")
    p.add_argument("--reference", action="store_true", help="time the numpy reference path instead")
    p.add_argument("--compare-reference", action="store_true",
                   help="also time the numpy reference path (the code before the fused kernels) in this process")
    p.add_argument("--numba-compile", action="store_true", help="also time numba's cold compile vs cached load")
    p.add_argument("--no-guard", action="store_true", help="without the per-step numerical guard (swarmsim.loop.guards)")
    p.add_argument("--batch", type=int, default=8, help="trials in the batch rows (0: no batch rows)")
    p.add_argument("--threads", type=int, default=min(2, os.cpu_count() or 1), help="threads for the batch rows")
    args = p.parse_args(argv)
    if args.batch < 0 or args.threads < 1:
        p.error("--batch must be an integer >= 0 and --threads an integer >= 1")
    global GUARD
    GUARD = not args.no_guard

    cfg = SimConfig()
    if args.timestep is not None:
        cfg = dataclasses.replace(cfg, timestep=args.timestep)
    if args.control_interval is not None:
        cfg = dataclasses.replace(cfg, control_interval=args.control_interval)

    name = "reference" if args.reference else "fast"
    result = measure(cfg, args.seed, args.rounds, args.trials, args.reference)
    result.update({"path": name, "timestep": cfg.timestep, "control_interval": cfg.control_interval,
                   "cpus": os.cpu_count(), "machine": platform.machine()})
    rows = _table(name, result, cfg, args.trials)
    if args.compare_reference and not args.reference:
        ref = measure(cfg, args.seed, args.rounds, args.trials, True)
        rows += _table("reference", ref, cfg, args.trials)
        result["reference"] = ref
        result["speedup_loop_cpu"] = round(ref["loop_cpu_us"] / result["loop_cpu_us"], 2)
    if args.batch > 0 and not args.reference:
        result["batch"] = measure_batch(cfg, args.seed, args.rounds, args.batch, args.threads)
        rows += _batch_table(result["batch"])
    if args.numba_compile:
        result.update({k: round(v, 2) for k, v in numba_compile_times().items()})
        rows.append(("numba kernels' first calls, empty cache (compile)", f"{result['numba_first_call_cold_s']:8.2f} s"))
        rows.append(("numba kernels' first calls, cached (load)", f"{result['numba_first_call_cached_s']:8.2f} s"))

    print(f"world: {cfg.n_agents} agents, {cfg.n_swarms} swarms, {cfg.n_targets} targets, timestep {cfg.timestep}, "
          f"control_interval {cfg.control_interval}; seed {args.seed}; {result['physics_steps']} physics steps; "
          f"medians of {args.rounds}; {os.cpu_count()} CPUs (wall clock; CPU = this process's CPU time)")
    width = max(len(r[0]) for r in rows)
    for label, value in rows:
        print(f"  {label:<{width}}  {value}")
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    main()

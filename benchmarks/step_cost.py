"""Cost per physics step of the whole simulation loop against the bare MuJoCo floor.

    python benchmarks/step_cost.py                          # default world (SimConfig defaults)
    python benchmarks/step_cost.py --vehicle microcar       # any vehicle, and the run CLI's fault flags:
    python benchmarks/step_cost.py --fail-agents 2@10 --sensor-dropout 0.2 --noise student-t:3
    python benchmarks/step_cost.py --rounds 7 --trials 5 --numba-compile
    python benchmarks/step_cost.py --timestep 0.01 --control-interval 5   # another time discretisation
    python benchmarks/step_cost.py --no-guard               # without the numerical guard (its cost: the difference)

Measures, for one world and the ``--seeds`` seeds from ``--seed`` (0-4 by default), timed
together (a trial's cost depends on how often its swarms locate, which its seed decides):

(a) the floor: ``mj_step`` with zero controls on the same world (vehicle included), from the
    same initial state, for the same number of physics steps as (b), in one ``nstep`` call;
(b) the full loop as every run uses it: ``Simulation.run`` (the compiled loop of
    ``swarmsim.loop.stepper``: read state, sensor field + noise + dropout, filters,
    consensus, locating, steering, force law, adapter, failed agents, guard, controls,
    ``mj_step``) for the whole duration, no early end, no Rerun; and beside it
    ``Simulation.step`` repeated (one compiled step per Python call, what a run with a
    per-step callback such as a Rerun recording does);

each the median of ``--rounds`` rounds from a freshly built simulation, the four measured back
to back in each round and the ratio the median of the rounds' ratios (a shared machine's speed
drifts), in wall-clock time and in this process's CPU time (CPU time is the steadier number).
Then trials per minute on one core for the paper's case 1 (duration 50, 20 targets) and case 2 (duration 200, 5 targets), from ``--trials`` timed ``run_trial`` calls
(build included, early end included); then a batch of ``--batch`` B trials on ``--threads``
T threads (``swarmsim.loop.batch``); ``--batch 0`` skips it. The last line printed is JSON
with at least ``floor_us``, ``loop_us`` and ``ratio``.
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
import numpy as np
from numba import njit

from swarmsim.config import ConfigError, FaultParams, SimConfig, apply_preset, with_overrides
from swarmsim.presets import PRESETS
from swarmsim.loop.batch import run_batch
from swarmsim.loop.simulation import Simulation, run_trial
from swarmsim.loop.stepper import _mj_step
from swarmsim.schema import SEED_SPEC, OneLineParser, arg_type, count_arg, spec_of
from swarmsim.sweeps.runner import progress_bar
from swarmsim.ui.run import _fail_spec, _noise_spec
from swarmsim.world.assembly import Vehicle, VehicleError

#: --no-guard: time the loop without the numerical guard (swarmsim.loop.guards), to measure its cost.
GUARD = True


def add_fault_flags(parser: argparse.ArgumentParser) -> None:
    """The run CLI's fault flags (``--fail-agents K@T``, ``--sensor-dropout P``, ``--noise SPEC``)."""
    parser.add_argument("--fail-agents", type=_fail_spec, metavar="K@T", help="as python -m swarmsim.run")
    parser.add_argument("--sensor-dropout", type=arg_type(spec_of(SimConfig, "faults.sensor_dropout")), metavar="P",
                        help="as python -m swarmsim.run")
    parser.add_argument("--noise", type=_noise_spec, metavar="SPEC", help="as python -m swarmsim.run")


def refuse_bad_config(parser: argparse.ArgumentParser, cfg: SimConfig) -> None:
    """A configuration the flags made that the simulator would refuse (a field out of range, an
    unknown or broken vehicle) ends the script in one line, exit 2, before any timing."""
    try:
        cfg.validate()
        Vehicle.load(cfg.vehicle)
    except (ConfigError, VehicleError) as e:
        parser.error(" ".join(str(e).split()))


def faults_from(args: argparse.Namespace) -> FaultParams:
    """The FaultParams of :func:`add_fault_flags`' flags (the defaults where a flag is absent)."""
    faults = FaultParams()
    if args.fail_agents is not None:
        faults = dataclasses.replace(faults, fail_agents=args.fail_agents[0], fail_time=args.fail_agents[1])
    if args.sensor_dropout is not None:
        faults = dataclasses.replace(faults, sensor_dropout=args.sensor_dropout)
    if args.noise is not None:
        family, nu = args.noise
        faults = dataclasses.replace(faults, noise=family, noise_nu=faults.noise_nu if nu is None else nu)
    return faults


def _fresh(cfg: SimConfig, seed: int) -> Simulation:
    return Simulation(cfg, seed, guard=GUARD)


def floor_us(cfg: SimConfig, seed: int, n_steps: int, rounds: int) -> tuple[float, float]:
    """Median (wall, CPU) µs per physics step of bare mj_step, zero controls, from the trial's initial state."""
    sim = Simulation(cfg, seed)
    m, d = sim.world.model, sim.world.data
    qpos, qvel, start_time = d.qpos.copy(), d.qvel.copy(), d.time
    out, cpu = [], []
    for _ in range(rounds):
        mujoco.mj_resetData(m, d)
        d.qpos[:], d.qvel[:], d.time = qpos, qvel, start_time
        d.ctrl[:] = 0.0
        mujoco.mj_forward(m, d)
        t0, c0 = time.perf_counter(), time.process_time()
        mujoco.mj_step(m, d, nstep=n_steps)
        out.append((time.perf_counter() - t0) / n_steps * 1e6)
        cpu.append((time.process_time() - c0) / n_steps * 1e6)
    return statistics.median(out), statistics.median(cpu)


@njit(nogil=True)
def _replay_steps(model_address, data_address, ctrl, dof_damping, controls, interval, change_at, change_damping):
    """mj_step (MuJoCo's C function, as the loop calls it) replaying ``controls`` (one row per control
    step), the model's damping set to ``change_damping[c]`` before control step ``change_at[c]``."""
    c = 0
    for k in range(controls.shape[0]):
        if c < change_at.shape[0] and change_at[c] == k:
            for j in range(dof_damping.shape[0]):
                dof_damping[j] = change_damping[c, j]
            c += 1
        for j in range(ctrl.shape[0]):
            ctrl[j] = controls[k, j]
        for _ in range(interval):
            _mj_step(model_address, data_address)


def replay_us(cfg: SimConfig, seed: int, rounds: int) -> tuple[float, float]:
    """Median (wall, CPU) µs per physics step of bare mj_step replaying the loop's own controls from
    the same initial state: the physics of the loop's trajectory (flocked agents touch more than
    the floor's idle ones), without any of the algorithm. The same trajectory, bit for bit. The
    replay is compiled (no Python between steps), so the loop less it is the algorithm's cost."""
    sim = _fresh(cfg, seed)
    m, d = sim.world.model, sim.world.data
    qpos, qvel, start_time = d.qpos.copy(), d.qvel.copy(), d.time
    controls, dampings = [], []  # a failure changes the model's damping mid-run: replayed at its step
    for _ in range(sim.n_control_steps):
        sim.step()
        controls.append(d.ctrl.copy())
        dampings.append(m.dof_damping.copy())
    final = d.qpos.copy()
    controls = np.array(controls)
    change_at = np.array([k for k in range(len(dampings)) if k == 0 or (dampings[k] != dampings[k - 1]).any()],
                         dtype=np.int64)
    change_damping = np.array([dampings[k] for k in change_at]).reshape(len(change_at), m.nv)
    out, cpu = [], []
    for _ in range(rounds):
        replay = Simulation(cfg, seed)
        rm, rd = replay.world.model, replay.world.data
        rd.qpos[:], rd.qvel[:], rd.time = qpos, qvel, start_time
        mujoco.mj_forward(rm, rd)
        t0, c0 = time.perf_counter(), time.process_time()
        _replay_steps(rm._address, rd._address, rd.ctrl, rm.dof_damping, controls, cfg.control_interval, change_at,
                      change_damping)
        out.append((time.perf_counter() - t0) / sim.sim_steps * 1e6)
        cpu.append((time.process_time() - c0) / sim.sim_steps * 1e6)
        assert (rd.qpos == final).all(), "the replay left the loop's trajectory"
    return statistics.median(out), statistics.median(cpu)


def loop_us(cfg: SimConfig, seed: int, rounds: int, stepped: bool = False) -> tuple[float, float, int]:
    """Median (wall, CPU) µs per physics step of the loop over the whole duration (no early end):
    ``Simulation.run`` in compiled chunks, or with ``stepped`` one ``Simulation.step`` per control step."""
    out, cpu = [], []
    steps = 0
    for _ in range(rounds):
        sim = _fresh(cfg, seed)
        t0, c0 = time.perf_counter(), time.process_time()
        if stepped:
            for _ in range(sim.n_control_steps):
                sim.step()
        else:
            sim.run(early_end=False)
        out.append((time.perf_counter() - t0) / sim.sim_steps * 1e6)
        cpu.append((time.process_time() - c0) / sim.sim_steps * 1e6)
        steps = sim.sim_steps
    return statistics.median(out), statistics.median(cpu), steps


def trials_per_minute(cfg: SimConfig, seeds: list[int], bar=None) -> tuple[float, float]:
    """(trials per minute on one core, mean seconds per trial) from timed trials, build included."""
    walls = []
    for seed in seeds:
        t0 = time.perf_counter()
        run_trial(cfg, seed)
        walls.append(time.perf_counter() - t0)
        if bar is not None:
            bar.update()
    mean = statistics.fmean(walls)
    return 60.0 / mean, mean


def _threaded(fn, items, threads: int) -> tuple[float, float]:
    """(wall, this process's CPU) seconds of fn over items on ``threads`` threads."""
    t0, c0 = time.perf_counter(), time.process_time()
    with ThreadPoolExecutor(threads) as pool:
        list(pool.map(fn, items))
    return time.perf_counter() - t0, time.process_time() - c0


def measure_batch(cfg: SimConfig, seed: int, rounds: int, batch: int, threads: int) -> dict:
    """Floor and loop µs per trial-step for B trials on T threads, and trials per minute of run_batch."""
    seeds = list(range(seed, seed + batch))
    floor, floor_cpu, loop, loop_cpu = [], [], [], []
    for _ in range(rounds):
        sims = [_fresh(cfg, s) for s in seeds]
        n_steps = sims[0].n_control_steps * cfg.control_interval
        for sim in sims:
            sim.world.data.ctrl[:] = 0.0
            mujoco.mj_forward(sim.world.model, sim.world.data)
        w, c = _threaded(lambda sim, n=n_steps: mujoco.mj_step(sim.world.model, sim.world.data, nstep=n), sims,
                         threads)
        floor.append(w / (len(sims) * n_steps) * 1e6)
        floor_cpu.append(c / (len(sims) * n_steps) * 1e6)
        sims = [_fresh(cfg, s) for s in seeds]
        w, c = _threaded(lambda sim: sim.run(early_end=False), sims, threads)
        steps = sum(sim.sim_steps for sim in sims)
        loop.append(w / steps * 1e6)
        loop_cpu.append(c / steps * 1e6)
    f, fc, lp, lc = (statistics.median(x) for x in (floor, floor_cpu, loop, loop_cpu))
    out = {"floor_us": round(f, 2), "floor_cpu_us": round(fc, 2), "loop_us": round(lp, 2),
           "loop_cpu_us": round(lc, 2), "ratio": round(lp / f, 3), "ratio_cpu": round(lc / fc, 3),
           "B": batch, "threads": threads}
    tseeds = list(range(100, 100 + batch))
    for case, (duration, targets) in (("case1", (50.0, 20)), ("case2", (200.0, 5))):
        t0 = time.perf_counter()
        run_batch([(dataclasses.replace(cfg, duration=duration, n_targets=targets), s) for s in tseeds],
                  threads=threads)
        out[f"{case}_trials_per_min"] = round(60.0 * batch / (time.perf_counter() - t0), 1)
    return out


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
    """Cost of the numba kernels' first calls with an empty cache (compile) and a filled one (load):
    each a fresh process, a short run that calls every kernel, minus the same run repeated."""
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        runs = []
        for _ in range(2):
            res = subprocess.run([sys.executable, "-c", _COMPILE_PROBE], env=env, capture_output=True, text=True,
                                 check=True)
            runs.append(json.loads(res.stdout.strip().splitlines()[-1]))
    cold, warm = runs
    return {"numba_first_call_cold_s": round(cold["first_run_s"] - cold["second_run_s"], 2),
            "numba_first_call_cached_s": round(warm["first_run_s"] - warm["second_run_s"], 2)}


def interleaved(cfg: SimConfig, seeds: list[int], rounds: int, bar=None) -> dict:
    """Loop, floor, replay and stepped loop of every seed's world, measured back to back in each of
    ``rounds`` rounds.

    A shared machine's speed drifts over seconds, and a ratio of medians measured minutes apart
    would carry the drift; so each ratio is taken within its round and the median of the rounds'
    ratios is reported (µs per physics step; the loop runs the whole duration, no early end).
    A round's figures are over all the seeds together (total time over total physics steps):
    one trial's cost depends on how often its swarms locate, which the seed decides (one seed's
    ratio was 1.26 and another's 1.43 for the same hovercraft world), so one seed is not the
    world's cost. ``ratio_by_seed`` is each seed's own median ratio, to show that spread.
    ``bar``: a progress bar advanced once per seed of a round, between the timed parts."""
    _fresh(cfg, seeds[0]).run(early_end=False)  # kernels loaded, caches hot
    replay_us(cfg, seeds[0], 1)  # the replay's own compiled loop too: else round 1 times its compilation
    keys = ("loop", "loop_cpu", "floor", "floor_cpu", "replay", "replay_cpu", "step")
    per = {k: [] for k in keys}
    ratios, ratios_cpu, replay_ratios, own_ratios = [], [], [], []
    by_seed = {seed: [] for seed in seeds}
    n_steps = 0
    for _ in range(rounds):
        total = dict.fromkeys(keys, 0.0)
        n_steps = 0
        for seed in seeds:
            loop_r, loop_cpu_r, steps = loop_us(cfg, seed, 1)
            floor_r, floor_cpu_r = floor_us(cfg, seed, steps, 1)
            replay_r, replay_cpu_r = replay_us(cfg, seed, 1)
            step_r, _, _ = loop_us(cfg, seed, 1, stepped=True)
            for k, v in (("loop", loop_r), ("loop_cpu", loop_cpu_r), ("floor", floor_r), ("floor_cpu", floor_cpu_r),
                         ("replay", replay_r), ("replay_cpu", replay_cpu_r), ("step", step_r)):
                total[k] += v * steps  # µs of this seed's whole run
            by_seed[seed].append(loop_r / floor_r)
            n_steps += steps
            if bar is not None:
                bar.update()
        for k in keys:
            per[k].append(total[k] / n_steps)
        ratios.append(total["loop"] / total["floor"])
        ratios_cpu.append(total["loop_cpu"] / total["floor_cpu"])
        replay_ratios.append(total["replay_cpu"] / total["floor_cpu"])
        own_ratios.append(total["loop"] / total["replay"])
    med = {k: statistics.median(v) for k, v in per.items()}
    return {**med, "ratio": statistics.median(ratios), "ratio_cpu": statistics.median(ratios_cpu),
            "replay_ratio_cpu": statistics.median(replay_ratios), "own_physics_ratio": statistics.median(own_ratios),
            "physics_steps": n_steps,
            "ratio_by_seed": {seed: round(statistics.median(v), 3) for seed, v in by_seed.items()}}


def measure(cfg: SimConfig, seeds: list[int], rounds: int, trials: int) -> dict:
    with progress_bar(rounds * len(seeds) + 2 * trials, "step_cost", unit="run") as bar:
        m = interleaved(cfg, seeds, rounds, bar)
        trial_seeds = list(range(100, 100 + trials))
        tpm1, s1 = trials_per_minute(dataclasses.replace(cfg, duration=50.0, n_targets=20), trial_seeds, bar)
        tpm2, s2 = trials_per_minute(dataclasses.replace(cfg, duration=200.0, n_targets=5), trial_seeds, bar)
    loop, loop_cpu, floor, floor_cpu = m["loop"], m["loop_cpu"], m["floor"], m["floor_cpu"]
    replay, replay_cpu, step_loop, n_steps = m["replay"], m["replay_cpu"], m["step"], m["physics_steps"]
    return {
        "floor_us": round(floor, 2), "loop_us": round(loop, 2), "ratio": round(m["ratio"], 3),
        "floor_cpu_us": round(floor_cpu, 2), "loop_cpu_us": round(loop_cpu, 2),
        "ratio_cpu": round(m["ratio_cpu"], 3),
        "physics_ratio_cpu": round(m["replay_ratio_cpu"], 3),
        "ratio_to_own_physics": round(m["own_physics_ratio"], 3),
        "step_loop_us": round(step_loop, 2), "step_loop_ratio": round(step_loop / floor, 3),
        "physics_of_loop_us": round(replay, 2), "physics_of_loop_cpu_us": round(replay_cpu, 2),
        "algorithm_us_per_control_step": round((loop - replay) * cfg.control_interval, 1),
        "work_us_per_control_step": round((loop - floor) * cfg.control_interval, 1), "physics_steps": n_steps,
        "case1_trials_per_min": round(tpm1, 1), "case1_s_per_trial": round(s1, 3),
        "case2_trials_per_min": round(tpm2, 1), "case2_s_per_trial": round(s2, 3),
        "seeds": list(m["ratio_by_seed"]), "ratio_by_seed": m["ratio_by_seed"],
    }


def _table(r: dict, cfg: SimConfig, trials: int) -> list[tuple[str, str]]:
    rows = [
        ("floor: bare mj_step, zero controls", f"{r['floor_us']:8.2f} µs/step  (CPU {r['floor_cpu_us']:.2f})"),
        ("full loop: Simulation.run (compiled)", f"{r['loop_us']:8.2f} µs/step  (CPU {r['loop_cpu_us']:.2f})"),
        ("ratio loop / floor (median of the rounds' ratios)", f"{r['ratio']:8.2f} x      (CPU {r['ratio_cpu']:.2f} x)"),
        ("each seed's own ratio", "  " + ", ".join(f"{k}: {v:.2f}" for k, v in r["ratio_by_seed"].items())),
        ("Simulation.step repeated", f"{r['step_loop_us']:8.2f} µs/step  (ratio {r['step_loop_ratio']:.2f} x)"),
        ("mj_step on the loop's own trajectory (its controls replayed)",
         f"{r['physics_of_loop_us']:8.2f} µs/step  (CPU {r['physics_of_loop_cpu_us']:.2f}; "
         f"{r['physics_ratio_cpu']:.2f} x the floor)"),
        ("ratio loop / its own physics replayed (what the algorithm adds)",
         f"{r['ratio_to_own_physics']:8.2f} x"),
        ("the algorithm: loop less its own physics, per control step", f"{r['algorithm_us_per_control_step']:8.1f} µs"),
        ("work beyond the floor per control step", f"{r['work_us_per_control_step']:8.1f} µs"),
        (f"case 1 (duration 50, 20 targets), {trials} trials",
         f"{r['case1_trials_per_min']:8.1f} trials/min/core ({r['case1_s_per_trial']:.3f} s each)"),
        (f"case 2 (duration 200, 5 targets), {trials} trials",
         f"{r['case2_trials_per_min']:8.1f} trials/min/core ({r['case2_s_per_trial']:.3f} s each)"),
    ]
    if "batch" in r:
        b = r["batch"]
        tag = f"batch of {b['B']} on {b['threads']} threads"
        rows += [(f"{tag}: floor", f"{b['floor_us']:8.2f} µs/trial-step  (CPU {b['floor_cpu_us']:.2f})"),
                 (f"{tag}: full loop", f"{b['loop_us']:8.2f} µs/trial-step  (CPU {b['loop_cpu_us']:.2f})"),
                 (f"{tag}: ratio", f"{b['ratio']:8.2f} x      (CPU {b['ratio_cpu']:.2f} x)"),
                 (f"{tag}: case 1 / case 2", f"{b['case1_trials_per_min']:8.1f} / {b['case2_trials_per_min']:.1f} "
                                             "trials/min")]
    if "numba_first_call_cold_s" in r:
        rows += [("numba kernels' first calls, empty cache / cached",
                  f"{r['numba_first_call_cold_s']:8.2f} s / {r['numba_first_call_cached_s']:.2f} s")]
    return rows


def main(argv=None) -> dict:
    p = OneLineParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seed", type=arg_type(SEED_SPEC), default=0, help="the first world seed (default 0)")
    p.add_argument("--seeds", type=count_arg(1, 1000), default=5,
                   help="world seeds --seed .. --seed + N - 1, timed together in each round (default 5)")
    p.add_argument("--rounds", type=count_arg(1, 1000), default=5, help="rounds per median (default 5)")
    p.add_argument("--trials", type=count_arg(1, 1000), default=4,
                   help="timed trials per case for trials/minute (default 4)")
    p.add_argument("--vehicle", default=None, help="built-in vehicle name or path (default point_mass)")
    add_fault_flags(p)
    p.add_argument("--timestep", type=float, default=None, help="override SimConfig.timestep")
    p.add_argument("--control-interval", type=int, default=None, help="override SimConfig.control_interval")
    p.add_argument("--preset", choices=sorted(PRESETS), default=None,
                   help="the algorithm's preset (default swarmsim, the default preset; "
                        "paper: the paper's algorithm, our rules off)")
    p.add_argument("--parts-off", action="store_true",
                   help="the default preset with every part of Beyond the paper off "
                        "(benchmarks/ablation.py's 'before')")
    p.add_argument("--numba-compile", action="store_true", help="also time numba's cold compile vs cached load")
    p.add_argument("--no-guard", action="store_true", help="without the per-step numerical guard")
    p.add_argument("--batch", type=count_arg(0, 1024), default=8,
                   help="trials in the batch rows (0: no batch rows; default 8)")
    p.add_argument("--threads", type=count_arg(1, 1024), default=min(2, os.cpu_count() or 1),
                   help="threads for the batch rows (default: 2, or 1 on one CPU)")
    args = p.parse_args(argv)
    global GUARD
    GUARD = not args.no_guard

    cfg = SimConfig()
    if args.preset is not None:
        cfg = apply_preset(cfg, args.preset)
    if args.parts_off:
        from ablation import OFF  # noqa: PLC0415  (benchmarks/ablation.py, beside this script)
        cfg = with_overrides(cfg, OFF)
    if args.vehicle is not None:
        cfg = dataclasses.replace(cfg, vehicle=args.vehicle)
    cfg = dataclasses.replace(cfg, faults=faults_from(args))
    if args.timestep is not None:
        cfg = dataclasses.replace(cfg, timestep=args.timestep)
    if args.control_interval is not None:
        cfg = dataclasses.replace(cfg, control_interval=args.control_interval)
    refuse_bad_config(p, cfg)

    result = measure(cfg, list(range(args.seed, args.seed + args.seeds)), args.rounds, args.trials)
    if args.batch > 0:
        result["batch"] = measure_batch(cfg, args.seed, args.rounds, args.batch, args.threads)
    if args.numba_compile:
        result.update(numba_compile_times())
    result.update({"preset": args.preset or "swarmsim", "parts_off": args.parts_off, "vehicle": cfg.vehicle,
                   "faults": dataclasses.asdict(cfg.faults), "timestep": cfg.timestep,
                   "control_interval": cfg.control_interval, "cpus": os.cpu_count(), "machine": platform.machine(),
                   "processor": platform.processor() or platform.machine()})
    print(f"preset {args.preset or 'swarmsim'}{', parts off' if args.parts_off else ''}; "
          f"world: {cfg.n_agents} {cfg.vehicle} agents, {cfg.n_swarms} swarms, {cfg.n_targets} targets, "
          f"timestep {cfg.timestep}, control_interval {cfg.control_interval}, faults {cfg.faults}; seeds "
          f"{args.seed}-{args.seed + args.seeds - 1}; {result['physics_steps']} physics steps in each round; medians of {args.rounds}; {os.cpu_count()} CPUs")
    rows = _table(result, cfg, args.trials)
    width = max(len(r[0]) for r in rows)
    for label, value in rows:
        print(f"  {label:<{width}}  {value}")
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    from _cli import run  # benchmarks/_cli.py: one line and 130 / 143 on a signal

    run(main)

"""What single kernels of the loop cost, called in compiled loops (README, Performance).

    python benchmarks/kernel_costs.py [--reps N]

- ``controllers.vector_math``'s exp, sincos and atan2 in a loop compiled with VECTOR_FASTMATH,
  against libm's (``math.exp`` ...) in the same loop, ns per element over 4,096 elements;
- the Eq. 19 fit (``fit_target``) and the one-or-two test (``one_or_two``) on 300 synthetic
  registers of 20-250 samples (one noisy Gaussian target), µs per call;
- the force law (``swarm_forces``) for 4 swarms of 8 and one swarm of 32, µs per call;
- the hovercraft's adapter for 32 agents, the sensing step (32 agents, 20 targets) and the
  metrics of a case-1 run, from a real default world, µs per call; a call of the compiled loop
  that does no step (what each return to Python and back costs);
- MuJoCo's own stage timers (``mjData.timer``) for the point mass's worlds of seeds 0-4: the
  loop's ``mj_step`` against the floor's (zero controls), µs per physics step by stage.

Medians of 5 timings. The last line is JSON.
"""

from __future__ import annotations

import json
import math
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import mujoco
import numpy as np
from numba import njit

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from controllers.adapters import adapt  # noqa: E402
from controllers.locating import MIN_SPREAD_FRACTION, fit_target, one_or_two  # noqa: E402
from controllers.signal_model import make_signal  # noqa: E402
from controllers.swarming import pair_count, swarm_forces  # noqa: E402
from controllers.vector_math import VECTOR_FASTMATH, atan2, exp, sincos  # noqa: E402
from swarmsim.analysis.metrics import compute_metrics  # noqa: E402
from swarmsim.config import SimConfig  # noqa: E402
from swarmsim.loop import stepper  # noqa: E402
from swarmsim.loop.simulation import Simulation  # noqa: E402
from swarmsim.world.sensing import sense  # noqa: E402
from swarmsim.schema import OneLineParser, count_arg  # noqa: E402
from swarmsim.sweeps.runner import progress_bar  # noqa: E402


@njit(fastmath=VECTOR_FASTMATH)
def _exp_ours(x, a, reps):
    for _ in range(reps):
        for i in range(x.shape[0]):
            a[i] = exp(-x[i])


@njit(fastmath=VECTOR_FASTMATH)
def _exp_libm(x, a, reps):
    for _ in range(reps):
        for i in range(x.shape[0]):
            a[i] = math.exp(-x[i])


@njit(fastmath=VECTOR_FASTMATH)
def _sincos_ours(x, a, b, reps):
    for _ in range(reps):
        for i in range(x.shape[0]):
            a[i], b[i] = sincos(x[i])


@njit(fastmath=VECTOR_FASTMATH)
def _sincos_libm(x, a, b, reps):
    for _ in range(reps):
        for i in range(x.shape[0]):
            a[i] = math.sin(x[i])
            b[i] = math.cos(x[i])


@njit(fastmath=VECTOR_FASTMATH)
def _atan2_ours(y, x, a, reps):
    for _ in range(reps):
        for i in range(x.shape[0]):
            a[i] = atan2(y[i], x[i])


@njit(fastmath=VECTOR_FASTMATH)
def _atan2_libm(y, x, a, reps):
    for _ in range(reps):
        for i in range(x.shape[0]):
            a[i] = math.atan2(y[i], x[i])


@njit
def _fits(pos, val, n, sig, work, reps):
    s = 0.0
    for _ in range(reps):
        s += fit_target(pos, val, n, sig, True, 5.0, 5.0, MIN_SPREAD_FRACTION, work)[1]
    return s


@njit
def _one_or_two(pos, val, n, sig, start, work, reps):
    s = 0.0
    for _ in range(reps):
        s += one_or_two(pos, val, n, sig, 5.0, 5.0, start, 0.3, 10.0, work)[1][0]
    return s


@njit
def _forces(reps, pos, vel, starts, working, alpha, C_o, C_c, estimate, heading, steer, brake, out, work):
    for _ in range(reps):
        swarm_forces(pos, vel, starts, working, alpha, C_o, C_c, estimate, heading, steer, brake,
                     0.5, 1.0, 0.5, 0.5, 1.0, 1.4, out, work)


@njit
def _adapt(reps, law, force, vel, yaw, rate, out):
    for _ in range(reps):
        adapt(law, force, vel, yaw, rate, out)


@njit
def _sense(reps, positions, lookup, sig, sigma, z, drop, dropout, disabled, true_out, readings, valid):
    for _ in range(reps):
        sense(positions, lookup, sig, sigma, z, drop, dropout, disabled, true_out, readings, valid)


def timed(fn, *args, per: int = 1) -> float:
    """Median seconds of 5 calls of fn(*args), divided by ``per``."""
    fn(*args)
    out = []
    for _ in range(5):
        t0 = time.perf_counter()
        fn(*args)
        out.append(time.perf_counter() - t0)
    return statistics.median(out) / per


def elementwise(reps: int) -> dict:
    rng = np.random.default_rng(0)
    x, y = rng.uniform(-4.0, 4.0, 4096), rng.normal(size=4096)
    a, b = np.empty_like(x), np.empty_like(x)
    per = reps * x.size / 1e9  # ns per element
    return {"exp_ns": timed(_exp_ours, x, a, reps, per=per), "exp_libm_ns": timed(_exp_libm, x, a, reps, per=per),
            "sincos_ns": timed(_sincos_ours, x, a, b, reps, per=per),
            "sincos_libm_ns": timed(_sincos_libm, x, a, b, reps, per=per),
            "atan2_ns": timed(_atan2_ours, y, x, a, reps, per=per),
            "atan2_libm_ns": timed(_atan2_libm, y, x, a, reps, per=per)}


def registers() -> list[tuple[np.ndarray, np.ndarray]]:
    sig = make_signal(1.0, 0.5, 1.0)
    rng = np.random.default_rng(3)
    out = []
    for _ in range(300):
        n = int(rng.integers(20, 250))
        pos = np.ascontiguousarray(rng.uniform(-0.9, 0.9, (n, 2)) + 5.0)
        d2 = (pos[:, 0] - 5.1) ** 2 + (pos[:, 1] - 4.95) ** 2
        out.append((pos, np.exp(-d2 * sig.h) * (d2 < 1.0) + 0.05 * rng.standard_normal(n)))
    return out


def fits(reps: int) -> dict:
    sig, work, start = make_signal(1.0, 0.5, 1.0), np.zeros(10), np.array([4.9, 4.9, 5.2, 5.1])
    regs = registers()

    def all_fits():
        for pos, val in regs:
            _fits(pos, val, len(val), sig, work, reps)

    def all_pairs():
        for pos, val in regs:
            _one_or_two(pos, val, len(val), sig, start, work, reps)

    calls = reps * len(regs) / 1e6
    return {"mean_samples": float(np.mean([len(v) for _, v in regs])), "fit_us": timed(all_fits, per=calls),
            "one_or_two_us": timed(all_pairs, per=calls)}


def forces(reps: int) -> dict:
    rng = np.random.default_rng(0)
    out = {}
    for swarms, per in ((4, 8), (1, 32)):
        n = swarms * per
        starts = np.arange(0, n + 1, per).astype(np.int64)
        args = (rng.uniform(0, 3, (n, 2)), rng.normal(0, 1, (n, 2)), starts, np.ones(n, dtype=bool),
                np.full(swarms, 1.0), np.full(swarms, 0.1), np.zeros(swarms), np.zeros((swarms, 2)),
                np.tile([1.0, 0.0], (swarms, 1)), np.full(swarms, 0.5), np.zeros(swarms), np.zeros((n, 2)),
                np.empty(pair_count(starts)))
        out[f"forces_{swarms}x{per}_us"] = timed(_forces, reps, *args, per=reps / 1e6)
    return out


def world_kernels(reps: int) -> dict:
    hov = Simulation(SimConfig(vehicle="hovercraft"), 1)
    hov.advance(400)
    la = hov.loop
    out = {"hovercraft_adapt_us": timed(_adapt, reps, hov.adapter.law, la.forces, la.velocities, la.yaw,
                                        la.yaw_rate, la.controls.copy(), per=reps / 1e6)}
    sim = Simulation(SimConfig(), 1)
    sim.advance(400)
    sen = sim.sensor
    out["sense_us"] = timed(_sense, reps, sim.loop.positions, sen.lookup, sen.sig, sen.sigma, sen.z[0].copy(),
                            sen.drop[0].copy(), sen.dropout, sen.disabled, sen.true_signal.copy(),
                            sen.readings.copy(), sen.valid.copy(), per=reps / 1e6)
    world, la, ctl = sim.world, sim.loop, sim.own_controller
    guard = sim.guard
    call = (0, world.model._address, world.data._address, world.data.qpos, world.data.qvel, world.data.ctrl,
            guard.warnings, guard.seen, world.index, sen.z, sen.drop, sen.row, sen.lookup, sen.sig, sen.sigma,
            sen.dropout, sen.disabled, sen.true_signal, sen.readings, sen.valid, ctl.params, ctl.state,
            sim.adapter.law, la, sim._settings(False))  # noqa: SLF001
    out["loop_call_us"] = timed(lambda: stepper.run_steps(*call)) * 1e6
    sim.run(early_end=False)
    regs, cfg = sim.controller.registrations, sim.cfg
    out["metrics_us"] = timed(lambda: compute_metrics(regs, sim.targets, cfg.sensor.rs, sim.time, cfg.arena_size))
    out["metrics_us"] *= 1e6
    return out


STAGES = ("STEP", "POS_COLLISION", "COL_BROAD", "COL_NARROW", "CONSTRAINT", "ACTUATION")


def stage_timers() -> dict:
    """µs per physics step of MuJoCo's stages, the loop's mj_step and the floor's, seeds 0-4."""
    loop, floor = dict.fromkeys(STAGES, 0.0), dict.fromkeys(STAGES, 0.0)
    steps = 0
    for seed in range(5):
        sim = Simulation(SimConfig(), seed)
        d = sim.world.data
        qpos, qvel, t0 = d.qpos.copy(), d.qvel.copy(), d.time
        sim.run(early_end=False)
        bare = Simulation(SimConfig(), seed)
        fm, fd = bare.world.model, bare.world.data
        fd.qpos[:], fd.qvel[:], fd.time, fd.ctrl[:] = qpos, qvel, t0, 0.0
        mujoco.mj_forward(fm, fd)
        for timer in fd.timer:
            timer.duration, timer.number = 0.0, 0
        mujoco.mj_step(fm, fd, nstep=sim.sim_steps)
        steps += sim.sim_steps
        for name in STAGES:
            k = int(getattr(mujoco.mjtTimer, "mjTIMER_" + name))
            loop[name] += d.timer[k].duration
            floor[name] += fd.timer[k].duration
    return {**{f"mj_{n.lower()}_loop_us": v / steps * 1e6 for n, v in loop.items()},
            **{f"mj_{n.lower()}_floor_us": v / steps * 1e6 for n, v in floor.items()}}


def main(argv=None) -> dict:
    parser = OneLineParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reps", type=count_arg(1, 1_000_000), default=200,
                        help="repetitions inside each timed call, at most 1000000 (default 200)")
    args = parser.parse_args(argv)
    r = {}
    parts = (lambda: elementwise(args.reps), lambda: fits(max(1, args.reps // 20)), lambda: forces(args.reps * 10),
             lambda: world_kernels(args.reps * 10), stage_timers)
    with progress_bar(len(parts), "kernel_costs", unit="part") as bar:
        for part in parts:
            r.update(part())
            bar.update()
    for name in ("exp", "sincos", "atan2"):
        print(f"{name:8s} {r[name + '_ns']:6.2f} ns an element (libm's {r[name + '_libm_ns']:.2f})")
    print(f"fit_target {r['fit_us']:.2f} µs, one_or_two {r['one_or_two_us']:.2f} µs "
          f"(registers of {r['mean_samples']:.0f} samples on average)")
    print(f"swarm_forces 4 x 8 {r['forces_4x8_us']:.2f} µs, 1 x 32 {r['forces_1x32_us']:.2f} µs")
    print(f"hovercraft adapter (32) {r['hovercraft_adapt_us']:.2f} µs, sense (32 agents, 20 targets) "
          f"{r['sense_us']:.2f} µs, metrics of a case-1 run {r['metrics_us']:.0f} µs, a call of the loop that "
          f"does no step {r['loop_call_us']:.1f} µs")
    print("MuJoCo's stages, µs per physics step, the loop / the floor (point mass, seeds 0-4): " + ", ".join(
        f"{n.lower()} {r[f'mj_{n.lower()}_loop_us']:.2f} / {r[f'mj_{n.lower()}_floor_us']:.2f}" for n in STAGES))
    out = {k: round(v, 3) for k, v in r.items()}
    out.update(cpus=os.cpu_count(), machine=platform.machine())
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    from _cli import run  # benchmarks/_cli.py: one line and 130 / 143 on a signal

    run(main)

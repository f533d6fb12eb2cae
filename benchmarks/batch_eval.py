"""Several independent trials stepped together: does batching pay? (issue 7, item 2; measure only)

    python benchmarks/batch_eval.py                 # B = 1, 4, 16; medians of 5 rounds
    python benchmarks/batch_eval.py --batches 1 4 16 32 --rounds 7

For B trials of the default world (SimConfig defaults: 32 point-mass agents in 4 swarms, 20
targets, arena 20, timestep 0.025, control_interval 2), each replicated from the *flocked*
state of a real Simulation after ``--warm-steps`` control steps, measures:

(a) the physics floor of ONE MjModel holding B arenas side by side: a fresh parent MjSpec;
    for trial b a frame at ((L + 5) b, 0, 0) gets ``Arena(L, dt).spec`` attached with the
    prefix ``arena{b}/`` (floor + four walls, each wall in its own static body) and 32 frames at
    the same offset get the point-mass vehicle spec attached with the prefixes
    ``agent{32 b + i}/`` (``copy_during_attach``). Slide-joint qpos are relative to the frame,
    so the single trial's qpos/qvel tiled B times is the same state in every arena. Arenas are
    L + 5 apart: no cross-arena contact is possible. Zero controls, ``mj_step(nstep=2)`` per
    call; µs per trial-step = wall / (physics steps x B);
(b) the same with B MjData of the single-trial model (``build_world``): a Python loop of
    ``mj_step(nstep=2)`` per MjData, and ``mujoco.rollout.Rollout(nthread=2)`` stepping all B
    MjData for nstep=2 per call (closed loop: each call starts from the states the last left);
(c) the controller per trial-control-step: ONE SwarmController of B*4 swarms / B*32 agents
    (regions, positions and targets offset per arena like the model) versus B SwarmControllers
    called once each. The consensus count is set out of reach so every swarm keeps searching
    (no locating, no fits: those are (d)). Also the sensing (SensorModel.read of B*20 targets)
    and the glue (read positions/velocities, adapter, write controls, numerics guard) on the
    batched World versus B single Worlds;
(d) the Eq. 19 fit: ``controllers.locating.estimate_target`` on a register of 200 samples
    around a target (µs per call), and the number of fits a case-1 trial makes, counted by
    wrapping ``controllers.controller.estimate_target`` during one default Simulation.run()
    (restored afterwards), with their in-situ cost;
(e) whether a trial in the one-MjModel batch of (a) steps as it does alone
    (:func:`one_model_divergence`).

Then the model of the full loop per trial-step,
    floor_B + (controller_B + sensing_B + glue_B) / control_interval + fits per trial-step,
checked at B = 1 against the real single-trial loop (benchmarks/step_cost.py's loop_us and
floor_us, measured here in the same process). The last line printed is JSON.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import mujoco
import mujoco.rollout
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import step_cost  # noqa: E402  (the project's floor/loop measurement, reused for the single-trial baseline)

import controllers.controller as controller_module  # noqa: E402
from controllers.adapters import ADAPTERS  # noqa: E402
from controllers.controller import LOCATING, SwarmController  # noqa: E402
from controllers.locating import estimate_target  # noqa: E402
from controllers.search import outer_sides  # noqa: E402
from controllers.signal_model import gaussian_signal  # noqa: E402
from swarmsim.config import SimConfig  # noqa: E402
from swarmsim.loop.guards import NumericsGuard  # noqa: E402
from swarmsim.loop.simulation import Simulation, filter_params, swarm_regions  # noqa: E402
from swarmsim.world.sensing import SensorModel, TargetField, make_noise  # noqa: E402
from swarmsim.world.assembly import Arena, Vehicle, World, build_world  # noqa: E402

GAP = 5.0  # arenas are L + GAP apart along x


def _median_timer(fn, rounds: int) -> tuple[float, float]:
    """Median (wall, CPU) seconds of fn() over rounds (fn does its own set-up outside the timed part
    by returning the timed seconds itself when it returns a tuple)."""
    walls, cpus = [], []
    for _ in range(rounds):
        w, c = fn()
        walls.append(w)
        cpus.append(c)
    return statistics.median(walls), statistics.median(cpus)


# -- the flocked state ----------------------------------------------------------------------------
def flocked_state(cfg: SimConfig, seed: int, warm_steps: int) -> dict:
    sim = Simulation(cfg, seed)
    for _ in range(warm_steps):
        sim.step()
    w = sim.world
    pos, vel = np.zeros((cfg.n_agents, 2)), np.zeros((cfg.n_agents, 2))
    w.read_positions(pos)
    w.read_velocities(vel)
    return {"qpos": w.data.qpos.copy(), "qvel": w.data.qvel.copy(), "positions": pos, "velocities": vel,
            "targets": sim.targets.copy(), "ncon": int(w.data.ncon), "time": sim.time,
            "locating": int(np.count_nonzero(sim.controller.phase == LOCATING))}


# -- (a) B arenas in one MjModel --------------------------------------------------------------------
def build_batched(cfg: SimConfig, B: int, vehicle: Vehicle) -> tuple[mujoco.MjModel, float]:
    """B arenas side by side, 32 B agents; see the module docstring. Returns (model, build seconds)."""
    t0 = time.perf_counter()
    L, N = cfg.arena_size, cfg.n_agents
    parent = mujoco.MjSpec()
    parent.option.timestep = cfg.timestep
    parent.option.gravity = [0.0, 0.0, 0.0]
    parent.copy_during_attach = True
    vspec = vehicle.spec()
    vspec.option.timestep = cfg.timestep
    vspec.option.gravity = [0.0, 0.0, 0.0]
    for b in range(B):
        offset = [(L + GAP) * b, 0.0, 0.0]
        arena = Arena(L, cfg.timestep).spec
        parent.attach(arena, prefix=f"arena{b}/", frame=parent.worldbody.add_frame(pos=offset))
        for i in range(N):
            parent.attach(vspec, prefix=f"agent{b * N + i}/", frame=parent.worldbody.add_frame(pos=offset))
    model = parent.compile()
    return model, time.perf_counter() - t0


def _set_state(model, d, qpos, qvel) -> None:
    """The same starting state for every timed round: given qpos/qvel, zero controls."""
    mujoco.mj_resetData(model, d)
    d.qpos[:] = qpos
    d.qvel[:] = qvel
    d.ctrl[:] = 0.0
    mujoco.mj_forward(model, d)


def floor_batched(model, qpos, qvel, n_calls: int, per_call: int, rounds: int, B: int) -> tuple[float, float, float]:
    d = mujoco.MjData(model)

    def once():
        _set_state(model, d, qpos, qvel)
        t0, c0 = time.perf_counter(), time.process_time()
        for _ in range(n_calls):
            mujoco.mj_step(model, d, nstep=per_call)
        return time.perf_counter() - t0, time.process_time() - c0

    w, c = _median_timer(once, rounds)
    n = n_calls * per_call * B
    return w / n * 1e6, c / n * 1e6, d.ncon / B


# -- (b) B MjData of the single model ---------------------------------------------------------------
def floor_separate(model, qpos, qvel, n_calls: int, per_call: int, rounds: int, B: int) -> tuple[float, float]:
    datas = [mujoco.MjData(model) for _ in range(B)]

    def once():
        for d in datas:
            _set_state(model, d, qpos, qvel)
        t0, c0 = time.perf_counter(), time.process_time()
        for _ in range(n_calls):
            for d in datas:
                mujoco.mj_step(model, d, nstep=per_call)
        return time.perf_counter() - t0, time.process_time() - c0

    w, c = _median_timer(once, rounds)
    n = n_calls * per_call * B
    return w / n * 1e6, c / n * 1e6


def floor_rollout(model, qpos, qvel, n_calls: int, per_call: int, rounds: int, B: int, nthread: int
                  ) -> tuple[float, float, str]:
    """Closed loop through Rollout: each call rolls B states per_call steps; the last becomes the next start."""
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    d0 = mujoco.MjData(model)
    d0.qpos[:] = qpos
    d0.qvel[:] = qvel
    mujoco.mj_forward(model, d0)
    nstate = mujoco.mj_stateSize(model, spec)
    s0 = np.zeros(nstate)
    mujoco.mj_getState(model, d0, s0, spec)
    datas = [mujoco.MjData(model) for _ in range(nthread)]
    models = [model] * B
    control = np.zeros((B, per_call, model.nu))
    state = np.zeros((B, per_call, nstate))
    sensordata = np.zeros((B, per_call, model.nsensordata))
    start = np.zeros((B, nstate))
    mode = "skip_checks"
    with mujoco.rollout.Rollout(nthread=nthread) as pool:
        def call(skip):
            if skip:
                pool.rollout(models, datas, start, control, skip_checks=True, nstep=per_call, state=state,
                             sensordata=sensordata)
            else:
                pool.rollout(models, datas, start, control, nstep=per_call, state=state, sensordata=sensordata)

        start[:] = s0
        try:
            call(True)
            ok = np.isfinite(state).all() and np.any(state[:, -1] != start)
        except Exception:  # noqa: BLE001 - fall back to the checked path
            ok = False
        if not ok:
            mode = "checked"

        def once():
            start[:] = s0
            t0, c0 = time.perf_counter(), time.process_time()
            for _ in range(n_calls):
                call(mode == "skip_checks")
                np.copyto(start, state[:, -1])
            return time.perf_counter() - t0, time.process_time() - c0

        w, c = _median_timer(once, rounds)
    n = n_calls * per_call * B
    return w / n * 1e6, c / n * 1e6, mode


# -- (c) controller, sensing and glue ---------------------------------------------------------------
def _controller(cfg: SimConfig, B: int, seed: int) -> SwarmController:
    L = cfg.arena_size
    regions1 = swarm_regions(cfg)
    regions = np.concatenate([regions1 + np.array([(L + GAP) * b, 0.0, (L + GAP) * b, 0.0]) for b in range(B)])
    swarm_of_agent = np.repeat(np.arange(cfg.n_swarms * B), cfg.agents_per_swarm)
    s = cfg.sensor
    ctl = SwarmController(swarm_of_agent, regions, cfg.swarm, cfg.search, cfg.locating, filter_params(cfg),
                          s.peak, s.width, s.rs, np.random.default_rng(seed))
    # Which region sides are walls: per arena, as in one trial (outer_sides of the union would
    # count the inner arenas' walls as shared sides; the cost is the same either way).
    ctl.wall_side = np.tile(outer_sides(regions1), (B, 1))
    ctl.consensus_count[:] = 10 ** 9  # never locate: searching swarms only
    ctl.reset(0.0)
    return ctl


def _offsets(cfg: SimConfig, B: int, n_per: int) -> np.ndarray:
    off = np.zeros((B * n_per, 2))
    off[:, 0] = np.repeat((cfg.arena_size + GAP) * np.arange(B), n_per)
    return off


def controller_costs(cfg: SimConfig, state: dict, B: int, K: int, rounds: int, seed: int) -> dict:
    """µs per trial-control-step: sensing, controller (one call for B trials vs B calls), glue."""
    N, s = cfg.n_agents, cfg.sensor
    pos_B = np.tile(state["positions"], (B, 1)) + _offsets(cfg, B, N)
    vel_B = np.tile(state["velocities"], (B, 1))
    targets_B = np.tile(state["targets"], (B, 1)) + _offsets(cfg, B, len(state["targets"]))

    # Sensing: one SensorModel of B*20 targets for B*32 agents vs B SensorModels.
    def sensing_once(batched: bool):
        if batched:
            sensors = [SensorModel(TargetField(targets_B, s.peak, s.width, s.rs), make_noise("gaussian", s.sigma),
                                   np.random.default_rng(seed))]
            args = [pos_B]
        else:
            sensors = [SensorModel(TargetField(state["targets"], s.peak, s.width, s.rs),
                                   make_noise("gaussian", s.sigma), np.random.default_rng(seed + b)) for b in range(B)]
            args = [state["positions"]] * B
        out = []
        t0, c0 = time.perf_counter(), time.process_time()
        for _ in range(K):
            for sen, p in zip(sensors, args):
                out.append(sen.read(p))
        w, c = time.perf_counter() - t0, time.process_time() - c0
        return (w, c), out

    res = {}
    readings_B = None
    for batched in (True, False):
        walls, cpus = [], []
        for _ in range(rounds):
            (w, c), out = sensing_once(batched)
            walls.append(w)
            cpus.append(c)
            if batched:
                readings_B = [r.copy() for r in out]
        res["sensing_batched" if batched else "sensing_separate"] = statistics.median(walls) / (K * B) * 1e6
    readings_1 = [r[:N].copy() for r in readings_B]  # trial 0's readings: the same values for every trial
    dt = cfg.control_dt

    def ctl_once(batched: bool):
        if batched:
            ctls = [_controller(cfg, B, seed)]
            calls = [(pos_B, vel_B, readings_B)]
        else:
            ctls = [_controller(cfg, 1, seed + b) for b in range(B)]
            calls = [(state["positions"], state["velocities"], readings_1)] * B
        for k in range(3):  # numba kernels and first-call paths warm
            for ctl, (p, v, r) in zip(ctls, calls):
                ctl.compute_action(k * dt, p, v, r[k])
        t0, c0 = time.perf_counter(), time.process_time()
        for k in range(K):
            t = (k + 3) * dt
            for ctl, (p, v, r) in zip(ctls, calls):
                ctl.compute_action(t, p, v, r[k])
        w, c = time.perf_counter() - t0, time.process_time() - c0
        locating = sum(int(np.count_nonzero(ctl.phase == LOCATING)) for ctl in ctls)
        return w, c, locating

    for batched in (True, False):
        walls, loc = [], 0
        for _ in range(rounds):
            w, c, locating = ctl_once(batched)
            walls.append(w)
            loc += locating
        res["controller_batched" if batched else "controller_separate"] = statistics.median(walls) / (K * B) * 1e6
        res["locating_swarms_seen"] = res.get("locating_swarms_seen", 0) + loc
    return res


def glue_costs(cfg: SimConfig, state: dict, B: int, model_B, vehicle: Vehicle, single_world: World, K: int,
               rounds: int) -> dict:
    """µs per trial-control-step of the loop's glue: read positions and velocities, adapter, guard, write."""
    N = cfg.n_agents

    def make(world: World, n: int):
        adapter = ADAPTERS[vehicle.adapter](n, world.adapter_params())
        pos, vel, ctrl = np.zeros((n, 2)), np.zeros((n, 2)), np.zeros((n, world.n_controls))
        forces = np.full((n, 2), 0.5)
        guard = NumericsGuard(world.model, world.data, ctrl)
        return world, adapter, pos, vel, ctrl, forces, guard

    world_B = World(model_B, vehicle, N * B, cfg.arena_size, 0.2)
    world_B.data.qpos[:] = np.tile(state["qpos"], B)
    world_B.data.qvel[:] = np.tile(state["qvel"], B)
    mujoco.mj_forward(model_B, world_B.data)
    singles = []
    for _ in range(B):
        w = World(single_world.model, vehicle, N, cfg.arena_size, single_world.wall_thickness)
        w.data.qpos[:] = state["qpos"]
        w.data.qvel[:] = state["qvel"]
        mujoco.mj_forward(w.model, w.data)
        singles.append(w)
    sets = {"batched": [make(world_B, N * B)], "separate": [make(w, N) for w in singles]}
    out = {}
    for name, items in sets.items():
        walls = []
        for _ in range(rounds):
            t0 = time.perf_counter()
            for k in range(K):
                for world, adapter, pos, vel, ctrl, forces, guard in items:
                    world.read_positions(pos)
                    world.read_velocities(vel)
                    adapter(forces, vel, world.read_yaw(), world.read_yaw_rate(), ctrl)
                    guard.check(k * cfg.control_dt)
                    world.write_controls(ctrl)
            walls.append(time.perf_counter() - t0)
        out[f"glue_{name}"] = statistics.median(walls) / (K * B) * 1e6
    return out


# -- (d) Eq. 19 fits --------------------------------------------------------------------------------
def fit_cost_synthetic(cfg: SimConfig, n_samples: int, calls: int, rounds: int, seed: int) -> float:
    """µs per estimate_target call on a register of n_samples readings around one target."""
    rng = np.random.default_rng(seed)
    s = cfg.sensor
    target = np.array([7.3, 11.1])
    r = s.rs * np.sqrt(rng.random(n_samples)) * 0.9
    a = rng.uniform(-np.pi, np.pi, n_samples)
    positions = target + np.stack([r * np.cos(a), r * np.sin(a)], axis=1)
    values = gaussian_signal(np.hypot(*(positions - target).T), s.peak, s.width, s.rs)
    values = values + 0.3 * s.sigma * rng.standard_normal(n_samples)  # Kalman-filtered: less than raw noise
    y, ok = estimate_target(positions, values, s.peak, s.width, s.rs)
    assert ok and np.hypot(*(y - target)) < 0.2, (y, ok)
    walls = []
    for _ in range(rounds):
        t0 = time.perf_counter()
        for _ in range(calls):
            estimate_target(positions, values, s.peak, s.width, s.rs)
        walls.append(time.perf_counter() - t0)
    return statistics.median(walls) / calls * 1e6


def fit_count_case1(cfg: SimConfig, seed: int) -> dict:
    """Count (and time) the fits one default case-1 Simulation.run() makes."""
    original = controller_module.estimate_target
    sizes, spent = [], [0.0]

    def counting(positions, values, *args, **kwargs):
        t0 = time.perf_counter()
        result = original(positions, values, *args, **kwargs)
        spent[0] += time.perf_counter() - t0
        sizes.append(len(values))
        return result

    controller_module.estimate_target = counting
    try:
        t0 = time.perf_counter()
        result = Simulation(cfg, seed).run()
        wall = time.perf_counter() - t0
    finally:
        controller_module.estimate_target = original
    return {"fits": len(sizes), "sim_steps": result.sim_steps, "sim_time": result.sim_time,
            "registered": len(result.registrations), "fit_seconds": spent[0], "run_seconds": wall,
            "median_register": float(np.median(sizes)) if sizes else 0.0,
            "max_register": int(max(sizes)) if sizes else 0}


# -- main -------------------------------------------------------------------------------------------
def one_model_divergence(cfg: SimConfig, B: int, vehicle: Vehicle) -> list[dict]:
    """(e) Do B arenas in one MjModel step each trial as it steps alone? Trials of seeds 0..B-1
    run alone (Simulation.step, recording every control step's controls and resulting state);
    then the B-arena model of (a) replays each trial's controls in its arena. Per arena: the
    first control step after which its qpos/qvel differ from the trial alone, and by how much."""
    recs = []
    for seed in range(B):
        sim = Simulation(cfg, seed)
        d = sim.world.data
        q0, v0, ctrls, states = d.qpos.copy(), d.qvel.copy(), [], []
        for _ in range(sim.n_control_steps):
            sim.step()
            ctrls.append(d.ctrl.copy())
            states.append(np.concatenate([d.qpos, d.qvel]))
        recs.append((q0, v0, ctrls, states))
    model, _ = build_batched(cfg, B, vehicle)
    nq, nu = recs[0][0].size, recs[0][2][0].size
    d = mujoco.MjData(model)
    for b, (q0, v0, _, _) in enumerate(recs):
        d.qpos[b * nq:(b + 1) * nq], d.qvel[b * nq:(b + 1) * nq] = q0, v0
    out = [{"arena": b, "first_differing_control_step": None, "difference_then": 0.0} for b in range(B)]
    for k in range(len(recs[0][2])):
        for b in range(B):
            d.ctrl[b * nu:(b + 1) * nu] = recs[b][2][k]
        mujoco.mj_step(model, d, nstep=cfg.control_interval)
        for b in range(B):
            if out[b]["first_differing_control_step"] is None:
                diff = float(np.max(np.abs(np.concatenate([d.qpos[b * nq:(b + 1) * nq], d.qvel[b * nq:(b + 1) * nq]])
                                           - recs[b][3][k])))
                if diff > 0.0:
                    out[b].update(first_differing_control_step=k, difference_then=diff)
    return out


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--batches", type=int, nargs="+", default=[1, 4, 16])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--rounds", type=int, default=5, help="rounds per median")
    p.add_argument("--warm-steps", type=int, default=200, help="control steps before the flocked state is taken")
    p.add_argument("--calls", type=int, default=200, help="mj_step(nstep=control_interval) calls per trial per round")
    p.add_argument("--control-steps", type=int, default=256,
                   help="control steps per round in (c) (256: one noise block of SensorModel per round)")
    p.add_argument("--nthread", type=int, default=2, help="Rollout threads")
    args = p.parse_args(argv)

    cfg = SimConfig()
    ci, N = cfg.control_interval, cfg.n_agents
    vehicle = Vehicle.load(cfg.vehicle)
    state = flocked_state(cfg, args.seed, args.warm_steps)
    single = build_world(cfg.arena_size, N, vehicle, cfg.timestep)

    # Single-trial baseline, the project's own way (same process, same machine).
    base = Simulation(cfg, args.seed)
    for _ in range(200):
        base.step()  # kernels loaded
    loop1, loop1_cpu, loop1_phys, n_steps = step_cost.loop_us(cfg, args.seed, args.rounds)
    floor1, _ = step_cost.floor_us(cfg, args.seed, n_steps, args.rounds, per_call=ci)

    # (d) fits.
    fit_us = fit_cost_synthetic(cfg, 200, 200, args.rounds, args.seed)
    fits = fit_count_case1(cfg, args.seed)
    fits_per_trial_step_us = fits["fit_seconds"] * 1e6 / fits["sim_steps"]
    fits_per_trial_step_synth = fits["fits"] * fit_us / fits["sim_steps"]

    rows, per_b = [], {}
    for B in args.batches:
        model_B, build_s = build_batched(cfg, B, vehicle)
        qpos_B, qvel_B = np.tile(state["qpos"], B), np.tile(state["qvel"], B)
        assert model_B.nq == qpos_B.size and model_B.nu == N * B * single.n_controls
        fb, fb_cpu, ncon_b = floor_batched(model_B, qpos_B, qvel_B, args.calls, ci, args.rounds, B)
        fs, fs_cpu = floor_separate(single.model, state["qpos"], state["qvel"], args.calls, ci, args.rounds, B)
        fr, fr_cpu, mode = floor_rollout(single.model, state["qpos"], state["qvel"], args.calls, ci, args.rounds, B,
                                         args.nthread)
        c = controller_costs(cfg, state, B, args.control_steps, args.rounds, args.seed)
        g = glue_costs(cfg, state, B, model_B, vehicle, single, args.control_steps, args.rounds)
        # Keep what wins for sensing: one field of all B*20 targets costs (B*32) x (B*20) pairs,
        # quadratic in B; B per-arena fields stay linear.
        sensing_best = min(c["sensing_batched"], c["sensing_separate"])
        per_control_b = c["controller_batched"] + sensing_best + g["glue_batched"]
        per_control_s = c["controller_separate"] + c["sensing_separate"] + g["glue_separate"]
        full_b = fb + per_control_b / ci + fits_per_trial_step_us
        full_s = fs + per_control_s / ci + fits_per_trial_step_us
        brief_b = fb + (c["controller_batched"] + sensing_best) / ci + fits_per_trial_step_us
        r = {"build_s": round(build_s, 2), "ncon_per_trial": round(ncon_b, 2),
             "floor_one_model_us": round(fb, 2), "floor_one_model_cpu_us": round(fb_cpu, 2),
             "floor_separate_mjdata_us": round(fs, 2), "floor_rollout_us": round(fr, 2),
             "floor_rollout_cpu_us": round(fr_cpu, 2), "rollout_mode": mode, "sensing_best": round(sensing_best, 2),
             **{k: round(v, 2) if isinstance(v, float) else v for k, v in {**c, **g}.items()},
             "full_model_batched_us": round(full_b, 2), "full_model_separate_us": round(full_s, 2),
             "full_brief_formula_batched_us": round(brief_b, 2)}
        per_b[B] = r

    # The table.
    Bs = args.batches
    lines = [
        ("(a) floor, B arenas in one MjModel", "floor_one_model_us"),
        ("(a)   same, CPU time", "floor_one_model_cpu_us"),
        ("(b) floor, B MjData, Python loop", "floor_separate_mjdata_us"),
        (f"(b) floor, Rollout(nthread={args.nthread}), nstep={ci}/call, wall", "floor_rollout_us"),
        ("(b)   same, CPU time (all threads)", "floor_rollout_cpu_us"),
        ("(c) controller, one call for B trials [/ctl step]", "controller_batched"),
        ("(c) controller, B separate calls      [/ctl step]", "controller_separate"),
        ("(c) sensing, one field of B*20 targets [/ctl step]", "sensing_batched"),
        ("(c) sensing, B fields                  [/ctl step]", "sensing_separate"),
        ("(c) glue (read, adapter, guard, write), one World [/ctl]", "glue_batched"),
        ("(c) glue, B Worlds                               [/ctl]", "glue_separate"),
        ("=> full loop model, batched (one model, one ctl, best sensing)", "full_model_batched_us"),
        ("   the brief's formula (floor+(ctl+sensing)/ci+fits), batched", "full_brief_formula_batched_us"),
        ("=> full loop model, B separate trials in one process", "full_model_separate_us"),
    ]
    print(f"world: {N} agents, {cfg.n_swarms} swarms, {cfg.n_targets} targets, arena {cfg.arena_size}, timestep "
          f"{cfg.timestep}, control_interval {ci}; flocked state after {args.warm_steps} control steps "
          f"(t = {state['time']:.1f}, {state['ncon']} contacts, {state['locating']} swarms locating); medians of "
          f"{args.rounds}; {os.cpu_count()} CPUs; MuJoCo {mujoco.__version__}")
    print("µs per trial-step (physics step of one trial) unless marked [/ctl step] = per trial-control-step "
          f"(divide by {ci} for per trial-step); wall clock unless marked CPU")
    width = max(len(l) for l, _ in lines)
    print(f"  {'':<{width}}  " + "  ".join(f"{'B=' + str(B):>9}" for B in Bs))
    for label, key in lines:
        print(f"  {label:<{width}}  " + "  ".join(f"{per_b[B][key]:9.2f}" for B in Bs))
    print(f"  {'   batched model: build s / contacts per trial':<{width}}  "
          + "  ".join(f"{per_b[B]['build_s']:4.1f}/{per_b[B]['ncon_per_trial']:4.1f}" for B in Bs))
    print(f"single-trial loop (step_cost.loop_us): {loop1:.2f} µs/step (CPU {loop1_cpu:.2f}, inside mj_step "
          f"{loop1_phys:.2f}); floor (step_cost.floor_us, nstep={ci}/call) {floor1:.2f} µs/step")
    print(f"(d) estimate_target on a 200-sample register: {fit_us:.1f} µs/call; case-1 trial (seed {args.seed}): "
          f"{fits['fits']} fits in {fits['sim_steps']} physics steps (t = {fits['sim_time']:.1f}, "
          f"{fits['registered']} registered; register median {fits['median_register']:.0f}, max "
          f"{fits['max_register']}), {fits['fit_seconds'] * 1e6 / max(fits['fits'], 1):.1f} µs/fit in situ "
          f"= {fits_per_trial_step_us:.2f} µs per trial-step ({fits_per_trial_step_synth:.2f} at the 200-sample cost)")

    B1, Bmax = Bs[0], Bs[-1]
    rb = per_b[Bmax]
    model1 = per_b[B1]["full_model_separate_us"] if B1 == 1 else float("nan")
    residual = loop1 - model1  # per trial, batched by neither scheme
    batched_full = rb["full_model_batched_us"] + residual
    gain_modelled = model1 / rb["full_model_batched_us"]  # the modelled parts alone, like for like
    gain_vs_loop = loop1 / batched_full  # the whole loop, residual kept
    parts = {"physics floor": rb["floor_one_model_us"],
             "controller": rb["controller_batched"] / ci, "sensing": rb["sensing_best"] / ci,
             "glue": rb["glue_batched"] / ci, "fits": fits_per_trial_step_us, "unbatched residual": residual}
    dominant = max(parts, key=parts.get)
    share = {k: round(v / sum(parts.values()), 3) for k, v in parts.items()}
    best_floor = min(("one MjModel", rb["floor_one_model_us"]), ("separate MjData", rb["floor_separate_mjdata_us"]),
                     ("Rollout", rb["floor_rollout_us"]), key=lambda kv: kv[1])
    print("conclusion:")
    print(f"  model check at B=1: modelled {model1:.1f} vs measured loop {loop1:.1f} µs/trial-step; residual "
          f"{residual:.1f} (locating swarms' per-swarm Python in _locate, Simulation.step's own Python, "
          f"extra contacts inside the loop's mj_step {loop1_phys - per_b[B1]['floor_separate_mjdata_us']:.1f})")
    print(f"  modelled parts at B={Bmax}: {rb['full_model_batched_us']:.1f} vs {model1:.1f} at B=1: x{gain_modelled:.2f}")
    print(f"  whole loop at B={Bmax} (residual kept): {batched_full:.1f} µs/trial-step vs single-trial loop "
          f"{loop1:.1f}: x{gain_vs_loop:.2f} ({'pays' if gain_vs_loop > 1.15 else 'does not pay enough'})")
    print(f"  fastest physics at B={Bmax}: {best_floor[0]} {best_floor[1]:.1f} µs (single-trial floor here "
          f"{per_b[B1]['floor_separate_mjdata_us']:.1f}, from the initial state {floor1:.1f})")
    print(f"  shares of the batched B={Bmax} loop: " + ", ".join(f"{k} {100 * v:.0f}%" for k, v in share.items())
          + f"; dominant: {dominant}")

    divergence = one_model_divergence(cfg, 3, vehicle)
    print("(e) one MjModel of 3 arenas replaying 3 trials' controls vs each trial alone: " + "; ".join(
        f"arena {e['arena']}: " + ("identical throughout" if e["first_differing_control_step"] is None else
                                   f"differs after control step {e['first_differing_control_step']} "
                                   f"by {e['difference_then']:.1e}") for e in divergence))

    result = {"batches": {str(B): per_b[B] for B in Bs}, "one_model_divergence": divergence, "single_loop_us": round(loop1, 2),
              "single_loop_cpu_us": round(loop1_cpu, 2), "single_loop_in_mj_step_us": round(loop1_phys, 2),
              "single_floor_us": round(floor1, 2),
              "fit_us_200_samples": round(fit_us, 2), "case1_fits": fits["fits"],
              "case1_sim_steps": fits["sim_steps"], "case1_fit_us_in_situ": round(
                  fits["fit_seconds"] * 1e6 / max(fits["fits"], 1), 2),
              "fits_us_per_trial_step": round(fits_per_trial_step_us, 3),
              "model_check_B1_us": round(model1, 2), "residual_B1_us": round(residual, 2),
              "batched_full_with_residual_us": round(batched_full, 2),
              "speedup_modelled_parts": round(gain_modelled, 3), "speedup_whole_loop": round(gain_vs_loop, 3),
              "dominant_batched": dominant, "shares_batched": share, "fastest_floor": best_floor[0],
              "rounds": args.rounds, "cpus": os.cpu_count(), "machine": platform.machine(),
              "mujoco": mujoco.__version__}
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    main()

"""Several independent trials stepped together: does batching pay? (issue 7, item 2; measure only)

    python benchmarks/batch_eval.py                 # B = 1, 4, 16; medians of 5 rounds
    python benchmarks/batch_eval.py --batches 1 4 16 32 --rounds 7
    python benchmarks/batch_eval.py --batches 1 2 --rounds 1 --warm-steps 20 --calls 20 --control-steps 32 \
        --duration 5                                # a quick look

For B trials of the default world (SimConfig defaults: 32 point-mass agents in 4 swarms, 20
targets, arena 20, timestep 0.025, control_interval 2; ``--duration`` overrides the
duration, 50), each replicated from the *flocked* state of a real Simulation after
``--warm-steps`` control steps, measures:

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
(c) the rest of the compiled loop per trial-control-step, each part run ``--control-steps``
    K times by a small compiled driver that calls the loop's own kernels (no Python per step,
    as in ``swarmsim.loop.stepper.run_steps``), on one batched set of arrays versus B sets
    (B driver calls, one per trial, as B trials run):
    - the controller: ``controllers.step.control_step`` on ONE controller state of B*4 swarms /
      B*32 agents (``controllers.state``, via ``SwarmController``; regions and positions offset
      per arena like the model, walls per arena) versus B states of 4 swarms; the state's room
      grown from Python between driver calls, as ``Simulation`` does. The consensus count is
      set out of reach so every swarm keeps searching (no locating, no fits: those are (d)).
      The batched state's arena is the union of the B arenas: its virtual wall acts on the
      union's outer sides only and its coverage grid spans all B arenas (cells up to side/256
      wide, ``controllers.state.MAX_COVERAGE_CELLS``), the same kind of work, not the same numbers;
    - the sensing: ``swarmsim.world.sensing.sense`` (Eq. 1 and noise) of one field of B*20
      targets for B*32 agents versus B fields of 20 targets; the controller then reads these
      readings (the batched state all of them, each of the B states trial 0's);
    - the glue: ``world.assembly.read_planar_state`` then ``stepper.actuate_phase`` with
      ``interval`` 0 (adapter, failed agents, numerical guard, write controls; no mj_step, no
      early-end bookkeeping) on the batched World versus B single Worlds;
(d) the Eq. 19 fit: the compiled ``controllers.locating.fit_target`` (what the loop runs) and the
    scipy reference ``estimate_target`` on a register of 200 samples around a target (µs per
    call), and the fits one default trial of ``--seed`` makes over its whole duration, with their
    cost in situ: the registers recorded from the real run and solved again by the compiled fit
    (``benchmarks/loop_breakdown.py``'s ``record_registers`` and ``fit_costs``);
(e) whether a trial in the one-MjModel batch of (a) steps as it does alone
    (:func:`one_model_divergence`).

Then the model of the full loop per trial-step,
    floor_B + (controller_B + sensing_B + glue_B) / control_interval + fits per trial-step,
checked at B = 1 against the real single-trial loop (benchmarks/step_cost.py's ``loop_us``,
``floor_us`` (one ``nstep`` call from the initial state) and ``replay_us`` (mj_step on the loop's
own trajectory), measured here in the same process). The last line printed is JSON.

Changed with the compiled loop (no part dropped): (c) used to call
``SwarmController.compute_action``, ``SensorModel.read`` and the ``World`` methods from
Python once per trial-control-step; the loop runs none of them per step now, so their Python
call overhead is no part of a run's cost, and (c) times the compiled kernels the loop calls
(with Gaussian noise z drawn up front, as the sensor's noise block is). (d) used to count the
fits by wrapping the Python ``estimate_target`` during an early-ending run; the fits now
happen inside compiled code, so they are recorded by replay over the whole duration, as
``loop_us`` runs it.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import mujoco
import mujoco.rollout
import numpy as np
from numba import njit

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))  # this checkout's packages, before any installed copy
sys.path.insert(1, str(ROOT / "benchmarks"))
import loop_breakdown  # noqa: E402  (the fits recorded from real runs, and their in-situ cost)
import step_cost  # noqa: E402  (the project's floor/loop measurement, reused for the single-trial baseline)

from controllers.adapters import ADAPTERS  # noqa: E402
from controllers.controller import LOCATING, SwarmController  # noqa: E402
from controllers.locating import MIN_SPREAD_FRACTION, estimate_target, fit_target  # noqa: E402
from controllers.search import outer_sides  # noqa: E402
from controllers.signal_model import make_signal, signal  # noqa: E402
from controllers.state import ROOM_OK, room_for_step  # noqa: E402
from controllers.step import control_step  # noqa: E402
from swarmsim.config import SimConfig  # noqa: E402
from swarmsim.loop.simulation import Simulation, filter_params, signal_profile, swarm_regions  # noqa: E402
from swarmsim.loop.stepper import DONE, LoopArrays, LoopSettings, actuate_phase  # noqa: E402
from swarmsim.world.assembly import Arena, Vehicle, World, build_world, read_planar_state  # noqa: E402
from swarmsim.world.sensing import sense, target_lookup  # noqa: E402
from swarmsim.schema import SEED_SPEC, OneLineParser, arg_type, count_arg, spec_of  # noqa: E402
from swarmsim.sweeps.runner import progress_bar  # noqa: E402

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
            "locating": int(np.count_nonzero(sim.own_controller.state.phase == LOCATING))}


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

# -- (c) controller, sensing and glue: the loop's compiled kernels, K steps per driver call -------------
@njit(cache=True)
def _control_steps(k, K, t0, dt, positions, velocities, readings, valid, p, st, forces):
    """control_step for steps k..K-1 (readings row k at step k); stops early, returning the next step,
    when the state needs room (the caller grows it, as Simulation does)."""
    while k < K:
        if room_for_step(p, st) != ROOM_OK:
            return k
        control_step(t0 + k * dt, positions, velocities, readings[k], valid, p, st, forces)
        k += 1
    return k


@njit(cache=True)
def _sense_steps(K, positions, lookup, sig, sigma, z, drop, disabled, true_signal, readings, valid):
    """Eq. 1 with noise for K sensing steps; step k's readings into row k of ``readings`` (K, N)."""
    for k in range(K):
        sense(positions, lookup, sig, sigma, z[k], drop[k], 0.0, disabled, true_signal, readings[k], valid)


@njit(cache=True)
def _glue_steps(K, qpos, qvel, ctrl, warnings, seen, index, law, la, settings, registered):
    """K times: MjData -> planar state, then the loop's actuation half with no physics step
    (``settings.interval`` 0): adapter, failed agents, guard, controls written. Returns steps done."""
    for k in range(K):
        read_planar_state(qpos, qvel, index, la.positions, la.velocities, la.yaw, la.yaw_rate)
        if actuate_phase(0, 0, qpos, qvel, ctrl, warnings, seen, index, law, la, settings, registered, 0,
                         False) != DONE:
            return k
    return K


def _controller(cfg: SimConfig, B: int, seed: int) -> SwarmController:
    L = cfg.arena_size
    regions1 = swarm_regions(cfg)
    regions = np.concatenate([regions1 + np.array([(L + GAP) * b, 0.0, (L + GAP) * b, 0.0]) for b in range(B)])
    swarm_of_agent = np.repeat(np.arange(cfg.n_swarms * B), cfg.agents_per_swarm)
    s = cfg.sensor
    ctl = SwarmController(swarm_of_agent, regions, cfg.swarm, cfg.search, cfg.locating, filter_params(cfg),
                          s.peak, s.width, s.rs, np.random.default_rng(seed), signal_profile=signal_profile(cfg))
    # Which region sides are walls: per arena, as in one trial (outer_sides of the union would
    # count the inner arenas' walls as shared sides; the cost is the same either way).
    ctl.state.wall_side[:] = np.tile(outer_sides(regions1), (B, 1))
    ctl.state.consensus_count[:] = 10 ** 9  # never locate: searching swarms only
    ctl.reset(0.0)
    return ctl


def _offsets(cfg: SimConfig, B: int, n_per: int) -> np.ndarray:
    off = np.zeros((B * n_per, 2))
    off[:, 0] = np.repeat((cfg.arena_size + GAP) * np.arange(B), n_per)
    return off


def controller_costs(cfg: SimConfig, state: dict, B: int, K: int, rounds: int, seed: int) -> dict:
    """µs per trial-control-step: sensing (one field for B trials vs B fields), controller (one state
    for B trials vs B states); each from compiled drivers of K steps."""
    N, s = cfg.n_agents, cfg.sensor
    sig = make_signal(s.peak, s.width, s.rs, signal_profile(cfg))
    pos_B = np.tile(state["positions"], (B, 1)) + _offsets(cfg, B, N)
    vel_B = np.tile(state["velocities"], (B, 1))
    targets_B = np.tile(state["targets"], (B, 1)) + _offsets(cfg, B, len(state["targets"]))
    rng = np.random.default_rng(seed)
    z_B = rng.standard_normal((K, B * N))

    def sensing_set(batched: bool) -> list[tuple]:
        if batched:
            return [(pos_B, targets_B, z_B)]
        return [(state["positions"], state["targets"], np.ascontiguousarray(z_B[:, b * N:(b + 1) * N]))
                for b in range(B)]

    res, readings_B = {}, None
    for batched in (True, False):
        items = []
        for positions, targets, z in sensing_set(batched):
            n = positions.shape[0]
            items.append((positions, target_lookup(targets, s.rs), z, np.zeros_like(z), np.zeros(n, dtype=bool),
                          np.zeros(n), np.zeros((K, n)), np.ones(n, dtype=bool)))
        for it in items:  # loaded
            _sense_steps(1, it[0], it[1], sig, s.sigma, it[2], it[3], it[4], it[5], it[6], it[7])
        walls = []
        for _ in range(rounds):
            t0 = time.perf_counter()
            for it in items:
                _sense_steps(K, it[0], it[1], sig, s.sigma, it[2], it[3], it[4], it[5], it[6], it[7])
            walls.append(time.perf_counter() - t0)
        res["sensing_batched" if batched else "sensing_separate"] = statistics.median(walls) / (K * B) * 1e6
        if batched:
            readings_B = items[0][6]
    readings_1 = np.ascontiguousarray(readings_B[:, :N])  # trial 0's readings: the same values for every trial
    dt = cfg.control_dt

    def ctl_once(batched: bool):
        if batched:
            runs = [(_controller(cfg, B, seed), pos_B, vel_B, readings_B)]
        else:
            runs = [(_controller(cfg, 1, seed + b), state["positions"], state["velocities"], readings_1)
                    for b in range(B)]
        drive = [(ctl, p, v, r, np.ones(p.shape[0], dtype=bool), np.zeros_like(p)) for ctl, p, v, r in runs]
        for ctl, p, v, r, ok, f in drive:  # kernels loaded, first-call paths warm: 3 steps at t < 0
            ctl.ensure_room()
            _control_steps(0, 3, -3 * dt, dt, p, v, r, ok, ctl.params, ctl.state, f)
        t0, c0 = time.perf_counter(), time.process_time()
        for ctl, p, v, r, ok, f in drive:
            k = 0
            while k < K:
                k = _control_steps(k, K, 0.0, dt, p, v, r, ok, ctl.params, ctl.state, f)
                if k < K:
                    ctl.ensure_room()
        w, c = time.perf_counter() - t0, time.process_time() - c0
        locating = sum(int(np.count_nonzero(ctl.state.phase == LOCATING)) for ctl, *_ in drive)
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
    """µs per trial-control-step of the loop's glue: read the planar state, adapter, failed agents, guard,
    write controls (the compiled kernels of the loop)."""
    N = cfg.n_agents
    settings = LoopSettings(timestep=cfg.timestep, interval=0, rs=cfg.sensor.rs, early_end=False,
                            stop_at_detection=False, guard=True, fail_time=float("inf"), warmup=0.0)
    M = len(state["targets"])

    def make(world: World, n: int):
        law = ADAPTERS[vehicle.adapter](n, world.adapter_params()).law
        la = LoopArrays(
            positions=np.zeros((n, 2)), velocities=np.zeros((n, 2)), yaw=np.zeros(n), yaw_rate=np.zeros(n),
            forces=np.full((n, 2), 0.5), controls=np.zeros((n, world.n_controls)), failed=np.zeros(n, dtype=bool),
            found=np.zeros(M, dtype=bool), targets=np.zeros((M, 2)), sim_steps=np.zeros(1, dtype=np.int64),
            detected_at=np.full(1, np.nan))
        warnings = world.data.warning.number
        return (world.data.qpos, world.data.qvel, world.data.ctrl, warnings, warnings.copy(), world.index, law, la)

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
    registered = np.zeros((1, 2))
    out = {}
    for name, items in sets.items():
        for it in items:  # loaded
            assert _glue_steps(1, *it, settings, registered) == 1, "the guard found a bad number"
        walls = []
        for _ in range(rounds):
            t0 = time.perf_counter()
            for it in items:
                if _glue_steps(K, *it, settings, registered) != K:
                    raise RuntimeError("the guard found a bad number in the glue measurement")
            walls.append(time.perf_counter() - t0)
        out[f"glue_{name}"] = statistics.median(walls) / (K * B) * 1e6
    return out


# -- (d) Eq. 19 fits --------------------------------------------------------------------------------
@njit(cache=True)
def _fit_repeat(calls, positions, values, n, sig, min_spread, work):
    ok = False
    for _ in range(calls):
        ok, _, _, _, _ = fit_target(positions, values, n, sig, False, 0.0, 0.0, min_spread, work)
    return ok


def fit_cost_synthetic(cfg: SimConfig, n_samples: int, calls: int, rounds: int, seed: int) -> dict:
    """µs per fit of the compiled fit_target (from a compiled loop) and of estimate_target (scipy) on a
    register of n_samples readings around one target."""
    rng = np.random.default_rng(seed)
    s = cfg.sensor
    profile = signal_profile(cfg)
    sig = make_signal(s.peak, s.width, s.rs, profile)
    target = np.array([7.3, 11.1])
    r = s.rs * np.sqrt(rng.random(n_samples)) * 0.9
    a = rng.uniform(-np.pi, np.pi, n_samples)
    positions = target + np.stack([r * np.cos(a), r * np.sin(a)], axis=1)
    values = signal(np.hypot(*(positions - target).T), s.peak, s.width, s.rs, profile)  # the world's g
    values = values + 0.3 * s.sigma * rng.standard_normal(n_samples)  # Kalman-filtered: less than raw noise
    y, ok = estimate_target(positions, values, s.peak, s.width, s.rs, profile=profile)
    assert ok and np.hypot(*(y - target)) < 0.2, (y, ok)
    work = np.zeros(10)
    assert _fit_repeat(1, positions, values, n_samples, sig, MIN_SPREAD_FRACTION, work)
    kernel, scipy_walls = [], []
    for _ in range(rounds):
        t0 = time.perf_counter()
        _fit_repeat(calls, positions, values, n_samples, sig, MIN_SPREAD_FRACTION, work)
        kernel.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        for _ in range(max(1, calls // 10)):
            estimate_target(positions, values, s.peak, s.width, s.rs, profile=profile)
        scipy_walls.append(time.perf_counter() - t0)
    return {"kernel": statistics.median(kernel) / calls * 1e6,
            "scipy": statistics.median(scipy_walls) / max(1, calls // 10) * 1e6}


def fit_count_trial(cfg: SimConfig, seed: int) -> dict:
    """The fits one default trial makes over its whole duration (no early end, as step_cost.loop_us
    runs it), recorded from the real run, and their cost solved again by the compiled fit."""
    registers = loop_breakdown.record_registers(cfg, [seed])
    sim_steps = Simulation(cfg, seed).n_control_steps * cfg.control_interval
    out = {"fits": len(registers), "sim_steps": sim_steps, "fit_us": 0.0, "median_register": 0.0, "max_register": 0}
    if registers:
        costs = loop_breakdown.fit_costs(cfg, registers)
        sizes = [len(v) for _, v in registers]
        out.update(fit_us=costs["kernel_us_per_fit"], median_register=float(np.median(sizes)),
                   max_register=int(max(sizes)))
    return out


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
    p = OneLineParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--batches", type=int, nargs="+", default=[1, 4, 16])
    p.add_argument("--seed", type=arg_type(SEED_SPEC), default=0)
    p.add_argument("--rounds", type=int, default=5, help="rounds per median")
    p.add_argument("--warm-steps", type=int, default=200, help="control steps before the flocked state is taken")
    p.add_argument("--calls", type=int, default=200, help="mj_step(nstep=control_interval) calls per trial per round")
    p.add_argument("--control-steps", type=int, default=256,
                   help="control steps per round in (c) (256: one noise block of SensorModel)")
    p.add_argument("--nthread", type=count_arg(maximum=1024), default=2, help="Rollout threads")
    p.add_argument("--duration", type=arg_type(spec_of(SimConfig, "duration")), default=None,
                   help="override SimConfig.duration (default 50) for the single-trial loop, the fits and (e)")
    args = p.parse_args(argv)
    if min(args.batches) < 1 or args.rounds < 1 or args.calls < 1 or args.control_steps < 1 or args.warm_steps < 0:
        p.error("--batches, --rounds, --calls and --control-steps must be >= 1, --warm-steps >= 0")

    cfg = SimConfig()
    if args.duration is not None:
        cfg = dataclasses.replace(cfg, duration=args.duration)
    step_cost.refuse_bad_config(p, cfg)
    if args.warm_steps > math.ceil(round(cfg.duration / cfg.control_dt, 9)):
        p.error("--warm-steps must not exceed the duration's control steps")
    ci, N = cfg.control_interval, cfg.n_agents
    bar = progress_bar(2 + len(args.batches), "batch_eval", unit="part")  # the baseline, the fits, each B
    vehicle = Vehicle.load(cfg.vehicle)
    state = flocked_state(cfg, args.seed, args.warm_steps)
    single = build_world(cfg.arena_size, N, vehicle, cfg.timestep)

    # Single-trial baseline, the project's own way (same process, same machine).
    Simulation(cfg, args.seed).run(early_end=False)  # kernels loaded
    loop1, loop1_cpu, n_steps = step_cost.loop_us(cfg, args.seed, args.rounds)
    floor1, _ = step_cost.floor_us(cfg, args.seed, n_steps, args.rounds)
    loop1_phys, _ = step_cost.replay_us(cfg, args.seed, args.rounds)
    bar.update()

    # (d) fits.
    synth = fit_cost_synthetic(cfg, 200, 200, args.rounds, args.seed)
    fit_us = synth["kernel"]
    fits = fit_count_trial(cfg, args.seed)
    fits_per_trial_step_us = fits["fits"] * fits["fit_us"] / fits["sim_steps"]
    fits_per_trial_step_synth = fits["fits"] * fit_us / fits["sim_steps"]
    bar.update()

    per_b = {}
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
        bar.update()
    bar.close()

    # The table.
    Bs = args.batches
    lines = [
        ("(a) floor, B arenas in one MjModel", "floor_one_model_us"),
        ("(a)   same, CPU time", "floor_one_model_cpu_us"),
        ("(b) floor, B MjData, Python loop", "floor_separate_mjdata_us"),
        (f"(b) floor, Rollout(nthread={args.nthread}), nstep={ci}/call, wall", "floor_rollout_us"),
        ("(b)   same, CPU time (all threads)", "floor_rollout_cpu_us"),
        ("(c) controller, one state for B trials [/ctl step]", "controller_batched"),
        ("(c) controller, B states               [/ctl step]", "controller_separate"),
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
    print(f"single-trial loop (step_cost.loop_us, duration {cfg.duration}): {loop1:.2f} µs/step (CPU "
          f"{loop1_cpu:.2f}; mj_step on its own trajectory, step_cost.replay_us, {loop1_phys:.2f}); floor "
          f"(step_cost.floor_us, one nstep call from the initial state) {floor1:.2f} µs/step")
    print(f"(d) on a 200-sample register: fit_target {fit_us:.1f} µs/fit, estimate_target (scipy) "
          f"{synth['scipy']:.0f} µs/fit; trial of seed {args.seed}, whole duration: {fits['fits']} fits in "
          f"{fits['sim_steps']} physics steps (register median {fits['median_register']:.0f}, max "
          f"{fits['max_register']}), {fits['fit_us']:.2f} µs/fit on its own registers "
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
          f"{residual:.1f} (locating beyond the fits: registers, monitor, registration checks; room checks "
          f"and Simulation.run's Python; the loop trajectory's own physics, mj_step on it less the flocked-state "
          f"floor: {loop1_phys - per_b[B1]['floor_separate_mjdata_us']:.1f})")
    print(f"  modelled parts at B={Bmax}: {rb['full_model_batched_us']:.1f} vs {model1:.1f} at B=1: x{gain_modelled:.2f}")
    if residual < 0:  # the parts, timed apart, add up to more than the loop: a noisy round, no verdict
        print(f"  the modelled parts exceed the measured loop by {-residual:.1f} µs/trial-step (the machine was busy "
              f"while they were timed): no verdict from this run; rerun with more --rounds")
    else:
        print(f"  whole loop at B={Bmax} (residual kept): {batched_full:.1f} µs/trial-step vs single-trial loop "
              f"{loop1:.1f}: x{gain_vs_loop:.2f} on time ({'faster' if gain_vs_loop > 1.15 else 'not faster enough'}); "
              f"but its trials are not the trials alone, (e) below")
    print(f"  fastest physics at B={Bmax}: {best_floor[0]} {best_floor[1]:.1f} µs (single-trial floor here "
          f"{per_b[B1]['floor_separate_mjdata_us']:.1f}, from the initial state {floor1:.1f})")
    if residual >= 0:
        print(f"  shares of the batched B={Bmax} loop: " + ", ".join(f"{k} {100 * v:.0f}%" for k, v in share.items())
              + f"; dominant: {dominant}")

    divergence = one_model_divergence(cfg, 3, vehicle)
    print("(e) one MjModel of 3 arenas replaying 3 trials' controls vs each trial alone: " + "; ".join(
        f"arena {e['arena']}: " + ("identical throughout" if e["first_differing_control_step"] is None else
                                   f"differs after control step {e['first_differing_control_step']} "
                                   f"by {e['difference_then']:.1e}") for e in divergence))

    result = {"batches": {str(B): per_b[B] for B in Bs}, "one_model_divergence": divergence,
              "single_loop_us": round(loop1, 2),
              "single_loop_cpu_us": round(loop1_cpu, 2), "single_loop_in_mj_step_us": round(loop1_phys, 2),
              "single_floor_us": round(floor1, 2),
              "fit_us_200_samples": round(fit_us, 2), "scipy_fit_us_200_samples": round(synth["scipy"], 1),
              "case1_fits": fits["fits"], "case1_sim_steps": fits["sim_steps"],
              "case1_fit_us_in_situ": round(fits["fit_us"], 2), "duration": cfg.duration,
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
    from _cli import run  # benchmarks/_cli.py: one line and 130 / 143 on a signal

    run(main)

"""The step loop compiled whole: many control steps per call, MuJoCo stepped from numba.

:func:`run_steps` is ``Simulation.step`` repeated, in one numba function, for the worlds
it supports (:func:`supports`: a holonomic vehicle with its sensor on the slide joints'
axis, Gaussian-family noise, every reading present, no failed agent and Eq. 19 by the
kernel solver, which is every run of the paper's tables). Per control step, the same one-way data flow:

    MjData (qpos, qvel views) -> positions, velocities -> sensor (Eq. 1 + noise)
    -> controllers.compiled.control_step -> holonomic adapter -> numerical guard
    -> controls -> mj_step (``interval`` times)

``mj_step`` is MuJoCo's C function itself, called through its symbol in the libmujoco
the ``mujoco`` package ships (the model and data by address), so the loop never returns to
Python between steps: Python runs only the set-up, refills of the noise and random-number
blocks, and the end. The numbers are those of ``Simulation.step`` (tests/test_compiled_loop.py);
only the speed differs. ``Simulation.run`` uses it when nothing needs a per-step callback.
"""

from __future__ import annotations

import os

import llvmlite.binding as llvm
import mujoco
import numpy as np
from numba import njit, types

from controllers.adapters import HolonomicAdapter
from controllers.compiled import CompiledState, control_step, room_for_step
from controllers.fused import sense
from swarmsim.loop.guards import OK, first_bad
from swarmsim.world.sensing import ScaledNoise

_LIBMUJOCO = os.path.join(os.path.dirname(mujoco.__file__), f"libmujoco.so.{mujoco.__version__}")
llvm.load_library_permanently(_LIBMUJOCO)  # makes the symbol mj_step resolvable from compiled code
_mj_step = types.ExternalFunction("mj_step", types.void(types.voidptr, types.voidptr))

#: Why :func:`run_steps` returned.
DONE, NEED_NOISE, NEED_RESOURCE, BAD_NUMBER, ALL_FOUND, DETECTED = 0, 1, 2, 3, 4, 5


@njit(cache=True, nogil=True)
def run_steps(model_address, data_address, qpos_view, qvel_view, ctrl_view, qpos, qvel, warnings, warnings_seen,
              n_steps, sim_steps, timestep, interval, targets, sigma, z, z_row, sense_scratch, true_signal,
              readings, positions, velocities, controls, ctrl_lo, ctrl_hi, mass, damping, world_lo, world_hi,
              found, early_end, stop_at_detection, guard_on, controller_args):
    """Up to ``n_steps`` control steps from physics step ``sim_steps[0]``; returns (reason, steps done).

    Stops early, before the step, when the noise block (``z``, next row ``z_row[0]``) or the
    controller's random numbers or register room run out (NEED_NOISE / NEED_RESOURCE: the
    caller refills and calls again), or when the guard finds a bad number (BAD_NUMBER, the
    caller raises); after the step, with ``early_end``, when every target has been truly
    registered (ALL_FOUND: ``found`` marks the targets truly registered so far) or, with
    ``stop_at_detection`` too, a swarm has switched to locating (DETECTED).
    """
    (c, starts, regions, wall_side, consensus_count, min_contributors, kalman_f, kalman_P, cusum_U, cusum_L,
     status_b, corrected, contributed, phase, heading, next_turn, alpha, C_o, C_c, steer_gain, brake_gain,
     estimate, estimate_for_force, phase_start, last_seen, next_estimate, centre, radius, count, mon_recent,
     mon_count, mon_next, mon_start, reg_pos, reg_val, reg_size, registered, n_registered, reg_time, reg_swarm,
     rand, rand_pos, valid, scratch, lm_work, forces) = controller_args
    n = positions.shape[0]
    n_swarms = phase.shape[0]
    n_targets = targets.shape[0]
    flat_controls = controls.reshape(-1)
    scaled = mass != 1.0 or damping != 0.0  # else the force is the control, as in HolonomicAdapter
    for k in range(n_steps):
        if z_row[0] >= z.shape[0]:
            return NEED_NOISE, k
        if room_for_step(n_swarms, rand_pos[0], rand.shape[0], reg_size, reg_pos.shape[1], starts,
                         n_registered[0], registered.shape[0]):
            return NEED_RESOURCE, k
        t = sim_steps[0] * timestep
        # MjData -> plain arrays
        for i in range(n):
            positions[i, 0] = qpos_view[i, 0]
            positions[i, 1] = qpos_view[i, 1]
            velocities[i, 0] = qvel_view[i, 0]
            velocities[i, 1] = qvel_view[i, 1]
        # Eq. 1 with noise
        sense(positions, targets, c.peak, c.width, c.rs, sigma, z[z_row[0]], sense_scratch, true_signal, readings)
        z_row[0] += 1
        # the controller: filters, phases, locating, steering, force law
        before = n_registered[0]
        control_step(t, positions, velocities, readings, c, starts, regions, wall_side, consensus_count,
                     min_contributors, kalman_f, kalman_P, cusum_U, cusum_L, status_b, corrected, contributed,
                     phase, heading, next_turn, alpha, C_o, C_c, steer_gain, brake_gain, estimate,
                     estimate_for_force, phase_start, last_seen, next_estimate, centre, radius, count, mon_recent,
                     mon_count, mon_next, mon_start, reg_pos, reg_val, reg_size, registered, n_registered,
                     reg_time, reg_swarm, rand, rand_pos, valid, scratch, lm_work, forces)
        # force -> controls (controllers.adapters.HolonomicAdapter: np.maximum, then np.minimum)
        for i in range(n):
            for j in range(2):
                u = forces[i, j]
                if scaled:
                    u = u * mass + damping * velocities[i, j]
                if u < ctrl_lo[i, j]:
                    u = ctrl_lo[i, j]
                if u > ctrl_hi[i, j]:
                    u = ctrl_hi[i, j]
                controls[i, j] = u
        if guard_on:
            code, _ = first_bad(warnings, warnings_seen, qpos, qvel, flat_controls)
            if code != OK:
                return BAD_NUMBER, k
        # controls -> MjData (World.write_controls: clipped to ctrlrange)
        for i in range(n):
            for j in range(2):
                u = controls[i, j]
                if u < world_lo[i, j]:
                    u = world_lo[i, j]
                if u > world_hi[i, j]:
                    u = world_hi[i, j]
                ctrl_view[i, j] = u
        for _ in range(interval):
            _mj_step(model_address, data_address)
        sim_steps[0] += interval
        for r in range(before, n_registered[0]):  # metrics.compute_metrics' true registrations
            best = 0
            best_d = np.inf
            for m in range(n_targets):
                dx = targets[m, 0] - registered[r, 0]
                dy = targets[m, 1] - registered[r, 1]
                d = np.sqrt(dx * dx + dy * dy)
                if d < best_d:
                    best_d = d
                    best = m
            if n_targets and best_d < c.rs:
                found[best] = True
        if early_end and n_registered[0] != before and n_targets:
            all_found = True
            for m in range(n_targets):
                all_found = all_found and found[m]
            if all_found:
                return ALL_FOUND, k + 1
        if early_end and stop_at_detection:
            for s in range(n_swarms):
                if phase[s] != 0:
                    return DETECTED, k + 1
    return DONE, n_steps


def supports(sim) -> bool:
    """Whether :func:`run_steps` can run this simulation (else ``Simulation.step`` does)."""
    w, faults = sim.world, sim.cfg.faults
    return (isinstance(sim.adapter, HolonomicAdapter) and w._qpos_view is not None and w._offset_free
            and w.yaw_qpos is None and sim.sensor.fast and isinstance(sim.sensor.noise, ScaledNoise)
            and sim.sensor.dropout == 0.0 and faults.fail_agents == 0 and not sim.controller.any_failed
            and sim.controller.fast and sim.controller.kernel_fit)


def run_compiled(sim, early_end: bool = True, progress=None, chunk: int = 1000) -> float:
    """``Simulation.run``'s loop through :func:`run_steps`: from the simulation's current step to
    the end of its duration (or its early end, with ``early_end``). Leaves ``sim`` (controller,
    sensor, time) as the per-step loop would. Returns the detection time (NaN if none).

    The steps go in calls of at most ``chunk`` control steps (a few hundredths of a second
    each), so Ctrl-C is answered promptly; ``progress(done, total)`` is called after each.
    """
    if not supports(sim):
        raise ValueError("this simulation needs the per-step loop (Simulation.step)")
    cfg, world, sensor, ctl = sim.cfg, sim.world, sim.sensor, sim.controller
    state = CompiledState(ctl)
    n = cfg.n_agents
    targets = np.ascontiguousarray(sim.targets, dtype=float).reshape(-1, 2)
    found = np.zeros(len(targets), dtype=bool)
    for reg in ctl.registrations:  # registrations made before (a run resumed)
        if len(targets):
            d = np.linalg.norm(targets - np.array([reg.x, reg.y]), axis=1)
            if d.min() < cfg.sensor.rs:
                found[int(np.argmin(d))] = True
    sim_steps = np.array([sim.sim_steps], dtype=np.int64)
    if sensor._z.ndim != 2 or sensor._z.shape[1] != n:
        sensor._z, sensor._z_row = np.zeros((0, n)), 0
    z_row = np.array([sensor._z_row], dtype=np.int64)
    true_signal, readings = np.zeros(n), np.zeros(n)
    adapter, guard = sim.adapter, sim.guard
    warnings, seen = (guard._warnings, guard._seen) if guard is not None else (np.zeros(0, np.int32),) * 2
    total = sim.n_control_steps
    done = int(round(sim.sim_steps / cfg.control_interval))
    detection_time = float("nan")
    while done < total:
        todo = min(total - done, chunk)
        reason, k = run_steps(
            world.model._address, world.data._address, world._qpos_view, world._qvel_view, world._ctrl_view,
            world.data.qpos, world.data.qvel, warnings, seen, todo, sim_steps, cfg.timestep,
            cfg.control_interval, targets, float(sensor.noise.sigma), sensor._z, z_row, sensor._scratch,
            true_signal, readings, sim.positions, sim.velocities, sim.controls, adapter.lo, adapter.hi,
            adapter.mass, adapter.damping, world.ctrl_lo, world.ctrl_hi, found, early_end,
            cfg.start.stop_at_detection, guard is not None, state.args())
        done += k
        sim.sim_steps = int(sim_steps[0])
        sim.time = sim.sim_steps * cfg.timestep
        if reason == NEED_NOISE:
            sensor._z = sensor.noise.standard(sensor.rng, (sensor.NOISE_BLOCK, n))
            z_row[0] = 0
        elif reason == NEED_RESOURCE:
            state.grow(state.room())
        elif reason == BAD_NUMBER:
            state.write_back()
            guard.check(sim.time)  # raises NumericalError, named as the per-step loop names it
            raise RuntimeError("the compiled loop's guard and NumericsGuard disagree")  # pragma: no cover
        elif reason in (ALL_FOUND, DETECTED):
            if reason == DETECTED:
                detection_time = (sim.sim_steps - cfg.control_interval) * cfg.timestep
            break
        if progress is not None:
            progress(done, total)
    sensor._z_row = int(z_row[0])
    sensor.true_signal = true_signal
    sensor.valid = None
    state.write_back()
    if progress is not None:
        progress(done, total)
    return detection_time

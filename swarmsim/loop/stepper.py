"""The step loop, compiled whole: many control steps per call, MuJoCo stepped from numba.

:func:`run_steps` is the loop every run uses, whatever the vehicle, faults or noise:
``Simulation.run`` calls it for up to a thousand control steps at a time,
``Simulation.step`` for one, so a recorded and an unrecorded run, a batch member, a
replay and a resumed sweep run the same machine code and give the same bits. Per control
step, the one-way data flow:

    MjData (qpos, qvel) -> positions, velocities (``world.assembly.read_planar_state``)
    -> sensor (Eq. 1 + noise, dropout; ``world.sensing.sense``)
    -> controller (``controllers.step.control_step``)
    -> vehicle adapter (``controllers.adapters.adapt``) -> failed agents' controls 0
    -> numerical guard -> controls into MjData -> mj_step (``interval`` times)

``mj_step`` is MuJoCo's C function itself, called through its symbol in the libmujoco
the ``mujoco`` package ships (the model and data by address). Python runs only the
set-up, the refills of the noise block and of the controller's resources, a failure due,
and the end. :func:`sense_phase` and :func:`actuate_phase` are the two halves around the
controller, for a controller that runs elsewhere (``Simulation(controller=...)``).
"""

from __future__ import annotations

import os
from typing import NamedTuple

import llvmlite.binding as llvm
import mujoco
import numpy as np
from numba import njit, types

from controllers.adapters import adapt
from controllers.state import room_for_step
from controllers.step import control_step
from swarmsim.loop.guards import OK, first_bad
from swarmsim.world.assembly import read_planar_state, write_controls
from swarmsim.world.sensing import sense

_LIBMUJOCO = os.path.join(os.path.dirname(mujoco.__file__), f"libmujoco.so.{mujoco.__version__}")
llvm.load_library_permanently(_LIBMUJOCO)  # makes the symbol mj_step resolvable from compiled code
_mj_step = types.ExternalFunction("mj_step", types.void(types.voidptr, types.voidptr))

#: Why :func:`run_steps` returned.
DONE, NEED_NOISE, NEED_ROOM, BAD_NUMBER, ALL_FOUND, DETECTED, FAILURE_DUE = 0, 1, 2, 3, 4, 5, 6


class LoopArrays(NamedTuple):
    """The loop's own arrays: one control step's data on its way through, and its counters."""

    positions: np.ndarray     # (N, 2) sensor-site positions at the step
    velocities: np.ndarray    # (N, 2)
    yaw: np.ndarray           # (N,)
    yaw_rate: np.ndarray      # (N,)
    forces: np.ndarray        # (N, 2) the controller's desired forces
    controls: np.ndarray      # (N, k) the adapter's actuator controls
    failed: np.ndarray        # (N,) bool: agents whose actuators are dead
    found: np.ndarray         # (M,) bool: targets truly registered so far
    targets: np.ndarray       # (M, 2) true target positions (for the early end only)
    sim_steps: np.ndarray     # int64 (1,): physics steps done
    detected_at: np.ndarray   # (1,): time of the first consensus switch after the warm-up (NaN before)


class LoopSettings(NamedTuple):
    timestep: float
    interval: int             # physics steps per control step
    rs: float                 # a registration within r_s of a target finds it
    early_end: bool           # stop when every target has been truly registered
    stop_at_detection: bool   # stop at the first consensus switch (Section 6.2)
    guard: bool
    fail_time: float          # time the pending failure is due (inf: none)
    warmup: float             # until then every sensor reads 0 (no target, no noise): the swarm settles


@njit(cache=True, nogil=True, _nrt=False)
def sense_phase(qpos, qvel, index, sensor_z, sensor_drop, row, lookup, sig, sigma, dropout, disabled, true_signal,
                readings, valid, la):
    """MjData -> arrays -> Eq. 1: the step's state into ``la`` and its readings (row ``row`` of the blocks)."""
    read_planar_state(qpos, qvel, index, la.positions, la.velocities, la.yaw, la.yaw_rate)
    sense(la.positions, lookup, sig, sigma, sensor_z[row], sensor_drop[row], dropout, disabled, true_signal,
          readings, valid)


@njit(cache=True, nogil=True, _nrt=False)
def quiet_phase(qpos, qvel, index, true_signal, readings, valid, la):
    """MjData -> arrays, and readings of exactly 0 (the warm-up: no target is sensed, no noise drawn)."""
    read_planar_state(qpos, qvel, index, la.positions, la.velocities, la.yaw, la.yaw_rate)
    for i in range(readings.shape[0]):
        true_signal[i] = 0.0
        readings[i] = 0.0
        valid[i] = True


@njit(cache=True, nogil=True)
def actuate_phase(model_address, data_address, qpos, qvel, ctrl, warnings, warnings_seen, index, law, la, settings,
                  registered, n_registered, changed):
    """forces -> controls -> guard -> MjData -> mj_step; then the early-end bookkeeping.

    Returns BAD_NUMBER (nothing written, nothing stepped) if the guard finds a bad number,
    ALL_FOUND if, with ``early_end``, the registrations ``registered[:n_registered]``, which
    ``changed`` this step, now cover every target, else DONE.
    """
    adapt(law, la.forces, la.velocities, la.yaw, la.yaw_rate, la.controls)
    for i in range(la.controls.shape[0]):
        if la.failed[i]:
            for j in range(la.controls.shape[1]):
                la.controls[i, j] = 0.0
    if settings.guard:
        code, _ = first_bad(warnings, warnings_seen, qpos, qvel, la.controls.reshape(-1))
        if code != OK:
            return BAD_NUMBER
    write_controls(ctrl, index, la.controls)
    for _ in range(settings.interval):
        _mj_step(model_address, data_address)
    la.sim_steps[0] += settings.interval
    targets = la.targets
    if not changed:
        return DONE
    for m in range(targets.shape[0]):
        la.found[m] = False
    for r in range(n_registered):  # analysis.metrics' true registrations
        best = 0
        best_d = np.inf
        for m in range(targets.shape[0]):
            d = np.hypot(targets[m, 0] - registered[r, 0], targets[m, 1] - registered[r, 1])
            if d < best_d:
                best_d = d
                best = m
        if targets.shape[0] and best_d < settings.rs:
            la.found[best] = True
    if settings.early_end and targets.shape[0]:
        all_found = True
        for m in range(targets.shape[0]):
            all_found = all_found and la.found[m]
        if all_found:
            return ALL_FOUND
    return DONE


@njit(cache=True, nogil=True)
def run_steps(n_steps, model_address, data_address, qpos, qvel, ctrl, warnings, warnings_seen, index, sensor_z,
              sensor_drop, sensor_row, target_lookup, targets_sig, sigma, dropout, disabled, true_signal, readings, valid,
              params, state, law, la, settings):
    """Up to ``n_steps`` control steps; returns (reason, control steps done).

    Stops before a step when the noise block (next row ``sensor_row[0]``) or the
    controller's resources run out (NEED_NOISE / NEED_ROOM: the caller refills and calls
    again), when a failure is due (FAILURE_DUE: the caller fails the agents and calls
    again), or when the guard finds a bad number (BAD_NUMBER, the caller raises); after a
    step when every target has been truly registered (ALL_FOUND, with ``early_end``) or,
    with ``stop_at_detection`` too, a swarm has switched to locating (DETECTED).
    """
    n_swarms = state.phase.shape[0]
    for k in range(n_steps):
        t = la.sim_steps[0] * settings.timestep
        if t >= settings.fail_time - 1e-9:
            return FAILURE_DUE, k
        quiet = t < settings.warmup - 1e-9
        if not quiet and sensor_row[0] >= sensor_z.shape[0]:
            return NEED_NOISE, k
        if room_for_step(params, state) != 0:
            return NEED_ROOM, k
        if quiet:
            quiet_phase(qpos, qvel, index, true_signal, readings, valid, la)
        else:
            sense_phase(qpos, qvel, index, sensor_z, sensor_drop, sensor_row[0], target_lookup, targets_sig, sigma,
                        dropout, disabled, true_signal, readings, valid, la)
            sensor_row[0] += 1
        version = state.reg_version[0]
        control_step(t, la.positions, la.velocities, readings, valid, params, state, la.forces)
        reason = actuate_phase(model_address, data_address, qpos, qvel, ctrl, warnings, warnings_seen, index, law,
                               la, settings, state.registered, state.n_registered[0], state.reg_version[0] != version)
        if reason == BAD_NUMBER:
            return BAD_NUMBER, k
        if reason == ALL_FOUND:
            return ALL_FOUND, k + 1
        if settings.stop_at_detection:
            for s in range(n_swarms):
                if state.phase[s] != 0:
                    la.detected_at[0] = t - settings.warmup
                    return DETECTED, k + 1
    return DONE, n_steps

"""MuJoCo integrates the paper's equations of motion (Eq. 10-12) and the fused kernel is the force law.

The MuJoCo side runs exactly what a simulation runs: the point-mass vehicle attached N
times by ``build_world``, state read through ``World``, the controller's numba kernel
``swarm_forces`` as the control law, controls written through ``World.write_controls``.
The reference side is the ODE written here, independently, from the equations of
Section 3.1 (plus the heading-steering term the controller adds in the searching phase),
integrated with scipy's DOP853 at rtol 1e-10, atol 1e-12.

The tolerance is derived, not guessed: MuJoCo's semi-implicit Euler is first order, so its
error at step dt is about twice the difference between the runs at dt and dt/2
(Richardson). Measured: max |x_mj - x_ode| is 2.15e-3 at dt = 1e-3 and 1.07e-3 at dt = 5e-4,
with |x_mj(dt) - x_mj(dt/2)| = 1.07e-3 (ratio 2.00); the largest force is 3.2 against the
actuator limit of 50.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from controllers.swarming import pair_count, swarm_forces, swarm_forces_numpy, swarm_starts
from swarmsim.config import SwarmParams
from swarmsim.world.assembly import build_world

P = SwarmParams()
N_AGENTS = 6
DURATION = 5.0
HEADING = np.array([np.cos(0.7), np.sin(0.7)])
STEER_GAIN = P.heading_gain


def _initial_state(seed: int = 3) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    angle = rng.uniform(-np.pi, np.pi, N_AGENTS)
    radius = 1.2 * np.sqrt(rng.random(N_AGENTS))
    x0 = 10.0 + np.stack([radius * np.cos(angle), radius * np.sin(angle)], axis=1)
    v0 = 0.5 * rng.standard_normal((N_AGENTS, 2))
    return x0, v0


def _paper_rhs(t: float, y: np.ndarray) -> np.ndarray:
    """Eq. 10-11 with U of Eq. 12, m_i = 1, written term by term from the paper.

    m dv_i/dt = (alpha - beta |v_i|^2) v_i - grad U(x_i) + sum_j C_o (v_j - v_i) + k (v0 h - v_i),
    U(x_i) = sum_j C_r exp(-|x_i - x_j| / l_r) - C_a exp(-|x_i - x_j| / l_a), so
    -grad U(x_i) = sum_j (C_r / l_r exp(-r / l_r) - C_a / l_a exp(-r / l_a)) (x_i - x_j) / r.
    """
    n = N_AGENTS
    x = y[: 2 * n].reshape(n, 2)
    v = y[2 * n:].reshape(n, 2)
    acc = np.zeros((n, 2))
    v_cruise = np.sqrt(P.alpha / P.beta)
    for i in range(n):
        f = (P.alpha - P.beta * (v[i] @ v[i])) * v[i]
        for j in range(n):
            if j == i:
                continue
            d = x[i] - x[j]
            r = np.hypot(d[0], d[1])
            f = f + (P.C_r / P.l_r * np.exp(-r / P.l_r) - P.C_a / P.l_a * np.exp(-r / P.l_a)) * d / r
            f = f + P.C_o * (v[j] - v[i])
        f = f + STEER_GAIN * (v_cruise * HEADING - v[i])
        acc[i] = f  # unit mass
    return np.concatenate([v.ravel(), acc.ravel()])


@pytest.fixture(scope="module")
def ode_solution() -> np.ndarray:
    x0, v0 = _initial_state()
    sol = solve_ivp(_paper_rhs, (0.0, DURATION), np.concatenate([x0.ravel(), v0.ravel()]),
                    method="DOP853", rtol=1e-10, atol=1e-12)
    assert sol.success, sol.message
    return sol.y[: 2 * N_AGENTS, -1].reshape(N_AGENTS, 2)


def _mujoco_run(dt: float) -> tuple[np.ndarray, float, float]:
    """Positions at DURATION, the largest |force| commanded and the ctrl limit, controls every physics step."""
    world = build_world(20.0, N_AGENTS, "point_mass", timestep=dt, contacts=False)
    model = world.model
    # The premise of the comparison: no physical damping, unit mass, no gravity, no contacts.
    assert np.all(model.dof_damping == 0.0) and np.all(model.dof_armature == 0.0)
    bases = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"agent{i}/base") for i in range(N_AGENTS)]
    np.testing.assert_allclose(model.body_mass[bases], 1.0)
    assert np.all(model.opt.gravity == 0.0)
    assert model.opt.disableflags & int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    x0, v0 = _initial_state()
    world.set_planar_state(x0, v0)
    pos = np.zeros((N_AGENTS, 2))
    vel = np.zeros((N_AGENTS, 2))
    force = np.zeros((N_AGENTS, 2))
    starts = swarm_starts(np.zeros(N_AGENTS, dtype=np.int64))
    alpha, C_o, C_c = np.array([P.alpha]), np.array([P.C_o]), np.zeros(1)
    estimate, heading = np.zeros((1, 2)), HEADING[None, :].copy()
    steer, brake = np.array([STEER_GAIN]), np.zeros(1)
    max_force = 0.0
    for _ in range(round(DURATION / dt)):
        world.read_positions(pos)
        world.read_velocities(vel)
        swarm_forces(pos, vel, starts, np.ones(len(pos), dtype=bool), alpha, C_o, C_c, estimate, heading, steer, brake,
                     P.beta, P.C_r, P.l_r, P.C_a, P.l_a, P.cruise_speed, force,
                     np.empty(pair_count(starts)))
        max_force = max(max_force, float(np.abs(force).max()))
        world.write_controls(force)
        world.step(1)  # control interval 1: a new control every physics step
    limit = float(np.min(np.abs(model.actuator_ctrlrange[world.actuator_ids])))
    return world.data.qpos[world.qpos_xy].copy(), max_force, limit


def test_mujoco_matches_paper_ode(ode_solution):
    dt = 1e-3
    x_dt, fmax_dt, limit = _mujoco_run(dt)
    x_half, fmax_half, _ = _mujoco_run(dt / 2)
    err_dt = float(np.max(np.abs(x_dt - ode_solution)))
    err_half = float(np.max(np.abs(x_half - ode_solution)))
    richardson = float(np.max(np.abs(x_dt - x_half)))
    # The controls never saturate, so MuJoCo integrated the unclipped force law.
    assert max(fmax_dt, fmax_half) < limit, (fmax_dt, fmax_half, limit)
    # Richardson: err(dt) ~ 2 |x(dt) - x(dt/2)| for a first-order method.
    assert err_dt <= 2.5 * richardson + 1e-9, (err_dt, richardson)
    # First-order convergence: halving dt halves the error (measured ratio 0.50).
    assert err_half <= 0.6 * err_dt, (err_half, err_dt)
    # Small in absolute terms: 2.15e-3 measured over 5 time units (~10 length units travelled).
    assert err_dt < 1e-2, err_dt


def test_numba_kernel_equals_numpy_reference():
    rng = np.random.default_rng(20240611)
    for trial in range(20):
        n_swarms = int(rng.integers(1, 6))
        sizes = rng.integers(1, 9, n_swarms)
        swarm_of_agent = np.repeat(np.arange(n_swarms), sizes).astype(np.int64)
        n = len(swarm_of_agent)
        pos = rng.uniform(0.0, 6.0, (n, 2))
        if n > 1 and trial % 4 == 0:
            pos[1] = pos[0]  # coincident agents exert no force (both implementations)
        vel = rng.normal(0.0, 1.5, (n, 2))
        locating = rng.random(n_swarms) < 0.5  # a random mix of phases
        alpha = np.where(locating, 0.0, rng.uniform(0.1, 3.0, n_swarms))
        C_o = np.where(locating, 0.0, rng.uniform(0.0, 0.5, n_swarms))
        C_c = np.where(locating, rng.uniform(0.1, 3.0, n_swarms), 0.0)
        estimate = rng.uniform(0.0, 6.0, (n_swarms, 2))
        angle = rng.uniform(-np.pi, np.pi, n_swarms)
        heading = np.stack([np.cos(angle), np.sin(angle)], axis=1)
        steer = np.where(locating, 0.0, rng.uniform(0.0, 2.0, n_swarms))
        brake = np.where(locating, rng.uniform(0.0, 5.0, n_swarms), 0.0)
        beta, C_r, l_r, C_a, l_a = rng.uniform(0.1, 1.0), rng.uniform(0.5, 4), rng.uniform(0.2, 1), rng.uniform(0.5, 2), rng.uniform(0.5, 2)
        speed = np.sqrt(rng.uniform(0.5, 4.0))
        expected = swarm_forces_numpy(pos, vel, swarm_of_agent, alpha, C_o, C_c, estimate, heading, steer, brake,
                                      beta, C_r, l_r, C_a, l_a, speed)
        out = np.full((n, 2), np.nan)
        assert swarm_forces(pos, vel, swarm_starts(swarm_of_agent), np.ones(n, dtype=bool), alpha, C_o, C_c,
                            estimate, heading, steer, brake, beta, C_r, l_r, C_a, l_a, speed, out,
                            np.empty(pair_count(swarm_starts(swarm_of_agent)))) is None  # written in place
        got = out
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12, err_msg=f"trial {trial}")


def test_swarms_do_not_interact():
    """Eq. 12 and the alignment sum run over one swarm only: moving another swarm changes nothing."""
    rng = np.random.default_rng(5)
    soa = np.repeat(np.arange(2), 4)
    pos, vel = rng.uniform(0, 3, (8, 2)), rng.normal(size=(8, 2))
    args = (np.ones(2), np.full(2, 0.1), np.zeros(2), np.zeros((2, 2)), np.tile([1.0, 0.0], (2, 1)),
            np.zeros(2), np.zeros(2), P.beta, P.C_r, P.l_r, P.C_a, P.l_a, P.cruise_speed)
    base = swarm_forces_numpy(pos, vel, soa, *args)
    moved = pos.copy()
    moved[4:] += rng.normal(size=(4, 2))
    vel2 = vel.copy()
    vel2[4:] = rng.normal(size=(4, 2))
    np.testing.assert_allclose(swarm_forces_numpy(moved, vel2, soa, *args)[:4], base[:4], rtol=0, atol=1e-14)


def test_read_positions_are_current_after_step():
    """Positions and velocities the controller gets are of the same instant.

    (mj_step leaves site_xpos at the kinematics of the state before its last integration,
    so reading it would hand the controller positions one physics step older than the
    velocities.)
    """
    world = build_world(20.0, 2, "point_mass", timestep=0.01, contacts=False)
    world.set_planar_state(np.array([[1.0, 1.0], [5.0, 5.0]]), np.array([[1.0, 0.0], [0.0, 1.0]]))
    world.step(1)
    pos = np.zeros((2, 2))
    world.read_positions(pos)
    np.testing.assert_allclose(pos, world.data.qpos[world.qpos_xy], rtol=0, atol=1e-12)

"""Eq. 17-18: in the locating phase the total energy never increases (up to the integrator)."""

import mujoco
import numpy as np

from controllers.swarming import locating_energy, pair_count, swarm_forces
from swarmsim.config import SwarmParams
from swarmsim.world.assembly import build_world


def test_energy_non_increasing_for_halted_swarm_around_fixed_estimate():
    p = SwarmParams()
    n, dt, duration = 8, 1e-3, 10.0
    world = build_world(20.0, n, "point_mass", timestep=dt, contacts=False)
    rng = np.random.default_rng(3)
    estimate = np.array([10.0, 10.0])
    world.set_planar_state(estimate + rng.uniform(-1.5, 1.5, (n, 2)), rng.normal(0, 0.5, (n, 2)))
    mass = np.array([world.model.body(f"agent{i}/base").mass[0] for i in range(n)])
    starts = np.array([0, n])
    one = np.ones(1)
    zero = np.zeros(1)
    pos, vel, force = np.zeros((n, 2)), np.zeros((n, 2)), np.zeros((n, 2))

    energies = []
    for _ in range(int(duration / dt)):
        world.read_positions(pos)
        world.read_velocities(vel)
        energies.append(locating_energy(pos, vel, mass, estimate, p.C_c, p.C_r, p.l_r, p.C_a, p.l_a))
        # Eq. 15-16: alpha = C_o = 0, the target potential on, no steering or brake.
        swarm_forces(pos, vel, starts, np.ones(len(pos), dtype=bool), zero, zero, p.C_c * one, estimate[None, :], np.zeros((1, 2)),
                     zero, zero, p.beta, p.C_r, p.l_r, p.C_a, p.l_a, 0.0, force, np.empty(pair_count(starts)))
        world.write_controls(force)
        mujoco.mj_step(world.model, world.data)
    energies = np.array(energies)
    increments = np.diff(energies)
    # Semi-implicit Euler conserves a shadow energy within O(dt) of E: allow step-to-step
    # rises of that order (1e-6 of the initial energy), nothing systematic.
    assert increments.max() <= 1e-6 * abs(energies[0]) + 1e-9
    assert energies[-1] < energies[0] - 0.1 * abs(energies[0] - energies.min()) - 1e-6
    assert np.all(np.isfinite(energies))

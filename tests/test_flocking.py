"""The searching-phase force law flocks (Section 3.2) and the flock's size obeys Eq. 21.

The force law (the controller's ``swarm_forces`` kernel with the default SwarmParams) runs
through MuJoCo (build_world + World, at the default timestep and control interval) from
random initial conditions: a loose disc of radius 0.35 sqrt(N) (the simulation's own
initial spread) with random velocities of standard deviation 0.5. Contacts are disabled
so the flock can fly past the walls; nothing else in the loop differs from a simulation.

Checked after 80 time units, for 3 seeds each:
 - every speed within 5% of sqrt(alpha / beta);
 - polarisation > 0.95;
 - D settled: (max - min) / mean of D over the last 10 time units < 5%;
 - D within 30% of sqrt(N) l (Eq. 21), l the mean nearest-neighbour distance.

Two cases per N: pure flocking (heading_gain = 0: only Eq. 11-12) and the searching phase
as the simulation runs it (the default heading_gain steering onto a fixed heading).
Measured with the defaults (80 time units, seeds 0-2): speeds within 0.4% of 2,
polarisation > 0.9999, D drift < 0.9%; D / (sqrt(N) l) = 0.81-0.95 pure N = 8
(D = 2.38-2.69), 0.91-0.97 pure N = 16 (D = 3.06-3.17), 0.94-0.99 steered N = 8,
0.95-0.98 steered N = 16.

With the earlier C_o = 0.05, pure flocking with N = 8 failed (in D'Orsogna's catastrophic
regime VI the close-packed start exploded before the alignment could hold the swarm:
D = 21-32 against sqrt(N) l = 5-15); that is why the default is C_o = 0.2.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from controllers.swarming import (nearest_neighbour_distance, pair_count, polarisation, swarm_diameter, swarm_forces,
                                 swarm_starts)
from swarmsim.config import SimConfig, SwarmParams
from swarmsim.world.assembly import build_world

CFG = SimConfig()
DURATION = 80.0
SETTLE_WINDOW = 10.0
SEEDS = (0, 1, 2)


def _flock(n: int, seed: int, params: SwarmParams) -> dict:
    rng = np.random.default_rng(seed)
    angle = rng.uniform(-np.pi, np.pi, n)
    radius = 0.35 * np.sqrt(n) * np.sqrt(rng.random(n))
    x0 = 50.0 + np.stack([radius * np.cos(angle), radius * np.sin(angle)], axis=1)
    v0 = 0.5 * rng.standard_normal((n, 2))
    world = build_world(100.0, n, "point_mass", timestep=CFG.timestep, contacts=False)
    world.set_planar_state(x0, v0)
    pos, vel, force = np.zeros((n, 2)), np.zeros((n, 2)), np.zeros((n, 2))
    starts = swarm_starts(np.zeros(n, dtype=np.int64))
    p = params
    heading = np.array([[0.6, 0.8]])
    n_steps = round(DURATION / CFG.control_dt)
    window = round(SETTLE_WINDOW / CFG.control_dt)
    diameters = []
    max_force = 0.0
    for k in range(n_steps):
        world.read_positions(pos)
        world.read_velocities(vel)
        swarm_forces(pos, vel, starts, np.ones(len(pos), dtype=bool), np.array([p.alpha]), np.array([p.C_o]), np.zeros(1), np.zeros((1, 2)),
                     heading, np.array([p.heading_gain]), np.zeros(1), p.beta, p.C_r, p.l_r, p.C_a, p.l_a,
                     p.cruise_speed, force, np.empty(pair_count(starts)))
        max_force = max(max_force, float(np.abs(force).max()))
        world.write_controls(force)
        world.step(CFG.control_interval)
        if k >= n_steps - window:
            diameters.append(swarm_diameter(world.data.qpos[world.qpos_xy]))
    final_pos = world.data.qpos[world.qpos_xy].copy()
    world.read_velocities(vel)
    diameters = np.array(diameters)
    return {
        "speeds": np.linalg.norm(vel, axis=1),
        "polarisation": polarisation(vel),
        "D": swarm_diameter(final_pos),
        "sqrtN_l": np.sqrt(n) * nearest_neighbour_distance(final_pos),
        "D_drift": float((diameters.max() - diameters.min()) / diameters.mean()),
        "max_force": max_force,
        "ctrl_limit": float(np.min(world.ctrl_hi)),
    }


def _check_flock(n: int, params: SwarmParams) -> None:
    v_cruise = np.sqrt(params.alpha / params.beta)
    for seed in SEEDS:
        r = _flock(n, seed, params)
        label = f"N={n} seed={seed}: {r}"
        assert r["max_force"] < r["ctrl_limit"], label  # the actuators never clipped the force law
        assert np.all(np.abs(r["speeds"] - v_cruise) <= 0.05 * v_cruise), label
        assert r["polarisation"] > 0.95, label
        assert r["D_drift"] < 0.05, label
        assert abs(r["D"] - r["sqrtN_l"]) <= 0.30 * r["sqrtN_l"], label


@pytest.mark.parametrize("n", [8, 16])
def test_pure_flocking(n):
    _check_flock(n, dataclasses.replace(SwarmParams(), heading_gain=0.0))


@pytest.mark.parametrize("n", [8, 16])
def test_steered_searching_flock(n):
    params = SwarmParams()
    assert params.heading_gain > 0 and params.C_o > 0
    _check_flock(n, params)

"""Swarms stay in the arena and, under divide-and-conquer, in their own regions (Section 3.2, 5).

Full 50-unit runs of 4 swarms of 8 through ``Simulation.step`` with no targets, so no
locating phase ever interrupts the search: the turn-back-inward rule alone must keep
every vehicle inside [0, L]^2 (checked on MuJoCo's qpos after every control step, and on
the sensor positions the controller was given) and, under ``divide``, every swarm's centre
inside its region. Measured (seeds 0, 1): the closest any vehicle's centre came to a wall
is 0.11 (divide) / 0.094 (roam); the closest a swarm's centre came to its region's edge is
1.0. A vehicle's hull (radius 0.1) therefore does touch a wall now and then (roam, seed 1:
11 control steps in contact), so "never reaches a wall" is not asserted; staying inside
[0, L]^2 is.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from swarmsim.config import SearchParams, SimConfig
from swarmsim.loop.simulation import Simulation
from swarmsim.world.assembly import Arena, _compile_world, build_world


def _names(model: mujoco.MjModel, obj: mujoco.mjtObj, count: int) -> list[str]:
    return [mujoco.mj_id2name(model, obj, i) for i in range(count)]


@pytest.mark.parametrize("policy", ["divide", "roam"])
@pytest.mark.parametrize("seed", [0, 1])
def test_vehicles_stay_in_arena_and_regions(policy, seed):
    cfg = SimConfig(n_agents=32, n_swarms=4, n_targets=0, duration=50.0, search=SearchParams(policy=policy))
    sim = Simulation(cfg, seed)
    world, L = sim.world, cfg.arena_size
    data = world.data
    assert sim.n_control_steps == 1000
    regions = sim.regions
    for k in range(sim.n_control_steps):
        record = sim.step()
        q = data.qpos[world.qpos_xy]
        for where, p in (("qpos", q), ("sensed", record.positions)):
            assert np.all((p >= 0.0) & (p <= L)), f"{policy} seed {seed} step {k}: a vehicle left the arena ({where})"
        assert not sim.controller.locating_mask.any()  # nothing interrupts the search
        if policy == "divide":
            centre = q.reshape(cfg.n_swarms, cfg.agents_per_swarm, 2).mean(axis=1)
            inside = np.all((centre >= regions[:, :2]) & (centre <= regions[:, 2:]), axis=1)
            # Only a swarm whose own region is covered (coverage memory releases it) may leave it.
            left = ~inside & ~sim.controller.state.released
            assert not left.any(), f"step {k}: swarm(s) {np.flatnonzero(left)} left their region; centres {centre}"
    assert sim.time == pytest.approx(cfg.duration)


def test_world_names_and_walls():
    n = 12
    world = build_world(20.0, n, "point_mass", timestep=0.01)
    model = world.model
    bodies = _names(model, mujoco.mjtObj.mjOBJ_BODY, model.nbody)
    actuators = _names(model, mujoco.mjtObj.mjOBJ_ACTUATOR, model.nu)
    joints = _names(model, mujoco.mjtObj.mjOBJ_JOINT, model.njnt)
    sites = _names(model, mujoco.mjtObj.mjOBJ_SITE, model.nsite)
    assert world.n_agents == n
    assert sorted(b for b in bodies if b and b.endswith("/base")) == sorted(f"agent{i}/base" for i in range(n))
    assert actuators == [f"agent{i}/{a}" for i in range(n) for a in ("fx", "fy")]
    for i in range(n):
        assert f"agent{i}/x" in joints and f"agent{i}/y" in joints
        assert f"agent{i}/sensor" in sites
        assert model.body_parentid[bodies.index(f"agent{i}/base")] == 0  # attached to the world body
    assert world.actuator_ids.shape == (n, 2) and world.n_controls == 2
    # The four walls: static bodies with a box geom each, just outside [0, L]^2.
    L = 20.0
    for name in Arena.WALLS:
        bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)
        gid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, name)
        assert bid >= 0 and gid >= 0, name
        assert model.geom_type[gid] == mujoco.mjtGeom.mjGEOM_BOX
        assert model.geom_contype[gid] and model.geom_conaffinity[gid], name
    data = world.data
    mujoco.mj_forward(model, data)
    gpos = lambda name: data.geom_xpos[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, name)]
    gsize = lambda name: model.geom_size[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, name)]
    assert gpos("wall_south")[1] + gsize("wall_south")[1] == pytest.approx(0.0)
    assert gpos("wall_north")[1] - gsize("wall_north")[1] == pytest.approx(L)
    assert gpos("wall_west")[0] + gsize("wall_west")[0] == pytest.approx(0.0)
    assert gpos("wall_east")[0] - gsize("wall_east")[0] == pytest.approx(L)
    # Agent-agent and agent-wall pairs can collide; walls never collide with each other.
    south, north = (mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, w) for w in ("wall_south", "wall_north"))
    assert not (model.geom_contype[south] & model.geom_conaffinity[north])
    hull = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "agent0/hull")
    assert model.geom_contype[hull] & model.geom_conaffinity[south]


def test_worlds_of_the_same_arguments_share_nothing_and_equal_a_fresh_compile():
    vehicle = build_world(20.0, 8, "point_mass", 0.025).vehicle
    a, b = build_world(20.0, 8, "point_mass", 0.025), build_world(20.0, 8, "point_mass", 0.025)
    fresh = _compile_world(20.0, 8, vehicle, 0.025, True)[0]  # bypassing the per-process cache
    assert a.model is not b.model
    for name in ("body_pos", "geom_size", "geom_contype", "dof_damping", "actuator_ctrlrange", "jnt_qposadr"):
        assert np.array_equal(getattr(a.model, name), getattr(fresh, name)), name
    assert (a.model.nq, a.model.ngeom, a.model.opt.timestep) == (fresh.nq, fresh.ngeom, fresh.opt.timestep)
    # A trial's change to its model (a failed agent's damping) stays in that trial.
    a.model.dof_damping[:] = 7.0
    assert not b.model.dof_damping.any()
    assert not build_world(20.0, 8, "point_mass", 0.025).model.dof_damping.any()
    # The same pushes give the same bits in a cached world as in a freshly compiled one.
    d_fresh = mujoco.MjData(fresh)
    for d, m in ((b.data, b.model), (d_fresh, fresh)):
        d.qpos[:] = np.linspace(1.0, 15.0, m.nq)
        d.ctrl[:] = np.linspace(-3.0, 3.0, m.nu)
        mujoco.mj_step(m, d, nstep=50)
    assert np.array_equal(b.data.qpos, d_fresh.qpos) and np.array_equal(b.data.qvel, d_fresh.qvel)
    # Other arguments, other worlds.
    assert build_world(10.0, 8, "point_mass", 0.025).model.geom_size.tolist() != a.model.geom_size.tolist()
    assert build_world(20.0, 8, "point_mass", 0.01).model.opt.timestep == 0.01

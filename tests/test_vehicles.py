"""Vehicles (issue 6): every built-in vehicle meets the contract, steps cleanly and finds targets.

- every vehicle loads through ``Vehicle.load``, and its scene (and a world of 8 of it)
  steps 1 s of random controls without a MuJoCo warning;
- every vehicle passes the end-to-end search of ``tests/test_search_e2e.py`` (one swarm of
  8, arena 10, 3 targets, 100 time units, seed 0; here with one physics step per control
  step, so every physics step can be watched) within its stated tolerance, and no
  adapter output ever leaves its actuator's ctrlrange;
- the microcar is nonholonomic by physics: its axle's sideways velocity stays below
  ``LATERAL_BOUND`` = 0.05 x cruise speed at every physics step of that run except within
  ``CONTACT_WINDOW`` of a contact of that car (a collision may make it skid: the tyre's grip is
  finite), and a sideways push moves it by F / k, not by F t^2 / 2m;
- the adapters' laws: the car's nose point follows the commanded acceleration (feedback
  linearisation), saturation scales both wheels (both thrusters) together;
- a user's vehicle given by path works, and one missing an element is refused with the
  contract message (VehicleError; via the CLI: exit 2, one line).
"""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest

from controllers.adapters import ADAPTERS, DifferentialDriveAdapter, HovercraftAdapter
from swarmsim.config import SimConfig
from swarmsim.loop.simulation import Simulation
from swarmsim.world.assembly import VEHICLES_DIR, Vehicle, VehicleError, build_world, builtin_vehicles
from model_checks import step_random_controls, warning_counts


def _warnings(data):
    return {k: v for k, v in warning_counts(data).items() if v}


REPO = Path(__file__).resolve().parent.parent
VEHICLES = sorted(builtin_vehicles())

E2E = SimConfig(arena_size=10.0, n_agents=8, n_swarms=1, n_targets=3, duration=100.0)
CRUISE = E2E.swarm.cruise_speed  # 2
#: Per vehicle: (min true targets found of 3, max localisation error of any registration).
TOLERANCE = {"point_mass": (2, 0.30), "microcar": (2, 0.35), "hovercraft": (2, 0.35),
             "microcar_gen1": (2, 0.70)}  # issue 16: three steering states, one speed (measured 0.60 at worst)
#: The microcar's sideways velocity at the axle, away from contacts: 5% of the cruise speed.
LATERAL_BOUND = 0.05 * CRUISE
#: A car is "away from contacts" when it has touched nothing for this long (time units).
CONTACT_WINDOW = 0.1


def test_all_three_vehicles_are_built_in():
    assert {"point_mass", "microcar", "hovercraft"} <= set(VEHICLES)


@pytest.mark.parametrize("name", VEHICLES)
def test_vehicle_meets_contract_and_steps_cleanly(name):
    vehicle = Vehicle.load(name)
    assert vehicle.adapter in ADAPTERS and vehicle.description and "\n" not in vehicle.description
    assert (VEHICLES_DIR / name / "README.md").is_file()
    model = mujoco.MjModel.from_xml_path(str(VEHICLES_DIR / name / "scene.xml"))
    data = mujoco.MjData(model)
    step_random_controls(model, data, 1.0, seed=0)
    assert not _warnings(data), f"{name} scene: {_warnings(data)}"
    assert np.all(np.isfinite(data.qpos)) and np.all(np.isfinite(data.qvel))
    # Eight of it in an arena, as a simulation compiles it, and its adapter accepts the model.
    world = build_world(5.0, 8, name)
    rng = np.random.default_rng(1)
    world.set_planar_state(rng.uniform(1.0, 4.0, (8, 2)), np.zeros((8, 2)), rng.uniform(-np.pi, np.pi, 8))
    ADAPTERS[vehicle.adapter](8, world.adapter_params())
    step_random_controls(world.model, world.data, 1.0, seed=1)
    assert not _warnings(world.data), f"{name} world: {_warnings(world.data)}"


@pytest.mark.parametrize("timestep", [SimConfig().timestep, 0.01])
def test_microcar_tyre_is_stable_at_the_timestep(timestep):
    """The tyre force is explicit under Euler: k dt / m must stay below 2 (1.5 at dt = 0.025)."""
    world = build_world(5.0, 1, "microcar", timestep=timestep)
    m = world.model
    k = -m.actuator("agent0/tyre").biasprm[2]
    mass = world.adapter_params()["mass"]
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER
    assert 0 < k * m.opt.timestep / mass <= 1.5


def lateral_velocity(world) -> np.ndarray:
    """Sideways velocity of each car's axle over the physics step just taken, (N,).

    MuJoCo's Euler moves the axle by dt * qvel (the velocity after the step) while the heading
    turns from yaw - dt * w to yaw; an ideal car moving on an arc over the step moves along
    the chord, i.e. along its mean heading yaw - dt * w / 2. The component of qvel across that
    heading is the car's sideways motion in this step (measured against the end heading it
    would also count the heading's turn during the step, about v w dt / 2).
    """
    d = world.data
    dt = world.model.opt.timestep
    mid = d.qpos[world.yaw_qpos] - 0.5 * dt * d.qvel[world.yaw_dof]
    vx, vy = d.qvel[world.qvel_xy[0::2]], d.qvel[world.qvel_xy[1::2]]
    return -np.sin(mid) * vx + np.cos(mid) * vy


# ---------------------------------------------------------------------------------------------
# End to end, instrumented: every adapter output checked, and the car's physics step by step.

class _Probe:
    """Watches a run after every control step: the adapter's controls against the actuator limits,
    and each car's sideways velocity at the axle and whether it touches anything."""

    def __init__(self, sim: Simulation):
        self.sim = sim
        world = sim.world
        m = world.model
        self.lo = m.actuator_ctrlrange[world.actuator_ids, 0]
        self.hi = m.actuator_ctrlrange[world.actuator_ids, 1]
        self.worst_excess = 0.0
        self.lateral: list[np.ndarray] = []
        self.touched: list[np.ndarray] = []
        self.agent_of_body = -np.ones(m.nbody, dtype=int)
        for i in range(sim.cfg.n_agents):
            self.agent_of_body[m.body(f"agent{i}/base").id] = i

    def __call__(self, sim: Simulation, record) -> None:
        out = sim.controls
        self.worst_excess = max(self.worst_excess, float(np.max(out - self.hi)), float(np.max(self.lo - out)))
        world = sim.world
        if world.yaw_qpos is None:
            return
        m, d = world.model, world.data
        touched = np.zeros(sim.cfg.n_agents, dtype=bool)
        if d.ncon:
            bodies = m.geom_bodyid[d.contact.geom[:d.ncon]]
            agents = self.agent_of_body[bodies.ravel()]
            touched[agents[agents >= 0]] = True
        self.lateral.append(np.abs(lateral_velocity(world)))
        self.touched.append(touched)


@pytest.fixture(scope="module")
def e2e_runs() -> dict:
    out = {}
    for name in VEHICLES:
        # One physics step per control step, so the probe sees every physics step of the car.
        cfg = SimConfig(**{**{f: getattr(E2E, f) for f in ("arena_size", "n_agents", "n_swarms", "n_targets", "duration")},
                           "vehicle": name, "control_interval": 1})
        sim = Simulation(cfg, seed=0)
        probe = _Probe(sim)
        out[name] = (sim.run(on_step=probe), probe)
    return out


@pytest.mark.parametrize("name", VEHICLES)
def test_vehicle_finds_targets_end_to_end(e2e_runs, name):
    result, _ = e2e_runs[name]
    m = result.metrics
    min_found, max_error = TOLERANCE[name]
    errors = [float(np.min(np.linalg.norm(result.targets - [r["x"], r["y"]], axis=1))) for r in m.registrations]
    assert m.true_found >= min_found, (name, m)
    assert m.false_registers == 0, (name, m)
    assert errors and max(errors) < max_error, (name, errors)


@pytest.mark.parametrize("name", VEHICLES)
def test_adapter_never_exceeds_actuator_limits(e2e_runs, name):
    _, probe = e2e_runs[name]
    assert probe.worst_excess <= 1e-12, (name, probe.worst_excess)


def test_microcar_does_not_move_sideways(e2e_runs):
    _, probe = e2e_runs["microcar"]
    lateral = np.array(probe.lateral)            # (physics steps, cars)
    touched = np.array(probe.touched)
    recent = touched.copy()
    window = max(1, round(CONTACT_WINDOW / probe.sim.world.model.opt.timestep))
    for k in range(1, window + 1):
        recent[k:] |= touched[:-k]
    free = lateral[~recent]
    assert free.size > 0.95 * lateral.size       # cars are rarely in contact
    assert free.max() < LATERAL_BOUND, free.max()
    # Skids (collisions beyond the tyre's grip) are rare and brief.
    assert np.mean(lateral > LATERAL_BOUND) < 0.01


# ---------------------------------------------------------------------------------------------
# The car's physics and the adapters' laws.

def _scene(name: str) -> tuple[mujoco.MjModel, mujoco.MjData]:
    model = mujoco.MjModel.from_xml_path(str(VEHICLES_DIR / name / "scene.xml"))
    return model, mujoco.MjData(model)


def test_microcar_sideways_push_is_resisted_by_the_tyre():
    """A sideways force F on the car at rest: it creeps at F / k (a damper), a point mass would fly."""
    model, data = _scene("microcar")
    k = -model.actuator("tyre").biasprm[2]
    push = 2.0
    data.xfrc_applied[model.body("base").id, 1] = push   # world +y = the car's left at yaw 0
    for _ in range(100):                                  # 1 time unit
        mujoco.mj_step(model, data)
    assert data.qpos[1] == pytest.approx(push / k * 1.0, rel=0.05)
    assert data.qpos[1] < 0.05                            # a free unit mass would move 1.0
    assert abs(data.qpos[0]) < 1e-9


def test_microcar_turning_slip_is_the_tyre_law():
    """In a steady turn the lateral tyre force is the centripetal force: v_lat = m v w / k."""
    model, data = _scene("microcar")
    k = -model.actuator("tyre").biasprm[2]
    data.ctrl[model.actuator("left").id] = 0.9
    data.ctrl[model.actuator("right").id] = 1.0
    for _ in range(600):
        mujoco.mj_step(model, data)
    yaw, (vx, vy), w = data.qpos[2], data.qvel[:2], data.qvel[2]
    v, v_lat = np.cos(yaw) * vx + np.sin(yaw) * vy, -np.sin(yaw) * vx + np.cos(yaw) * vy
    assert abs(v_lat) == pytest.approx(1.0 * v * w / k, rel=0.05)
    assert abs(v_lat) < 0.025 * abs(v)


def _one_car():
    world = build_world(10.0, 1, "microcar")
    params = world.adapter_params()
    return world, DifferentialDriveAdapter(1, params), params


def test_microcar_nose_follows_the_commanded_acceleration():
    """Feedback linearisation: from rest, the sensor point moves as a unit mass pushed by a."""
    world, adapter, _ = _one_car()
    world.set_planar_state(np.array([[5.0, 5.0]]), np.zeros((1, 2)), np.array([0.3]))
    pos, vel, out = np.zeros((1, 2)), np.zeros((1, 2)), np.zeros((1, 2))
    a = np.array([[0.5, 0.3]])                            # 50 degrees off the car's heading
    start = world.read_positions(pos).copy()
    steps = 40
    for _ in range(steps):
        adapter(a, world.read_velocities(vel), world.read_yaw(), world.read_yaw_rate(), out)
        world.write_controls(out)
        world.step(5)
    t = steps * 0.05
    np.testing.assert_allclose(world.read_positions(pos) - start, 0.5 * a * t * t, rtol=0.02)
    np.testing.assert_allclose(world.read_velocities(vel), a * t, rtol=0.02)


def test_differential_adapter_saturates_both_wheels_together():
    _, _, params = _one_car()
    n = 500
    rng = np.random.default_rng(3)
    p = {**params, "ctrl_lo": np.repeat(params["ctrl_lo"], n, 0), "ctrl_hi": np.repeat(params["ctrl_hi"], n, 0),
         "force_lo": np.repeat(params["force_lo"], n, 0), "force_hi": np.repeat(params["force_hi"], n, 0)}
    adapter = DifferentialDriveAdapter(n, p)
    unlimited = DifferentialDriveAdapter(n, {**p, "ctrl_lo": np.full((n, 2), -np.inf), "ctrl_hi": np.full((n, 2), np.inf),
                                             "force_lo": np.full((n, 2), -np.inf), "force_hi": np.full((n, 2), np.inf)})
    force, vel = rng.normal(0, 10, (n, 2)), rng.normal(0, 2, (n, 2))
    yaw, rate = rng.uniform(-np.pi, np.pi, n), rng.normal(0, 5, n)
    out, raw = np.zeros((n, 2)), np.zeros((n, 2))
    adapter(force, vel, yaw, rate, out)
    unlimited(force, vel, yaw, rate, raw)
    assert np.all(out >= p["ctrl_lo"]) and np.all(out <= p["ctrl_hi"])
    scale = np.max(np.abs(out), axis=1) / np.max(np.abs(raw), axis=1)
    np.testing.assert_allclose(out, raw * np.minimum(scale, 1.0)[:, None], atol=1e-12)
    assert np.mean(scale < 1) > 0.5                         # most of these were saturated


def _hovercraft_adapter(n: int) -> tuple[HovercraftAdapter, dict, dict]:
    """The hovercraft model's adapter for n agents, its params and the limits repeated per agent."""
    params = build_world(10.0, 1, "hovercraft").adapter_params()
    rep = {k: np.repeat(params[k], n, 0) for k in ("ctrl_lo", "ctrl_hi", "force_lo", "force_hi")}
    return HovercraftAdapter(n, {**params, **rep}), params, rep


def test_hovercraft_adapter_keeps_thrust_direction_and_limits():
    n = 500
    adapter, params, rep = _hovercraft_adapter(n)
    rng = np.random.default_rng(4)
    force, vel = rng.normal(0, 10, (n, 2)), rng.normal(0, 2, (n, 2))
    yaw, rate = rng.uniform(-np.pi, np.pi, n), rng.normal(0, 5, n)
    out = np.zeros((n, 3))
    adapter(force, vel, yaw, rate, out)
    assert np.all(out >= rep["ctrl_lo"]) and np.all(out <= rep["ctrl_hi"])
    wanted = params["mass"] * force + params["damping"] * vel
    c, s = np.cos(yaw), np.sin(yaw)
    body = np.stack([c * wanted[:, 0] + s * wanted[:, 1], -s * wanted[:, 0] + c * wanted[:, 1]], axis=1)
    cross = body[:, 0] * out[:, 1] - body[:, 1] * out[:, 0]
    np.testing.assert_allclose(cross, 0.0, atol=1e-9)       # parallel to the wanted thrust
    assert np.all(np.sum(body * out[:, :2], axis=1) > 0)   # and the same way


def test_hovercraft_heading_loop_turns_the_short_way_to_the_velocity_and_holds_when_slow():
    """The yaw torque is I (kp e - kd w) + c_w w with e the heading error to the velocity's
    direction wrapped to [-pi, pi), 0 below the hold speed: computed here from the angles
    (a wrong wrap turns the long way round; a wrong sign steers away)."""
    n = 400
    adapter, _, rep = _hovercraft_adapter(n)
    rng = np.random.default_rng(5)
    yaw = rng.uniform(-np.pi, np.pi, n)
    course = yaw + rng.uniform(-3.1, 3.1, n)             # the velocity's direction, any error
    speed = np.where(np.arange(n) % 4 == 0, 0.5 * adapter.hold_speed, rng.uniform(0.5, 3.0, n))
    vel = speed[:, None] * np.stack([np.cos(course), np.sin(course)], axis=1)
    rate = rng.normal(0, 0.5, n)
    out = np.zeros((n, 3))
    adapter(np.zeros((n, 2)), vel, yaw, rate, out)
    err = np.where(speed > adapter.hold_speed, (course - yaw + np.pi) % (2 * np.pi) - np.pi, 0.0)
    tau = adapter.inertia * (adapter.kp * err - adapter.kd * rate) + adapter.yaw_damping * rate
    tau = np.clip(tau, rep["ctrl_lo"][:, 2], rep["ctrl_hi"][:, 2])
    np.testing.assert_allclose(out[:, 2], tau, rtol=1e-12, atol=1e-12 * np.abs(tau).max())


@pytest.mark.parametrize("name, has_heading", [("microcar", True), ("point_mass", False)])
def test_recording_shows_headings_of_vehicles_that_have_one(tmp_path, name, has_heading):
    rerun = Path(sys.executable).parent / "rerun"
    if not rerun.exists():
        pytest.skip("no rerun CLI in this environment")
    from swarmsim.ui.live import run_with_recording

    rrd = tmp_path / f"{name}.rrd"
    cfg = SimConfig(arena_size=10.0, n_agents=8, n_swarms=1, n_targets=3, duration=1.0, vehicle=name)
    run_with_recording(cfg, 0, rrd)
    stats = subprocess.run([str(rerun), "rrd", "stats", str(rrd)], capture_output=True, text=True, timeout=120)
    assert stats.returncode == 0, stats.stderr
    assert ("/agents/heading" in stats.stdout) == has_heading


# ---------------------------------------------------------------------------------------------
# A user's vehicle by path.

def test_user_vehicle_by_path_runs(tmp_path):
    path = tmp_path / "my_car.xml"
    shutil.copy(VEHICLES_DIR / "microcar" / "microcar.xml", path)
    vehicle = Vehicle.load(str(path))
    assert vehicle.path == path and vehicle.adapter == "differential" and vehicle.has_yaw
    cfg = SimConfig(arena_size=10.0, n_agents=8, n_swarms=1, n_targets=3, duration=3.0, vehicle=str(path))
    result = Simulation(cfg, seed=0).run()
    assert result.sim_time == pytest.approx(3.0)
    assert np.all(np.isfinite(result.final_positions))


@pytest.mark.parametrize("name, element, pattern", [
    ("microcar", "site 'sensor'", r'<site name="sensor"[^>]*/>'),
    ("microcar", "actuator 'right'", r'<motor name="right"[^>]*/>'),
    ("hovercraft", "actuator 'turn'", r'<motor name="turn"[^>]*/>'),
    ("microcar", "hinge joint 'yaw'", r'<joint name="yaw"[^>]*/>'),
])
def test_user_vehicle_missing_an_element_is_refused(tmp_path, name, element, pattern):
    import re

    text = (VEHICLES_DIR / name / f"{name}.xml").read_text()
    broken, n = re.subn(pattern, "", text)
    assert n == 1
    path = tmp_path / f"my_{name}.xml"
    path.write_text(broken)
    with pytest.raises(VehicleError) as info:
        Vehicle.load(str(path))
    message = str(info.value)
    assert str(path) in message and element in message and "does not meet the vehicle contract" in message
    assert "\n" not in message
    cli = subprocess.run([sys.executable, "-m", "swarmsim.run", "--vehicle", str(path), "--no-rrd"], cwd=REPO,
                         capture_output=True, text=True, timeout=120)
    assert cli.returncode == 2
    lines = cli.stderr.strip().splitlines()
    assert len(lines) == 1 and "argument --vehicle" in lines[0] and element in lines[0] and str(path) in lines[0]
    assert cli.stdout == ""


@pytest.mark.parametrize("old, new, says", [
    ('damping="0"', 'damping="nan"', "MuJoCo warns: XML contains a 'NaN'"),   # parsed, only warned about
    ('damping="0"', 'damping="inf"', "dof_damping is not finite"),            # parsed without a warning
    ('<motor name="fy" joint="y" class="point_mass"/>',                        # attached, silently dropped
     '<motor name="fy" joint="y" class="point_mass"/><motor name="spare" joint="nojoint"/>',
     "unknown transmission target 'nojoint'"),
    # Found by the second QA pass: each of these ran with exit 0 (or failed mid-run) before.
    ('damping="0"', 'damping="-5"', "dof_damping -5 is negative"),
    ('armature="0"', 'armature="-1"', "MuJoCo warns when compiling it: Inertia matrix is too close to singular"),
    ('limited="false"', 'limited="true" range="0 0.001"', "slide joint 'x' has a range [0.0, 0.001]"),
    ('size="0.1" mass="1"', 'size="3" mass="1"', "its colliding geoms reach 3 from its base (margins included); allowed: at most 0.5"),
    ('gear="1"', 'gear="0"', "must be force motors of gear 1 (got [0.0, 0.0])"),
    ('gear="1"', 'gear="-1"', "must be force motors of gear 1 (got [-1.0, -1.0])"),
    ('<motor name="fx" joint="x"', '<motor name="fx" joint="y"',                 # the drive test's
     "does not follow the controller's force: driven toward a point 3 ahead for 8 time units"),
    # Found by the re-check of those fixes: each of these loaded and ran.
    ('gear="1"', 'gear="2"', "must be force motors of gear 1 (got [2.0, 2.0]); allowed: gear=\"1\""),
    ('<joint name="x" axis="1 0 0"/>', '<joint name="x" axis="0 0 1"/>', "slide joint 'x' moves along [0.0, 0.0, 1.0]"),
    ('<joint name="x" axis="1 0 0"/>', '<joint name="x" axis="1 0 0" stiffness="0.5"/>', "has stiffness 0.5"),
    ('<geom name="hull"/>', '<geom name="hull" margin="0.8"/>', "reach 0.9 from its base (margins included)"),
])
def test_a_vehicle_with_a_bad_value_is_refused_before_any_step(tmp_path, old, new, says):
    text = (VEHICLES_DIR / "point_mass" / "point_mass.xml").read_text()
    assert old in text
    path = tmp_path / "bad.xml"
    path.write_text(text.replace(old, new))
    with pytest.raises(VehicleError, match=re.escape(says)):
        Vehicle.load(str(path))
    proc = subprocess.run([sys.executable, "-m", "swarmsim.run", "--vehicle", str(path), "--no-rrd"],
                          cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and proc.stdout == ""
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "argument --vehicle" in lines[0] and says in lines[0]
    assert sorted(f.name for f in tmp_path.iterdir()) == ["bad.xml"]  # no MUJOCO_LOG.TXT, no results/


def test_a_car_its_adapter_cannot_drive_fails_at_load_with_one_line(tmp_path):
    """The feedback linearisation needs the sensor ahead of the axle: caught by the loader."""
    for f in (VEHICLES_DIR / "microcar").iterdir():
        shutil.copy(f, tmp_path / f.name)
    xml = tmp_path / "microcar.xml"
    text = xml.read_text()
    assert '<site name="sensor" pos="0.2 0 0.02"' in text
    xml.write_text(text.replace('<site name="sensor" pos="0.2 0 0.02"', '<site name="sensor" pos="-0.2 0 0.02"'))
    with pytest.raises(VehicleError, match="ahead of the axle"):
        Vehicle.load(str(xml))
    proc = subprocess.run([sys.executable, "-m", "swarmsim.run", "--vehicle", str(xml), "--no-rrd"],
                          cwd=REPO, capture_output=True, text=True)
    assert proc.returncode == 2
    assert len(proc.stderr.strip().splitlines()) == 1 and "--vehicle" in proc.stderr
    assert "Traceback" not in proc.stderr

"""Model files: Menagerie's check (every scene compiles and steps cleanly) and the vehicle contract.

Every ``scene.xml`` under models/ must compile and step 1 s of random controls with no
MuJoCo warning; every vehicle under models/vehicles/ must load through ``Vehicle.load``;
a vehicle file that breaks the contract must fail with a VehicleError that names the file
and what is missing.
"""

from __future__ import annotations

import re
import uuid
from pathlib import Path

import mujoco
import numpy as np
import pytest

from swarmsim.world.assembly import MODELS_DIR, VEHICLES_DIR, Vehicle, VehicleError, build_world, builtin_vehicles
from model_checks import step_random_controls, warning_counts

SCENES = sorted(MODELS_DIR.rglob("scene.xml"))
VEHICLE_DIRS = sorted(p for p in VEHICLES_DIR.iterdir() if p.is_dir())


def _assert_no_warnings(data: mujoco.MjData, what: str) -> None:
    counts = warning_counts(data)
    assert len(counts) == len(data.warning) == int(mujoco.mjtWarning.mjNWARNING)
    assert not any(counts.values()), f"{what}: MuJoCo warnings {counts}"


def test_there_are_scenes_and_vehicles():
    assert SCENES, "no scene.xml under models/"
    assert VEHICLE_DIRS and "point_mass" in builtin_vehicles()


@pytest.mark.parametrize("scene", SCENES, ids=lambda p: str(p.relative_to(MODELS_DIR)))
def test_scene_compiles_and_steps_without_warnings(scene: Path):
    model = mujoco.MjModel.from_xml_path(str(scene))
    data = mujoco.MjData(model)
    assert model.nu > 0, f"{scene}: nothing to drive"
    step_random_controls(model, data, 1.0, seed=0)
    _assert_no_warnings(data, str(scene))
    assert np.all(np.isfinite(data.qpos)) and np.all(np.isfinite(data.qvel))


def test_built_world_steps_without_warnings():
    """The arena with agents attached (what a simulation compiles) is as clean as the scenes."""
    world = build_world(5.0, 8, "point_mass", timestep=0.01)
    rng = np.random.default_rng(1)
    world.set_planar_state(rng.uniform(1.0, 4.0, (8, 2)), np.zeros((8, 2)))
    step_random_controls(world.model, world.data, 1.0, seed=1)
    _assert_no_warnings(world.data, "build_world(5, 8)")


@pytest.mark.parametrize("vehicle_dir", VEHICLE_DIRS, ids=lambda p: p.name)
def test_vehicle_meets_contract(vehicle_dir: Path):
    name = vehicle_dir.name
    assert (vehicle_dir / f"{name}.xml").is_file(), f"{vehicle_dir}: no {name}.xml"
    assert (vehicle_dir / "scene.xml").is_file(), f"{vehicle_dir}: no scene.xml to view it in"
    vehicle = Vehicle.load(name)
    assert vehicle.path == vehicle_dir / f"{name}.xml"
    assert vehicle.adapter and vehicle.actuators
    # The same file loads by path (how a user's own vehicle is given).
    assert Vehicle.load(str(vehicle.path)).adapter == vehicle.adapter
    spec = vehicle.spec()
    base = spec.body("base")
    assert base.parent.name == "world", "base must be a direct child of the worldbody"
    assert np.allclose(base.pos[:2], 0.0), "base must have no x/y offset (qpos of x, y = world position)"
    assert spec.find_default(name) is not None, f"{name}: no default class named after the model"
    # Attached by build_world, its slide joints read the world position of the sensor site.
    world = build_world(10.0, 2, name, timestep=0.01)
    target = np.array([[2.0, 3.0], [7.5, 4.25]])
    world.set_planar_state(target, np.zeros((2, 2)))
    pos = np.zeros((2, 2))
    np.testing.assert_allclose(world.read_positions(pos), target, atol=1e-12)


def _point_mass_text() -> str:
    return (VEHICLES_DIR / "point_mass" / "point_mass.xml").read_text()


def _write_variant(tmp_path: Path, original: Path, text: str) -> Path:
    """A modified copy: next to the original when it includes or references files, else in tmp_path."""
    if "<include" in text or re.search(r'\bfile="', text):
        return original.with_name(f".test_{uuid.uuid4().hex}.xml")  # caller deletes it
    return tmp_path / f"broken_{original.stem}.xml"


@pytest.mark.parametrize("vehicle_dir", VEHICLE_DIRS, ids=lambda p: p.name)
def test_vehicle_without_sensor_site_is_rejected(tmp_path: Path, vehicle_dir: Path):
    original = vehicle_dir / f"{vehicle_dir.name}.xml"
    text = original.read_text()
    broken, n = re.subn(r'<site\b[^>]*\bname="sensor"[^>]*/>', "", text)
    assert n == 1, f"{original}: expected one self-closing <site name=\"sensor\"/>"
    path = _write_variant(tmp_path, original, broken)
    try:
        path.write_text(broken)
        with pytest.raises(VehicleError) as info:
            Vehicle.load(str(path))
    finally:
        if path.parent != tmp_path:
            path.unlink(missing_ok=True)
    message = str(info.value)
    assert str(path) in message
    assert "site 'sensor'" in message
    assert "\n" not in message


@pytest.mark.parametrize("edit, expected", [
    (lambda t: t.replace('<text name="swarmsim_adapter" data="holonomic"/>', ""), "custom text 'swarmsim_adapter'"),
    (lambda t: t.replace('data="holonomic"', 'data="tank"'), "unknown adapter 'tank'"),
    (lambda t: re.sub(r'<motor name="fy"[^>]*/>', "", t), "actuator 'fy'"),
    (lambda t: t.replace('<joint name="y" axis="0 1 0"/>', '<joint name="y" type="hinge" axis="0 0 1"/>'),
     "slide joint 'y'"),
    (lambda t: t.replace('name="base"', 'name="chassis"'), "body 'base'"),
    (lambda t: re.sub(r'(<site\b[^>]*name="sensor"[^>]*/>)', r'<body name="mast">\1</body>', t),
     "site 'sensor' on body 'base' (it is on 'mast')"),
    (lambda t: t.replace("</mujoco>", ""), "cannot be parsed"),
])
def test_point_mass_contract_violations(tmp_path: Path, edit, expected):
    text = _point_mass_text()
    broken = edit(text)
    assert broken != text
    path = tmp_path / "my_vehicle.xml"
    path.write_text(broken)
    with pytest.raises(VehicleError) as info:
        Vehicle.load(str(path))
    message = str(info.value)
    assert str(path) in message and expected in message, message
    assert "\n" not in message


def test_unknown_vehicle_names():
    with pytest.raises(VehicleError, match="unknown vehicle 'nosuchcar'.*point_mass"):
        Vehicle.load("nosuchcar")
    with pytest.raises(VehicleError, match="does not exist"):
        Vehicle.load("path/to/missing.xml")

"""Model assembly with MjSpec: one arena, N vehicles attached from a vehicle spec.

``Arena`` rescales ``models/arena.xml`` to any side L; ``Vehicle`` loads a vehicle file
and checks it against the vehicle contract (``models/vehicles/README.md``); ``build_world``
attaches a fresh copy of the vehicle spec once per agent with the prefix ``agent{i}/``.
``World`` then holds the compiled model, its data and preallocated index arrays so the
step loop reads state and writes controls without model look-ups.
"""

from __future__ import annotations

import contextlib
import copy
import math
import threading
import warnings as py_warnings
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import mujoco
import numpy as np
from numba import njit

MODELS_DIR = Path(__file__).resolve().parents[2] / "models"
VEHICLES_DIR = MODELS_DIR / "vehicles"
ARENA_FILE = MODELS_DIR / "arena.xml"

#: What every vehicle file must provide (see models/vehicles/README.md).
CONTRACT_BODY = "base"
CONTRACT_SITE = "sensor"
CONTRACT_JOINTS = ("x", "y")
ADAPTER_TEXT = "swarmsim_adapter"
#: Actuators each adapter class drives, in the order its controls are written.
ADAPTER_ACTUATORS = {
    "holonomic": ("fx", "fy"),
    "differential": ("left", "right"),
    "hovercraft": ("surge", "sway", "turn"),
    "discrete_steering": ("drive", "steer"),  # issue 16: the generation-1 testbed car
}
#: Adapters that steer a heading: their vehicles must have the hinge `yaw`.
ADAPTER_NEEDS_YAW = frozenset({"differential", "hovercraft", "discrete_steering"})
#: Optional one-line description of a vehicle (``--list-vehicles``); the model name otherwise.
DESCRIPTION_TEXT = "swarmsim_description"
#: How far a vehicle's colliding geoms may reach from its base's joint origin (the built-in
#: vehicles reach 0.10-0.18): a swarm starts as a cluster of random points, about the paper's
#: repulsion length l_r = 0.5 apart, and a larger body overlaps its swarm-mates there, which
#: the contacts resolve by flinging agents through the walls.
MAX_REACH = 0.5
#: The drive test: from rest at the centre of an empty 10 x 10 arena, a force of the control
#: law's kind (a spring toward a point DRIVE_DISTANCE away, critically damped at the halt
#: brake's gain 4: 4 (goal - x) - 4 v) through the vehicle's own adapter, for DRIVE_TIME time
#: units, must bring it to within half that distance, for a point ahead, behind and to either
#: side (a one-speed car stops within about 1 of it: its throttle is on while the asked-for
#: speed is at least half its own).
DRIVE_DISTANCE, DRIVE_TIME = 3.0, 8.0


class WorldIndex(NamedTuple):
    """Where each agent's planar state and controls live in MjData (what the compiled loop reads)."""

    qpos_x: np.ndarray      # (N,) qpos address of joint x
    qpos_y: np.ndarray
    qvel_x: np.ndarray      # (N,) dof address of joint x
    qvel_y: np.ndarray
    yaw_qpos: np.ndarray    # (N,) qpos address of the hinge yaw, -1 without one
    yaw_dof: np.ndarray     # (N,) its dof address, -1 without one
    offset: np.ndarray      # (N, 2) the sensor site's planar offset on the root body
    actuators: np.ndarray   # (N, k) actuator ids, in the adapter's order
    ctrl_lo: np.ndarray     # (N, k) ctrlrange (-inf/inf where not limited)
    ctrl_hi: np.ndarray


@njit(cache=True)
def read_planar_state(qpos, qvel, index, positions, velocities, yaw, yaw_rate):
    """Sensor-site positions and velocities (N, 2), headings and yaw rates (N,) from MjData's qpos, qvel.

    The site sits on the root body at a fixed planar offset o: position root (x, y) + R(yaw) o,
    velocity root (vx, vy) + w x R(yaw) o (w the yaw rate), so that the positions and
    velocities the controller is given belong to the same point. Vehicles without a yaw
    hinge have yaw and yaw rate 0. It reads qpos, not site_xpos: after mj_step, site_xpos
    still holds the kinematics of the state before the step, while qpos and qvel are current.
    """
    for i in range(positions.shape[0]):
        x = qpos[index.qpos_x[i]]
        y = qpos[index.qpos_y[i]]
        vx = qvel[index.qvel_x[i]]
        vy = qvel[index.qvel_y[i]]
        heading = 0.0
        w = 0.0
        if index.yaw_qpos[i] >= 0:
            heading = qpos[index.yaw_qpos[i]]
            w = qvel[index.yaw_dof[i]]
        ox = index.offset[i, 0]
        oy = index.offset[i, 1]
        if ox != 0.0 or oy != 0.0:
            c = math.cos(heading)
            s = math.sin(heading)
            rx = c * ox - s * oy
            ry = s * ox + c * oy
            x += rx
            y += ry
            vx -= w * ry
            vy += w * rx
        positions[i, 0] = x
        positions[i, 1] = y
        velocities[i, 0] = vx
        velocities[i, 1] = vy
        yaw[i] = heading
        yaw_rate[i] = w


@njit(cache=True)
def write_controls(ctrl, index, controls):
    """Actuator controls (N, k) into MjData's ctrl, clipped to each actuator's ctrlrange."""
    for i in range(controls.shape[0]):
        for j in range(controls.shape[1]):
            ctrl[index.actuators[i, j]] = min(max(controls[i, j], index.ctrl_lo[i, j]), index.ctrl_hi[i, j])


def _file_key(path: Path) -> tuple:
    """A file's identity and version: a vehicle edited on disk is parsed and checked again."""
    stat = path.stat()
    return (str(path.resolve()), stat.st_mtime_ns, stat.st_size)


_LOADED: dict[tuple, "Vehicle"] = {}
_PARSED: dict[tuple, mujoco.MjSpec] = {}
#: Trials may be built on several threads of one process (swarmsim.loop.batch, a threaded Dask
#: worker): the parsed spec they all copy is parsed, and copied, by one at a time.
_PARSED_LOCK = threading.Lock()


def _parsed_spec_copy(path: Path) -> mujoco.MjSpec:
    key = _file_key(path)
    with _PARSED_LOCK:
        if key not in _PARSED:
            _PARSED[key] = mujoco.MjSpec.from_file(str(path))
        return _PARSED[key].copy()


class VehicleError(ValueError):
    """A vehicle file that does not meet the vehicle contract."""


def _one_line(exc: Exception | str) -> str:
    """MuJoCo's messages span lines: the whole of one, on one line."""
    text = "; ".join(" ".join(line.split()) for line in str(exc).splitlines() if line.strip())
    return text.replace(":;", ":") or type(exc).__name__


#: MuJoCo's warning handler is one global: a vehicle is parsed under it by one thread at a time.
_WARNING_LOCK = threading.Lock()


@contextlib.contextmanager
def _mujoco_warnings():
    """MuJoCo's warnings while the block runs, collected instead of printed (its default handler
    also appends them to MUJOCO_LOG.TXT in the working folder)."""
    caught: list[str] = []
    with _WARNING_LOCK, py_warnings.catch_warnings(record=True) as raised:
        # The compiler and mj_step report through Python's warnings instead (a singular inertia).
        py_warnings.simplefilter("always")
        previous = mujoco.get_mju_user_warning()
        mujoco.set_mju_user_warning(caught.append)
        try:
            yield caught
        finally:
            mujoco.set_mju_user_warning(previous)
            caught.extend(str(w.message) for w in raised)


def builtin_vehicles() -> dict[str, Path]:
    """Built-in vehicles: every models/vehicles/<name>/<name>.xml."""
    return {p.name: p / f"{p.name}.xml" for p in sorted(VEHICLES_DIR.iterdir()) if (p / f"{p.name}.xml").is_file()}


def resolve_vehicle(name_or_path: str) -> Path:
    """A built-in vehicle name or a path to a user's vehicle file."""
    builtins = builtin_vehicles()
    if name_or_path in builtins:
        return builtins[name_or_path]
    path = Path(name_or_path)
    allowed = f"allowed: {', '.join(builtins)} or a path to a vehicle .xml file"
    shown = name_or_path if len(name_or_path) <= 120 else f"{name_or_path[:100]}... ({len(name_or_path)} characters)"
    try:
        if path.is_dir():
            raise VehicleError(f"vehicle path {shown} is a directory, not a vehicle file; {allowed}")
        if path.suffix == ".xml":
            if not path.exists():
                raise VehicleError(f"vehicle file {shown} does not exist; {allowed}")
            if not path.is_file():
                raise VehicleError(f"vehicle path {shown} is not a regular file; {allowed}")
            return path
    except OSError as exc:  # a name too long for the file system, say
        raise VehicleError(f"vehicle path {shown} cannot be used ({exc.strerror or type(exc).__name__}); "
                           f"{allowed}") from None
    raise VehicleError(f"unknown vehicle {shown!r}; {allowed}")


@dataclass(frozen=True)
class Vehicle:
    """A vehicle model that meets the contract; ``spec()`` gives a fresh MjSpec to attach."""

    path: Path
    adapter: str
    actuators: tuple[str, ...]
    has_yaw: bool
    description: str

    @classmethod
    def load(cls, name_or_path: str) -> "Vehicle":
        """The vehicle of a built-in name or a file, checked against the contract (once per file
        version and process: sweeps load the same vehicle for every trial)."""
        path = resolve_vehicle(name_or_path)
        key = _file_key(path)
        if key not in _LOADED:
            _LOADED[key] = cls._load(path)
        return _LOADED[key]

    @classmethod
    def _load(cls, path: Path) -> "Vehicle":
        allowed = "allowed: a MuJoCo XML vehicle file meeting models/vehicles/README.md"
        with _mujoco_warnings() as warnings:
            try:
                spec = mujoco.MjSpec.from_file(str(path))
            except Exception as exc:  # MuJoCo's parser errors are multi-line: keep them whole, on one line
                raise VehicleError(f"vehicle file {path} cannot be parsed as MJCF ({_one_line(exc)}); {allowed}") from None
        if warnings:  # e.g. a NaN in an attribute, which MuJoCo parses and only warns about
            raise VehicleError(f"vehicle file {path}: MuJoCo warns: {_one_line(warnings[0])}; {allowed}")
        missing = []
        if spec.body(CONTRACT_BODY) is None:
            missing.append(f"body '{CONTRACT_BODY}'")
        site = spec.site(CONTRACT_SITE)
        if site is None:
            missing.append(f"site '{CONTRACT_SITE}'")
        elif site.parent.name != CONTRACT_BODY:
            missing.append(f"site '{CONTRACT_SITE}' on body '{CONTRACT_BODY}' (it is on '{site.parent.name}')")
        for j in CONTRACT_JOINTS:
            joint = spec.joint(j)
            if joint is None or joint.type != mujoco.mjtJoint.mjJNT_SLIDE:
                missing.append(f"slide joint '{j}'")
        adapter_text = next((t for t in spec.texts if t.name == ADAPTER_TEXT), None)
        if adapter_text is None:
            missing.append(f"custom text '{ADAPTER_TEXT}' naming the adapter ({', '.join(ADAPTER_ACTUATORS)})")
            adapter = ""
        else:
            adapter = adapter_text.data
            if adapter not in ADAPTER_ACTUATORS:
                raise VehicleError(f"vehicle file {path}: unknown adapter {adapter!r}; allowed: {', '.join(ADAPTER_ACTUATORS)}")
            for act in ADAPTER_ACTUATORS[adapter]:
                if spec.actuator(act) is None:
                    missing.append(f"actuator '{act}'")
            yaw_joint = spec.joint("yaw")
            if adapter in ADAPTER_NEEDS_YAW and (yaw_joint is None or yaw_joint.type != mujoco.mjtJoint.mjJNT_HINGE):
                missing.append("hinge joint 'yaw'")
        if missing:
            raise VehicleError(f"vehicle file {path} does not meet the vehicle contract: missing {', '.join(missing)}")
        with _mujoco_warnings() as warnings:
            try:  # alone, as its own scene would: a copy, or an attached one, drops an actuator on a missing joint
                alone = spec.compile()
            except Exception as exc:
                raise VehicleError(f"vehicle file {path} does not compile ({_one_line(exc)}); {allowed}") from None
        if warnings:  # e.g. a negative armature: an inertia MuJoCo cannot factor
            raise VehicleError(f"vehicle file {path}: MuJoCo warns when compiling it: {_one_line(warnings[0])}; {allowed}")
        _check_physics(path, alone)
        yaw = spec.joint("yaw")
        description = next((t.data for t in spec.texts if t.name == DESCRIPTION_TEXT), spec.modelname)
        vehicle = cls(path=path, adapter=adapter, actuators=ADAPTER_ACTUATORS[adapter],
                      has_yaw=yaw is not None and yaw.type == mujoco.mjtJoint.mjJNT_HINGE,
                      description=description)
        vehicle._check_compiles_with_adapter()
        return vehicle

    def _check_compiles_with_adapter(self) -> None:
        """Compile a one-agent world and build the adapter from it, so a vehicle whose geometry
        its adapter cannot drive (e.g. a car's sensor behind the axle) fails here, with the
        loader's one-line error, and not when a run starts."""
        from controllers.adapters import ADAPTERS

        with _mujoco_warnings() as warnings:
            try:
                world = build_world(10.0, 1, self, timestep=0.025)
                adapter = ADAPTERS[self.adapter](1, world.adapter_params())
            except Exception as exc:  # MuJoCo's compiler errors and the adapters' ValueErrors alike
                raise VehicleError(f"vehicle file {self.path}: {_one_line(exc)}") from None
            model = world.model
            for name in sorted(dir(model)):
                value = getattr(model, name, None) if not name.startswith("_") else None
                if isinstance(value, np.ndarray) and value.dtype.kind == "f" and not np.isfinite(value).all():
                    raise VehicleError(f"vehicle file {self.path}: the compiled model's {name} is not finite; "
                                       "allowed: finite numbers in every attribute")
            self._check_drives(world, adapter)
        if warnings:
            raise VehicleError(f"vehicle file {self.path}: MuJoCo warns while it drives: {_one_line(warnings[0])}; "
                               "allowed: a vehicle that steps without warnings")

    def _check_drives(self, world: "World", adapter) -> None:
        """The drive test (:data:`DRIVE_TIME`): a vehicle the control law cannot steer (a motor of
        gear 0 or of the wrong sign, joints along the wrong axes or with a range, a body the
        floor holds) is refused here, not found out by a run that goes nowhere."""
        centre = np.array([[5.0, 5.0]])
        pos, vel, controls = np.zeros((1, 2)), np.zeros((1, 2)), np.zeros((1, world.n_controls))
        steps = round(DRIVE_TIME / 0.05)
        for name, direction in (("ahead", (1.0, 0.0)), ("to its left", (0.0, 1.0)), ("behind", (-1.0, 0.0)),
                                ("to its right", (0.0, -1.0))):
            goal = centre + DRIVE_DISTANCE * np.array([direction])
            world.set_planar_state(centre, np.zeros((1, 2)), np.zeros(1))
            for _ in range(steps):
                world.read_state(pos, vel)
                adapter(4.0 * (goal - pos) - 4.0 * vel, vel, world.yaw, world.yaw_rate, controls)
                world.write_controls(controls)
                world.step(2)
            world.read_state(pos, vel)
            left = float(np.hypot(*(goal - pos)[0]))
            if not left < 0.5 * DRIVE_DISTANCE:
                raise VehicleError(
                    f"vehicle file {self.path} does not follow the controller's force: driven toward a point "
                    f"{DRIVE_DISTANCE:g} {name} for {DRIVE_TIME:g} time units, it ends {left:.3g} from it; allowed: "
                    f"a vehicle its adapter moves where the force points (check each actuator's gear sign, the "
                    f"joints' axes and ranges, models/vehicles/README.md)")

    def spec(self) -> mujoco.MjSpec:
        """A fresh spec of the vehicle: a copy of the file parsed once (20x cheaper than parsing)."""
        return _parsed_spec_copy(self.path)


def _check_physics(path: Path, model: mujoco.MjModel) -> None:
    """A vehicle compiled alone: passive dof parameters a physical body has, planar joints
    along world X and Y without a range or a spring (the arena's walls bound them), and a body
    within :data:`MAX_REACH`, margins included."""
    for name in ("dof_damping", "dof_armature", "dof_frictionloss", "jnt_stiffness"):
        values = getattr(model, name)
        if np.any(values < 0):
            raise VehicleError(f"vehicle file {path}: {name} {float(values.min()):g} is negative; allowed: >= 0 "
                               f"(a negative one feeds energy in, and the run blows up)")
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    for joint, axis in zip(CONTRACT_JOINTS, ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0))):
        jid = model.joint(joint).id
        if model.jnt_limited[jid]:
            raise VehicleError(f"vehicle file {path}: slide joint '{joint}' has a range "
                               f"{model.jnt_range[jid].tolist()}; allowed: an unlimited joint "
                               f"(limited=\"false\"): the arena's walls bound the plane")
        if model.jnt_stiffness[jid] != 0:
            raise VehicleError(f"vehicle file {path}: slide joint '{joint}' has stiffness {model.jnt_stiffness[jid]:g}, "
                               f"a spring to the world origin; allowed: 0")
        if not np.allclose(data.xaxis[jid], axis, atol=1e-9):
            raise VehicleError(f"vehicle file {path}: slide joint '{joint}' moves along {data.xaxis[jid].round(6).tolist()} "
                               f"in the world; allowed: world {'XY'[CONTRACT_JOINTS.index(joint)]} {list(axis)} (its qpos "
                               f"is the vehicle's world position)")
    base = model.body(CONTRACT_BODY).id
    origin = data.xpos[base][:2]
    reach = 0.0
    for g in range(model.ngeom):
        if model.geom_bodyid[g] != 0 and (model.geom_contype[g] or model.geom_conaffinity[g]):
            # A contact starts at the geom's margin, beyond its bounding sphere.
            reach = max(reach, float(np.hypot(*(data.geom_xpos[g][:2] - origin))) + float(model.geom_rbound[g])
                        + float(model.geom_margin[g]))
    if reach > MAX_REACH:
        raise VehicleError(f"vehicle file {path}: its colliding geoms reach {reach:.3g} from its base (margins "
                           f"included); allowed: at most {MAX_REACH:g} (swarm-mates start about 0.5 apart)")


class Arena:
    """The floor over [0, L]^2 and four walls just outside it, from models/arena.xml."""

    WALLS = ("wall_south", "wall_north", "wall_west", "wall_east")

    def __init__(self, size: float, timestep: float):
        self.size = float(size)
        self.spec = mujoco.MjSpec.from_file(str(ARENA_FILE))
        self.spec.option.timestep = timestep
        self._scale_to(self.size)

    def _scale_to(self, L: float) -> None:
        """Rescale the unit arena: positions and in-plane half-sizes scale, thickness stays."""
        spec = self.spec
        floor = spec.geom("floor")
        floor.pos = [L / 2, L / 2, 0.0]
        floor.size = [L / 2, L / 2, floor.size[2]]
        t = spec.geom("wall_south").size[1]  # half-thickness
        half_long = L / 2 + 2 * t
        for name in self.WALLS:
            body, geom = spec.body(name), spec.geom(name)
            if name in ("wall_south", "wall_north"):
                body.pos = [L / 2, -t if name == "wall_south" else L + t, body.pos[2]]
                geom.size = [half_long, t, geom.size[2]]
            else:
                body.pos = [-t if name == "wall_west" else L + t, L / 2, body.pos[2]]
                geom.size = [t, L / 2, geom.size[2]]
        spec.stat.center = [L / 2, L / 2, 0.0]
        spec.stat.extent = L

    @property
    def wall_thickness(self) -> float:
        return 2 * self.spec.geom("wall_south").size[1]


class World:
    """A compiled world of N agents with preallocated state views (MjData -> plain arrays)."""

    def __init__(self, model: mujoco.MjModel, vehicle: Vehicle, n_agents: int, arena_size: float, wall_thickness: float):
        self.model = model
        self.data = mujoco.MjData(model)
        self.vehicle = vehicle
        self.n_agents = n_agents
        self.arena_size = arena_size
        self.wall_thickness = wall_thickness
        jid = lambda name: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
        aid = lambda name: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, name)
        x_j = np.array([jid(f"agent{i}/x") for i in range(n_agents)])
        y_j = np.array([jid(f"agent{i}/y") for i in range(n_agents)])
        self.qpos_xy = np.stack([model.jnt_qposadr[x_j], model.jnt_qposadr[y_j]], axis=1)
        self.qvel_xy = np.stack([model.jnt_dofadr[x_j], model.jnt_dofadr[y_j]], axis=1).ravel()
        self.yaw_qpos = None
        if vehicle.has_yaw:
            yaw_j = np.array([jid(f"agent{i}/yaw") for i in range(n_agents)])
            self.yaw_qpos = model.jnt_qposadr[yaw_j]
            self.yaw_dof = model.jnt_dofadr[yaw_j]
        self.site_ids = np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, f"agent{i}/{CONTRACT_SITE}")
                                  for i in range(n_agents)])
        self.actuator_ids = np.array([[aid(f"agent{i}/{a}") for a in vehicle.actuators] for i in range(n_agents)])
        self.ctrl_lo = model.actuator_ctrlrange[self.actuator_ids, 0]
        self.ctrl_hi = model.actuator_ctrlrange[self.actuator_ids, 1]
        limited = model.actuator_ctrllimited[self.actuator_ids].astype(bool)
        self.ctrl_lo = np.where(limited, self.ctrl_lo, -np.inf)
        self.ctrl_hi = np.where(limited, self.ctrl_hi, np.inf)
        self.sensor_offset = model.site_pos[self.site_ids, :2].copy()
        no_yaw = np.full(n_agents, -1, dtype=np.int64)
        self.index = WorldIndex(
            qpos_x=self.qpos_xy[:, 0].astype(np.int64), qpos_y=self.qpos_xy[:, 1].astype(np.int64),
            qvel_x=self.qvel_xy[0::2].astype(np.int64), qvel_y=self.qvel_xy[1::2].astype(np.int64),
            yaw_qpos=no_yaw if self.yaw_qpos is None else self.yaw_qpos.astype(np.int64),
            yaw_dof=no_yaw if self.yaw_qpos is None else self.yaw_dof.astype(np.int64),
            offset=np.ascontiguousarray(self.sensor_offset), actuators=self.actuator_ids.astype(np.int64),
            ctrl_lo=np.ascontiguousarray(self.ctrl_lo, dtype=float), ctrl_hi=np.ascontiguousarray(self.ctrl_hi, dtype=float))
        self.yaw = np.zeros(n_agents)
        self.yaw_rate = np.zeros(n_agents)
        self._velocities = np.zeros((n_agents, 2))
        self._positions = np.zeros((n_agents, 2))

    @property
    def n_controls(self) -> int:
        return self.actuator_ids.shape[1]

    def set_planar_state(self, positions: np.ndarray, velocities: np.ndarray, yaw: np.ndarray | None = None) -> None:
        """Initial state (only at reset: the controller never writes MjData state).

        ``positions`` are sensor-site positions, as :meth:`read_positions` returns them: the
        root body is placed at the position less the site's planar offset rotated by ``yaw``
        (at rest in yaw, so the site's velocity is the root body's).
        """
        mujoco.mj_resetData(self.model, self.data)
        base = np.array(positions, dtype=float)
        if np.any(self.sensor_offset):
            heading = np.zeros(self.n_agents) if yaw is None or self.yaw_qpos is None else np.asarray(yaw, dtype=float)
            c, s = np.cos(heading), np.sin(heading)
            ox, oy = self.sensor_offset[:, 0], self.sensor_offset[:, 1]
            base[:, 0] -= c * ox - s * oy
            base[:, 1] -= s * ox + c * oy
        self.data.qpos[self.qpos_xy[:, 0]] = base[:, 0]
        self.data.qpos[self.qpos_xy[:, 1]] = base[:, 1]
        self.data.qvel[self.qvel_xy] = velocities.ravel()
        if yaw is not None and self.yaw_qpos is not None:
            self.data.qpos[self.yaw_qpos] = yaw
        mujoco.mj_forward(self.model, self.data)

    def read_state(self, positions: np.ndarray, velocities: np.ndarray) -> None:
        """Sensor-site positions and velocities (N, 2) into the given arrays, and :attr:`yaw`,
        :attr:`yaw_rate` (current state; :func:`read_planar_state`)."""
        read_planar_state(self.data.qpos, self.data.qvel, self.index, positions, velocities, self.yaw, self.yaw_rate)

    def read_positions(self, out: np.ndarray) -> np.ndarray:
        """Sensor-site positions in the plane, (N, 2), copied into ``out`` (current state)."""
        self.read_state(out, self._velocities)
        return out

    def read_velocities(self, out: np.ndarray) -> np.ndarray:
        """Sensor-site velocities in the plane, (N, 2), copied into ``out`` (current state)."""
        self.read_state(self._positions, out)
        return out

    def read_yaw(self) -> np.ndarray | None:
        """Headings (N,) of vehicles with a yaw hinge, else None."""
        if self.yaw_qpos is None:
            return None
        self.read_state(self._positions, self._velocities)
        return self.yaw

    def read_yaw_rate(self) -> np.ndarray | None:
        if self.yaw_qpos is None:
            return None
        self.read_state(self._positions, self._velocities)
        return self.yaw_rate

    def adapter_params(self) -> dict:
        """Plain numbers from the model for the vehicle's adapter (see controllers/adapters.py)."""
        m = self.model
        base = m.body("agent0/base")
        subtree_mass = float(m.body_subtreemass[base.id])
        x_dof = self.qvel_xy[0]
        params = {"ctrl_lo": self.ctrl_lo, "ctrl_hi": self.ctrl_hi, "mass": subtree_mass,
                  "damping": float(m.dof_damping[x_dof])}
        if self.yaw_qpos is not None:
            params["yaw_damping"] = float(m.dof_damping[self.yaw_dof[0]])
            # yaw_inertia: the yaw entry of the joint-space inertia (parallel-axis term and armature included).
            scratch = mujoco.MjData(m)
            mujoco.mj_forward(m, scratch)
            full = np.zeros((m.nv, m.nv))
            mujoco.mj_fullM(m, scratch, full)
            params["yaw_inertia"] = float(full[self.yaw_dof[0], self.yaw_dof[0]])
        # The sensor site's planar offset on `base` (body frame), e.g. the point a car steers.
        params["sensor_offset"] = self.sensor_offset[0].copy()
        # The centre of mass of `base` in its own frame (planar part): off the yaw axis or not.
        params["com_offset"] = m.body_ipos[base.id][:2].copy()
        # Per actuator of the adapter, in its order: force limits (forcerange, +-inf when not
        # force-limited), gear, and for site transmissions the site's position on `base`.
        ids = self.actuator_ids
        flim = m.actuator_forcelimited[ids].astype(bool)
        params["force_lo"] = np.where(flim, m.actuator_forcerange[ids, 0], -np.inf)
        params["force_hi"] = np.where(flim, m.actuator_forcerange[ids, 1], np.inf)
        params["actuator_gear"] = m.actuator_gear[ids[0]].copy()
        site_pos = np.full((ids.shape[1], 3), np.nan)
        for k, a in enumerate(ids[0]):
            if m.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_SITE:
                site_pos[k] = m.site_pos[m.actuator_trnid[a, 0]]
        params["actuator_site_pos"] = site_pos
        return params

    def write_controls(self, controls: np.ndarray) -> None:
        """Actuator controls (N, n_controls), clipped to each actuator's ctrlrange."""
        write_controls(self.data.ctrl, self.index, np.ascontiguousarray(controls, dtype=float))

    def step(self, nstep: int) -> None:
        mujoco.mj_step(self.model, self.data, nstep=nstep)


#: Compiled worlds of this process, by (arena size, agents, vehicle file version, timestep,
#: contacts): a sweep builds the same world for every trial, and compiling it is most of a
#: short trial's set-up (10 of 13 ms, against half a millisecond to copy the model;
#: benchmarks/trial_profile.py).
_COMPILED: dict[tuple, tuple[mujoco.MjModel, float]] = {}
_COMPILED_LOCK = threading.Lock()
_COMPILED_MAX = 16


def build_world(arena_size: float, n_agents: int, vehicle: Vehicle | str = "point_mass", timestep: float = 0.01,
                contacts: bool = True) -> World:
    """Attach the vehicle N times to a fresh arena and compile (no XML templating).

    Each world gets its own copy of the model (a trial may change its copy, e.g. a failed
    agent's damping); the compiled model is kept per process and copied for the next world
    of the same arguments, which is the same model, byte for byte (tests/test_arena.py).
    """
    if isinstance(vehicle, str):
        vehicle = Vehicle.load(vehicle)
    key = (float(arena_size), int(n_agents), _file_key(vehicle.path), float(timestep), bool(contacts))
    with _COMPILED_LOCK:
        if key not in _COMPILED:
            if len(_COMPILED) >= _COMPILED_MAX:
                del _COMPILED[next(iter(_COMPILED))]
            _COMPILED[key] = _compile_world(arena_size, n_agents, vehicle, timestep, contacts)
        model, wall_thickness = _COMPILED[key]
        model = copy.copy(model)
    return World(model, vehicle, n_agents, arena_size, wall_thickness)


def _compile_world(arena_size: float, n_agents: int, vehicle: Vehicle, timestep: float,
                   contacts: bool) -> tuple[mujoco.MjModel, float]:
    arena = Arena(arena_size, timestep)
    spec = arena.spec
    for i in range(n_agents):
        frame = spec.worldbody.add_frame()
        child = vehicle.spec()
        # A vehicle file carries MuJoCo's default options; the arena's options win, and
        # matching them first keeps MuJoCo from logging an attach conflict for each agent.
        child.option.timestep = spec.option.timestep
        child.option.gravity = spec.option.gravity
        spec.attach(child, prefix=f"agent{i}/", frame=frame)
    if not contacts:
        spec.option.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
    return spec.compile(), arena.wall_thickness

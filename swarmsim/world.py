"""Model assembly with MjSpec: one arena, N vehicles attached from a vehicle spec.

``Arena`` rescales ``models/arena.xml`` to any side L; ``Vehicle`` loads a vehicle file
and checks it against the vehicle contract (``models/vehicles/README.md``); ``build_world``
attaches a fresh copy of the vehicle spec once per agent with the prefix ``agent{i}/``.
``World`` then holds the compiled model, its data and preallocated index arrays so the
step loop reads state and writes controls without model look-ups.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

MODELS_DIR = Path(__file__).resolve().parent.parent / "models"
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
}


class VehicleError(ValueError):
    """A vehicle file that does not meet the vehicle contract."""


def builtin_vehicles() -> dict[str, Path]:
    """Built-in vehicles: every models/vehicles/<name>/<name>.xml."""
    return {p.name: p / f"{p.name}.xml" for p in sorted(VEHICLES_DIR.iterdir()) if (p / f"{p.name}.xml").is_file()}


def resolve_vehicle(name_or_path: str) -> Path:
    """A built-in vehicle name or a path to a user's vehicle file."""
    builtins = builtin_vehicles()
    if name_or_path in builtins:
        return builtins[name_or_path]
    path = Path(name_or_path)
    if path.suffix == ".xml":
        if not path.is_file():
            raise VehicleError(f"vehicle file {path} does not exist")
        return path
    raise VehicleError(f"unknown vehicle {name_or_path!r}; allowed: {', '.join(builtins)} or a path to a .xml file")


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
        path = resolve_vehicle(name_or_path)
        try:
            spec = mujoco.MjSpec.from_file(str(path))
        except Exception as exc:  # MuJoCo's parser errors are multi-line
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise VehicleError(f"vehicle file {path}: cannot be parsed: {first}") from None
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
        if missing:
            raise VehicleError(f"vehicle file {path} does not meet the vehicle contract: missing {', '.join(missing)}")
        yaw = spec.joint("yaw")
        return cls(path=path, adapter=adapter, actuators=ADAPTER_ACTUATORS[adapter],
                   has_yaw=yaw is not None and yaw.type == mujoco.mjtJoint.mjJNT_HINGE,
                   description=spec.modelname)

    def spec(self) -> mujoco.MjSpec:
        return mujoco.MjSpec.from_file(str(self.path))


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
        self.site_ids = np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, f"agent{i}/{CONTRACT_SITE}")
                                  for i in range(n_agents)])
        self.actuator_ids = np.array([[aid(f"agent{i}/{a}") for a in vehicle.actuators] for i in range(n_agents)])
        self.ctrl_lo = model.actuator_ctrlrange[self.actuator_ids, 0]
        self.ctrl_hi = model.actuator_ctrlrange[self.actuator_ids, 1]
        limited = model.actuator_ctrllimited[self.actuator_ids].astype(bool)
        self.ctrl_lo = np.where(limited, self.ctrl_lo, -np.inf)
        self.ctrl_hi = np.where(limited, self.ctrl_hi, np.inf)
        # Agents occupy consecutive qpos/qvel/ctrl rows when the vehicle is the point mass:
        # then plain reshaped views replace gathers in the loop.
        self._contiguous = (np.array_equal(self.qpos_xy.ravel(), np.arange(2 * n_agents) + self.qpos_xy[0, 0])
                            and np.array_equal(self.qvel_xy, np.arange(2 * n_agents) + self.qvel_xy[0])
                            and np.array_equal(self.actuator_ids.ravel(), np.arange(self.actuator_ids.size)))
        # The sensor site sits on the root body at a fixed planar offset. Its world position
        # is computed from qpos, not read from site_xpos: after mj_step, site_xpos still
        # holds the kinematics of the state *before* the step, while qpos/qvel are current.
        self.sensor_offset = model.site_pos[self.site_ids, :2].copy()
        self._offset_free = not np.any(self.sensor_offset)
        self._qpos_flat = self.qpos_xy.reshape(-1)
        self._ctrl_buf = np.zeros(self.actuator_ids.shape)
        self._ctrl_idx = self.actuator_ids.reshape(-1)
        self._yaw_buf = np.zeros(n_agents)
        self._cos = np.zeros(n_agents)
        self._sin = np.zeros(n_agents)

    @property
    def n_controls(self) -> int:
        return self.actuator_ids.shape[1]

    def set_planar_state(self, positions: np.ndarray, velocities: np.ndarray, yaw: np.ndarray | None = None) -> None:
        """Initial state (only at reset: the controller never writes MjData state)."""
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[self.qpos_xy[:, 0]] = positions[:, 0]
        self.data.qpos[self.qpos_xy[:, 1]] = positions[:, 1]
        self.data.qvel[self.qvel_xy] = velocities.ravel()
        if yaw is not None and self.yaw_qpos is not None:
            self.data.qpos[self.yaw_qpos] = yaw
        mujoco.mj_forward(self.model, self.data)

    def read_positions(self, out: np.ndarray) -> np.ndarray:
        """Sensor-site positions in the plane, (N, 2), copied into ``out`` (current state)."""
        np.take(self.data.qpos, self._qpos_flat, out=out.reshape(-1))
        if not self._offset_free:
            yaw = self._yaw_buf
            if self.yaw_qpos is not None:
                np.take(self.data.qpos, self.yaw_qpos, out=yaw)
            np.cos(yaw, out=self._cos)
            np.sin(yaw, out=self._sin)
            ox, oy = self.sensor_offset[:, 0], self.sensor_offset[:, 1]
            out[:, 0] += self._cos * ox - self._sin * oy
            out[:, 1] += self._sin * ox + self._cos * oy
        return out

    def read_velocities(self, out: np.ndarray) -> np.ndarray:
        """Planar velocities of the root bodies' slide joints, (N, 2), copied into ``out``."""
        np.take(self.data.qvel, self.qvel_xy, out=out.reshape(-1))
        return out

    def read_yaw(self) -> np.ndarray | None:
        return None if self.yaw_qpos is None else self.data.qpos[self.yaw_qpos].copy()

    def write_controls(self, controls: np.ndarray) -> None:
        """Actuator controls (N, n_controls), clipped to each actuator's ctrlrange."""
        np.clip(controls, self.ctrl_lo, self.ctrl_hi, out=self._ctrl_buf)
        self.data.ctrl[self._ctrl_idx] = self._ctrl_buf.reshape(-1)

    def step(self, nstep: int) -> None:
        mujoco.mj_step(self.model, self.data, nstep=nstep)


def build_world(arena_size: float, n_agents: int, vehicle: Vehicle | str = "point_mass", timestep: float = 0.01,
                contacts: bool = True) -> World:
    """Attach the vehicle N times to a fresh arena and compile (no XML templating)."""
    if isinstance(vehicle, str):
        vehicle = Vehicle.load(vehicle)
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
    model = spec.compile()
    return World(model, vehicle, n_agents, arena_size, arena.wall_thickness)

"""The simulation: world, targets, sensors and controller wired into one step loop.

Data flows one way per control step (:meth:`Simulation.step`):
MjData -> plain arrays -> sensor model -> controller -> actuator controls -> mj_step.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from controllers.adapters import ADAPTERS
from controllers.controller import SwarmController
from controllers.filters import FilterParams
from controllers.search import divide_regions, roam_regions
from swarmsim.loop import stepper as compiled_loop
from swarmsim.config import SimConfig
from swarmsim.analysis.metrics import Metrics, compute_metrics
from swarmsim.loop.guards import NumericalError, NumericsGuard  # noqa: F401  (NumericalError: re-exported)
from swarmsim.world.sensing import SensorModel, TargetField, make_noise, place_targets
from swarmsim.world.assembly import World, build_world
from swarmsim.testbed.link import attach_testbed

#: Subsystems that each get their own child of the run's SeedSequence, in this order.
RNG_STREAMS = ("targets", "initial_state", "sensor_noise", "controller", "testbed")


def make_rngs(seed: int) -> dict[str, np.random.Generator]:
    """One independent Generator per subsystem from a single seed (never global state)."""
    children = np.random.SeedSequence(seed).spawn(len(RNG_STREAMS))
    return {name: np.random.default_rng(child) for name, child in zip(RNG_STREAMS, children)}


def filter_params(cfg: SimConfig) -> FilterParams:
    """Filter settings derived from the noise level, with any explicit override from the config."""
    derived = FilterParams.for_noise(cfg.sensor.sigma, peak=cfg.sensor.peak, width=cfg.sensor.width,
                                     step_length=cfg.swarm.cruise_speed * cfg.control_dt)
    overrides = {k: v for k, v in vars(cfg.filters).items() if v is not None}
    return FilterParams(**{**vars(derived), **overrides}) if overrides else derived


def swarm_regions(cfg: SimConfig) -> np.ndarray:
    if cfg.search.policy == "divide":
        return divide_regions(cfg.arena_size, cfg.n_swarms)
    return roam_regions(cfg.arena_size, cfg.n_swarms)


def initial_swarm_state(cfg: SimConfig, regions: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Each swarm starts as a loose cluster at a random point of its region, moving randomly.

    The cluster spacing is about one inter-agent length of Eq. 12's pair minimum so
    the swarm forms within a time unit; velocities are small and random so the
    flocking direction is the swarm's own choice (then steered by its heading).
    """
    n = cfg.agents_per_swarm
    spread = 0.5 * math.sqrt(n) * 0.7
    positions, velocities = [], []
    for s, (xmin, ymin, xmax, ymax) in enumerate(regions):
        margin = min(spread + cfg.search.wall_margin, 0.3 * (xmax - xmin), 0.3 * (ymax - ymin))
        centre = rng.uniform([xmin + margin, ymin + margin], [xmax - margin, ymax - margin])
        if cfg.start.at_centre:
            centre = np.full(2, cfg.arena_size / 2)
        if cfg.start.centres:
            centre = np.array(cfg.start.centres[s], dtype=float)
        radius = spread * np.sqrt(rng.random(n))
        angle = rng.uniform(-np.pi, np.pi, n)
        positions.append(centre + np.stack([radius * np.cos(angle), radius * np.sin(angle)], axis=1))
        velocities.append(0.1 * rng.standard_normal((n, 2)))
    pos = np.concatenate(positions)
    lo, hi = 0.15, cfg.arena_size - 0.15
    return np.clip(pos, lo, hi), np.concatenate(velocities)


@dataclass
class StepRecord:
    """What one control step produced, for logging."""

    time: float
    positions: np.ndarray
    readings: np.ndarray
    true_signal: np.ndarray


@dataclass
class RunResult:
    config: SimConfig
    seed: int
    sim_steps: int
    sim_time: float
    wall_seconds: float
    final_positions: np.ndarray
    swarm_of_agent: np.ndarray
    targets: np.ndarray
    metrics: Metrics
    registrations: list = field(default_factory=list)
    detection_time: float = float("nan")


class Simulation:
    """One trial: build the world from a config and a seed, then step it."""

    def __init__(self, cfg: SimConfig, seed: int, world: World | None = None, fast: bool = True,
                 guard: bool = True, controller=None):
        """``fast=False`` runs the readable numpy reference of every fused kernel (same results).

        ``guard`` (default): :class:`swarmsim.loop.guards.NumericsGuard` checks MuJoCo's state, the
        controls and MuJoCo's warnings every control step and raises
        :class:`~swarmsim.loop.guards.NumericalError` (one line: quantity, agent, time) on the first
        bad number. Faults (``cfg.faults``): a failure modifies the world's model (the failed
        agents' joint damping), so a ``world`` passed in is for this one simulation. ``controller``: an
        object with ``SwarmController``'s interface to drive the agents instead (issue 16: e.g.
        ``swarmsim.testbed.link.TestbedLink``, the controller node over a transport).
        """
        cfg.validate()
        self.cfg = cfg
        self.seed = seed
        self.rngs = make_rngs(seed)
        self.world = world or build_world(cfg.arena_size, cfg.n_agents, cfg.vehicle, cfg.timestep)
        self.swarm_of_agent = np.repeat(np.arange(cfg.n_swarms), cfg.agents_per_swarm)
        self.regions = swarm_regions(cfg)
        sensor = cfg.sensor
        if cfg.start.targets:
            self.targets = np.array(cfg.start.targets, dtype=float).reshape(-1, 2)
        else:
            self.targets = place_targets(self.rngs["targets"], cfg.n_targets, cfg.arena_size, sensor.target_margin)
        self.field = TargetField(self.targets, sensor.peak, sensor.width, sensor.rs)
        faults = cfg.faults
        noise = make_noise(faults.noise, sensor.sigma, faults.noise_nu)
        self.sensor = SensorModel(self.field, noise, self.rngs["sensor_noise"], fast=fast,
                                  dropout=faults.sensor_dropout)
        self.filters = filter_params(cfg)
        self.controller = SwarmController(
            self.swarm_of_agent, self.regions, cfg.swarm, cfg.search, cfg.locating, self.filters,
            sensor.peak, sensor.width, sensor.rs, self.rngs["controller"], fast=fast) if controller is None else controller
        self.adapter = ADAPTERS[self.world.vehicle.adapter](cfg.n_agents, self.world.adapter_params())
        self.controller = attach_testbed(self, self.controller)  # issue 16: the controller unchanged without a testbed
        pos0, vel0 = initial_swarm_state(cfg, self.regions, self.rngs["initial_state"])
        # A vehicle with a heading starts facing along its initial velocity (a car cannot move sideways).
        yaw0 = np.arctan2(vel0[:, 1], vel0[:, 0]) if self.world.vehicle.has_yaw else None
        self.world.set_planar_state(pos0, vel0, yaw0)
        heading = cfg.start.heading_deg
        self.controller.reset(0.0, None if heading is None else math.radians(heading))
        n = cfg.n_agents
        self.positions = np.zeros((n, 2))
        self.velocities = np.zeros((n, 2))
        self.controls = np.zeros((n, self.world.n_controls))
        self.guard = NumericsGuard(self.world.model, self.world.data, self.controls) if guard else None
        # fail_agents: the last K agents of every swarm fail at fail_time (see config.FaultParams).
        self.failed = np.zeros(n, dtype=bool)
        self.failure_pending = faults.fail_agents > 0
        self.time = 0.0
        self.sim_steps = 0
        self.n_control_steps = math.ceil(round(cfg.duration / cfg.control_dt, 9))

    def step(self) -> StepRecord:
        """One control step: read state, sense, decide, actuate, integrate."""
        world, cfg = self.world, self.cfg
        if self.failure_pending and self.time >= cfg.faults.fail_time - 1e-9:
            self.fail_agents()
        world.read_positions(self.positions)                       # MjData -> plain arrays
        world.read_velocities(self.velocities)
        readings = self.sensor.read(self.positions)                # Eq. 1 with noise; sensor.valid: not lost
        forces = self.controller.compute_action(self.time, self.positions, self.velocities, readings,
                                                self.sensor.valid)
        self.adapter(forces, self.velocities, world.read_yaw(), world.read_yaw_rate(), self.controls)  # force -> controls
        if self.controller.any_failed:
            self.controls[self.failed] = 0.0                       # a failed agent's actuators are dead
        if self.guard is not None:
            self.guard.check(self.time)                            # state, controls, MuJoCo warnings
        world.write_controls(self.controls)
        world.step(cfg.control_interval)                           # MuJoCo integrates
        self.sim_steps += cfg.control_interval
        record = StepRecord(self.time, self.positions, readings, self.sensor.true_signal)
        self.time = self.sim_steps * cfg.timestep
        return record

    def fail_agents(self) -> None:
        """The failure of ``cfg.faults``: the last ``fail_agents`` agents of every swarm stop for good.

        Zero actuation from now on (``step``), no readings (the sensor's ``disabled``), and
        the controller drops them (:meth:`SwarmController.fail_agents`). Their planar joints
        get the passive drag ``fail_damping`` x mass (a yaw hinge ``fail_damping`` x its
        inertia), so they come to rest; they keep their collision geometry, an obstacle for
        the others.
        """
        faults, per = self.cfg.faults, self.cfg.agents_per_swarm
        failed = (np.arange(self.cfg.n_agents) % per) >= per - faults.fail_agents
        self.failed = failed
        self.failure_pending = False
        self.controller.fail_agents(failed)
        self.sensor.disabled = failed.copy()
        model = self.world.model
        if faults.fail_damping > 0:
            mass = float(model.body_subtreemass[model.body("agent0/base").id])
            dofs = self.world.qvel_xy.reshape(-1, 2)[failed].ravel()
            model.dof_damping[dofs] = np.maximum(model.dof_damping[dofs], faults.fail_damping * mass)
            if self.world.yaw_qpos is not None:  # a dead car stops turning too
                inertia = self.world.adapter_params()["yaw_inertia"]
                yaw = self.world.yaw_dof[failed]
                model.dof_damping[yaw] = np.maximum(model.dof_damping[yaw], faults.fail_damping * inertia)

    def all_found(self) -> bool:
        """Every target has been truly registered (the paper's early end of a run)."""
        if len(self.targets) == 0 or not self.controller.registrations:
            return False
        found = compute_metrics(self.controller.registrations, self.targets, self.cfg.sensor.rs).true_found
        return found == len(self.targets)

    def run(self, on_step=None, progress=None, compiled: bool | None = None) -> RunResult:
        """Step until the duration is up or every target is registered (or, with
        ``start.stop_at_detection``, until the first consensus switch).

        ``compiled`` (default: whenever it can, i.e. no ``on_step`` and
        ``swarmsim.loop.stepper.supports``): the whole loop in one compiled function
        (``swarmsim.loop.stepper``), the same numbers as :meth:`step` repeated; False:
        :meth:`step` repeated.
        """
        start = time.perf_counter()
        if compiled is None:
            compiled = on_step is None and compiled_loop.supports(self)
        if compiled:
            if on_step is not None:
                raise ValueError("the compiled loop has no per-step callback (on_step)")
            return self._result(start, compiled_loop.run_compiled(self, progress=progress))
        n_registered = 0
        detection_time = float("nan")
        stop_at_detection = self.cfg.start.stop_at_detection
        for k in range(self.n_control_steps):
            record = self.step()
            if on_step is not None:
                on_step(self, record)
            if progress is not None:
                progress(k + 1, self.n_control_steps)
            if stop_at_detection and self.controller.phase.any():
                detection_time = record.time
                break
            if len(self.controller.registrations) != n_registered:
                n_registered = len(self.controller.registrations)
                if self.all_found():
                    break
        return self._result(start, detection_time)

    def _result(self, start: float, detection_time: float) -> RunResult:
        if self.guard is not None:
            self.guard.check(self.time, controls=False)  # the state the last step left
        wall = time.perf_counter() - start
        self.world.read_positions(self.positions)
        return RunResult(
            config=self.cfg, seed=self.seed, sim_steps=self.sim_steps, sim_time=self.time, wall_seconds=wall,
            final_positions=self.positions.copy(), swarm_of_agent=self.swarm_of_agent, targets=self.targets,
            metrics=compute_metrics(self.controller.registrations, self.targets, self.cfg.sensor.rs, self.time),
            registrations=list(self.controller.registrations), detection_time=detection_time)


def run_trial(cfg: SimConfig, seed: int) -> dict:
    """One trial for the sweeps: the metrics and counts as plain numbers (picklable)."""
    result = Simulation(cfg, seed).run()
    m = result.metrics
    return {"metrics": {"avg_time": m.avg_time, "avg_error": m.avg_error, "false_register_pct": m.false_register_pct,
                        "registered": m.registered, "true_found": m.true_found, "false_registers": m.false_registers,
                        "time_per_registration": m.time_per_registration},
            "sim_steps": result.sim_steps, "sim_time": result.sim_time, "wall_seconds": result.wall_seconds}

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
from controllers.signal_model import PROFILES
from swarmsim.analysis.metrics import Metrics, compute_metrics
from swarmsim.config import SimConfig
from swarmsim.loop import stepper
from swarmsim.loop.guards import NumericalError, NumericsGuard  # noqa: F401  (NumericalError: re-exported)
from swarmsim.loop.stepper import LoopArrays, LoopSettings
from swarmsim.world.assembly import World, build_world
from swarmsim.world.noise import make_noise
from swarmsim.world.sensing import SensorModel
from swarmsim.world.targets import TargetField, place_targets
from swarmsim.testbed.link import attach_testbed

#: Subsystems that each get their own child of the run's SeedSequence, in this order.
RNG_STREAMS = ("targets", "initial_state", "sensor_noise", "controller", "testbed")


def make_rngs(seed: int) -> dict[str, np.random.Generator]:
    """One independent Generator per subsystem from a single seed (never global state)."""
    children = np.random.SeedSequence(seed).spawn(len(RNG_STREAMS))
    return {name: np.random.default_rng(child) for name, child in zip(RNG_STREAMS, children)}


def signal_profile(cfg: SimConfig) -> int:
    """The code of the config's signal profile g(r) (``controllers.signal_model.PROFILES``)."""
    return PROFILES[getattr(cfg.sensor, "profile", "cut-gaussian")]


def filter_params(cfg: SimConfig) -> FilterParams:
    """Filter settings derived from the noise level, with any explicit override from the config."""
    derived = FilterParams.for_noise(cfg.sensor.sigma, peak=cfg.sensor.peak, width=cfg.sensor.width,
                                     step_length=cfg.swarm.cruise_speed * cfg.control_dt,
                                     sensing_radius=cfg.sensor.rs, profile=signal_profile(cfg))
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

    #: Control steps per compiled call of :meth:`run` (a few hundredths of a second: Ctrl-C is answered promptly).
    CHUNK = 1000

    def __init__(self, cfg: SimConfig, seed: int, world: World | None = None, guard: bool = True,
                 controller=None):
        """``guard`` (default): the numerical guard (:mod:`swarmsim.loop.guards`) checks MuJoCo's
        state, the controls and MuJoCo's warnings every control step and raises
        :class:`~swarmsim.loop.guards.NumericalError` (one line: quantity, agent, time) on the first
        bad number. Faults (``cfg.faults``): a failure modifies the world's model (the failed
        agents' joint damping), so a ``world`` passed in is for this one simulation.

        ``controller``: an object with :class:`controllers.controller.SwarmController`'s
        interface (``compute_action``, ``registrations``, ``fail_agents``) that runs elsewhere,
        e.g. in another process; each control step then calls it between the compiled sensing
        and actuation halves. By default the controller is this process's own, and the whole
        step loop is compiled. A testbed link (``swarmsim.testbed.link.TestbedLink``:
        a profile's tracker and radio, in this process or to the controller node) is such an object.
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
        profile = signal_profile(cfg)
        self.field = TargetField(self.targets, sensor.peak, sensor.width, sensor.rs, profile)
        faults = cfg.faults
        noise = make_noise(faults.noise, sensor.sigma, faults.noise_nu)
        n = cfg.n_agents
        self.sensor = SensorModel(self.field, noise, self.rngs["sensor_noise"], dropout=faults.sensor_dropout,
                                  n_agents=n)
        self.filters = filter_params(cfg)
        self.own_controller = SwarmController(
            self.swarm_of_agent, self.regions, cfg.swarm, cfg.search, cfg.locating, self.filters,
            sensor.peak, sensor.width, sensor.rs, self.rngs["controller"], signal_profile=profile)
        vehicle = self.world.adapter_params()
        self.adapter = ADAPTERS[self.world.vehicle.adapter](n, vehicle)
        self._yaw_inertia = vehicle.get("yaw_inertia")  # a failure's yaw drag (computing it again costs ms)
        # The controller: this process's own, or one from outside, or either behind a testbed link.
        self.controller = attach_testbed(self, self.own_controller if controller is None else controller)
        pos0, vel0 = initial_swarm_state(cfg, self.regions, self.rngs["initial_state"])
        # A vehicle with a heading starts facing along its initial velocity (a car cannot move sideways).
        yaw0 = np.arctan2(vel0[:, 1], vel0[:, 0]) if self.world.vehicle.has_yaw else None
        self.world.set_planar_state(pos0, vel0, yaw0)
        heading = cfg.start.heading_deg
        self.controller.reset(0.0, None if heading is None else math.radians(heading))
        self.loop = LoopArrays(
            positions=np.zeros((n, 2)), velocities=np.zeros((n, 2)), yaw=np.zeros(n), yaw_rate=np.zeros(n),
            forces=np.zeros((n, 2)), controls=np.zeros((n, self.world.n_controls)), failed=np.zeros(n, dtype=bool),
            found=np.zeros(len(self.targets), dtype=bool), targets=np.ascontiguousarray(self.targets, dtype=float),
            sim_steps=np.zeros(1, dtype=np.int64), detected_at=np.full(1, np.nan))
        self.guard = NumericsGuard(self.world.model, self.world.data, self.loop.controls) if guard else None
        self._inside_buffer = np.zeros((cfg.n_agents, 2))
        # fail_agents: the last K agents of every swarm fail at fail_time (see config.FaultParams).
        self.failure_pending = faults.fail_agents > 0
        self.n_control_steps = math.ceil(round(cfg.duration / cfg.control_dt, 9))
        self._steps_done = 0

    # -- views -------------------------------------------------------------------------------
    @property
    def sim_steps(self) -> int:
        return int(self.loop.sim_steps[0])

    @property
    def time(self) -> float:
        return self.sim_steps * self.cfg.timestep

    @property
    def positions(self) -> np.ndarray:
        return self.loop.positions

    @property
    def velocities(self) -> np.ndarray:
        return self.loop.velocities

    @property
    def controls(self) -> np.ndarray:
        return self.loop.controls

    @property
    def failed(self) -> np.ndarray:
        return self.loop.failed

    # -- stepping ------------------------------------------------------------------------------
    def _settings(self, early_end: bool) -> LoopSettings:
        cfg = self.cfg
        fail_time = cfg.faults.fail_time if self.failure_pending else math.inf
        return LoopSettings(timestep=cfg.timestep, interval=cfg.control_interval, rs=cfg.sensor.rs,
                            early_end=early_end, stop_at_detection=cfg.start.stop_at_detection,
                            guard=self.guard is not None, fail_time=fail_time, warmup=cfg.start.warmup)

    def _advance(self, n_steps: int, early_end: bool) -> int:
        """Up to ``n_steps`` control steps through the compiled loop; returns the reason it stopped."""
        world, sensor, la = self.world, self.sensor, self.loop
        guard = self.guard
        warnings, seen = (guard.warnings, guard.seen) if guard is not None else (np.zeros(0, np.int32),) * 2
        done = 0
        while done < n_steps:
            if self.controller is self.own_controller:
                ctl = self.own_controller
                reason, k = stepper.run_steps(
                    n_steps - done, world.model._address, world.data._address, world.data.qpos, world.data.qvel,
                    world.data.ctrl, warnings, seen, world.index, sensor.z, sensor.drop, sensor.row, sensor.lookup,
                    sensor.sig, sensor.sigma, sensor.dropout, sensor.disabled, sensor.true_signal, sensor.readings,
                    sensor.valid, ctl.params, ctl.state, self.adapter.law, la, self._settings(early_end))
            else:
                reason, k = self._external_step(early_end)
            if guard is not None:
                self._check_inside()
            done += k
            self._steps_done += k
            if reason == stepper.NEED_NOISE:
                sensor.refill()
            elif reason == stepper.NEED_ROOM:
                self.controller.ensure_room()
            elif reason == stepper.FAILURE_DUE:
                self.fail_agents()
            elif reason == stepper.BAD_NUMBER:
                guard.check(self.time)  # raises NumericalError, naming the quantity, agent and time
                raise RuntimeError("the compiled loop's guard and NumericsGuard disagree")  # pragma: no cover
            elif reason != stepper.DONE:
                return reason
        return stepper.DONE

    #: How far beyond the arena's inner wall faces an agent's sensor site may be: an agent against a
    #: wall keeps its hull, and so its site, inside but for the contact's millimetres of
    #: penetration; farther, it is inside or through the wall, which contacts never allow.
    WALL_TOLERANCE = 0.05

    def _check_inside(self) -> None:
        """NumericalError for the first agent beyond the walls: an arena too small for the fleet
        (the contacts of agents packed too tight push some through a wall), or contacts gone bad.
        Once per call of the compiled loop (once per control step when stepping), not per step."""
        positions = self.world.read_positions(self._inside_buffer)
        reach, L = self.WALL_TOLERANCE, self.cfg.arena_size
        out = np.flatnonzero(np.any((positions < -reach) | (positions > L + reach), axis=1))
        if len(out):
            i = int(out[0])
            x, y = positions[i]
            raise NumericalError(
                f"position of agent {i} beyond the walls of the arena [0, {L:g}]^2 at t={self.time:.2f}: ({x:.3g}, "
                f"{y:.3g}), {len(out)} of {len(positions)} agents out (an arena too small for the fleet, whose "
                f"packed contacts push agents through a wall, or a vehicle or contacts gone bad)", self.time, i, "position")

    def _external_step(self, early_end: bool) -> tuple[int, int]:
        """One control step around a controller that runs elsewhere: compiled sensing, the
        controller's ``compute_action``, compiled actuation (the same halves as run_steps)."""
        world, sensor, la, ctl = self.world, self.sensor, self.loop, self.controller
        settings = self._settings(early_end)
        t = self.time
        if t >= settings.fail_time - 1e-9:
            return stepper.FAILURE_DUE, 0
        quiet = t < settings.warmup - 1e-9
        if not quiet and sensor.row[0] >= sensor.z.shape[0]:
            return stepper.NEED_NOISE, 0
        if quiet:
            stepper.quiet_phase(world.data.qpos, world.data.qvel, world.index, sensor.true_signal, sensor.readings,
                                sensor.valid, la)
        else:
            stepper.sense_phase(world.data.qpos, world.data.qvel, world.index, sensor.z, sensor.drop,
                                int(sensor.row[0]), sensor.lookup, sensor.sig, sensor.sigma, sensor.dropout,
                                sensor.disabled, sensor.true_signal, sensor.readings, sensor.valid, la)
            sensor.row[0] += 1
        before = [(r.x, r.y) for r in ctl.registrations]
        la.forces[:] = ctl.compute_action(t, la.positions, la.velocities, sensor.readings, sensor.valid)
        regs = ctl.registrations
        registered = np.array([[r.x, r.y] for r in regs], dtype=float).reshape(-1, 2)
        changed = [tuple(r) for r in registered.tolist()] != before
        guard = self.guard
        warnings, seen = (guard.warnings, guard.seen) if guard is not None else (np.zeros(0, np.int32),) * 2
        reason = stepper.actuate_phase(world.model._address, world.data._address, world.data.qpos, world.data.qvel,
                                       world.data.ctrl, warnings, seen, world.index, self.adapter.law, la, settings,
                                       registered, len(regs), changed)
        if reason == stepper.BAD_NUMBER:
            return reason, 0
        if settings.stop_at_detection and np.any(np.asarray(ctl.phase) != 0):
            la.detected_at[0] = t - settings.warmup
            return stepper.DETECTED, 1
        return reason, 1

    def step(self) -> StepRecord:
        """One control step: read state, sense, decide, actuate, integrate (the compiled loop's step)."""
        t = self.time
        self._advance(1, early_end=False)
        return StepRecord(t, self.loop.positions, self.sensor.readings, self.sensor.true_signal)

    def advance(self, n_steps: int) -> int:
        """Up to ``n_steps`` control steps of the compiled loop with no callback (e.g. a warm-up that
        nothing records; :meth:`run` goes on from there), stopping early as :meth:`run` does; never
        past the duration. Returns the loop's reason (``swarmsim.loop.stepper``: DONE, ALL_FOUND, ...)."""
        return self._advance(max(0, min(int(n_steps), self.n_control_steps - self._steps_done)), early_end=True)

    def fail_agents(self) -> None:
        """The failure of ``cfg.faults``: the last ``fail_agents`` agents of every swarm stop for good.

        Zero actuation from now on, no readings (the sensor's ``disabled``), and the controller
        drops them (:meth:`SwarmController.fail_agents`). Their planar joints get the passive
        drag ``fail_damping`` x mass (a yaw hinge ``fail_damping`` x its inertia), so they come
        to rest; they keep their collision geometry, an obstacle for the others.
        """
        faults, per = self.cfg.faults, self.cfg.agents_per_swarm
        failed = (np.arange(self.cfg.n_agents) % per) >= per - faults.fail_agents
        self.loop.failed[:] = failed
        self.failure_pending = False
        self.controller.fail_agents(failed)
        self.sensor.disabled[:] = failed
        model = self.world.model
        if faults.fail_damping > 0:
            mass = float(model.body_subtreemass[model.body("agent0/base").id])
            dofs = self.world.qvel_xy.reshape(-1, 2)[failed].ravel()
            model.dof_damping[dofs] = np.maximum(model.dof_damping[dofs], faults.fail_damping * mass)
            if self.world.yaw_qpos is not None:  # a dead car stops turning too
                inertia = self._yaw_inertia
                yaw = self.world.yaw_dof[failed]
                model.dof_damping[yaw] = np.maximum(model.dof_damping[yaw], faults.fail_damping * inertia)

    def all_found(self) -> bool:
        """Every target has been truly registered (the paper's early end of a run)."""
        return bool(len(self.targets)) and bool(self.loop.found.all())

    def run(self, on_step=None, progress=None, early_end: bool = True) -> RunResult:
        """Step until the duration is up or, with ``early_end``, every target is registered (or, with
        ``start.stop_at_detection``, until the first consensus switch).

        ``on_step(sim, record)`` is called after every control step (e.g. a recording);
        ``progress(done, total)`` after every call of the compiled loop. Either way the steps
        are the compiled loop's, so the results are the same bits.
        """
        start = time.perf_counter()
        total = self.n_control_steps
        while self._steps_done < total:
            if on_step is not None:
                t = self.time
                reason = self._advance(1, early_end=early_end)
                on_step(self, StepRecord(t, self.loop.positions, self.sensor.readings, self.sensor.true_signal))
            else:
                reason = self._advance(min(self.CHUNK, total - self._steps_done), early_end=early_end)
            if progress is not None:
                progress(self._steps_done, total)
            if reason in (stepper.ALL_FOUND, stepper.DETECTED):
                break
        return self._result(start, float(self.loop.detected_at[0]))

    def _result(self, start: float, detection_time: float) -> RunResult:
        if self.guard is not None:
            self.guard.check(self.time, controls=False)  # the state the last step left
        wall = time.perf_counter() - start
        final = np.zeros((self.cfg.n_agents, 2))
        self.world.read_positions(final)
        return RunResult(
            config=self.cfg, seed=self.seed, sim_steps=self.sim_steps, sim_time=self.time, wall_seconds=wall,
            final_positions=final, swarm_of_agent=self.swarm_of_agent, targets=self.targets,
            metrics=compute_metrics(self.controller.registrations, self.targets, self.cfg.sensor.rs, self.time,
                                    self.cfg.arena_size),
            registrations=list(self.controller.registrations), detection_time=detection_time)


def run_trial(cfg: SimConfig, seed: int) -> dict:
    """One trial for the sweeps: the metrics (``Metrics.scalars``) and counts as plain numbers (picklable)."""
    result = Simulation(cfg, seed).run()
    return {"metrics": result.metrics.scalars(),
            "sim_steps": result.sim_steps, "sim_time": result.sim_time, "wall_seconds": result.wall_seconds}

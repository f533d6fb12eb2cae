"""The testbed in the loop: the simulator's side of the link to the controller (issue 16).

:class:`TestbedLink` stands in for ``SwarmController`` in ``Simulation`` (same interface:
``reset``, ``compute_action``, ``fail_agents``, ``registrations`` and the attributes a
recording reads). Each control step it runs the world side of the testbed profile (the
tracker and the radio of :mod:`swarmsim.testbed.channels`, on the simulator's true state),
hands what they deliver to a *station client*, takes the command back through the radio
to the cars' firmware (``controllers.testbed.VehicleFirmware``: hold, time out, stop) and
returns what the cars do. The station client is

- :class:`LocalClient`: the ``controllers.testbed.ControlStation`` in this process (a run
  or a sweep with ``[testbed]`` set and no node), or
- ``swarmsim.testbed.remote.RemoteClient``: the controller node over Zenoh.

Both run the same station code on the same messages, so a profile gives the same run in
process and through the node in lock-step mode, bit for bit; with the ideal profile that
is the in-process run without any testbed.

:func:`attach_testbed` is the one call ``Simulation`` makes: it binds a link passed in as
``controller=``, wraps the in-process controller when ``cfg.testbed`` is set, and returns
the controller unchanged otherwise.

What a link reads of the simulation it is bound to (all of it in :meth:`TestbedLink.bind`,
:meth:`TestbedLink._send_world` and ``remote.configure_message``): ``cfg``, ``rngs["testbed"]``
and ``rngs["controller"]`` (its state, for the node), ``swarm_of_agent``, ``regions``,
``filters``, ``world.vehicle.adapter``, ``world.adapter_params()`` and ``world.read_yaw()``;
for a discrete car it replaces ``sim.adapter`` by a pass-through law (the link hands the
compiled actuation the servo targets its cars' receivers compute).
"""

from __future__ import annotations

import time
import types

import numpy as np

from controllers.adapters import ADAPTERS, passthrough_law
from controllers.node.schema import Readings
from controllers.testbed import DISCRETE, FORCE, ControlStation, PoseEstimator, VehicleFirmware
from swarmsim.testbed.channels import Downlink, Tracker, Uplink

#: A car counts as stopped below this speed (length units per time unit; 2.5 cm/s at the microcar scale).
STOP_SPEED = 0.05
#: A car's safe stop takes at most this long (time units) from its command timing out to below STOP_SPEED
#: (measured, 6 seeds x 3 loss times per vehicle, from 2: point mass 0.95, gen-1 car 0.7, microcar 1.15,
#: hovercraft 1.4): every car stops within command_timeout + STOP_BRAKING of its last command.
STOP_BRAKING = 1.5
#: After a node is lost, a run whose cars have not all stopped within command_timeout + this ends anyway.
STOP_WITHIN = 3.0
DISCRETE_ADAPTER = "discrete_steering"


class TestbedError(RuntimeError):
    """A run stopped by its testbed link (node lost, node refused the run); one line, with ``time``."""

    __test__ = False

    def __init__(self, message: str, time: float | None = None):
        super().__init__(message)
        self.time = time


class NodeLostError(TestbedError):
    """The controller node died or stalled; the cars made their safe stop first."""


class NodeSilent(Exception):
    """Raised by a station client whose node gives no command in time (the reason, one line)."""


class Command:
    """A command as the radio gets it: its time stamp and the force or discrete rows."""

    __slots__ = ("stamp", "forces", "steer", "throttle")

    def __init__(self, stamp, forces=None, steer=None, throttle=None):
        self.stamp, self.forces, self.steer, self.throttle = stamp, forces, steer, throttle


class LocalClient:
    """The station in this process."""

    def __init__(self, controller):
        self.controller = controller
        self.view = controller  # what a recording reads: the controller itself
        self.station: ControlStation | None = None

    @property
    def registrations(self) -> list:
        return self.controller.registrations

    def bind(self, sim, link: "TestbedLink") -> None:
        p, n = link.profile, sim.cfg.n_agents
        commander = ADAPTERS[DISCRETE_ADAPTER](n, sim.world.adapter_params()) if link.discrete else None
        self.station = ControlStation(self.controller, PoseEstimator(n, p.track_alpha, p.track_beta,
                                                                     p.extrapolate_max), commander)

    def reset(self, t: float, heading_angle: float | None) -> None:
        self.station.reset(t, heading_angle)

    def frame(self, f) -> None:
        self.station.on_frame(f.seq, f.t, f.visible, f.positions, f.headings, f.velocities)

    def readings(self, r: Readings) -> None:
        self.station.on_readings(r.seq, r.t, r.valid, r.values)

    def tick(self, k: int, t: float, failed: np.ndarray, deadline: float | None = None) -> Command:
        st = self.station
        st.set_failed(failed)
        st.tick(k, t)
        if st.kind == DISCRETE:
            return Command(t, steer=st.steer, throttle=st.throttle)
        return Command(t, forces=st.forces)

    def close(self) -> None:
        pass


class TestbedLink:
    """``SwarmController``'s interface over a testbed profile and a station client (see the module docstring)."""

    __test__ = False

    def __init__(self, client, realtime: bool = False):
        self.client = client
        self.realtime = realtime
        self.sim = None
        self.k = 0
        self.lost: tuple[float, str] | None = None
        self.wall0: float | None = None
        self.late_steps = 0
        self.stopped_since: float | None = None
        self.worst_lateness = 0.0

    # -- set-up ----------------------------------------------------------------------------------
    def bind(self, sim) -> "TestbedLink":
        cfg = sim.cfg
        self.sim = sim
        self.profile = cfg.testbed.resolved()
        n, dt, rng = cfg.n_agents, cfg.control_dt, sim.rngs["testbed"]
        self.n, self.dt = n, dt
        self.one_way = self.profile.radio_duplex == "one-way"
        self.discrete = sim.world.vehicle.adapter == DISCRETE_ADAPTER
        self.tracker = Tracker(self.profile, dt, n, rng, self.one_way)
        self.uplink = None if self.one_way else Uplink(self.profile, dt, n, rng)
        self.downlink = Downlink(self.profile, dt, n, rng)
        self.firmware = VehicleFirmware(n, DISCRETE if self.discrete else FORCE, self.profile.command_timeout,
                                        self.profile.stop_gain)
        self.failed = np.zeros(n, dtype=bool)
        self.readings_seq = 0
        self.swarm_of_agent = sim.swarm_of_agent
        self.n_agents = n
        if self.discrete:
            # The car's receiver is handed its servo targets (computed from the firmware's steer and
            # throttle in compute_action): the simulator's adapter passes them through, clipped.
            self.car = ADAPTERS[DISCRETE_ADAPTER](n, sim.world.adapter_params())
            sim.adapter = types.SimpleNamespace(law=passthrough_law(self.car.law.lo, self.car.law.hi))
            self.servo_targets = np.zeros((n, 2))
        self.client.bind(sim, self)
        return self

    def reset(self, t: float = 0.0, heading_angle: float | None = None) -> None:
        self.client.reset(t, heading_angle)

    def fail_agents(self, failed: np.ndarray) -> None:
        self.failed = self.failed | np.asarray(failed, dtype=bool)

    def close(self) -> None:
        self.client.close()

    # -- what Simulation and a recording read -----------------------------------------------------
    @property
    def any_failed(self) -> bool:
        return bool(self.failed.any())

    @property
    def registrations(self) -> list:
        return self.client.registrations

    kalman_f = property(lambda self: self.client.view.kalman_f)
    status_b = property(lambda self: self.client.view.status_b)
    heading = property(lambda self: self.client.view.heading)
    centre = property(lambda self: self.client.view.centre)
    estimate = property(lambda self: self.client.view.estimate)
    phase = property(lambda self: self.client.view.phase)

    @property
    def locating_mask(self) -> np.ndarray:
        return np.asarray(self.phase) == 1

    # -- one control step -------------------------------------------------------------------------
    def compute_action(self, t: float, positions: np.ndarray, velocities: np.ndarray, readings: np.ndarray,
                       valid: np.ndarray | None = None) -> np.ndarray:
        k = self.k
        self.k += 1
        deadline = self._pace(t)
        if self.lost is None:
            self._send_world(k, t, positions, velocities, readings, valid)
            try:
                cmd = self.client.tick(k, t, self.failed, deadline)
            except NodeSilent as exc:
                self.lost = (t, str(exc))
                cmd = None
            if cmd is not None:
                self.downlink.offer(cmd.stamp, cmd.forces, cmd.steer, cmd.throttle)
        for cars, stamp, forces, steer, throttle in self.downlink.step(k, t):
            self.firmware.receive(cars, stamp, forces, steer, throttle)
        self.firmware.output(t, velocities)
        self._track_stop(t, velocities)
        if self.lost is not None:
            self._check_stopped(t)
        if self.discrete:
            return self.car.actuate(self.firmware.out_steer, self.firmware.out_throttle, self.servo_targets)
        return self.firmware.out_forces

    def _send_world(self, k, t, positions, velocities, readings, valid) -> None:
        yaw = self.sim.world.read_yaw()
        for frame, virtual in self.tracker.step(k, t, positions, velocities, yaw, readings, valid):
            self.client.frame(frame)
            if virtual is not None:
                self.readings_seq += 1
                self.client.readings(Readings(self.readings_seq, frame.t, *virtual))
        if self.uplink is not None:
            for t_capture, ok, values in self.uplink.step(k, t, readings, valid):
                self.readings_seq += 1
                self.client.readings(Readings(self.readings_seq, t_capture, ok, values))

    def _pace(self, t: float) -> float | None:
        """Realtime: wait for the wall time of ``t``; the deadline for this tick's command (None: lock-step)."""
        if not self.realtime:
            return None
        now = time.monotonic()
        if self.wall0 is None:
            self.wall0 = now - t
        due = self.wall0 + t
        if now < due:
            time.sleep(due - now)
        elif now - due > 1e-3:
            self.late_steps += 1
            self.worst_lateness = max(self.worst_lateness, now - due)
        return due + 0.5 * self.dt

    def _track_stop(self, t: float, velocities: np.ndarray) -> None:
        """Since when every working car has been in its safe stop and below STOP_SPEED (None: not now)."""
        stopped = bool(self.firmware.stopping[~self.failed].all())
        if stopped and (~self.failed).any():
            stopped = float(np.max(np.einsum("ij,ij->i", velocities, velocities)[~self.failed])) < STOP_SPEED ** 2
        if not stopped:
            self.stopped_since = None
        elif self.stopped_since is None:
            self.stopped_since = t

    def _check_stopped(self, t: float) -> None:
        """After the node is lost: end the run (NodeLostError) once every car has stopped, or at the deadline."""
        t_lost, reason = self.lost
        timeout = self.profile.command_timeout
        stamps = self.firmware.stamp[np.isfinite(self.firmware.stamp)]
        last = f"t={float(stamps.max()):.2f}" if len(stamps) else "none received"
        if self.stopped_since is not None:
            raise NodeLostError(f"controller node lost at t={t_lost:.2f} ({reason}); the cars held their last command "
                                f"({last}), then made their safe stop (command timeout {timeout:g}): all stopped "
                                f"(speed < {STOP_SPEED:g}) by t={self.stopped_since:.2f}", time=t)
        if t > t_lost + timeout + STOP_WITHIN:
            raise NodeLostError(f"controller node lost at t={t_lost:.2f} ({reason}); the cars did NOT all stop within "
                                f"{timeout + STOP_WITHIN:g} of it (last command {last})", time=t)


def attach_testbed(sim, controller):
    """The controller ``Simulation`` uses: a link bound to ``sim``, or ``controller`` as it is (no testbed)."""
    if isinstance(controller, TestbedLink):
        return controller.bind(sim)
    if not sim.cfg.testbed.active:
        return controller
    return TestbedLink(LocalClient(controller)).bind(sim)

"""Coping with a testbed: what the controller and the vehicles do with what a lab delivers (issue 16).

A lab's controller does not see the simulator's state. It gets tracker frames (positions
and headings, late, noisy, some lost, some cars missing), readings (late, some lost), and
its commands reach the cars late or not at all. The degradations are modelled world-side
(``swarmsim.testbed``); this module is the code that copes with them, and it is the same
code whether it runs in the simulator's process or in the controller node
(``python -m controllers.node``):

- :class:`PoseEstimator` (off-board): an alpha-beta tracker per car on the frames it
  gets, and the pose at the control tick extrapolated along the estimated velocity (for
  at most ``extrapolate_max`` past the car's last frame, then held). A tracker that
  measures velocities (the ideal one) is used as it is.
- :class:`ReadingInbox` (off-board): the newest reading of each car since the last tick;
  a car with none is passed as missing (``valid`` False), which the filters skip.
- :class:`ControlStation` (off-board): estimator, inbox and ``SwarmController`` together;
  one :meth:`~ControlStation.tick` per control step gives the command: the desired force
  per car, or for a car that can only steer left, straight or right at one speed, the
  discrete command its adapter's planner law picks (``controllers.adapters``).
- :class:`VehicleFirmware` (on the car): holds the newest command it received; a car whose
  newest command is older than ``command_timeout`` makes a safe stop (a force vehicle
  brakes with -stop_gain * v from its own odometry, a discrete car cuts its throttle).

Nothing here imports a simulator.
"""

from __future__ import annotations

import math

import numpy as np

FORCE, DISCRETE = 1, 2


#: Frames of a car closer than this (time units) update its position, not its velocity (a
#: tracker at TestbedParams' fastest rate, 1e4 a time unit, is a hundred times slower).
MIN_FRAME_DT = 1e-6


class PoseEstimator:
    """Per-car position, velocity, heading and heading rate from tracker frames."""

    def __init__(self, n: int, alpha: float, beta: float, extrapolate_max: float):
        # The gains of a stable alpha-beta tracker, and a finite hold (what TestbedParams allows).
        if not (0.0 < alpha <= 1.0 and 0.0 <= beta <= 2.0 and 0.0 <= extrapolate_max <= 1e3):
            raise ValueError(f"tracker alpha {alpha!r}, beta {beta!r}, extrapolate_max {extrapolate_max!r}; allowed: "
                             f"alpha in (0, 1], beta in [0, 2], extrapolate_max in [0, 1000]")
        self.n, self.alpha, self.beta, self.extrapolate_max = n, alpha, beta, extrapolate_max
        self.p = np.zeros((n, 2))
        self.v = np.zeros((n, 2))
        self.yaw = np.zeros(n)
        self.w = np.zeros(n)
        self.t_seen = np.full(n, -np.inf)
        self.measured_velocity = False

    def update(self, t: float, visible: np.ndarray, positions: np.ndarray, headings: np.ndarray | None,
               velocities: np.ndarray | None) -> int:
        """Take one frame captured at ``t`` (cars where ``visible``); older than a car's last frame: ignored.
        Returns how many visible cars it ignored so."""
        rows = np.flatnonzero(visible & (t > self.t_seen))
        stale = int(np.count_nonzero(visible)) - len(rows)
        if not len(rows):
            return stale
        if velocities is not None:  # the ideal tracker: the state itself
            self.measured_velocity = True
            self.p[rows] = positions[rows]
            self.v[rows] = velocities[rows]
            if headings is not None:
                self.yaw[rows] = headings[rows]
            self.t_seen[rows] = t
            return stale
        first = rows[~np.isfinite(self.t_seen[rows])]
        later = rows[np.isfinite(self.t_seen[rows])]
        if len(first):
            self.p[first] = positions[first]
            self.v[first] = 0.0
            if headings is not None:
                self.yaw[first] = headings[first]
                self.w[first] = 0.0
        # Two frames of a car closer than MIN_FRAME_DT give no velocity: a residual over 1e-300
        # time units would make it infinite (and the command with it).
        near = (t - self.t_seen[later]) < MIN_FRAME_DT
        if near.any():
            close, later = later[near], later[~near]
            self.p[close] += self.alpha * (positions[close] - self.p[close])
            if headings is not None:
                err = (headings[close] - self.yaw[close] + math.pi) % (2 * math.pi) - math.pi
                self.yaw[close] += self.alpha * err
        if len(later):
            dt = (t - self.t_seen[later])[:, None]
            predicted = self.p[later] + self.v[later] * dt
            residual = positions[later] - predicted
            self.p[later] = predicted + self.alpha * residual
            self.v[later] += (self.beta / dt) * residual
            if headings is not None:
                dts = dt[:, 0]
                yaw_pred = self.yaw[later] + self.w[later] * dts
                err = (headings[later] - yaw_pred + math.pi) % (2 * math.pi) - math.pi
                self.yaw[later] = yaw_pred + self.alpha * err
                self.w[later] += (self.beta / dts) * err
        self.t_seen[rows] = t
        return stale

    def predict(self, t: float, positions: np.ndarray, velocities: np.ndarray, yaw: np.ndarray) -> None:
        """The poses at ``t`` into the given arrays (extrapolated for at most ``extrapolate_max``)."""
        age = np.clip(t - self.t_seen, 0.0, self.extrapolate_max)
        age[~np.isfinite(self.t_seen)] = 0.0
        np.copyto(velocities, self.v)
        if not np.any(age):  # no extrapolation: the frame's numbers as they are
            np.copyto(positions, self.p)
            np.copyto(yaw, self.yaw)
            return
        np.copyto(positions, self.p + self.v * age[:, None])
        np.copyto(yaw, self.yaw + self.w * age)


class ReadingInbox:
    """The newest reading of each car since the last control tick."""

    def __init__(self, n: int):
        self.values = np.full(n, np.nan)
        self.fresh = np.zeros(n, dtype=bool)

    def put(self, valid: np.ndarray, values: np.ndarray) -> None:
        self.values[valid] = values[valid]
        self.fresh |= valid

    def take(self) -> tuple[np.ndarray, np.ndarray | None]:
        """(readings with NaN where missing, valid mask or None when every car has one); empties the inbox."""
        readings = np.where(self.fresh, self.values, np.nan)
        valid = None if self.fresh.all() else self.fresh.copy()
        self.fresh[:] = False
        return readings, valid


class ControlStation:
    """The controller's side of a testbed: frames and readings in, one command per control tick out.

    ``controller``: a ``SwarmController`` (or anything with its interface); ``commander``: for
    a discrete car, its adapter (``controllers.adapters.DiscreteSteeringAdapter``), whose
    ``command`` law turns the desired force into steer and throttle from the tracked pose;
    None: the command is the force itself.
    """

    def __init__(self, controller, estimator: PoseEstimator, commander=None):
        self.controller = controller
        self.estimator = estimator
        self.commander = commander
        self.kind = DISCRETE if commander is not None else FORCE
        n = controller.n_agents
        self.n = n
        self.inbox = ReadingInbox(n)
        self.positions = np.zeros((n, 2))
        self.velocities = np.zeros((n, 2))
        self.yaw = np.zeros(n)
        self.forces = np.zeros((n, 2))
        self.steer = np.zeros(n, dtype=np.int8)
        self.throttle = np.zeros(n, dtype=np.uint8)
        self.failed = np.zeros(n, dtype=bool)
        self.last_frame_seq = 0
        self.last_readings_seq = 0
        self.last_tick = -1

    def reset(self, t: float, heading_angle: float | None = None) -> None:
        self.controller.reset(t, heading_angle)

    def on_frame(self, seq: int, t: float, visible, positions, headings, velocities) -> int:
        """Take a frame; how many of its visible cars it held older than their last frame (0 for a
        frame taken before, which is sent again after a lost reply)."""
        if seq <= self.last_frame_seq:
            return 0
        stale = self.estimator.update(t, np.asarray(visible, dtype=bool), positions, headings, velocities)
        self.last_frame_seq = seq
        return stale

    def on_readings(self, seq: int, t: float, valid, values) -> None:
        if seq <= self.last_readings_seq:
            return
        self.inbox.put(np.asarray(valid, dtype=bool), values)
        self.last_readings_seq = seq

    def set_failed(self, failed: np.ndarray) -> None:
        """Cars that have failed for good (the controller drops them; see ``SwarmController.fail_agents``)."""
        failed = np.asarray(failed, dtype=bool)
        if np.any(failed & ~self.failed):
            self.controller.fail_agents(self.failed | failed)  # raises before any change if a swarm would be empty
            self.failed = self.failed | failed

    def failed_problem(self, failed: np.ndarray) -> str | None:
        """Why ``failed`` cannot be applied (one line), or None: every swarm keeps a working car."""
        starts = self.controller.params.starts
        working = ~(self.failed | np.asarray(failed, dtype=bool))
        counts = np.add.reduceat(working.astype(np.int64), starts[:-1])
        empty = np.flatnonzero(counts < 1)
        if len(empty):
            return (f"it fails every car of swarm {int(empty[0])} (cars {int(starts[empty[0]])}-"
                    f"{int(starts[empty[0] + 1]) - 1}); allowed: a mask that leaves each swarm a working car")
        return None

    def tick(self, seq: int, t: float) -> None:
        """One control step at time ``t``: the command goes to ``forces`` (and ``steer``, ``throttle``)."""
        self.estimator.predict(t, self.positions, self.velocities, self.yaw)
        readings, valid = self.inbox.take()
        forces = self.controller.compute_action(t, self.positions, self.velocities, readings, valid)
        np.copyto(self.forces, forces)
        if self.commander is not None:
            self.commander.command(self.forces, self.velocities, self.yaw, self.steer, self.throttle)
        self.last_tick = seq


class VehicleFirmware:
    """Every car's receiver: holds its newest command, and makes a safe stop when it is too old.

    ``kind``: FORCE (a car with on-board processing, which runs its adapter on the force)
    or DISCRETE (steer and throttle straight to the servos). A command is stale when
    ``t - its time stamp > timeout``; a stale or never-received command gives the safe
    stop: force -stop_gain * v (v: the car's own velocity), or throttle 0, steer 0.
    """

    def __init__(self, n: int, kind: int, timeout: float, stop_gain: float):
        self.n, self.kind, self.timeout, self.stop_gain = n, kind, timeout, stop_gain
        self.stamp = np.full(n, -np.inf)
        self.forces = np.zeros((n, 2))
        self.steer = np.zeros(n, dtype=np.int8)
        self.throttle = np.zeros(n, dtype=np.uint8)
        self.out_forces = np.zeros((n, 2))
        self.out_steer = np.zeros(n, dtype=np.int8)
        self.out_throttle = np.zeros(n, dtype=np.uint8)
        self.stopping = np.ones(n, dtype=bool)

    def receive(self, cars: np.ndarray, stamp: float, forces=None, steer=None, throttle=None) -> None:
        """A command packet stamped ``stamp`` reached the cars where ``cars``; an older one than held is ignored."""
        rows = np.flatnonzero(np.asarray(cars, dtype=bool) & (stamp > self.stamp))
        if not len(rows):
            return
        self.stamp[rows] = stamp
        if self.kind == FORCE:
            self.forces[rows] = forces[rows]
        else:
            self.steer[rows] = steer[rows]
            self.throttle[rows] = throttle[rows]

    def output(self, t: float, velocities: np.ndarray) -> None:
        """This step's commands into ``out_forces`` (or ``out_steer``, ``out_throttle``); ``stopping``: the safe stop."""
        np.greater(t - self.stamp, self.timeout + 1e-9, out=self.stopping)
        if self.kind == FORCE:
            np.copyto(self.out_forces, self.forces)
            if self.stopping.any():
                self.out_forces[self.stopping] = -self.stop_gain * velocities[self.stopping]
            return
        np.copyto(self.out_steer, self.steer)
        np.copyto(self.out_throttle, self.throttle)
        self.out_steer[self.stopping] = 0
        self.out_throttle[self.stopping] = 0

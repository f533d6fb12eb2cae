"""The world side of a testbed: what the tracker sees and what the radio carries (issue 16).

Each model runs at the control ticks k (time t_k = k control_dt) and draws from the run's
``testbed`` random stream only when its profile has something random to draw (the ideal
profile draws nothing). A rate r > 0 gives slots at j / r, each taken at the first tick at
or after it (at most one per tick; 0: one every tick); a latency L delays delivery by
round(L / control_dt) ticks. Messages are ``controllers.node.schema`` objects, the very
ones the node receives.

- :class:`Tracker`: the overhead cameras. At a slot it captures every car's tracked point
  (the vehicle's sensor site) with Gaussian position and heading noise; the whole frame is
  lost with probability ``tracker_drop``, each car is missing from it with probability
  ``tracker_miss``. Only the ideal tracker also delivers velocities. With a one-way radio
  the tracking computer also computes each car's reading ("virtual sensor"; here: the
  simulator's reading at the capture tick) and sends it with the frame.
- :class:`Uplink`: with a two-way radio each car sends its own reading at each slot; a
  packet is lost with probability ``radio_loss``.
- :class:`Downlink`: at each slot the newest command goes to every car, each packet lost
  with probability ``radio_loss``.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from controllers.node.schema import Frame


class _Slots:
    """Slots at j / rate, taken at the first control tick at or after each (rate 0: every tick)."""

    def __init__(self, rate: float):
        self.period = 1.0 / rate if rate > 0 else 0.0
        self.next = 0.0

    def due(self, t: float) -> bool:
        if self.period == 0.0:
            return True
        if t + 1e-9 < self.next:
            return False
        while self.next <= t + 1e-9:
            self.next += self.period
        return True


def delay_ticks(latency: float, control_dt: float) -> int:
    return int(round(latency / control_dt + 1e-9))


class Tracker:
    def __init__(self, profile, control_dt: float, n: int, rng: np.random.Generator, one_way: bool):
        self.p, self.n, self.rng, self.one_way = profile, n, rng, one_way
        self.slots = _Slots(profile.tracker_rate)
        self.delay = delay_ticks(profile.tracker_latency, control_dt)
        self.queue: deque = deque()
        self.seq = 0
        self.all_visible = np.ones(n, dtype=bool)

    def step(self, k: int, t: float, positions, velocities, yaw, readings, valid) -> list:
        """The (frame, virtual readings or None) pairs delivered at tick k (after capturing, if a slot is due)."""
        if self.slots.due(t):
            self._capture(k, t, positions, velocities, yaw, readings, valid, prime=k == 0)
        out = []
        while self.queue and self.queue[0][0] <= k:
            out.append(self.queue.popleft()[1:])
        return out

    def _capture(self, k, t, positions, velocities, yaw, readings, valid, prime: bool) -> None:
        p, rng, n = self.p, self.rng, self.n
        # The frame at t = 0 is the lab's picture of the start: never lost, every car found.
        if not prime and p.tracker_drop > 0 and rng.random() < p.tracker_drop:
            return
        visible = self.all_visible.copy()
        if not prime and p.tracker_miss > 0:
            visible &= rng.random(n) >= p.tracker_miss
        pos = positions.copy()
        if p.tracker_pos_noise > 0:
            pos += p.tracker_pos_noise * rng.standard_normal((n, 2))
        heading = None
        if yaw is not None:
            heading = yaw.copy()
            if p.tracker_heading_noise > 0:
                heading += p.tracker_heading_noise * rng.standard_normal(n)
        pos[~visible] = np.nan
        if heading is not None:
            heading[~visible] = np.nan
        vel = None
        if p.tracker_velocity:
            vel = velocities.copy()
            vel[~visible] = np.nan
        self.seq += 1
        frame = Frame(self.seq, t, visible, pos, heading, vel)
        virtual = None
        if self.one_way:
            ok = visible if valid is None else visible & valid
            virtual = (ok, np.where(ok, readings, np.nan))
        # Delivered with the start at once (the controller needs a first pose), else after the latency.
        self.queue.append((k if prime else k + self.delay, frame, virtual))


class Uplink:
    def __init__(self, profile, control_dt: float, n: int, rng: np.random.Generator):
        self.p, self.n, self.rng = profile, n, rng
        self.slots = _Slots(profile.radio_rate)
        self.delay = delay_ticks(profile.radio_latency, control_dt)
        self.queue: deque = deque()
        self.all_valid = np.ones(n, dtype=bool)

    def step(self, k: int, t: float, readings, valid) -> list:
        """(t_capture, valid, values) of the readings delivered at tick k."""
        if self.slots.due(t):
            ok = self.all_valid.copy() if valid is None else np.asarray(valid, dtype=bool).copy()
            if self.p.radio_loss > 0:
                ok &= self.rng.random(self.n) >= self.p.radio_loss
            self.queue.append((k + self.delay, t, ok, np.where(ok, readings, np.nan)))
        out = []
        while self.queue and self.queue[0][0] <= k:
            out.append(self.queue.popleft()[1:])
        return out


class Downlink:
    def __init__(self, profile, control_dt: float, n: int, rng: np.random.Generator):
        self.p, self.n, self.rng = profile, n, rng
        self.slots = _Slots(profile.radio_rate)
        self.delay = delay_ticks(profile.radio_latency, control_dt)
        self.queue: deque = deque()
        self.newest = None  # (stamp, forces, steer, throttle) of the newest command the node sent
        self.all_cars = np.ones(n, dtype=bool)

    def offer(self, stamp: float, forces=None, steer=None, throttle=None) -> None:
        """The node's newest command (copied: the radio sends what it was given)."""
        self.newest = (stamp, None if forces is None else forces.copy(), None if steer is None else steer.copy(),
                       None if throttle is None else throttle.copy())

    def step(self, k: int, t: float) -> list:
        """(cars reached, stamp, forces, steer, throttle) of the command packets delivered at tick k."""
        if self.slots.due(t) and self.newest is not None:
            cars = self.all_cars
            if self.p.radio_loss > 0:
                cars = self.rng.random(self.n) >= self.p.radio_loss
            self.queue.append((k + self.delay, cars, *self.newest))
        out = []
        while self.queue and self.queue[0][0] <= k:
            out.append(self.queue.popleft()[1:])
        return out

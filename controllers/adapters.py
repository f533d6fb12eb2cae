"""Adapters: a desired planar force per agent -> one vehicle class's actuator controls.

The swarm algorithm outputs forces (Eq. 11, 15) for a unit-mass point; each vehicle class
turns them into its own controls, so selecting a vehicle never changes the algorithm.
The vehicle file names its adapter (``<custom><text name="swarmsim_adapter" data="..."/>``);
the simulator passes the adapter plain numbers read from the model (``params``) and, each
control step, the measured planar state.

Interface of every adapter class::

    adapter = Adapter(n_agents, params)        # params: dict of floats / arrays, see each class
    adapter(force, vel, yaw, yaw_rate, out)    # (N, 2), (N, 2), (N,) or None, (N,) or None, (N, k)
    adapter.law                                # AdapterLaw: the numbers the compiled law reads

Each class checks its vehicle's numbers once and builds an :class:`AdapterLaw`; the law
itself is one compiled function, :func:`adapt`, which the simulator's compiled loop and
``__call__`` both run, so every vehicle goes through the same machine code.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from controllers import vector_math
from controllers.vector_math import VECTOR_FASTMATH

#: The laws :func:`adapt` knows.
HOLONOMIC, DIFFERENTIAL, HOVERCRAFT, DISCRETE = 0, 1, 2, 3


class AdapterLaw(NamedTuple):
    """One vehicle class's force-to-controls law and its numbers (unused ones 0)."""

    kind: int
    lo: np.ndarray          # (N, k) control limits (the tighter of ctrlrange and forcerange)
    hi: np.ndarray
    mass: float
    damping: float          # physical viscous drag per planar axis (compensated)
    inertia: float          # yaw inertia
    yaw_damping: float
    d: float                # differential: the steered point's distance ahead of the axle
    track: float            # differential: wheel track
    kp: float               # hovercraft: heading loop gains
    kd: float
    hold_speed: float       # hovercraft: below this speed the heading is held
    horizon: float          # discrete car: the planner's look-ahead
    deadband: float         # discrete car: heading error steered as straight


def _law(kind, lo, hi, mass=1.0, damping=0.0, inertia=0.0, yaw_damping=0.0, d=0.0, track=0.0, kp=0.0, kd=0.0,
         hold_speed=0.0, horizon=0.0, deadband=0.0) -> AdapterLaw:
    return AdapterLaw(int(kind), np.ascontiguousarray(lo, dtype=float), np.ascontiguousarray(hi, dtype=float),
                      float(mass), float(damping), float(inertia), float(yaw_damping), float(d), float(track),
                      float(kp), float(kd), float(hold_speed), float(horizon), float(deadband))


def passthrough_law(lo, hi) -> AdapterLaw:
    """The law whose controls are the commands themselves, clipped to the limits (a receiver that
    is handed its servo targets, e.g. by a testbed's radio)."""
    return _law(HOLONOMIC, lo, hi)


class HolonomicAdapter:
    """One force motor per world axis (the point mass): controls = the force, saturated.

    params: ``ctrl_lo``, ``ctrl_hi`` (N, 2) actuator limits; ``mass`` (scales the unit-mass
    force law to the vehicle so it follows the paper's trajectories); ``damping``, the
    vehicle's physical viscous drag per axis, which is compensated so the closed loop obeys
    Eq. 11 exactly when the actuators do not saturate.
    """

    def __init__(self, n_agents: int, params: dict):
        lo = np.broadcast_to(np.asarray(params["ctrl_lo"], dtype=float), (n_agents, 2))
        hi = np.broadcast_to(np.asarray(params["ctrl_hi"], dtype=float), (n_agents, 2))
        gear = np.asarray(params.get("actuator_gear", [[1, 0, 0, 0, 0, 0]] * 2), dtype=float)
        if not (np.allclose(gear[:, 0], 1.0) and not np.any(gear[:, 1:])):
            # The law writes the force as the control: another gear scales every force it asks for.
            raise ValueError(f"holonomic adapter: 'fx' and 'fy' must be force motors of gear 1 (got "
                             f"{gear[:, 0].tolist()}); allowed: gear=\"1\", the control being the force")
        self.law = _law(HOLONOMIC, lo, hi, mass=params.get("mass", 1.0), damping=params.get("damping", 0.0))

    def __call__(self, force, vel, yaw, yaw_rate, out):
        return _call(self.law, force, vel, yaw, yaw_rate, out)


def _limits(params: dict) -> tuple[np.ndarray, np.ndarray]:
    """The tighter of ctrlrange and forcerange per control (gear-1 actuators: force = control)."""
    lo = np.maximum(np.asarray(params["ctrl_lo"], dtype=float), np.asarray(params.get("force_lo", -np.inf), dtype=float))
    hi = np.minimum(np.asarray(params["ctrl_hi"], dtype=float), np.asarray(params.get("force_hi", np.inf), dtype=float))
    return lo, hi


# The per-agent laws are compiled (numba): as numpy they took ~20 small calls, 40-90 µs a
# control step at N = 32; compiled, about 1 µs.

def _zeros(force):
    return np.zeros(force.shape[0])


def _call(law, force, vel, yaw, yaw_rate, out):
    """``adapt`` from Python: a vehicle without a heading passes None for yaw and yaw rate. Returns ``out``."""
    adapt(law, force, vel, _zeros(force) if yaw is None else yaw, _zeros(force) if yaw_rate is None else yaw_rate, out)
    return out


@njit(cache=True)
def _holonomic_law(force, vel, mass, damping, lo, hi, out):
    scaled = mass != 1.0 or damping != 0.0
    for i in range(force.shape[0]):
        for j in range(2):
            u = force[i, j]
            if scaled:
                u = u * mass + damping * vel[i, j]
            out[i, j] = min(max(u, lo[i, j]), hi[i, j])

@njit(cache=True, inline="always")
def _joint_scale(u0, u1, lo0, hi0, lo1, hi1):
    """Largest s in (0, 1] with lo <= s u <= hi for both components (limits straddle 0)."""
    s = 1.0
    if u0 > hi0:
        s = min(s, hi0 / u0)
    elif u0 < lo0:
        s = min(s, lo0 / u0)
    if u1 > hi1:
        s = min(s, hi1 / u1)
    elif u1 < lo1:
        s = min(s, lo1 / u1)
    return s


@njit(cache=True, inline="always")
def _clamp(x, lo, hi):
    return min(max(x, lo), hi)  # after scaling, only rounding is left to clamp (1 ulp)


# The laws below are loops over agents that LLVM vectorises (``controllers.vector_math``'s sin, cos
# and atan2, selections for the limits); error_model "numpy": no check for a division by zero that
# cannot happen (d > 0; a limit is divided by a component only when that component exceeds it).
@njit(cache=True, fastmath=VECTOR_FASTMATH, error_model="numpy")
def _differential_law(force, vel, yaw, rate, mass, inertia, damping, yaw_damping, d, track, lo, hi, out):
    for i in range(force.shape[0]):
        s, c = vector_math.sincos(yaw[i])
        w = rate[i]
        ah = force[i, 0] * c + force[i, 1] * s          # a.h
        an = force[i, 1] * c - force[i, 0] * s          # a.n
        v = vel[i, 0] * c + vel[i, 1] * s              # forward speed (the site's velocity differs along n only)
        f = mass * (ah + d * w * w) + damping * v
        tau = inertia * (an - v * w) / d + yaw_damping * w
        left, right = 0.5 * f - tau / track, 0.5 * f + tau / track
        k = _joint_scale(left, right, lo[i, 0], hi[i, 0], lo[i, 1], hi[i, 1])
        out[i, 0] = _clamp(k * left, lo[i, 0], hi[i, 0])
        out[i, 1] = _clamp(k * right, lo[i, 1], hi[i, 1])


@njit(cache=True, fastmath=VECTOR_FASTMATH, error_model="numpy")
def _hovercraft_law(force, vel, yaw, rate, mass, inertia, damping, yaw_damping, kp, kd, hold_speed, lo, hi, out):
    for i in range(force.shape[0]):
        s, c = vector_math.sincos(yaw[i])
        w = rate[i]
        ux = mass * force[i, 0] + damping * vel[i, 0]
        uy = mass * force[i, 1] + damping * vel[i, 1]
        surge, sway = ux * c + uy * s, uy * c - ux * s
        k = _joint_scale(surge, sway, lo[i, 0], hi[i, 0], lo[i, 1], hi[i, 1])
        out[i, 0] = _clamp(k * surge, lo[i, 0], hi[i, 0])
        out[i, 1] = _clamp(k * sway, lo[i, 1], hi[i, 1])
        # the heading error to the velocity's direction, wrapped to (-pi, pi]: the angle from
        # heading (c, s) to the velocity, one atan2 of their cross and dot products
        vx, vy = vel[i, 0], vel[i, 1]
        err = vector_math.atan2(c * vy - s * vx, c * vx + s * vy)
        err = err if vx * vx + vy * vy > hold_speed * hold_speed else 0.0
        tau = inertia * (kp * err - kd * w) + yaw_damping * w
        out[i, 2] = _clamp(tau, lo[i, 2], hi[i, 2])


class DifferentialDriveAdapter:
    """Two wheel forces (``left``, ``right``) of a nonholonomic car: feedback linearisation.

    The car's axle centre p (the ``base`` origin, on the yaw axis) moves only along its
    heading h = (cos t, sin t), at speed v; n = (-sin t, cos t); w is the yaw rate. A point
    P = p + d h a distance d > 0 ahead of the axle (the car's ``sensor`` site, so P is the
    point whose position and velocity the controller is given) has

        P'' = (v' - d w^2) h + (v w + d w') n.

    With the car's dynamics m v' = F - c v (F: the two wheel forces; c: the slide joints'
    damping, rolling resistance) and I w' = tau - c_w w (tau = (F_right - F_left) b / 2; b:
    the track; I: yaw inertia about the axle; c_w: yaw damping), asking P'' = a, the force law's
    output for a unit-mass point, gives

        F   = m (a.h + d w^2) + c v
        tau = I (a.n - v w) / d + c_w w
        F_right = F / 2 + tau / b,   F_left = F / 2 - tau / b,

    so that P obeys Eq. 11 exactly while no wheel saturates; the heading then trails P's
    velocity like a towed trailer (its zero dynamics are stable for d > 0). When a wheel
    would exceed its limit (the tighter of ctrlrange and forcerange), both wheel forces are
    scaled by the same factor: F and tau keep their ratio, so the car turns the same way.

    params: ``ctrl_lo``/``ctrl_hi`` and ``force_lo``/``force_hi`` (N, 2); ``mass``; ``damping``;
    ``yaw_inertia``; ``yaw_damping``; ``sensor_offset`` (d, 0): the sensor site on the car's
    centre line, ahead of the axle; ``actuator_site_pos`` (2, 3): the wheel sites (the track b
    is their y distance); ``actuator_gear`` (2, 6): both along the heading.
    """

    def __init__(self, n_agents: int, params: dict):
        self.lo, self.hi = _limits(params)
        if np.any(self.lo > 0) or np.any(self.hi < 0):
            raise ValueError("differential adapter: wheel limits must allow zero force")
        self.mass = float(params["mass"])
        self.inertia = float(params["yaw_inertia"])
        self.damping = float(params.get("damping", 0.0))
        self.yaw_damping = float(params.get("yaw_damping", 0.0))
        d, lateral = (float(x) for x in params["sensor_offset"])
        if not d > 0 or abs(lateral) > 1e-9:
            raise ValueError(f"differential adapter: the sensor site must lie on the car's centre line ahead of the "
                             f"axle (offset (d, 0) with d > 0); got ({d:g}, {lateral:g})")
        self.d = d
        com = np.asarray(params.get("com_offset", (0.0, 0.0)), dtype=float)
        if np.any(np.abs(com) > 1e-6):
            raise ValueError(f"differential adapter: the centre of mass of 'base' must lie on the axle (its origin); "
                             f"got ({com[0]:g}, {com[1]:g})")
        sites = np.asarray(params["actuator_site_pos"], dtype=float)
        gear = np.asarray(params["actuator_gear"], dtype=float)
        if sites.shape[0] != 2 or np.any(np.isnan(sites)) or not np.allclose(gear[:, :3], [[1, 0, 0], [1, 0, 0]]) \
                or np.any(gear[:, 3:]):
            raise ValueError("differential adapter: 'left' and 'right' must be site actuators pushing along the heading; "
                             "allowed: gear=\"1 0 0 0 0 0\" on both")
        self.track = float(sites[0, 1] - sites[1, 1])
        if not self.track > 0:
            raise ValueError(f"differential adapter: the 'left' wheel site must be left of the 'right' one (track {self.track:g})")
        self.law = _law(DIFFERENTIAL, np.broadcast_to(self.lo, (n_agents, 2)), np.broadcast_to(self.hi, (n_agents, 2)),
                        mass=self.mass, damping=self.damping, inertia=self.inertia, yaw_damping=self.yaw_damping,
                        d=self.d, track=self.track)

    def __call__(self, force, vel, yaw, yaw_rate, out):
        return _call(self.law, force, vel, yaw, yaw_rate, out)


class HovercraftAdapter:
    """Body-fixed thrusters (``surge``, ``sway``) and a yaw moment (``turn``) of a hovercraft.

    Translation: the thrust that makes the craft (mass m, linear drag c per axis, both
    physical in the model) follow the force law's unit-mass output a is u = m a + c v in the
    world frame; it is rotated into the body frame (surge along the heading, sway across)
    and, when either thruster would exceed its limit, both are scaled by the same factor, so
    the thrust keeps its direction and only its magnitude saturates.

    Heading: the strong rear fan (surge) should do most of the work, so the craft is turned
    to face its velocity (weathervaning; below ``hold_speed`` the heading is held), with a
    critically damped PD law on the yaw moment, the model's yaw damping compensated:
    tau = I (kp e - kd w) + c_w w, clipped to the turn limit; e is the wrapped heading error.

    params: ``ctrl_lo``/``ctrl_hi``, ``force_lo``/``force_hi`` (N, 3); ``mass``; ``damping``;
    ``yaw_inertia``; ``yaw_damping``; ``actuator_gear`` (surge along body x, sway along body y).
    """

    #: Heading loop natural frequency (rad per time unit) and damping ratio 1: kp = wn^2, kd = 2 wn.
    wn = 5.0
    hold_speed = 0.2

    def __init__(self, n_agents: int, params: dict):
        self.lo, self.hi = _limits(params)
        if np.any(self.lo > 0) or np.any(self.hi < 0):
            raise ValueError("hovercraft adapter: thruster limits must allow zero thrust")
        gear = np.asarray(params["actuator_gear"], dtype=float)
        if not (np.allclose(gear[0], [1, 0, 0, 0, 0, 0]) and np.allclose(gear[1], [0, 1, 0, 0, 0, 0])):
            raise ValueError("hovercraft adapter: 'surge' must push along the heading and 'sway' across it; allowed: "
                             "gear=\"1 0 0 0 0 0\" on surge, gear=\"0 1 0 0 0 0\" on sway")
        self.mass = float(params["mass"])
        self.damping = float(params.get("damping", 0.0))
        self.inertia = float(params["yaw_inertia"])
        self.yaw_damping = float(params.get("yaw_damping", 0.0))
        self.kp, self.kd = self.wn ** 2, 2.0 * self.wn
        self.law = _law(HOVERCRAFT, np.broadcast_to(self.lo, (n_agents, 3)), np.broadcast_to(self.hi, (n_agents, 3)),
                        mass=self.mass, damping=self.damping, inertia=self.inertia, yaw_damping=self.yaw_damping,
                        kp=self.kp, kd=self.kd, hold_speed=self.hold_speed)

    def __call__(self, force, vel, yaw, yaw_rate, out):
        return _call(self.law, force, vel, yaw, yaw_rate, out)


@njit(cache=True, inline="always")
def _discrete_command(fx, fy, vx, vy, yaw, horizon, speed, deadband):
    """One car's planner law: (steer in -1, 0, 1; throttle 0 or 1) for the force (fx, fy)."""
    wx = vx + horizon * fx      # the velocity the force law asks for, a horizon ahead
    wy = vy + horizon * fy
    throttle = 1 if math.hypot(wx, wy) >= 0.5 * speed else 0
    err = (math.atan2(wy, wx) - yaw + math.pi) % (2.0 * math.pi) - math.pi
    steer = 1 if err > deadband else (-1 if err < -deadband else 0)
    return steer, throttle


@njit(cache=True)
def _discrete_law(force, vel, yaw, horizon, speed, deadband, steer, throttle):
    for i in range(force.shape[0]):
        steer[i], throttle[i] = _discrete_command(force[i, 0], force[i, 1], vel[i, 0], vel[i, 1], yaw[i], horizon,
                                                  speed[i], deadband)


@njit(cache=True, inline="always")
def _discrete_servos(steer, throttle, speed, turn_rate):
    """One car's receiver: drive = throttle V, steer = steer W throttle (a stopped car's steering turns nothing)."""
    return throttle * speed, steer * throttle * turn_rate


@njit(cache=True)
def _discrete_receiver(steer, throttle, speed, turn_rate, out):
    for i in range(out.shape[0]):
        out[i, 0], out[i, 1] = _discrete_servos(steer[i], throttle[i], speed[i], turn_rate[i])


@njit(cache=True)
def _discrete_controls(force, vel, yaw, law, out):
    """Planner and receiver of the discrete car in one (DiscreteSteeringAdapter.__call__)."""
    for i in range(force.shape[0]):
        steer, throttle = _discrete_command(force[i, 0], force[i, 1], vel[i, 0], vel[i, 1], yaw[i], law.horizon,
                                            law.hi[i, 0], law.deadband)
        out[i, 0], out[i, 1] = _discrete_servos(steer, throttle, law.hi[i, 0], law.hi[i, 1])


@njit(cache=True)
def adapt(law, force, vel, yaw, yaw_rate, out):
    """Controls (N, k) of the vehicles of ``law`` for the desired unit-mass forces (N, 2), into ``out``.

    Returns nothing: it is cached compiled without reference counting (the step's
    ``_nrt=False``), and an array it returned to a caller that counts references (any plain
    ``@njit`` function) would be released by that caller, which never owned it."""
    if law.kind == DISCRETE:
        _discrete_controls(force, vel, yaw, law, out)
        return
    if law.kind == DIFFERENTIAL:
        _differential_law(force, vel, yaw, yaw_rate, law.mass, law.inertia, law.damping, law.yaw_damping,
                          law.d, law.track, law.lo, law.hi, out)
        return
    if law.kind == HOVERCRAFT:
        _hovercraft_law(force, vel, yaw, yaw_rate, law.mass, law.inertia, law.damping, law.yaw_damping,
                        law.kp, law.kd, law.hold_speed, law.lo, law.hi, out)
        return
    _holonomic_law(force, vel, law.mass, law.damping, law.lo, law.hi, out)


class DiscreteSteeringAdapter:
    """A generation-1 micro-car: three steering states and one speed (issue 16; ``drive``, ``steer``).

    The car (models/vehicles/microcar_gen1) has a forward-speed servo ``drive`` at its rear
    axle, whose control is the target speed: 0 or the car's single speed V (the top of its
    ctrlrange), and a yaw-rate servo ``steer``, whose control is the target yaw rate: -W, 0 or
    W (the top of its ctrlrange: the turn rate at speed V with the steering at full lock, a
    turning radius V / W); the rear tyre stops it moving sideways.

    The command is split in two, because on a testbed the halves run in different places:

    - :meth:`command`, the planner law (off-board, on the tracked pose): the velocity the
      force law asks for a short horizon T ahead, w = v + T a, with T = 0.25, the inverse of
      the halt brake's gain, so that the halt command -4 v asks for w = 0, a stop. Throttle
      1 when |w| >= V / 2, else 0 (stop); steer +1 (left) or -1 (right) by the sign of w's
      bearing against the car's heading, 0 (straight) within the dead band 0.1 rad (the
      heading turns W dt = 0.2 rad per control step at full lock).
    - :meth:`actuate`, the car's receiver: drive = throttle V, steer = steer W throttle (a
      stopped car's steering turns nothing).

    ``__call__`` does both, on the simulator's state (an in-process run without a testbed).
    params: ``ctrl_lo``/``ctrl_hi`` (N, 2): drive in [0, V] with V > 0, steer in [-W, W] with W > 0.
    """

    horizon = 0.25
    deadband = 0.1

    def __init__(self, n_agents: int, params: dict):
        lo = np.broadcast_to(np.asarray(params["ctrl_lo"], dtype=float), (n_agents, 2))
        hi = np.broadcast_to(np.asarray(params["ctrl_hi"], dtype=float), (n_agents, 2))
        if np.any(lo[:, 0] != 0) or not np.all(np.isfinite(hi)) or np.any(hi <= 0) or np.any(lo[:, 1] != -hi[:, 1]):
            raise ValueError("discrete steering adapter: 'drive' needs ctrlrange 0 V and 'steer' ctrlrange -W W "
                             "with V, W > 0 (the single speed and the full-lock turn rate)")
        self.speed = np.ascontiguousarray(hi[:, 0])
        self.turn_rate = np.ascontiguousarray(hi[:, 1])
        self.law = _law(DISCRETE, lo, hi, horizon=self.horizon, deadband=self.deadband)
        self._steer = np.zeros(n_agents, dtype=np.int8)
        self._throttle = np.zeros(n_agents, dtype=np.uint8)

    def command(self, force, vel, yaw, steer, throttle):
        """The planner law: steer (N,) int8 in -1, 0, 1 and throttle (N,) uint8 in 0, 1, written in place."""
        _discrete_law(force, vel, yaw, self.horizon, self.speed, self.deadband, steer, throttle)
        return steer, throttle

    def actuate(self, steer, throttle, out):
        """The receiver: the servos' targets (N, 2) from steer and throttle."""
        _discrete_receiver(np.ascontiguousarray(steer), np.ascontiguousarray(throttle), self.speed, self.turn_rate,
                           out)
        return out

    def __call__(self, force, vel, yaw, yaw_rate, out):
        return _call(self.law, force, vel, yaw, yaw_rate, out)


ADAPTERS = {"holonomic": HolonomicAdapter, "differential": DifferentialDriveAdapter, "hovercraft": HovercraftAdapter,
            "discrete_steering": DiscreteSteeringAdapter}

"""The on-board algorithm of the paper for a set of swarms, callable from plain Python.

``SwarmController.compute_action(t, positions, velocities, readings, valid)`` is all a
vehicle fleet needs: positions and velocities from any tracker (MuJoCo here, a camera
system on a testbed), raw sensor readings (``valid`` False where a reading was lost), and
out come the desired planar force per agent and the registrations decided this step. It
never sees the targets. Each call runs the compiled :func:`controllers.step.control_step`
on the controller's :class:`~controllers.state.ControlState` (the simulator's own loop runs
that same step on the same state inside its compiled loop).

Failed agents (:meth:`SwarmController.fail_agents`) are excluded from everything: their
force is zero, they give no readings, cast no vote in the consensus (whose threshold is
then the fraction p of the swarm's *working* agents), and are left out of their swarm's
centre, radius and force law. A reading that is missing (lost, or of a failed agent) is
never treated as zero: the filters skip it and it adds no sample to a register.

Parameter objects are read by attribute (``swarmsim.config`` passes its dataclasses; a
testbed can pass anything with the same fields), so this module imports no simulator.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controllers.signal_model import CUT_GAUSSIAN
from controllers.state import (LOCATING, ROOM_OK, SEARCHING, ControlParams, ControlState, fail_agents, grow_state,
                               make_params, new_state, room_for_step)
from controllers.step import control_step, reset_swarms

__all__ = ["LOCATING", "SEARCHING", "Registration", "SwarmController"]


@dataclass
class Registration:
    """A target position a swarm has registered (Section 4)."""

    time: float
    swarm: int
    x: float
    y: float


class SwarmController:
    """Filters, phases, locating and the force law for every swarm of a fleet."""

    #: Uniform doubles drawn from the Generator at a time.
    RANDOM_BLOCK = 4096

    def __init__(self, swarm_of_agent: np.ndarray, regions: np.ndarray, swarm, search, locating, filters,
                 signal_peak: float, signal_width: float, sensing_radius: float, rng: np.random.Generator,
                 signal_profile: int = CUT_GAUSSIAN):
        params = make_params(swarm_of_agent, regions, swarm, search, locating, filters, signal_peak, signal_width,
                             sensing_radius, signal_profile)
        self._setup(params, rng)

    @classmethod
    def from_params(cls, params: ControlParams, rng: np.random.Generator) -> "SwarmController":
        """A controller of given parameters (e.g. ``state.params_from_message`` of a testbed's message)."""
        self = cls.__new__(cls)
        self._setup(params, rng)
        return self

    def _setup(self, params: ControlParams, rng: np.random.Generator) -> None:
        self.params = params
        self.rng = rng
        self.state = new_state(params)
        self.n_agents, self.n_swarms = params.n_agents, params.n_swarms
        self.forces = np.zeros((self.n_agents, 2))
        self._all_valid = np.ones(self.n_agents, dtype=bool)
        self._registrations: list[Registration] = []
        self._version = 0

    # -- set-up -------------------------------------------------------------------------
    def ensure_room(self) -> None:
        """Grow the state until one more control step has every resource it may need."""
        while (need := room_for_step(self.params, self.state)) != ROOM_OK:
            self.state = grow_state(self.state, need, self.rng, self.RANDOM_BLOCK)

    def reset(self, t: float = 0.0, heading_angle: float | None = None) -> None:
        """Start every swarm searching along a random (or the given) heading with a fresh flight time."""
        self.ensure_room()
        reset_swarms(t, 0.0 if heading_angle is None else float(heading_angle), heading_angle is not None,
                     self.params, self.state)

    def fail_agents(self, failed: np.ndarray) -> None:
        """Agents where ``failed`` (N,) is True stop for good (``controllers.state.fail_agents``)."""
        fail_agents(self.params, self.state, failed)

    # -- the per-step entry point --------------------------------------------------------
    def compute_action(self, t: float, positions: np.ndarray, velocities: np.ndarray, readings: np.ndarray,
                       valid: np.ndarray | None = None) -> np.ndarray:
        """Desired planar force (N, 2) for every agent; new registrations go to :attr:`registrations`.

        ``valid`` (N,) bool: False where an agent's reading is missing (None: all present).
        """
        self.ensure_room()
        control_step(float(t), np.ascontiguousarray(positions, dtype=float),
                     np.ascontiguousarray(velocities, dtype=float), np.ascontiguousarray(readings, dtype=float),
                     self._all_valid if valid is None else np.ascontiguousarray(valid, dtype=bool),
                     self.params, self.state, self.forces)
        return self.forces

    # -- views ------------------------------------------------------------------------------
    @property
    def registrations(self) -> list[Registration]:
        """Every registration so far, in order (a refined one at its refined position)."""
        st = self.state
        version = int(st.reg_version[0])
        if version != self._version:
            n = int(st.n_registered[0])
            self._registrations = [Registration(time=float(st.reg_time[k]), swarm=int(st.reg_swarm[k]),
                                                x=float(st.registered[k, 0]), y=float(st.registered[k, 1]))
                                   for k in range(n)]
            self._version = version
        return self._registrations

    @property
    def registered(self) -> np.ndarray:
        return self.state.registered[:int(self.state.n_registered[0])]

    @property
    def any_failed(self) -> bool:
        return not bool(self.state.working.all())

    @property
    def locating_mask(self) -> np.ndarray:
        return self.state.phase == LOCATING

    def __getattr__(self, name: str):
        # The state's arrays read as attributes (kalman_f, status_b, heading, centre, estimate, phase, ...).
        state = self.__dict__.get("state")
        if state is not None and name in ControlState._fields:
            return getattr(state, name)
        raise AttributeError(name)


"""The whole per-step controller of ``SwarmController`` as one numba kernel (the compiled path).

:func:`control_step` does, in one compiled call, what ``SwarmController.compute_action``
does on its fast path for a fleet with every reading present and no failed agent: Eq. 20,
the Kalman and CUSUM filters, the consensus switch, the locating phase (the common
register, Eq. 19 by ``fused.fit_target``, the stabilisation monitor, registration with
the duplicate guard, the lost and cap rules, the return to search), the Lévy turns and
turns back inward, and the force law of Eq. 11-12 / 15-16. It gives the same numbers as
``compute_action`` (tests/test_compiled_loop.py), so a loop that calls it every step (the
simulator's ``swarmsim.loop.stepper``, or a testbed's) runs the paper's algorithm without
returning to Python.

Its state is plain arrays (:class:`CompiledState` builds them from a controller and writes
them back). Random numbers come from a block of uniform doubles drawn ahead from the
controller's Generator (``rng.random(K)``): every draw of the Python path is a uniform
double (``rng.uniform(lo, hi)`` is ``lo + (hi - lo) u``, ``rng.random()`` is ``u``), taken
in the same order, so the same numbers. The caller keeps enough of them, and room in the
registers, before each step (:func:`room_for_step`).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from controllers.controller import LOCATING, SEARCHING, Registration
from controllers.fused import append_sensing, filter_step, fit_target, steer_step
from controllers.locating import MIN_SPREAD_FRACTION
from controllers.swarming import swarm_forces


class ControlConstants(NamedTuple):
    """Every scalar parameter :func:`control_step` reads (from the controller's parameter objects)."""

    peak: float
    width: float
    rs: float
    Q: float
    R: float
    B: float
    U_bar: float
    L_bar: float
    alpha: float
    beta: float
    C_r: float
    l_r: float
    C_a: float
    l_a: float
    C_o: float
    C_c: float
    heading_gain: float
    halt_gain: float
    halt_time: float
    speed: float
    mu: float
    min_flight: float
    wall_margin: float
    region_margin: float
    min_samples: int
    window: int
    tolerance: float
    estimate_interval: float
    lost_timeout: float
    max_duration: float
    duplicate_radius: float
    min_spread_fraction: float


#: Uniform doubles one step can take at most, per swarm: a return to search (heading and
#: flight time) and a Lévy turn (angle and flight time).
RANDOM_PER_SWARM_STEP = 4


@njit(cache=True)
def room_for_step(n_swarms, rand_pos, rand_len, reg_size, reg_capacity, starts, n_registered, registered_capacity):
    """0 if one more :func:`control_step` has every resource it may need; else 1 (more random
    numbers), 2 (a register could overflow) or 3 (the list of registered targets could)."""
    if rand_pos + RANDOM_PER_SWARM_STEP * n_swarms > rand_len:
        return 1
    for s in range(n_swarms):
        if reg_size[s] + (starts[s + 1] - starts[s]) > reg_capacity:
            return 2
    if n_registered + n_swarms > registered_capacity:
        return 3
    return 0


@njit(cache=True)
def _stand_in_estimate(s, positions, starts, status_b, centre, estimate):
    """Before Eq. 19 has a solution: the mean position of the swarm's agents at b = 1."""
    a = starts[s]
    b = starts[s + 1]
    k = 0
    sx = 0.0
    sy = 0.0
    for i in range(a, b):
        if status_b[i] == 1:
            sx += positions[i, 0]
            sy += positions[i, 1]
            k += 1
    if k > 0:
        estimate[s, 0] = sx / k
        estimate[s, 1] = sy / k
    else:
        estimate[s, 0] = centre[s, 0]
        estimate[s, 1] = centre[s, 1]


@njit(cache=True)
def _estimates_agree(recent, s, window, tolerance):
    """``locating.estimates_agree``: every one of the window's estimates within ``tolerance`` of their mean."""
    mx = recent[s, 0, 0]
    my = recent[s, 0, 1]
    for j in range(1, window):
        mx += recent[s, j, 0]
        my += recent[s, j, 1]
    mx /= window
    my /= window
    for j in range(window):
        if not math.hypot(recent[s, j, 0] - mx, recent[s, j, 1] - my) <= tolerance:
            return False
    return True


@njit(cache=True)
def control_step(t, positions, velocities, readings, c, starts, regions, wall_side, consensus_count,
                 min_contributors, kalman_f, kalman_P, cusum_U, cusum_L, status_b, corrected, contributed, phase,
                 heading, next_turn, alpha, C_o, C_c, steer_gain, brake_gain, estimate, estimate_for_force,
                 phase_start, last_seen, next_estimate, centre, radius, count, mon_recent, mon_count, mon_next,
                 mon_start, reg_pos, reg_val, reg_size, registered, n_registered, reg_time, reg_swarm, rand,
                 rand_pos, valid, scratch, lm_work, forces):
    """One control step of every swarm (``SwarmController.compute_action``), in place.

    ``c``: :class:`ControlConstants`. Per-agent arrays (N,): filters, ``status_b``,
    ``contributed``; per-swarm arrays (S,) / (S, 2): phase and force-law coefficients,
    monitor state (``mon_recent`` (S, window, 2), ``mon_count``, ``mon_next``,
    ``mon_start``), registers ``reg_pos`` (S, capacity, 2), ``reg_val``, ``reg_size``;
    ``registered`` (capacity, 2) with ``reg_time`` and ``reg_swarm``, the first
    ``n_registered[0]`` filled; ``rand`` the block of uniform doubles, next at
    ``rand_pos[0]``. Writes the forces (N, 2) into ``forces``; returns the number of
    registrations made this step.
    """
    n_swarms = phase.shape[0]
    nreg = n_registered[0]
    # Eq. 20, Kalman, CUSUM, swarm centres and radii, counts of agents at b = 1.
    entering, busy = filter_step(positions, readings, registered[:nreg], c.peak, c.width, c.rs, kalman_f,
                                 kalman_P, cusum_U, cusum_L, status_b, c.Q, c.R, c.B, c.U_bar, c.L_bar, valid,
                                 starts, phase, consensus_count, scratch, corrected, centre, radius, count)
    if entering:  # consensus (Section 3.3): halt and locate, Eq. 15-16 coefficients
        for s in range(n_swarms):
            if phase[s] == SEARCHING and count[s] >= consensus_count[s]:
                phase[s] = LOCATING
                alpha[s] = 0.0
                C_o[s] = 0.0
                steer_gain[s] = 0.0
                C_c[s] = c.C_c
                brake_gain[s] = c.halt_gain
                phase_start[s] = t
                last_seen[s] = t
                next_estimate[s] = t + c.estimate_interval
                mon_count[s] = 0
                mon_next[s] = 0
                mon_start[s] = t
                reg_size[s] = 0
                for i in range(starts[s], starts[s + 1]):
                    contributed[i] = False
                _stand_in_estimate(s, positions, starts, status_b, centre, estimate)
    made = 0
    if entering or busy:
        for s in range(n_swarms):
            if phase[s] != LOCATING:
                continue
            a = starts[s]
            b = starts[s + 1]
            if t - phase_start[s] >= c.halt_time:
                brake_gain[s] = 0.0
            n_sensing, size = append_sensing(status_b, a, b, positions, kalman_f, reg_pos[s], reg_val[s],
                                             reg_size[s], contributed)
            reg_size[s] = size
            if n_sensing:
                last_seen[s] = t
            if t >= next_estimate[s]:
                next_estimate[s] = t + c.estimate_interval
                had_latest = mon_count[s] > 0
                if size >= 3:
                    ok, y0, y1, _, _ = fit_target(reg_pos[s], reg_val[s], size, c.peak, c.width, c.rs, False, 0.0,
                                                  0.0, c.min_spread_fraction, lm_work)
                    if ok and math.isfinite(y0) and math.isfinite(y1):  # StabilisationMonitor.record
                        j = mon_next[s]
                        mon_recent[s, j, 0] = y0
                        mon_recent[s, j, 1] = y1
                        mon_next[s] = (j + 1) % c.window
                        mon_count[s] = min(mon_count[s] + 1, c.window)
                    else:
                        mon_count[s] = 0
                    if ok:
                        estimate[s, 0] = y0
                        estimate[s, 1] = y1
                if not had_latest and mon_count[s] == 0:
                    _stand_in_estimate(s, positions, starts, status_b, centre, estimate)
            # StabilisationMonitor.verdict: 1 located, 2 lost, 3 timed out, 0 continue.
            verdict = 0
            if size >= c.min_samples and mon_count[s] >= c.window and _estimates_agree(mon_recent, s, c.window,
                                                                                          c.tolerance):
                verdict = 1
            elif t - last_seen[s] >= c.lost_timeout:
                verdict = 2
            elif t - mon_start[s] >= c.max_duration:
                verdict = 3
            if verdict == 1:
                contributors = 0
                for i in range(a, b):
                    if contributed[i]:
                        contributors += 1
                if contributors < min_contributors[s]:
                    verdict = 0  # one or two agents' samples cannot triangulate
            if verdict == 1:
                j = (mon_next[s] - 1) % c.window
                y0 = mon_recent[s, j, 0]
                y1 = mon_recent[s, j, 1]
                duplicate = False
                if nreg:
                    nearest = np.inf
                    for k in range(nreg):
                        dx = registered[k, 0] - y0
                        dy = registered[k, 1] - y1
                        d = math.sqrt(dx * dx + dy * dy)
                        if d < nearest or np.isnan(d):
                            nearest = d
                    duplicate = nearest < c.duplicate_radius
                if not duplicate:
                    registered[nreg, 0] = y0
                    registered[nreg, 1] = y1
                    reg_time[nreg] = t
                    reg_swarm[nreg] = s
                    nreg += 1
                    n_registered[0] = nreg
                    made += 1
            if verdict != 0:  # back to searching: Eq. 11 restored, CUSUM reset, a new heading
                phase[s] = SEARCHING
                alpha[s] = c.alpha
                C_o[s] = c.C_o
                steer_gain[s] = c.heading_gain
                C_c[s] = 0.0
                brake_gain[s] = 0.0
                estimate[s, 0] = np.nan
                estimate[s, 1] = np.nan
                reg_size[s] = 0
                for i in range(a, b):
                    cusum_U[i] = 0.0
                    cusum_L[i] = 0.0
                    status_b[i] = 0
                p = rand_pos[0]
                angle = -np.pi + (np.pi - -np.pi) * rand[p]
                heading[s, 0] = np.cos(angle)
                heading[s, 1] = np.sin(angle)
                u = 1.0 - rand[p + 1]
                next_turn[s] = t + c.min_flight * u ** (-1.0 / (c.mu - 1.0))
                rand_pos[0] = p + 2
    # Lévy turns (Eq. 13), then the turn back inward and the NaN-free estimates.
    due = steer_step(t, phase, next_turn, heading, centre, radius, regions, wall_side, c.wall_margin,
                     c.region_margin, estimate, estimate_for_force)
    if due:
        # SwarmController._levy_turns: all the angles, then all the flight times.
        p = rand_pos[0]
        k = 0
        for s in range(n_swarms):
            if phase[s] == SEARCHING and t >= next_turn[s]:
                angle = -np.pi + (np.pi - -np.pi) * rand[p + k]
                cs = np.cos(angle)
                sn = np.sin(angle)
                hx = heading[s, 0]
                hy = heading[s, 1]
                heading[s, 0] = cs * hx - sn * hy
                heading[s, 1] = sn * hx + cs * hy
                k += 1
        k2 = 0
        for s in range(n_swarms):
            if phase[s] == SEARCHING and t >= next_turn[s]:
                u = 1.0 - rand[p + k + k2]
                next_turn[s] = t + c.min_flight * u ** (-1.0 / (c.mu - 1.0))
                k2 += 1
        rand_pos[0] = p + k + k2
        steer_step(t, phase, next_turn, heading, centre, radius, regions, wall_side, c.wall_margin,
                   c.region_margin, estimate, estimate_for_force)
    swarm_forces(positions, velocities, starts, alpha, C_o, C_c, estimate_for_force, heading, steer_gain,
                 brake_gain, c.beta, c.C_r, c.l_r, c.C_a, c.l_a, c.speed, forces)
    return made


class CompiledState:
    """A ``SwarmController``'s state as the arrays :func:`control_step` works on, and back.

    Filter, phase and force-law arrays are the controller's own (shared, updated in place);
    the registers, monitors and registered targets are copied into fixed-capacity arrays
    here, grown on demand (:meth:`grow`), and written back by :meth:`write_back`.
    """

    def __init__(self, controller, random_block: int = 4096, register_capacity: int = 1024,
                 registered_capacity: int = 256):
        ctl = controller
        if ctl.any_failed:
            raise ValueError("the compiled controller step has no failed agents (use compute_action)")
        self.ctl = ctl
        sp, se, lo, f = ctl.swarm_params, ctl.search, ctl.locating, ctl.filters
        self.constants = ControlConstants(
            peak=float(ctl.peak), width=float(ctl.width), rs=float(ctl.rs), Q=float(f.Q), R=float(f.R),
            B=float(f.B), U_bar=float(f.U_bar), L_bar=float(f.L_bar), alpha=float(sp.alpha), beta=float(sp.beta),
            C_r=float(sp.C_r), l_r=float(sp.l_r), C_a=float(sp.C_a), l_a=float(sp.l_a), C_o=float(sp.C_o),
            C_c=float(sp.C_c), heading_gain=float(sp.heading_gain), halt_gain=float(sp.halt_gain),
            halt_time=float(sp.halt_time), speed=float(ctl.speed), mu=float(se.mu), min_flight=float(se.min_flight),
            wall_margin=float(se.wall_margin), region_margin=float(se.region_margin),
            min_samples=int(lo.min_samples), window=int(lo.window), tolerance=float(lo.tolerance),
            estimate_interval=float(lo.estimate_interval), lost_timeout=float(lo.lost_timeout),
            max_duration=float(lo.max_duration), duplicate_radius=float(lo.duplicate_radius),
            min_spread_fraction=float(MIN_SPREAD_FRACTION))
        s, w = ctl.n_swarms, int(lo.window)
        self.mon_recent = np.zeros((s, w, 2))
        self.mon_count = np.zeros(s, dtype=np.int64)
        self.mon_next = np.zeros(s, dtype=np.int64)
        self.mon_start = np.zeros(s)
        for k, m in enumerate(ctl.monitors):
            self.mon_recent[k] = m._recent
            self.mon_count[k], self.mon_next[k], self.mon_start[k] = m._count, m._next, m._started_at
        capacity = max(register_capacity, max(len(r) for r in ctl.registers) + int(ctl.agents_per_swarm.max()))
        self.reg_pos = np.zeros((s, capacity, 2))
        self.reg_val = np.zeros((s, capacity))
        self.reg_size = np.zeros(s, dtype=np.int64)
        for k, r in enumerate(ctl.registers):
            self.reg_pos[k, :len(r)] = r.positions
            self.reg_val[k, :len(r)] = r.values
            self.reg_size[k] = len(r)
        n0 = len(ctl.registered)
        capacity = max(registered_capacity, n0 + s)
        self.registered = np.zeros((capacity, 2))
        self.registered[:n0] = ctl.registered
        self.reg_time = np.zeros(capacity)
        self.reg_swarm = np.zeros(capacity, dtype=np.int64)
        self.n_registered = np.array([n0], dtype=np.int64)
        self.n_written = n0  # registrations already in ctl.registrations
        # Doubles drawn ahead from the controller's Generator; write_back rewinds it to just
        # after the ones used, as if each had been drawn when needed.
        self.random_block = random_block
        self.rand = np.zeros(0)
        self.rand_pos = np.zeros(1, dtype=np.int64)
        self._rng_state = ctl.rng.bit_generator.state
        self._drawn = 0
        self.valid = np.ones(ctl.n_agents, dtype=bool)
        self.scratch = np.zeros(capacity)
        self.lm_work = np.zeros(10)

    def args(self) -> tuple:
        """The arguments of :func:`control_step` after (t, positions, velocities, readings)."""
        c = self.ctl
        return (self.constants, c.starts, c.regions, c.wall_side, c.consensus_count, c.min_contributors,
                c.kalman_f, c.kalman_P, c.cusum_U, c.cusum_L, c.status_b, c.corrected, c.contributed, c.phase,
                c.heading, c.next_turn, c.alpha, c.C_o, c.C_c, c.steer_gain, c.brake_gain, c.estimate,
                c._estimate_for_force, c.phase_start, c.last_seen, c.next_estimate, c.centre, c.radius, c._count,
                self.mon_recent, self.mon_count, self.mon_next, self.mon_start, self.reg_pos, self.reg_val,
                self.reg_size, self.registered, self.n_registered, self.reg_time, self.reg_swarm, self.rand,
                self.rand_pos, self.valid, self.scratch, self.lm_work, c.forces)

    def room(self) -> int:
        """:func:`room_for_step` of the current arrays."""
        return room_for_step(self.ctl.n_swarms, self.rand_pos[0], self.rand.shape[0], self.reg_size,
                             self.reg_pos.shape[1], self.ctl.starts, self.n_registered[0], self.registered.shape[0])

    def grow(self, need: int) -> None:
        """Provide what :func:`room_for_step` said is missing (its code ``need``)."""
        if need == 1:  # the unused tail of the block stays first: the same stream, in order
            tail = self.rand[self.rand_pos[0]:]
            self.rand = np.concatenate([tail, self.ctl.rng.random(self.random_block)])
            self.rand_pos[0] = 0
            self._drawn += self.random_block
        elif need == 2:
            capacity = 2 * self.reg_pos.shape[1]
            pos, val = np.zeros((self.ctl.n_swarms, capacity, 2)), np.zeros((self.ctl.n_swarms, capacity))
            pos[:, :self.reg_pos.shape[1]] = self.reg_pos
            val[:, :self.reg_val.shape[1]] = self.reg_val
            self.reg_pos, self.reg_val = pos, val
        elif need == 3:
            capacity = 2 * self.registered.shape[0]
            for name, dtype in (("registered", float), ("reg_time", float), ("reg_swarm", np.int64)):
                old = getattr(self, name)
                new = np.zeros((capacity,) + old.shape[1:], dtype=dtype)
                new[:old.shape[0]] = old
                setattr(self, name, new)
            self.scratch = np.zeros(capacity)

    def write_back(self) -> None:
        """Registers, monitors and registrations back into the controller."""
        ctl = self.ctl
        n = int(self.n_registered[0])
        for k in range(self.n_written, n):
            ctl.registrations.append(Registration(time=float(self.reg_time[k]), swarm=int(self.reg_swarm[k]),
                                                       x=float(self.registered[k, 0]), y=float(self.registered[k, 1])))
        self.n_written = n
        ctl.registered = self.registered[:n].copy()
        for k, m in enumerate(ctl.monitors):
            m._recent[:] = self.mon_recent[k]
            m._count, m._next, m._started_at = int(self.mon_count[k]), int(self.mon_next[k]), float(self.mon_start[k])
        for k, r in enumerate(ctl.registers):
            r.clear()
            r.append(self.reg_pos[k, :self.reg_size[k]], self.reg_val[k, :self.reg_size[k]])
        used = self._drawn - (self.rand.shape[0] - int(self.rand_pos[0]))
        ctl.rng.bit_generator.state = self._rng_state
        if used:
            ctl.rng.random(used)  # the Generator as the per-step path leaves it
        self._rng_state = ctl.rng.bit_generator.state
        self._drawn = 0
        self.rand = np.zeros(0)
        self.rand_pos[0] = 0

"""The whole on-board algorithm of the paper for a set of swarms (Figure 3's flowchart).

``SwarmController.compute_action(t, positions, velocities, readings, valid)`` is all a
vehicle fleet needs: positions and velocities from any tracker (MuJoCo here, a
camera system on a testbed), raw sensor readings (``valid`` False where a reading was
lost), and out come the desired planar force per agent and the registrations decided
this step. It never sees the targets.

Failed agents (:meth:`SwarmController.fail_agents`, issue 8) are excluded from
everything: their force is zero, they give no readings, cast no vote in the consensus
(whose threshold is then the fraction p of the swarm's *working* agents: the swarm
counts the members it still hears from), and are left out of their swarm's centre,
radius and force law (team-mates no longer receive a dead agent's broadcast state).
A reading that is missing (lost, or of a failed agent) is never treated as zero: the
filters skip it (Kalman: prediction only; CUSUM: unchanged) and it adds no sample to a
locating swarm's register.

Per call, in order:
 1. Eq. 20: subtract the model signal of every registered estimate from the readings;
 2. Eq. 2-3 and 7-9: Kalman and CUSUM filters of every agent;
 3. consensus: a searching swarm with at least a fraction p of agents at b = 1 starts locating;
 4. locating swarms: grow the common register, solve Eq. 19, register on stabilisation,
    give up when the target is lost or the phase runs past its cap;
 5. searching swarms: Lévy turns (Eq. 13) and turns back inward at region edges;
 6. the force law of Eq. 11-12 / 15-16 with per-swarm phase coefficients.

Parameter objects are read by attribute (``swarmsim.config`` passes its dataclasses;
a testbed can pass anything with the same fields), so this module imports no simulator.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controllers.filters import FilterParams, cusum_step, kalman_step
from controllers.fused import filter_step, steer_step
from controllers.locating import LocatingVerdict, ReadingRegister, StabilisationMonitor, estimate_target
from controllers.search import (edge_margins, levy_flight_times, outer_sides, random_headings, rotate_headings,
                               turn_back_inward)
from controllers.signal_model import gaussian_signal
from controllers.swarming import swarm_forces, swarm_starts

SEARCHING = 0
LOCATING = 1


@dataclass
class Registration:
    """A target position a swarm has registered (Section 4)."""

    time: float
    swarm: int
    x: float
    y: float


class SwarmController:
    """Filters, phases, locating and the force law for every swarm of a fleet."""

    def __init__(self, swarm_of_agent: np.ndarray, regions: np.ndarray, swarm, search, locating,
                 filters: FilterParams, signal_peak: float, signal_width: float, sensing_radius: float,
                 rng: np.random.Generator, fast: bool = True):
        # fast: the fused numba kernels of controllers.fused; False: the readable numpy
        # functions (the reference; tests/test_fast_paths.py holds the two to the same bits).
        self.fast = fast
        self.swarm_of_agent = np.asarray(swarm_of_agent, dtype=np.int64)
        self.starts = swarm_starts(self.swarm_of_agent)
        self.n_agents = len(self.swarm_of_agent)
        self.n_swarms = len(self.starts) - 1
        self.agents_per_swarm = np.diff(self.starts)
        self.regions = np.asarray(regions, dtype=float)
        self.wall_side = outer_sides(self.regions)
        self.swarm_params = swarm
        self.search = search
        self.locating = locating
        # Eq. 19 by the numba kernel (fused.fit_target) or by scipy's least_squares (``solver``).
        self.kernel_fit = getattr(locating, "solver", "kernel") == "kernel"
        self.filters = filters
        self.peak, self.width, self.rs = signal_peak, signal_width, sensing_radius
        self.rng = rng
        self.speed = swarm.cruise_speed
        need = np.ceil(locating.consensus * self.agents_per_swarm - 1e-9)
        self.consensus_count = np.maximum(need, 1).astype(np.int64)
        n, s = self.n_agents, self.n_swarms
        # Per-agent filter state (Eq. 2-3, 7-9).
        self.kalman_f = np.zeros(n)
        self.kalman_P = np.full(n, filters.R)
        self.cusum_U = np.zeros(n)
        self.cusum_L = np.zeros(n)
        self.status_b = np.zeros(n, dtype=np.int8)
        self.corrected = np.zeros(n)
        # Per-swarm phase state and the force-law coefficients that encode it.
        self.phase = np.zeros(s, dtype=np.int8)
        self.heading = np.zeros((s, 2))
        self.next_turn = np.zeros(s)
        self.alpha = np.full(s, swarm.alpha)
        self.C_o = np.full(s, swarm.C_o)
        self.C_c = np.zeros(s)
        self.steer_gain = np.full(s, swarm.heading_gain)
        self.brake_gain = np.zeros(s)
        self.estimate = np.full((s, 2), np.nan)
        self._estimate_for_force = np.zeros((s, 2))
        self.phase_start = np.zeros(s)
        self.last_seen = np.zeros(s)
        self.next_estimate = np.zeros(s)
        # ``locating`` has the fields of locating.StabilisationRule.
        self.monitors = [StabilisationMonitor(locating) for _ in range(s)]
        self.registers = [ReadingRegister() for _ in range(s)]
        self.contributed = np.zeros(n, dtype=bool)
        self.min_contributors = np.minimum(locating.min_agents, self.agents_per_swarm)
        self.registered = np.zeros((0, 2))
        self.registrations: list[Registration] = []
        self.centre = np.zeros((s, 2))
        self.radius = np.zeros(s)
        self.forces = np.zeros((n, 2))
        self._count = np.zeros(s, dtype=np.int64)
        self._all_valid = np.ones(n, dtype=bool)
        # Failed agents (fail_agents): the working mask and the compacted views of the
        # working agents the geometry and the force law use while any agent has failed.
        self.working = np.ones(n, dtype=bool)
        self.any_failed = False
        self._work_idx = np.arange(n)
        self._work_starts = self.starts
        self._work_swarm = self.swarm_of_agent
        self._work_count = self.agents_per_swarm
        self._work_forces = np.zeros((n, 2))
        # Kalman outputs as the register samples them: NaN where this step's reading is missing.
        self._register_f = self.kalman_f
        self._scratch = np.zeros(64)  # per-agent distances to the registered targets (fast path)

    # -- set-up -------------------------------------------------------------------------
    def reset(self, t: float = 0.0, heading_angle: float | None = None) -> None:
        """Start every swarm searching along a random (or the given) heading with a fresh flight time."""
        self.heading[:] = random_headings(self.rng, self.n_swarms)
        if heading_angle is not None:
            self.heading[:] = [np.cos(heading_angle), np.sin(heading_angle)]
        self.next_turn[:] = t + levy_flight_times(self.rng, self.search.mu, self.search.min_flight, self.n_swarms)

    def fail_agents(self, failed: np.ndarray) -> None:
        """Agents where ``failed`` (N,) is True stop for good (see the module docstring).

        Their filters' status drops to b = 0 (no vote); the consensus threshold and the
        contributor minimum are recomputed from each swarm's working agents. Every swarm must
        keep at least one working agent. Samples a failed agent added to a register before it
        failed stay there (they were real readings).
        """
        failed = np.asarray(failed, dtype=bool)
        working = self.working & ~failed
        counts = np.add.reduceat(working.astype(np.int64), self.starts[:-1])
        if np.any(counts < 1):
            raise ValueError("every swarm must keep at least one working agent")
        self.working = working
        self.any_failed = not working.all()
        self.status_b[~working] = 0
        self.cusum_U[~working] = 0.0
        self.cusum_L[~working] = 0.0
        self._work_idx = np.flatnonzero(working)
        self._work_count = counts
        self._work_starts = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        self._work_swarm = self.swarm_of_agent[self._work_idx]
        self._work_forces = np.zeros((len(self._work_idx), 2))
        need = np.ceil(self.locating.consensus * counts - 1e-9)
        self.consensus_count = np.maximum(need, 1).astype(np.int64)
        self.min_contributors = np.minimum(self.locating.min_agents, counts)

    def _usable(self, valid: np.ndarray | None) -> np.ndarray | None:
        """This step's reading mask: ``valid`` and the working agents (None: every reading exists)."""
        if self.any_failed:
            return self.working.copy() if valid is None else np.asarray(valid, dtype=bool) & self.working
        return None if valid is None else np.asarray(valid, dtype=bool)

    def _set_register_values(self, valid: np.ndarray | None) -> None:
        """The Kalman outputs a locating swarm's register samples: NaN where the reading is missing
        (the register drops non-finite rows), so a lost reading adds no stale sample."""
        if valid is None or valid.all():
            self._register_f = self.kalman_f
        else:
            self._register_f = np.where(valid, self.kalman_f, np.nan)

    # -- the per-step entry point --------------------------------------------------------
    def compute_action(self, t: float, positions: np.ndarray, velocities: np.ndarray, readings: np.ndarray,
                       valid: np.ndarray | None = None) -> np.ndarray:
        """Desired planar force (N, 2) for every agent; new registrations go to ``self.registrations``.

        ``valid`` (N,) bool: False where an agent's reading is missing (None: all present).
        """
        valid = self._usable(valid)
        if self.fast:
            return self._compute_action_fast(t, positions, velocities, readings, valid)
        self.subtract_registered(positions, readings, out=self.corrected)
        f = self.filters
        kalman_step(self.kalman_f, self.kalman_P, self.corrected, f.Q, f.R, valid)
        cusum_step(self.cusum_U, self.cusum_L, self.status_b, self.corrected, f.B, f.U_bar, f.L_bar, valid)
        self._set_register_values(valid)
        self._update_swarm_geometry(positions)
        self._switch_to_locating(t, positions)
        for s in np.flatnonzero(self.phase == LOCATING):
            self._locate(int(s), t, positions)
        self._steer_searching(t)
        np.copyto(self._estimate_for_force, self.estimate)
        np.nan_to_num(self._estimate_for_force, copy=False)
        return self._forces(positions, velocities)

    def _forces(self, positions: np.ndarray, velocities: np.ndarray) -> np.ndarray:
        """Eq. 11-12 / 15-16 for every swarm; with failed agents, among the working ones only
        (zero force on a failed agent)."""
        sp = self.swarm_params
        if not self.any_failed:
            return swarm_forces(positions, velocities, self.starts, self.alpha, self.C_o, self.C_c,
                                self._estimate_for_force, self.heading, self.steer_gain, self.brake_gain,
                                sp.beta, sp.C_r, sp.l_r, sp.C_a, sp.l_a, self.speed, self.forces)
        idx = self._work_idx
        swarm_forces(np.ascontiguousarray(positions[idx]), np.ascontiguousarray(velocities[idx]), self._work_starts,
                     self.alpha, self.C_o, self.C_c, self._estimate_for_force, self.heading, self.steer_gain,
                     self.brake_gain, sp.beta, sp.C_r, sp.l_r, sp.C_a, sp.l_a, self.speed, self._work_forces)
        self.forces.fill(0.0)
        self.forces[idx] = self._work_forces
        return self.forces

    # -- Eq. 20 ---------------------------------------------------------------------------
    def subtract_registered(self, positions: np.ndarray, readings: np.ndarray, out: np.ndarray) -> np.ndarray:
        """Eq. 20: readings minus the model signal g of every target registered so far."""
        np.copyto(out, readings)
        if len(self.registered):
            diff = positions[:, None, :] - self.registered[None, :, :]
            r = np.sqrt(np.einsum("ijk,ijk->ij", diff, diff))
            out -= gaussian_signal(r, self.peak, self.width, self.rs).sum(axis=1)
        return out

    # -- phases -------------------------------------------------------------------------
    def _update_swarm_geometry(self, positions: np.ndarray) -> None:
        """Each swarm's centre and radius (largest distance of an agent from it), over its working agents."""
        if self.any_failed:
            positions, swarm, first, count = (positions[self._work_idx], self._work_swarm, self._work_starts[:-1],
                                              self._work_count)
        else:
            swarm, first, count = self.swarm_of_agent, self.starts[:-1], self.agents_per_swarm
        np.divide(np.add.reduceat(positions, first, axis=0), count[:, None], out=self.centre)
        offset = positions - self.centre[swarm]
        self.radius[:] = np.sqrt(np.maximum.reduceat(np.einsum("ij,ij->i", offset, offset), first))

    def _switch_to_locating(self, t: float, positions: np.ndarray) -> None:
        """Consensus (Section 3.3): a searching swarm with enough agents at b = 1 halts and locates."""
        self._count[:] = np.add.reduceat(self.status_b, self.starts[:-1])
        entering = np.flatnonzero((self.phase == SEARCHING) & (self._count >= self.consensus_count))
        for s in entering:
            self._start_locating(int(s), t, positions)

    def _start_locating(self, s: int, t: float, positions: np.ndarray) -> None:
        """Swarm s halts and enters the locating phase (Eq. 15-16 coefficients)."""
        self.phase[s] = LOCATING
        self.alpha[s] = 0.0
        self.C_o[s] = 0.0
        self.steer_gain[s] = 0.0
        self.C_c[s] = self.swarm_params.C_c
        self.brake_gain[s] = self.swarm_params.halt_gain
        self.phase_start[s] = t
        self.last_seen[s] = t
        self.next_estimate[s] = t + self.locating.estimate_interval
        self.monitors[s].start(t)
        self.registers[s].clear()
        self.contributed[self.starts[s]:self.starts[s + 1]] = False
        self.estimate[s] = self._stand_in_estimate(s, positions)

    def _stand_in_estimate(self, s: int, positions: np.ndarray) -> np.ndarray:
        """Before Eq. 19 has a solution: the mean position of the swarm's agents at b = 1."""
        a, b = self.starts[s], self.starts[s + 1]
        sensing = self.status_b[a:b] == 1
        if sensing.any():
            return positions[a:b][sensing].mean(axis=0)
        return self.centre[s].copy()

    def _locate(self, s: int, t: float, positions: np.ndarray) -> None:
        """One control step of a locating swarm (Section 4)."""
        a, b = self.starts[s], self.starts[s + 1]
        if t - self.phase_start[s] >= self.swarm_params.halt_time:
            self.brake_gain[s] = 0.0
        register, monitor = self.registers[s], self.monitors[s]
        if self.fast:  # the three lines below in one kernel
            if register.append_sensing(self.status_b, int(a), int(b), positions, self._register_f, self.contributed):
                self.last_seen[s] = t
        else:
            sensing = self.status_b[a:b] == 1
            if sensing.any():
                self.last_seen[s] = t
                register.append(positions[a:b][sensing], self._register_f[a:b][sensing])
                self.contributed[a:b] |= sensing
        if t >= self.next_estimate[s]:
            self.next_estimate[s] = t + self.locating.estimate_interval
            latest = monitor.latest()
            if len(register) >= 3:
                y, ok = estimate_target(register.positions, register.values, self.peak, self.width, self.rs,
                                        start=None, fast=self.fast and self.kernel_fit)
                monitor.record(y, ok)
                if ok:
                    self.estimate[s] = y
            if latest is None and monitor.latest() is None:
                self.estimate[s] = self._stand_in_estimate(s, positions)
        verdict = monitor.verdict(t, len(register), self.last_seen[s])
        if verdict is LocatingVerdict.LOCATED and np.count_nonzero(self.contributed[a:b]) < self.min_contributors[s]:
            verdict = LocatingVerdict.CONTINUE  # one or two agents' samples cannot triangulate
        if verdict is LocatingVerdict.LOCATED:
            self._register(s, t, monitor.latest())
        if verdict is not LocatingVerdict.CONTINUE:
            self._return_to_search(s, t)

    def _register(self, s: int, t: float, y: np.ndarray) -> None:
        if len(self.registered):
            nearest = np.min(np.linalg.norm(self.registered - y, axis=1))
            if nearest < self.locating.duplicate_radius:
                return
        self.registered = np.vstack([self.registered, y[None, :]])
        self.registrations.append(Registration(time=t, swarm=s, x=float(y[0]), y=float(y[1])))

    def _return_to_search(self, s: int, t: float) -> None:
        """Leave the locating phase: restore Eq. 11, reset the swarm's CUSUM, fly off on a new heading."""
        sp = self.swarm_params
        a, b = self.starts[s], self.starts[s + 1]
        self.phase[s] = SEARCHING
        self.alpha[s] = sp.alpha
        self.C_o[s] = sp.C_o
        self.steer_gain[s] = sp.heading_gain
        self.C_c[s] = 0.0
        self.brake_gain[s] = 0.0
        self.estimate[s] = np.nan
        self.registers[s].clear()
        # Agents still read the residual of the target just left; without this reset the
        # consensus would trip again at once.
        self.cusum_U[a:b] = 0.0
        self.cusum_L[a:b] = 0.0
        self.status_b[a:b] = 0
        self.heading[s] = random_headings(self.rng, 1)[0]
        self.next_turn[s] = t + levy_flight_times(self.rng, self.search.mu, self.search.min_flight)

    def _steer_searching(self, t: float) -> None:
        """Lévy turns when a flight ends (Eq. 13), and turns back inward near region edges."""
        self._levy_turns(t)
        searching = self.phase == SEARCHING
        margin = edge_margins(self.regions, self.wall_side, self.radius, self.search.wall_margin,
                              self.search.region_margin)
        margin[~searching] = 0.0
        turn_back_inward(self.heading, self.centre, self.regions, margin)

    def _levy_turns(self, t: float) -> None:
        """Eq. 13: every searching swarm whose flight is over turns by a random angle and draws the next flight."""
        due = np.flatnonzero((self.phase == SEARCHING) & (t >= self.next_turn))
        if len(due):
            angles = self.rng.uniform(-np.pi, np.pi, len(due))
            self.heading[due] = rotate_headings(self.heading[due], angles)
            self.next_turn[due] = t + levy_flight_times(self.rng, self.search.mu, self.search.min_flight, len(due))

    # -- the fast path: the same steps through the fused kernels of controllers.fused ------------
    def _compute_action_fast(self, t: float, positions: np.ndarray, velocities: np.ndarray, readings: np.ndarray,
                             valid: np.ndarray | None) -> np.ndarray:
        """:meth:`compute_action` with steps 1-3, 5 and 6 in numba kernels (the same bits)."""
        f = self.filters
        mask = valid
        valid = self._all_valid if valid is None else valid
        if self._scratch.shape[0] < len(self.registered):
            self._scratch = np.zeros(2 * len(self.registered))
        # Eq. 20, Kalman, CUSUM, swarm centres and radii, counts of agents at b = 1.
        entering, busy = filter_step(positions, readings, self.registered, self.peak, self.width, self.rs,
                                     self.kalman_f, self.kalman_P, self.cusum_U, self.cusum_L, self.status_b,
                                     f.Q, f.R, f.B, f.U_bar, f.L_bar, valid, self.starts, self.phase,
                                     self.consensus_count, self._scratch, self.corrected, self.centre,
                                     self.radius, self._count)
        self._set_register_values(mask)
        if self.any_failed:  # the kernel's centres and radii are over all agents: redo them over the working ones
            self._update_swarm_geometry(positions)
        if entering:
            for s in np.flatnonzero((self.phase == SEARCHING) & (self._count >= self.consensus_count)):
                self._start_locating(int(s), t, positions)
        if entering or busy:
            for s in np.flatnonzero(self.phase == LOCATING):
                self._locate(int(s), t, positions)
        # Lévy turns (drawn here, in the reference order), then the turn back inward and the
        # NaN-free estimates; the kernel changes nothing while a turn is due.
        steer = (t, self.phase, self.next_turn, self.heading, self.centre, self.radius, self.regions,
                 self.wall_side, self.search.wall_margin, self.search.region_margin, self.estimate,
                 self._estimate_for_force)
        if steer_step(*steer):
            self._levy_turns(t)
            steer_step(*steer)
        return self._forces(positions, velocities)

    # -- views for logging ------------------------------------------------------------------
    @property
    def locating_mask(self) -> np.ndarray:
        return self.phase == LOCATING

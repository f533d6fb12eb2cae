"""The control step in readable numpy: the specification of ``controllers.step`` and its oracle.

:func:`reference_step` walks Figure 3's flowchart on the same :class:`ControlState` as the
compiled :func:`controllers.step.control_step`, with one small numpy function per equation
(``filters.subtract_registered`` Eq. 20, ``filters.kalman_step`` Eq. 2-3,
``filters.cusum_step`` Eq. 7-9, ``locating.estimate_target`` Eq. 19,
``search.levy_flight_times_of`` Eq. 13, ``swarming.swarm_forces_numpy`` Eq. 11-16). It
takes its random numbers from the same block in the same order, so from the same state the
two steps agree to rounding (tests/test_oracle.py states the tolerances). It is not a
production path: nothing but the tests and a reader runs it.
"""

from __future__ import annotations

import numpy as np

from controllers.filters import cusum_step, kalman_step, subtract_registered
from controllers.locating import (CONTINUE, LOCATED, append_sensing_numpy, estimate_target, latest_estimate,
                                  locating_verdict, record_estimate)
from controllers.search import LEVY, edge_margins, levy_flight_times_of, rotate_headings, steer_searching, turn_back_inward
from controllers.signal_model import signal
from controllers.state import LOCATING, SEARCHING, ControlParams, ControlState
from controllers.step import settle_registration
from controllers.swarming import swarm_forces_numpy, swarm_geometry_numpy, wall_force_numpy


def _uniforms(st: ControlState, k: int) -> np.ndarray:
    """The next ``k`` uniform doubles of the controller's block."""
    start = int(st.rand_pos[0])
    st.rand_pos[0] = start + k
    return st.rand[start:start + k]


def _angles(u: np.ndarray) -> np.ndarray:
    """Uniform angles in [-pi, pi) from uniform doubles (numpy's ``uniform(-pi, pi)``)."""
    return -np.pi + 2.0 * np.pi * u


def swarm_of_agent(p: ControlParams) -> np.ndarray:
    return np.repeat(np.arange(p.n_swarms), np.diff(p.starts))


def scipy_fit(positions, values, p: ControlParams, start=None):
    """Eq. 19 by ``locating.estimate_target`` (scipy's least_squares), the reference solver;
    ``start``: the previous estimate to continue from (``warm_start``), or None."""
    sig = p.sig
    return estimate_target(positions, values, sig.peak, sig.width, sig.rs, start=start, profile=sig.profile,
                           only_start=True)


def _stand_in_estimate(s: int, positions: np.ndarray, p: ControlParams, st: ControlState) -> None:
    a, b = p.starts[s], p.starts[s + 1]
    sensing = st.status_b[a:b] == 1
    st.estimate[s] = positions[a:b][sensing].mean(axis=0) if sensing.any() else st.centre[s]


def _start_locating(s: int, t: float, positions: np.ndarray, p: ControlParams, st: ControlState) -> None:
    st.phase[s] = LOCATING
    st.alpha[s], st.C_o[s], st.steer_gain[s] = 0.0, 0.0, 0.0
    st.C_c[s], st.brake_gain[s] = p.C_c, p.halt_gain
    st.phase_start[s] = st.last_seen[s] = st.mon_start[s] = t
    st.next_estimate[s] = t + p.estimate_interval
    st.mon_count[s] = st.mon_next[s] = st.reg_size[s] = st.fit_size[s] = 0
    st.contributed[p.starts[s]:p.starts[s + 1]] = False
    _stand_in_estimate(s, positions, p, st)
    st.suspended[s] = -1
    n = int(st.n_registered[0])
    if p.refine and n:  # our rule: re-examine the nearest registration (controllers.step.start_locating)
        d = np.linalg.norm(st.registered[:n] - st.estimate[s], axis=1)
        if d.min() < p.refine_radius + p.sig.rs:
            st.suspended[s] = int(np.argmin(d))
            _shift_kalman(s, positions, st.suspended[s], 1.0, p, st)


def _may_locate(s: int, p: ControlParams, st: ControlState) -> bool:
    """Our rule (``controllers.step.may_locate``): a swarm does not start locating until it has
    left the site of its last unresolved re-examination by more than r_s + its radius."""
    if np.isnan(st.unresolved_site[s, 0]):
        return True
    if np.linalg.norm(st.centre[s] - st.unresolved_site[s]) > p.sig.rs + st.radius[s]:
        st.unresolved_site[s] = np.nan
        return True
    return False


def _register(s: int, t: float, y: np.ndarray, p: ControlParams, st: ControlState) -> int:
    n = int(st.n_registered[0])
    if n and np.min(np.linalg.norm(st.registered[:n] - y, axis=1)) < p.duplicate_radius:
        return 0
    st.registered[n], st.reg_time[n], st.reg_swarm[n] = y, t, s
    st.n_registered[0] = n + 1
    st.reg_version[0] += 1
    return 1


def _shift_kalman(s: int, positions: np.ndarray, k: int, sign: float, p: ControlParams, st: ControlState) -> None:
    a, b = p.starts[s], p.starts[s + 1]
    r = np.linalg.norm(positions[a:b] - st.registered[k], axis=1)
    st.kalman_f[a:b] += sign * signal(r, p.sig.peak, p.sig.width, p.sig.rs, p.sig.profile)


def _return_to_search(s: int, t: float, positions: np.ndarray, p: ControlParams, st: ControlState) -> None:
    a, b = p.starts[s], p.starts[s + 1]
    st.phase[s] = SEARCHING
    st.alpha[s], st.C_o[s], st.steer_gain[s] = p.alpha, p.C_o, p.heading_gain
    st.C_c[s] = st.brake_gain[s] = 0.0
    st.estimate[s] = np.nan
    st.reg_size[s] = st.fit_size[s] = 0
    if st.suspended[s] >= 0:
        _shift_kalman(s, positions, int(st.suspended[s]), -1.0, p, st)
    st.suspended[s] = -1
    if p.reset_on_return:
        st.cusum_U[a:b] = st.cusum_L[a:b] = 0.0
        st.status_b[a:b] = 0
    u = _uniforms(st, 2)
    angle = _angles(u[0])
    st.heading[s] = np.cos(angle), np.sin(angle)
    st.next_turn[s] = t + levy_flight_times_of(u[1], p.mu, p.min_flight)
    st.mode[s] = LEVY
    st.covered_since[s] = np.nan


def _locate(s: int, t: float, positions: np.ndarray, p: ControlParams, st: ControlState, fit) -> int:
    a, b = p.starts[s], p.starts[s + 1]
    if t - st.phase_start[s] >= p.halt_time:
        st.brake_gain[s] = 0.0
    n_sensing, size = append_sensing_numpy(st.status_b, a, b, positions, st.kalman_f, st.reg_pos[s], st.reg_val[s],
                                           int(st.reg_size[s]), st.contributed)
    st.reg_size[s] = size
    if n_sensing:
        st.last_seen[s] = t
    if t >= st.next_estimate[s]:
        st.next_estimate[s] = t + p.estimate_interval
        had_latest = st.mon_count[s] > 0
        if size >= 3 and (size > st.fit_size[s] or not p.fresh_data):
            st.fit_size[s] = size
            start = st.estimate[s].copy() if p.warm_start and np.isfinite(st.estimate[s]).all() else None
            y, ok = fit(st.reg_pos[s, :size], st.reg_val[s, :size], p, start)
            record_estimate(st.mon_recent, st.mon_count, st.mon_next, s, y, ok)
            if ok:
                st.estimate[s] = y
        if not had_latest and st.mon_count[s] == 0:
            _stand_in_estimate(s, positions, p, st)
    verdict = locating_verdict(t, size, st.mon_recent[s], int(st.mon_count[s]), st.last_seen[s], st.mon_start[s], p)
    if verdict == LOCATED and np.count_nonzero(st.contributed[a:b]) < st.min_contributors[s]:
        verdict = CONTINUE
    made = 0
    if verdict == LOCATED:
        y = latest_estimate(st.mon_recent, st.mon_count, st.mon_next, s)
        if p.refine or p.multi_target:
            # Our registration rules (refinement, one or two targets) are not the paper's equations:
            # specified once, by their compiled function's Python source.
            made = settle_registration.py_func(s, t, float(y[0]), float(y[1]), p, st)
        else:
            made = _register(s, t, y, p, st)
    if verdict != CONTINUE:
        _return_to_search(s, t, positions, p, st)
    return made


def _steer_searching(t: float, positions: np.ndarray, velocities: np.ndarray, p: ControlParams,
                     st: ControlState) -> None:
    """Eq. 13's turns and the turn back inward at region edges (the paper's searching phase).

    Our own rules of the searching phase (the outermost agent's wall clearance, coverage
    memory, wall-following legs) are not the paper's equations: they are specified once, by
    the Python source of their compiled function (``search.steer_searching.py_func``), which
    runs here when any of them is on.
    """
    if p.wall_clearance > 0.0 or p.coverage or p.wall_follow or p.home_in:
        steer_searching.py_func(t, positions, velocities, p, st)
        return
    searching = st.phase == SEARCHING
    for s in np.flatnonzero(searching & (t >= st.next_turn)):
        u = _uniforms(st, 3)  # angle, flight time, (the coverage fan's rotation: unused here)
        st.heading[s] = rotate_headings(st.heading[s][None, :], np.array([_angles(u[0])]))[0]
        st.next_turn[s] = t + levy_flight_times_of(u[1], p.mu, p.min_flight)
        st.covered_since[s] = np.nan
    margin = edge_margins(st.region, st.wall_side, st.radius, p.wall_margin, p.region_margin)
    flipped = st.heading.copy()
    turn_back_inward(flipped, st.centre, st.region, margin)
    st.heading[searching] = flipped[searching]


def reference_step(t: float, positions: np.ndarray, velocities: np.ndarray, readings: np.ndarray, valid: np.ndarray,
                   p: ControlParams, st: ControlState, forces: np.ndarray, fit=scipy_fit) -> int:
    """``controllers.step.control_step`` in numpy (the same arguments; ``fit(positions,
    values, p) -> (y, ok)`` solves Eq. 19, by default with scipy). Returns the number of
    registrations made."""
    sig = p.sig
    usable = np.asarray(valid, dtype=bool) & st.working
    n_reg = int(st.n_registered[0])
    members = swarm_of_agent(p)
    st.skip[:] = st.suspended[members]
    st.corrected[:] = subtract_registered(positions, readings, st.registered[:n_reg], sig.peak, sig.width, sig.rs,
                                          sig.profile, skip=st.skip)
    kalman_step(st.kalman_f, st.kalman_P, st.corrected, p.Q, p.R, usable)
    cusum_step(st.cusum_U, st.cusum_L, st.status_b, st.corrected, p.B, p.U_bar, p.L_bar, usable)
    st.centre[:], st.radius[:], st.count[:] = swarm_geometry_numpy(positions, members, st.working, st.status_b,
                                                                   p.n_swarms)
    for s in range(p.n_swarms):
        if st.phase[s] == SEARCHING and _may_locate(s, p, st) and st.count[s] >= st.consensus_count[s]:
            _start_locating(s, t, positions, p, st)
    made = 0
    for s in np.flatnonzero(st.phase == LOCATING):
        made += _locate(int(s), t, positions, p, st, fit)
    _steer_searching(t, positions, velocities, p, st)
    st.estimate_for_force[:] = np.where(np.isfinite(st.estimate), st.estimate, 0.0)
    forces[:] = swarm_forces_numpy(positions, velocities, members, st.alpha, st.C_o, st.C_c, st.estimate_for_force,
                                   st.heading, st.steer_gain, st.brake_gain, p.beta, p.C_r, p.l_r, p.C_a, p.l_a,
                                   p.speed, working=st.working)
    if p.wall_repulsion > 0.0:
        forces += wall_force_numpy(positions, p.arena, p.wall_repulsion, p.wall_reach, st.working)
    return made

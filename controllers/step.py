"""The control step: Figure 3's flowchart for every swarm of a fleet, compiled, in one call.

:func:`control_step` is the only production copy of the algorithm. The simulator's loop
calls it inside its own compiled loop (``swarmsim.loop.stepper``), a testbed's planner
calls it from plain Python (``controllers.controller.SwarmController``), and both run the
same machine code. Per call, in order:

 1. Eq. 20, 2-3, 7-9: every working agent's reading less the registered targets' model
    signal, its Kalman filter and its CUSUM (``filters.filter_agents``);
 2. each swarm's centre, radius and count of agents at b = 1 (``swarming.swarm_geometry``);
 3. consensus (Section 3.3): a searching swarm with at least its ``consensus_count``
    agents at b = 1 halts and starts locating (Eq. 15-16 coefficients), unless it has not
    yet left the site of an unresolved re-examination (``may_locate``, ours);
 4. locating swarms (Section 4): the common register grows, Eq. 19 is solved every
    ``estimate_interval``, the stabilisation monitor decides; a stabilised estimate is
    registered (unless within ``duplicate_radius`` of one already registered); the swarm
    returns to search when located, lost or timed out;
 5. searching swarms: Lévy turns (Eq. 13) and turns back inward at region edges
    (``search.steer_searching``);
 6. the force law of Eq. 11-12 / 15-16 with per-swarm phase coefficients
    (``swarming.swarm_forces``), and with ``wall_repulsion`` (ours) a virtual wall.

``controllers.reference.reference_step`` is the same flowchart in readable numpy, the
test oracle (tests/test_oracle.py compares the two per kernel and per control step).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from controllers.filters import filter_agents
from controllers.locating import (CONTINUE, LM_FTOL, LM_GTOL, LM_MAX_EVALUATIONS, LM_XTOL, LOCATED, append_sensing,
                                  fit_target, lm_solve_pair, one_or_two, record_estimate_kernel, single_cost,
                                  two_explain_better, verdict_kernel, weighted_centre)
from controllers.signal_model import g_sq
from controllers.search import LEVY, levy_flight, steer_searching
from controllers.state import LOCATING, SEARCHING
from controllers.swarming import add_wall_forces, swarm_forces, swarm_geometry


@njit(cache=True)
def reset_swarms(t, heading_angle, has_heading, p, st):
    """Every swarm starts searching along a random heading (or ``heading_angle`` for all, if
    ``has_heading``) with a fresh flight time: the S angles first, then the S flight times."""
    n_swarms = st.phase.shape[0]
    k = st.rand_pos[0]
    for s in range(n_swarms):
        angle = -math.pi + 2.0 * math.pi * st.rand[k]
        k += 1
        if has_heading:
            angle = heading_angle
        st.heading[s, 0] = math.cos(angle)
        st.heading[s, 1] = math.sin(angle)
    for s in range(n_swarms):
        st.next_turn[s] = t + levy_flight(st.rand[k], p.mu, p.min_flight)
        k += 1
    st.rand_pos[0] = k


@njit(cache=True)
def _stand_in_estimate(s, positions, p, st):
    """Before Eq. 19 has a solution: the mean position of the swarm's agents at b = 1
    (the swarm's centre if none)."""
    k = 0
    sx = 0.0
    sy = 0.0
    for i in range(p.starts[s], p.starts[s + 1]):
        if st.status_b[i] == 1:
            sx += positions[i, 0]
            sy += positions[i, 1]
            k += 1
    if k > 0:
        st.estimate[s, 0] = sx / k
        st.estimate[s, 1] = sy / k
    else:
        st.estimate[s, 0] = st.centre[s, 0]
        st.estimate[s, 1] = st.centre[s, 1]


@njit(cache=True)
def start_locating(s, t, positions, p, st):
    """Swarm s halts and enters the locating phase: alpha = C_o = 0, the target potential on,
    the halt brake for ``halt_time`` (Section 3.3); an empty register and monitor."""
    st.phase[s] = LOCATING
    st.alpha[s] = 0.0
    st.C_o[s] = 0.0
    st.steer_gain[s] = 0.0
    st.C_c[s] = p.C_c
    st.brake_gain[s] = p.halt_gain
    st.phase_start[s] = t
    st.last_seen[s] = t
    st.next_estimate[s] = t + p.estimate_interval
    st.mon_count[s] = 0
    st.mon_next[s] = 0
    st.mon_start[s] = t
    st.reg_size[s] = 0
    st.fit_size[s] = 0
    for i in range(p.starts[s], p.starts[s + 1]):
        st.contributed[i] = False
    _stand_in_estimate(s, positions, p, st)
    st.suspended[s] = -1
    if p.refine:  # re-examine the registration nearest to where this phase starts
        best = p.refine_radius + p.sig.rs  # a consensus forms up to r_s from the target it reads
        for k in range(st.n_registered[0]):
            d = math.hypot(st.registered[k, 0] - st.estimate[s, 0], st.registered[k, 1] - st.estimate[s, 1])
            if d < best:
                best = d
                st.suspended[s] = k
        if st.suspended[s] >= 0:
            _shift_kalman(s, positions, st.suspended[s], 1.0, p, st)


@njit(cache=True)
def _shift_kalman(s, positions, k, sign, p, st):
    """Swarm s's agents stop (sign +1) or resume (-1) subtracting registration k in Eq. 20: their
    Kalman outputs move by its model signal at their positions, so the filters agree at once with
    readings now taken the other way."""
    for i in range(p.starts[s], p.starts[s + 1]):
        ox = positions[i, 0] - st.registered[k, 0]
        oy = positions[i, 1] - st.registered[k, 1]
        st.kalman_f[i] += sign * g_sq(ox * ox + oy * oy, p.sig)


@njit(cache=True)
def _near_another(y0, y1, j, radius, st):
    """Whether (y0, y1) lies within ``radius`` of a registration other than j (-1: of any)."""
    for k in range(st.n_registered[0]):
        if k != j and math.hypot(st.registered[k, 0] - y0, st.registered[k, 1] - y1) < radius:
            return True
    return False


@njit(cache=True)
def register_estimate(s, t, y0, y1, radius, p, st):
    """Registers (y0, y1) for swarm s unless it lies within ``radius`` of a target already
    registered (``duplicate_radius``, or ``beside_radius`` for a target that a re-examination
    found beside one). Returns 1 if registered, else 0. With ``refine``, another swarm
    locating near it (within ``refine_radius`` + r_s of its estimate) and re-examining no
    registration yet re-examines this one (:func:`settle_registration`), so two swarms that
    locate one target at once register it once."""
    if _near_another(y0, y1, -1, radius, st):
        return 0
    n = st.n_registered[0]
    st.registered[n, 0] = y0
    st.registered[n, 1] = y1
    st.reg_time[n] = t
    st.reg_swarm[n] = s
    st.n_registered[0] = n + 1
    st.reg_version[0] += 1
    if p.refine:  # another swarm locating the same target re-examines this registration
        for s2 in range(st.phase.shape[0]):
            if s2 != s and st.phase[s2] == LOCATING and st.suspended[s2] < 0:
                if math.hypot(st.estimate[s2, 0] - y0, st.estimate[s2, 1] - y1) < p.refine_radius + p.sig.rs:
                    st.suspended[s2] = n  # its agents never subtracted it: nothing to shift
    return 1


@njit(cache=True)
def _principal_axis(positions, values, n):
    """The unit direction of largest spread of the f-weighted register (negative f as 0)."""
    cx, cy = weighted_centre(positions, values, n)
    sxx = 0.0
    syy = 0.0
    sxy = 0.0
    for k in range(n):
        w = values[k] if values[k] > 0.0 else 0.0
        dx = positions[k, 0] - cx
        dy = positions[k, 1] - cy
        sxx += w * dx * dx
        syy += w * dy * dy
        sxy += w * dx * dy
    angle = 0.5 * math.atan2(2.0 * sxy, sxx - syy)
    return math.cos(angle), math.sin(angle)


@njit(cache=True, _nrt=True)  # its rare checks allocate; the hot path runs without NRT
def settle_registration(s, t, y0, y1, p, st):
    """What swarm s's stabilised estimate (y0, y1) becomes (Section 4's registration, with our
    rules). Returns the number of new registrations.

    - ``refine``: a swarm that started locating within ``refine_radius`` + r_s of a registered
      target j (its consensus may form up to r_s from the target it reads) has re-examined j:
      its agents left j out of Eq. 20 meanwhile (:func:`start_locating`), so its register holds
      j's signal. :func:`_j_moved_or_another` decides whether the target found is j (then j
      moves to it: an imprecise registration corrected) or another beside j (then it is
      registered unless within ``beside_radius`` of a registration, and j moves only if
      fitting both together explains the register significantly better:
      :func:`_refit_beside`), or that the register cannot tell (nothing changes). Another
      target found beside j but too close to register, with j kept where it is, leaves the
      pair unresolved: with ``leave_unresolved`` the swarm marks the site
      (``unresolved_site``) and does not locate again until it has left it
      (:func:`may_locate`).
    - ``multi_target``: otherwise, one target is compared with two on the register itself, so
      overlapping targets are registered separately.
    - else the estimate is registered (unless within ``duplicate_radius`` of one).
    """
    j = st.suspended[s]
    if p.refine and j >= 0:
        verdict, z0, z1 = _j_moved_or_another(s, y0, y1, j, p, st)
        if verdict == UNDECIDED:
            return 0
        if verdict == MOVED:  # (z0, z1): the one target
            st.registered[j, 0] = z0
            st.registered[j, 1] = z1
            st.reg_version[0] += 1
            return 0
        out = _refit_beside(s, j, z0, z1, p, st)
        moved = out[0] != st.registered[j, 0] or out[1] != st.registered[j, 1]
        if moved:
            st.registered[j, 0] = out[0]
            st.registered[j, 1] = out[1]
            st.reg_version[0] += 1
        made = register_estimate(s, t, out[2], out[3], p.beside_radius, p, st)
        if made == 0 and not moved and p.leave_unresolved:
            st.unresolved_site[s, 0] = st.centre[s, 0]
            st.unresolved_site[s, 1] = st.centre[s, 1]
        return made
    size = st.reg_size[s]
    pos = st.reg_pos[s]
    if p.multi_target and size >= 8:
        ax, ay = _principal_axis(pos, st.reg_val[s], size)
        half = 0.4 * p.sig.rs
        start = np.zeros(4)
        start[0] = y0 - half * ax
        start[1] = y1 - half * ay
        start[2] = y0 + half * ax
        start[3] = y1 + half * ay
        two, out = one_or_two(pos, st.reg_val[s], size, p.sig, y0, y1, start, p.min_separation,
                              p.split_correlation, st.lm_work)
        if two == 2:
            return (register_estimate(s, t, out[0], out[1], p.duplicate_radius, p, st)
                    + register_estimate(s, t, out[2], out[3], p.duplicate_radius, p, st))
    return register_estimate(s, t, y0, y1, p.duplicate_radius, p, st)


ANOTHER = 0  # the target found is another beside j
MOVED = 1    # the target found is j, imprecisely registered
UNDECIDED = 2
#: The evidence one explanation of a register needs over another with as many coordinates:
#: 2 log(likelihood ratio) > 2, Kass and Raftery's "positive" evidence (likelihood ratio e).
REFINE_EVIDENCE = 2.0


@njit(cache=True)
def _j_moved_or_another(s, y0, y1, j, p, st):
    """Swarm s re-examined registration j and found one target at (y0, y1): either j was
    imprecise and that target is j (the register, which holds j's signal, is explained by one
    target alone, fitted from (y0, y1) or from j, whichever fits better: *moved*), or it is
    another target beside j (explained by j where it is plus a target z fitted with j's model
    as background: *another*). *Another* is two targets where one may do, so it needs the test
    that splits one target into two (``controllers.locating.two_explain_better``), or (y0, y1)
    ``refine_radius`` or more from j.
    *Moved* needs its likelihood ratio over *another* (m log(RSS_another / RSS_moved), m = n /
    ``split_correlation`` independent errors) above ``REFINE_EVIDENCE``, or the one target
    within ``duplicate_radius`` of j, and no other registration within ``duplicate_radius``.
    Otherwise the register cannot tell (it holds too little of j's disc): *undecided*, and
    nothing changes, since moving j could lose a target and registering z count one twice.
    Returns (verdict, z0, z1): z the other target for *another*, the one target for *moved*."""
    size = st.reg_size[s]
    pos = st.reg_pos[s]
    vals = st.reg_val[s]
    rx = st.registered[j, 0]
    ry = st.registered[j, 1]
    beside = np.empty(size)
    for k in range(size):
        ox = pos[k, 0] - rx
        oy = pos[k, 1] - ry
        beside[k] = vals[k] - g_sq(ox * ox + oy * oy, p.sig)
    ok, z0, z1, _, _ = fit_target(pos, beside, size, p.sig, True, y0, y1, p.min_spread_fraction, st.lm_work)
    if not ok:
        z0 = y0
        z1 = y1
    # one target: the best fit of the whole register, from the swarm's estimate or from j
    cost_moved = single_cost(y0, y1, pos, vals, size, p.sig)
    ok_j, j0, j1, _, _ = fit_target(pos, vals, size, p.sig, True, rx, ry, p.min_spread_fraction, st.lm_work)
    if ok_j:
        cost_j = single_cost(j0, j1, pos, vals, size, p.sig)
        if cost_j < cost_moved:
            y0 = j0
            y1 = j1
            cost_moved = cost_j
    away = math.hypot(y0 - rx, y1 - ry)
    if away >= p.refine_radius:
        return ANOTHER, z0, z1
    cost_beside = single_cost(z0, z1, pos, beside, size, p.sig)
    m = max(size / p.split_correlation, 1.0)
    evidence = m * math.log(max(cost_moved, 1e-300) / max(cost_beside, 1e-300))
    if ok and two_explain_better(cost_moved, cost_beside, size, p.split_correlation):
        return ANOTHER, z0, z1
    if away < p.duplicate_radius or evidence < -REFINE_EVIDENCE:
        if _near_another(y0, y1, j, p.duplicate_radius, st):
            return UNDECIDED, y0, y1  # j would become a copy of another registration
        return MOVED, y0, y1
    return UNDECIDED, y0, y1


@njit(cache=True)
def _refit_beside(s, j, z0, z1, p, st):
    """Registration j and another target found beside it at z: returns (4,) j's and the
    other's positions. Fitted together (the two-target Eq. 19 from j and z) when the register
    demands it: the pair fit converges, explains the register better than j kept where it is by
    the likelihood-ratio test (``controllers.locating.two_explain_better``: two more
    coordinates), its two lie ``min_separation`` apart, j's part moves less than
    ``refine_radius`` and lies within r_s of a sample. Otherwise j stays and z is returned."""
    size = st.reg_size[s]
    pos = st.reg_pos[s]
    vals = st.reg_val[s]
    out = np.zeros(4)
    out[0] = st.registered[j, 0]
    out[1] = st.registered[j, 1]
    out[2] = z0
    out[3] = z1
    if size < 8:
        return out
    y, cost_pair, status = lm_solve_pair(out.copy(), pos, vals, size, p.sig, LM_FTOL, LM_XTOL, LM_GTOL,
                                         LM_MAX_EVALUATIONS)
    if status <= 0 or math.hypot(y[0] - y[2], y[1] - y[3]) < p.min_separation:
        return out
    if math.hypot(y[0] - out[0], y[1] - out[1]) >= p.refine_radius or _near_another(y[0], y[1], j,
                                                                                     p.duplicate_radius, st):
        return out
    cost_kept = 0.0
    for k in range(size):
        ax = pos[k, 0] - out[0]
        ay = pos[k, 1] - out[1]
        bx = pos[k, 0] - z0
        by = pos[k, 1] - z1
        cost_kept += (g_sq(ax * ax + ay * ay, p.sig) + g_sq(bx * bx + by * by, p.sig) - vals[k]) ** 2
    if not two_explain_better(0.5 * cost_kept, cost_pair, size, p.split_correlation):
        return out
    for k in range(2):
        near = np.inf
        for i in range(size):
            near = min(near, math.hypot(y[2 * k] - pos[i, 0], y[2 * k + 1] - pos[i, 1]))
        if not near < p.sig.rs:
            return out
    return y


@njit(cache=True)
def return_to_search(s, t, positions, p, st):
    """Swarm s leaves the locating phase: Eq. 11 restored, with ``reset_on_return`` its agents'
    CUSUM reset (they still read the residual of the target just left, and would trip the
    consensus again at once), a new random heading and flight time."""
    st.phase[s] = SEARCHING
    st.alpha[s] = p.alpha
    st.C_o[s] = p.C_o
    st.steer_gain[s] = p.heading_gain
    st.C_c[s] = 0.0
    st.brake_gain[s] = 0.0
    st.estimate[s, 0] = math.nan
    st.estimate[s, 1] = math.nan
    st.reg_size[s] = 0
    st.fit_size[s] = 0
    if st.suspended[s] >= 0:
        _shift_kalman(s, positions, st.suspended[s], -1.0, p, st)
    st.suspended[s] = -1
    if p.reset_on_return:
        for i in range(p.starts[s], p.starts[s + 1]):
            st.cusum_U[i] = 0.0
            st.cusum_L[i] = 0.0
            st.status_b[i] = 0
    k = st.rand_pos[0]
    angle = -math.pi + 2.0 * math.pi * st.rand[k]
    st.heading[s, 0] = math.cos(angle)
    st.heading[s, 1] = math.sin(angle)
    st.next_turn[s] = t + levy_flight(st.rand[k + 1], p.mu, p.min_flight)
    st.rand_pos[0] = k + 2
    st.mode[s] = LEVY
    st.covered_since[s] = math.nan


@njit(cache=True)
def may_locate(s, p, st):
    """Whether searching swarm s may start locating: unless it has not yet left the site of its
    last unresolved re-examination (``unresolved_site``, see :func:`settle_registration`).
    It has left once its centre lies more than r_s + its radius from there, so that none of
    its agents still reads the pair; the site is then forgotten."""
    if math.isnan(st.unresolved_site[s, 0]):
        return True
    away = math.hypot(st.centre[s, 0] - st.unresolved_site[s, 0], st.centre[s, 1] - st.unresolved_site[s, 1])
    if away > p.sig.rs + st.radius[s]:
        st.unresolved_site[s, 0] = math.nan
        st.unresolved_site[s, 1] = math.nan
        return True
    return False


@njit(cache=True)
def locate(s, t, positions, p, st):
    """One control step of locating swarm s (Section 4). Returns 1 if it registered a target."""
    a = p.starts[s]
    b = p.starts[s + 1]
    if t - st.phase_start[s] >= p.halt_time:
        st.brake_gain[s] = 0.0
    n_sensing, size = append_sensing(st.status_b, a, b, positions, st.kalman_f, st.reg_pos[s], st.reg_val[s],
                                     st.reg_size[s], st.contributed)
    st.reg_size[s] = size
    if n_sensing:
        st.last_seen[s] = t
    if t >= st.next_estimate[s]:
        st.next_estimate[s] = t + p.estimate_interval
        had_latest = st.mon_count[s] > 0
        if size >= 3 and (size > st.fit_size[s] or not p.fresh_data):
            st.fit_size[s] = size
            ok, y0, y1, _, _ = fit_target(st.reg_pos[s], st.reg_val[s], size, p.sig, p.warm_start,
                                          st.estimate[s, 0], st.estimate[s, 1], p.min_spread_fraction,
                                          st.lm_work, True)
            record_estimate_kernel(st.mon_recent, st.mon_count, st.mon_next, s, y0, y1, ok)
            if ok:
                st.estimate[s, 0] = y0
                st.estimate[s, 1] = y1
        if not had_latest and st.mon_count[s] == 0:
            _stand_in_estimate(s, positions, p, st)
    verdict = verdict_kernel(t, size, st.mon_recent, st.mon_count, s, st.last_seen[s], st.mon_start[s],
                             p.min_samples, p.tolerance, p.lost_timeout, p.max_duration)
    if verdict == LOCATED:
        contributors = 0
        for i in range(a, b):
            if st.contributed[i]:
                contributors += 1
        if contributors < st.min_contributors[s]:
            verdict = CONTINUE  # one or two agents' samples cannot triangulate
    made = 0
    if verdict == LOCATED:
        j = (st.mon_next[s] - 1) % p.window
        made = settle_registration(s, t, st.mon_recent[s, j, 0], st.mon_recent[s, j, 1], p, st)
    if verdict != CONTINUE:
        return_to_search(s, t, positions, p, st)
    return made


@njit(cache=True, _nrt=False)  # callees inherit it: no reference counting of the state's arrays per call
def control_step(t, positions, velocities, readings, valid, p, st, forces):
    """One control step of every swarm, in place (see the module docstring).

    ``positions``, ``velocities`` (N, 2): tracked planar state of every agent; ``readings``
    (N,): raw sensor readings; ``valid`` (N,) bool: False where a reading is missing;
    ``p``: :class:`controllers.state.ControlParams`; ``st``:
    :class:`controllers.state.ControlState` (with room for this step:
    ``controllers.state.room_for_step``). Writes the desired planar force per agent into
    ``forces`` (N, 2); returns the number of registrations made.
    """
    n_reg = st.n_registered[0]
    for s in range(st.phase.shape[0]):
        for i in range(p.starts[s], p.starts[s + 1]):
            st.skip[i] = st.suspended[s]
    filter_agents(positions, readings, valid, st.working, st.registered, n_reg, st.skip, p.sig, p.Q, p.R, p.B, p.U_bar,
                  p.L_bar, st.kalman_f, st.kalman_P, st.cusum_U, st.cusum_L, st.status_b, st.corrected)
    swarm_geometry(positions, p.starts, st.working, st.status_b, st.centre, st.radius, st.count)
    n_swarms = st.phase.shape[0]
    for s in range(n_swarms):
        if st.phase[s] == SEARCHING and may_locate(s, p, st) and st.count[s] >= st.consensus_count[s]:
            start_locating(s, t, positions, p, st)
    made = 0
    for s in range(n_swarms):
        if st.phase[s] == LOCATING:
            made += locate(s, t, positions, p, st)
    steer_searching(t, positions, velocities, p, st)
    for s in range(n_swarms):
        for k in range(2):
            e = st.estimate[s, k]
            st.estimate_for_force[s, k] = e if math.isfinite(e) else 0.0
    swarm_forces(positions, velocities, p.starts, st.working, st.alpha, st.C_o, st.C_c, st.estimate_for_force,
                 st.heading, st.steer_gain, st.brake_gain, p.beta, p.C_r, p.l_r, p.C_a, p.l_a, p.speed, forces,
                 st.pair_work)
    if p.wall_repulsion > 0.0:
        add_wall_forces(positions, st.working, p.arena, p.wall_repulsion, p.wall_reach, forces)
    return made

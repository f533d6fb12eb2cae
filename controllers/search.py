"""The searching phase of Section 3.2: Lévy-flight headings confined to a region.

A searching swarm flies along a commanded heading; after a flight time drawn from
P(dt) ~ dt^-mu (Eq. 13) it turns by a uniformly random angle. A swarm whose centre
comes within a margin of its region's boundary while heading outward has that heading
component reflected, so it turns back inward before any agent reaches a wall.

The numpy functions are the readable specification; :func:`steer_searching` is the
compiled steering of one control step.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from controllers.coverage import band_uncovered, cell_of, mark_coverage, ray_uncovered, wall_leg_uncovered


def levy_flight_times(rng: np.random.Generator, mu: float, min_flight: float, size: int | None = None) -> np.ndarray | float:
    """Flight times with density P(dt) = (mu - 1) t_min^(mu-1) dt^-mu for dt >= t_min (Eq. 13).

    Inverse-CDF sampling: dt = t_min u^(-1 / (mu - 1)) with u uniform in (0, 1].
    """
    if not 1.0 < mu < 3.0:
        raise ValueError(f"mu must be in (1, 3), got {mu}")
    return levy_flight_times_of(rng.random(size), mu, min_flight)


def levy_flight_times_of(u, mu: float, min_flight: float):
    """The flight times of uniform doubles ``u`` in [0, 1): t_min (1 - u)^(-1 / (mu - 1))
    (1 - u is in (0, 1], so it never divides by zero)."""
    return min_flight * (1.0 - np.asarray(u, dtype=float)) ** (-1.0 / (mu - 1.0))


def fit_tail_exponent(samples: np.ndarray, min_flight: float) -> float:
    """Maximum-likelihood (Hill) estimate of mu from flight times above min_flight."""
    x = np.asarray(samples, dtype=float)
    x = x[x >= min_flight]
    return 1.0 + len(x) / float(np.sum(np.log(x / min_flight)))


def divide_regions(arena_size: float, n_swarms: int) -> np.ndarray:
    """Split [0, L]^2 into n_swarms equal rectangles (divide-and-conquer, Section 5).

    The grid is rows x cols with rows the largest divisor of n_swarms not above its square
    root, so 2 -> 1 x 2, 4 -> 2 x 2, 8 -> 2 x 4, 16 -> 4 x 4. Returns (S, 4) rows of
    [xmin, ymin, xmax, ymax], row-major from the lower-left corner.
    """
    rows = max(d for d in range(1, int(math.isqrt(n_swarms)) + 1) if n_swarms % d == 0)
    cols = n_swarms // rows
    w, h = arena_size / cols, arena_size / rows
    return np.array([[c * w, r * h, (c + 1) * w, (r + 1) * h] for r in range(rows) for c in range(cols)], dtype=float)


def roam_regions(arena_size: float, n_swarms: int) -> np.ndarray:
    """Every swarm may use the whole arena (the paper's policy without divide-and-conquer)."""
    return np.tile(np.array([0.0, 0.0, arena_size, arena_size]), (n_swarms, 1))


def random_headings(rng: np.random.Generator, size: int) -> np.ndarray:
    """Unit vectors at uniformly random angles, (size, 2)."""
    angle = rng.uniform(-np.pi, np.pi, size)
    return np.stack([np.cos(angle), np.sin(angle)], axis=1)


def rotate_headings(heading: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Turn unit headings (k, 2) by angles (k,)."""
    c, s = np.cos(angle), np.sin(angle)
    return np.stack([c * heading[:, 0] - s * heading[:, 1], s * heading[:, 0] + c * heading[:, 1]], axis=1)


def outer_sides(regions: np.ndarray) -> np.ndarray:
    """(S, 4) mask of the region sides [xmin, ymin, xmax, ymax] that lie on the arena's walls.

    The arena is the union of the regions, so under ``roam`` every side is a wall and under
    ``divide`` the sides shared with a neighbour are not.
    """
    lo, hi = regions[:, :2].min(axis=0), regions[:, 2:].max(axis=0)
    return np.concatenate([np.isclose(regions[:, :2], lo), np.isclose(regions[:, 2:], hi)], axis=1)


def edge_margins(regions: np.ndarray, wall_side: np.ndarray, radius: np.ndarray, wall_margin: float,
                 region_margin: float) -> np.ndarray:
    """Per-side turn-back margins (S, 4) of searching swarms.

    At a wall a swarm turns back at ``wall_margin`` + its radius, so no agent touches it; at a
    side shared with a neighbour's region only the centre must stay inside, so ``region_margin``
    (the steering overshoot) suffices and the swarm's sensing reaches across the border, leaving
    no unsearched strip between regions. Both are capped at 0.3 of the region's smaller extent.
    """
    extent = np.minimum(regions[:, 2] - regions[:, 0], regions[:, 3] - regions[:, 1])
    cap = 0.3 * extent
    at_wall = np.minimum(wall_margin + radius, cap)
    inside = np.minimum(region_margin, cap)
    return np.where(wall_side, at_wall[:, None], inside[:, None])


def turn_back_inward(heading: np.ndarray, centre: np.ndarray, regions: np.ndarray, margin: np.ndarray) -> np.ndarray:
    """Reflect, in place, each heading component that points out of the region near its edge.

    A swarm whose centre is within ``margin`` of an edge of its region and heads outward gets
    that component negated: a specular turn back inward before contact. ``margin`` is (S,)
    for all four sides or (S, 4) per side [xmin, ymin, xmax, ymax].
    Returns the mask (S,) of swarms that turned.
    """
    margin = np.asarray(margin, dtype=float)
    if margin.ndim == 1:
        margin = np.repeat(margin[:, None], 4, axis=1)
    low = centre < regions[:, :2] + margin[:, :2]
    high = centre > regions[:, 2:] - margin[:, 2:]
    flip = (low & (heading < 0)) | (high & (heading > 0))
    np.negative(heading, out=heading, where=flip)
    return flip.any(axis=1)


@njit(cache=True, inline="always")
def levy_flight(u, mu, min_flight):
    """:func:`levy_flight_times` of one uniform double ``u`` in [0, 1) (Eq. 13, inverse CDF)."""
    return min_flight * (1.0 - u) ** (-1.0 / (mu - 1.0))


#: Modes of a searching swarm.
LEVY, FOLLOW = 0, 1
#: Cells of the wall band looked at ahead of a swarm (whether to follow a wall, and when to stop).
BAND_AHEAD = 3


@njit(cache=True)
def _extreme(positions, a, b, working, axis, low):
    """The smallest (``low``) or largest coordinate along ``axis`` of the working agents a..b-1."""
    e = math.inf if low else -math.inf
    for i in range(a, b):
        if working[i]:
            v = positions[i, axis]
            e = min(e, v) if low else max(e, v)
    return e


@njit(cache=True)
def _take(st, k):
    """The next ``k`` uniform doubles' first index (the caller reads st.rand[i : i + k])."""
    i = st.rand_pos[0]
    st.rand_pos[0] = i + k
    return i


@njit(cache=True)
def levy_turn(s, t, p, st):
    """Eq. 13's turn of swarm s: a uniform random angle and a new flight time. With coverage
    memory, the heading is instead the best of ``coverage_candidates`` evenly spaced directions
    (a random rotation of the fan) by the uncovered cells a flight of that length would cross in
    the swarm's region, with ``wall_follow`` those of the wall band it would then follow too,
    each counted ``wall_leg_weight`` times, proportionally fewer for a swarm of fewer than
    ``wall_leg_agents`` agents (at least once; else a ray toward a wall scores only up to the
    wall, and walls go unvisited); the random turn is kept when every candidate crosses
    covered ground only."""
    i = _take(st, 3)
    flight = levy_flight(st.rand[i + 1], p.mu, p.min_flight)
    turned = False
    if p.coverage:
        weight = max(1.0, p.wall_leg_weight * min(1.0, (p.starts[s + 1] - p.starts[s]) / p.wall_leg_agents))
        best = 0.0
        bx = 0.0
        by = 0.0
        for k in range(p.coverage_candidates):
            angle = -math.pi + 2.0 * math.pi * (st.rand[i + 2] + k / p.coverage_candidates)
            hx = math.cos(angle)
            hy = math.sin(angle)
            score = float(ray_uncovered(st.coverage, s, st.centre[s, 0], st.centre[s, 1], hx, hy, p.speed * flight,
                                        st.region[s], p.arena, p.coverage_cell))
            if p.wall_follow:
                score += weight * wall_leg_uncovered(st.coverage, s, st.centre[s, 0], st.centre[s, 1], hx, hy,
                                                     p.speed * flight, st.region[s], st.wall_side[s], p.arena,
                                                     p.coverage_cell)
            if score > best:
                best = score
                bx = hx
                by = hy
        if best > 0:
            st.heading[s, 0] = bx
            st.heading[s, 1] = by
            turned = True
    if not turned:
        angle = -math.pi + 2.0 * math.pi * st.rand[i]
        c = math.cos(angle)
        sn = math.sin(angle)
        hx = st.heading[s, 0]
        hy = st.heading[s, 1]
        st.heading[s, 0] = c * hx - sn * hy
        st.heading[s, 1] = sn * hx + c * hy
    st.next_turn[s] = t + flight
    st.covered_since[s] = math.nan


@njit(cache=True)
def _end_follow(s, t, p, st):
    """A wall-following leg ends: the swarm leaves the wall along its inward normal turned by a
    uniform angle in [-60, 60] degrees, on a new flight."""
    k = st.follow_side[s]
    axis = k % 2
    inward = 1.0 if k < 2 else -1.0
    i = _take(st, 2)
    angle = (st.rand[i] - 0.5) * (2.0 * math.pi / 3.0)
    nx = inward if axis == 0 else 0.0
    ny = inward if axis == 1 else 0.0
    c = math.cos(angle)
    sn = math.sin(angle)
    st.heading[s, 0] = c * nx - sn * ny
    st.heading[s, 1] = sn * nx + c * ny
    st.mode[s] = LEVY
    st.next_turn[s] = t + levy_flight(st.rand[i + 1], p.mu, p.min_flight)
    st.covered_since[s] = math.nan


@njit(cache=True)
def _mean_velocity(velocities, a, b, working, axis):
    total = 0.0
    n = 0
    for i in range(a, b):
        if working[i]:
            total += velocities[i, axis]
            n += 1
    return total / max(n, 1)


@njit(cache=True)
def _follow(s, t, positions, velocities, p, st):
    """One step of a wall-following leg: fly along wall ``follow_side`` in direction
    ``follow_sign`` with the outermost agent held at ``wall_clearance`` from it (the heading's
    normal part is a PD law: ``follow_gain`` times the distance error, plus the swarm's mean
    velocity toward the wall over its cruise speed, so a swarm arriving fast is turned as
    hard as the turn-back rule would); at a corner, go on along the next wall if its band is
    uncovered; stop where the band ahead is covered."""
    a = p.starts[s]
    b = p.starts[s + 1]
    region = st.region[s]
    for _ in range(2):  # at most one corner per step
        k = st.follow_side[s]
        axis = k % 2
        tangent = 1 - axis
        low = k < 2
        inward = 1.0 if low else -1.0
        sign = st.follow_sign[s]
        ahead_side = tangent + (2 if sign > 0 else 0)
        lead = _extreme(positions, a, b, st.working, tangent, sign < 0)
        d_ahead = region[ahead_side] - lead if sign > 0 else lead - region[ahead_side]
        if d_ahead >= p.wall_clearance:
            break
        if st.wall_side[s, ahead_side] and band_uncovered(st.coverage, s, ahead_side, region[k], inward, BAND_AHEAD,
                                                           region, p.arena, p.coverage_cell) > 0:
            st.follow_side[s] = ahead_side  # round the corner, away from the wall just followed
            st.follow_sign[s] = inward
            continue
        _end_follow(s, t, p, st)
        return
    k = st.follow_side[s]
    axis = k % 2
    tangent = 1 - axis
    low = k < 2
    inward = 1.0 if low else -1.0
    sign = st.follow_sign[s]
    if band_uncovered(st.coverage, s, k, st.centre[s, tangent], sign, BAND_AHEAD, region, p.arena,
                      p.coverage_cell) == 0:
        _end_follow(s, t, p, st)
        return
    outer = _extreme(positions, a, b, st.working, axis, low)
    d_outer = outer - region[k] if low else region[k] - outer
    toward = -inward * _mean_velocity(velocities, a, b, st.working, axis)
    away = min(max(p.follow_gain * (p.wall_clearance - d_outer) + toward / p.speed, -0.7), 1.0)
    h_n = inward * away
    norm = math.sqrt(1.0 + h_n * h_n)
    st.heading[s, tangent] = sign / norm
    st.heading[s, axis] = h_n / norm


@njit(cache=True)
def _home_in(s, positions, p, st):
    """(ours) A searching swarm some of whose agents sense a target (b = 1) but not yet enough for
    the consensus heads for them: its heading points from its centre to their mean position, and
    no Lévy turn takes it away meanwhile, so more of its agents come over the target. Returns
    whether it is homing (the sensing agents are not at its centre already). With ``home_pull``
    > 0 the target potential of Eq. 14, of that strength, pulls the swarm onto their mean too."""
    sx = 0.0
    sy = 0.0
    k = 0
    for i in range(p.starts[s], p.starts[s + 1]):
        if st.working[i] and st.status_b[i] == 1:
            sx += positions[i, 0]
            sy += positions[i, 1]
            k += 1
    if k == 0:
        return False
    mx = sx / k
    my = sy / k
    if p.home_pull > 0.0:  # and the target potential of Eq. 14 pulls the swarm together on them
        st.C_c[s] = p.home_pull
        st.estimate[s, 0] = mx
        st.estimate[s, 1] = my
    dx = mx - st.centre[s, 0]
    dy = my - st.centre[s, 1]
    d = math.hypot(dx, dy)
    if not d > 0.1 * p.sig.rs:
        return False
    st.heading[s, 0] = dx / d
    st.heading[s, 1] = dy / d
    return True


@njit(cache=True)
def _release_region(s, p, st):
    """Swarm s's region is covered: it may search the whole arena from now on."""
    for k in range(4):
        st.region[s, k] = p.arena[k]
        st.wall_side[s, k] = True
    st.released[s] = True


@njit(cache=True)
def steer_searching(t, positions, velocities, p, st):
    """The searching swarms' steering of one control step, in place.

    Eq. 13: a searching swarm whose flight is over turns (:func:`levy_turn`). Then each
    heading component that points out of the swarm's region near an edge is reflected
    (:func:`turn_back_inward`'s rule with :func:`edge_margins`' margins). With
    ``wall_clearance`` > 0 a wall side is judged by the outermost agent instead of the
    centre: the swarm turns when that agent is within ``wall_clearance`` of the wall, so its
    agents sense right up to it. With coverage memory, a flight over ground the swarm has
    already covered for ``covered_cut`` ends early, a swarm whose assigned region is covered
    to ``release_fraction`` may search the whole arena, and with ``wall_follow`` a swarm that
    reaches a wall whose band ahead is uncovered follows it (:func:`_follow`). A homing swarm
    (``home_in``: :func:`_home_in`) steers for its sensing agents, a wall-following one too:
    no Lévy turn and no wall-following step meanwhile, and only its region's borders turn it
    back (with the virtual wall on, which keeps its agents off a wall).
    """
    n_swarms = st.phase.shape[0]
    if p.coverage:
        mark_coverage(positions, p.starts, st.working, p.arena, p.coverage_cell, st.coverage, p.region_cells,
                      st.region_covered)
    for s in range(n_swarms):
        if p.coverage and not st.released[s] and st.region_covered[s] >= p.release_fraction * p.region_cell_count[s]:
            _release_region(s, p, st)
        if st.phase[s] != 0:
            continue
        homing = False
        if p.home_in:
            st.C_c[s] = 0.0
            st.estimate[s, 0] = math.nan
            st.estimate[s, 1] = math.nan
            if st.count[s] > 0:
                homing = _home_in(s, positions, p, st)
        if st.mode[s] == FOLLOW and not homing:
            _follow(s, t, positions, velocities, p, st)
            continue
        if p.coverage and p.covered_cut > 0.0:
            ax = st.centre[s, 0] + p.coverage_cell * st.heading[s, 0]
            ay = st.centre[s, 1] + p.coverage_cell * st.heading[s, 1]
            i, j = cell_of(ax, ay, p.arena, p.coverage_cell, st.coverage.shape[1])
            if st.coverage[s, i, j]:
                if math.isnan(st.covered_since[s]):
                    st.covered_since[s] = t
                elif t - st.covered_since[s] >= p.covered_cut:
                    st.next_turn[s] = t
            else:
                st.covered_since[s] = math.nan
        if not homing and t >= st.next_turn[s]:
            levy_turn(s, t, p, st)
        region = st.region[s]
        cap = 0.3 * min(region[2] - region[0], region[3] - region[1])
        for k in range(4):
            axis = k % 2
            low = k < 2
            h = st.heading[s, axis]
            if not (h < 0.0 if low else h > 0.0):
                continue
            wall = st.wall_side[s, k]
            if homing and wall and p.wall_repulsion > 0.0:
                continue  # up to a wall (the virtual wall keeps its agents off it), never over a border
            if wall and p.wall_clearance > 0.0:
                e = _extreme(positions, p.starts[s], p.starts[s + 1], st.working, axis, low)
                near = e < region[k] + p.wall_clearance if low else e > region[k] - p.wall_clearance
            else:
                margin = min(p.wall_margin + st.radius[s], cap) if wall else min(p.region_margin, cap)
                c = st.centre[s, axis]
                near = c < region[k] + margin if low else c > region[k] - margin
            if not near:
                continue
            if wall and p.wall_follow and p.wall_clearance > 0.0:
                along = st.centre[s, 1 - axis]
                up = band_uncovered(st.coverage, s, k, along, 1.0, BAND_AHEAD, region, p.arena, p.coverage_cell)
                down = band_uncovered(st.coverage, s, k, along, -1.0, BAND_AHEAD, region, p.arena, p.coverage_cell)
                if up > 0 or down > 0:
                    st.mode[s] = FOLLOW
                    st.follow_side[s] = k
                    st.follow_sign[s] = 1.0 if up >= down else -1.0
                    _follow(s, t, positions, velocities, p, st)
                    break
            st.heading[s, axis] = -h

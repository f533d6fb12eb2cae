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


@njit(cache=True)
def steer_searching(t, phase, next_turn, heading, centre, radius, regions, wall_side, wall_margin, region_margin,
                    mu, min_flight, rand, rand_pos):
    """The searching swarms' steering of one control step, in place.

    Eq. 13: every searching swarm whose flight is over (``t >= next_turn``) turns by a
    uniform random angle in [-pi, pi) and draws its next flight time (first all the angles,
    then all the flight times, from the uniform doubles ``rand`` at ``rand_pos[0]``, as
    :func:`rotate_headings` and :func:`levy_flight_times` draw them). Then each swarm's
    heading components that point out of its region near an edge are reflected
    (:func:`turn_back_inward` with the margins of :func:`edge_margins`; a swarm that is not
    searching has margin 0).
    """
    n_swarms = phase.shape[0]
    p = rand_pos[0]
    for s in range(n_swarms):
        if phase[s] == 0 and t >= next_turn[s]:
            angle = -math.pi + 2.0 * math.pi * rand[p]
            p += 1
            c = math.cos(angle)
            sn = math.sin(angle)
            hx = heading[s, 0]
            hy = heading[s, 1]
            heading[s, 0] = c * hx - sn * hy
            heading[s, 1] = sn * hx + c * hy
    for s in range(n_swarms):
        if phase[s] == 0 and t >= next_turn[s]:
            next_turn[s] = t + levy_flight(rand[p], mu, min_flight)
            p += 1
    rand_pos[0] = p
    for s in range(n_swarms):
        cap = 0.3 * min(regions[s, 2] - regions[s, 0], regions[s, 3] - regions[s, 1])
        at_wall = min(wall_margin + radius[s], cap)
        inside = min(region_margin, cap)
        for k in range(2):
            m_low = 0.0
            m_high = 0.0
            if phase[s] == 0:
                m_low = at_wall if wall_side[s, k] else inside
                m_high = at_wall if wall_side[s, k + 2] else inside
            h = heading[s, k]
            if (centre[s, k] < regions[s, k] + m_low and h < 0.0) or (centre[s, k] > regions[s, k + 2] - m_high
                                                                        and h > 0.0):
                heading[s, k] = -h

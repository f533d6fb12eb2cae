"""Coverage memory (ours; the paper's future work: "an anisotropic Lévy search ... take
previously covered paths into account"). Compiled rules of the searching phase that read it.

Each swarm keeps a coarse map of the ground it has sensed: the arena cut into square cells
of side ``coverage_cell``; a cell is covered once a working agent of the swarm has been in
it (an agent senses targets within r_s around it, and the cell is of the order of r_s).
The map is plain state (``ControlState.coverage``, (S, G, G) booleans), so a testbed's
planner carries it like any other state. It is read by:

- :func:`ray_uncovered`: the uncovered cells a straight flight would cross, and
  :func:`wall_leg_uncovered`: those of the wall band it would follow after reaching a wall,
  which together score the candidate headings of a Lévy turn (``search.steer_searching``);
- :func:`band_uncovered`: the uncovered cells of the wall band ahead, which decides whether a
  swarm at a wall follows it (a wall-following leg) or turns back;
- the covered fraction of a swarm's own region, which releases it to the whole arena once
  its region is done (divide-and-conquer: it then helps elsewhere).

Every rule here is one compiled function, written once; the numpy reference step
(``controllers.reference``) runs the same functions' Python source (``py_func``), and
tests/test_coverage.py tests each rule on hand-made maps.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def cell_of(x, y, arena, cell, n):
    """The (column, row) of point (x, y) in a map of n x n cells of side ``cell`` over ``arena``."""
    i = int(math.floor((x - arena[0]) / cell))
    j = int(math.floor((y - arena[1]) / cell))
    return min(max(i, 0), n - 1), min(max(j, 0), n - 1)


@njit(cache=True)
def mark_coverage(positions, starts, working, arena, cell, coverage, region_cells_mask, region_covered):
    """Every working agent's cell becomes covered in its swarm's map; ``region_covered[s]``
    counts the newly covered cells that lie in swarm s's assigned region."""
    n = coverage.shape[1]
    for s in range(starts.shape[0] - 1):
        for a in range(starts[s], starts[s + 1]):
            if not working[a]:
                continue
            x = positions[a, 0]
            y = positions[a, 1]
            if not (math.isfinite(x) and math.isfinite(y)):
                continue
            i, j = cell_of(x, y, arena, cell, n)
            if not coverage[s, i, j]:
                coverage[s, i, j] = True
                if region_cells_mask[s, i, j]:
                    region_covered[s] += 1


@njit(cache=True)
def ray_uncovered(coverage, s, x0, y0, hx, hy, length, region, arena, cell):
    """Uncovered cells of swarm s's map that a flight from (x0, y0) along unit heading (hx, hy)
    for ``length`` crosses inside ``region`` (sampled every half cell, each cell counted once)."""
    n = coverage.shape[1]
    steps = int(length / (0.5 * cell)) + 1
    last_i = -1
    last_j = -1
    count = 0
    for k in range(1, steps + 1):
        d = min(k * 0.5 * cell, length)
        x = x0 + d * hx
        y = y0 + d * hy
        if x < region[0] or y < region[1] or x > region[2] or y > region[3]:
            break
        i, j = cell_of(x, y, arena, cell, n)
        if i == last_i and j == last_j:
            continue
        last_i = i
        last_j = j
        if not coverage[s, i, j]:
            count += 1
    return count


@njit(cache=True)
def band_uncovered(coverage, s, side, along, sign, ahead, region, arena, cell):
    """Uncovered cells of the wall band (the row or column of cells along ``side`` of ``region``:
    0 xmin, 1 ymin, 2 xmax, 3 ymax) from coordinate ``along`` onward in direction ``sign``
    (+1 or -1) for ``ahead`` cells."""
    n = coverage.shape[1]
    axis = side % 2          # the wall's normal axis: 0 for x walls, 1 for y walls
    wall = region[side]
    inset = 0.5 * cell if side < 2 else -0.5 * cell
    count = 0
    for k in range(ahead):
        t = along + sign * (k + 0.5) * cell
        lo = region[1 - axis]
        hi = region[3 - axis]
        if t < lo or t > hi:
            break
        if axis == 0:
            i, j = cell_of(wall + inset, t, arena, cell, n)
        else:
            i, j = cell_of(t, wall + inset, arena, cell, n)
        if not coverage[s, i, j]:
            count += 1
    return count


@njit(cache=True)
def wall_leg_uncovered(coverage, s, x0, y0, hx, hy, length, region, wall_side, arena, cell):
    """Uncovered cells of the wall band a flight from (x0, y0) along (hx, hy) for ``length``
    would follow after reaching a wall of ``region`` (a side where ``wall_side``): the flight
    left at the wall, in whichever direction along it holds more (a swarm at a wall with an
    uncovered band follows it: ``search.steer_searching``). 0 if it reaches no wall."""
    hit = length
    side = -1
    for k in range(4):
        axis = k % 2
        h = hx if axis == 0 else hy
        origin = x0 if axis == 0 else y0
        if (k < 2 and h < 0.0) or (k >= 2 and h > 0.0):
            d = (region[k] - origin) / h
            if 0.0 <= d < hit:
                hit = d
                side = k
    if side < 0 or not wall_side[side]:
        return 0
    ahead = int((length - hit) / cell)
    if ahead <= 0:
        return 0
    along = y0 + hit * hy if side % 2 == 0 else x0 + hit * hx
    up = band_uncovered(coverage, s, side, along, 1.0, ahead, region, arena, cell)
    down = band_uncovered(coverage, s, side, along, -1.0, ahead, region, arena, cell)
    return max(up, down)


def region_cell_mask(regions: np.ndarray, arena: np.ndarray, cell: float, n: int) -> np.ndarray:
    """(S, n, n) bool: the cells whose centres lie inside each swarm's assigned region."""
    centres = arena[0] + (np.arange(n) + 0.5) * cell, arena[1] + (np.arange(n) + 0.5) * cell
    cx, cy = np.meshgrid(centres[0], centres[1], indexing="ij")
    out = np.zeros((regions.shape[0], n, n), dtype=bool)
    for s, (x0, y0, x1, y1) in enumerate(regions):
        out[s] = (cx >= x0) & (cx <= x1) & (cy >= y0) & (cy <= y1)
    return out

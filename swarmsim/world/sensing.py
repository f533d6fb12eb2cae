"""The agents' sensors: raw readings s_i(t_k) of Eq. 1, some of them lost.

A reading is the true field (``targets.TargetField``) plus noise ``sigma * z``
(``noise.ScaledNoise``). :class:`SensorModel` draws the noise ahead in blocks of
``NOISE_BLOCK`` sensing steps from the sensor's Generator (a Generator fills a (K, N)
block with the numbers of K draws of (N,)), and the compiled :func:`sense` evaluates the
field and adds the noise. The simulation loop runs :func:`sense` inside its compiled
loop; :meth:`SensorModel.read` runs it one step at a time.

``dropout`` P: each reading is lost with probability P, independently per agent per
step, from a child Generator of the sensor's (``rng.spawn(1)``, which draws nothing from
``rng``), so the noise stream, and with it every reading that is not lost, is the same as
without dropout. ``disabled`` (N,) bool: agents (failed ones) that give no reading at
all. A lost reading is NaN and ``valid`` False.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from controllers.signal_model import Signal, g_sq, make_signal
from swarmsim.world.noise import ScaledNoise
from swarmsim.world.targets import TargetField


class TargetLookup(NamedTuple):
    """The targets, and for each square cell over them (of side r_s, or larger where the targets
    spread over more than ``MAX_LOOKUP_CELLS`` such cells an axis) the targets whose sensing disc
    reaches into it (``items[start[c]:start[c + 1]]``, cell c = ix * ny + iy, in target order).
    Targets are fixed, so :func:`field_at` reads an agent's cell instead of every target: the
    same terms in the same order (a target beyond r_s adds exactly 0), so the same bits."""

    targets: np.ndarray     # (M, 2)
    lo_x: float             # the grid's lower corner
    lo_y: float
    inv_cell: float         # 1 / cell side
    nx: int
    ny: int
    start: np.ndarray       # int64 (nx * ny + 1,)
    items: np.ndarray       # int64: target indices
    every: bool             # no grid (a non-finite target, or r_s <= 0): every target is visited


#: Cells of a TargetLookup along each axis at most (8 MB of cell starts).
MAX_LOOKUP_CELLS = 1024


def target_lookup(targets: np.ndarray, rs: float) -> TargetLookup:
    """:class:`TargetLookup` of ``targets`` (M, 2) with sensing radius ``rs``."""
    targets = np.ascontiguousarray(targets, dtype=float).reshape(-1, 2)
    if not len(targets) or not (rs > 0.0 and np.isfinite(targets).all()):
        return TargetLookup(targets, 0.0, 0.0, 1.0, 1, 1, np.zeros(2, dtype=np.int64), np.zeros(0, dtype=np.int64),
                            True)
    lo = targets.min(axis=0) - rs
    span = targets.max(axis=0) + rs - lo
    cell = max(float(rs), float(np.max(span)) / MAX_LOOKUP_CELLS)  # r_s, or larger for a huge spread of targets
    n = np.maximum(np.ceil(span / cell).astype(np.int64), 1)
    # A disc of radius r_s <= one cell reaches at most 3 cells an axis: the candidates are the 5 x 5
    # from one cell before that of its lower corner (one more each side against rounding), so the
    # work is per target, not per cell and target.
    first = np.floor((targets - rs - lo) / cell).astype(np.int64)
    sx, sy = np.meshgrid(np.arange(-1, 4), np.arange(-1, 4), indexing="ij")
    ix = (first[:, 0, None, None] + sx).ravel()
    iy = (first[:, 1, None, None] + sy).ravel()
    j = np.repeat(np.arange(len(targets)), sx.size)
    on_grid = (ix >= 0) & (ix < n[0]) & (iy >= 0) & (iy < n[1])
    ix, iy, j = ix[on_grid], iy[on_grid], j[on_grid]
    x0, y0 = lo[0] + ix * cell, lo[1] + iy * cell          # each candidate cell's lower corner
    tx, ty = targets[j, 0], targets[j, 1]
    # distance from the target to the cell (its closed square, grown a little against rounding)
    dx = np.maximum(np.maximum(x0 - tx, tx - (x0 + cell)), 0.0)
    dy = np.maximum(np.maximum(y0 - ty, ty - (y0 + cell)), 0.0)
    reach = np.hypot(dx, dy) <= rs * (1.0 + 1e-9) + 1e-9 * cell
    c, j = ix[reach] * n[1] + iy[reach], j[reach]
    order = np.lexsort((j, c))  # per cell, in target order
    start = np.concatenate([[0], np.cumsum(np.bincount(c, minlength=int(n[0] * n[1])))]).astype(np.int64)
    items = j[order].astype(np.int64)
    return TargetLookup(targets, float(lo[0]), float(lo[1]), 1.0 / cell, int(n[0]), int(n[1]), start, items, False)


@njit(cache=True)
def _field_term(px, py, targets, j, sig):
    """g of target j at p (0 from r_s on, NaN for a NaN distance)."""
    dx = px - targets[j, 0]
    dy = py - targets[j, 1]
    return g_sq(dx * dx + dy * dy, sig)


@njit(cache=True)
def field_at(px, py, lookup, sig):
    """sum_j g(|p - y_j|) over the targets (Eq. 1 without noise); targets beyond r_s add 0.

    Only the targets of p's cell of ``lookup`` are visited; a p off the grid is beyond r_s of
    every target (0); a non-finite p, or a lookup without a grid, visits them all."""
    targets = lookup.targets
    total = 0.0
    if lookup.every or not (math.isfinite(px) and math.isfinite(py)):
        for j in range(targets.shape[0]):
            total += _field_term(px, py, targets, j, sig)
        return total
    fx = (px - lookup.lo_x) * lookup.inv_cell
    fy = (py - lookup.lo_y) * lookup.inv_cell
    if not (0.0 <= fx < lookup.nx and 0.0 <= fy < lookup.ny):
        return total
    c = int(fx) * lookup.ny + int(fy)
    for k in range(lookup.start[c], lookup.start[c + 1]):
        total += _field_term(px, py, targets, lookup.items[k], sig)
    return total


@njit(cache=True)
def sense(positions, lookup, sig, sigma, z, drop, dropout, disabled, true_out, readings_out, valid_out):
    """Eq. 1 for every agent: the true field into ``true_out``, plus ``sigma * z`` into
    ``readings_out``; ``valid_out`` False (and the reading NaN) where the agent is
    ``disabled`` or its dropout draw ``drop[i]`` is below ``dropout``. ``lookup``: the
    targets' :class:`TargetLookup`."""
    for i in range(positions.shape[0]):
        field = field_at(positions[i, 0], positions[i, 1], lookup, sig)
        true_out[i] = field
        ok = not disabled[i] and (dropout == 0.0 or drop[i] >= dropout)
        valid_out[i] = ok
        readings_out[i] = field + sigma * z[i] if ok else math.nan


class SensorModel:
    """Raw readings of every agent (see the module docstring)."""

    #: Sensing steps of noise drawn at once: NOISE_BLOCK, fewer for large fleets (a block of at most
    #: NOISE_NUMBERS draws, never under MIN_NOISE_BLOCK steps). Every refill returns from the compiled
    #: loop to Python and back (26 µs), so a case-1 trial of 32 agents (1,000 sensing steps) takes one.
    NOISE_BLOCK = 1024
    MIN_NOISE_BLOCK = 256
    NOISE_NUMBERS = 1 << 18

    def __init__(self, field: TargetField, noise: ScaledNoise, rng: np.random.Generator, dropout: float = 0.0,
                 n_agents: int | None = None):
        if not 0.0 <= dropout < 1.0:
            raise ValueError(f"dropout must be a probability in [0, 1) (got {dropout!r})")
        if not isinstance(noise, ScaledNoise):
            raise TypeError("the sensor's noise must be a ScaledNoise (sigma * z, z of unit variance)")
        self.field, self.noise, self.rng = field, noise, rng
        self.sig: Signal = make_signal(field.peak, field.width, field.rs, field.profile)
        self.targets = np.ascontiguousarray(field.targets, dtype=float).reshape(-1, 2)
        self.lookup = target_lookup(self.targets, field.rs)
        self.sigma = float(noise.sigma)
        self.dropout = float(dropout)
        self.dropout_rng = rng.spawn(1)[0] if dropout > 0 else None
        n = 0 if n_agents is None else int(n_agents)
        self.disabled = np.zeros(n, dtype=bool)
        self.z = np.zeros((0, n))
        self.drop = np.zeros((0, n))
        self.row = np.zeros(1, dtype=np.int64)  # next row of the blocks
        self.true_signal = np.zeros(n)
        self.readings = np.zeros(n)
        self.valid = np.ones(n, dtype=bool)

    def _size(self, n: int) -> None:
        if self.disabled.shape[0] != n:
            self.disabled = np.zeros(n, dtype=bool)
            self.true_signal, self.readings, self.valid = np.zeros(n), np.zeros(n), np.ones(n, dtype=bool)
            self.z, self.drop, self.row[0] = np.zeros((0, n)), np.zeros((0, n)), 0

    def block_rows(self, n: int) -> int:
        """Sensing steps per block for ``n`` agents."""
        return max(self.MIN_NOISE_BLOCK, min(self.NOISE_BLOCK, self.NOISE_NUMBERS // max(n, 1)))

    def refill(self) -> None:
        """The next blocks of noise (and dropout draws), from row 0. The numbers are those of one
        draw after another whatever the block's size (a Generator fills a block element by element)."""
        n = self.disabled.shape[0]
        rows = self.block_rows(n)
        self.z = self.noise.standard(self.rng, (rows, n))
        if self.dropout_rng is not None:
            self.drop = self.dropout_rng.random((rows, n))
        elif self.drop.shape != (rows, n):  # no dropout: never read, allocated once
            self.drop = np.zeros((rows, n))
        self.row[0] = 0

    def read(self, positions: np.ndarray) -> np.ndarray:
        """One sensing step: the readings (N,) at ``positions``; ``valid`` and ``true_signal`` are set too."""
        positions = np.ascontiguousarray(positions, dtype=float)
        self._size(positions.shape[0])
        if self.row[0] >= self.z.shape[0]:
            self.refill()
        k = int(self.row[0])
        sense(positions, self.lookup, self.sig, self.sigma, self.z[k], self.drop[k], self.dropout, self.disabled,
              self.true_signal, self.readings, self.valid)
        self.row[0] = k + 1
        return self.readings

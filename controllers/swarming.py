"""The swarming force law of Section 3: Eq. 11-12 (searching) and 14-16 (locating).

Each term is one named function on plain arrays, written with numpy for reading and
testing (:func:`swarm_forces_numpy` sums them: the specification and test oracle).
:func:`swarm_forces` is the compiled force law the control step runs (numpy's per-call
overhead dominates at N = 32; see README, "Performance"); tests hold it to the numpy
sum to a relative 1e-12 of the largest term.

Agents interact through the potential and the alignment only within their own swarm;
``swarm_of_agent`` names each agent's swarm and per-swarm arrays carry the phase:
alpha = C_o = 0 and C_c > 0 in the locating phase (Eq. 15-16).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from controllers.vector_math import VECTOR_FASTMATH, exp


def self_propulsion_force(vel: np.ndarray, alpha: np.ndarray | float, beta: float) -> np.ndarray:
    """(alpha - beta |v|^2) v, the self-propulsion and drag of Eq. 11 (alpha = 0 gives Eq. 15's drag)."""
    alpha = np.asarray(alpha, dtype=float)
    speed2 = np.einsum("ij,ij->i", vel, vel)
    return (alpha - beta * speed2)[:, None] * vel


def pair_potential(r: np.ndarray, C_r: float, l_r: float, C_a: float, l_a: float) -> np.ndarray:
    """One pair's term of Eq. 12: C_r exp(-r/l_r) - C_a exp(-r/l_a)."""
    return C_r * np.exp(-r / l_r) - C_a * np.exp(-r / l_a)


def _same_swarm_mask(swarm_of_agent: np.ndarray) -> np.ndarray:
    same = swarm_of_agent[:, None] == swarm_of_agent[None, :]
    np.fill_diagonal(same, False)
    return same


def interaction_force(pos: np.ndarray, swarm_of_agent: np.ndarray, C_r: float, l_r: float, C_a: float, l_a: float) -> np.ndarray:
    """-grad U(x_i) of Eq. 12: the exponential repulsion and attraction from swarm-mates."""
    diff = pos[:, None, :] - pos[None, :, :]
    r = np.sqrt(np.einsum("ijk,ijk->ij", diff, diff))
    same = _same_swarm_mask(swarm_of_agent)
    safe_r = np.where(same & (r > 0), r, 1.0)
    # -dU/dr along the unit vector from j to i; coincident agents exert no force (no direction).
    magnitude = (C_r / l_r) * np.exp(-safe_r / l_r) - (C_a / l_a) * np.exp(-safe_r / l_a)
    magnitude = np.where(same & (r > 0), magnitude / safe_r, 0.0)
    return np.einsum("ij,ijk->ik", magnitude, diff)


def alignment_force(vel: np.ndarray, swarm_of_agent: np.ndarray, C_o: np.ndarray | float) -> np.ndarray:
    """sum_j C_o (v_j - v_i) over swarm-mates j, the velocity alignment of Eq. 11."""
    same = _same_swarm_mask(swarm_of_agent).astype(float)
    C_o = np.broadcast_to(np.asarray(C_o, dtype=float), (len(vel),))
    return C_o[:, None] * (same @ vel - same.sum(axis=1)[:, None] * vel)


def target_potential_force(pos: np.ndarray, estimate: np.ndarray, C_c: np.ndarray | float) -> np.ndarray:
    """-grad of U_c = C_c (x_i - y)^2 / 2, the pull toward the estimate y of Eq. 14."""
    C_c = np.broadcast_to(np.asarray(C_c, dtype=float), (len(pos),))
    return -C_c[:, None] * (pos - estimate)


def heading_steering_force(vel: np.ndarray, heading: np.ndarray, speed: float, gain: np.ndarray | float) -> np.ndarray:
    """gain (speed h - v): steers a searching swarm onto its commanded heading h (Section 3.2).

    At cruise speed sqrt(alpha/beta) along h it vanishes, so it changes the direction of
    the flock, not the speed that Eq. 11 sets.
    """
    gain = np.broadcast_to(np.asarray(gain, dtype=float), (len(vel),))
    return gain[:, None] * (speed * heading - vel)


def halt_force(vel: np.ndarray, gain: np.ndarray | float) -> np.ndarray:
    """-gain v: the halt command that stops a swarm entering the locating phase (Section 3.3)."""
    gain = np.broadcast_to(np.asarray(gain, dtype=float), (len(vel),))
    return -gain[:, None] * vel


def locating_energy(pos: np.ndarray, vel: np.ndarray, mass: np.ndarray | float, estimate: np.ndarray,
                    C_c: float, C_r: float, l_r: float, C_a: float, l_a: float) -> float:
    """Total energy E of Eq. 17 for one swarm in the locating phase.

    The pair potential is counted once per pair: that is the potential whose gradient is
    the force of Eq. 15-16, so that dE/dt = -beta sum |v|^4 (Eq. 18) holds exactly.
    """
    mass = np.broadcast_to(np.asarray(mass, dtype=float), (len(pos),))
    kinetic = 0.5 * np.sum(mass * np.einsum("ij,ij->i", vel, vel))
    diff = pos[:, None, :] - pos[None, :, :]
    r = np.sqrt(np.einsum("ijk,ijk->ij", diff, diff))
    upper = np.triu_indices(len(pos), k=1)
    pairs = np.sum(pair_potential(r[upper], C_r, l_r, C_a, l_a))
    target = 0.5 * C_c * np.sum((pos - estimate) ** 2)
    return float(kinetic + pairs + target)


def swarm_forces_numpy(pos, vel, swarm_of_agent, alpha, C_o, C_c, estimate, heading, steer_gain, brake_gain,
                       beta, C_r, l_r, C_a, l_a, speed, working=None):
    """Reference sum of every term above; per-swarm arrays (S,) / (S, 2) are indexed by swarm.

    ``working`` (N,) bool: only working agents interact (a failed agent's broadcast state is
    no longer received), and a failed agent's force is zero.
    """
    if working is not None and not np.all(working):
        out = np.zeros_like(np.asarray(pos, dtype=float))
        w = np.asarray(working, dtype=bool)
        out[w] = swarm_forces_numpy(pos[w], vel[w], swarm_of_agent[w], alpha, C_o, C_c, estimate, heading,
                                    steer_gain, brake_gain, beta, C_r, l_r, C_a, l_a, speed)
        return out
    s = swarm_of_agent
    return (self_propulsion_force(vel, alpha[s], beta)
            + interaction_force(pos, s, C_r, l_r, C_a, l_a)
            + alignment_force(vel, s, C_o[s])
            + target_potential_force(pos, estimate[s], C_c[s])
            + heading_steering_force(vel, heading[s], speed, steer_gain[s])
            + halt_force(vel, brake_gain[s]))


def pair_count(starts: np.ndarray) -> int:
    """Pairs of swarm-mates: the length of :func:`swarm_forces`' work buffer."""
    sizes = np.diff(np.asarray(starts, dtype=np.int64))
    return int(np.sum(sizes * (sizes - 1) // 2))


@njit(cache=True, fastmath=VECTOR_FASTMATH, error_model="numpy")
def _pair_magnitudes(work, n, inv_lr, inv_la, kr, ka, squared):
    """work[:n]: each pair's squared distance r^2 in, -dU/dr / r of Eq. 12 out (r = 0 gives inf or
    NaN, which the caller skips). One flat loop with no branch, which LLVM vectorises
    (``controllers.vector_math``): the pair loop's costly part, four or eight pairs at a time."""
    for q in range(n):
        r = math.sqrt(work[q])
        ea = exp(-r * inv_la)
        er = ea * ea if squared else exp(-r * inv_lr)
        work[q] = (kr * er - ka * ea) / r


@njit(cache=True)
def swarm_forces(pos, vel, starts, working, alpha, C_o, C_c, estimate, heading, steer_gain, brake_gain,
                 beta, C_r, l_r, C_a, l_a, speed, out, work):
    """The force law of :func:`swarm_forces_numpy` for every agent, into ``out`` (N, 2).

    Agents of swarm s are the contiguous rows starts[s] : starts[s + 1], so the pair loop
    visits only swarm-mates, each pair once (Newton's third law): their squared distances into
    ``work`` (at least :func:`pair_count` long), their magnitudes in one
    vectorised pass (:func:`_pair_magnitudes`), then the forces. Agents with ``working``
    False get zero force and exert none. Returns nothing (see ``controllers.adapters.adapt``:
    an array returned from code cached without reference counting would be released by a
    caller that counts them).
    """
    inv_lr = 1.0 / l_r
    inv_la = 1.0 / l_a
    kr = C_r / l_r
    ka = C_a / l_a
    # With l_a = 2 l_r (the paper's values) exp(-r / l_r) = exp(-r / l_a)^2: one exp per pair, not two
    # (exp is most of the pair loop's cost); it agrees with two exps to a few ulps, not to the bit.
    squared = l_a == 2.0 * l_r
    n_pairs = 0
    for s in range(starts.shape[0] - 1):
        a = starts[s]
        b = starts[s + 1]
        n = 0
        sum_vx = 0.0
        sum_vy = 0.0
        for i in range(a, b):
            if working[i]:
                n += 1
                sum_vx += vel[i, 0]
                sum_vy += vel[i, 1]
        hx = speed * heading[s, 0]
        hy = speed * heading[s, 1]
        for i in range(a, b):
            if not working[i]:
                out[i, 0] = 0.0
                out[i, 1] = 0.0
                continue
            vx = vel[i, 0]
            vy = vel[i, 1]
            prop = alpha[s] - beta * (vx * vx + vy * vy)
            fx = prop * vx + C_o[s] * (sum_vx - n * vx) - C_c[s] * (pos[i, 0] - estimate[s, 0])
            fy = prop * vy + C_o[s] * (sum_vy - n * vy) - C_c[s] * (pos[i, 1] - estimate[s, 1])
            out[i, 0] = fx + steer_gain[s] * (hx - vx) - brake_gain[s] * vx
            out[i, 1] = fy + steer_gain[s] * (hy - vy) - brake_gain[s] * vy
            for j in range(i + 1, b):
                if working[j]:
                    dx = pos[i, 0] - pos[j, 0]
                    dy = pos[i, 1] - pos[j, 1]
                    work[n_pairs] = dx * dx + dy * dy
                    n_pairs += 1
    _pair_magnitudes(work, n_pairs, inv_lr, inv_la, kr, ka, squared)
    q = 0
    for s in range(starts.shape[0] - 1):
        b = starts[s + 1]
        for i in range(starts[s], b):
            if not working[i]:
                continue
            for j in range(i + 1, b):
                if not working[j]:
                    continue
                dx = pos[i, 0] - pos[j, 0]
                dy = pos[i, 1] - pos[j, 1]
                m = work[q]
                q += 1
                if dx * dx + dy * dy > 0.0:  # coincident agents exert no force (no direction)
                    out[i, 0] += m * dx
                    out[i, 1] += m * dy
                    out[j, 0] -= m * dx
                    out[j, 1] -= m * dy


def wall_force_numpy(pos: np.ndarray, arena: np.ndarray, strength: float, reach: float,
                     working: np.ndarray | None = None) -> np.ndarray:
    """(ours) A virtual wall: strength (reach - d) pushing an agent away from each wall of the arena
    [xmin, ymin, xmax, ymax] it is nearer than ``reach``, so no agent touches a wall, not even a
    locating swarm whose target lies by one. Zero for failed agents."""
    pos = np.asarray(pos, dtype=float)
    low = np.maximum(reach - (pos - arena[:2]), 0.0)
    high = np.maximum(reach - (arena[2:] - pos), 0.0)
    out = strength * (low - high)
    if working is not None:
        out[~np.asarray(working, dtype=bool)] = 0.0
    return out


@njit(cache=True)
def add_wall_forces(pos, working, arena, strength, reach, out):
    """Compiled :func:`wall_force_numpy`, added to ``out``."""
    for i in range(pos.shape[0]):
        if not working[i]:
            continue
        for k in range(2):
            d_low = pos[i, k] - arena[k]
            d_high = arena[k + 2] - pos[i, k]
            if d_low < reach:
                out[i, k] += strength * (reach - d_low)
            if d_high < reach:
                out[i, k] -= strength * (reach - d_high)


@njit(cache=True)
def swarm_geometry(pos, starts, working, status_b, centre, radius, count):
    """Each swarm's centre (mean of its working agents), radius (largest distance of a working
    agent from the centre) and count of agents at b = 1, in place."""
    for s in range(starts.shape[0] - 1):
        a = starts[s]
        b = starts[s + 1]
        n = 0
        cx = 0.0
        cy = 0.0
        c = 0
        for i in range(a, b):
            if working[i]:
                n += 1
                cx += pos[i, 0]
                cy += pos[i, 1]
                c += status_b[i]
        cx /= max(n, 1)
        cy /= max(n, 1)
        m = 0.0
        for i in range(a, b):
            if working[i]:
                ox = pos[i, 0] - cx
                oy = pos[i, 1] - cy
                m = max(m, ox * ox + oy * oy)
        centre[s, 0] = cx
        centre[s, 1] = cy
        radius[s] = math.sqrt(m)
        count[s] = c


def swarm_geometry_numpy(pos, swarm_of_agent, working, status_b, n_swarms):
    """Reference of :func:`swarm_geometry`: (centre (S, 2), radius (S,), count (S,))."""
    centre, radius, count = np.zeros((n_swarms, 2)), np.zeros(n_swarms), np.zeros(n_swarms, dtype=np.int64)
    for s in range(n_swarms):
        members = (swarm_of_agent == s) & working
        centre[s] = pos[members].mean(axis=0)
        radius[s] = np.max(np.linalg.norm(pos[members] - centre[s], axis=1))
        count[s] = int(np.sum(status_b[members]))
    return centre, radius, count


def swarm_starts(swarm_of_agent: np.ndarray) -> np.ndarray:
    """Row offsets of each swarm's contiguous block of agents (checked contiguous)."""
    swarm_of_agent = np.asarray(swarm_of_agent)
    if np.any(np.diff(swarm_of_agent) < 0):
        raise ValueError("agents of a swarm must be contiguous and swarms in increasing order")
    counts = np.bincount(swarm_of_agent)
    return np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)


def polarisation(vel: np.ndarray) -> float:
    """Polarisation order parameter |sum v_i| / sum |v_i| (1 = all agents aligned)."""
    speeds = np.linalg.norm(vel, axis=1)
    total = speeds.sum()
    return float(np.linalg.norm(vel.sum(axis=0)) / total) if total > 0 else 0.0


def swarm_diameter(pos: np.ndarray) -> float:
    """D = max |x_i - x_j| over one swarm (Section 6.1)."""
    if len(pos) < 2:
        return 0.0
    diff = pos[:, None, :] - pos[None, :, :]
    return float(np.sqrt(np.max(np.einsum("ijk,ijk->ij", diff, diff))))


def nearest_neighbour_distance(pos: np.ndarray) -> float:
    """Mean nearest-neighbour distance l of one swarm (Section 6.1)."""
    diff = pos[:, None, :] - pos[None, :, :]
    r = np.sqrt(np.einsum("ijk,ijk->ij", diff, diff))
    np.fill_diagonal(r, np.inf)
    return float(np.mean(r.min(axis=1)))

"""Scaling theory of Section 6 of the paper (Eq. 21-26).

Geometry of one swarm (a disc of diameter ``D`` with uniform agent density)
and one target (a disc of sensing radius ``r_s``).  With swarm consensus
fraction ``p`` the target is detected when at least a fraction ``p`` of the
agents, i.e. (constant density) a fraction ``p`` of the swarm area, lies
inside the target's sensing disc.

Functions, one per equation:

* :func:`swarm_diameter_estimate`  -- Eq. 21, ``D ~ sqrt(N) l``.
* :func:`diameter_upper_bound`     -- Eq. 22 generalised to any ``p``.
* :func:`overlap_area`             -- Eq. 23-24, lens area ``A_o``.
* :func:`max_detection_distance`   -- Eq. 25 generalised, ``d_max``.
* :func:`optimal_diameter`         -- ``D_opt = argmax d_max`` (Sec. 6.3, Fig. 10).
* :func:`expected_detection_time`  -- Eq. 26, ``T ~ tau [A/(pi d_max^2) - 1]``.
* :func:`fit_tau`                  -- least-squares ``tau`` for Eq. 26 (Fig. 7).

``python -m swarmsim.scaling --help`` is its command line (``swarmsim.ui.scaling``).
"""

from __future__ import annotations

import math

import numpy as np

# scipy.optimize is imported inside the solvers: it is the slow part of start-up,
# and the CLI rejects bad arguments before it is needed.

__all__ = [
    "swarm_diameter_estimate",
    "diameter_upper_bound",
    "overlap_area",
    "max_detection_distance",
    "optimal_diameter",
    "expected_detection_time",
    "fit_tau",
]


# --------------------------------------------------------------------------
# argument checks
# --------------------------------------------------------------------------
def _check_rs(rs: float) -> float:
    rs = float(rs)
    if not (math.isfinite(rs) and rs > 0.0):
        raise ValueError(f"rs must be a finite number > 0, got {rs!r}")
    return rs


def _check_p(p: float) -> float:
    p = float(p)
    if not (math.isfinite(p) and 0.0 < p <= 1.0):
        raise ValueError(f"p must be in (0, 1], got {p!r}")
    return p


def _scalar_or_array(a: np.ndarray):
    """Return a Python float for 0-d results, the array otherwise."""
    return float(a) if np.ndim(a) == 0 else a


# --------------------------------------------------------------------------
# Eq. 21
# --------------------------------------------------------------------------
def swarm_diameter_estimate(n_agents, spacing):
    """Swarm diameter from agent count and spacing, Eq. 21: ``D ~ sqrt(N) l``.

    Follows from ``pi D^2 / 4 ~ N pi l^2 / 4`` (uniform density, each agent
    occupying a disc of diameter ``l``).  Vectorised (numpy broadcasting).
    """
    n = np.asarray(n_agents, dtype=float)
    l = np.asarray(spacing, dtype=float)
    if np.any(n < 0) or np.any(l < 0):
        raise ValueError("n_agents and spacing must be >= 0")
    return _scalar_or_array(np.sqrt(n) * l)


# --------------------------------------------------------------------------
# Eq. 22
# --------------------------------------------------------------------------
def diameter_upper_bound(rs: float, p: float = 0.25) -> float:
    """Largest swarm diameter allowing detection, Eq. 22 generalised.

    Detection needs the target area ``pi r_s^2`` to be at least ``p`` times
    the swarm area ``pi D^2 / 4``, so ``D <= 2 r_s / sqrt(p)``.  Eq. 22 is the
    case ``p = 1/4``: ``D <= 4 r_s``.
    """
    return 2.0 * _check_rs(rs) / math.sqrt(_check_p(p))


# --------------------------------------------------------------------------
# Eq. 23-24
# --------------------------------------------------------------------------
def overlap_area(rs, D, d):
    """Overlap area ``A_o`` of the target and swarm discs, Eq. 23-24.

    Discs of radii ``r_s`` (target) and ``R = D/2`` (swarm) whose centres are
    a distance ``d`` apart.  Eq. 23 (with ``z`` of Eq. 24, the signed distance
    from the target centre to the chord) holds for
    ``|r_s - R| <= d <= r_s + R``; outside that range:

    * ``d <= |r_s - R|`` (this includes ``d = 0``): the smaller disc lies
      inside the larger one, ``A_o = pi min(r_s, R)^2``;
    * ``d >= r_s + R``: the discs are disjoint, ``A_o = 0``.

    ``rs``, ``D`` and ``d`` broadcast against each other (numpy arrays);
    a 0-d result is returned as a float.  Negative ``d`` is treated as
    ``|d|``.
    """
    rs_a, D_a, d_a = np.broadcast_arrays(
        np.asarray(rs, dtype=float), np.asarray(D, dtype=float), np.asarray(d, dtype=float)
    )
    if np.any(rs_a < 0) or np.any(D_a < 0):
        raise ValueError("rs and D must be >= 0")
    R = 0.5 * D_a
    d_a = np.abs(d_a)
    small = np.minimum(rs_a, R)

    contained = d_a <= np.abs(rs_a - R)
    disjoint = d_a >= rs_a + R
    partial = ~(contained | disjoint)

    # Safe values in the non-partial entries avoid 0/0 and sqrt(<0) warnings.
    dd = np.where(partial, d_a, 1.0)
    rr = np.where(partial, rs_a, 1.0)
    RR = np.where(partial, R, 1.0)
    z = (rr**2 - RR**2 + dd**2) / (2.0 * dd)  # Eq. 24
    w = dd - z  # signed distance from the swarm centre to the chord
    lens = (
        rr**2 * np.arccos(np.clip(z / rr, -1.0, 1.0))
        + RR**2 * np.arccos(np.clip(w / RR, -1.0, 1.0))
        - z * np.sqrt(np.maximum(rr**2 - z**2, 0.0))
        - w * np.sqrt(np.maximum(RR**2 - w**2, 0.0))
    )  # Eq. 23 (D^2/4 = R^2, 2(d-z)/D = w/R)
    # Guard the last ulps: the lens never exceeds the smaller disc.
    lens = np.clip(lens, 0.0, np.pi * small**2)

    out = np.where(contained, np.pi * small**2, np.where(disjoint, 0.0, lens))
    return _scalar_or_array(out)


# --------------------------------------------------------------------------
# Eq. 25
# --------------------------------------------------------------------------
def _overlap_scalar(rs: float, R: float, d: float) -> float:
    """Scalar Eq. 23-24 (pure ``math``, for the root finder); ``R = D/2``."""
    if d <= abs(rs - R):
        return math.pi * min(rs, R) ** 2
    if d >= rs + R:
        return 0.0
    z = (rs * rs - R * R + d * d) / (2.0 * d)  # Eq. 24
    w = d - z
    a = (
        rs * rs * math.acos(min(1.0, max(-1.0, z / rs)))
        + R * R * math.acos(min(1.0, max(-1.0, w / R)))
        - z * math.sqrt(max(rs * rs - z * z, 0.0))
        - w * math.sqrt(max(R * R - w * w, 0.0))
    )  # Eq. 23
    return min(max(a, 0.0), math.pi * min(rs, R) ** 2)


def _d_max_scalar(rs: float, D: float, p: float) -> float:
    if not math.isfinite(D) or D < 0.0:
        return math.nan
    if D == 0.0:
        return rs  # point-swarm limit: detected iff inside the sensing disc
    R = 0.5 * D
    required = p * math.pi * R**2
    lo, hi = abs(rs - R), rs + R
    small_area = math.pi * min(rs, R) ** 2
    # Plateau (containment) value minus requirement; relative slack for the
    # borderline D == bound, where the root sits exactly at `lo`.
    margin = small_area - required
    tol = 1e-12 * small_area
    if margin < -tol:
        return math.nan  # D above the bound: never enough overlap
    if margin <= tol:
        return lo  # only the containment configurations qualify
    from scipy.optimize import brentq

    # A_o strictly decreases on [lo, hi]: f(lo) = margin > 0, f(hi) = -required < 0.
    return brentq(
        lambda x: _overlap_scalar(rs, R, x) - required,
        lo,
        hi,
        xtol=1e-14 * (rs + R),
        rtol=4 * np.finfo(float).eps,
        maxiter=200,
    )


def max_detection_distance(rs: float, D, p: float = 0.25):
    """Largest detecting centre separation ``d_max``, Eq. 25 generalised.

    ``d_max = sup{d >= 0 : A_o(r_s, D, d) >= p pi D^2 / 4}``; Eq. 25 is the case
    ``p = 1/4`` (right-hand side ``pi D^2 / 16``).  ``A_o`` is constant (the
    smaller disc's area) for ``d <= |r_s - D/2|`` and strictly decreasing on
    ``[|r_s - D/2|, r_s + D/2]``, so:

    * if the containment area exceeds the requirement, ``d_max`` is the
      unique root of ``A_o(d) = p pi D^2/4`` on the decreasing part, found with
      :func:`scipy.optimize.brentq` (so ``d_max > |r_s - D/2|``);
    * if the containment area equals the requirement (``D`` exactly at the
      bound ``2 r_s / sqrt(p)``, or ``p = 1``), every ``d <= |r_s - D/2|``
      qualifies and ``d_max = |r_s - D/2|`` (the largest such ``d``);
    * if it is below the requirement (``D > 2 r_s / sqrt(p)``), no separation
      detects: ``NaN``.

    ``D = 0`` gives the point-swarm limit ``d_max = r_s`` (the limit of
    ``d_max`` as ``D -> 0+`` for every ``p``); ``D < 0`` or non-finite gives
    ``NaN``.  ``D`` may be an array.
    """
    rs = _check_rs(rs)
    p = _check_p(p)
    D_arr = np.asarray(D, dtype=float)
    out = np.array([_d_max_scalar(rs, float(x), p) for x in D_arr.ravel()], dtype=float)
    return _scalar_or_array(out.reshape(D_arr.shape))


def optimal_diameter(rs: float, p: float = 0.25) -> tuple[float, float]:
    """Swarm diameter maximising ``d_max`` (Sec. 6.3, Fig. 10): ``(D_opt, d_max(D_opt))``.

    ``D_opt = argmax_{0 <= D <= 2 r_s/sqrt(p)} d_max(r_s, D, p)`` (Eq. 25; the
    bound is Eq. 22 generalised).  For ``p < 1/2`` the maximum is interior
    (``d_max > r_s`` there): a 201-point grid locates the peak, then a
    bounded scalar minimisation (:func:`scipy.optimize.minimize_scalar`,
    ``method="bounded"``) refines it between the grid neighbours.

    For ``p >= 1/2`` ``d_max`` decreases monotonically in ``D`` (with at
    least half the swarm area required inside the convex sensing disc the
    swarm centre must itself be inside it, ``d_max < r_s``), so the supremum
    is the point-swarm limit and ``(0.0, r_s)`` is returned: any finite
    swarm does worse than a tight one.

    The geometry is scale free, so ``D_opt / r_s`` depends on ``p`` only.
    """
    rs = _check_rs(rs)
    p = _check_p(p)
    if p >= 0.5:
        return 0.0, rs
    from scipy.optimize import minimize_scalar

    bound = 2.0 * rs / math.sqrt(p)
    grid = np.linspace(0.0, bound, 201)
    vals = max_detection_distance(rs, grid, p)
    k = int(np.nanargmax(vals))
    a = grid[max(k - 1, 0)]
    b = grid[min(k + 1, grid.size - 1)]
    res = minimize_scalar(
        lambda x: -_d_max_scalar(rs, x, p),
        bounds=(a, b),
        method="bounded",
        options={"xatol": 1e-10 * rs},
    )
    D_opt, d_opt = float(res.x), -float(res.fun)
    if d_opt < vals[k]:  # never return worse than the grid point
        D_opt, d_opt = float(grid[k]), float(vals[k])
    return D_opt, d_opt


# --------------------------------------------------------------------------
# Eq. 26
# --------------------------------------------------------------------------
def _t_over_tau(D, rs: float, field_area: float, p: float):
    field_area = float(field_area)
    if not (math.isfinite(field_area) and field_area > 0.0):
        raise ValueError(f"field_area must be a finite number > 0, got {field_area!r}")
    dm = np.asarray(max_detection_distance(rs, D, p), dtype=float)
    return field_area / (np.pi * dm**2) - 1.0


def expected_detection_time(D, rs: float, tau: float, field_area: float, p: float = 0.25):
    """Mean time to detection, Eq. 26: ``T = tau [A_field / (pi d_max^2) - 1]``.

    ``d_max`` from :func:`max_detection_distance`; ``NaN`` where ``d_max`` is
    undefined (``D`` above the bound: the target is never detected).  ``D``
    may be an array.
    """
    return _scalar_or_array(float(tau) * _t_over_tau(D, rs, field_area, p))


def fit_tau(D, T, rs: float, field_area: float, p: float = 0.25) -> float:
    """Least-squares ``tau`` of Eq. 26 for measured mean times ``T`` at diameters ``D``.

    Eq. 26 is ``T = tau g(D)`` with ``g = A_field/(pi d_max^2) - 1``, linear in
    ``tau``, so ``tau = sum(g T) / sum(g^2)`` (closed form).  Raises
    ``ValueError`` if a ``D`` is above the bound (``g`` undefined), if any
    ``T`` is not finite, or if the shapes differ.
    """
    D_arr = np.asarray(D, dtype=float).ravel()
    T_arr = np.asarray(T, dtype=float).ravel()
    if D_arr.shape != T_arr.shape or D_arr.size == 0:
        raise ValueError("D and T must be non-empty and of equal length")
    if not np.all(np.isfinite(T_arr)):
        raise ValueError("T must be finite")
    g = np.asarray(_t_over_tau(D_arr, rs, field_area, p), dtype=float)
    if not np.all(np.isfinite(g)):
        raise ValueError(
            "some D have no detection distance (D > 2 rs / sqrt(p) or D <= 0); drop them before fitting"
        )
    denom = float(np.dot(g, g))
    if denom == 0.0:
        raise ValueError("degenerate data: A_field/(pi d_max^2) - 1 is 0 for all D")
    return float(np.dot(g, T_arr) / denom)

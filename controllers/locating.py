"""Target locating of Section 4: the swarm's common register of readings, the
least-squares estimate of Eq. 19, and the rule that decides when the estimate
has stabilised (the target is located) or the target is lost.

The readable numpy functions (:func:`append_sensing_numpy`, :func:`estimate_target`
through ``scipy.optimize.least_squares``, :func:`record_estimate`,
:func:`locating_verdict`) are the specification and the test oracle. The control step
runs the compiled ones: :func:`append_sensing`, :func:`fit_target` (Eq. 19 by its own
Levenberg-Marquardt, :func:`lm_solve`, with least_squares' stopping tolerances),
:func:`record_estimate_kernel` and :func:`verdict_kernel`. The two fits agree to the
solvers' tolerance, not to the bit (tests/test_oracle.py).

A swarm's locating state lives in the controller state (``controllers.state``): its
register is the rows ``reg_pos[s, :reg_size[s]]`` / ``reg_val[s, :reg_size[s]]``; its
monitor is ``mon_recent[s]`` (the last ``window`` estimates, a ring), ``mon_count[s]``
(successful estimates in the current run, at most ``window``), ``mon_next[s]`` (the
ring's next slot) and ``mon_start[s]`` (when the phase began).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy.optimize import least_squares

from controllers.signal_model import CUT_GAUSSIAN, g_and_slope_sq_vec, g_sq_vec, signal
from controllers.vector_math import VECTOR_FASTMATH

MIN_SAMPLES_FOR_FIT = 3
# Relative to r_s: a cloud thinner than this in its narrowest direction is
# treated as a single point or a line, which leaves the target unresolved
# (a line gives two mirror-image solutions).
MIN_SPREAD_FRACTION = 1e-3

#: Verdicts of :func:`locating_verdict`.
CONTINUE, LOCATED, LOST, TIMED_OUT = 0, 1, 2, 3


@dataclass(frozen=True)
class StabilisationRule:
    """When the locating phase ends (Section 4). The simulator's values, and why, are in
    ``swarmsim.config.LocatingParams`` (which has these same fields and can be passed as is).

    - ``min_samples``: register size below which no estimate counts.
    - ``window``: number of consecutive successful estimates that must agree.
    - ``tolerance``: all of them within this distance of their mean.
    - ``estimate_interval``: time between estimates.
    - ``lost_timeout``: time with no agent of the swarm at b = 1 after which the
      target counts as lost (the CUSUM itself needs ~1 time unit to declare an exit).
    - ``max_duration``: cap on the locating phase, after which the swarm gives
      up and returns to searching without registering a target.
    """

    min_samples: int
    window: int
    tolerance: float
    estimate_interval: float
    lost_timeout: float
    max_duration: float


# -- the common register -------------------------------------------------------------------

def append_sensing_numpy(status_b, a, b, positions, values, reg_pos, reg_val, size, contributed):
    """A locating swarm's register step: the rows (position, Kalman output f) of its agents
    a..b-1 at b = 1 whose entries are all finite are appended from row ``size`` on, and
    those agents are marked in ``contributed``. Returns (agents at b = 1, new size)."""
    sensing = status_b[a:b] == 1
    contributed[a:b] |= sensing
    rows_pos, rows_val = positions[a:b][sensing], values[a:b][sensing]
    finite = np.isfinite(rows_val) & np.isfinite(rows_pos).all(axis=1)
    k = int(finite.sum())
    reg_pos[size:size + k] = rows_pos[finite]
    reg_val[size:size + k] = rows_val[finite]
    return int(sensing.sum()), size + k


@njit(cache=True)
def append_sensing(status_b, a, b, positions, values, reg_pos, reg_val, size, contributed):
    """Compiled :func:`append_sensing_numpy` (the caller ensures room for b - a rows)."""
    n_sensing = 0
    for i in range(a, b):
        if status_b[i] == 1:
            n_sensing += 1
            contributed[i] = True
            x = positions[i, 0]
            y = positions[i, 1]
            v = values[i]
            if math.isfinite(v) and math.isfinite(x) and math.isfinite(y):
                reg_pos[size, 0] = x
                reg_pos[size, 1] = y
                reg_val[size] = v
                size += 1
    return n_sensing, size


# -- Eq. 19, the readable reference ---------------------------------------------------------

def _weighted_centre(positions: np.ndarray, values: np.ndarray) -> np.ndarray:
    weights = np.clip(values, 0.0, None)
    total = weights.sum()
    if not total > 0.0:
        return positions.mean(axis=0)
    return weights @ positions / total


def _has_planar_spread(positions: np.ndarray, tolerance: float) -> bool:
    centred = positions - positions.mean(axis=0)
    # Smallest singular value / sqrt(n): the std of the cloud across its narrowest direction.
    narrowest = np.linalg.svd(centred, compute_uv=False)[-1] / np.sqrt(positions.shape[0])
    return bool(narrowest >= tolerance)


def estimate_target(
    positions: np.ndarray,
    values: np.ndarray,
    peak: float,
    width: float,
    sensing_radius: float,
    start: np.ndarray | None = None,
    profile: int = CUT_GAUSSIAN,
    only_start: bool = False,
) -> tuple[np.ndarray, bool]:
    """Least-squares target position of Eq. 19,

        y_bar = argmin_y  sum_k [ g(|y - x_k|) - f_k ]^2,

    with g the signal of Eq. 1 (``signal_model.signal``, zero from r_s on).

    Because g and its gradient vanish beyond r_s, the solver only sees samples
    within r_s of the current iterate; it therefore starts inside the cloud,
    by default at the f-weighted mean of the positions (negative f clipped to
    0), and is bounded to the cloud's bounding box grown by r_s (a target
    further out could not have produced any of the readings).

    Returns ``(y, ok)``; ``y`` is always finite. ``ok`` is False, without
    raising, when: fewer than 3 samples; non-finite input; the positions do
    not span a plane (narrowest std below 1e-3 r_s: one point, or a line,
    whose mirror-image ambiguity cannot be resolved); the solver fails; or the
    solution is at least r_s from every sample. On failure ``y`` is the start
    point (or the origin if that is not finite either).

    With ``only_start`` (``locating.warm_start``) a given start is the only one: the solver
    continues from it and is not also started from the weighted centre.

    This is the readable specification, solved by ``scipy.optimize.least_squares``
    (MINPACK's Levenberg-Marquardt); the control step runs :func:`fit_target`.
    """
    positions = np.asarray(positions, dtype=float).reshape(-1, 2)
    values = np.asarray(values, dtype=float).reshape(-1)
    fallback = np.zeros(2)
    if start is not None:
        start = np.asarray(start, dtype=float).reshape(2)
        if np.isfinite(start).all():
            fallback = start.copy()
    n = values.shape[0]
    if n < MIN_SAMPLES_FOR_FIT or positions.shape[0] != n:
        return fallback, False
    finite = np.isfinite(positions).all() and np.isfinite(values).all()
    if not finite:
        return fallback, False
    if not (peak > 0 and width > 0 and sensing_radius > 0):
        return fallback, False
    centre = None
    if start is None or not np.isfinite(start).all():
        with np.errstate(all="ignore"):
            start = centre = _weighted_centre(positions, values)
        if not np.isfinite(start).all():  # coordinates so large that their mean overflows
            return fallback, False
        fallback = start.copy()
    tolerance = MIN_SPREAD_FRACTION * sensing_radius
    with np.errstate(all="ignore"):
        planar = _has_planar_spread(positions, tolerance)
    if not planar:
        return fallback, False

    lower = positions.min(axis=0) - sensing_radius
    upper = positions.max(axis=0) + sensing_radius
    start = np.clip(start, lower + 1e-9 * sensing_radius, upper - 1e-9 * sensing_radius)
    h = 0.5 / (width * width)

    def residuals(y: np.ndarray) -> np.ndarray:
        distance = np.hypot(y[0] - positions[:, 0], y[1] - positions[:, 1])
        return signal(distance, peak, width, sensing_radius, profile) - values

    def jacobian(y: np.ndarray) -> np.ndarray:
        offset = y - positions
        distance = np.hypot(offset[:, 0], offset[:, 1])
        g = signal(distance, peak, width, sensing_radius, profile)
        if profile == CUT_GAUSSIAN:  # d/dy exp(-|y-x|^2 h) = -2 h exp(...) (y - x)
            slope = -h * g
        else:  # the tapered profile: dg/d(d^2) = peak h (E_s - E) / norm
            e_s = np.exp(-sensing_radius**2 * h)
            norm = 1.0 - e_s * (1.0 + sensing_radius**2 * h)
            slope = np.where(distance < sensing_radius, peak * h * (e_s - np.exp(-distance**2 * h)) / norm, 0.0)
        return offset * (2.0 * slope)[:, None]

    # The cut-off makes the cost flat wherever a sample is beyond r_s, so a solver started
    # from the previous estimate can stay in a local minimum while the swarm moves on:
    # also start from the f-weighted centre of the register and keep the cheaper answer.
    if centre is None:
        with np.errstate(all="ignore"):
            centre = _weighted_centre(positions, values)
    single = only_start or not np.isfinite(centre).all() or np.allclose(centre, start)
    starts = [start] if single else [start, centre]
    best, best_cost = None, np.inf
    for y0 in starts:
        try:
            with np.errstate(all="ignore"):  # degenerate registers can overflow; the result is checked
                result = least_squares(residuals, y0, jac=jacobian, method="lm")
        except (ValueError, np.linalg.LinAlgError):
            continue
        y = result.x
        if result.status <= 0 or not np.isfinite(y).all() or np.any(y < lower) or np.any(y > upper):
            continue
        nearest = np.min(np.hypot(y[0] - positions[:, 0], y[1] - positions[:, 1]))
        if nearest < sensing_radius and result.cost < best_cost:
            best, best_cost = y.copy(), result.cost
    if best is None:
        return fallback, False
    return best, True


# -- Eq. 19, compiled ------------------------------------------------------------------------

@njit(cache=True, fastmath=VECTOR_FASTMATH)
def register_box(positions, values, n, rs):
    """(all finite, lower x, lower y, upper x, upper y): the finiteness check of the first ``n``
    samples and their bounding box grown by ``rs``."""
    flat = positions.reshape(-1)
    finite = True
    lx = ly = np.inf
    ux = uy = -np.inf
    for k in range(n):
        x = flat[2 * k]
        y = flat[2 * k + 1]
        finite &= math.isfinite(values[k]) and math.isfinite(x) and math.isfinite(y)
        lx = min(lx, x)
        ux = max(ux, x)
        ly = min(ly, y)
        uy = max(uy, y)
    if not finite:
        return False, 0.0, 0.0, 0.0, 0.0
    return True, lx - rs, ly - rs, ux + rs, uy + rs


@njit(cache=True, fastmath=VECTOR_FASTMATH)
def _mean_xy(positions, n):
    flat = positions.reshape(-1)
    mx = 0.0
    my = 0.0
    for k in range(n):
        mx += flat[2 * k]
        my += flat[2 * k + 1]
    return mx / n, my / n


@njit(cache=True, fastmath=VECTOR_FASTMATH)
def planar_spread_decision(positions, n, tolerance):
    """:func:`_has_planar_spread` from the 2 x 2 scatter matrix where that is unambiguous.

    Returns 1 (planar) or 0 (not planar) when the smallest eigenvalue of the centred scatter
    matrix is farther from n tolerance^2 than a generous bound on the rounding error of
    both this closed form and LAPACK's SVD (64 (n + 10) eps trace); -1 otherwise, and then
    the caller asks the SVD itself.
    """
    mx, my = _mean_xy(positions, n)
    flat = positions.reshape(-1)
    sxx = 0.0
    syy = 0.0
    sxy = 0.0
    for k in range(n):
        dx = flat[2 * k] - mx
        dy = flat[2 * k + 1] - my
        sxx += dx * dx
        syy += dy * dy
        sxy += dx * dy
    trace = sxx + syy
    half = 0.5 * (sxx - syy)
    smallest = 0.5 * trace - math.sqrt(half * half + sxy * sxy)
    threshold = n * tolerance * tolerance
    bound = 64.0 * (n + 10) * 2.220446049250313e-16 * trace
    if not (math.isfinite(smallest) and math.isfinite(bound)):
        return -1
    if smallest - threshold > bound:
        return 1
    if threshold - smallest > bound:
        return 0
    return -1


@njit(cache=True, _nrt=True)
def _has_planar_spread_svd(positions, n, tolerance):
    """:func:`_has_planar_spread` by LAPACK's SVD, the cloud scaled by a power of two first so
    no finite cloud can overflow inside it (numba cannot catch the error it would raise)."""
    centred = np.empty((n, 2))
    mx, my = _mean_xy(positions, n)
    largest = 0.0
    for k in range(n):
        centred[k, 0] = positions[k, 0] - mx
        centred[k, 1] = positions[k, 1] - my
        if not (math.isfinite(centred[k, 0]) and math.isfinite(centred[k, 1])):
            return False
        largest = max(largest, abs(centred[k, 0]), abs(centred[k, 1]))
    if largest == 0.0:
        return 0.0 >= tolerance
    scale = math.ldexp(1.0, math.frexp(largest)[1])
    for k in range(n):
        centred[k, 0] /= scale
        centred[k, 1] /= scale
    singular = np.linalg.svd(centred)[1]
    return singular[-1] * (scale / math.sqrt(n)) >= tolerance


#: Stopping tolerances of :func:`lm_solve`: those of least_squares(method="lm") (MINPACK's
#: ftol = xtol = gtol = 1e-8), and its evaluation budget of 100 per parameter.
LM_FTOL = 1e-8
LM_XTOL = 1e-8
LM_GTOL = 1e-8
LM_MAX_EVALUATIONS = 200


@njit(cache=True, fastmath=VECTOR_FASTMATH)
def _lm_normal_equations(y0, y1, positions, values, n, sig, out):
    """Half the sum of squared residuals of Eq. 19 at y, and J^T J and J^T r into ``out`` (5,).

    A loop LLVM vectorises (``controllers.vector_math``): ``positions`` C-contiguous (n, 2),
    read flat so that its two columns have a stride known to the compiler."""
    flat = positions.reshape(-1)
    cost = 0.0
    a11 = 0.0
    a12 = 0.0
    a22 = 0.0
    g0 = 0.0
    g1 = 0.0
    for k in range(n):
        ox = y0 - flat[2 * k]
        oy = y1 - flat[2 * k + 1]
        g, slope = g_and_slope_sq_vec(ox * ox + oy * oy, sig)  # both 0 from r_s on
        r = g - values[k]
        c = 2.0 * slope
        jx = ox * c
        jy = oy * c
        a11 += jx * jx
        a12 += jx * jy
        a22 += jy * jy
        g0 += jx * r
        g1 += jy * r
        cost += r * r
    out[0] = a11
    out[1] = a12
    out[2] = a22
    out[3] = g0
    out[4] = g1
    return 0.5 * cost


@njit(cache=True)
def _first_cutoff_crossing(x0, x1, h0, h1, positions, n, rs):
    """The smallest t in (0, 1) at which |x + t h - x_k| = r_s for some sample k (2.0 if none)."""
    hh = h0 * h0 + h1 * h1
    first = 2.0
    if not hh > 0.0:
        return first
    rs_sq = rs * rs
    for k in range(n):
        o0 = x0 - positions[k, 0]
        o1 = x1 - positions[k, 1]
        b = o0 * h0 + o1 * h1
        c = o0 * o0 + o1 * o1 - rs_sq
        disc = b * b - hh * c
        if not disc >= 0.0:
            continue
        root = math.sqrt(disc)
        t = (-b - root) / hh if c > 0.0 else (-b + root) / hh  # entering the disc / leaving it
        if 0.0 < t < first:
            first = t
    return first


@njit(cache=True)
def lm_solve(x0, x1, positions, values, n, sig, ftol, xtol, gtol, max_evaluations, work):
    """argmin_y 1/2 sum_k [g(|y - x_k|) - f_k]^2 (Eq. 19) by Levenberg-Marquardt from (x0, x1).

    The damped Gauss-Newton step (J^T J + mu D) h = -J^T r with Marquardt's scaling D =
    diag(J^T J) (the largest seen, as MINPACK keeps it) and Nielsen's update of mu from the
    gain ratio. Stops, like MINPACK's ``lmder`` under least_squares' defaults, when the
    actual and predicted relative reductions of the cost are both below ``ftol``, the
    step is below ``xtol`` of |y|, or the gradient is orthogonal to the residuals within
    ``gtol``. A step across which the cost jumps (a sample crossed the cut-off at r_s) is
    cut back to just before the first crossing. Returns (y0, y1, cost, status,
    evaluations): status > 0 converged (1 gradient, 2 step, 3 cost), 0 the evaluation
    budget ran out, -1 non-finite numbers. ``work``: a float buffer of at least 10.
    """
    a = work[:5]
    trial = work[5:10]
    rs = sig.rs
    cost = _lm_normal_equations(x0, x1, positions, values, n, sig, a)
    if not math.isfinite(cost):
        return x0, x1, cost, -1, 1
    d1 = max(a[0], 1e-300)
    d2 = max(a[2], 1e-300)
    mu = 1e-3
    nu = 2.0
    evaluations = 1
    while True:
        norm_r = math.sqrt(2.0 * cost)
        if cost == 0.0 or (abs(a[3]) <= gtol * norm_r * math.sqrt(a[0])
                           and abs(a[4]) <= gtol * norm_r * math.sqrt(a[2])):
            return x0, x1, cost, 1, evaluations
        d1 = max(d1, a[0])
        d2 = max(d2, a[2])
        m11 = a[0] + mu * d1
        m22 = a[2] + mu * d2
        det = m11 * m22 - a[1] * a[1]
        if not (det > 0.0 and math.isfinite(det)):
            mu *= nu
            nu *= 2.0
            evaluations += 1  # a rejected step counts as an evaluation: the budget still bounds the loop
            if evaluations >= max_evaluations:
                return x0, x1, cost, 0, evaluations
            continue
        h0 = -(m22 * a[3] - a[1] * a[4]) / det
        h1 = -(m11 * a[4] - a[1] * a[3]) / det
        step = math.hypot(h0, h1)
        if step <= xtol * (math.hypot(x0, x1) + xtol):
            return x0, x1, cost, 2, evaluations
        y0 = x0 + h0
        y1 = x1 + h1
        new_cost = _lm_normal_equations(y0, y1, positions, values, n, sig, trial)
        evaluations += 1
        # L(0) - L(h) of the damped quadratic model: h^T (mu D h - J^T r) / 2.
        predicted = 0.5 * (h0 * (mu * d1 * h0 - a[3]) + h1 * (mu * d2 * h1 - a[4]))
        actual = cost - new_cost
        if math.isfinite(new_cost) and predicted > 0.0 and actual > 0.0:
            rho = actual / predicted
            small = actual <= ftol * cost and predicted <= ftol * cost
            x0 = y0
            x1 = y1
            cost = new_cost
            for i in range(5):
                a[i] = trial[i]
            q = 2.0 * rho - 1.0
            mu *= max(1.0 / 3.0, 1.0 - q * q * q)
            nu = 2.0
            if small:
                return x0, x1, cost, 3, evaluations
        else:
            # MINPACK tests convergence after rejected steps too.
            if math.isfinite(new_cost) and abs(actual) <= ftol * cost and 0.0 <= predicted <= ftol * cost:
                return x0, x1, cost, 3, evaluations
            if math.isfinite(new_cost) and predicted > 0.0 and -actual > 10.0 * predicted:
                # The cost jumped: a sample crossed its cut-off at r_s, where g steps. Damping
                # alone would creep up to that step a third of the way at a time; instead try
                # the part of the step before the first crossing, whose cost is smooth.
                t = _first_cutoff_crossing(x0, x1, h0, h1, positions, n, rs)
                if t < 1.0:
                    t *= 1.0 - 1e-6
                    y0 = x0 + t * h0
                    y1 = x1 + t * h1
                    new_cost = _lm_normal_equations(y0, y1, positions, values, n, sig, trial)
                    evaluations += 1
                    if math.isfinite(new_cost) and new_cost < cost:
                        x0 = y0
                        x1 = y1
                        cost = new_cost
                        for i in range(5):
                            a[i] = trial[i]
                        if t * step <= xtol * (math.hypot(x0, x1) + xtol):
                            return x0, x1, cost, 2, evaluations
                        if evaluations >= max_evaluations:
                            return x0, x1, cost, 0, evaluations
                        continue
            mu *= nu
            nu *= 2.0
        if evaluations >= max_evaluations:
            return x0, x1, cost, 0, evaluations


@njit(cache=True, fastmath=VECTOR_FASTMATH)
def _nearest_distance(y0, y1, positions, n):
    """min_k |y - x_k| over the first ``n`` samples (NaN if any distance is NaN)."""
    flat = positions.reshape(-1)
    best = np.inf
    nan = False
    for k in range(n):
        dx = y0 - flat[2 * k]
        dy = y1 - flat[2 * k + 1]
        d2 = dx * dx + dy * dy
        nan |= d2 != d2
        best = min(best, d2)
    return math.nan if nan else math.sqrt(best)


@njit(cache=True, fastmath=VECTOR_FASTMATH)
def weighted_centre(positions, values, n):
    """The f-weighted mean of the first ``n`` positions (negative f clipped to 0); the plain
    mean if no f > 0."""
    flat = positions.reshape(-1)
    total = 0.0
    sx = 0.0
    sy = 0.0
    for k in range(n):
        w = values[k] if values[k] > 0.0 else 0.0
        total += w
        sx += w * flat[2 * k]
        sy += w * flat[2 * k + 1]
    if not total > 0.0:
        return _mean_xy(positions, n)
    return sx / total, sy / total


@njit(cache=True)
def fit_target(positions, values, n, sig, has_start, start0, start1, min_spread_fraction, work, only_start=False):
    """:func:`estimate_target` on the first ``n`` samples, compiled (the control step's Eq. 19).

    The same rules: at least 3 finite samples spanning a plane, started from ``start`` (if
    given) and from the f-weighted centre, each start clipped into the samples' bounding
    box grown by r_s, the answer inside that box and within r_s of a sample, the cheaper of
    the two kept (with ``only_start``, a given start alone). Returns (ok, y0, y1, fallback0,
    fallback1): the fallback is the start point (the weighted centre without one), or the
    origin. ``work``: a float buffer of at least 10.
    """
    rs = sig.rs
    f0 = 0.0
    f1 = 0.0
    if has_start and math.isfinite(start0) and math.isfinite(start1):
        f0 = start0
        f1 = start1
    else:
        has_start = False
    if n < MIN_SAMPLES_FOR_FIT:
        return False, f0, f1, f0, f1
    finite, lx, ly, ux, uy = register_box(positions, values, n, rs)
    if not finite or not (sig.peak > 0.0 and sig.width > 0.0 and rs > 0.0):
        return False, f0, f1, f0, f1
    c0, c1 = weighted_centre(positions, values, n)
    if not has_start:
        if not (math.isfinite(c0) and math.isfinite(c1)):
            return False, f0, f1, f0, f1
        f0 = c0
        f1 = c1
    tolerance = min_spread_fraction * rs
    planar = planar_spread_decision(positions, n, tolerance)
    if planar < 0:
        planar = 1 if _has_planar_spread_svd(positions, n, tolerance) else 0
    if planar == 0:
        return False, f0, f1, f0, f1
    e = 1e-9 * rs
    best_cost = np.inf
    b0 = f0
    b1 = f1
    found = False
    same = abs(c0 - f0) <= 1e-8 + 1e-5 * abs(f0) and abs(c1 - f1) <= 1e-8 + 1e-5 * abs(f1)  # np.allclose
    two = has_start and not only_start and math.isfinite(c0) and math.isfinite(c1) and not same
    for attempt in range(2 if two else 1):
        s0 = f0 if attempt == 0 else c0
        s1 = f1 if attempt == 0 else c1
        s0 = min(max(s0, lx + e), ux - e)
        s1 = min(max(s1, ly + e), uy - e)
        y0, y1, cost, status, _ = lm_solve(s0, s1, positions, values, n, sig, LM_FTOL, LM_XTOL, LM_GTOL,
                                           LM_MAX_EVALUATIONS, work)
        if status <= 0 or not (math.isfinite(y0) and math.isfinite(y1)):
            continue
        if y0 < lx or y1 < ly or y0 > ux or y1 > uy:
            continue
        if _nearest_distance(y0, y1, positions, n) < rs and cost < best_cost:
            best_cost = cost
            b0 = y0
            b1 = y1
            found = True
    if not found:
        return False, f0, f1, f0, f1
    return True, b0, b1, f0, f1


# -- stabilisation ---------------------------------------------------------------------------

def estimates_agree(estimates: np.ndarray, tolerance: float) -> bool:
    """True if every estimate (k, 2) lies within ``tolerance`` of their mean."""
    offsets = estimates - estimates.mean(axis=0)
    return bool(np.all(np.hypot(offsets[:, 0], offsets[:, 1]) <= tolerance))


def record_estimate(recent: np.ndarray, count: np.ndarray, next_slot: np.ndarray, s: int, y: np.ndarray,
                    ok: bool) -> None:
    """Swarm s's monitor takes an estimate: a failed (or non-finite) one breaks the run of
    agreeing estimates (count 0); a good one enters the ring ``recent[s]`` (window, 2)."""
    if not ok or not np.isfinite(y).all():
        count[s] = 0
        return
    window = recent.shape[1]
    recent[s, next_slot[s]] = y
    next_slot[s] = (next_slot[s] + 1) % window
    count[s] = min(count[s] + 1, window)


def latest_estimate(recent: np.ndarray, count: np.ndarray, next_slot: np.ndarray, s: int) -> np.ndarray | None:
    """The most recent successful estimate of swarm s's current run, or None."""
    if count[s] == 0:
        return None
    return recent[s, (next_slot[s] - 1) % recent.shape[1]].copy()


def locating_verdict(t: float, size: int, recent_s: np.ndarray, count_s: int, last_seen: float, started: float,
                     rule) -> int:
    """LOCATED when the register holds ``min_samples`` readings and the last ``window``
    estimates agree within ``tolerance``; else LOST when no agent has been at b = 1 for
    ``lost_timeout``; else TIMED_OUT after ``max_duration``; else CONTINUE."""
    if size >= rule.min_samples and count_s >= rule.window and estimates_agree(recent_s, rule.tolerance):
        return LOCATED
    if t - last_seen >= rule.lost_timeout:
        return LOST
    if t - started >= rule.max_duration:
        return TIMED_OUT
    return CONTINUE


@njit(cache=True)
def record_estimate_kernel(recent, count, next_slot, s, y0, y1, ok):
    """Compiled :func:`record_estimate`."""
    if not (ok and math.isfinite(y0) and math.isfinite(y1)):
        count[s] = 0
        return
    window = recent.shape[1]
    j = next_slot[s]
    recent[s, j, 0] = y0
    recent[s, j, 1] = y1
    next_slot[s] = (j + 1) % window
    count[s] = min(count[s] + 1, window)


@njit(cache=True)
def _agree_kernel(recent, s, tolerance):
    window = recent.shape[1]
    mx = 0.0
    my = 0.0
    for j in range(window):
        mx += recent[s, j, 0]
        my += recent[s, j, 1]
    mx /= window
    my /= window
    for j in range(window):
        if not math.hypot(recent[s, j, 0] - mx, recent[s, j, 1] - my) <= tolerance:
            return False
    return True


@njit(cache=True)
def verdict_kernel(t, size, recent, count, s, last_seen, started, min_samples, tolerance, lost_timeout,
                   max_duration):
    """Compiled :func:`locating_verdict` of swarm s."""
    if size >= min_samples and count[s] >= recent.shape[1] and _agree_kernel(recent, s, tolerance):
        return LOCATED
    if t - last_seen >= lost_timeout:
        return LOST
    if t - started >= max_duration:
        return TIMED_OUT
    return CONTINUE


# -- Eq. 19 for two targets, and the choice between one and two (ours) ------------------------

@njit(cache=True, fastmath=VECTOR_FASTMATH)
def _pair_normal_equations(y, positions, values, n, sig, a, g):
    """Half the sum of squared residuals of the two-target model at y (4,) =
    (y1x, y1y, y2x, y2y): r_k = g(|y1 - x_k|) + g(|y2 - x_k|) - f_k; J^T J into ``a`` (4, 4)
    and J^T r into ``g`` (4,). A loop LLVM vectorises, as :func:`_lm_normal_equations`."""
    flat = positions.reshape(-1)
    y0, y1, y2, y3 = y[0], y[1], y[2], y[3]
    a00 = a01 = a02 = a03 = a11 = a12 = a13 = a22 = a23 = a33 = 0.0
    g0 = g1 = g2 = g3 = 0.0
    cost = 0.0
    for k in range(n):
        px = flat[2 * k]
        py = flat[2 * k + 1]
        ox = y0 - px
        oy = y1 - py
        qx = y2 - px
        qy = y3 - py
        ga, sa = g_and_slope_sq_vec(ox * ox + oy * oy, sig)
        gb, sb = g_and_slope_sq_vec(qx * qx + qy * qy, sig)
        r = ga + gb - values[k]
        j0 = 2.0 * sa * ox
        j1 = 2.0 * sa * oy
        j2 = 2.0 * sb * qx
        j3 = 2.0 * sb * qy
        a00 += j0 * j0
        a01 += j0 * j1
        a02 += j0 * j2
        a03 += j0 * j3
        a11 += j1 * j1
        a12 += j1 * j2
        a13 += j1 * j3
        a22 += j2 * j2
        a23 += j2 * j3
        a33 += j3 * j3
        g0 += j0 * r
        g1 += j1 * r
        g2 += j2 * r
        g3 += j3 * r
        cost += r * r
    a[0, 0] = a00
    a[0, 1] = a[1, 0] = a01
    a[0, 2] = a[2, 0] = a02
    a[0, 3] = a[3, 0] = a03
    a[1, 1] = a11
    a[1, 2] = a[2, 1] = a12
    a[1, 3] = a[3, 1] = a13
    a[2, 2] = a22
    a[2, 3] = a[3, 2] = a23
    a[3, 3] = a33
    g[0] = g0
    g[1] = g1
    g[2] = g2
    g[3] = g3
    return 0.5 * cost


@njit(cache=True)
def _solve4(m, rhs, out):
    """Solve the symmetric positive definite 4 x 4 system m x = rhs (Cholesky); False if not SPD."""
    chol = np.zeros((4, 4))
    for i in range(4):
        for j in range(i + 1):
            s = m[i, j]
            for k in range(j):
                s -= chol[i, k] * chol[j, k]
            if i == j:
                if not s > 0.0:
                    return False
                chol[i, i] = math.sqrt(s)
            else:
                chol[i, j] = s / chol[j, j]
    z = np.zeros(4)
    for i in range(4):
        s = rhs[i]
        for k in range(i):
            s -= chol[i, k] * z[k]
        z[i] = s / chol[i, i]
    for i in range(3, -1, -1):
        s = z[i]
        for k in range(i + 1, 4):
            s -= chol[k, i] * out[k]
        out[i] = s / chol[i, i]
    return True


@njit(cache=True)
def lm_solve_pair(y0, positions, values, n, sig, ftol, xtol, gtol, max_evaluations):
    """Two targets' positions minimising the two-target form of Eq. 19 by Levenberg-Marquardt
    from ``y0`` (4,); the damping and stopping rules of :func:`lm_solve`. Returns (y (4,),
    cost, status): status > 0 converged, 0 budget spent, -1 non-finite."""
    y = y0.copy()
    a = np.zeros((4, 4))
    g = np.zeros(4)
    ta = np.zeros((4, 4))
    tg = np.zeros(4)
    cost = _pair_normal_equations(y, positions, values, n, sig, a, g)
    if not math.isfinite(cost):
        return y, cost, -1
    d = np.full(4, 1e-300)
    mu = 1e-3
    nu = 2.0
    evaluations = 1
    m = np.zeros((4, 4))
    h = np.zeros(4)
    rhs = np.zeros(4)
    trial = np.zeros(4)
    while evaluations < max_evaluations:
        norm_r = math.sqrt(2.0 * cost)
        small_gradient = True
        for i in range(4):
            d[i] = max(d[i], a[i, i])
            if abs(g[i]) > gtol * norm_r * math.sqrt(a[i, i]):
                small_gradient = False
        if cost == 0.0 or small_gradient:
            return y, cost, 1
        for i in range(4):
            rhs[i] = -g[i]
            for j in range(4):
                m[i, j] = a[i, j]
            m[i, i] += mu * d[i]
        if not _solve4(m, rhs, h):
            mu *= nu
            nu *= 2.0
            evaluations += 1
            continue
        step = 0.0
        size = 0.0
        for i in range(4):
            step += h[i] * h[i]
            size += y[i] * y[i]
            trial[i] = y[i] + h[i]
        step = math.sqrt(step)
        if step <= xtol * (math.sqrt(size) + xtol):
            return y, cost, 2
        new_cost = _pair_normal_equations(trial, positions, values, n, sig, ta, tg)
        evaluations += 1
        predicted = 0.0
        for i in range(4):
            predicted += h[i] * (mu * d[i] * h[i] - g[i])
        predicted *= 0.5
        actual = cost - new_cost
        if math.isfinite(new_cost) and predicted > 0.0 and actual > 0.0:
            rho = actual / predicted
            small = actual <= ftol * cost and predicted <= ftol * cost
            for i in range(4):
                y[i] = trial[i]
                g[i] = tg[i]
                for j in range(4):
                    a[i, j] = ta[i, j]
            cost = new_cost
            q = 2.0 * rho - 1.0
            mu *= max(1.0 / 3.0, 1.0 - q * q * q)
            nu = 2.0
            if small:
                return y, cost, 3
        else:
            if math.isfinite(new_cost) and abs(actual) <= ftol * cost and 0.0 <= predicted <= ftol * cost:
                return y, cost, 3
            mu *= nu
            nu *= 2.0
    return y, cost, 0


@njit(cache=True, fastmath=VECTOR_FASTMATH)
def single_cost(y0, y1, positions, values, n, sig):
    """Half the sum of squared residuals of the one-target model (Eq. 19) at (y0, y1)."""
    flat = positions.reshape(-1)
    cost = 0.0
    for k in range(n):
        ox = y0 - flat[2 * k]
        oy = y1 - flat[2 * k + 1]
        cost += (g_sq_vec(ox * ox + oy * oy, sig) - values[k]) ** 2
    return 0.5 * cost


#: The likelihood-ratio test's critical value: chi-square with 2 degrees of freedom (the second
#: target's two coordinates) at 0.1%.
SPLIT_CRITICAL = 13.8


@njit(cache=True)
def two_explain_better(cost1, cost2, n, correlation):
    """The likelihood-ratio test of two targets against one: m log(RSS1 / RSS2) > SPLIT_CRITICAL with
    m = n / ``correlation`` independent errors. A register's values are Kalman outputs, each a
    smoothed run of readings, so n samples carry far fewer independent errors; counted as n, the
    static model's misfit of that smoothing would always favour the larger model."""
    m = max(n / correlation, 1.0)
    return m * math.log(max(cost1, 1e-300) / max(cost2, 1e-300)) > SPLIT_CRITICAL


@njit(cache=True)
def one_or_two(positions, values, n, sig, y_single0, y_single1, pair_start, min_separation, correlation, work):
    """Fits one target (from ``y_single``) and two (from ``pair_start`` (4,)) to the first ``n``
    samples and chooses by a likelihood-ratio test (:func:`two_explain_better`, ``correlation``
    samples per independent error). Returns (targets 1 or 2, y (4,)): for one, y[:2]. Two are
    chosen only if they pass the test, lie at least ``min_separation`` apart and each lies
    within r_s of a sample (else the pair is not resolved by the data)."""
    out = np.zeros(4)
    ok, a0, a1, _, _ = fit_target(positions, values, n, sig, True, y_single0, y_single1, MIN_SPREAD_FRACTION, work)
    if not ok:
        a0 = y_single0
        a1 = y_single1
    out[0] = a0
    out[1] = a1
    cost1 = single_cost(a0, a1, positions, values, n, sig)
    if n < 8:
        return 1, out
    y2, cost2, status = lm_solve_pair(pair_start, positions, values, n, sig, LM_FTOL, LM_XTOL, LM_GTOL,
                                      LM_MAX_EVALUATIONS)
    if status <= 0 or not two_explain_better(cost1, cost2, n, correlation):
        return 1, out
    if math.hypot(y2[0] - y2[2], y2[1] - y2[3]) < min_separation:
        return 1, out
    for t in range(2):
        if not _nearest_distance(y2[2 * t], y2[2 * t + 1], positions, n) < sig.rs:
            return 1, out
    for i in range(4):
        out[i] = y2[i]
    return 2, out

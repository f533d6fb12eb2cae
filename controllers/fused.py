"""Fused numba kernels of the per-step controller and sensor work (the fast path).

Each kernel does, in one compiled call, what a group of the readable numpy functions does
in many small numpy calls (numpy's per-call overhead dominates at N = 32):

- :func:`field_signal` — the signal field sum_j g(|x_i - y_j|) of Eq. 1 (the sensor's true
  field, ``swarmsim.world.sensing.TargetField.signal``) and of Eq. 20 (the model signal of the
  registered targets, ``SwarmController.subtract_registered``);
- :func:`sense` — Eq. 1 with the noise: true field plus ``sigma * z``;
- :func:`filter_step` — Eq. 20, the Kalman filter (Eq. 2-3, ``filters.kalman_step``), the
  CUSUM (Eq. 7-9, ``filters.cusum_step``), each swarm's centre and radius and its count of
  agents at b = 1 (``SwarmController._update_swarm_geometry`` / ``_switch_to_locating``);
- :func:`steer_step` — the Lévy-turn due check, the turn back inward at region edges
  (``search.turn_back_inward``) and the NaN-free estimates for the force law;
- :func:`fit_target` — ``locating.estimate_target`` (Eq. 19) whole, its checks and its
  Levenberg-Marquardt (:func:`lm_solve`); this one agrees with the reference (SciPy's
  MINPACK) to the solvers' tolerance, not to the bit.

They are written to give the *same bits* as the numpy references, not merely close
numbers: same operations in the same order, and numpy's own summation orders emulated —
a row sum ``a.sum(axis=-1)`` is numpy's pairwise summation (:func:`_pairwise`), and
``np.add.reduceat`` over rows is the first row plus the pairwise sum of the rest. Exact
agreement also needs numpy's float64 ``exp`` to be the C library's (true where numpy has no
AVX-512 ``exp`` kernel; see tests/test_fast_paths.py). The tests hold every kernel to its
reference.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# numpy's pairwise summation unrolls by 8 and recurses above this many elements.
_PW_BLOCKSIZE = 128


@njit(cache=True)
def _pairwise_block(a, lo, n):
    """numpy's ``pairwise_sum`` of a[lo : lo + n] for n <= 128: eight running sums, then a tree."""
    if n < 8:
        res = 0.0
        for i in range(lo, lo + n):
            res += a[i]
        return res
    r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
    r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
    i = 8
    stop = n - (n % 8)
    while i < stop:
        r0 += a[lo + i]
        r1 += a[lo + i + 1]
        r2 += a[lo + i + 2]
        r3 += a[lo + i + 3]
        r4 += a[lo + i + 4]
        r5 += a[lo + i + 5]
        r6 += a[lo + i + 6]
        r7 += a[lo + i + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[lo + i]
        i += 1
    return res


@njit(cache=True)
def _pairwise(a, lo, n):
    """numpy's ``pairwise_sum`` of a[lo : lo + n] (1-D), bit for bit (initial value 0).

    Above 128 elements numpy recurses on halves (the first a multiple of 8 long); this walks
    the same tree with an explicit stack (numba's cache cannot hold a self-recursive function).
    """
    if n <= _PW_BLOCKSIZE:
        return _pairwise_block(a, lo, n)
    node_lo = np.empty(192, np.int64)
    node_n = np.empty(192, np.int64)
    node_done = np.zeros(192, np.bool_)
    values = np.empty(96)
    top = 0
    nv = 0
    node_lo[0] = lo
    node_n[0] = n
    node_done[0] = False
    while top >= 0:
        l = node_lo[top]
        m = node_n[top]
        done = node_done[top]
        top -= 1
        if m <= _PW_BLOCKSIZE:
            values[nv] = _pairwise_block(a, l, m)
            nv += 1
        elif done:
            values[nv - 2] = values[nv - 2] + values[nv - 1]
            nv -= 1
        else:
            m2 = m // 2
            m2 -= m2 % 8
            top += 1
            node_lo[top], node_n[top], node_done[top] = l, m, True
            top += 1
            node_lo[top], node_n[top], node_done[top] = l + m2, m - m2, False
            top += 1
            node_lo[top], node_n[top], node_done[top] = l, m2, False
    return values[0]


@njit(cache=True)
def _reduceat_sum(col, lo, n):
    """``np.add.reduceat`` of one segment col[lo : lo + n]: the first element plus the pairwise rest."""
    if n == 1:
        return col[lo]
    return col[lo] + _pairwise(col, lo + 1, n - 1)


@njit(cache=True)
def _g(r, peak, width, rs):
    """g(r) of Eq. 1 exactly as ``signal_model.gaussian_signal`` evaluates it."""
    if r < rs:
        q = r / width
        return peak * np.exp(-0.5 * (q * q))
    return 0.0


@njit(cache=True)
def _field_at(px, py, points, n_points, peak, width, rs, scratch):
    """sum_j g(|p - points[j]|) over the first ``n_points`` points, as :func:`field_signal` sums it.

    A point farther than r_s (1 + 1e-12) costs a squared distance only: its g is exactly 0
    (its distance, rounded, is still beyond r_s), and a sum of zeros is 0.0, so skipping
    the square root, the exp and the sum where no point is that near changes no bit.
    """
    skip_sq = rs * (1.0 + 1e-12)
    skip_sq *= skip_sq
    near = False
    for j in range(n_points):
        dx = px - points[j, 0]
        dy = py - points[j, 1]
        d2 = dx * dx + dy * dy
        if d2 > skip_sq:
            scratch[j] = 0.0
        else:  # NaN lands here too, and propagates as in the reference
            scratch[j] = _g(np.sqrt(d2), peak, width, rs)
            near = True
    if not near:
        return 0.0
    return _pairwise(scratch, 0, n_points)


@njit(cache=True)
def field_signal(positions, points, n_points, peak, width, rs, scratch, out):
    """out[i] = sum_j g(|positions[i] - points[j]|) over the first ``n_points`` points.

    ``scratch`` is a float buffer of at least ``n_points``. Equals
    ``gaussian_signal(r, ...).sum(axis=1)`` of the (N, M) distance matrix, bit for bit.
    """
    for i in range(positions.shape[0]):
        out[i] = _field_at(positions[i, 0], positions[i, 1], points, n_points, peak, width, rs, scratch)
    return out


@njit(cache=True)
def sense(positions, targets, peak, width, rs, sigma, z, scratch, true_out, readings_out):
    """Eq. 1: the true field at every agent into ``true_out``, plus ``sigma * z`` into ``readings_out``."""
    field_signal(positions, targets, targets.shape[0], peak, width, rs, scratch, true_out)
    for i in range(positions.shape[0]):
        readings_out[i] = true_out[i] + sigma * z[i]


@njit(cache=True)
def filter_step(positions, readings, registered, peak, width, rs,
                kalman_f, kalman_P, cusum_U, cusum_L, status_b, Q, R, B, U_bar, L_bar, valid,
                starts, phase, consensus_count, scratch, corrected, centre, radius, count):
    """One sensing step of every agent's filters and every swarm's geometry, in place.

    Eq. 20 (readings minus the model signal of ``registered``) into ``corrected``; Eq. 2-3
    on ``kalman_f`` / ``kalman_P``; Eq. 7-9 on ``cusum_U`` / ``cusum_L`` / ``status_b`` (a
    reading is missing where ``valid`` is False or it is not finite); each swarm's centre,
    radius (largest distance of an agent from the centre) and count of agents at b = 1.
    Returns (entering, busy): the number of searching swarms (``phase == 0``) whose count
    has reached ``consensus_count`` (they enter the locating phase this step) and the number
    of swarms not searching.
    """
    n_reg = registered.shape[0]
    for i in range(positions.shape[0]):
        if n_reg > 0:
            s = readings[i] - _field_at(positions[i, 0], positions[i, 1], registered, n_reg, peak, width, rs, scratch)
        else:
            s = readings[i]
        corrected[i] = s
        usable = valid[i] and np.isfinite(s)
        # Kalman, Eq. 2-3 (lazy posterior; a missing reading only predicts).
        p = kalman_P[i]
        post = p * R / (p + R) if usable else p
        p = post + Q
        kalman_P[i] = p
        if usable:
            f = kalman_f[i]
            kalman_f[i] = f + (s - f) * (p / (p + R))
        # CUSUM, Eq. 7-9.
        u = cusum_U[i]
        lo = cusum_L[i]
        if usable:
            excess = s - B
            u = u + excess
            lo = lo + excess
        if not (u >= 0.0 or np.isnan(u)):
            u = 0.0
        if not (lo <= 0.0 or np.isnan(lo)):
            lo = 0.0
        if usable:
            if status_b[i] == 0:
                if u > U_bar:
                    status_b[i] = 1
                    u = 0.0
                    lo = 0.0
            elif lo < L_bar:
                status_b[i] = 0
                u = 0.0
                lo = 0.0
        cusum_U[i] = u
        cusum_L[i] = lo
    entering = 0
    busy = 0
    for s in range(starts.shape[0] - 1):
        a = starts[s]
        n = starts[s + 1] - a
        cx = _reduceat_sum(positions[:, 0], a, n) / n
        cy = _reduceat_sum(positions[:, 1], a, n) / n
        centre[s, 0] = cx
        centre[s, 1] = cy
        m = 0.0
        c = 0
        for i in range(a, a + n):
            ox = positions[i, 0] - cx
            oy = positions[i, 1] - cy
            d2 = ox * ox + oy * oy
            if i == a:
                m = d2
            elif not (m >= d2 or np.isnan(m)):  # np.maximum, NaN-propagating
                m = d2
            c += status_b[i]
        radius[s] = np.sqrt(m)
        count[s] = c
        if phase[s] != 0:
            busy += 1
        elif c >= consensus_count[s]:
            entering += 1
    return entering, busy


@njit(cache=True)
def steer_step(t, phase, next_turn, heading, centre, radius, regions, wall_side, wall_margin, region_margin,
               estimate, estimate_for_force):
    """The searching swarms' steering of one step, after the phase changes of that step.

    If any searching swarm's flight is over (``t >= next_turn``) returns how many, changing
    nothing: the caller draws their turns (Eq. 13) and calls again. Otherwise reflects the
    outward heading components of searching swarms near their region's edges (the margins
    of ``search.edge_margins``: wall sides min(wall_margin + radius, 0.3 extent), shared
    sides min(region_margin, 0.3 extent)), fills ``estimate_for_force`` with ``estimate``
    with NaN -> 0 (``np.nan_to_num``) and returns 0.
    """
    n_swarms = phase.shape[0]
    due = 0
    for s in range(n_swarms):
        if phase[s] == 0 and t >= next_turn[s]:
            due += 1
    if due:
        return due
    big = np.finfo(np.float64).max
    for s in range(n_swarms):
        cap = 0.3 * min(regions[s, 2] - regions[s, 0], regions[s, 3] - regions[s, 1])
        a = wall_margin + radius[s]
        at_wall = a if (a <= cap or np.isnan(a)) else cap
        inside = region_margin if region_margin <= cap else cap
        for k in range(2):
            m_low = 0.0
            m_high = 0.0
            if phase[s] == 0:
                m_low = at_wall if wall_side[s, k] else inside
                m_high = at_wall if wall_side[s, k + 2] else inside
            h = heading[s, k]
            low = centre[s, k] < regions[s, k] + m_low
            high = centre[s, k] > regions[s, k + 2] - m_high
            if (low and h < 0.0) or (high and h > 0.0):
                heading[s, k] = -h
            e = estimate[s, k]
            if np.isnan(e):
                e = 0.0
            elif e == np.inf:
                e = big
            elif e == -np.inf:
                e = -big
            estimate_for_force[s, k] = e
    return 0


# -- Eq. 19: the checks of locating.estimate_target -------------------------------------------

@njit(cache=True)
def register_box(positions, values, rs):
    """(all finite, lower x, lower y, upper x, upper y): the finiteness check of a register and
    its bounding box grown by ``rs`` (``positions.min(axis=0) - rs``, ``positions.max(axis=0) + rs``)."""
    n = positions.shape[0]
    for k in range(n):
        if not (np.isfinite(values[k]) and np.isfinite(positions[k, 0]) and np.isfinite(positions[k, 1])):
            return False, 0.0, 0.0, 0.0, 0.0
    lx = ux = positions[0, 0]
    ly = uy = positions[0, 1]
    for k in range(1, n):
        lx = min(lx, positions[k, 0])
        ux = max(ux, positions[k, 0])
        ly = min(ly, positions[k, 1])
        uy = max(uy, positions[k, 1])
    return True, lx - rs, ly - rs, ux + rs, uy + rs


@njit(cache=True)
def _mean_xy(positions, n):
    """The mean of the first ``n`` rows of an (m, 2) array, summed in order."""
    mx = 0.0
    my = 0.0
    for k in range(n):
        mx += positions[k, 0]
        my += positions[k, 1]
    return mx / n, my / n


@njit(cache=True)
def planar_spread_decision(positions, tolerance):
    """``_has_planar_spread`` from the 2 x 2 scatter matrix where that is unambiguous.

    Returns 1 (planar) or 0 (not planar) when the smallest eigenvalue of the centred scatter
    matrix is farther from n tolerance^2 than a generous bound on the rounding error of
    both this closed form and LAPACK's SVD (64 (n + 10) eps trace); -1 otherwise, and then
    the caller asks the SVD itself. The decision is therefore the SVD's, without its cost
    for every cloud that is not within rounding of the threshold.
    """
    n = positions.shape[0]
    mx, my = _mean_xy(positions, n)
    sxx = 0.0
    syy = 0.0
    sxy = 0.0
    for k in range(n):
        dx = positions[k, 0] - mx
        dy = positions[k, 1] - my
        sxx += dx * dx
        syy += dy * dy
        sxy += dx * dy
    trace = sxx + syy
    half = 0.5 * (sxx - syy)
    smallest = 0.5 * trace - math.sqrt(half * half + sxy * sxy)
    threshold = n * tolerance * tolerance
    bound = 64.0 * (n + 10) * 2.220446049250313e-16 * trace
    if not (np.isfinite(smallest) and np.isfinite(bound)):
        return -1
    if smallest - threshold > bound:
        return 1
    if threshold - smallest > bound:
        return 0
    return -1


@njit(cache=True)
def append_sensing(status_b, a, b, positions, values, reg_positions, reg_values, size, contributed):
    """A locating swarm's step of its common register (``SwarmController._locate``).

    Agents a..b-1 with b = 1 (``status_b == 1``) are marked in ``contributed`` and their rows
    (position, Kalman output) with all entries finite are written to ``reg_positions`` /
    ``reg_values`` from row ``size`` on (the caller ensures room for b - a rows). Returns
    (number of agents at b = 1, new size): ``ReadingRegister.append`` of the masked rows.
    """
    n_sensing = 0
    for i in range(a, b):
        if status_b[i] == 1:
            n_sensing += 1
            contributed[i] = True
            x = positions[i, 0]
            y = positions[i, 1]
            v = values[i]
            if np.isfinite(v) and np.isfinite(x) and np.isfinite(y):
                reg_positions[size, 0] = x
                reg_positions[size, 1] = y
                reg_values[size] = v
                size += 1
    return n_sensing, size


# -- Eq. 19 solved in the kernel: Levenberg-Marquardt for the two coordinates -----------------
#: Stopping tolerances of :func:`lm_solve`: those of least_squares(method="lm") (MINPACK's
#: ftol = xtol = gtol = 1e-8), and its evaluation budget of 100 per parameter.
LM_FTOL = 1e-8
LM_XTOL = 1e-8
LM_GTOL = 1e-8
LM_MAX_EVALUATIONS = 200


@njit(cache=True)
def _lm_normal_equations(y0, y1, positions, values, n, peak, width, rs, out):
    """Half the sum of squared residuals of Eq. 19 at y, and J^T J and J^T r into ``out`` (5,).

    One pass over the samples; g = peak exp(-d^2 / 2 w^2) from the squared distance (no
    square root), and its Jacobian shares the exp; a sample at or beyond r_s has g = 0.
    """
    inverse_width_sq = 1.0 / (width * width)
    half_inverse_width_sq = 0.5 * inverse_width_sq
    rs_sq = rs * rs
    cost = 0.0
    a11 = 0.0
    a12 = 0.0
    a22 = 0.0
    g0 = 0.0
    g1 = 0.0
    for k in range(n):
        ox = y0 - positions[k, 0]
        oy = y1 - positions[k, 1]
        d2 = ox * ox + oy * oy
        v = values[k]
        if d2 < rs_sq:
            g = peak * math.exp(-d2 * half_inverse_width_sq)
            r = g - v
            c = -g * inverse_width_sq
            jx = ox * c
            jy = oy * c
            a11 += jx * jx
            a12 += jx * jy
            a22 += jy * jy
            g0 += jx * r
            g1 += jy * r
        else:
            r = -v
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
def lm_solve(x0, x1, positions, values, n, peak, width, rs, ftol, xtol, gtol, max_evaluations, work):
    """argmin_y 1/2 sum_k [g(|y - x_k|) - f_k]^2 (Eq. 19) by Levenberg-Marquardt from (x0, x1).

    The damped Gauss-Newton step (J^T J + mu D) h = -J^T r with Marquardt's scaling D =
    diag(J^T J) (the largest seen, as MINPACK keeps it) and Nielsen's update of mu from the
    gain ratio. Stops, like MINPACK's ``lmder`` under least_squares' defaults, when the
    actual and predicted relative reductions of the cost are both below ``ftol``, the
    step is below ``xtol`` of |y|, or the gradient is orthogonal to the residuals within
    ``gtol`` (every column of J: |J_i^T r| <= gtol |J_i| |r|). Returns (y0, y1, cost,
    status, evaluations): status > 0 converged (1 gradient, 2 step, 3 cost), 0 the
    evaluation budget ran out, -1 non-finite numbers. ``work``: a float buffer of at least 10.
    """
    a = work[:5]  # J^T J and J^T r at the iterate, then at the trial point: no allocation per fit
    trial = work[5:10]
    cost = _lm_normal_equations(x0, x1, positions, values, n, peak, width, rs, a)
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
        new_cost = _lm_normal_equations(y0, y1, positions, values, n, peak, width, rs, trial)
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
            # MINPACK tests convergence after rejected steps too: a step whose actual and
            # predicted changes are both within ftol of the cost cannot improve the fit.
            if math.isfinite(new_cost) and abs(actual) <= ftol * cost and 0.0 <= predicted <= ftol * cost:
                return x0, x1, cost, 3, evaluations
            if math.isfinite(new_cost) and predicted > 0.0 and -actual > 10.0 * predicted:
                # The cost jumped: a sample crossed its cut-off at r_s, where g steps by
                # g(r_s). Damping alone would creep up to that step a third of the way at a
                # time (a fifth of all fits did, for 20-40 evaluations); instead try the part
                # of the step before the first crossing, whose cost is smooth.
                t = _first_cutoff_crossing(x0, x1, h0, h1, positions, n, rs)
                if t < 1.0:
                    t *= 1.0 - 1e-6
                    y0 = x0 + t * h0
                    y1 = x1 + t * h1
                    new_cost = _lm_normal_equations(y0, y1, positions, values, n, peak, width, rs, trial)
                    evaluations += 1
                    if math.isfinite(new_cost) and new_cost < cost:
                        x0 = y0
                        x1 = y1
                        cost = new_cost
                        for i in range(5):
                            a[i] = trial[i]
                        if t * step <= xtol * (math.hypot(x0, x1) + xtol):
                            return x0, x1, cost, 2, evaluations  # at the cut-off: the step test
                        if evaluations >= max_evaluations:
                            return x0, x1, cost, 0, evaluations
                        continue
            mu *= nu
            nu *= 2.0
        if evaluations >= max_evaluations:
            return x0, x1, cost, 0, evaluations


@njit(cache=True)
def _nearest_distance(y0, y1, positions, n):
    """min_k |y - x_k| over the first ``n`` samples (NaN if any distance is NaN)."""
    best = math.hypot(y0 - positions[0, 0], y1 - positions[0, 1])
    for k in range(1, n):
        d = math.hypot(y0 - positions[k, 0], y1 - positions[k, 1])
        if d < best or np.isnan(d):
            best = d
    return best


@njit(cache=True)
def _weighted_centre(positions, values, n):
    """The f-weighted mean of the positions (negative f clipped to 0); the plain mean if no f > 0."""
    total = 0.0
    sx = 0.0
    sy = 0.0
    for k in range(n):
        w = values[k] if values[k] > 0.0 else 0.0
        total += w
        sx += w * positions[k, 0]
        sy += w * positions[k, 1]
    if not total > 0.0:
        return _mean_xy(positions, n)
    return sx / total, sy / total


@njit(cache=True)
def _has_planar_spread_svd(positions, n, tolerance):
    """``locating._has_planar_spread``: the narrowest std of the cloud (smallest singular value
    of the centred positions over sqrt(n)) at least ``tolerance``.

    The cloud is scaled by a power of two before LAPACK sees it, so no finite cloud can
    overflow inside the SVD (numba cannot catch the error it would raise); a cloud whose mean
    overflows has no usable spread.
    """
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
    scale = math.ldexp(1.0, math.frexp(largest)[1])  # a power of two >= largest: exact scaling
    for k in range(n):
        centred[k, 0] /= scale
        centred[k, 1] /= scale
    singular = np.linalg.svd(centred)[1]
    return singular[-1] * (scale / math.sqrt(n)) >= tolerance


@njit(cache=True)
def fit_target(positions, values, n, peak, width, rs, has_start, start0, start1, min_spread_fraction, work):
    """``locating.estimate_target`` on the first ``n`` samples, all in one kernel (the fast path).

    The same rules: at least 3 finite samples spanning a plane, started from ``start`` (if
    given) and from the f-weighted centre, each start clipped into the samples' bounding
    box grown by r_s, the answer inside that box and within r_s of a sample, the cheaper of
    the two kept; Eq. 19 by :func:`lm_solve`. Returns (ok, y0, y1, fallback0, fallback1):
    the fallback is the start point (the weighted centre without one), or the origin.
    ``work``: a float buffer of at least 10 (:func:`lm_solve`'s).
    """
    f0 = 0.0
    f1 = 0.0
    if has_start and math.isfinite(start0) and math.isfinite(start1):
        f0 = start0
        f1 = start1
    else:
        has_start = False
    if n < 3:
        return False, f0, f1, f0, f1
    finite, lx, ly, ux, uy = register_box(positions[:n], values[:n], rs)
    if not finite or not (peak > 0.0 and width > 0.0 and rs > 0.0):
        return False, f0, f1, f0, f1
    c0, c1 = _weighted_centre(positions, values, n)
    if not has_start:
        if not (math.isfinite(c0) and math.isfinite(c1)):
            return False, f0, f1, f0, f1
        f0 = c0
        f1 = c1
    tolerance = min_spread_fraction * rs
    planar = planar_spread_decision(positions[:n], tolerance)
    if planar < 0:
        planar = 1 if _has_planar_spread_svd(positions, n, tolerance) else 0
    if planar == 0:
        return False, f0, f1, f0, f1
    e = 1e-9 * rs
    best_cost = np.inf
    b0 = f0
    b1 = f1
    found = False
    # np.allclose(centre, start): a second start only where it differs.
    same = abs(c0 - f0) <= 1e-8 + 1e-5 * abs(f0) and abs(c1 - f1) <= 1e-8 + 1e-5 * abs(f1)
    two = has_start and math.isfinite(c0) and math.isfinite(c1) and not same
    for attempt in range(2 if two else 1):
        s0 = f0 if attempt == 0 else c0
        s1 = f1 if attempt == 0 else c1
        s0 = min(max(s0, lx + e), ux - e)
        s1 = min(max(s1, ly + e), uy - e)
        y0, y1, cost, status, _ = lm_solve(s0, s1, positions, values, n, peak, width, rs, LM_FTOL, LM_XTOL, LM_GTOL,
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

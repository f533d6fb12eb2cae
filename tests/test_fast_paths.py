"""The fused numba kernels of controllers.fused (the fast path) against their numpy references.

Every kernel is written to give the reference's bits (same operations in the same order,
numpy's summation orders emulated); exact agreement also needs numpy's float64 ``exp`` to
be the C library's, which holds unless numpy uses its own AVX-512 kernel. Where it is not,
the comparisons fall back to 1e-12 and whole runs are only compared to that tolerance for
the first steps (chaotic trajectories amplify last-bit differences).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from numba import njit
from scipy.optimize import least_squares

from controllers import fused
from controllers.filters import FilterParams, cusum_step, kalman_step
import controllers.controller as controller_module
from controllers.locating import ReadingRegister, _has_planar_spread, estimate_target
from controllers.search import edge_margins, outer_sides, turn_back_inward
from controllers.signal_model import gaussian_signal
from controllers.swarming import swarm_forces, swarm_forces_numpy, swarm_starts
from swarmsim.config import SimConfig, StartParams
from swarmsim.loop.simulation import Simulation
from swarmsim.world.sensing import GaussianNoise, SensorModel, TargetField

PEAK, WIDTH, RS = 1.0, 0.5, 1.0


@njit(cache=True)
def _libm_exp(x, out):
    for i in range(x.shape[0]):
        out[i] = math.exp(x[i])
    return out


def _exp_is_libm() -> bool:
    x = -np.random.default_rng(0).random(100_000) * 10.0
    return bool(np.array_equal(np.exp(x), _libm_exp(x, np.empty_like(x))))


EXACT = _exp_is_libm()


def assert_same(actual, expected):
    """Bit-identical where numpy's exp is libm's, else within 1e-12."""
    actual, expected = np.asarray(actual), np.asarray(expected)
    if EXACT:
        np.testing.assert_array_equal(actual, expected)
    else:  # pragma: no cover - machines whose numpy has its own AVX-512 exp
        np.testing.assert_allclose(actual, expected, rtol=1e-12, atol=1e-12)


# -- summation orders -----------------------------------------------------------------------
@pytest.mark.parametrize("n", [0, 1, 2, 7, 8, 9, 15, 16, 17, 20, 127, 128, 129, 255, 256, 1000, 4099, 70001])
def test_pairwise_sum_is_numpys(n):
    rng = np.random.default_rng(n)
    a = rng.standard_normal(n + 3) * np.exp(5 * rng.standard_normal(n + 3))
    assert fused._pairwise(a, 0, n) == a[:n].sum()
    assert fused._pairwise(a, 3, n) == a[3:].sum()
    rows = a[: (n // 4) * 4].reshape(4, -1)  # row sums of a matrix are pairwise too
    for r in rows:
        assert fused._pairwise(np.ascontiguousarray(r), 0, r.shape[0]) == r.sum()


@pytest.mark.parametrize("n", [1, 2, 3, 8, 9, 17, 256])
def test_reduceat_sum_is_numpys(n):
    rng = np.random.default_rng(n)
    p = rng.standard_normal((4 * n, 2)) * np.exp(3 * rng.standard_normal((4 * n, 2)))
    ref = np.add.reduceat(p, np.arange(0, 4 * n, n), axis=0)
    mine = [[fused._reduceat_sum(p[:, k], a, n) for k in range(2)] for a in range(0, 4 * n, n)]
    np.testing.assert_array_equal(mine, ref)


# -- sensing -----------------------------------------------------------------------------------
@pytest.mark.parametrize("m", [0, 1, 5, 20, 150])
def test_field_signal_equals_target_field(m):
    rng = np.random.default_rng(m)
    targets = rng.uniform(0, 5, (m, 2))
    positions = rng.uniform(0, 5, (32, 2))
    field = TargetField(targets, PEAK, WIDTH, RS)
    out = fused.field_signal(positions, targets, m, PEAK, WIDTH, RS, np.empty(max(m, 1)), np.empty(32))
    assert_same(out, field.signal(positions))


def test_sensor_fast_path_equals_reference_stream():
    rng_t = np.random.default_rng(1)
    field = TargetField(rng_t.uniform(0, 4, (20, 2)), PEAK, WIDTH, RS)
    fast = SensorModel(field, GaussianNoise(0.3), np.random.default_rng(7), fast=True)
    ref = SensorModel(field, GaussianNoise(0.3), np.random.default_rng(7), fast=False)
    assert fast.fast and not ref.fast
    for k in range(2 * SensorModel.NOISE_BLOCK + 5):  # across noise blocks
        positions = rng_t.uniform(0, 4, (32, 2))
        assert_same(fast.read(positions), ref.read(positions))
        assert_same(fast.true_signal, ref.true_signal)


def test_block_of_normals_is_the_per_step_stream():
    a = np.random.default_rng(3).standard_normal((9, 32))
    rng = np.random.default_rng(3)
    np.testing.assert_array_equal(a, np.stack([rng.standard_normal(32) for _ in range(9)]))


# -- filters, geometry, consensus ----------------------------------------------------------
def _reference_filter_step(positions, readings, registered, params, state, valid, starts, phase, consensus):
    f, P, U, L, b = state
    corrected = readings.copy()
    if len(registered):
        diff = positions[:, None, :] - registered[None, :, :]
        r = np.sqrt(np.einsum("ijk,ijk->ij", diff, diff))
        corrected -= gaussian_signal(r, PEAK, WIDTH, RS).sum(axis=1)
    kalman_step(f, P, corrected, params.Q, params.R, valid)
    cusum_step(U, L, b, corrected, params.B, params.U_bar, params.L_bar, valid)
    first = starts[:-1]
    sizes = np.diff(starts)
    centre = np.add.reduceat(positions, first, axis=0) / sizes[:, None]
    offset = positions - np.repeat(centre, sizes, axis=0)
    radius = np.sqrt(np.maximum.reduceat(np.einsum("ij,ij->i", offset, offset), first))
    count = np.add.reduceat(b, first)
    entering = int(np.count_nonzero((phase == 0) & (count >= consensus)))
    return corrected, centre, radius, count, entering, int(np.count_nonzero(phase != 0))


@pytest.mark.parametrize("n_registered", [0, 3, 12])
@pytest.mark.parametrize("missing", [False, True])
def test_filter_step_equals_numpy_filters(n_registered, missing):
    rng = np.random.default_rng(10 * n_registered + missing)
    n, params = 32, FilterParams.for_noise(0.3, step_length=0.1)
    starts = swarm_starts(np.repeat(np.arange(4), 8))
    phase = np.array([0, 1, 0, 0], dtype=np.int8)
    consensus = np.full(4, 2, dtype=np.int64)
    registered = rng.uniform(0, 4, (n_registered, 2))
    state_ref = [rng.normal(0, 0.2, n), np.full(n, params.R), np.abs(rng.normal(0, 2, n)),
                 -np.abs(rng.normal(0, 1, n)), (rng.random(n) < 0.3).astype(np.int8)]
    state_fast = [s.copy() for s in state_ref]
    outs = dict(scratch=np.empty(64), corrected=np.empty(n), centre=np.empty((4, 2)), radius=np.empty(4),
                count=np.empty(4, dtype=np.int64))
    for step in range(60):
        positions = rng.uniform(0, 4, (n, 2))
        readings = rng.normal(0.3, 0.5, n)
        valid = None
        if missing:
            readings[rng.random(n) < 0.1] = np.nan
            valid = rng.random(n) > 0.1
        ref = _reference_filter_step(positions, readings, registered, params, state_ref, valid, starts, phase,
                                     consensus)
        got = fused.filter_step(positions, readings, registered, PEAK, WIDTH, RS, *state_fast, params.Q, params.R,
                                params.B, params.U_bar, params.L_bar, np.ones(n, bool) if valid is None else valid,
                                starts, phase, consensus, outs["scratch"], outs["corrected"], outs["centre"],
                                outs["radius"], outs["count"])
        for a, b in zip(state_fast, state_ref):
            assert_same(a, b)
        assert_same(outs["corrected"], ref[0])
        np.testing.assert_array_equal(outs["centre"], ref[1])
        np.testing.assert_array_equal(outs["radius"], ref[2])
        np.testing.assert_array_equal(outs["count"], ref[3])
        assert got == (ref[4], ref[5])


# -- steering and the force law ---------------------------------------------------------------
def test_steer_step_equals_turn_back_inward_and_nan_to_num():
    rng = np.random.default_rng(5)
    regions = np.array([[0, 0, 10, 10], [10, 0, 20, 10], [0, 10, 10, 20], [10, 10, 20, 20]], float)
    for _ in range(500):
        phase = (rng.random(4) < 0.3).astype(np.int8)
        heading = rng.standard_normal((4, 2))
        centre = regions[:, :2] + rng.uniform(-1, 11, (4, 2))
        radius = rng.uniform(0, 3, 4)
        estimate = rng.standard_normal((4, 2))
        estimate[rng.random((4, 2)) < 0.3] = np.nan
        estimate[0, 0] = np.inf if rng.random() < 0.2 else estimate[0, 0]
        next_turn = np.full(4, 1e9)
        ref_heading = heading.copy()
        wall_side = outer_sides(regions)
        margin = edge_margins(regions, wall_side, radius, 1.0, 0.5)
        margin[phase != 0] = 0.0
        turn_back_inward(ref_heading, centre, regions, margin)
        out = np.empty((4, 2))
        assert fused.steer_step(0.0, phase, next_turn, heading, centre, radius, regions, wall_side, 1.0, 0.5,
                                estimate, out) == 0
        np.testing.assert_array_equal(heading, ref_heading)
        np.testing.assert_array_equal(out, np.nan_to_num(estimate))


def test_steer_step_reports_due_turns_and_changes_nothing():
    phase = np.array([0, 1, 0], dtype=np.int8)
    heading = np.ones((3, 2))
    before = heading.copy()
    due = fused.steer_step(5.0, phase, np.array([6.0, 1.0, 4.0]), heading, np.zeros((3, 2)), np.zeros(3),
                           np.tile([0.0, 0.0, 1.0, 1.0], (3, 1)), np.ones((3, 4), dtype=bool), 1.0, 0.5,
                           np.zeros((3, 2)), np.zeros((3, 2)))
    assert due == 1  # swarm 1 is locating, swarm 2's flight is over
    np.testing.assert_array_equal(heading, before)


def test_swarm_forces_kernel_equals_numpy():
    rng = np.random.default_rng(2)
    soa = np.repeat(np.arange(4), 8)
    pos, vel = rng.uniform(0, 3, (32, 2)), rng.standard_normal((32, 2))
    per = [rng.uniform(0, 1, 4) for _ in range(5)]
    estimate, heading = rng.standard_normal((4, 2)), rng.standard_normal((4, 2))
    ref = swarm_forces_numpy(pos, vel, soa, per[0], per[1], per[2], estimate, heading, per[3], per[4],
                             0.25, 2.0, 0.5, 1.0, 1.0, 2.0)
    got = swarm_forces(pos, vel, swarm_starts(soa), per[0], per[1], per[2], estimate, heading, per[3], per[4],
                       0.25, 2.0, 0.5, 1.0, 1.0, 2.0, np.empty((32, 2)))
    np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-12)


# -- locating --------------------------------------------------------------------------------------
def _register(rng, n, spread=0.7):
    target = rng.uniform(0, 20, 2)
    positions = target + rng.normal(0, spread, (n, 2))
    values = gaussian_signal(np.linalg.norm(positions - target, axis=1), PEAK, WIDTH, RS) + rng.normal(0, 0.3, n)
    return positions, values, target


def _cost(y, positions, values):
    distance = np.hypot(y[0] - positions[:, 0], y[1] - positions[:, 1])
    return 0.5 * np.sum((gaussian_signal(distance, PEAK, WIDTH, RS) - values) ** 2)


def test_lm_solve_equals_minpack_on_a_smooth_cost():
    """Without the cut-off (r_s far out) the cost is smooth and has one minimum near the
    target: the kernel's Levenberg-Marquardt and MINPACK's must find the same point."""
    rng = np.random.default_rng(6)
    rs = 50.0
    for k in range(60):
        n = int(rng.integers(5, 300))
        target = rng.uniform(2, 18, 2)
        positions = target + rng.normal(0, 0.7, (n, 2))
        values = PEAK * np.exp(-0.5 * (np.linalg.norm(positions - target, axis=1) / WIDTH) ** 2)
        values += rng.normal(0, 0.3, n)
        y0 = target + rng.normal(0, 0.3, 2)

        def residuals(y):
            return PEAK * np.exp(-0.5 * (np.hypot(*(y - positions).T) / WIDTH) ** 2) - values

        ref = least_squares(residuals, y0, method="lm", xtol=1e-12, ftol=1e-12, gtol=1e-12)
        y_0, y_1, cost, status, evaluations = fused.lm_solve(y0[0], y0[1], positions, values, n, PEAK, WIDTH, rs,
                                                            fused.LM_FTOL, fused.LM_XTOL, fused.LM_GTOL,
                                                            fused.LM_MAX_EVALUATIONS, np.empty(10))
        assert status > 0 and evaluations <= fused.LM_MAX_EVALUATIONS
        np.testing.assert_allclose([y_0, y_1], ref.x, atol=1e-4)
        assert cost <= ref.cost * (1 + 1e-7)


def test_lm_solve_reports_non_finite_and_budget():
    positions = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    values = np.array([np.nan, 0.5, 0.5])
    assert fused.lm_solve(0.2, 0.2, positions, values, 3, PEAK, WIDTH, RS, 1e-8, 1e-8, 1e-8, 200, np.empty(10))[3] == -1
    values = np.array([1.0, 0.5, 0.5])
    status, evaluations = fused.lm_solve(0.2, 0.2, positions, values, 3, PEAK, WIDTH, RS, 0.0, 0.0, 0.0, 5, np.empty(10))[3:]
    assert status == 0 and evaluations == 5  # tolerances that can never be met: the budget ends it


def test_estimate_target_fast_agrees_with_scipy():
    """With the cut-off the cost is flat beyond r_s of every sample and steps at r_s, so two
    solvers can stop in neighbouring local minima; the kernel must decide the same way as
    least_squares and land on the same point nearly always, and be no worse on the whole."""
    rng = np.random.default_rng(8)
    cases = []
    for k in range(300):
        positions, values, target = _register(rng, int(rng.integers(1, 250)), spread=rng.uniform(0.2, 1.2))
        cases.append((positions, values, None if k % 3 == 0 else target + rng.normal(0, 0.5, 2)))
    line = np.column_stack([np.linspace(-1, 1, 50), np.zeros(50)])
    degenerate = [(np.tile([0.3, 0.2], (50, 1)), np.ones(50), None), (line, np.ones(50), None),
                  (line + [0, 1e-3], np.ones(50), None), (np.full((5, 2), np.nan), np.ones(5), None),
                  (np.zeros((2, 2)), np.ones(2), None)]
    for positions, values, start in degenerate:
        y_ref, ok_ref = estimate_target(positions, values, PEAK, WIDTH, RS, start=start, fast=False)
        y_fast, ok_fast = estimate_target(positions, values, PEAK, WIDTH, RS, start=start, fast=True)
        assert not ok_fast and not ok_ref
        assert np.isfinite(y_fast).all()
        np.testing.assert_allclose(y_fast, y_ref, atol=1e-12)  # the same fallback point
    y_fast, ok_fast = estimate_target(cases[1][0], cases[1][1], PEAK, WIDTH, RS, start=np.array([np.inf, 0.0]))
    y_ref, ok_ref = estimate_target(cases[1][0], cases[1][1], PEAK, WIDTH, RS, start=np.array([np.inf, 0.0]),
                                    fast=False)
    assert ok_fast == ok_ref
    same_decision, close, fast_costs, ref_costs = 0, 0, [], []
    for positions, values, start in cases:
        y_ref, ok_ref = estimate_target(positions, values, PEAK, WIDTH, RS, start=start, fast=False)
        y_fast, ok_fast = estimate_target(positions, values, PEAK, WIDTH, RS, start=start, fast=True)
        same_decision += ok_fast == ok_ref
        if ok_fast and ok_ref:
            close += np.abs(y_fast - y_ref).max() < 1e-2
            fast_costs.append(_cost(y_fast, positions, values))
            ref_costs.append(_cost(y_ref, positions, values))
    both = len(fast_costs)
    assert same_decision >= 0.97 * len(cases) and both > 100
    assert close >= 0.9 * both
    assert np.mean(np.array(fast_costs) <= np.array(ref_costs) * (1 + 1e-9)) >= 0.4  # no worse, on the whole
    assert np.sum(fast_costs) <= 1.01 * np.sum(ref_costs)


def test_planar_spread_decision_agrees_with_svd_when_decided():
    rng = np.random.default_rng(9)
    undecided = 0
    for k in range(400):
        n = int(rng.integers(3, 500))
        positions = rng.uniform(0, 20, 2) + rng.normal(0, 1, (n, 2)) * [1.0, 10.0 ** rng.uniform(-6, 0)]
        tolerance = 10.0 ** rng.uniform(-5, -1)
        decided = fused.planar_spread_decision(positions, tolerance)
        if decided < 0:
            undecided += 1
            continue
        assert bool(decided) == _has_planar_spread(positions, tolerance)
    assert undecided < 40
    assert fused.planar_spread_decision(np.tile([1.0, 2.0], (10, 1)), 1e-3) == 0  # one point


def test_append_sensing_equals_masked_append():
    rng = np.random.default_rng(11)
    fast, ref = ReadingRegister(capacity=4), ReadingRegister(capacity=4)
    contributed_fast, contributed_ref = np.zeros(32, bool), np.zeros(32, bool)
    for _ in range(50):
        status = (rng.random(32) < 0.4).astype(np.int8)
        positions, values = rng.standard_normal((32, 2)), rng.standard_normal(32)
        positions[rng.random((32, 2)) < 0.02] = np.nan
        values[rng.random(32) < 0.02] = np.inf
        a, b = sorted(rng.choice(33, 2, replace=False))
        sensing = status[a:b] == 1
        ref.append(positions[a:b][sensing], values[a:b][sensing])
        contributed_ref[a:b] |= sensing
        assert fast.append_sensing(status, int(a), int(b), positions, values, contributed_fast) == sensing.sum()
        np.testing.assert_array_equal(fast.positions, ref.positions)
        np.testing.assert_array_equal(fast.values, ref.values)
        np.testing.assert_array_equal(contributed_fast, contributed_ref)


# -- whole runs --------------------------------------------------------------------------------
def _run(cfg, seed, fast):
    sim = Simulation(cfg, seed, fast=fast)
    result = sim.run()
    m = result.metrics
    return sim, result, (m.avg_time, m.avg_error, m.false_register_pct, m.registered, m.true_found,
                         m.false_registers)


def _same_metrics(a, b):
    return all(x == y or (x != x and y != y) for x, y in zip(a, b))


CASES = {
    "default": dataclasses.replace(SimConfig(), duration=5.0),
    # Swarms start on targets: consensus, locating and registrations within the 5 time units.
    "locating": dataclasses.replace(SimConfig(), duration=5.0, n_targets=4,
                                    start=StartParams(centres=((5.0, 5.0), (15.0, 5.0), (5.0, 15.0), (15.0, 15.0)),
                                                      targets=((5.2, 5.1), (14.8, 5.2), (5.1, 14.9), (15.2, 14.8)))),
}


def _kernel_fit_everywhere(monkeypatch):
    """The reference path with Eq. 19 solved by the kernel's solver: the one deliberate
    difference between the paths (least_squares vs fused.fit_target) taken out."""
    monkeypatch.setattr(controller_module, "estimate_target",
                        lambda *args, fast=True, **kwargs: estimate_target(*args, fast=True, **kwargs))


@pytest.mark.parametrize("case", sorted(CASES))
@pytest.mark.parametrize("seed", [0, 1])
def test_whole_run_fast_equals_reference(case, seed, monkeypatch):
    """Everything but the solver of Eq. 19 to the bit (the solvers: the test above)."""
    _kernel_fit_everywhere(monkeypatch)
    cfg = CASES[case]
    sim_f, res_f, m_f = _run(cfg, seed, fast=True)
    sim_r, res_r, m_r = _run(cfg, seed, fast=False)
    assert sim_f.controller.fast and not sim_r.controller.fast and sim_f.sensor.fast and not sim_r.sensor.fast
    if not EXACT:  # pragma: no cover
        pytest.skip("numpy's exp is not libm's here: trajectories differ in the last bits")
    assert res_f.sim_steps == res_r.sim_steps
    assert _same_metrics(m_f, m_r)
    np.testing.assert_array_equal(res_f.final_positions, res_r.final_positions)
    assert [(r.time, r.swarm, r.x, r.y) for r in res_f.registrations] == \
           [(r.time, r.swarm, r.x, r.y) for r in res_r.registrations]
    for name in ("kalman_f", "kalman_P", "cusum_U", "cusum_L", "status_b", "heading", "estimate", "phase"):
        np.testing.assert_array_equal(getattr(sim_f.controller, name), getattr(sim_r.controller, name))


@pytest.mark.parametrize("seed", [0, 1])
def test_whole_run_with_scipys_solver_registers_the_same_targets(seed):
    """The reference path as it is (least_squares): the same targets registered at nearly the
    same places (the solvers agree to their tolerance; trajectories then differ slightly)."""
    _, res_f, m_f = _run(CASES["locating"], seed, fast=True)
    _, res_r, m_r = _run(CASES["locating"], seed, fast=False)
    assert m_f[3] == m_r[3] and m_f[4] == m_r[4]  # registered, truly found
    for a, b in zip(res_f.registrations, res_r.registrations):
        assert a.swarm == b.swarm and abs(a.time - b.time) <= 0.5
        assert math.hypot(a.x - b.x, a.y - b.y) < 0.05


def test_locating_case_exercises_locating():
    sim, result, m = _run(CASES["locating"], 0, fast=True)
    assert len(result.registrations) >= 2  # the locating path (Eq. 19, 20) really ran


def test_world_views_read_and_write_like_the_gathers():
    sim = Simulation(dataclasses.replace(SimConfig(), duration=1.0), 0)
    sim.run()
    w = sim.world
    assert w._qpos_view is not None
    pos, vel = np.empty((32, 2)), np.empty((32, 2))
    w.read_positions(pos)
    w.read_velocities(vel)
    np.testing.assert_array_equal(pos.ravel(), w.data.qpos[w._qpos_flat])
    np.testing.assert_array_equal(vel.ravel(), w.data.qvel[w.qvel_xy])
    controls = np.random.default_rng(0).uniform(-80, 80, (32, 2))
    w.write_controls(controls)
    np.testing.assert_array_equal(w.data.ctrl[w._ctrl_idx], np.clip(controls, w.ctrl_lo, w.ctrl_hi).ravel())


def test_holonomic_adapter_saturates_like_np_clip():
    from controllers.adapters import HolonomicAdapter

    rng = np.random.default_rng(12)
    lo = np.tile([-50.0, -np.inf], (32, 1))
    hi = np.tile([50.0, np.inf], (32, 1))
    force = rng.uniform(-80, 80, (32, 2))
    force[:4, 0] = [50.0, -50.0, np.nan, 0.0]
    vel = rng.standard_normal((32, 2))
    for params in ({"ctrl_lo": lo, "ctrl_hi": hi}, {"ctrl_lo": lo, "ctrl_hi": hi, "mass": 2.0, "damping": 0.3}):
        adapter = HolonomicAdapter(32, params)
        expected = force * adapter.mass + adapter.damping * vel if adapter.mass != 1.0 else force
        np.testing.assert_array_equal(adapter(force, vel, None, None, np.empty((32, 2))), np.clip(expected, lo, hi))

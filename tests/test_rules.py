"""Rule-level tests of the project's own (non-paper) algorithm rules, on hand-made inputs.

- ``controllers.locating``: the likelihood-ratio test between one and two targets
  (``two_explain_better``), the two-target fit of Eq. 19 (``lm_solve_pair``) and the choice between
  them (``one_or_two``), on synthetic registers;
- ``controllers.step``: what a re-examined registration becomes (``_j_moved_or_another``: ANOTHER,
  MOVED or UNDECIDED), a target found beside it registered or left unresolved
  (``settle_registration``), and the swarm leaving an unresolved site (``may_locate``);
- ``controllers.search``: the default preset's searching rules (homing in, wall-following legs,
  the covered-ground cut, the release to the whole arena) through ``steer_searching``.

Synthetic registers: positions drawn uniformly in the sensing discs of the targets, values the
model signal g of the default preset (``SimConfig().sensor``: the tapered Gaussian, peak 1, width
0.5, r_s 1, built into ``p.sig`` as ``controllers.state.make_params`` does) plus Gaussian noise of
the Kalman output's steady-state standard deviation at the default PSNR and filters (0.15; raw
readings have 0.30), from fixed numpy Generators.

Each test's docstring names the wrong implementation it catches; where that is cheap, a planted
defect proves it: the module recompiled from its source with one text replacement
(``compile_variant`` of tests/test_oracle.py) must fail the same check.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.optimize import least_squares

import controllers.locating as locating_module
import controllers.search as search_module
import controllers.step as step_module
from controllers.locating import (LM_FTOL, LM_GTOL, LM_MAX_EVALUATIONS, LM_XTOL, MIN_SPREAD_FRACTION,
                                  SPLIT_CRITICAL, fit_target, lm_solve_pair, one_or_two, single_cost,
                                  two_explain_better)
from controllers.search import FOLLOW, LEVY, levy_flight, steer_searching
from controllers.signal_model import PROFILES, TAPERED_GAUSSIAN, signal
from controllers.state import LOCATING, SEARCHING, make_params, new_state
from controllers.step import ANOTHER, MOVED, UNDECIDED, _j_moved_or_another, _principal_axis, control_step
from controllers.swarming import swarm_geometry
from swarmsim.config import SimConfig
from swarmsim.loop.simulation import filter_params
from test_oracle import compile_variant

CFG = SimConfig()
PROFILE = PROFILES[CFG.sensor.profile]
PEAK, WIDTH, RS = CFG.sensor.peak, CFG.sensor.width, CFG.sensor.rs


def _kalman_output_std() -> float:
    """The steady-state standard deviation of a Kalman output f over a constant signal (Eq. 2-3 at
    the default filters): sigma sqrt(K / (2 - K)) with K the steady gain."""
    fp = filter_params(CFG)
    P = fp.R
    for _ in range(500):
        P = P * fp.R / (P + fp.R) + fp.Q
    K = P / (P + fp.R)
    return CFG.sensor.sigma * math.sqrt(K / (2.0 - K))


NOISE = _kalman_output_std()


def params(n_swarms: int = 1, regions=((0.0, 0.0, 10.0, 10.0),), search=None, **locating):
    """The default preset's control parameters for ``n_swarms`` swarms of 8 agents in ``regions``."""
    return make_params(np.repeat(np.arange(n_swarms), 8), np.asarray(regions, dtype=float), CFG.swarm,
                       CFG.search if search is None else search, dataclasses.replace(CFG.locating, **locating),
                       filter_params(CFG), PEAK, WIDTH, RS, PROFILE)


P1 = params()
SIG = P1.sig


def test_the_registers_use_the_default_presets_signal():
    """The synthetic registers below are drawn with the signal the default preset's agents assume."""
    assert CFG.sensor.profile == "tapered-gaussian" and SIG.profile == TAPERED_GAUSSIAN
    assert (SIG.peak, SIG.width, SIG.rs) == (1.0, 0.5, 1.0)
    assert 0.14 < NOISE < 0.16


def register(targets, n, rng, noise=NOISE, centre=None, radius=RS, keep=None):
    """n samples uniform in the discs of ``radius`` about ``targets`` (each sample's disc drawn at
    random), or about ``centre``; only those where ``keep(x)``; values: the sum of the targets'
    model signals plus Gaussian noise."""
    targets = np.asarray(targets, dtype=float).reshape(-1, 2)
    rows = []
    while len(rows) < n:
        c = targets[rng.integers(len(targets))] if centre is None else np.asarray(centre, dtype=float)
        r, a = radius * math.sqrt(rng.uniform()), rng.uniform(0.0, 2.0 * math.pi)
        x = c + [r * math.cos(a), r * math.sin(a)]
        if keep is None or keep(x):
            rows.append(x)
    positions = np.ascontiguousarray(rows)
    values = sum(signal(np.linalg.norm(positions - t, axis=1), PEAK, WIDTH, RS, PROFILE) for t in targets)
    return positions, np.ascontiguousarray(values + rng.normal(0.0, noise, n))


# == the likelihood-ratio test ==================================================================

def check_split_threshold(test):
    """``test(cost1, cost2, n, correlation)`` is m log(cost1 / cost2) > 13.8 with m = max(n /
    correlation, 1): bracketed to 1e-9 relative on both sides of the threshold."""
    for n, correlation in [(100, 10.0), (250, 10.0), (40, 1.0), (5, 10.0), (10, 10.0), (1, 3.0)]:
        m = max(n / correlation, 1.0)
        ratio = math.exp(SPLIT_CRITICAL / m)
        for cost2 in (1.0, 3.7e-4, 12.5):
            assert test(ratio * (1 + 1e-9) * cost2, cost2, n, correlation), (n, correlation, cost2)
            assert not test(ratio * (1 - 1e-9) * cost2, cost2, n, correlation), (n, correlation, cost2)


def test_split_test_is_m_log_rss_ratio_above_13_8_with_m_n_over_correlation():
    """Catches m = n (the correlation ignored: at n 100 it splits at an RSS ratio of 1.15 instead of
    3.97), m = n / correlation without the floor at 1 (a register of 5 samples would need a ratio
    e^27.6 instead of e^13.8), the ratio inverted and another critical value. (Whether exactly
    13.8 splits, > or >=, is left untested: it would hang on the last bit of a log.)"""
    assert SPLIT_CRITICAL == 13.8  # chi-square with 2 degrees of freedom at 0.1%
    check_split_threshold(two_explain_better)


def test_split_test_direction_scale_and_zero_costs():
    """Two never explain better when they fit worse or equally; the verdict depends only on the ratio
    (the noise level cancels); zero costs are clamped, not divided by (a log(0) or 0/0 would give
    NaN or raise, and a perfect two-target fit must still count as better)."""
    assert not two_explain_better(1.0, 2.0, 200, 10.0)
    assert not two_explain_better(3.0, 3.0, 10**6, 1.0)
    for scale in (1e-6, 1.0, 1e6):
        assert two_explain_better(5.0 * scale, 1.0 * scale, 200, 10.0)    # 20 log 5 = 32 > 13.8
        assert not two_explain_better(1.9 * scale, 1.0 * scale, 200, 10.0)  # 20 log 1.9 = 12.8
    assert two_explain_better(1e-3, 0.0, 10, 10.0)
    assert not two_explain_better(0.0, 0.0, 10, 10.0)
    assert not two_explain_better(0.0, 1e-3, 10, 10.0)


@pytest.mark.parametrize("old, new", [
    ("    m = max(n / correlation, 1.0)\n    return m * math.log(max(cost1",
     "    m = max(n, 1.0)\n    return m * math.log(max(cost1"),
    ("    m = max(n / correlation, 1.0)\n    return m * math.log(max(cost1",
     "    m = n / correlation\n    return m * math.log(max(cost1"),
], ids=["correlation-ignored", "no-floor-at-one"])
def test_planted_defect_split_test(old, new):
    variant = compile_variant(locating_module, [(old, new)])
    with pytest.raises(AssertionError):
        check_split_threshold(variant.two_explain_better)


# == the two-target fit of Eq. 19 =================================================================

def pair_residuals(y, positions, values):
    def g(c):
        return signal(np.hypot(c[0] - positions[:, 0], c[1] - positions[:, 1]), PEAK, WIDTH, RS, PROFILE)

    return g(y[:2]) + g(y[2:]) - values


def check_pair_fit_against_minpack(solve):
    """``solve`` (lm_solve_pair's signature) on noisy registers of two targets 0.6 to 1.0 apart,
    from 0.25 off each: the same point as MINPACK's Levenberg-Marquardt (least_squares "lm") from
    the same start, to 1e-4, at no higher cost. The tapered profile is smooth (g and g' continuous
    at r_s), so both solvers go down to the same minimum."""
    rng = np.random.default_rng(21)
    for _ in range(12):
        a = rng.uniform(4.0, 6.0, 2)
        angle = rng.uniform(0.0, 2.0 * math.pi)
        b = a + rng.uniform(0.6, 1.0) * np.array([math.cos(angle), math.sin(angle)])
        positions, values = register([a, b], int(rng.integers(80, 300)), rng)
        start = np.concatenate([a, b]) + rng.normal(0.0, 0.25 / math.sqrt(2), 4)
        ref = least_squares(pair_residuals, start, args=(positions, values), method="lm")
        y, cost, status = solve(start, positions, values, len(values), SIG, LM_FTOL, LM_XTOL, LM_GTOL,
                                LM_MAX_EVALUATIONS)
        assert status > 0, status
        np.testing.assert_allclose(y, ref.x, atol=1e-4)
        assert cost <= ref.cost * (1 + 1e-7)
        assert cost == pytest.approx(0.5 * np.sum(pair_residuals(y, positions, values) ** 2), rel=1e-12)


def test_pair_fit_agrees_with_minpack():
    """Catches a wrong Jacobian (sign, factor 2 of d(d^2)/dy, a column of the other target), a
    Marquardt step solved wrongly (Cholesky), a cost that is not half the residuals' squares and a
    stopping rule that stops far from the minimum."""
    check_pair_fit_against_minpack(lm_solve_pair)


def test_pair_fit_is_exact_on_noise_free_readings():
    """Without noise the minimum is the targets themselves, at zero cost."""
    rng = np.random.default_rng(3)
    positions, values = register([(5.0, 5.0), (6.0, 5.0)], 200, rng, noise=0.0)
    y, cost, status = lm_solve_pair(np.array([5.2, 4.9, 5.8, 5.15]), positions, values, 200, SIG, LM_FTOL, LM_XTOL,
                                    LM_GTOL, LM_MAX_EVALUATIONS)
    assert status > 0 and cost < 1e-12
    np.testing.assert_allclose(y, [5.0, 5.0, 6.0, 5.0], atol=1e-5)


def test_pair_fit_reports_non_finite_and_a_spent_budget():
    positions, values = register([(5.0, 5.0), (6.0, 5.0)], 50, np.random.default_rng(4))
    start = np.array([5.0, 5.0, 6.0, 5.0])
    bad = values.copy()
    bad[7] = np.nan
    assert lm_solve_pair(start, positions, bad, 50, SIG, LM_FTOL, LM_XTOL, LM_GTOL, LM_MAX_EVALUATIONS)[2] == -1
    assert lm_solve_pair(start, positions, values, 50, SIG, 0.0, 0.0, 0.0, 5)[2] == 0  # tolerances never met


def test_planted_defect_pair_fit_jacobian_sign():
    variant = compile_variant(locating_module, [("        j0 = 2.0 * sa * ox\n",
                                                 "        j0 = -2.0 * sa * ox\n")])
    with pytest.raises(AssertionError):
        check_pair_fit_against_minpack(variant.lm_solve_pair)


# == one target or two ==============================================================================

def decide(positions, values, min_separation=0.3, correlation=10.0, single_start=None, fn=one_or_two):
    """What ``settle_registration`` does with a stabilised estimate: the single fit of the register
    (from ``single_start`` if given), the pair started 0.4 r_s either side of it along the
    register's principal axis, and ``one_or_two``. Returns (targets, y (4,), pair start)."""
    n = len(values)
    work = np.empty(10)
    ok, y0, y1, _, _ = fit_target(positions, values, n, SIG, False, 0.0, 0.0, MIN_SPREAD_FRACTION, work)
    assert ok
    if single_start is not None:
        y0, y1 = single_start
    ax, ay = _principal_axis(positions, values, n)
    start = np.array([y0 - 0.4 * RS * ax, y1 - 0.4 * RS * ay, y0 + 0.4 * RS * ax, y1 + 0.4 * RS * ay])
    k, out = fn(positions, values, n, SIG, y0, y1, start, min_separation, correlation, work)
    return k, out, start


def pair_error(out, targets):
    """The larger distance of the two estimates from their targets, in the better pairing."""
    est, t = out.reshape(2, 2), np.asarray(targets, dtype=float)
    return min(np.linalg.norm(est - t, axis=1).max(), np.linalg.norm(est[::-1] - t, axis=1).max())


def test_two_targets_1_apart_are_resolved_as_two_each_within_0_1():
    """A register of 200 samples over two targets 1.0 apart, on 10 seeds: two targets, each estimate
    within 0.1 of one of them (measured at most 0.059 over 20 seeds). At 100 samples the test
    (m = 10 independent errors, RSS ratio 3.97 needed) resolves only 4 of 20 such pairs: it is
    deliberately conservative. Catches a pair fit or test that never prefers two, an
    LRT with its ratio inverted, and two estimates returned in the wrong slots."""
    targets = [(5.0, 5.0), (6.0, 5.0)]
    for seed in range(10):
        positions, values = register(targets, 200, np.random.default_rng(seed))
        k, out, _ = decide(positions, values)
        assert k == 2, seed
        assert pair_error(out, targets) < 0.1, (seed, out)


def check_one_target_kept(fn=one_or_two):
    """One target, 100 to 400 samples, at the Kalman outputs' noise and at the raw readings', 10
    seeds each: always one target, estimated within 0.1 and 0.2 (measured at most 0.051 and 0.097)."""
    for n in (100, 200, 400):
        for noise, tolerance in ((NOISE, 0.1), (CFG.sensor.sigma, 0.2)):
            for seed in range(10):
                positions, values = register([(5.0, 5.0)], n, np.random.default_rng(100 * n + seed), noise=noise)
                k, out, _ = decide(positions, values, fn=fn)
                assert k == 1, (n, noise, seed, out)
                assert np.hypot(out[0] - 5.0, out[1] - 5.0) < tolerance, (n, noise, seed, out)
                assert out[2] == out[3] == 0.0


def test_one_target_is_kept_as_one():
    """Catches choosing two whenever the pair fit converges (no test, or a test that always passes):
    on a single target the pair fit often puts its second member at the edge of the register,
    0.3 to 2 away, where it lowers the cost a little (planted below); and a lost single estimate
    (out[:2] not the target's)."""
    check_one_target_kept()


def test_planted_defect_two_whenever_the_pair_fit_converges():
    variant = compile_variant(locating_module, [
        ("    if status <= 0 or not two_explain_better(cost1, cost2, n, correlation):\n",
         "    if status <= 0:\n")],
        {"fit_target": fit_target, "lm_solve_pair": lm_solve_pair, "single_cost": single_cost})
    with pytest.raises(AssertionError):
        check_one_target_kept(variant.one_or_two)


def check_min_separation(fn=one_or_two):
    """Two targets 1.0 apart (a register the test resolves): with ``min_separation`` just below the
    pair fit's own separation d the pair is returned as fitted, just above d (and at 1.5) one target,
    the single fit."""
    positions, values = register([(5.0, 5.0), (6.0, 5.0)], 200, np.random.default_rng(0))
    _, _, start = decide(positions, values)
    y2, _, status = lm_solve_pair(start, positions, values, 200, SIG, LM_FTOL, LM_XTOL, LM_GTOL, LM_MAX_EVALUATIONS)
    assert status > 0
    d = math.hypot(y2[0] - y2[2], y2[1] - y2[3])
    assert 0.9 < d < 1.1
    k, out, _ = decide(positions, values, min_separation=d * (1 - 1e-6), fn=fn)
    assert k == 2
    np.testing.assert_array_equal(out, y2)
    work = np.empty(10)
    _, s0, s1, _, _ = fit_target(positions, values, 200, SIG, False, 0.0, 0.0, MIN_SPREAD_FRACTION, work)
    _, a0, a1, _, _ = fit_target(positions, values, 200, SIG, True, s0, s1, MIN_SPREAD_FRACTION, work)  # its refit
    for min_separation in (d * (1 + 1e-6), 1.5):
        k, out, _ = decide(positions, values, min_separation=min_separation, fn=fn)
        assert k == 1, min_separation
        np.testing.assert_array_equal(out, [a0, a1, 0.0, 0.0])


def test_min_separation_is_honoured_at_the_pair_fits_own_separation():
    """Catches the separation check dropped (planted below) or reversed, or measured between the
    wrong coordinates (e.g. the start's, 0.8 apart); a pair returned other than as fitted; and a
    rejected pair that leaves anything but the single fit."""
    check_min_separation()


def test_planted_defect_min_separation_ignored():
    variant = compile_variant(locating_module, [
        ("    if math.hypot(y2[0] - y2[2], y2[1] - y2[3]) < min_separation:\n        return 1, out\n", "")],
        {"fit_target": fit_target, "lm_solve_pair": lm_solve_pair, "single_cost": single_cost,
         "two_explain_better": two_explain_better})
    with pytest.raises(AssertionError):
        check_min_separation(variant.one_or_two)


def test_one_or_two_tests_the_refitted_single_against_the_pair_with_n_over_correlation():
    """The split decision is exactly two_explain_better(cost of the single fit refitted from
    y_single, cost of the pair fit, n, correlation): with ``correlation`` set so that m log(RSS1 /
    RSS2) lies 1e-6 either side of 13.8, the answer flips there. y_single is passed 0.2 off the
    fit, so a cost taken at y_single itself (not refitted) passes the test far from the threshold;
    also catches a fixed or ignored correlation and n miscounted."""
    positions, values = register([(5.0, 5.0), (6.0, 5.0)], 200, np.random.default_rng(5))
    n, work = 200, np.empty(10)
    _, f0, f1, _, _ = fit_target(positions, values, n, SIG, False, 0.0, 0.0, MIN_SPREAD_FRACTION, work)
    y_single = (f0 + 0.2, f1 - 0.1)
    _, a0, a1, _, _ = fit_target(positions, values, n, SIG, True, y_single[0], y_single[1], MIN_SPREAD_FRACTION,
                                  work)
    cost1 = single_cost(a0, a1, positions, values, n, SIG)
    assert single_cost(y_single[0], y_single[1], positions, values, n, SIG) > 1.1 * cost1
    _, _, start = decide(positions, values, single_start=y_single)
    _, cost2, status = lm_solve_pair(start, positions, values, n, SIG, LM_FTOL, LM_XTOL, LM_GTOL, LM_MAX_EVALUATIONS)
    assert status > 0
    statistic = math.log(cost1 / cost2)
    exact = n * statistic / SPLIT_CRITICAL  # the correlation at which m log(RSS1 / RSS2) = 13.8
    assert 2.0 < exact < 100.0
    assert decide(positions, values, correlation=exact * (1 - 1e-6), single_start=y_single)[0] == 2
    assert decide(positions, values, correlation=exact * (1 + 1e-6), single_start=y_single)[0] == 1


def check_floor_of_8(fn=one_or_two):
    """Seven nearly noise-free samples over two targets 1.0 apart, correlation 1 (m = 7), on 10
    seeds: one target always, though on most the pair fit converges to two targets that every other
    rule accepts (the test, min_separation, each within r_s of a sample); with the 8th sample two
    on most (measured 9 of 10; a pair is poorly determined by 8 samples)."""
    targets = [(5.0, 5.0), (6.0, 5.0)]
    accepted_at_7 = split_at_8 = 0
    for seed in range(10):
        positions, values = register(targets, 8, np.random.default_rng(seed), noise=0.01)
        p7, v7 = positions[:7], values[:7]
        k7, _, start = decide(p7, v7, correlation=1.0, fn=fn)
        assert k7 == 1, seed
        _, a0, a1, _, _ = fit_target(p7, v7, 7, SIG, False, 0.0, 0.0, MIN_SPREAD_FRACTION, np.empty(10))
        y2, cost2, status = lm_solve_pair(start, p7, v7, 7, SIG, LM_FTOL, LM_XTOL, LM_GTOL, LM_MAX_EVALUATIONS)
        near = max(np.min(np.linalg.norm(p7 - y2[2 * t:2 * t + 2], axis=1)) for t in range(2))
        accepted_at_7 += bool(status > 0 and two_explain_better(single_cost(a0, a1, p7, v7, 7, SIG), cost2, 7, 1.0)
                              and math.hypot(y2[0] - y2[2], y2[1] - y2[3]) >= 0.3 and near < RS)
        split_at_8 += decide(positions, values, correlation=1.0, fn=fn)[0] == 2
    assert accepted_at_7 >= 6 and split_at_8 >= 7, (accepted_at_7, split_at_8)  # measured 8 and 9


def test_fewer_than_8_samples_are_never_split():
    """Catches the floor of 8 samples dropped or lowered (planted below: 7), or raised past 8."""
    check_floor_of_8()


def test_planted_defect_floor_lowered_to_7():
    variant = compile_variant(locating_module, [("    if n < 8:\n        return 1, out\n",
                                                 "    if n < 7:\n        return 1, out\n")],
                              {"fit_target": fit_target, "lm_solve_pair": lm_solve_pair, "single_cost": single_cost,
                               "two_explain_better": two_explain_better})
    with pytest.raises(AssertionError):
        check_floor_of_8(variant.one_or_two)


# == a re-examined registration: moved, another, or undecided ====================================

def refine_state(p, positions, values, registered):
    """Swarm 0 of ``p`` located with ``positions``/``values`` as its register, re-examining
    registration 0 of ``registered``."""
    st = new_state(p)
    n = len(values)
    st.reg_pos[0, :n], st.reg_val[0, :n], st.reg_size[0] = positions, values, n
    registered = np.asarray(registered, dtype=float).reshape(-1, 2)
    st.registered[:len(registered)] = registered
    st.n_registered[0] = len(registered)
    st.suspended[0] = 0
    return st


def verdicts(targets, registered, estimate, p=P1, fn=_j_moved_or_another, seeds=range(10), **register_args):
    """(verdict, z0, z1) of each seed's register over ``targets`` (200 samples), j = registered[0]."""
    out = []
    for seed in seeds:
        positions, values = register(targets, 200, np.random.default_rng(seed), **register_args)
        out.append(fn(0, estimate[0], estimate[1], 0, p, refine_state(p, positions, values, registered)))
    return out


def test_a_registration_0_8_off_its_target_moves_onto_it():
    """One target at (5, 5) registered 0.8 off at (5.8, 5): the register (j left out of Eq. 20, so
    it holds the target's own signal) is explained by one target far better than by j plus another
    (evidence route: 0.8 > duplicate_radius 0.5): MOVED to within 0.1 of the target (measured at
    most 0.036 over 20 seeds), from the swarm's estimate or from j. Catches the evidence's sign or
    ratio inverted, and the moved position taken as the estimate unrefitted (the estimate is passed
    0.3 off)."""
    assert P1.duplicate_radius == 0.5 and P1.refine_radius == 1.5
    for verdict, z0, z1 in verdicts([(5.0, 5.0)], [(5.8, 5.0)], (5.3, 5.0)):
        assert verdict == MOVED
        assert math.hypot(z0 - 5.0, z1 - 5.0) < 0.1, (z0, z1)


def check_another_beside(fn=_j_moved_or_another):
    """j registered on target A (5, 5), another target B 1.2 away, the register over both discs:
    ANOTHER, z within 0.15 of B (measured at most 0.082 over 20 seeds)."""
    for verdict, z0, z1 in verdicts([(5.0, 5.0), (6.2, 5.0)], [(5.0, 5.0)], (6.1, 5.0), fn=fn,
                                    centre=(5.6, 5.0), radius=1.6):
        assert verdict == ANOTHER
        assert math.hypot(z0 - 6.2, z1 - 5.0) < 0.15, (z0, z1)


def test_a_second_target_beside_a_registration_is_another():
    """Catches z fitted to the register without j's model subtracted (planted below: then one
    target fits as well and nothing is registered, or j moves onto B and A is lost), and z not
    returned as the beside fit."""
    check_another_beside()


def test_planted_defect_beside_without_js_model():
    variant = compile_variant(step_module, [("        beside[k] = vals[k] - g_sq(ox * ox + oy * oy, p.sig)\n",
                                             "        beside[k] = vals[k]\n")], fresh=("_j_moved_or_another",))
    with pytest.raises(AssertionError):
        check_another_beside(variant._j_moved_or_another)


def test_a_register_that_holds_none_of_js_disc_is_undecided_or_moved_by_the_duplicate_radius():
    """The register lies wholly 1.0 or more from j (x < j_x - 1, the far side of the target at
    (5, 5)), so j's model is 0 at every sample: one target and j-plus-another fit equally (evidence
    0). Then only the duplicate radius decides: j 0.6 off (beyond 0.5) stays, UNDECIDED; j 0.4
    off moves (MOVED). Catches moving j on no evidence (it could be another target) and a
    duplicate radius ignored or compared the wrong way."""
    for j_x, expected in [(5.6, UNDECIDED), (5.4, MOVED)]:
        for verdict, z0, z1 in verdicts([(5.0, 5.0)], [(j_x, 5.0)], (5.0, 5.0), noise=0.05,
                                        keep=lambda x, j_x=j_x: x[0] < j_x - RS):
            assert verdict == expected, (j_x, z0, z1)


def test_an_estimate_refine_radius_or_more_from_j_is_another():
    """A register over a target 2.0 from j (its consensus formed within refine_radius + r_s = 2.5 of
    j, so j was re-examined) holds none of j's signal: ANOTHER by distance alone (1.5 <= 2.0); with
    refine_radius 3 the same register is UNDECIDED. Catches the distance rule dropped, or taken
    from refine_radius + r_s (the re-examination's reach) instead of refine_radius."""
    for verdict, z0, z1 in verdicts([(7.0, 5.0)], [(5.0, 5.0)], (7.0, 5.0)):
        assert verdict == ANOTHER and math.hypot(z0 - 7.0, z1 - 5.0) < 0.1
    wide = P1._replace(refine_radius=3.0)
    assert all(v[0] == UNDECIDED for v in verdicts([(7.0, 5.0)], [(5.0, 5.0)], (7.0, 5.0), p=wide))


def check_no_move_onto_another(fn=_j_moved_or_another):
    """The case of test_a_registration_0_8_off_its_target_moves_onto_it, with another registration
    0.1 from the target: j would become its copy, so UNDECIDED."""
    assert all(v[0] == UNDECIDED for v in verdicts([(5.0, 5.0)], [(5.8, 5.0), (5.1, 5.0)], (5.0, 5.0), fn=fn))


def test_no_registration_moves_onto_another():
    """Catches the check of other registrations dropped (planted below) or made against j itself."""
    check_no_move_onto_another()


def test_planted_defect_move_onto_another_registration():
    variant = compile_variant(step_module, [
        (("        if _near_another(y0, y1, j, p.duplicate_radius, st):\n"
          "            return UNDECIDED, y0, y1  # j would become a copy of another registration\n"), "")],
        fresh=("_j_moved_or_another",))
    with pytest.raises(AssertionError):
        check_no_move_onto_another(variant._j_moved_or_another)


# == a target beside a re-examined registration, and an unresolved pair =========================

def settled(targets, registered, estimate, p=P1, fn=None, seeds=range(5)):
    """``settle_registration`` of swarm 0 (centre (4, 4), radius 0.7) after re-examining registration
    0 of ``registered`` on a register of 200 samples over ``targets``: per seed (registrations
    (n, 2), made, the unresolved site)."""
    fn = step_module.settle_registration if fn is None else fn
    out = []
    for seed in seeds:
        positions, values = register(targets, 200, np.random.default_rng(seed))
        st = refine_state(p, positions, values, registered)
        st.centre[0], st.radius[0] = (4.0, 4.0), 0.7
        made = fn(0, 1.0, estimate[0], estimate[1], p, st)
        out.append((st.registered[:st.n_registered[0]].copy(), made, st.unresolved_site[0].copy()))
    return out


def check_beside_registered(fn=None):
    """j registered on target A (5, 5), target B 0.4 away: the re-examination finds B beside j
    (ANOTHER) and registers it, 0.4 from j being beyond beside_radius (0.3) though within
    duplicate_radius (0.5); nothing is left unresolved."""
    assert P1.beside_radius == 0.3 and P1.duplicate_radius == 0.5
    for registered, made, site in settled([(5.0, 5.0), (5.4, 5.0)], [(5.0, 5.0)], (5.4, 5.0), fn=fn):
        assert made == 1 and len(registered) == 2, registered
        assert math.hypot(*(registered[1] - (5.4, 5.0))) < 0.1, registered
        assert np.isnan(site).all()


def test_a_target_0_4_beside_a_registration_is_registered():
    """Catches the other target held to duplicate_radius (planted below: then B, 0.4 from j, is never
    registered, and the swarm re-examines the pair for the rest of the run)."""
    check_beside_registered()


def test_planted_defect_beside_held_to_the_duplicate_radius():
    variant = compile_variant(step_module, [
        ("        made = register_estimate(s, t, out[2], out[3], p.beside_radius, p, st)\n",
         "        made = register_estimate(s, t, out[2], out[3], p.duplicate_radius, p, st)\n")],
        fresh=("settle_registration",))
    with pytest.raises(AssertionError):
        check_beside_registered(variant.settle_registration)


def test_an_unresolved_pair_marks_the_site_only_with_leave_unresolved():
    """Targets 0.2 apart (below the 0.3 the one-or-two test resolves), j on A: B is found beside j but
    too close to register, j stays: nothing registered, the swarm's centre (4, 4) marked as its
    unresolved site; with leave_unresolved off, no site; B 0.4 away is registered and marks none.
    Catches the site set on another outcome (a registration made) or left unset."""
    for registered, made, site in settled([(5.0, 5.0), (5.2, 5.0)], [(5.0, 5.0)], (5.2, 5.0)):
        assert made == 0 and len(registered) == 1 and tuple(registered[0]) == (5.0, 5.0)
        assert tuple(site) == (4.0, 4.0)
    stay = P1._replace(leave_unresolved=False)
    for registered, made, site in settled([(5.0, 5.0), (5.2, 5.0)], [(5.0, 5.0)], (5.2, 5.0), p=stay):
        assert made == 0 and np.isnan(site).all()
    for registered, made, site in settled([(5.0, 5.0), (5.4, 5.0)], [(5.0, 5.0)], (5.4, 5.0)):
        assert made == 1 and np.isnan(site).all()


def check_leaving_the_site(fn=None):
    """A searching swarm of radius 0.7 whose unresolved site is (5, 5): it may not locate while its
    centre lies within r_s + 0.7 = 1.7 of the site (1.0 and 1.6 away), and the site is kept; at
    1.8 away it may, and the site is forgotten, so back at 1.0 it may too."""
    fn = step_module.may_locate if fn is None else fn
    st = new_state(P1)
    st.radius[0] = 0.7
    st.unresolved_site[0] = (5.0, 5.0)
    for away, allowed in [(1.0, False), (1.6, False), (1.8, True), (1.0, True)]:
        st.centre[0] = (5.0 + away, 5.0)
        assert fn(0, P1, st) == allowed, (away, st.unresolved_site[0])
        assert np.isnan(st.unresolved_site[0]).all() == allowed, (away, st.unresolved_site[0])


def test_a_swarm_locates_again_only_once_it_has_left_an_unresolved_site():
    """Catches the distance taken as r_s alone (planted below: at 1.6 the swarm's outer agents still
    read the pair), and the site never forgotten."""
    check_leaving_the_site()


def test_planted_defect_site_left_at_r_s():
    variant = compile_variant(step_module, [("    if away > p.sig.rs + st.radius[s]:\n", "    if away > p.sig.rs:\n")],
                              fresh=("may_locate",))
    with pytest.raises(AssertionError):
        check_leaving_the_site(variant.may_locate)


def test_the_control_step_holds_the_consensus_at_an_unresolved_site():
    """Swarm 0's eight agents all at b = 1 (CUSUM far above its threshold, readings of 1): it starts
    locating, unless its unresolved site is its own centre. Catches may_locate not wired into the
    consensus switch."""
    for site, expected in [(None, LOCATING), ((5.0, 5.0), SEARCHING)]:
        st = new_state(P1)._replace(rand=np.random.default_rng(0).random(64))
        positions = np.asarray((5.0, 5.0)) + OFFSETS
        st.cusum_U[:] = 100.0 * P1.U_bar
        st.status_b[:] = 1
        st.heading[0] = (1.0, 0.0)
        st.next_turn[0] = 100.0
        if site is not None:
            st.unresolved_site[0] = site
        control_step(1.0, positions, np.zeros((8, 2)), np.ones(8), np.ones(8, dtype=bool), P1, st, np.zeros((8, 2)))
        assert st.phase[0] == expected, (site, st.count[0], st.consensus_count[0])


# == the searching rules of the default preset =====================================================

#: Eight agents 0.5 apart around their centre (a 3 x 3 grid less its middle).
OFFSETS = np.array([[-0.5, -0.5], [0.0, -0.5], [0.5, -0.5], [-0.5, 0.0], [0.5, 0.0], [-0.5, 0.5], [0.0, 0.5],
                    [0.5, 0.5]])
REGIONS_2 = ((0.0, 0.0, 10.0, 20.0), (10.0, 0.0, 20.0, 20.0))


def search_state(p, centres, headings, next_turn=100.0, seed=0):
    """Searching swarms of 8 agents at ``centres`` flying along ``headings``, flight ends at
    ``next_turn``; their centre, radius and count from swarm_geometry, as the control step does."""
    st = new_state(p)._replace(rand=np.random.default_rng(seed).random(64))
    positions = np.concatenate([np.asarray(c, dtype=float) + OFFSETS for c in centres])
    st.heading[:] = np.asarray(headings, dtype=float)
    st.next_turn[:] = next_turn
    return st, positions


def steer(t, positions, p, st, velocities=None, fn=steer_searching):
    swarm_geometry(positions, p.starts, st.working, st.status_b, st.centre, st.radius, st.count)
    fn(t, positions, np.zeros_like(positions) if velocities is None else velocities, p, st)


def test_the_default_preset_has_the_rules_on():
    s = CFG.search
    assert s.home_in and s.home_pull == 1.0 and s.wall_follow and s.coverage and s.wall_clearance == 0.2
    assert s.covered_cut == 1.0 and s.release_fraction == 0.9 and s.coverage_cell == 1.0
    assert s.wall_leg_weight == 4.0 and s.wall_leg_agents == 8
    assert P1.speed == 2.0 and P1.wall_repulsion > 0.0


def check_homing(fn=steer_searching):
    """A searching swarm at (5, 5) flying west whose flight has just ended, one agent (at (5.5, 5.5))
    at b = 1: it heads for that agent, (1, 1)/sqrt(2), makes no Lévy turn (no random number used,
    the flight time kept) and the target potential pulls it there (C_c = home_pull, estimate the
    sensing agents' mean). A step later, none sensing: the pull is off (C_c 0, estimate NaN) and the
    due Lévy turn is made."""
    st, positions = search_state(P1, [(5.0, 5.0)], [(-1.0, 0.0)], next_turn=10.0)
    st.status_b[7] = 1
    steer(10.0, positions, P1, st, fn=fn)
    np.testing.assert_allclose(st.heading[0], [math.sqrt(0.5), math.sqrt(0.5)], atol=1e-12)
    assert st.rand_pos[0] == 0 and st.next_turn[0] == 10.0 and st.mode[0] == LEVY
    assert st.C_c[0] == P1.home_pull
    np.testing.assert_array_equal(st.estimate[0], [5.5, 5.5])
    st.status_b[7] = 0
    steer(10.05, positions, P1, st, fn=fn)
    assert st.C_c[0] == 0.0 and np.isnan(st.estimate[0]).all()
    assert st.rand_pos[0] == 3 and st.next_turn[0] > 10.05


#: What steer_searching calls besides levy_turn (a variant compiles only what it replaces).
SEARCH_CALLEES = ("_follow", "_end_follow", "_home_in", "_release_region", "_extreme", "_take")


def search_variant(old, new):
    """``steer_searching`` recompiled with one text replacement; the functions it calls are the
    original compiled ones (compiling only the one function keeps the variant cheap)."""
    callees = {name: getattr(search_module, name) for name in ("levy_turn", *SEARCH_CALLEES)}
    return compile_variant(search_module, [(old, new)], callees).steer_searching


def test_a_swarm_with_agents_at_b_1_homes_in_without_a_levy_turn():
    """Catches heading for the swarm's centre or all agents instead of its sensing ones, heading away
    from them, a Lévy turn made while homing (planted below), the pull left on after the agents
    stop sensing, and the pull's strength or point wrong."""
    check_homing()


def test_planted_defect_levy_turn_while_homing():
    variant = search_variant("        if not homing and t >= st.next_turn[s]:\n", "        if t >= st.next_turn[s]:\n")
    with pytest.raises(AssertionError):
        check_homing(variant)


def test_sensing_agents_at_the_centre_are_not_homed_on():
    """Agents at b = 1 whose mean is the swarm's centre (within 0.1 r_s) give no direction: the swarm
    flies on and its due Lévy turn is made (a division by the zero distance would give NaN)."""
    st, positions = search_state(P1, [(5.0, 5.0)], [(-1.0, 0.0)], next_turn=10.0)
    st.status_b[3] = st.status_b[4] = 1  # (4.5, 5) and (5.5, 5): their mean is the centre
    steer(10.0, positions, P1, st)
    assert st.rand_pos[0] == 3 and np.isfinite(st.heading[0]).all()
    assert st.next_turn[0] == 10.0 + levy_flight(st.rand[1], P1.mu, P1.min_flight)


SOUTH = (5.0, 0.65)  # the lowest agents 0.15 from the south wall: within the clearance 0.2


def test_a_swarm_reaching_a_wall_with_an_uncovered_band_follows_it():
    """A swarm flying south reaches the south wall (its lowest agent 0.15 away, inside the 0.2
    clearance); its agents cover band cells 4 and 5; both ways are uncovered (2 cells of the 3
    ahead each), so it follows the wall east (+1 on a tie): FOLLOW along side 1 with heading
    (1, h)/sqrt(1 + h^2), h = follow_gain (0.2 - 0.15) = 0.1 away from the wall; arriving at
    cruise speed toward it, h = min(0.1 + 1, 1) = 1. With cell 6 covered too it follows west.
    Catches turning back regardless, following the more covered way, the PD law's sign, its
    missing velocity term, or the wall's normal and tangent swapped."""
    for velocity, h in [(0.0, 0.1), (-P1.speed, 1.0)]:
        st, positions = search_state(P1, [SOUTH], [(0.0, -1.0)])
        velocities = np.tile([0.0, velocity], (8, 1))
        steer(10.0, positions, P1, st, velocities=velocities)
        assert st.mode[0] == FOLLOW and st.follow_side[0] == 1 and st.follow_sign[0] == 1.0
        np.testing.assert_allclose(st.heading[0], np.array([1.0, h]) / math.sqrt(1 + h * h), atol=1e-12)
        assert st.rand_pos[0] == 0
    st, positions = search_state(P1, [SOUTH], [(0.0, -1.0)])
    st.coverage[0, 6, 0] = True
    steer(10.0, positions, P1, st)
    assert st.mode[0] == FOLLOW and st.follow_sign[0] == -1.0
    np.testing.assert_allclose(st.heading[0], np.array([-1.0, 0.1]) / math.sqrt(1.01), atol=1e-12)


def test_a_swarm_reaching_a_wall_whose_band_is_covered_turns_back():
    """The band's three cells ahead both ways covered: the heading's wall component is reflected
    (the paper's turn back), no leg. Catches following a covered wall (endless laps along it)."""
    st, positions = search_state(P1, [SOUTH], [(0.6, -0.8)])
    st.coverage[0, 2:8, 0] = True
    steer(10.0, positions, P1, st)
    assert st.mode[0] == LEVY
    np.testing.assert_array_equal(st.heading[0], [0.6, 0.8])


def _following(centre, sign=1.0):
    st, positions = search_state(P1, [centre], [(sign, 0.0)])
    st.mode[0], st.follow_side[0], st.follow_sign[0] = FOLLOW, 1, sign
    return st, positions


def check_leg_end(st, positions, t=10.0):
    """The leg ended: LEVY, heading the inward normal (0, 1) turned by (u - 1/2) 120 degrees of the
    next random number u, a new flight of the one after it."""
    u = st.rand[st.rand_pos[0]:st.rand_pos[0] + 2].copy()
    steer(t, positions, P1, st)
    angle = (u[0] - 0.5) * (2.0 * math.pi / 3.0)
    assert st.mode[0] == LEVY and st.rand_pos[0] == 2
    np.testing.assert_allclose(st.heading[0], [-math.sin(angle), math.cos(angle)], atol=1e-12)
    assert st.heading[0, 1] >= 0.5  # within 60 degrees of the inward normal
    assert st.next_turn[0] == t + levy_flight(u[1], P1.mu, P1.min_flight)


def test_a_wall_following_leg_ends_where_the_band_ahead_is_covered():
    """Following the south wall east, the next three band cells (6, 7, 8; 5 is the swarm's own)
    covered: the leg ends. With only cells 7, 8 covered it goes on. Catches a leg that never ends,
    one that ends at the first covered cell, and a leave-the-wall heading outside +-60 degrees of
    the inward normal."""
    st, positions = _following(SOUTH)
    st.coverage[0, 7:9, 0] = True
    steer(10.0, positions, P1, st)
    assert st.mode[0] == FOLLOW and st.heading[0, 0] > 0.99
    st, positions = _following(SOUTH)
    st.coverage[0, 6:9, 0] = True
    check_leg_end(st, positions)


def test_a_wall_following_leg_rounds_a_corner_onto_an_uncovered_wall():
    """Following the south wall east into the south-east corner (leading agent 0.15 from the east
    wall): the east wall's band north of the corner is uncovered, so the leg goes on along it, north
    (side 2, sign +1, heading (-0.1, 1)/sqrt(1.01): the PD law now keeps the easternmost agent at
    the clearance). With that band covered the leg ends instead, leaving the south wall."""
    corner = (9.35, 0.65)
    st, positions = _following(corner)
    steer(10.0, positions, P1, st)
    assert st.mode[0] == FOLLOW and st.follow_side[0] == 2 and st.follow_sign[0] == 1.0
    np.testing.assert_allclose(st.heading[0], np.array([-0.1, 1.0]) / math.sqrt(1.01), atol=1e-12)
    st, positions = _following(corner)
    st.coverage[0, 9, :] = True
    check_leg_end(st, positions)


def check_covered_cut(fn=steer_searching):
    """A swarm at (5, 5) flying east on a long flight (ends at 100), the cell ahead of its centre
    ((6, 5), one cell along the heading) covered from t = 10: no turn before 11, the turn at 11
    (covered_cut 1). When the cell ahead is uncovered for one step (t 10.5) the clock restarts (at
    10.75): no cut at 11, the cut at 11.75."""
    st, positions = search_state(P1, [(5.0, 5.0)], [(1.0, 0.0)])
    st.coverage[0, 6, 5] = True
    for t in (10.0, 10.5, 10.75):
        steer(t, positions, P1, st, fn=fn)
        assert st.rand_pos[0] == 0 and st.next_turn[0] == 100.0 and st.covered_since[0] == 10.0, t
    steer(11.0, positions, P1, st, fn=fn)
    assert st.rand_pos[0] == 3 and 11.0 < st.next_turn[0] < 100.0 and np.isnan(st.covered_since[0])

    st, positions = search_state(P1, [(5.0, 5.0)], [(1.0, 0.0)])
    st.coverage[0, 6, 5] = True
    steer(10.0, positions, P1, st, fn=fn)
    st.coverage[0, 6, 5] = False
    steer(10.5, positions, P1, st, fn=fn)
    assert np.isnan(st.covered_since[0])
    st.coverage[0, 6, 5] = True
    for t in (10.75, 11.0, 11.5):
        steer(t, positions, P1, st, fn=fn)
        assert st.rand_pos[0] == 0 and st.covered_since[0] == 10.75, t
    steer(11.75, positions, P1, st, fn=fn)
    assert st.rand_pos[0] == 3 and np.isnan(st.covered_since[0])


def test_a_flight_over_covered_ground_for_covered_cut_ends_early():
    """Catches never cutting, cutting at once, cutting after a flight's covered steps added up
    across uncovered ones (the clock not restarted: planted below), and a clock left running
    after the turn."""
    assert P1.covered_cut == 1.0
    check_covered_cut()


def test_planted_defect_covered_clock_not_restarted():
    variant = search_variant("            else:\n                st.covered_since[s] = math.nan\n", "")
    with pytest.raises(AssertionError):
        check_covered_cut(variant)


def _release_case(p, already: int):
    """Two swarms in the halves of a 20 x 20 arena (200 cells each); swarm 0 at (5, 10), whose
    agents cover 4 new cells of its region, with ``already`` other cells of its region covered."""
    st, positions = search_state(p, [(5.0, 10.0), (15.0, 10.0)], [(1.0, 0.0), (1.0, 0.0)])
    own = np.zeros_like(st.coverage[0])
    own[4:6, 9:11] = True
    free = np.argwhere(p.region_cells[0] & ~own)[:already]
    st.coverage[0][tuple(free.T)] = True
    st.region_covered[0] = already
    return st, positions


def check_release(fn=steer_searching):
    """179 of 200 region cells covered: swarm 0 keeps its region; 180 (0.9): it is released, to the
    whole arena, every side then a wall; swarm 1 is left as it was."""
    p = params(2, REGIONS_2)
    assert p.release_fraction == 0.9 and p.region_cell_count.tolist() == [200, 200]
    st, positions = _release_case(p, 175)
    steer(10.0, positions, p, st, fn=fn)
    assert st.region_covered[0] == 179 and not st.released[0]
    np.testing.assert_array_equal(st.region[0], REGIONS_2[0])
    st, positions = _release_case(p, 176)
    steer(10.0, positions, p, st, fn=fn)
    assert st.region_covered[0] == 180 and st.released[0]
    np.testing.assert_array_equal(st.region[0], [0.0, 0.0, 20.0, 20.0])
    assert st.wall_side[0].all()
    assert not st.released[1]
    np.testing.assert_array_equal(st.region[1], REGIONS_2[1])
    np.testing.assert_array_equal(st.wall_side[1], [False, True, True, True])


def test_a_swarm_whose_region_is_covered_to_release_fraction_is_released():
    """Catches a release never made, made below the fraction or only above it (> for >=, planted
    below), counted against the arena's cells, or releasing the other swarms too."""
    check_release()


def test_planted_defect_release_only_above_the_fraction():
    variant = search_variant("st.region_covered[s] >= p.release_fraction * p.region_cell_count[s]",
                             "st.region_covered[s] > p.release_fraction * p.region_cell_count[s]")
    with pytest.raises(AssertionError):
        check_release(variant)


def test_a_released_swarm_crosses_its_old_border():
    """At 0.3 from its region's border with the neighbour, flying toward it: a swarm still in its
    region turns back (region_margin 0.5); released, it flies on into the other half. Catches a
    release that changes the flag but not the region the turn-back rule reads."""
    p = params(2, REGIONS_2)
    for released in (False, True):
        st, positions = _release_case(p, 176 if released else 0)
        steer(10.0, positions, p, st)
        assert st.released[0] == released
        positions[:8] += [4.7, 0.0]  # centre (9.7, 10)
        steer(10.05, positions, p, st)
        np.testing.assert_array_equal(st.heading[0], [1.0, 0.0] if released else [-1.0, 0.0])


def check_wall_band_weight(fn=steer_searching):
    """A swarm of 8 at (5, 2.5) whose flight has ended (u = 0.5: a flight of 4, 8 long at speed 2),
    its map covered but for the south wall's band west of x = 5 (5 cells) and the column x = 5
    north of y = 4 (6 cells); the turn's fan starts at -pi (u = 0), so one candidate flies due
    north and one due south. A flight south reaches the wall after 2.5 and would follow the band
    for the 5 cells left: weighted 1 it scores 5 against the north's 6 and the swarm turns north;
    weighted 4 it scores 20 and the swarm turns south; weighted 4 for swarms of 32 or more, this
    swarm of 8 weighs it 4 x 8 / 32 = 1 and turns north; for swarms of 16, 2 (10 > 6): south."""
    for weight, agents, heading in ((1.0, 8, (0.0, 1.0)), (4.0, 8, (0.0, -1.0)), (4.0, 32, (0.0, 1.0)),
                                    (4.0, 16, (0.0, -1.0))):
        p = params(search=dataclasses.replace(CFG.search, wall_leg_weight=weight, wall_leg_agents=agents))
        st, positions = search_state(p, [(5.0, 2.5)], [(1.0, 0.0)], next_turn=10.0)
        st.rand[:3] = [0.3, 0.5, 0.0]
        st.coverage[0] = True
        st.coverage[0, 0:5, 0] = False
        st.coverage[0, 5, 4:] = False
        steer(10.0, positions, p, st, fn=fn)
        assert st.next_turn[0] == 14.0 and st.mode[0] == LEVY
        np.testing.assert_allclose(st.heading[0], heading, atol=1e-12, err_msg=f"weight {weight}, agents {agents}")


def test_a_levy_turn_weighs_the_wall_band_it_would_follow():
    """Catches the weight ignored or not scaled down for a smaller swarm (both planted below),
    applied to the open ray instead of the band, or the band's cells not counted at all."""
    check_wall_band_weight()


@pytest.mark.parametrize("old, new", [
    ("                score += weight * wall_leg_uncovered(", "                score += wall_leg_uncovered("),
    ("        weight = max(1.0, p.wall_leg_weight * min(1.0, (p.starts[s + 1] - p.starts[s]) / p.wall_leg_agents))\n",
     "        weight = p.wall_leg_weight\n")], ids=["weight-ignored", "not-scaled-by-swarm-size"])
def test_planted_defect_wall_band_weight(old, new):
    # not search_variant: the defect lies in levy_turn itself, so the variant's own levy_turn must run
    variant = compile_variant(search_module, [(old, new)], {name: getattr(search_module, name) for name in SEARCH_CALLEES})
    with pytest.raises(AssertionError):
        check_wall_band_weight(variant.steer_searching)


def check_homing_stops_at_a_border(fn=steer_searching):
    """Two regions side by side (x = 10 the border, not a wall). Swarm 0 at (9.7, 5), its agent at
    (10.2, 5) at b = 1: it homes in eastward, (1, 0), but its centre is within region_margin (0.5)
    of the border, so the border turns it back, (-1, 0): a homing swarm may go up to a wall (the
    virtual wall keeps its agents off it), never over a border into a neighbour's region."""
    p = params(2, REGIONS_2)
    st, positions = search_state(p, [(9.7, 5.0), (15.0, 5.0)], [(1.0, 0.0), (1.0, 0.0)])
    st.status_b[4] = 1
    steer(10.0, positions, p, st, fn=fn)
    assert st.C_c[0] == p.home_pull  # it is homing
    np.testing.assert_allclose(st.heading[0], [-1.0, 0.0], atol=1e-12)


def test_a_homing_swarm_is_turned_back_at_its_regions_border():
    """Catches a homing swarm exempt from the border rule as from the walls' (planted below: a
    false CUSUM alarm then led a swarm out of its region, tests/test_arena.py), and a homing
    swarm with no turn-back at all."""
    check_homing_stops_at_a_border()


def test_planted_defect_homing_crosses_a_border():
    variant = search_variant("            if homing and wall and p.wall_repulsion > 0.0:\n",
                             "            if homing and p.wall_repulsion > 0.0:\n")
    with pytest.raises(AssertionError):
        check_homing_stops_at_a_border(variant)

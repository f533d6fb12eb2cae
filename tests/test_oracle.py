"""The compiled code against its numpy oracle: per kernel and per control step, to a stated tolerance.

The numpy functions (``controllers.filters``, ``controllers.swarming``, ``controllers.search``,
``controllers.locating``, ``controllers.reference``, ``swarmsim.world.targets``) are the
readable specification; the compiled kernels are what runs. The two are different
implementations: numpy's SIMD ``exp`` on AVX-512 differs from libm's (what numba calls) in the
last bit for about 5% of arguments, and the kernels sum in their own order. So they are
compared to a tolerance, never to the bit, and never over whole (chaotic) trajectories:

- ``REL = 1e-12`` relative to the size of the quantity's terms: every kernel here does at most
  a few hundred floating-point operations per output with each exp within 1 ulp (2.2e-16
  relative), so rounding differences stay below ~1e-13; 1e-12 leaves a factor 10 and is still
  ten orders of magnitude below any real defect (a wrong sign or term changes results at 1e-2).
- Eq. 19's two solvers (scipy's MINPACK and the kernel's Levenberg-Marquardt) stop at the
  same tolerances (1e-8 relative) but not at the same iterate: ``FIT_TOL = 1e-5`` absolute.

Each comparison also runs with the reference's ``exp`` or noise nudged by one ulp
(``np.nextafter``): it must still pass, so no test depends on the last bit. And each is run
against compiled code with a planted defect (a flipped sign in the force law, a CUSUM reset
dropped): it must fail, so the tests can catch a real error.
"""

from __future__ import annotations

import dataclasses
import re
import sys
import types
from pathlib import Path

import numba
from numba.core.dispatcher import Dispatcher
import numpy as np
import pytest
from scipy.optimize import least_squares

import controllers.filters as filters_module
import controllers.locating as locating_module
import controllers.swarming as swarming_module
from controllers.filters import cusum_step, filter_agents, kalman_step, subtract_registered
from controllers.locating import (LM_FTOL, LM_GTOL, LM_MAX_EVALUATIONS, LM_XTOL, _has_planar_spread, estimate_target,
                                  fit_target, lm_solve, planar_spread_decision)
from controllers.reference import reference_step
from controllers.search import steer_searching
from controllers.signal_model import CUT_GAUSSIAN, TAPERED_GAUSSIAN, g_sq, make_signal, signal
from controllers.state import ControlState, state_copy
from controllers.step import control_step
from controllers.swarming import (pair_count, swarm_forces, swarm_forces_numpy, swarm_geometry, swarm_geometry_numpy,
                                 swarm_starts)
from swarmsim.config import FaultParams, SearchParams, SimConfig, StartParams, apply_preset, with_overrides
from swarmsim.loop.simulation import Simulation
from swarmsim.presets import PRESETS
from swarmsim.world.noise import GaussianNoise, LaplaceNoise, StudentTNoise
from swarmsim.world.sensing import SensorModel
from swarmsim.world.targets import TargetField

REL = 1e-12
FIT_TOL = 1e-5
PEAK, WIDTH, RS = 1.0, 0.5, 1.0
ROOT = Path(__file__).resolve().parent.parent


def close(actual, expected, scale=None, rel=REL, what=""):
    """|actual - expected| <= rel * scale elementwise (scale: the size of the terms, default |expected|, at least 1)."""
    actual, expected = np.asarray(actual, dtype=float), np.asarray(expected, dtype=float)
    scale = np.maximum(np.abs(expected), 1.0) if scale is None else scale
    bad = ~(np.abs(actual - expected) <= rel * scale) & ~(np.isnan(actual) & np.isnan(expected))
    assert not bad.any(), f"{what}: {np.count_nonzero(bad)} entries differ beyond {rel:g} (max " \
                          f"{np.nanmax(np.abs(actual - expected)):.3g})"


@pytest.fixture(params=["exact", "nudged"])
def reference_exp(request, monkeypatch):
    """The reference as it is, and with every np.exp it calls one ulp up: the tests must pass both ways."""
    if request.param == "nudged":
        # The compiled kernels call math.exp (libm) or controllers.vector_math.exp, never np.exp:
        # only the numpy side moves.
        # numba registers numpy's ufuncs the first time it compiles or loads a kernel in a process
        # (numba.np.npyimpl, imported then): done under the patch, it finds a lambda for np.exp and
        # fails. Load them now, with the real np.exp, whichever test this worker runs first.
        from numba.core.registry import cpu_target

        cpu_target.target_context.refresh()
        real = np.exp
        monkeypatch.setattr(np, "exp", lambda x, *a, **k: np.nextafter(real(x, *a, **k), np.inf))
    return request.param


# -- planted defects: the same kernels compiled from sources with one line changed ------------
def compile_variant(module, replacements: list[tuple[str, str]], overrides: dict | None = None,
                    fresh: tuple[str, ...] | None = None):
    """``module`` re-executed from its source with each (old, new) text replaced once (each must
    occur) and ``overrides`` put into its namespace, kernels compiled afresh (no cache). With
    ``fresh``, only the kernels it names are the variant's: every other kernel of the module is the
    real one, already compiled (a planted defect must then lie in a ``fresh`` kernel, and the test
    call one of them); compiling all of controllers/step.py again takes 10-15 s."""
    source = Path(module.__file__).read_text()
    for old, new in replacements:
        assert source.count(old) == 1, f"planted defect: {old!r} not found once in {module.__name__}"
        source = source.replace(old, new)
    # No variant may touch the real kernels' cache: every decorator loses cache=True (and inlining).
    source = re.sub(r"@njit\(([^)]*)\)", lambda m: "@njit(" + ", ".join(
        a for a in (x.strip() for x in m.group(1).split(",")) if a and not a.startswith(("cache=", "inline="))) + ")",
        source)
    variant = types.ModuleType(f"{module.__name__}_variant{len(sys.modules)}")
    sys.modules[variant.__name__] = variant  # dataclasses look their module up there
    code = compile(source, module.__file__, "exec")
    exec(code, variant.__dict__)
    if fresh is not None:
        variant.__dict__.update({name: obj for name, obj in vars(module).items()
                                 if isinstance(obj, Dispatcher) and name not in fresh})
    if overrides:
        variant.__dict__.update(overrides)
    return variant


@pytest.fixture(scope="module")
def defective():
    """Compiled kernels with a real defect each, and a control step built on them."""
    wrong_sign = compile_variant(swarming_module, [
        ("fx = prop * vx + C_o[s] * (sum_vx - n * vx)", "fx = prop * vx - C_o[s] * (sum_vx - n * vx)")])
    repulsion_unsquared = compile_variant(swarming_module, [  # the one-exp path's square forgotten
        ("er = ea * ea if squared", "er = ea if squared")])
    no_reset = compile_variant(filters_module, [
        ("                if u > U_bar:\n                    status_b[i] = 1\n                    u = 0.0\n"
         "                    lo = 0.0\n",
         "                if u > U_bar:\n                    status_b[i] = 1\n")])
    skip_ignored = compile_variant(filters_module, [
        ("            if k == skip[i]:\n                continue\n", "")])
    import controllers.step as step_module
    # Only control_step is compiled afresh, around the defective kernel; the rest is the real step.
    step_wrong_sign = compile_variant(step_module, [], {"swarm_forces": wrong_sign.swarm_forces},
                                      fresh=("control_step",))
    step_no_reset = compile_variant(step_module, [], {"filter_agents": no_reset.filter_agents},
                                    fresh=("control_step",))
    return types.SimpleNamespace(swarm_forces=wrong_sign.swarm_forces, filter_agents=no_reset.filter_agents,
                                 swarm_forces_unsquared=repulsion_unsquared.swarm_forces,
                                 filter_skip_ignored=skip_ignored.filter_agents,
                                 step_wrong_sign=step_wrong_sign.control_step,
                                 step_no_reset=step_no_reset.control_step)


# -- Eq. 1: the field and the sensor -----------------------------------------------------------
def check_sensor(noise, dropout, nudge_z=False, field=None):
    rng = np.random.default_rng(4)
    targets = rng.uniform(0, 10, (15, 2))
    positions = targets[rng.integers(0, 15, 64)] + rng.normal(0, 0.6, (64, 2))
    field = field or TargetField(targets, PEAK, WIDTH, RS)
    sensor = SensorModel(field, noise, np.random.default_rng(9), dropout=dropout, n_agents=64)
    z_rng, drop_rng = np.random.default_rng(9), np.random.default_rng(9).spawn(1)[0]
    for _ in range(300):
        readings = sensor.read(positions).copy()
        z = noise.standard(z_rng, 64)
        if nudge_z:
            z = np.nextafter(z, np.inf)
        expected_true = field.signal(positions)
        expected = expected_true + noise.sigma * z
        valid = drop_rng.random(64) >= dropout if dropout else np.ones(64, dtype=bool)
        close(sensor.true_signal, expected_true, scale=np.maximum(1.0, PEAK * 15), what="true field")
        np.testing.assert_array_equal(sensor.valid, valid)
        close(readings[valid], expected[valid], scale=np.maximum(1.0, np.abs(expected[valid])), what="readings")
        assert np.isnan(readings[~valid]).all()
        positions += rng.normal(0, 0.05, (64, 2))


@pytest.mark.parametrize("noise", [GaussianNoise(0.3), StudentTNoise(0.3, 3.0), LaplaceNoise(0.3)],
                         ids=["gaussian", "t3", "laplace"])
@pytest.mark.parametrize("dropout", [0.0, 0.2])
def test_sensor_kernel_equals_field_and_corrupt(noise, dropout, reference_exp):
    check_sensor(noise, dropout)


def test_sensor_tolerates_a_one_ulp_noise_draw():
    check_sensor(GaussianNoise(0.3), 0.0, nudge_z=True)


@pytest.mark.parametrize("profile", [CUT_GAUSSIAN, TAPERED_GAUSSIAN])
def test_g_kernel_equals_the_numpy_profile(profile, reference_exp):
    sig = make_signal(PEAK, WIDTH, RS, profile)
    r = np.concatenate([np.linspace(0, 1.2, 2001), [RS, np.nextafter(RS, 0), np.nextafter(RS, 2)]])

    @numba.njit
    def kernel(r, sig, out):
        for i in range(r.shape[0]):
            out[i] = g_sq(r[i] * r[i], sig)
        return out

    got = kernel(r, sig, np.empty_like(r))
    close(got, signal(r, PEAK, WIDTH, RS, profile), scale=PEAK, what="g")


# -- Eq. 20, 2-3, 7-9 -------------------------------------------------------------------------
def check_filters(kernel, n_registered=5, missing=True, steps=400):
    rng = np.random.default_rng(11 + n_registered)
    n = 48
    registered = rng.uniform(0, 4, (max(n_registered, 1), 2))[:n_registered]
    positions = rng.uniform(0, 4, (n, 2))
    sig = make_signal(PEAK, WIDTH, RS)
    Q, R, B, U_bar, L_bar = 0.004, 0.09, 0.1, 1.2, -0.7
    ref = [np.zeros(n), np.full(n, R), np.zeros(n), np.zeros(n), np.zeros(n, dtype=np.int8)]
    for step in range(steps):
        readings = rng.normal(0.25 if step % 100 < 50 else 0.0, 0.3, n)
        valid = rng.random(n) > (0.2 if missing else 0.0)
        working = np.ones(n, dtype=bool)
        working[:3] = not missing
        skip = np.full(n, -1, dtype=np.int64)  # half the agents leave one registration out (refinement)
        if n_registered:
            skip[n // 2:] = step % n_registered
        got = [a.copy() for a in ref]
        corrected = np.zeros(n)
        kernel(positions, readings, valid, working, registered, n_registered, skip, sig, Q, R, B, U_bar, L_bar,
               got[0], got[1], got[2], got[3], got[4], corrected)
        expected_corrected = subtract_registered(positions, readings, registered, PEAK, WIDTH, RS, skip=skip)
        usable = valid & working
        kalman_step(ref[0], ref[1], expected_corrected, Q, R, usable)
        cusum_step(ref[2], ref[3], ref[4], expected_corrected, B, U_bar, L_bar, usable)
        close(corrected, expected_corrected, what="Eq. 20")
        for name, a, b in zip(("f", "P", "U", "L"), got[:4], ref[:4]):
            close(a, b, what=name)
        np.testing.assert_array_equal(got[4], ref[4], err_msg="b")
        for a, b in zip(ref, got):  # continue from the kernel's state: one step compared at a time
            a[:] = b
        positions += rng.normal(0, 0.05, (n, 2))


@pytest.mark.parametrize("n_registered", [0, 3, 12])
@pytest.mark.parametrize("missing", [False, True])
def test_filter_kernel_equals_numpy_filters(n_registered, missing, reference_exp):
    check_filters(filter_agents, n_registered, missing)


DIFFERS = r"differ beyond|Arrays are not equal"


def test_filter_oracle_catches_a_dropped_cusum_reset(defective):
    with pytest.raises(AssertionError, match=DIFFERS):
        check_filters(defective.filter_agents)


def test_filter_oracle_catches_a_suspended_registration_still_subtracted(defective):
    with pytest.raises(AssertionError, match=DIFFERS):
        check_filters(defective.filter_skip_ignored)


# -- Eq. 11-16 ----------------------------------------------------------------------------------
def check_forces(kernel, working_fraction=1.0, seed=2):
    rng = np.random.default_rng(seed)
    soa = np.repeat(np.arange(4), 8)
    for _ in range(50):
        pos, vel = rng.uniform(0, 3, (32, 2)), rng.standard_normal((32, 2))
        working = rng.random(32) < working_fraction
        working[::8] = True
        per = [rng.uniform(0, 1, 4) for _ in range(5)]
        estimate, heading = rng.standard_normal((4, 2)), rng.standard_normal((4, 2))
        args = (0.25, 2.0, 0.5, 1.0, 1.0, 2.0)
        ref = swarm_forces_numpy(pos, vel, soa, per[0], per[1], per[2], estimate, heading, per[3], per[4], *args,
                                 working=working)
        got = np.empty((32, 2))
        kernel(pos, vel, swarm_starts(soa), working, per[0], per[1], per[2], estimate, heading, per[3], per[4], *args,
               got, np.empty(pair_count(swarm_starts(soa))))
        scale = 1.0 + 10.0 * np.abs(ref).max()  # the size of the largest term
        close(got, ref, scale=scale, what="forces")


@pytest.mark.parametrize("working_fraction", [1.0, 0.7])
def test_force_kernel_equals_numpy(working_fraction, reference_exp):
    check_forces(swarm_forces, working_fraction)


def test_force_oracle_catches_a_flipped_alignment_sign(defective):
    with pytest.raises(AssertionError, match=DIFFERS):
        check_forces(defective.swarm_forces)


def test_force_oracle_catches_the_repulsion_of_the_one_exp_path_unsquared(defective):
    with pytest.raises(AssertionError, match=DIFFERS):
        check_forces(defective.swarm_forces_unsquared)


def test_geometry_kernel_equals_numpy():
    rng = np.random.default_rng(3)
    soa = np.repeat(np.arange(4), 8)
    for _ in range(20):
        pos = rng.uniform(0, 20, (32, 2))
        working = rng.random(32) < 0.7
        working[::8] = True
        b = rng.integers(0, 2, 32).astype(np.int8)
        centre, radius, count = np.zeros((4, 2)), np.zeros(4), np.zeros(4, dtype=np.int64)
        swarm_geometry(pos, swarm_starts(soa), working, b, centre, radius, count)
        c_ref, r_ref, n_ref = swarm_geometry_numpy(pos, soa, working, b, 4)
        close(centre, c_ref, what="centre")
        close(radius, r_ref, what="radius")
        np.testing.assert_array_equal(count, n_ref)


# -- Eq. 13 and the turn back inward -------------------------------------------------------------
def test_steering_kernel_equals_numpy(reference_exp):
    """Eq. 13's turns and the turn back inward (the paper's searching phase; our rules off)."""
    rng = np.random.default_rng(5)
    cfg = SimConfig()
    regions = np.array([[0, 0, 10, 10], [10, 0, 20, 10], [0, 10, 10, 20], [10, 10, 20, 20]], dtype=float)
    from controllers.reference import _steer_searching
    from controllers.state import make_params, new_state
    from swarmsim.loop.simulation import filter_params

    paper_search = dataclasses.replace(SearchParams(), **{**PRESETS["paper"]["search"], "wall_clearance": 0.0})
    p = make_params(np.repeat(np.arange(4), 8), regions, cfg.swarm, paper_search, cfg.locating,
                    filter_params(cfg), 1.0, 0.5, 1.0)
    for _ in range(200):
        st = new_state(p)
        st.phase[:] = rng.integers(0, 2, 4)
        t = 10.0
        st.next_turn[:] = t + rng.uniform(-1, 1, 4)
        st.heading[:] = rng.standard_normal((4, 2))
        st.centre[:], st.radius[:] = rng.uniform(-1, 21, (4, 2)), rng.uniform(0, 2, 4)
        st = st._replace(rand=rng.random(64))
        positions = rng.uniform(0, 20, (32, 2))
        got, ref = state_copy(st), state_copy(st)
        velocities = rng.standard_normal((32, 2))
        steer_searching(t, positions, velocities, p, got)
        _steer_searching(t, positions, velocities, p, ref)
        close(got.heading, ref.heading, what="heading")
        close(got.next_turn, ref.next_turn, what="next turn")
        assert got.rand_pos[0] == ref.rand_pos[0] == 3 * int(np.sum((st.phase == 0) & (t >= st.next_turn)))


# -- Eq. 19 ---------------------------------------------------------------------------------------
def _register(rng, n, spread=0.7, profile=CUT_GAUSSIAN):
    target = rng.uniform(0, 20, 2)
    positions = target + rng.normal(0, spread, (n, 2))
    values = signal(np.linalg.norm(positions - target, axis=1), PEAK, WIDTH, RS, profile) + rng.normal(0, 0.3, n)
    return positions, values, target


def _cost(y, positions, values, profile=CUT_GAUSSIAN):
    distance = np.hypot(y[0] - positions[:, 0], y[1] - positions[:, 1])
    return 0.5 * np.sum((signal(distance, PEAK, WIDTH, RS, profile) - values) ** 2)


def _kernel_fit(positions, values, profile=CUT_GAUSSIAN, start=None, only_start=False):
    n = len(values)
    has = start is not None
    s0, s1 = (float(start[0]), float(start[1])) if has else (0.0, 0.0)
    ok, y0, y1, f0, f1 = fit_target(np.ascontiguousarray(positions), np.ascontiguousarray(values), n,
                                    make_signal(PEAK, WIDTH, RS, profile), has, s0, s1,
                                    locating_module.MIN_SPREAD_FRACTION, np.empty(10), only_start)
    return (np.array([y0, y1]), True) if ok else (np.array([f0, f1]), False)


def test_lm_solve_equals_minpack_on_a_smooth_cost():
    """Without the cut-off (r_s far out) the cost is smooth with one minimum near the target:
    the kernel's Levenberg-Marquardt and MINPACK's find the same point."""
    rng = np.random.default_rng(6)
    sig = make_signal(PEAK, WIDTH, 50.0)
    for _ in range(60):
        n = int(rng.integers(5, 300))
        target = rng.uniform(2, 18, 2)
        positions = target + rng.normal(0, 0.7, (n, 2))
        values = PEAK * np.exp(-0.5 * (np.linalg.norm(positions - target, axis=1) / WIDTH) ** 2)
        values += rng.normal(0, 0.3, n)
        y0 = target + rng.normal(0, 0.3, 2)

        def residuals(y):
            return PEAK * np.exp(-0.5 * (np.hypot(*(y - positions).T) / WIDTH) ** 2) - values

        ref = least_squares(residuals, y0, method="lm", xtol=1e-12, ftol=1e-12, gtol=1e-12)
        y_0, y_1, cost, status, evaluations = lm_solve(y0[0], y0[1], positions, values, n, sig, LM_FTOL, LM_XTOL,
                                                       LM_GTOL, LM_MAX_EVALUATIONS, np.empty(10))
        assert status > 0 and evaluations <= LM_MAX_EVALUATIONS
        np.testing.assert_allclose([y_0, y_1], ref.x, atol=1e-4)
        assert cost <= ref.cost * (1 + 1e-7)


def test_lm_solve_reports_non_finite_and_budget():
    positions = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    sig = make_signal(PEAK, WIDTH, RS)
    assert lm_solve(0.2, 0.2, positions, np.array([np.nan, 0.5, 0.5]), 3, sig, 1e-8, 1e-8, 1e-8, 200,
                    np.empty(10))[3] == -1
    status, evaluations = lm_solve(0.2, 0.2, positions, np.array([1.0, 0.5, 0.5]), 3, sig, 0.0, 0.0, 0.0, 5,
                                   np.empty(10))[3:]
    assert status == 0 and evaluations == 5  # tolerances that can never be met: the budget ends it


@pytest.mark.parametrize("only_start", [False, True], ids=["two-starts", "only-start"])
@pytest.mark.parametrize("profile", [CUT_GAUSSIAN, TAPERED_GAUSSIAN])
def test_kernel_fit_agrees_with_scipy(profile, only_start):
    """The cost is flat beyond r_s of every sample (and, for the cut profile, steps at r_s), so two
    solvers can stop in neighbouring local minima; the kernel must decide as least_squares does
    and land on the same point nearly always, and be no worse on the whole."""
    rng = np.random.default_rng(8)
    cases = []
    for k in range(300):
        positions, values, target = _register(rng, int(rng.integers(1, 250)), rng.uniform(0.2, 1.2), profile)
        cases.append((positions, values, None if k % 3 == 0 else target + rng.normal(0, 0.5, 2)))
    line = np.column_stack([np.linspace(-1, 1, 50), np.zeros(50)])
    for positions, values in [(np.tile([0.3, 0.2], (50, 1)), np.ones(50)), (line, np.ones(50)),
                              (line + [0, 1e-3], np.ones(50)), (np.full((5, 2), np.nan), np.ones(5)),
                              (np.zeros((2, 2)), np.ones(2))]:
        y_ref, ok_ref = estimate_target(positions, values, PEAK, WIDTH, RS, profile=profile)
        y_k, ok_k = _kernel_fit(positions, values, profile)
        assert not ok_k and not ok_ref and np.isfinite(y_k).all()
        close(y_k, y_ref, what="fallback point")
    same_decision, near, costs_k, costs_ref = 0, 0, [], []
    for positions, values, start in cases:
        y_ref, ok_ref = estimate_target(positions, values, PEAK, WIDTH, RS, start=start, profile=profile,
                                        only_start=only_start)
        y_k, ok_k = _kernel_fit(positions, values, profile, start, only_start)
        same_decision += ok_k == ok_ref
        if ok_k and ok_ref:
            near += np.abs(y_k - y_ref).max() < 1e-2
            costs_k.append(_cost(y_k, positions, values, profile))
            costs_ref.append(_cost(y_ref, positions, values, profile))
    both = len(costs_k)
    assert same_decision >= 0.97 * len(cases) and both > 100
    assert near >= 0.9 * both
    assert np.sum(costs_k) <= 1.01 * np.sum(costs_ref)


def test_only_start_continues_from_the_start_in_its_own_minimum():
    """``warm_start``'s solver: a register that reads a strong target A and, 2.5 r_s away, a weak
    bump B (a residual). Started at B alone, both solvers stay in B's minimum; with the centre
    as a second start they keep A, the cheaper answer. A solver that ignored ``only_start``
    would answer A in both cases; one that ignored the start, A or the centre's basin."""
    rng = np.random.default_rng(12)
    a, b = np.array([5.0, 5.0]), np.array([7.5, 5.0])
    pos_a, pos_b = a + rng.normal(0, 0.4, (60, 2)), b + rng.normal(0, 0.4, (40, 2))
    positions = np.vstack([pos_a, pos_b])
    values = np.concatenate([signal(np.linalg.norm(pos_a - a, axis=1), PEAK, WIDTH, RS),
                             0.6 * signal(np.linalg.norm(pos_b - b, axis=1), PEAK, WIDTH, RS)])
    start = b + [0.1, -0.1]
    for only_start, expected, other in ((True, b, a), (False, a, b)):
        y_ref, ok_ref = estimate_target(positions, values, PEAK, WIDTH, RS, start=start, only_start=only_start)
        y_k, ok_k = _kernel_fit(positions, values, CUT_GAUSSIAN, start, only_start)
        assert ok_ref and ok_k
        for y in (y_ref, y_k):  # B's minimum lies off B (a full-height model fits the 0.6 bump from its flank)
            assert np.linalg.norm(y - expected) < 0.6 and np.linalg.norm(y - other) > 1.5, (only_start, y_ref, y_k)
        close(y_k, y_ref, rel=1e-5, what=f"only_start={only_start}")  # the two solvers stop within their tolerances


def test_planar_spread_decision_agrees_with_svd_when_decided():
    rng = np.random.default_rng(9)
    for _ in range(2000):
        n = int(rng.integers(3, 60))
        positions = rng.normal(0, 1, (n, 2)) * [1.0, 10.0 ** rng.uniform(-6, 0)]
        tolerance = 10.0 ** rng.uniform(-5, 0)
        decided = planar_spread_decision(positions, n, tolerance)
        if decided >= 0:
            assert bool(decided) == _has_planar_spread(positions, tolerance)


# -- one whole control step, from the same state ------------------------------------------------------
ON_TARGETS = StartParams(centres=((5.0, 5.0), (15.0, 5.0), (5.0, 15.0), (15.0, 15.0)),
                         targets=((5.2, 5.1), (14.8, 5.2), (5.1, 14.9), (15.2, 14.8)))
STEP_CASES = {
    "on_targets": dataclasses.replace(SimConfig(), duration=14.0, n_targets=4, start=ON_TARGETS),
    "faults": dataclasses.replace(SimConfig(), duration=14.0, n_targets=4, start=ON_TARGETS,
                                  faults=FaultParams(fail_agents=2, fail_time=3.0, sensor_dropout=0.2)),
    "tapered": dataclasses.replace(SimConfig(), duration=14.0, n_targets=4, start=ON_TARGETS,
                                   sensor=dataclasses.replace(SimConfig().sensor, profile="tapered-gaussian")),
    # two targets 0.15 apart under swarm 0 (closer than beside_radius): it registers one, re-examines
    # it, finds the other too close to register and leaves the unresolved site (may_locate)
    "unresolved_pair": dataclasses.replace(SimConfig(), duration=14.0, n_targets=5, start=dataclasses.replace(
        ON_TARGETS, targets=((5.2, 5.1), (5.35, 5.1)) + ON_TARGETS.targets[1:])),
    # the paper preset with each Eq. 19 solution continued from the previous estimate
    "paper_warm_start": with_overrides(dataclasses.replace(apply_preset(SimConfig(), "paper"), duration=14.0,
                                                           n_targets=4, start=ON_TARGETS),
                                       {"locating": {"warm_start": True}}),
    # the paper preset with Eq. 19 solved only when the register grew (locating.fresh_data)
    "paper_fresh_data": with_overrides(dataclasses.replace(apply_preset(SimConfig(), "paper"), duration=14.0,
                                                           n_targets=4, start=ON_TARGETS),
                                       {"locating": {"fresh_data": True}}),
}


def kernel_fit_for_reference(positions, values, p, start=None):
    sig = p.sig
    return _kernel_fit(positions, values, sig.profile, start, only_start=True)


def compare_steps(cfg, step_fn=control_step, fit=None, seed=3, every=1):
    """Run ``cfg`` step by step; before each step, run ``step_fn`` and the numpy reference from
    copies of the same state with the step's inputs, and compare every field of the results."""
    sim = Simulation(cfg, seed)
    ctl = sim.own_controller
    # a switch the parameters dropped would pass both sides
    assert (ctl.params.warm_start, ctl.params.fresh_data) == (cfg.locating.warm_start, cfg.locating.fresh_data)
    compared = {"locating": 0, "registrations": 0, "fits": 0, "unresolved": 0}
    for k in range(sim.n_control_steps):
        if sim.failure_pending and sim.time >= cfg.faults.fail_time - 1e-9:
            sim.fail_agents()
        ctl.ensure_room()
        before = state_copy(ctl.state)
        record = sim.step()
        compared["registrations"] += int(ctl.state.n_registered[0] - before.n_registered[0])
        if k % every:
            continue
        valid = sim.sensor.valid.copy()
        ref_state, got_state = state_copy(before), state_copy(before)
        ref_forces, got_forces = np.zeros_like(sim.loop.forces), np.zeros_like(sim.loop.forces)
        args = (record.time, sim.loop.positions.copy(), sim.loop.velocities.copy(), sim.sensor.readings.copy(), valid,
                ctl.params)
        step_fn(*args, got_state, got_forces)
        reference_step(*args, ref_state, ref_forces, **({} if fit is None else {"fit": fit}))
        compared["locating"] += int(np.any(before.phase == 1))
        compared["unresolved"] += int(np.isfinite(before.unresolved_site[:, 0]).any())
        for name in ControlState._fields:
            if name in ("lm_work", "pair_work"):  # scratch
                continue
            a, b = getattr(got_state, name), getattr(ref_state, name)
            if a.dtype.kind in "biu":
                np.testing.assert_array_equal(a, b, err_msg=f"step {k}: {name}")
            elif name in ("estimate", "mon_recent", "registered", "estimate_for_force") and fit is None:
                close(a, b, rel=FIT_TOL, what=f"step {k}: {name}")
            else:
                close(a, b, what=f"step {k}: {name}")
        close(got_forces, ref_forces, scale=1.0 + 10.0 * np.abs(ref_forces).max(), rel=REL if fit else FIT_TOL,
              what=f"step {k}: forces")  # the target potential pulls toward the estimate
    return compared


@pytest.mark.parametrize("case", sorted(STEP_CASES))
def test_control_step_equals_reference_step(case):
    """Every step of a run that searches, halts, locates, registers (and with faults, loses agents
    and readings; with an unresolved pair, holds a swarm off locating until it has left the site)
    agrees with the numpy flowchart; Eq. 19 by the same kernel on both sides, so the rest of the
    flowchart is compared at 1e-12. (The reference without its unresolved-site rule parts from the
    compiled step at step 69 of the unresolved pair's run.)"""
    compared = compare_steps(STEP_CASES[case], fit=kernel_fit_for_reference)
    assert compared["locating"] > 20 and compared["registrations"] >= 2
    assert compared["unresolved"] > 20 or case != "unresolved_pair", compared


def test_control_step_equals_reference_step_with_scipys_fit():
    """The same with the reference solving Eq. 19 by scipy: estimates agree to the solvers' tolerance."""
    compared = compare_steps(STEP_CASES["on_targets"], every=2)
    assert compared["registrations"] >= 2


def test_step_oracle_with_nudged_exp(reference_exp):
    if reference_exp == "exact":
        pytest.skip("the exact case is test_control_step_equals_reference_step")
    compare_steps(STEP_CASES["on_targets"], fit=kernel_fit_for_reference, every=3)


def test_step_oracle_catches_a_flipped_force_sign(defective):
    with pytest.raises(AssertionError, match="forces"):
        compare_steps(STEP_CASES["on_targets"], step_fn=defective.step_wrong_sign, fit=kernel_fit_for_reference)


def test_step_oracle_catches_a_dropped_cusum_reset(defective):
    with pytest.raises(AssertionError, match=DIFFERS):
        compare_steps(STEP_CASES["on_targets"], step_fn=defective.step_no_reset, fit=kernel_fit_for_reference)

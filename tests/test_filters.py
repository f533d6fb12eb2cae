"""Kalman filter (Eq. 2-3) and CUSUM (Eq. 7-9) of controllers.filters."""

import dataclasses

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from controllers.filters import FilterParams, cusum_step, kalman_step, kalman_steady_state_variance
from controllers.signal_model import noise_sigma_from_psnr

PARAMS = FilterParams()
SIGMA = noise_sigma_from_psnr(1.0, 10.5)
IN_RADIUS_MEAN = 0.43


def test_kalman_matches_filterpy_for_each_agent():
    rng = np.random.default_rng(1)
    n_agents, n_steps = 5, 300
    Q, R = PARAMS.Q, PARAMS.R
    truth = np.cumsum(rng.normal(0.0, np.sqrt(Q), (n_steps, n_agents)), axis=0) + rng.uniform(0, 1, n_agents)
    readings = truth + rng.normal(0.0, np.sqrt(R), truth.shape)
    f = rng.uniform(-1, 1, n_agents)
    P = np.array([1e-4, 0.01, 0.1, 1.0, 10.0])

    reference = []
    for i in range(n_agents):
        kf = KalmanFilter(dim_x=1, dim_z=1)
        kf.F[:] = kf.H[:] = 1.0
        kf.Q[:] = Q
        kf.R[:] = R
        kf.x[:] = f[i]
        # The paper's P is the prior of the current step; Eq. 2 first folds the
        # previous reading in, so filterpy's posterior P starts at P0 R/(P0 + R).
        kf.P[:] = P[i] * R / (P[i] + R)
        reference.append(kf)

    for k in range(n_steps):
        kalman_step(f, P, readings[k], Q, R)
        for i, kf in enumerate(reference):
            kf.predict()
            kf.update(readings[k, i])
            np.testing.assert_allclose(f[i], kf.x[0, 0], rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(P[i], kf.P_prior[0, 0], rtol=1e-12, atol=1e-12)


def test_kalman_steady_state_is_fixed_point_of_eq2():
    P_ss = kalman_steady_state_variance(PARAMS.Q, PARAMS.R)
    P = np.full(3, P_ss)
    kalman_step(np.zeros(3), P, np.zeros(3), PARAMS.Q, PARAMS.R)
    np.testing.assert_allclose(P, P_ss, rtol=1e-12)


def test_missing_reading_keeps_f_and_is_not_a_zero_reading():
    f = np.full(4, 0.8)
    P = np.full(4, 0.02)
    readings = np.array([0.0, 0.0, np.nan, 0.0])
    valid = np.array([True, False, True, False])
    kalman_step(f, P, readings, PARAMS.Q, PARAMS.R, valid)
    assert f[0] < 0.8  # a real zero reading pulls f down
    np.testing.assert_array_equal(f[1:], 0.8)  # masked or NaN: kept
    np.testing.assert_allclose(P[1:], 0.02 + PARAMS.Q)  # prediction only
    assert np.all(np.isfinite(f)) and np.all(np.isfinite(P))


@settings(max_examples=100, deadline=None)
@given(
    readings=st.lists(st.floats(-10, 10), min_size=1, max_size=40),
    valid=st.lists(st.booleans(), min_size=40, max_size=40),
    Q=st.floats(1e-6, 1.0),
    R=st.floats(1e-6, 10.0),
    P0=st.floats(1e-6, 100.0),
    f0=st.floats(-10, 10),
)
def test_kalman_variance_positive_bounded_and_f_a_convex_combination(readings, valid, Q, R, P0, f0):
    f, P = np.array([f0]), np.array([P0])
    lowest = highest = f0
    seen_valid, missing_run = False, 0
    for s, ok in zip(readings, valid):
        kalman_step(f, P, np.array([s]), Q, R, np.array([ok]))
        missing_run = 0 if ok else missing_run + 1
        seen_valid |= ok
        if ok:
            lowest, highest = min(lowest, s), max(highest, s)
        assert P[0] > 0
        if seen_valid:
            assert P[0] <= (R + Q * (1 + missing_run)) * (1 + 1e-12)
        # The gain of Eq. 3 lies in (0, 1): f never leaves the range of its inputs.
        assert lowest - 1e-9 <= f[0] <= highest + 1e-9


def _run_cusum(levels, n_agents, rng, b0=0, params=PARAMS):
    """Run the CUSUM on level + noise; return the step (1-based) of each agent's first status change, -1 if none."""
    U, L = np.zeros(n_agents), np.zeros(n_agents)
    b = np.full(n_agents, b0, dtype=np.int8)
    first_change = np.full(n_agents, -1)
    for k, level in enumerate(levels, start=1):
        changed = cusum_step(U, L, b, level + rng.normal(0.0, SIGMA, n_agents), params.B, params.U_bar, params.L_bar)
        first_change[(first_change < 0) & changed] = k
    return first_change, U, L, b


def test_false_entry_rate_on_pure_noise_below_1e_4_per_agent_step():
    rng = np.random.default_rng(2)
    n_agents, n_steps = 1000, 2000
    U, L, b = np.zeros(n_agents), np.zeros(n_agents), np.zeros(n_agents, dtype=bool)
    alarms = 0
    for _ in range(n_steps):
        changed = cusum_step(U, L, b, rng.normal(0.0, SIGMA, n_agents), PARAMS.B, PARAMS.U_bar, PARAMS.L_bar)
        alarms += int(changed.sum())
        b[:] = False  # re-arm: count every false entry
    # Measured ~3.4e-5 (expected ~68 here); 1e-4 would be 200.
    assert alarms / (n_agents * n_steps) < 1e-4


def test_entry_at_in_radius_mean_is_detected_quickly():
    first_change, *_ = _run_cusum([IN_RADIUS_MEAN] * 100, 2000, np.random.default_rng(3))
    assert np.all(first_change > 0)
    assert first_change.mean() < 15  # measured ~10.7 readings
    assert first_change.max() <= 60  # measured max 27 over 4000 agents


def test_status_returns_to_zero_after_signal_leaves():
    rng = np.random.default_rng(4)
    n_agents = 2000
    entered, U, L, b = _run_cusum([IN_RADIUS_MEAN] * 100, n_agents, rng)
    assert np.all(b == 1)
    first_exit = np.full(n_agents, -1)
    for k in range(1, 301):
        changed = cusum_step(U, L, b, rng.normal(0.0, SIGMA, n_agents), PARAMS.B, PARAMS.U_bar, PARAMS.L_bar)
        first_exit[(first_exit < 0) & changed] = k
    assert np.all(first_exit > 0)
    assert first_exit.mean() < 30  # measured ~19 readings
    assert first_exit.max() <= 200  # measured max 84 over 4000 agents


def test_missing_cusum_reading_changes_nothing():
    U, L, b = np.array([3.0, 0.5]), np.array([-1.0, -1.9]), np.array([0, 1], dtype=np.int8)
    before = U.copy(), L.copy(), b.copy()
    changed = cusum_step(U, L, b, np.array([5.0, np.nan]), PARAMS.B, PARAMS.U_bar, PARAMS.L_bar, np.array([False, True]))
    assert not changed.any()
    for now, then in zip((U, L, b), before):
        np.testing.assert_array_equal(now, then)


@settings(max_examples=100, deadline=None)
@given(
    readings=st.integers(1, 60).flatmap(lambda n: arrays(np.float64, (n, 3), elements=st.floats(-3, 3))),
    valid=arrays(np.bool_, (60, 3)),
    B=st.floats(0.0, 1.0),
    U_bar=st.floats(0.01, 5.0),
    L_bar=st.floats(-5.0, -0.01),
)
def test_status_changes_only_as_eq9_allows(readings, valid, B, U_bar, L_bar):
    U, L, b = np.zeros(3), np.zeros(3), np.zeros(3, dtype=np.int8)
    for s, ok in zip(readings, valid):
        U_eq7 = np.where(ok, np.maximum(0.0, s - B + U), U)
        L_eq8 = np.where(ok, np.minimum(0.0, s - B + L), L)
        b_before = b.copy()
        changed = cusum_step(U, L, b, s, B, U_bar, L_bar, ok)
        rose, fell = (b_before == 0) & (b == 1), (b_before == 1) & (b == 0)
        assert np.array_equal(changed, rose | fell)
        assert np.all(U_eq7[rose] > U_bar) and np.all(L_eq8[fell] < L_bar)
        # ... and whenever Eq. 9's condition holds, the status does change.
        assert np.array_equal(rose, ok & (b_before == 0) & (U_eq7 > U_bar))
        assert np.array_equal(fell, ok & (b_before == 1) & (L_eq8 < L_bar))
        assert np.array_equal(U, np.where(changed, 0.0, U_eq7))
        assert np.array_equal(L, np.where(changed, 0.0, L_eq8))


def test_long_stay_outside_does_not_cause_immediate_exit_after_entry():
    rng = np.random.default_rng(5)
    # 400 readings of noise drive L to ~ -40; the reset on entry must clear it.
    _, U, L, b = _run_cusum([0.0] * 400 + [IN_RADIUS_MEAN] * 30, 500, rng)
    entered = b == 1
    assert entered.mean() > 0.95
    assert np.all(L[entered] > PARAMS.L_bar)


def test_default_params_follow_the_noise_rule():
    derived = FilterParams.for_noise(SIGMA)
    for field in dataclasses.fields(FilterParams):
        assert getattr(PARAMS, field.name) == pytest.approx(getattr(derived, field.name), rel=1e-12)
    assert PARAMS.R == pytest.approx(SIGMA**2)
    assert PARAMS.B == 0.1
    with pytest.raises(dataclasses.FrozenInstanceError):
        PARAMS.B = 0.2  # type: ignore[misc]
    with pytest.raises(ValueError):
        FilterParams.for_noise(0.0)

"""Register, least-squares estimate (Eq. 19) and stabilisation rule of controllers.locating."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from controllers.locating import (
    LocatingVerdict,
    ReadingRegister,
    StabilisationMonitor,
    StabilisationRule,
    estimate_target,
)
from controllers.signal_model import gaussian_signal, noise_sigma_from_psnr

PEAK, WIDTH, RS = 1.0, 0.5, 1.0
SIGMA = noise_sigma_from_psnr(PEAK, 10.5)


def _disc_samples(target, n, rng, noise=SIGMA / 3):
    radius = RS * np.sqrt(rng.uniform(0, 1, n))
    angle = rng.uniform(0, 2 * np.pi, n)
    positions = target + np.column_stack([radius * np.cos(angle), radius * np.sin(angle)])
    values = gaussian_signal(np.linalg.norm(positions - target, axis=1), PEAK, WIDTH, RS) + rng.normal(0, noise, n)
    return positions, values


def test_register_grows_and_keeps_contents():
    register = ReadingRegister(capacity=4)
    rng = np.random.default_rng(0)
    positions, values = rng.normal(size=(10, 2)), rng.normal(size=10)
    for start in range(0, 10, 3):
        register.append(positions[start : start + 3], values[start : start + 3])
    assert len(register) == 10 and register.capacity == 16
    np.testing.assert_array_equal(register.positions, positions)
    np.testing.assert_array_equal(register.values, values)
    register.clear()
    assert len(register) == 0 and register.positions.shape == (0, 2)


def test_register_drops_non_finite_rows_and_checks_shapes():
    register = ReadingRegister()
    stored = register.append([[0, 0], [np.nan, 1], [2, 2], [3, 3]], [1.0, 1.0, np.inf, 0.5])
    assert stored == 2 and len(register) == 2
    np.testing.assert_array_equal(register.values, [1.0, 0.5])
    with pytest.raises(ValueError):
        register.append(np.zeros((3, 2)), np.zeros(2))


@pytest.mark.parametrize("seed", range(5))
def test_least_squares_recovers_target(seed):
    rng = np.random.default_rng(seed)
    target = rng.uniform(-5, 5, 2)
    positions, values = _disc_samples(target, 200, rng)
    estimate, ok = estimate_target(positions, values, PEAK, WIDTH, RS)
    assert ok
    # Measured max error 0.036 over 200 such trials.
    assert np.linalg.norm(estimate - target) < 0.1


def test_least_squares_from_one_side_of_the_target():
    rng = np.random.default_rng(7)
    positions, values = _disc_samples(np.zeros(2), 300, rng)
    east = positions[:, 0] > 0.0  # a swarm arriving from one side only
    estimate, ok = estimate_target(positions[east], values[east], PEAK, WIDTH, RS)
    assert ok and np.linalg.norm(estimate) < 0.1


def test_degenerate_registers_fail_cleanly():
    rng = np.random.default_rng(1)
    positions, values = _disc_samples(np.zeros(2), 50, rng)
    one_point = np.tile([0.3, 0.2], (50, 1))
    line = np.column_stack([np.linspace(-1, 1, 50), np.zeros(50)])
    nan_values = values.copy()
    nan_values[3] = np.nan
    inf_positions = positions.copy()
    inf_positions[5, 1] = np.inf
    cases = [
        (one_point, values),
        (line, values),
        (positions[:2], values[:2]),
        (positions[:0], values[:0]),
        (positions, nan_values),
        (inf_positions, values),
        (positions, np.zeros(50)),  # no signal: the best fit is out of range of every sample
        (positions, values[:10]),
    ]
    for case_positions, case_values in cases:
        estimate, ok = estimate_target(case_positions, case_values, PEAK, WIDTH, RS)
        assert ok is False
        assert estimate.shape == (2,) and np.all(np.isfinite(estimate))


finite_or_not = st.floats(allow_nan=True, allow_infinity=True, width=64)


@settings(max_examples=200, deadline=None)
@given(
    positions=st.integers(0, 12).flatmap(lambda n: arrays(np.float64, (n, 2), elements=finite_or_not)),
    data=st.data(),
)
def test_estimate_never_returns_nan(positions, data):
    values = data.draw(arrays(np.float64, positions.shape[0], elements=finite_or_not))
    estimate, ok = estimate_target(positions, values, PEAK, WIDTH, RS)
    assert estimate.shape == (2,) and np.all(np.isfinite(estimate))
    assert isinstance(ok, bool)
    if ok:
        with np.errstate(over="ignore"):
            assert np.min(np.linalg.norm(positions - estimate, axis=1)) < RS


@settings(max_examples=100, deadline=None)
@given(
    positions=arrays(np.float64, (20, 2), elements=st.floats(-3, 3)),
    values=arrays(np.float64, 20, elements=st.floats(-1, 2)),
)
def test_estimate_on_arbitrary_bounded_registers_is_finite(positions, values):
    estimate, ok = estimate_target(positions, values, PEAK, WIDTH, RS)
    assert np.all(np.isfinite(estimate))
    if ok:
        assert np.min(np.linalg.norm(positions - estimate, axis=1)) < RS


def test_stabilises_after_window_of_agreeing_estimates():
    rule = StabilisationRule(min_samples=30, window=5, tolerance=0.05, estimate_interval=0.1,
                             lost_timeout=1.0, max_duration=10.0)
    monitor = StabilisationMonitor(rule)
    monitor.start(0.0)
    rng = np.random.default_rng(0)
    t = 0.0
    for i in range(rule.window):
        assert monitor.verdict(t, 100, t) is LocatingVerdict.CONTINUE
        monitor.record(np.array([2.0, 3.0]) + rng.uniform(-0.01, 0.01, 2), True)
        t += rule.estimate_interval
    assert monitor.verdict(t, 100, t) is LocatingVerdict.LOCATED
    assert monitor.verdict(t, rule.min_samples - 1, t) is LocatingVerdict.CONTINUE
    np.testing.assert_allclose(monitor.latest(), [2.0, 3.0], atol=0.01)


def test_wandering_or_failed_estimates_do_not_stabilise():
    rule = StabilisationRule(min_samples=30, window=5, tolerance=0.05, estimate_interval=0.1,
                             lost_timeout=1.0, max_duration=10.0)
    monitor = StabilisationMonitor(rule)
    monitor.start(0.0)
    for i in range(2 * rule.window):
        monitor.record(np.array([0.1 * i, 0.0]), True)  # moves 0.1 per estimate
    assert not monitor.stabilised(100)
    for _ in range(rule.window - 1):
        monitor.record(np.zeros(2), True)
    monitor.record(np.zeros(2), False)  # a failure breaks the run
    assert not monitor.stabilised(100) and monitor.latest() is None
    for _ in range(rule.window):
        monitor.record(np.zeros(2), True)
    assert monitor.stabilised(100)


def test_lost_and_timed_out():
    rule = StabilisationRule(min_samples=30, window=5, tolerance=0.05, estimate_interval=0.1,
                             lost_timeout=1.0, max_duration=10.0)
    monitor = StabilisationMonitor(rule)
    monitor.start(5.0)
    assert monitor.verdict(5.0 + rule.lost_timeout, 100, 5.0) is LocatingVerdict.LOST
    assert monitor.verdict(5.0 + rule.max_duration, 100, 5.0 + rule.max_duration) is LocatingVerdict.TIMED_OUT
    assert monitor.verdict(6.0, 100, 5.9) is LocatingVerdict.CONTINUE

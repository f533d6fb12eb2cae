"""Register, least-squares estimate (Eq. 19) and stabilisation rule of controllers.locating.

The estimate's tests run on both implementations of Eq. 19: the readable reference
(``estimate_target``, scipy's least_squares) and the compiled ``fit_target`` the control
step runs.
"""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from controllers.locating import (
    CONTINUE,
    LOCATED,
    LOST,
    MIN_SPREAD_FRACTION,
    TIMED_OUT,
    StabilisationRule,
    append_sensing,
    append_sensing_numpy,
    estimate_target,
    fit_target,
    latest_estimate,
    locating_verdict,
    record_estimate,
    record_estimate_kernel,
    verdict_kernel,
)
from controllers.signal_model import gaussian_signal, make_signal, noise_sigma_from_psnr

PEAK, WIDTH, RS = 1.0, 0.5, 1.0
SIGMA = noise_sigma_from_psnr(PEAK, 10.5)


def _disc_samples(target, n, rng, noise=SIGMA / 3):
    radius = RS * np.sqrt(rng.uniform(0, 1, n))
    angle = rng.uniform(0, 2 * np.pi, n)
    positions = target + np.column_stack([radius * np.cos(angle), radius * np.sin(angle)])
    values = gaussian_signal(np.linalg.norm(positions - target, axis=1), PEAK, WIDTH, RS) + rng.normal(0, noise, n)
    return positions, values


def kernel_estimate(positions, values, peak, width, rs, start=None, only_start=False):
    """``estimate_target``'s interface over the compiled ``fit_target``."""
    positions = np.ascontiguousarray(np.asarray(positions, dtype=float).reshape(-1, 2))
    values = np.ascontiguousarray(np.asarray(values, dtype=float).reshape(-1))
    if positions.shape[0] != values.shape[0]:
        return np.zeros(2), False
    has = start is not None
    s0, s1 = (float(start[0]), float(start[1])) if has else (0.0, 0.0)
    ok, y0, y1, f0, f1 = fit_target(positions, values, values.shape[0], make_signal(peak, width, rs), has, s0, s1,
                                    MIN_SPREAD_FRACTION, np.empty(10), only_start)
    return (np.array([y0, y1]), bool(ok)) if ok else (np.array([f0, f1]), False)


FITS = pytest.mark.parametrize("estimate_target", [estimate_target, kernel_estimate], ids=["scipy", "kernel"])


def test_register_appends_sensing_agents_finite_rows_only():
    rng = np.random.default_rng(0)
    positions, values = rng.normal(size=(10, 2)), rng.normal(size=10)
    positions[3, 1] = np.nan
    values[5] = np.inf
    status = np.array([1, 0, 1, 1, 0, 1, 1, 0, 0, 1], dtype=np.int8)
    for append in (append_sensing_numpy, append_sensing):
        reg_pos, reg_val, contributed = np.zeros((20, 2)), np.zeros(20), np.zeros(10, dtype=bool)
        n_sensing, size = append(status, 2, 8, positions, values, reg_pos, reg_val, 4, contributed)
        assert n_sensing == 3 + 1  # agents 2, 3, 5, 6 are at b = 1
        assert size == 4 + 2       # 3 (NaN position) and 5 (infinite value) add no sample
        np.testing.assert_array_equal(reg_pos[4:6], positions[[2, 6]])
        np.testing.assert_array_equal(reg_val[4:6], values[[2, 6]])
        np.testing.assert_array_equal(np.flatnonzero(contributed), [2, 3, 5, 6])


@FITS
@pytest.mark.parametrize("seed", range(5))
def test_least_squares_recovers_target(seed, estimate_target):
    rng = np.random.default_rng(seed)
    target = rng.uniform(-5, 5, 2)
    positions, values = _disc_samples(target, 200, rng)
    estimate, ok = estimate_target(positions, values, PEAK, WIDTH, RS)
    assert ok
    # Measured max error 0.036 over 200 such trials.
    assert np.linalg.norm(estimate - target) < 0.1


@FITS
def test_least_squares_from_one_side_of_the_target(estimate_target):
    rng = np.random.default_rng(7)
    positions, values = _disc_samples(np.zeros(2), 300, rng)
    east = positions[:, 0] > 0.0  # a swarm arriving from one side only
    estimate, ok = estimate_target(positions[east], values[east], PEAK, WIDTH, RS)
    assert ok and np.linalg.norm(estimate) < 0.1


@FITS
def test_degenerate_registers_fail_cleanly(estimate_target):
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
    for fit in (estimate_target, kernel_estimate):
        _check_estimate(fit, positions, values)


def _check_estimate(fit, positions, values):
    estimate, ok = fit(positions, values, PEAK, WIDTH, RS)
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
    for fit in (estimate_target, kernel_estimate):
        estimate, ok = fit(positions, values, PEAK, WIDTH, RS)
        assert np.all(np.isfinite(estimate))
        if ok:
            assert np.min(np.linalg.norm(positions - estimate, axis=1)) < RS


RULE = StabilisationRule(min_samples=30, window=5, tolerance=0.05, estimate_interval=0.1, lost_timeout=1.0,
                         max_duration=10.0)


class Monitor:
    """One swarm's monitor arrays (swarm 0 of 1), with the numpy or the compiled functions."""

    def __init__(self, compiled: bool, start: float = 0.0):
        self.recent, self.count = np.zeros((1, RULE.window, 2)), np.zeros(1, dtype=np.int64)
        self.next, self.start, self.compiled = np.zeros(1, dtype=np.int64), start, compiled

    def record(self, y, ok):
        if self.compiled:
            record_estimate_kernel(self.recent, self.count, self.next, 0, float(y[0]), float(y[1]), ok)
        else:
            record_estimate(self.recent, self.count, self.next, 0, np.asarray(y, dtype=float), ok)

    def verdict(self, t, size, last_seen):
        if self.compiled:
            return verdict_kernel(t, size, self.recent, self.count, 0, last_seen, self.start, RULE.min_samples,
                                  RULE.tolerance, RULE.lost_timeout, RULE.max_duration)
        return locating_verdict(t, size, self.recent[0], int(self.count[0]), last_seen, self.start, RULE)

    def latest(self):
        return latest_estimate(self.recent, self.count, self.next, 0)


MONITORS = pytest.mark.parametrize("compiled", [False, True], ids=["numpy", "kernel"])


@MONITORS
def test_stabilises_after_window_of_agreeing_estimates(compiled):
    monitor = Monitor(compiled)
    rng = np.random.default_rng(0)
    t = 0.0
    for i in range(RULE.window):
        assert monitor.verdict(t, 100, t) == CONTINUE
        monitor.record(np.array([2.0, 3.0]) + rng.uniform(-0.01, 0.01, 2), True)
        t += RULE.estimate_interval
    assert monitor.verdict(t, 100, t) == LOCATED
    assert monitor.verdict(t, RULE.min_samples - 1, t) == CONTINUE
    np.testing.assert_allclose(monitor.latest(), [2.0, 3.0], atol=0.01)


@MONITORS
def test_wandering_or_failed_estimates_do_not_stabilise(compiled):
    monitor = Monitor(compiled)
    for i in range(2 * RULE.window):
        monitor.record(np.array([0.1 * i, 0.0]), True)  # moves 0.1 per estimate
    assert monitor.verdict(0.0, 100, 0.0) == CONTINUE
    for _ in range(RULE.window - 1):
        monitor.record(np.zeros(2), True)
    monitor.record(np.zeros(2), False)  # a failure breaks the run
    assert monitor.verdict(0.0, 100, 0.0) == CONTINUE and monitor.latest() is None
    for _ in range(RULE.window):
        monitor.record(np.zeros(2), True)
    assert monitor.verdict(0.0, 100, 0.0) == LOCATED


@MONITORS
def test_lost_and_timed_out(compiled):
    monitor = Monitor(compiled, start=5.0)
    assert monitor.verdict(5.0 + RULE.lost_timeout, 100, 5.0) == LOST
    assert monitor.verdict(5.0 + RULE.max_duration, 100, 5.0 + RULE.max_duration) == TIMED_OUT
    assert monitor.verdict(6.0, 100, 5.9) == CONTINUE


# -- when Eq. 19 is solved: every estimate_interval, or only on fresh data (locating.fresh_data) --------
def _frozen_register_run(fresh: bool, compiled: bool = True, new_sample_at: float | None = None, locate=None):
    """A swarm of 8 at (5, 5) that starts locating at t = 0 over a register of 60 samples of a
    target at (5.2, 5.1), then no agent at b = 1 (nothing more is added), stepped every 0.05:
    the monitor's estimates counted after each step, until the phase ends. ``new_sample_at``:
    one agent at b = 1 for that one step (one sample added)."""
    import dataclasses

    from controllers import reference, step
    from controllers.state import LOCATING, make_params, new_state
    from swarmsim.config import SimConfig, apply_preset
    from swarmsim.loop.simulation import filter_params

    cfg = apply_preset(SimConfig(), "paper")
    locating = dataclasses.replace(cfg.locating, window=5, fresh_data=fresh)
    s_ = cfg.sensor
    from controllers.signal_model import PROFILES

    p = make_params(np.zeros(8, dtype=np.int64), np.array([[0.0, 0.0, 10.0, 10.0]]), cfg.swarm, cfg.search, locating,
                    filter_params(cfg), s_.peak, s_.width, s_.rs, PROFILES[s_.profile])
    st = new_state(p)._replace(rand=np.random.default_rng(0).random(64))  # the return to search draws 2
    rng = np.random.default_rng(1)
    positions = np.array([5.0, 5.0]) + rng.uniform(-0.5, 0.5, (8, 2))
    (step.start_locating if compiled else reference._start_locating)(0, 0.0, positions, p, st)
    samples, values = _disc_samples(np.array([5.2, 5.1]), 60, rng)
    st.reg_pos[0, :60], st.reg_val[0, :60], st.reg_size[0] = samples, values, 60
    st.contributed[:] = True
    st.kalman_f[:] = 0.5
    if locate is None:
        locate = step.locate if compiled else (lambda s, t, x, p, st: reference._locate(s, t, x, p, st,
                                                                                        reference.scipy_fit))
    counts, t = [], 0.0
    while st.phase[0] == LOCATING and t < 3.0:
        t = round(t + 0.05, 10)
        st.status_b[:] = 0
        if new_sample_at is not None and abs(t - new_sample_at) < 1e-9:
            st.status_b[3] = 1
        locate(0, t, positions, p, st)
        counts.append(int(st.mon_count[0]))
    return counts, int(st.n_registered[0]), t


@MONITORS
def test_a_register_no_agent_adds_to_stabilises_only_without_fresh_data(compiled):
    """Without fresh_data an unchanged register is solved every 0.1 (at 0.1, 0.2, 0.35, 0.45, 0.55 on
    the grid of 0.05 steps) and its equal answers fill the window of 5: registered at t = 0.55.
    With it, only the first solution is made (the register grew from empty), and the phase ends
    lost at the 1.0 without a sensing agent; one sample added at t = 0.3 gives one more estimate at
    the next solution time (0.35), no more, and the phase ends lost 1.0 after that sample. Catches the rule not
    applied, a register size compared with >= (no sample added still counts as fresh), and the
    size at the last solution never recorded (every solution after the first then counts)."""
    counts, registered, t = _frozen_register_run(False, compiled)
    assert registered == 1 and t == pytest.approx(0.55) and counts == [0, 1, 1, 2, 2, 2, 3, 3, 4, 4, 5]
    counts, registered, t = _frozen_register_run(True, compiled)
    assert registered == 0 and t == pytest.approx(1.0) and max(counts) == 1
    counts, registered, t = _frozen_register_run(True, compiled, new_sample_at=0.3)
    assert registered == 0 and t == pytest.approx(1.3) and counts[:7] == [0, 1, 1, 1, 1, 1, 2] and max(counts) == 2


def test_planted_defect_fresh_data_compared_with_at_least():
    from controllers import step as step_module
    from test_oracle import compile_variant

    variant = compile_variant(step_module, [("size > st.fit_size[s] or not p.fresh_data",
                                             "size >= st.fit_size[s] or not p.fresh_data")], fresh=("locate",))
    counts, registered, _ = _frozen_register_run(True, locate=variant.locate)
    assert registered == 1 and max(counts) > 1

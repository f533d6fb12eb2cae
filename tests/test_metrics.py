"""Each metric of swarmsim.analysis.metrics on hand-made registration lists, the numbers written
here. Each test names the wrong implementation it catches."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controllers.controller import Registration
from swarmsim.analysis.metrics import SCALAR_METRICS, compute_metrics, count_duplicates
from swarmsim.sweeps.tasks import RESULT_COLUMNS, SUMMARY_METRICS

R = Registration
TWO_TARGETS = np.array([[1.0, 1.0], [5.0, 5.0]])
# Swarm 0 registers at 2 and 7, swarm 1 at 3; the last one is false.
THREE = [R(2.0, 0, 1.1, 1.0), R(3.0, 1, 5.0, 5.2), R(7.0, 0, 9.0, 9.0)]


def test_avg_time_is_per_swarm():
    """Intervals 2 - 0, 3 - 0 (swarm 1's first) and 7 - 2: mean 10/3. Catches intervals taken from
    the previous registration of any swarm (2, 1, 4: mean 7/3)."""
    m = compute_metrics(THREE, TWO_TARGETS, 1.0, elapsed=10.0)
    assert m.avg_time == pytest.approx(10.0 / 3.0)


def test_time_per_registration_is_the_run_over_registrations():
    """10 time units of run over 3 registrations. Catches the last registration's time (7/3)."""
    m = compute_metrics(THREE, TWO_TARGETS, 1.0, elapsed=10.0)
    assert m.time_per_registration == pytest.approx(10.0 / 3.0)
    assert math.isnan(compute_metrics(THREE, TWO_TARGETS, 1.0).time_per_registration)  # no duration given


def test_time_last_per_registration_ignores_the_tail():
    """The last registration (t = 7) over 3: 7/3, whatever the run's duration. Catches the
    duration (10/3) or the first registration's time (2/3)."""
    for elapsed in (7.5, 10.0, 50.0):
        m = compute_metrics(THREE, TWO_TARGETS, 1.0, elapsed=elapsed)
        assert m.time_last_per_registration == pytest.approx(7.0 / 3.0)
    # Registrations out of order in the list: still the latest time.
    m = compute_metrics(THREE[::-1], TWO_TARGETS, 1.0, elapsed=10.0)
    assert m.time_last_per_registration == pytest.approx(7.0 / 3.0)


def test_no_registration_leaves_every_time_undefined():
    m = compute_metrics([], TWO_TARGETS, 1.0, elapsed=10.0, arena_size=10.0)
    for name in ("avg_time", "avg_error", "false_register_pct", "time_per_registration",
                 "time_last_per_registration", "time_all_found"):
        assert math.isnan(getattr(m, name)), name
    assert (m.registered, m.true_found, m.duplicates, m.found_fraction) == (0, 0, 0, 0.0)


def test_time_all_found_is_the_registration_that_completed_the_targets():
    """Targets A, B: A at 2, A again at 3 (a duplicate), a false one at 5, B at 6, A once more at 8:
    6.0. Catches the time at which M registrations were true (3.0: two of them on A), and the
    last registration's time (8.0)."""
    regs = [R(2.0, 0, 1.1, 1.0), R(3.0, 1, 0.9, 1.0), R(5.0, 0, 9.0, 9.0), R(6.0, 1, 5.1, 5.0),
            R(8.0, 0, 1.0, 1.2)]
    m = compute_metrics(regs, TWO_TARGETS, 1.0, elapsed=9.0)
    assert m.time_all_found == 6.0
    assert m.true_found == 2 and m.found_fraction == 1.0
    # B never found: the run ended first.
    m = compute_metrics(regs[:3], TWO_TARGETS, 1.0, elapsed=9.0)
    assert math.isnan(m.time_all_found)
    assert m.found_fraction == 0.5


def test_found_fraction_is_true_targets_over_targets():
    """3 targets, 2 found: 2/3. Catches registrations over targets (3/3) and the duplicate-inflated count."""
    targets = np.array([[1.0, 1.0], [5.0, 5.0], [8.0, 2.0]])
    regs = [R(1.0, 0, 1.0, 1.1), R(2.0, 0, 1.1, 1.0), R(4.0, 0, 5.2, 5.0)]
    m = compute_metrics(regs, targets, 1.0, elapsed=5.0)
    assert m.found_fraction == pytest.approx(2.0 / 3.0)


def test_two_registrations_near_one_target_are_one_duplicate():
    targets = np.array([[5.0, 5.0], [8.0, 8.0]])
    regs = [R(1.0, 0, 5.1, 5.0), R(2.0, 0, 4.9, 5.1)]
    assert compute_metrics(regs, targets, 1.0).duplicates == 1
    # A false register (not within r_s of any target) is no duplicate.
    regs.append(R(3.0, 0, 1.0, 1.0))
    m = compute_metrics(regs, targets, 1.0)
    assert (m.duplicates, m.false_registers) == (1, 1)
    # Three on one target: two duplicates.
    regs.append(R(4.0, 0, 5.0, 4.8))
    assert compute_metrics(regs, targets, 1.0).duplicates == 2


def test_duplicates_come_from_a_maximum_matching_not_from_nearest_targets():
    """A = (5, 5), B = (6.5, 5), r_s = 1. Registration 1 at (5.7, 5) is within r_s of both (0.7 from
    A, its nearest, 0.8 from B); registration 2 at (4.8, 5) only of A. The matching places 1 on B
    and 2 on A: no duplicate. Catches "non-false registrations less distinct nearest targets" (1)."""
    targets = np.array([[5.0, 5.0], [6.5, 5.0]])
    regs = [R(1.0, 0, 5.7, 5.0), R(2.0, 0, 4.8, 5.0)]
    assert compute_metrics(regs, targets, 1.0).duplicates == 0
    assert count_duplicates(np.array([[5.7, 5.0], [4.8, 5.0]]), targets, 1.0) == 0
    # An edge is a distance < r_s: (5, 5.5) is exactly r_s from (5, 6.5), so it can only share (5, 5).
    assert count_duplicates(np.array([[5.0, 5.0], [5.0, 5.5]]), np.array([[5.0, 5.0], [5.0, 6.5]]), 1.0) == 1
    assert count_duplicates(np.zeros((0, 2)), targets, 1.0) == 0
    assert count_duplicates(np.array([[5.0, 5.0]]), np.zeros((0, 2)), 1.0) == 0


def test_wall_band_and_interior_found_rates():
    """Arena [0, 10]^2, r_s = 1. Wall band (< 1 from a wall): (0.5, 5) found, (9.2, 9.5) not: 50%.
    Interior: (5, 5), (1.2, 5) and (1.0, 7) (exactly r_s from the wall, so not in the band) found,
    (3, 4) not: 75%. Catches a band of <= r_s (then 66.7% both), a band of 2 r_s, a band
    measured from the arena centre, and the rates swapped."""
    targets = np.array([[0.5, 5.0], [9.2, 9.5], [5.0, 5.0], [1.2, 5.0], [3.0, 4.0], [1.0, 7.0]])
    regs = [R(1.0, 0, 0.6, 5.0), R(2.0, 0, 5.0, 5.1), R(3.0, 0, 1.2, 4.9), R(3.5, 0, 1.0, 7.1)]
    m = compute_metrics(regs, targets, 1.0, elapsed=4.0, arena_size=10.0)
    assert m.true_found == 4
    assert m.wall_band_found_pct == pytest.approx(50.0)
    assert m.interior_found_pct == pytest.approx(75.0)
    # No target in the band: that rate is undefined, not 0.
    m = compute_metrics(regs[1:], targets[2:], 1.0, elapsed=4.0, arena_size=10.0)
    assert math.isnan(m.wall_band_found_pct) and m.interior_found_pct == pytest.approx(75.0)
    # No arena given: no split.
    m = compute_metrics(regs, targets, 1.0, elapsed=4.0)
    assert math.isnan(m.wall_band_found_pct) and math.isnan(m.interior_found_pct)


def test_every_scalar_metric_is_a_sweep_column_and_summarised():
    metrics = compute_metrics(THREE, TWO_TARGETS, 1.0, elapsed=10.0, arena_size=10.0).scalars()
    assert list(metrics) == list(SCALAR_METRICS)
    assert set(SCALAR_METRICS) <= set(RESULT_COLUMNS) and set(SCALAR_METRICS) <= set(SUMMARY_METRICS)
    for name, value in metrics.items():
        assert type(value) is RESULT_COLUMNS[name], name


def test_run_trial_and_the_run_summary_carry_the_new_metrics():
    from swarmsim.config import SimConfig
    from swarmsim.loop.simulation import Simulation, run_trial
    from swarmsim.ui.run import summary_dict

    cfg = SimConfig(arena_size=10.0, n_agents=8, n_swarms=1, n_targets=3, duration=3.0)
    out = run_trial(cfg, 0)
    assert list(out["metrics"]) == list(SCALAR_METRICS)
    result = Simulation(cfg, 0).run()
    summary = summary_dict(result, cfg)["metrics"]
    for name in SCALAR_METRICS:
        assert name in summary, name
        want = out["metrics"][name]
        assert summary[name] == (None if isinstance(want, float) and math.isnan(want) else want), name

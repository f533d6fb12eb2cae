"""End to end (issue 3): one swarm of 8 finds targets in a 10 x 10 arena."""

import numpy as np
import pytest

from swarmsim.config import SimConfig
from swarmsim.loop.simulation import Simulation

E2E = SimConfig(arena_size=10.0, n_agents=8, n_swarms=1, n_targets=3, duration=100.0)


@pytest.fixture(scope="module")
def e2e_result():
    return Simulation(E2E, seed=0).run()


def test_finds_targets_accurately(e2e_result):
    m = e2e_result.metrics
    assert m.true_found >= 2
    assert m.false_registers == 0
    errors = [np.min(np.linalg.norm(e2e_result.targets - [r["x"], r["y"]], axis=1)) for r in m.registrations]
    assert max(errors) < 0.3, errors


def test_registered_target_never_registered_again(e2e_result):
    """Each true target is behind at most one registration. Eq. 20's subtraction *or* the duplicate
    guard can keep this (it passes with Eq. 20 deleted); tests/test_equations.py checks Eq. 20 alone."""
    targets = e2e_result.targets
    nearest = [int(np.argmin(np.linalg.norm(targets - [r["x"], r["y"]], axis=1)))
               for r in e2e_result.metrics.registrations if not r["false"]]
    assert len(nearest) == len(set(nearest))


def test_run_ends_when_all_targets_found(e2e_result):
    m = e2e_result.metrics
    assert m.true_found == E2E.n_targets  # this seed finds all three, so the run must end early
    assert e2e_result.sim_time < E2E.duration
    assert e2e_result.sim_time == pytest.approx(max(r["time"] for r in m.registrations) + E2E.control_dt, abs=1e-9)


def test_metrics_follow_section_5():
    """avg_time uses each swarm's own previous registration; false ones are excluded from the error."""
    from controllers.controller import Registration
    from swarmsim.analysis.metrics import compute_metrics

    targets = np.array([[1.0, 1.0], [5.0, 5.0]])
    regs = [Registration(2.0, 0, 1.1, 1.0), Registration(3.0, 1, 5.0, 5.2), Registration(7.0, 0, 9.0, 9.0)]
    m = compute_metrics(regs, targets, sensing_radius=1.0)
    assert m.avg_time == pytest.approx((2.0 + 3.0 + 5.0) / 3)
    assert m.avg_error == pytest.approx((0.1 + 0.2) / 2)
    assert m.false_register_pct == pytest.approx(100 / 3)
    assert (m.registered, m.true_found, m.false_registers) == (3, 2, 1)

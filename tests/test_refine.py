"""Registration that never double-counts, and overlapping targets resolved (the default preset's
``locating.refine`` and ``locating.multi_target``; controllers.step.settle_registration).

- Two targets 1.2 apart (within 2 r_s: their discs overlap): both are registered, each once.
  A refinement that took the second target for an imprecise first registration (as one that
  compared one target against two on the readings with the first's model added back did,
  before it was measured) would move the first registration onto the second and lose it.
- A first estimate deliberately 0.8 off the target: the target is registered once, and its
  estimate improves. Without refinement Eq. 20 subtracts the wrong model, its residual is
  detected again and registered a second time (a duplicate).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from swarmsim.config import LocatingParams, SimConfig, StartParams
from swarmsim.loop.simulation import Simulation

PAIR = ((5.0, 5.0), (6.2, 5.0))
ONE = ((5.0, 5.0),)
BASE = SimConfig(arena_size=10.0, n_agents=8, n_swarms=1, n_targets=0, duration=40.0)
AWAY = (3.0, 5.0)  # the swarm starts 2 west, so it arrives with settled filters, as in a search


def _config(targets, centre, **locating) -> SimConfig:
    return dataclasses.replace(BASE, start=StartParams(centres=(centre,), targets=targets),
                               locating=dataclasses.replace(LocatingParams(), **locating))


def _run(cfg: SimConfig, seed: int, misregistered: tuple[float, float] | None = None):
    sim = Simulation(cfg, seed)
    if misregistered is not None:  # a registration made before the run, 0.8 off the target
        st = sim.own_controller.state
        st.registered[0] = misregistered
        st.reg_time[0], st.reg_swarm[0] = 0.0, 0
        st.n_registered[0] = 1
        st.reg_version[0] += 1
    result = sim.run()
    return result, result.metrics


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_two_targets_1_2_apart_are_both_registered_each_once(seed):
    result, m = _run(_config(PAIR, AWAY), seed)
    assert m.true_found == 2, [(r.x, r.y) for r in result.registrations]
    assert m.duplicates == 0 and m.false_registers == 0
    errors = sorted(float(np.min(np.linalg.norm(np.array(PAIR) - [r.x, r.y], axis=1))) for r in result.registrations)
    assert max(errors) < 0.3, errors


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_first_estimate_0_8_off_is_refined_not_registered_again(seed):
    result, m = _run(_config(ONE, AWAY), seed, misregistered=(5.8, 5.0))
    assert m.registered == 1, [(r.x, r.y) for r in result.registrations]
    error = float(np.hypot(result.registrations[0].x - 5.0, result.registrations[0].y - 5.0))
    assert error < 0.3, error  # from 0.8


def test_without_refinement_the_residual_of_a_wrong_estimate_is_registered_again():
    """The planted defect: refinement off (and the 0.5 duplicate guard cannot stop a re-detection 0.8
    away): the target ends up registered twice, its first registration still 0.8 off."""
    twice = 0
    for seed in (0, 1, 2):
        result, m = _run(_config(ONE, AWAY, refine=False, multi_target=False), seed, misregistered=(5.8, 5.0))
        twice += m.registered >= 2
    assert twice >= 2

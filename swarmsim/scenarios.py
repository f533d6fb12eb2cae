"""Named set-ups for ``python -m swarmsim.run --scenario NAME``.

Each scenario is a base configuration; explicit CLI flags still override its values.
"""

from __future__ import annotations

import dataclasses
from typing import Callable

from swarmsim.config import SearchParams, SensorParams, SimConfig, StartParams, SwarmParams


def paper_case1() -> SimConfig:
    """The paper's case 1: arena 20, 32 agents in 4 swarms (divide), 20 targets, 50 time units."""
    return SimConfig()


def paper_case2() -> SimConfig:
    """The paper's case 2: as case 1 with 5 targets and 200 time units."""
    return SimConfig(n_targets=5, duration=200.0)


def flyover() -> SimConfig:
    """Figure 9: N = 24, r_s = 1.5 and a swarm of diameter about 13.5 > 4 r_s (Eq. 22 violated).

    C_r = 5, l_r = 0.7 (C_a = l_a = 1) give D = 13.3 ± 0.5 for 24 agents (measured: see
    tests/test_scenarios.py). The swarm starts left of the arena centre heading east with no
    Lévy turn during the run, and flies over the single target at the centre: fewer than 25%
    of its agents are ever inside the target's disc at once, so it never detects it.
    """
    return SimConfig(
        arena_size=40.0, n_agents=24, n_swarms=1, n_targets=1, duration=15.0,
        swarm=SwarmParams(C_r=5.0, l_r=0.7),
        search=SearchParams(policy="roam", min_flight=1000.0),
        sensor=SensorParams(rs=1.5),
        start=StartParams(centres=((6.0, 20.0),), heading_deg=0.0, targets=((22.0, 20.0),)),
    )


SCENARIOS: dict[str, Callable[[], SimConfig]] = {
    "case1": paper_case1,
    "case2": paper_case2,
    "flyover": flyover,
}

"""Named set-ups for ``python -m swarmsim.run --scenario NAME``.

Each scenario is a base configuration; explicit CLI flags still override its values.
"""

from __future__ import annotations

from typing import Callable

from swarmsim.config import SearchParams, SensorParams, SimConfig, StartParams, SwarmParams, apply_preset


def paper_case1() -> SimConfig:
    """The paper's case 1: arena 20, 32 agents in 4 swarms (divide), 20 targets, 50 time units."""
    return SimConfig()


def paper_case2() -> SimConfig:
    """The paper's case 2: as case 1 with 5 targets and 200 time units."""
    return SimConfig(n_targets=5, duration=200.0)


def flyover() -> SimConfig:
    """Figure 9: N = 24, r_s = 1.5 and a swarm of diameter about 13.5 > 4 r_s (Eq. 22 violated).

    C_r = 10, l_r = 0.9 (C_a = l_a = 1, alignment C_o = 0.2 and heading gain 2, pinned here)
    give D = 13.0-13.8 (mean 13.45) for 24 agents as the swarm passes the target (seeds 0-5;
    tests/test_scenarios.py; the swarm is still widening slowly, 12.2-14.5 while its centre is
    within 5 of the target). The swarm starts near the west wall heading east with
    no Lévy turn during the run, 22 units before the target, so it has spread out when it
    flies over it (t = 11.6): fewer than 25% of its agents (at most 3 of 24) are ever inside
    the target's disc at once, so it never detects it. The run ends (t = 14) before the swarm
    reaches the east wall's turning margin. The algorithm is the paper's (the ``paper`` preset),
    as Section 6 is about it: our own rules (homing in on sensing agents above all) exist to
    detect exactly such targets.
    """
    return apply_preset(SimConfig(
        arena_size=40.0, n_agents=24, n_swarms=1, n_targets=1, duration=14.0,
        swarm=SwarmParams(C_r=10.0, l_r=0.9, C_a=1.0, l_a=1.0, C_o=0.2, heading_gain=2.0),  # pinned: D depends on them
        search=SearchParams(policy="roam", min_flight=1000.0),
        sensor=SensorParams(rs=1.5),
        start=StartParams(centres=((4.0, 20.0),), heading_deg=0.0, targets=((26.0, 20.0),)),
    ), "paper")


SCENARIOS: dict[str, Callable[[], SimConfig]] = {
    "case1": paper_case1,
    "case2": paper_case2,
    "flyover": flyover,
}

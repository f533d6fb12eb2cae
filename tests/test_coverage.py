"""Coverage memory and the searching rules that read it (controllers.coverage, controllers.search).

Each rule on hand-made maps, with the wrong implementation it would catch named in the test.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from controllers.coverage import (band_uncovered, cell_of, mark_coverage, ray_uncovered, region_cell_mask,
                                 wall_leg_uncovered)
from swarmsim.config import SearchParams, SimConfig
from swarmsim.loop.simulation import Simulation
from swarmsim.presets import PRESETS

ARENA = np.array([0.0, 0.0, 10.0, 10.0])


def test_cells_are_floor_of_position_over_cell_and_clipped():
    assert cell_of(0.0, 0.0, ARENA, 1.0, 10) == (0, 0)
    assert cell_of(3.99, 7.01, ARENA, 1.0, 10) == (3, 7)        # floor, not round
    assert cell_of(10.0, -0.5, ARENA, 1.0, 10) == (9, 0)        # the edge and beyond stay on the map
    assert cell_of(5.0, 5.0, ARENA, 2.0, 5) == (2, 2)


def test_marking_covers_each_working_agents_cell_in_its_own_swarms_map_and_counts_region_cells():
    starts = np.array([0, 2, 4])
    positions = np.array([[0.5, 0.5], [0.6, 0.4], [9.5, 9.5], [5.5, 5.5]])
    working = np.array([True, True, True, False])
    coverage = np.zeros((2, 10, 10), dtype=bool)
    regions = np.array([[0, 0, 5, 10], [5, 0, 10, 10]], dtype=float)
    mask = region_cell_mask(regions, ARENA, 1.0, 10)
    counted = np.zeros(2, dtype=np.int64)
    mark_coverage(positions, starts, working, ARENA, 1.0, coverage, mask, counted)
    assert coverage[0, 0, 0] and coverage[0].sum() == 1            # two agents, one cell: counted once
    assert coverage[1, 9, 9] and coverage[1].sum() == 1            # the failed agent marks nothing
    assert not coverage[0, 9, 9]                                   # maps are per swarm
    np.testing.assert_array_equal(counted, [1, 1])
    mark_coverage(positions, starts, working, ARENA, 1.0, coverage, mask, counted)
    np.testing.assert_array_equal(counted, [1, 1])                 # a covered cell is not counted again


def test_a_ray_counts_the_uncovered_cells_it_crosses_inside_the_region_once_each():
    coverage = np.zeros((1, 10, 10), dtype=bool)
    coverage[0, 3, 0] = True
    # From (0.5, 0.5) along +x for 5: cells x = 1..5 at row 0 (the start cell is not crossed), x = 3 covered.
    assert ray_uncovered(coverage, 0, 0.5, 0.5, 1.0, 0.0, 5.0, ARENA, ARENA, 1.0) == 4
    # The region ends at x = 3: the flight's cells beyond it do not count.
    assert ray_uncovered(coverage, 0, 0.5, 0.5, 1.0, 0.0, 5.0, np.array([0.0, 0.0, 3.0, 10.0]), ARENA, 1.0) == 2
    # Straight out of it: only the first half-cell sample, on the edge, is in (the start cell).
    assert ray_uncovered(coverage, 0, 0.5, 0.5, -1.0, 0.0, 5.0, ARENA, ARENA, 1.0) == 1


def test_the_band_ahead_along_a_wall_is_the_row_of_cells_next_to_it():
    coverage = np.zeros((1, 10, 10), dtype=bool)
    coverage[0, :4, 0] = True              # the south wall's band (row 0) covered for x < 4
    # Side 1 is ymin (the south wall); along x from 2.0: +x reaches x = 4 .. after two covered cells.
    assert band_uncovered(coverage, 0, 1, 2.0, 1.0, 3, ARENA, ARENA, 1.0) == 1   # cells 2, 3 covered; 4 not
    assert band_uncovered(coverage, 0, 1, 2.0, -1.0, 3, ARENA, ARENA, 1.0) == 0  # cells 1, 0 covered, then the end
    coverage[0, 0, 9] = True
    assert band_uncovered(coverage, 0, 3, 0.5, 1.0, 1, ARENA, ARENA, 1.0) == 1   # ymax's band is row 9, not row 0
    # xmin's band at y 9.5: (0, 9) covered, then the end
    assert band_uncovered(coverage, 0, 0, 9.5, 1.0, 3, ARENA, ARENA, 1.0) == 0


def test_a_flight_reaching_a_wall_scores_the_band_it_would_then_follow():
    """A flight of 8 from (5, 3) heading south reaches the south wall after 3 and has 5 left: it
    scores the uncovered band cells within 5 of x = 5 on the better side. Catches counting the
    whole band (no length left), the nearer side only, the hit point's wrong coordinate, and a
    region side that is not an arena wall counted as one."""
    coverage = np.zeros((1, 10, 10), dtype=bool)
    coverage[0, 5:, 0] = True                 # the band east of x = 5 covered
    walls = np.array([True, True, True, True])
    assert wall_leg_uncovered(coverage, 0, 5.0, 3.0, 0.0, -1.0, 8.0, ARENA, walls, ARENA, 1.0) == 5  # west: 4..0
    coverage[0, :5, 0] = True
    assert wall_leg_uncovered(coverage, 0, 5.0, 3.0, 0.0, -1.0, 8.0, ARENA, walls, ARENA, 1.0) == 0  # all covered
    coverage[0, :, 0] = False
    assert wall_leg_uncovered(coverage, 0, 5.0, 3.0, 0.0, -1.0, 5.0, ARENA, walls, ARENA, 1.0) == 2  # 2 left: 2 cells
    assert wall_leg_uncovered(coverage, 0, 5.0, 3.0, 0.0, -1.0, 2.5, ARENA, walls, ARENA, 1.0) == 0  # ends before
    assert wall_leg_uncovered(coverage, 0, 5.0, 3.0, 0.0, -1.0, 8.0, ARENA, ~walls, ARENA, 1.0) == 0  # a border
    coverage[0, 9, :] = True                  # the east band covered except row 2
    coverage[0, 9, 2] = False
    east = wall_leg_uncovered(coverage, 0, 7.0, 2.5, 1.0, 0.0, 5.0, ARENA, walls, ARENA, 1.0)
    assert east == 1  # hits x = 10 at y = 2.5 with 2 left: north rows 3, 4 covered; south row 2 open, row 1 not


#: The searching phase with every rule of ours off (the centre rule at the walls).
CENTRE_RULE = dict(PRESETS["paper"]["search"], wall_clearance=0.0)


def _walls_run(seed: int, wall_repulsion: float = 0.0, **search) -> tuple[float, int]:
    """The closest any agent's hull came to a wall (its centre's distance less the hull's radius)
    and the number of agent-wall contacts, over a whole case-1 run stepped control step by control step."""
    cfg = dataclasses.replace(SimConfig(), duration=50.0, search=SearchParams(**{**CENTRE_RULE, **search}),
                              swarm=dataclasses.replace(SimConfig().swarm, wall_repulsion=wall_repulsion))
    sim = Simulation(cfg, seed)
    m, d = sim.world.model, sim.world.data
    walls = {m.geom(f"wall_{side}").id for side in ("south", "north", "west", "east")}
    L, radius = cfg.arena_size, float(m.geom_size[m.ngeom - 1, 0])
    closest, contacts = np.inf, 0

    def on_step(s, record):
        nonlocal closest, contacts
        p = record.positions
        closest = min(closest, float(np.min(np.minimum(np.minimum(p[:, 0], L - p[:, 0]),
                                                       np.minimum(p[:, 1], L - p[:, 1])))) - radius)
        for c in d.contact[:d.ncon]:
            contacts += int(c.geom1 in walls or c.geom2 in walls)

    sim.run(on_step=on_step, early_end=False)
    return closest, contacts


def test_outermost_agent_clearance_searches_nearer_the_walls_without_touching_them():
    """With the default preset's wall rules (outermost-agent clearance, wall-following legs, the virtual
    wall) the agents come much nearer the walls than under the centre rule, and never touch them, not
    even while locating a target by a wall (a clearance the reversal overshoot eats, or wall-following
    without its damping, or locating without the virtual wall, would: measured before each was added)."""
    centre_rule = min(_walls_run(seed)[0] for seed in range(3))
    default = SimConfig().search
    for seed in range(3):
        closest, contacts = _walls_run(seed, wall_repulsion=SimConfig().swarm.wall_repulsion,
                                       **dataclasses.asdict(default))
        assert contacts == 0 and closest > 0.02, (seed, closest, contacts)
    clearance = min(_walls_run(seed, wall_clearance=0.4)[0] for seed in range(3))
    assert clearance < 0.5 * centre_rule, (clearance, centre_rule)

"""The searching phase's pieces (Section 3.2): Lévy flight times, region tiling, turning back."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.search import divide_regions, fit_tail_exponent, levy_flight_times, turn_back_inward


@pytest.mark.parametrize("mu", [1.5, 2.5])
@pytest.mark.parametrize("min_flight", [1.0, 0.3])
def test_levy_tail_exponent(mu, min_flight):
    rng = np.random.default_rng(int(mu * 10) + int(min_flight * 100))
    draws = levy_flight_times(rng, mu, min_flight, 100_000)
    assert draws.shape == (100_000,)
    assert np.all(draws >= min_flight)
    assert np.all(np.isfinite(draws))
    # Hill MLE; its standard error is (mu - 1) / sqrt(n) = 0.005 here (measured |error| < 0.01).
    assert fit_tail_exponent(draws, min_flight) == pytest.approx(mu, abs=0.1)


def test_levy_survival_function():
    """P(dt > t) = (t / t_min)^(1 - mu): checked at a few quantiles, not only through the fit."""
    rng = np.random.default_rng(7)
    mu, t_min = 1.5, 1.0
    draws = levy_flight_times(rng, mu, t_min, 100_000)
    for t in (2.0, 5.0, 20.0):
        expected = (t / t_min) ** (1 - mu)
        assert np.mean(draws > t) == pytest.approx(expected, abs=4 * np.sqrt(expected * (1 - expected) / len(draws)))


def test_levy_scalar_and_bad_mu():
    rng = np.random.default_rng(0)
    one = levy_flight_times(rng, 2.0, 1.0)
    assert np.ndim(one) == 0 and one >= 1.0
    for mu in (1.0, 3.0, 0.5, 3.5):
        with pytest.raises(ValueError, match="mu"):
            levy_flight_times(rng, mu, 1.0, 10)


@pytest.mark.parametrize("n_swarms", [1, 2, 4, 8, 16])
@pytest.mark.parametrize("L", [20.0, 7.5])
def test_divide_regions_tile_the_arena(n_swarms, L):
    regions = divide_regions(L, n_swarms)
    assert regions.shape == (n_swarms, 4)
    xmin, ymin, xmax, ymax = regions.T
    assert np.all(xmax > xmin) and np.all(ymax > ymin)
    assert np.all(regions >= 0.0) and np.all(regions <= L)
    areas = (xmax - xmin) * (ymax - ymin)
    np.testing.assert_allclose(areas, L * L / n_swarms, rtol=1e-12)  # equal areas
    assert areas.sum() == pytest.approx(L * L, rel=1e-12)             # that add up to the arena
    # No overlaps: pairwise intersections have zero area (so, with the areas summing to L^2
    # and every region inside the arena, the union is the arena).
    for i in range(n_swarms):
        for j in range(i + 1, n_swarms):
            w = min(xmax[i], xmax[j]) - max(xmin[i], xmin[j])
            h = min(ymax[i], ymax[j]) - max(ymin[i], ymin[j])
            assert max(w, 0.0) * max(h, 0.0) <= 1e-12 * L * L, (i, j)
    # Union = arena, checked directly too: every point of a grid lies in exactly one region
    # (points on shared edges excluded by offsetting the grid).
    g = (np.arange(64) + 0.5) / 64 * L
    px, py = np.meshgrid(g, g)
    pts = np.stack([px.ravel(), py.ravel()], axis=1)
    inside = ((pts[:, None, 0] >= xmin) & (pts[:, None, 0] < xmax) & (pts[:, None, 1] >= ymin) & (pts[:, None, 1] < ymax))
    assert np.all(inside.sum(axis=1) == 1)


def test_divide_regions_layout():
    assert divide_regions(20.0, 1).tolist() == [[0.0, 0.0, 20.0, 20.0]]
    assert divide_regions(20.0, 2).tolist() == [[0.0, 0.0, 10.0, 20.0], [10.0, 0.0, 20.0, 20.0]]
    four = divide_regions(20.0, 4)
    assert four.tolist() == [[0, 0, 10, 10], [10, 0, 20, 10], [0, 10, 10, 20], [10, 10, 20, 20]]


def test_turn_back_inward_flips_only_outward_components_near_edges():
    regions = np.array([[0.0, 0.0, 10.0, 10.0]] * 6)
    margin = np.full(6, 1.0)
    centre = np.array([
        [0.5, 5.0],   # near the west edge
        [0.5, 5.0],   # near the west edge, heading inward already
        [9.5, 9.5],   # near the north-east corner
        [5.0, 5.0],   # well inside
        [5.0, 0.5],   # near the south edge, heading along it
        [9.5, 0.5],   # south-east corner, heading out east and in north
    ])
    heading = np.array([
        [-0.6, 0.8],
        [0.6, 0.8],
        [0.6, 0.8],
        [-1.0, 0.0],
        [1.0, 0.0],
        [0.8, 0.6],
    ])
    expected = np.array([
        [0.6, 0.8],    # x flipped, y untouched
        [0.6, 0.8],    # unchanged
        [-0.6, -0.8],  # both flipped
        [-1.0, 0.0],   # unchanged: not near an edge
        [1.0, 0.0],    # unchanged: no outward component (y = 0 is not outward)
        [-0.8, 0.6],   # only x flipped (y points inward)
    ])
    turned = turn_back_inward(heading, centre, regions, margin)
    np.testing.assert_array_equal(heading, expected)  # in place
    assert turned.tolist() == [True, False, True, False, False, True]
    # Unit headings stay unit.
    np.testing.assert_allclose(np.linalg.norm(heading, axis=1), 1.0)


def test_turn_back_inward_uses_each_swarms_region_and_margin():
    regions = np.array([[0.0, 0.0, 10.0, 10.0], [10.0, 0.0, 20.0, 10.0]])
    centre = np.array([[9.0, 5.0], [11.5, 5.0]])
    heading = np.array([[1.0, 0.0], [-1.0, 0.0]])
    turned = turn_back_inward(heading, centre, regions, np.array([0.5, 2.0]))
    # Swarm 0 is 1.0 from its east edge with margin 0.5: no turn. Swarm 1 is 1.5 from its
    # west edge (the shared boundary) with margin 2: it turns back east.
    np.testing.assert_array_equal(heading, [[1.0, 0.0], [1.0, 0.0]])
    assert turned.tolist() == [False, True]


def test_region_borders_get_the_small_margin_and_walls_the_large_one():
    from controllers.search import edge_margins, outer_sides

    regions = divide_regions(20.0, 4)  # 2 x 2 regions of 10 x 10
    wall_side = outer_sides(regions)
    # Lower-left region: its xmin and ymin sides are walls, its xmax and ymax sides are borders.
    np.testing.assert_array_equal(wall_side[0], [True, True, False, False])
    np.testing.assert_array_equal(wall_side[3], [False, False, True, True])
    assert outer_sides(np.tile([0.0, 0.0, 20.0, 20.0], (3, 1))).all()  # roam: every side is a wall
    margins = edge_margins(regions, wall_side, np.full(4, 1.0), wall_margin=0.8, region_margin=0.5)
    np.testing.assert_allclose(margins[0], [1.8, 1.8, 0.5, 0.5])
    # Both are capped at 0.3 of a small region's extent.
    small = divide_regions(20.0, 16)  # 5 x 5
    capped = edge_margins(small, outer_sides(small), np.full(16, 3.0), wall_margin=0.8, region_margin=2.0)
    assert capped.max() == 1.5

"""Tests of swarmsim.scaling (Section 6 of the paper, Eq. 21-26)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarmsim.analysis.scaling import (
    diameter_upper_bound,
    expected_detection_time,
    fit_tau,
    max_detection_distance,
    optimal_diameter,
    overlap_area,
    swarm_diameter_estimate,
)

REPO_ROOT = Path(__file__).resolve().parents[1]


# --------------------------------------------------------------------------
# Eq. 21, 22
# --------------------------------------------------------------------------
def test_swarm_diameter_estimate_eq21():
    assert swarm_diameter_estimate(16, 1.0) == pytest.approx(4.0)  # paper: N = 16 -> D ~ 4 l
    np.testing.assert_allclose(swarm_diameter_estimate([4, 9, 25], 0.5), [1.0, 1.5, 2.5])


@pytest.mark.parametrize("rs", [0.5, 1.0, 3.0, 10.0])
@pytest.mark.parametrize("p", [0.05, 0.25, 0.5, 0.9, 1.0])
def test_upper_bound_moves_with_p(rs, p):
    bound = diameter_upper_bound(rs, p)
    assert bound == pytest.approx(2.0 * rs / math.sqrt(p), rel=1e-15)
    # ... and it is where d_max stops being defined.
    assert math.isnan(max_detection_distance(rs, bound * (1 + 1e-6), p))
    assert max_detection_distance(rs, bound * (1 - 1e-6), p) > 0.0


def test_upper_bound_eq22_is_4rs():
    assert diameter_upper_bound(3.0) == pytest.approx(12.0)


@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan, math.inf])
def test_bad_rs_rejected(bad):
    with pytest.raises(ValueError):
        diameter_upper_bound(bad)
    with pytest.raises(ValueError):
        max_detection_distance(bad, 1.0)


@pytest.mark.parametrize("bad", [0.0, -0.1, 1.5, math.nan])
def test_bad_p_rejected(bad):
    with pytest.raises(ValueError):
        diameter_upper_bound(1.0, bad)


# --------------------------------------------------------------------------
# Eq. 23-24 against Monte Carlo
# --------------------------------------------------------------------------
MC_SAMPLES = 400_000  # points per case
MC_NSIGMA = 5.0  # tolerance: 5 binomial standard errors

# (rs, D, d, label); R = D/2 is the swarm radius.
MC_CASES = [
    (3.0, 8.0, 4.0, "partial, centres outside each other's chord side"),
    (3.0, 8.0, 1.5, "partial, target centre inside swarm disc"),
    (1.0, 1.0, 1.2, "partial, swarm smaller"),
    (2.0, 4.0, 3.9, "partial, equal radii, thin lens"),
    (1.0, 6.0, 1.5, "target disc fully inside swarm disc"),
    (3.0, 2.0, 1.0, "swarm disc fully inside target disc"),
    (2.0, 2.0, 0.0, "d = 0, swarm smaller"),
    (1.0, 5.0, 0.0, "d = 0, target smaller"),
    (2.0, 4.0, 0.0, "d = 0, equal radii"),
    (1.0, 2.0, 2.5, "no overlap"),
    (3.0, 4.0, 9.0, "no overlap, far"),
]


def _mc_overlap(rs, D, d, rng, n):
    """Monte Carlo overlap area: uniform points in the smaller disc's bounding square.

    Target centre at the origin, swarm centre at (d, 0).  Returns the estimate
    and the box area (for the binomial standard error).
    """
    R = D / 2.0
    if rs <= R:
        cx, half = 0.0, rs
    else:
        cx, half = d, R
    pts = rng.uniform(-half, half, size=(n, 2))
    pts[:, 0] += cx
    in_t = pts[:, 0] ** 2 + pts[:, 1] ** 2 <= rs**2
    in_s = (pts[:, 0] - d) ** 2 + pts[:, 1] ** 2 <= R**2
    box = (2.0 * half) ** 2
    return box * np.mean(in_t & in_s), box


@pytest.mark.parametrize("rs,D,d,label", MC_CASES, ids=[c[3] for c in MC_CASES])
def test_overlap_area_matches_monte_carlo(rs, D, d, label):
    rng = np.random.default_rng(20240601 + int(1000 * rs + 100 * D + 10 * d))
    est, box = _mc_overlap(rs, D, d, rng, MC_SAMPLES)
    exact = overlap_area(rs, D, d)
    f = exact / box  # exact hit probability
    se = box * math.sqrt(f * (1.0 - f) / MC_SAMPLES)
    # se == 0 in the disjoint cases: then the estimate must be exactly 0.
    assert abs(est - exact) <= MC_NSIGMA * se + 1e-12, (label, est, exact, se)


def test_overlap_area_edge_values_and_vectorisation():
    rs, D = 3.0, 8.0  # R = 4
    d = np.array([0.0, 0.5, 1.0, 7.0, 8.0, 100.0])
    A = overlap_area(rs, D, d)
    assert isinstance(A, np.ndarray) and A.shape == d.shape
    np.testing.assert_allclose(A[:3], np.pi * rs**2)  # containment (d <= |rs - R| = 1)
    np.testing.assert_array_equal(A[3:], 0.0)  # d >= rs + R = 7
    # continuity at both ends of Eq. 23's validity range
    eps = 1e-9
    assert overlap_area(rs, D, 1.0 + eps) == pytest.approx(np.pi * rs**2, rel=1e-6)
    assert overlap_area(rs, D, 7.0 - eps) == pytest.approx(0.0, abs=1e-6)
    # scalar in -> float out, d = 0 without warnings
    with np.errstate(all="raise"):
        assert isinstance(overlap_area(2.0, 2.0, 0.0), float)
        overlap_area(2.0, 4.0, np.linspace(0.0, 5.0, 101))


@settings(max_examples=60, deadline=None)
@given(
    rs=st.floats(0.1, 10.0),
    D=st.floats(0.1, 20.0),
    d=st.floats(0.0, 30.0),
)
def test_overlap_area_properties(rs, D, d):
    A = overlap_area(rs, D, d)
    small = math.pi * min(rs, D / 2) ** 2
    assert 0.0 <= A <= small * (1 + 1e-12)
    # symmetric in the two discs
    assert A == pytest.approx(overlap_area(D / 2, 2 * rs, d), rel=1e-9, abs=1e-9 * small)
    # non-increasing in d
    assert overlap_area(rs, D, d + 0.01) <= A + 1e-9 * small


# --------------------------------------------------------------------------
# Eq. 25
# --------------------------------------------------------------------------
@pytest.mark.parametrize("rs", [1.0, 3.0])
@pytest.mark.parametrize("p", [0.1, 0.25, 0.6])
def test_d_max_undefined_above_bound_positive_below(rs, p):
    bound = diameter_upper_bound(rs, p)
    above = np.array([1.001, 1.5, 3.0]) * bound
    below = np.linspace(0.01, 0.999, 25) * bound
    assert np.all(np.isnan(max_detection_distance(rs, above, p)))
    dm = max_detection_distance(rs, below, p)
    assert np.all(np.isfinite(dm)) and np.all(dm > 0)
    # it solves Eq. 25 (generalised) and lies on the decreasing part of A_o
    np.testing.assert_allclose(overlap_area(rs, below, dm), p * np.pi * below**2 / 4, rtol=1e-9)
    assert np.all(dm >= np.abs(rs - below / 2))
    assert np.all(dm < rs + below / 2)


def test_d_max_at_bound_is_containment_edge():
    # At D = 2 rs / sqrt(p) only the containment configurations qualify:
    # d_max = D/2 - rs (the largest d with A_o >= required).
    for rs, p in [(3.0, 0.25), (1.0, 0.5)]:
        bound = diameter_upper_bound(rs, p)
        assert max_detection_distance(rs, bound, p) == pytest.approx(bound / 2 - rs)
    # p = 1: the swarm must sit wholly inside the target disc.
    assert max_detection_distance(3.0, 2.0, 1.0) == pytest.approx(2.0)


def test_d_max_degenerate_D():
    # D = 0 is the point-swarm limit d_max -> r_s (for every p)
    for p in [0.1, 0.25, 0.9]:
        assert max_detection_distance(2.0, 0.0, p) == 2.0
        assert max_detection_distance(2.0, 1e-6, p) == pytest.approx(2.0, rel=1e-5)
    assert math.isnan(max_detection_distance(1.0, -1.0))
    assert math.isnan(max_detection_distance(1.0, math.nan))


@pytest.mark.parametrize("k", [0.1, 2.0, 7.5])
def test_d_max_scales_linearly_with_rs(k):
    rs, p = 1.0, 0.25
    D = np.linspace(0.2, 3.9, 12)
    np.testing.assert_allclose(
        max_detection_distance(k * rs, k * D, p), k * max_detection_distance(rs, D, p), rtol=1e-9
    )


# --------------------------------------------------------------------------
# D_opt
# --------------------------------------------------------------------------
@pytest.mark.parametrize("p", [0.1, 0.25, 0.4])
def test_optimal_diameter_scale_free(p):
    ratios, dratios = [], []
    for rs in [0.3, 1.0, 3.0, 12.0]:
        D_opt, d_opt = optimal_diameter(rs, p)
        assert 0 < D_opt < diameter_upper_bound(rs, p)
        assert d_opt == pytest.approx(max_detection_distance(rs, D_opt, p), rel=1e-12)
        ratios.append(D_opt / rs)
        dratios.append(d_opt / rs)
    np.testing.assert_allclose(ratios, ratios[0], rtol=1e-6)
    np.testing.assert_allclose(dratios, dratios[0], rtol=1e-10)


@pytest.mark.parametrize("p", [0.5, 0.7, 1.0])
def test_optimal_diameter_degenerate_for_p_at_least_half(p):
    # With >= half the swarm required inside the target, d_max < r_s for any D > 0
    # and decreases with D: the optimum is the point-swarm limit (0, r_s).
    rs = 3.0
    assert optimal_diameter(rs, p) == (0.0, rs)
    D = np.linspace(0.01, diameter_upper_bound(rs, p), 300)
    dm = max_detection_distance(rs, D, p)
    assert np.all(dm < rs) and np.all(np.diff(dm) < 0)


def test_optimal_diameter_interior_for_p_below_half():
    for p in [0.3, 0.45, 0.49]:
        D_opt, d_opt = optimal_diameter(1.0, p)
        assert D_opt > 0 and d_opt > 1.0


def test_optimal_diameter_is_a_maximum():
    rs, p = 3.0, 0.25
    D_opt, d_opt = optimal_diameter(rs, p)
    grid = np.linspace(0.01, diameter_upper_bound(rs, p), 2000)
    assert d_opt >= np.nanmax(max_detection_distance(rs, grid, p)) - 1e-12
    # Paper (Fig. 7, 10): D_opt ~ 8 for r_s = 3.
    assert D_opt == pytest.approx(8.0, abs=0.5)


# --------------------------------------------------------------------------
# Eq. 26 and the tau fit
# --------------------------------------------------------------------------
def test_expected_detection_time_eq26():
    rs, tau, A = 3.0, 2.5, 400.0
    D = np.array([2.0, 8.0, 11.0, 13.0])
    T = expected_detection_time(D, rs, tau, A)
    dm = max_detection_distance(rs, D)
    np.testing.assert_allclose(T[:3], tau * (A / (np.pi * dm[:3] ** 2) - 1.0))
    assert math.isnan(T[3])  # above the bound: never detected
    # minimal at D_opt
    D_opt, _ = optimal_diameter(rs)
    grid = np.linspace(0.5, 11.9, 200)
    assert expected_detection_time(D_opt, rs, tau, A) <= np.min(expected_detection_time(grid, rs, tau, A))


def test_fit_tau_recovers_tau():
    rs, A, tau_true = 3.0, 400.0, 4.2
    D = np.linspace(2.0, 11.5, 30)
    T_exact = expected_detection_time(D, rs, tau_true, A)
    assert fit_tau(D, T_exact, rs, A) == pytest.approx(tau_true, rel=1e-12)
    # 2 % multiplicative Gaussian noise, 30 points: tau recovered within 2 %
    # (standard error of the estimate ~ 0.02 / sqrt(30) ~ 0.4 %).
    rng = np.random.default_rng(7)
    T_noisy = T_exact * (1.0 + 0.02 * rng.standard_normal(D.size))
    assert fit_tau(D, T_noisy, rs, A) == pytest.approx(tau_true, rel=0.02)


def test_fit_tau_rejects_bad_input():
    with pytest.raises(ValueError):
        fit_tau([2.0, 13.0], [1.0, 2.0], 3.0, 400.0)  # 13 > 4 rs
    with pytest.raises(ValueError):
        fit_tau([2.0, 3.0], [1.0], 3.0, 400.0)
    with pytest.raises(ValueError):
        fit_tau([2.0], [math.nan], 3.0, 400.0)


# --------------------------------------------------------------------------
# CLI
# --------------------------------------------------------------------------
def _cli(*args):
    return subprocess.run(
        [sys.executable, "-m", "swarmsim.scaling", *args],
        cwd=REPO_ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )


def test_cli_valid_prints_json():
    r = _cli("--rs", "3", "--p", "0.25", "--field-area", "400")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    for key in ["rs", "p", "D_upper", "D_opt", "d_max_at_opt", "T_over_tau_at_opt"]:
        assert key in out
    D_opt, d_opt = optimal_diameter(3.0, 0.25)
    assert out["D_opt"] == pytest.approx(D_opt)
    assert out["d_max_at_opt"] == pytest.approx(d_opt)
    assert out["D_upper"] == pytest.approx(12.0)
    assert out["T_over_tau_at_opt"] == pytest.approx(400.0 / (math.pi * d_opt**2) - 1.0)


def test_cli_defaults():
    r = _cli("--rs", "1")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["p"] == 0.25 and out["field_area"] == 400.0


@pytest.mark.parametrize(
    "args,flag",
    [
        (["--rs", "0"], "--rs"),
        (["--rs", "-1"], "--rs"),
        (["--rs", "nan"], "--rs"),
        (["--rs", "abc"], "--rs"),
        (["--rs", "1", "--p", "1"], "--p"),
        (["--rs", "1", "--p", "0"], "--p"),
        (["--rs", "1", "--p", "inf"], "--p"),
        (["--rs", "1", "--field-area", "-5"], "--field-area"),
        (["--rs", "1", "--field-area", "inf"], "--field-area"),
        ([], "--rs"),
    ],
)
def test_cli_invalid_exits_2(args, flag):
    r = _cli(*args)
    assert r.returncode == 2
    assert r.stdout == ""
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert flag in lines[0]
    assert "Traceback" not in r.stderr

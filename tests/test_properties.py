"""Property tests (hypothesis) of controllers/ that tests/test_filters.py and test_locating.py lack.

Already there, not repeated: the numpy Kalman filter's variance stays positive and bounded
and its output within the range of its inputs; the numpy CUSUM changes status only as
Eq. 9 allows; least squares never returns NaN. Here:

- the force law (Eq. 11-12, 14-16) is finite for any positions, with coincident agents and
  agents at or beyond the walls, in the numba kernel and the numpy reference alike, and the
  two agree (to rounding: 1e-9 of the largest force);
- the whole controller's forces are finite for such positions and any readings, including
  NaN and missing ones, and the compiled step agrees with the numpy reference step
  (``controllers.reference``) to 1e-9 of the largest force from the same state;
- the compiled filter kernel is the numpy Kalman filter and CUSUM on any stream with missing
  readings (to 1e-12), so the properties proved for those hold for it too;
- least squares reports failure, with a finite estimate, for every degenerate register:
  all samples on one line (any direction) or at one point.
"""

from __future__ import annotations

import numpy as np
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from controllers.controller import SwarmController
from controllers.filters import FilterParams, cusum_step, filter_agents, kalman_step
from controllers.locating import estimate_target
from controllers.reference import reference_step
from controllers.signal_model import make_signal
from controllers.state import state_copy
from controllers.swarming import pair_count, swarm_forces, swarm_forces_numpy, swarm_starts
from swarmsim.config import SimConfig
from test_locating import kernel_estimate

L = 20.0
#: Wall coordinates (the arena is [0, L]^2; contacts may push an agent slightly past a wall).
WALLS = [0.0, L, -0.1, L + 0.1, 1e-12, L - 1e-12]
coordinate = st.one_of(st.sampled_from(WALLS), st.floats(-1e3, 1e3), st.floats(-1e6, 1e6))
velocity = st.floats(-60.0, 60.0)


@st.composite
def fleets(draw, max_swarms: int = 3, max_per: int = 9):
    """Positions (N, 2) with some agents stacked exactly on others, velocities, the swarm layout."""
    n_swarms = draw(st.integers(1, max_swarms))
    per = draw(st.integers(1, max_per))
    n = n_swarms * per
    pos = draw(arrays(np.float64, (n, 2), elements=coordinate))
    for _ in range(draw(st.integers(0, n))):  # coincident agents
        i, j = draw(st.integers(0, n - 1)), draw(st.integers(0, n - 1))
        pos[i] = pos[j]
    if draw(st.booleans()):  # a whole swarm on one point
        pos[:per] = pos[0]
    vel = draw(arrays(np.float64, (n, 2), elements=velocity))
    return pos, vel, np.repeat(np.arange(n_swarms), per)


def _per_swarm(draw, s: int):
    unit = st.floats(0.0, 5.0)
    alpha, C_o, C_c, steer, brake = (draw(arrays(np.float64, s, elements=unit)) for _ in range(5))
    estimate = draw(arrays(np.float64, (s, 2), elements=st.floats(-1e3, 1e3)))
    angle = draw(arrays(np.float64, s, elements=st.floats(-np.pi, np.pi)))
    heading = np.column_stack([np.cos(angle), np.sin(angle)])
    return alpha, C_o, C_c, estimate, heading, steer, brake


@settings(max_examples=300, deadline=None)
@given(fleet=fleets(), data=st.data(),
       law=st.tuples(st.floats(0.01, 1.0), st.floats(0.1, 10.0), st.floats(0.05, 2.0), st.floats(0.0, 5.0),
                     st.floats(0.1, 5.0)))
def test_forces_are_finite_for_any_positions_and_kernel_equals_numpy(fleet, data, law):
    pos, vel, soa = fleet
    beta, C_r, l_r, C_a, l_a = law
    s = int(soa.max()) + 1
    alpha, C_o, C_c, estimate, heading, steer, brake = _per_swarm(data.draw, s)
    ref = swarm_forces_numpy(pos, vel, soa, alpha, C_o, C_c, estimate, heading, steer, brake,
                             beta, C_r, l_r, C_a, l_a, 2.0)
    got = np.empty_like(pos)
    swarm_forces(pos, vel, swarm_starts(soa), np.ones(len(soa), dtype=bool), alpha, C_o, C_c, estimate,
                 heading, steer, brake, beta, C_r, l_r, C_a, l_a, 2.0, got, np.empty(pair_count(swarm_starts(soa))))
    assert np.all(np.isfinite(ref)) and np.all(np.isfinite(got))
    scale = 1.0 + np.abs(ref).max()
    np.testing.assert_allclose(got, ref, rtol=1e-9, atol=1e-9 * scale)


@settings(max_examples=60, deadline=None)
@given(fleet=fleets(max_swarms=2, max_per=6), steps=st.integers(1, 6), data=st.data())
def test_controller_forces_finite_with_any_readings_and_step_equals_reference(fleet, steps, data):
    pos, vel, soa = fleet
    pos = np.clip(pos, -1.0, L + 1.0)  # inside the tracker's view: the controller flies in the arena
    n, s = len(soa), int(soa.max()) + 1
    cfg = SimConfig()
    regions = np.tile([0.0, 0.0, L, L], (s, 1))
    ctl = SwarmController(soa, regions, cfg.swarm, cfg.search, cfg.locating, FilterParams(), 1.0, 0.5, 1.0,
                          np.random.default_rng(0))
    ctl.reset(0.0)
    reading = st.one_of(st.floats(-3.0, 3.0), st.just(np.nan), st.just(np.inf))
    for k in range(steps):
        readings = data.draw(arrays(np.float64, n, elements=reading))
        valid = data.draw(st.one_of(st.none(), arrays(np.bool_, n)))
        ctl.ensure_room()
        before = state_copy(ctl.state)
        forces = ctl.compute_action(0.05 * k, pos, vel, readings, valid).copy()
        assert np.all(np.isfinite(forces))
        ref_forces = np.zeros_like(forces)
        reference_step(0.05 * k, pos, vel, readings, np.ones(n, dtype=bool) if valid is None else valid, ctl.params,
                       before, ref_forces, fit=lambda x, f, p, start: kernel_estimate(x, f, 1.0, 0.5, 1.0, start, True))
        np.testing.assert_allclose(forces, ref_forces, rtol=1e-9, atol=1e-9 * (1.0 + np.abs(ref_forces).max()))
        for name in ("kalman_f", "kalman_P", "cusum_U", "cusum_L", "centre", "radius"):
            np.testing.assert_allclose(getattr(ctl.state, name), getattr(before, name), rtol=1e-12, atol=1e-12)
        np.testing.assert_array_equal(ctl.state.status_b, before.status_b)


@settings(max_examples=150, deadline=None)
@given(
    readings=st.integers(1, 50).flatmap(lambda k: arrays(np.float64, (k, 4), elements=st.one_of(
        st.floats(-5, 5), st.just(np.nan)))),
    valid=arrays(np.bool_, (50, 4)),
    Q=st.floats(1e-6, 1.0), R=st.floats(1e-6, 10.0), B=st.floats(0.0, 1.0),
    U_bar=st.floats(0.01, 5.0), L_bar=st.floats(-5.0, -0.01),
)
def test_compiled_filters_are_the_numpy_filters_on_any_stream(readings, valid, Q, R, B, U_bar, L_bar):
    n = 4
    ref = [np.zeros(n), np.full(n, R), np.zeros(n), np.zeros(n), np.zeros(n, dtype=np.int8)]
    fast = [a.copy() for a in ref]
    positions, corrected, sig = np.zeros((n, 2)), np.empty(n), make_signal(1.0, 0.5, 1.0)
    for s, ok in zip(readings, valid):
        kalman_step(ref[0], ref[1], s, Q, R, ok)
        cusum_step(ref[2], ref[3], ref[4], s, B, U_bar, L_bar, ok)
        filter_agents(positions, s, ok, np.ones(n, dtype=bool), np.zeros((0, 2)), 0, np.full(n, -1), sig, Q, R, B,
                      U_bar, L_bar, *fast, corrected)
        for a, b in zip(fast, ref):
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)
        assert np.all(fast[1] > 0) and np.all(np.isfinite(fast[1]))


@settings(max_examples=150, deadline=None)
@given(
    origin=arrays(np.float64, 2, elements=st.floats(-50, 50)),
    angle=st.floats(-np.pi, np.pi),
    offsets=arrays(np.float64, st.integers(3, 60), elements=st.floats(-2.0, 2.0)),
    values=st.data(),
    point=st.booleans(),
)
def test_least_squares_reports_failure_for_degenerate_registers(origin, angle, offsets, values, point):
    """Samples on one line (any direction) or at one point cannot locate a target (mirror ambiguity)."""
    direction = np.array([np.cos(angle), np.sin(angle)])
    positions = origin + (0.0 if point else offsets[:, None]) * direction
    positions = np.ascontiguousarray(np.broadcast_to(positions, (len(offsets), 2)))
    assume(np.ptp(positions, axis=0).max() < 1e3)
    f = values.draw(arrays(np.float64, len(offsets), elements=st.floats(-1.0, 2.0)))
    for fit in (estimate_target, kernel_estimate):
        estimate, ok = fit(positions, f, 1.0, 0.5, 1.0)
        assert ok is False
        assert estimate.shape == (2,) and np.all(np.isfinite(estimate))

"""The compiled loop (swarmsim.loop.stepper) against Simulation.step repeated: the same bits.

The compiled loop is the speed path of every sweep; it must change nothing but the speed:
the same registrations, metrics, final state, controller state and random-number streams,
in every phase (search, consensus, locating, registration, loss, cap, early end), and the
same one-line error when the numbers go bad.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controllers.compiled import CompiledState
from swarmsim.loop import stepper as compiled_loop
from swarmsim.config import FaultParams, LocatingParams, SimConfig, StartParams
from swarmsim.loop.guards import NumericalError
from swarmsim.loop.simulation import Simulation

ON_TARGETS = StartParams(centres=((5.0, 5.0), (15.0, 5.0), (5.0, 15.0), (15.0, 15.0)),
                         targets=((5.2, 5.1), (14.8, 5.2), (5.1, 14.9), (15.2, 14.8)))

CASES = {
    "case1": SimConfig(),                                                     # 50 time units, 20 targets
    "case2": dataclasses.replace(SimConfig(), duration=60.0, n_targets=5),
    "roam_2x16": dataclasses.replace(SimConfig(), n_swarms=2, duration=30.0,
                                     search=dataclasses.replace(SimConfig().search, policy="roam")),
    "8x4": dataclasses.replace(SimConfig(), n_swarms=8, duration=30.0),
    "on_targets": dataclasses.replace(SimConfig(), duration=20.0, n_targets=4, start=ON_TARGETS),
    # a short cap and a quick loss: the timed-out and lost verdicts happen
    "capped": dataclasses.replace(SimConfig(), duration=30.0,
                                  locating=dataclasses.replace(LocatingParams(), max_duration=1.0, lost_timeout=0.3)),
}

CONTROLLER_STATE = ("kalman_f", "kalman_P", "cusum_U", "cusum_L", "status_b", "contributed", "phase", "heading",
                    "next_turn", "alpha", "C_o", "C_c", "steer_gain", "brake_gain", "estimate", "phase_start",
                    "last_seen", "next_estimate", "centre", "radius", "registered")


def _pair(cfg, seed, **run_kwargs):
    stepped, compiled = Simulation(cfg, seed), Simulation(cfg, seed)
    assert compiled_loop.supports(compiled)
    return stepped, stepped.run(compiled=False), compiled, compiled.run(compiled=True, **run_kwargs)


def _assert_same_run(stepped, res_s, compiled, res_c):
    assert res_c.sim_steps == res_s.sim_steps and res_c.sim_time == res_s.sim_time
    assert [(r.time, r.swarm, r.x, r.y) for r in res_c.registrations] == \
           [(r.time, r.swarm, r.x, r.y) for r in res_s.registrations]
    assert dataclasses.astuple(res_c.metrics) == dataclasses.astuple(res_s.metrics) or \
        repr(res_c.metrics) == repr(res_s.metrics)  # NaN != NaN: compare the text then
    np.testing.assert_array_equal(res_c.final_positions, res_s.final_positions)
    np.testing.assert_array_equal(compiled.world.data.qvel, stepped.world.data.qvel)
    np.testing.assert_array_equal(compiled.world.data.ctrl, stepped.world.data.ctrl)
    for name in CONTROLLER_STATE:
        np.testing.assert_array_equal(getattr(compiled.controller, name), getattr(stepped.controller, name),
                                      err_msg=name)
    for a, b in zip(compiled.controller.registers, stepped.controller.registers):
        np.testing.assert_array_equal(a.positions, b.positions)
        np.testing.assert_array_equal(a.values, b.values)
    for a, b in zip(compiled.controller.monitors, stepped.controller.monitors):
        assert (a._count, a._next, a._started_at) == (b._count, b._next, b._started_at)
        np.testing.assert_array_equal(a._recent, b._recent)
    # the random streams are left where the per-step loop leaves them
    assert compiled.controller.rng.bit_generator.state == stepped.controller.rng.bit_generator.state
    assert compiled.sensor.rng.bit_generator.state == stepped.sensor.rng.bit_generator.state
    assert compiled.sensor._z_row == stepped.sensor._z_row
    np.testing.assert_array_equal(compiled.sensor.true_signal, stepped.sensor.true_signal)


@pytest.mark.parametrize("case", sorted(CASES))
def test_compiled_loop_equals_stepping(case):
    stepped, res_s, compiled, res_c = _pair(CASES[case], 3)
    _assert_same_run(stepped, res_s, compiled, res_c)


def test_the_cases_reach_every_phase():
    """The cases above are only a test of the locating machinery if it runs in them."""
    _, res, _, _ = _pair(CASES["on_targets"], 3)
    assert res.metrics.registered >= 3 and res.sim_steps < 20.0 / SimConfig().timestep  # early end: all found
    capped = Simulation(CASES["capped"], 3)
    entered = []
    original = capped.controller._return_to_search
    capped.controller._return_to_search = lambda s, t: (entered.append(t), original(s, t))
    capped.run(compiled=False)
    assert len(entered) > len(capped.controller.registrations) + 2  # phases ended by the loss and cap rules


def test_compiled_loop_grows_its_arrays_on_demand(monkeypatch):
    """Tiny registers, registered list and random block: every refill path runs, same bits."""
    original = CompiledState.__init__
    monkeypatch.setattr(CompiledState, "__init__", lambda self, ctl, **kw: original(
        self, ctl, random_block=3, register_capacity=1, registered_capacity=1))
    stepped, res_s, compiled, res_c = _pair(CASES["on_targets"], 5)
    _assert_same_run(stepped, res_s, compiled, res_c)
    assert res_c.metrics.registered >= 2


def test_progress_and_resuming_after_per_step_steps():
    """Steps of Simulation.step first, then the compiled loop: it takes over mid-run exactly."""
    cfg = CASES["on_targets"]
    stepped = Simulation(cfg, 7)
    res_s = stepped.run(compiled=False)
    compiled = Simulation(cfg, 7)
    for _ in range(9):  # before the first registration
        compiled.step()
    assert not compiled.controller.registrations
    calls = []
    res_c = compiled.run(compiled=True, progress=lambda done, total: calls.append((done, total)))
    assert calls and calls[-1][0] == res_c.sim_steps // cfg.control_interval
    assert [(r.time, r.x, r.y) for r in res_c.registrations] == [(r.time, r.x, r.y) for r in res_s.registrations]
    np.testing.assert_array_equal(res_c.final_positions, res_s.final_positions)


def test_stop_at_detection_is_the_same():
    cfg = dataclasses.replace(SimConfig(), start=dataclasses.replace(SimConfig().start, stop_at_detection=True))
    stepped, res_s, compiled, res_c = _pair(cfg, 2)
    assert res_c.detection_time == res_s.detection_time and np.isfinite(res_c.detection_time)
    _assert_same_run(stepped, res_s, compiled, res_c)


def test_bad_numbers_raise_the_same_error():
    """A blown-up state stops the compiled loop with the per-step loop's one-line error."""
    cfg = dataclasses.replace(SimConfig(), duration=5.0)
    messages = []
    for compiled in (False, True):
        sim = Simulation(cfg, 1)
        for _ in range(10):
            sim.step()
        sim.world.data.qvel[5] = np.nan
        with pytest.raises(NumericalError) as err:
            sim.run(compiled=compiled)
        messages.append(str(err.value))
    assert messages[0] == messages[1] and "qvel" in messages[0] and "\n" not in messages[0]


def test_worlds_the_compiled_loop_does_not_cover_use_the_step_loop():
    cfg = dataclasses.replace(SimConfig(), duration=2.0, vehicle="microcar")
    assert not compiled_loop.supports(Simulation(cfg, 0))
    faulty = dataclasses.replace(SimConfig(), duration=2.0, faults=FaultParams(sensor_dropout=0.1))
    sim = Simulation(faulty, 0)
    assert not compiled_loop.supports(sim)
    sim.run()  # the default picks the per-step loop
    with pytest.raises(ValueError, match="per-step loop"):
        Simulation(faulty, 0).run(compiled=True)
    scipy_fit = dataclasses.replace(SimConfig(), duration=2.0,
                                    locating=dataclasses.replace(LocatingParams(), solver="scipy"))
    assert not compiled_loop.supports(Simulation(scipy_fit, 0))


def test_solver_is_validated_and_changes_the_digest():
    from swarmsim.config import ConfigError  # noqa: PLC0415

    bad = dataclasses.replace(SimConfig(), locating=dataclasses.replace(LocatingParams(), solver="newton"))
    with pytest.raises(ConfigError, match="solver must be one of kernel, scipy"):
        bad.validate()
    scipy_fit = dataclasses.replace(SimConfig(), locating=dataclasses.replace(LocatingParams(), solver="scipy"))
    assert scipy_fit.digest() != SimConfig().digest()  # recorded sweeps of one solver never mix with the other's


@settings(max_examples=12, deadline=None)
@given(swarms=st.sampled_from([1, 2, 4, 8, 16]), agents=st.sampled_from([16, 32, 48]),
       targets=st.integers(0, 30), duration=st.floats(3.0, 25.0), arena=st.sampled_from([10.0, 20.0, 30.0]),
       policy=st.sampled_from(["divide", "roam"]), psnr=st.floats(6.0, 20.0), rs=st.sampled_from([0.7, 1.0, 1.5]),
       consensus=st.sampled_from([0.125, 0.25, 0.5]), min_samples=st.integers(20, 120), window=st.integers(2, 8),
       seed=st.integers(0, 10_000))
def test_compiled_loop_equals_stepping_for_any_config(swarms, agents, targets, duration, arena, policy, psnr, rs,
                                                      consensus, min_samples, window, seed):
    """Property: for any valid configuration the two loops give the same bits."""
    base = SimConfig()
    cfg = dataclasses.replace(
        base, n_agents=agents, n_swarms=swarms, n_targets=targets, duration=duration, arena_size=arena,
        search=dataclasses.replace(base.search, policy=policy),
        sensor=dataclasses.replace(base.sensor, psnr_db=psnr, rs=rs),
        locating=dataclasses.replace(base.locating, consensus=consensus, min_samples=min_samples, window=window))
    cfg.validate()
    _assert_same_run(*_pair(cfg, seed))

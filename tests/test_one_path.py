"""One compiled path for every configuration: runs of the same compiled code give the same bits.

Every run goes through ``swarmsim.loop.stepper.run_steps``, whatever the vehicle, faults or
noise. These tests hold *runs of that same code* to each other bit for bit (chunked against
stepped one control step at a time, resumed mid-way, with tiny capacities that force every
refill, with a per-step callback), in every phase (search, consensus, locating,
registration, loss, cap, early end), and the same one-line error when the numbers go bad.
Agreement with the numpy reference, a different implementation, is to a tolerance
(tests/test_oracle.py).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import controllers.state as state_module
from controllers.state import ControlState
from swarmsim.config import FaultParams, LocatingParams, SimConfig, StartParams, apply_preset
from swarmsim.loop.guards import NumericalError
from swarmsim.loop.simulation import Simulation

ON_TARGETS = StartParams(centres=((5.0, 5.0), (15.0, 5.0), (5.0, 15.0), (15.0, 15.0)),
                         targets=((5.2, 5.1), (14.8, 5.2), (5.1, 14.9), (15.2, 14.8)))
BASE = SimConfig()

CASES = {
    "case1": BASE,                                                             # 50 time units, 20 targets
    "paper_preset": dataclasses.replace(apply_preset(BASE, "paper"), duration=30.0),
    "case2": dataclasses.replace(BASE, duration=60.0, n_targets=5),
    "roam_2x16": dataclasses.replace(BASE, n_swarms=2, duration=30.0,
                                     search=dataclasses.replace(BASE.search, policy="roam")),
    "8x4": dataclasses.replace(BASE, n_swarms=8, duration=30.0),
    "on_targets": dataclasses.replace(BASE, duration=20.0, n_targets=4, start=ON_TARGETS),
    # a short cap and a quick loss: the timed-out and lost verdicts happen
    "capped": dataclasses.replace(BASE, duration=30.0,
                                  locating=dataclasses.replace(LocatingParams(), max_duration=1.0, lost_timeout=0.3)),
    "microcar": dataclasses.replace(BASE, duration=25.0, vehicle="microcar"),
    "hovercraft": dataclasses.replace(BASE, duration=25.0, vehicle="hovercraft"),
    "failed_agents": dataclasses.replace(BASE, duration=25.0, faults=FaultParams(fail_agents=2, fail_time=5.0)),
    "dropout": dataclasses.replace(BASE, duration=25.0, faults=FaultParams(sensor_dropout=0.2)),
    "student_t": dataclasses.replace(BASE, duration=25.0, faults=FaultParams(noise="student-t", noise_nu=3.0)),
    "laplace": dataclasses.replace(BASE, duration=25.0, faults=FaultParams(noise="laplace")),
    "car_faults": dataclasses.replace(BASE, duration=25.0, vehicle="microcar",
                                      faults=FaultParams(fail_agents=1, fail_time=3.0, sensor_dropout=0.1)),
}


def _chunked_and_stepped(cfg, seed):
    chunked, stepped = Simulation(cfg, seed), Simulation(cfg, seed)
    return chunked, chunked.run(), stepped, stepped.run(on_step=lambda sim, record: None)


def assert_same_run(a, res_a, b, res_b):
    assert res_a.sim_steps == res_b.sim_steps and res_a.sim_time == res_b.sim_time
    assert [(r.time, r.swarm, r.x, r.y) for r in res_a.registrations] == \
           [(r.time, r.swarm, r.x, r.y) for r in res_b.registrations]
    assert repr(res_a.metrics) == repr(res_b.metrics)  # repr: NaN == NaN
    np.testing.assert_array_equal(res_a.final_positions, res_b.final_positions)
    for name in ("qpos", "qvel", "ctrl"):
        np.testing.assert_array_equal(getattr(a.world.data, name), getattr(b.world.data, name), err_msg=name)
    for name in ControlState._fields:
        np.testing.assert_array_equal(getattr(a.controller.state, name), getattr(b.controller.state, name),
                                      err_msg=name)
    assert a.controller.rng.bit_generator.state == b.controller.rng.bit_generator.state
    assert a.sensor.rng.bit_generator.state == b.sensor.rng.bit_generator.state
    assert int(a.sensor.row[0]) == int(b.sensor.row[0])
    np.testing.assert_array_equal(a.sensor.true_signal, b.sensor.true_signal)


@pytest.mark.parametrize("case", sorted(CASES))
def test_chunked_equals_stepped(case):
    assert_same_run(*_chunked_and_stepped(CASES[case], 3))


def _phase_ends(cfg, seed):
    """(locating phases that registered, locating phases that ended without) over a stepped run."""
    sim = Simulation(cfg, seed)
    registered, unregistered = 0, 0
    for _ in range(sim.n_control_steps):
        before_phase, before_n = sim.controller.phase.copy(), len(sim.controller.registrations)
        sim.step()
        ended = int(np.sum((before_phase == 1) & (sim.controller.phase == 0)))
        made = len(sim.controller.registrations) - before_n
        registered += made
        unregistered += ended - made
    return registered, unregistered


def test_the_cases_reach_every_phase():
    """The cases above register targets, lose and time out locating phases, end early, fail agents."""
    assert _phase_ends(CASES["capped"], 3)[1] > 0
    assert _phase_ends(CASES["case1"], 3)[0] > 0
    early = Simulation(CASES["on_targets"], 3).run()
    assert early.metrics.true_found == 4 and early.sim_time < CASES["on_targets"].duration
    sim = Simulation(CASES["failed_agents"], 3)
    res = sim.run()
    assert sim.failed.sum() == 2 * BASE.n_swarms and not sim.controller.state.working.all()
    assert res.metrics.registered > 0


def test_tiny_capacities_force_every_refill_and_change_nothing(monkeypatch):
    """Registers, registered list and random block start tiny: every growth path runs, same bits."""
    cfg = CASES["on_targets"]
    normal = Simulation(cfg, 5)
    res_n = normal.run()
    original = state_module.new_state
    monkeypatch.setattr(state_module, "new_state", lambda p, **kw: original(p, register_capacity=1,
                                                                              registered_capacity=1))
    import controllers.controller as controller_module
    monkeypatch.setattr(controller_module, "new_state", state_module.new_state)
    monkeypatch.setattr(controller_module.SwarmController, "RANDOM_BLOCK", 3)
    tiny = Simulation(cfg, 5)
    assert tiny.controller.state.reg_pos.shape[1] < normal.controller.state.reg_pos.shape[1]
    res_t = tiny.run()
    assert res_t.metrics.registered >= 2
    assert [(r.time, r.x, r.y) for r in res_t.registrations] == [(r.time, r.x, r.y) for r in res_n.registrations]
    np.testing.assert_array_equal(res_t.final_positions, res_n.final_positions)


def test_progress_and_resuming_after_single_steps():
    """Single steps first, then the chunked loop takes over mid-run exactly."""
    cfg = CASES["on_targets"]
    whole = Simulation(cfg, 7)
    res_w = whole.run()
    resumed = Simulation(cfg, 7)
    for _ in range(9):  # before the first registration
        resumed.step()
    assert not resumed.controller.registrations
    calls = []
    res_r = resumed.run(progress=lambda done, total: calls.append((done, total)))
    assert calls and calls[-1][0] == res_r.sim_steps // cfg.control_interval
    assert_same_run(whole, res_w, resumed, res_r)


def test_stop_at_detection_is_the_same():
    cfg = dataclasses.replace(BASE, start=dataclasses.replace(BASE.start, stop_at_detection=True))
    a, res_a, b, res_b = _chunked_and_stepped(cfg, 2)
    assert res_a.detection_time == res_b.detection_time and np.isfinite(res_a.detection_time)
    assert_same_run(a, res_a, b, res_b)


def test_bad_numbers_raise_the_same_one_line_error():
    """A blown-up state stops the loop with one line naming the quantity, whether chunked or stepped."""
    cfg = dataclasses.replace(BASE, duration=5.0)
    messages = []
    for stepped in (False, True):
        sim = Simulation(cfg, 1)
        for _ in range(10):
            sim.step()
        sim.world.data.qvel[5] = np.nan
        with pytest.raises(NumericalError) as err:
            sim.run(on_step=(lambda s, r: None) if stepped else None)
        messages.append(str(err.value))
    assert messages[0] == messages[1] and "qvel" in messages[0] and "\n" not in messages[0]


def test_an_external_controller_gets_the_same_run():
    """A controller object put in from outside (as a testbed's would be) runs between the
    compiled halves of the loop; with this process's own controller inside it, the same bits."""

    class Relay:
        def __init__(self, inner):
            self.inner = inner

        def __getattr__(self, name):
            return getattr(self.inner, name)

    cfg = CASES["on_targets"]
    own = Simulation(cfg, 4)
    res_own = own.run()
    relayed = Simulation(cfg, 4)
    relayed.controller = Relay(relayed.own_controller)
    res_rel = relayed.run()
    assert [(r.time, r.x, r.y) for r in res_rel.registrations] == [(r.time, r.x, r.y) for r in res_own.registrations]
    np.testing.assert_array_equal(res_rel.final_positions, res_own.final_positions)


@settings(max_examples=12, deadline=None)
@given(swarms=st.sampled_from([1, 2, 4, 8, 16]), agents=st.sampled_from([16, 32, 48]),
       targets=st.integers(0, 30), duration=st.floats(3.0, 25.0), arena=st.sampled_from([10.0, 20.0, 30.0]),
       policy=st.sampled_from(["divide", "roam"]), psnr=st.floats(6.0, 20.0), rs=st.sampled_from([0.7, 1.0, 1.5]),
       consensus=st.sampled_from([0.125, 0.25, 0.5]), min_samples=st.integers(20, 120), window=st.integers(2, 8),
       vehicle=st.sampled_from(["point_mass", "microcar", "hovercraft"]), dropout=st.sampled_from([0.0, 0.3]),
       seed=st.integers(0, 10_000))
def test_chunked_equals_stepped_for_any_config(swarms, agents, targets, duration, arena, policy, psnr, rs, consensus,
                                               min_samples, window, vehicle, dropout, seed):
    """Property: for any valid configuration the chunked and the stepped run give the same bits."""
    cfg = dataclasses.replace(
        BASE, n_agents=agents, n_swarms=swarms, n_targets=targets, duration=duration, arena_size=arena,
        vehicle=vehicle, search=dataclasses.replace(BASE.search, policy=policy),
        sensor=dataclasses.replace(BASE.sensor, psnr_db=psnr, rs=rs),
        locating=dataclasses.replace(BASE.locating, consensus=consensus, min_samples=min_samples, window=window),
        faults=FaultParams(sensor_dropout=dropout))
    cfg.validate()
    assert_same_run(*_chunked_and_stepped(cfg, seed))

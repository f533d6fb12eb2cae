"""Messages from another process that the controller node refuses, one line each, and serves on.

A second QA pass found messages the node took and then died of, or answered with commands
its own schema forbids: a configure table with a window of 0, a coverage cell of 0, NaN or
Infinity literals, agents of no swarm, coverage cells of the wrong shape (read by compiled
kernels that do not check indices), ``"no"`` read as true; a clock tick failing a whole
swarm (a traceback, and the same again after a restart from the state file); velocities of
1e300 (a non-finite command); one tick or frame counter of 2^32 - 1, after which every real
one looked old; times that went back; a state file that was a FIFO (the node hung).

Each case runs the node's own loop in this process (:meth:`Node.handle`, with a fake query
and publisher in place of Zenoh's), so the node is exactly the one ``python -m
controllers.node`` serves, without a transport.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import os

import numpy as np
import pytest

from controllers.node import schema, server
from node_fakes import FakePublisher, FakeQuery
from controllers.node.state import state_path_problem
from controllers.state import MAX_AGENTS, check_params, params_from_message, params_to_message
from swarmsim.config import SimConfig
from swarmsim.schema import spec_of
from swarmsim.loop.simulation import Simulation
from swarmsim.testbed.link import TestbedLink
from swarmsim.testbed.remote import RemoteClient

N = 32
RUN = 0x5EED


class _Captured(Exception):
    pass


class _CaptureClient(RemoteClient):
    """The simulator's side up to its configure message, which it keeps instead of sending."""

    def __init__(self):  # no node, no session
        self.realtime, self.run, self.process, self.session = False, RUN, None, None

    def reset(self, t, heading_angle):
        self.message["reset"] = {"t": float(t), "heading_angle": heading_angle}
        raise _Captured

    def close(self):
        pass


@pytest.fixture(scope="module")
def configure() -> dict:
    """The configure message the simulator sends for a short default run."""
    client = _CaptureClient()
    with pytest.raises(_Captured):
        Simulation(dataclasses.replace(SimConfig(), duration=2.0), 0, controller=TestbedLink(client))
    return json.loads(schema.encode_json(client.message))


def _node() -> tuple[server.Node, list[str]]:
    lines: list[str] = []
    node = server.Node("tcp/127.0.0.1:7447", log=lines.append)
    node.publisher = FakePublisher()
    return node, lines


def _configure(node: server.Node, payload) -> dict:
    query = FakeQuery(payload if isinstance(payload, bytes) else json.dumps(payload).encode())
    node.handle("configure", query)
    return query.replies[0]


POSITIONS = np.random.default_rng(1).uniform(2.0, 18.0, size=(N, 2))


def _tick(node: server.Node, k: int, t: float | None = None, *, failed=None, velocities=None, reading=0.0,
          frame_t: float | None = None, seq: int | None = None) -> bytes | None:
    """Frame, readings and clock of tick ``k`` (time 0.05 k); the command it got, or None."""
    t = 0.05 * k if t is None else t
    ft = t if frame_t is None else frame_t
    vel = np.zeros((N, 2)) if velocities is None else velocities
    node.handle("frame", schema.encode_frame(RUN, schema.Frame(k + 1, ft, np.ones(N, bool), POSITIONS, None, vel)))
    node.handle("readings", schema.encode_readings(RUN, schema.Readings(k + 1, ft, np.ones(N, bool),
                                                                       np.full(N, reading))))
    before = len(node.publisher.sent)
    mask = np.zeros(N, bool) if failed is None else failed
    node.handle("clock", schema.encode_clock(RUN, schema.Clock(k if seq is None else seq, t, k + 1, k + 1, 0, mask)))
    return node.publisher.sent[-1] if len(node.publisher.sent) > before else None


def _forces(data: bytes) -> np.ndarray:
    return schema.decode(data, schema.COMMAND, RUN, N).forces


def test_the_simulators_own_configure_message_is_served(configure):
    node, lines = _node()
    assert _configure(node, configure)["ok"] is True
    for k in range(5):
        assert np.all(np.isfinite(_forces(_tick(node, k))))
    assert lines == []


def _set(path: str, value):
    def mutate(message: dict) -> None:
        *parents, last = path.split(".")
        table = message
        for key in parents:
            table = table[key]
        table[last] = value
    return mutate


def _params(**changes):
    def mutate(message: dict) -> None:
        message["controller"]["params"].update(changes)
    return mutate


def _raw_nan(message: dict) -> bytes:
    return json.dumps(message).replace('"U_bar": ', '"U_bar": NaN, "x": ', 1).encode()


BAD_CONFIGURES = [
    ("NaN literal", _raw_nan, "NaN is not a JSON number"),
    ("Infinity literal", lambda m: json.dumps({**m, "reset": {"t": math.inf, "heading_angle": None}}).encode(),
     "Infinity is not a JSON number"),
    ("an integer of 5000 digits", lambda m: json.dumps(m).replace(f'"run": {RUN}', '"run": ' + "9" * 5000).encode(),
     "4300 digits"),
    ("run true", _set("run", True), "run is bool"),
    ("window 0", _params(window=0), "window is 0; allowed: an integer in [1, 10000]"),
    ("min_samples 0", _params(min_samples=0), "min_samples is 0"),
    ("min_agents 0", _params(min_agents=0), "min_agents is 0"),
    ("coverage_candidates 0", _params(coverage_candidates=0), "coverage_candidates is 0"),
    ("coverage_cell 0", _params(coverage_cell=0.0), "coverage_cell is 0.0; allowed: a number > 0"),
    ("R 0", _params(R=0.0), "R is 0.0; allowed: a number > 0"),
    ("beta 0", _params(beta=0.0), "beta is 0.0"),
    ("alpha huge", _params(alpha=1e300), "alpha is 1e+300; allowed: a finite number within"),
    ("mu 1", _params(mu=1.0), "mu is 1.0; allowed: a number in (1, 3)"),
    ("consensus 0", _params(consensus=0.0), "consensus is 0.0"),
    ("wall_follow 'no'", _params(wall_follow="no"), "wall_follow is 'no'; allowed: true or false"),
    ("window 1.5", _params(window=1.5), "window is 1.5; allowed: an integer"),
    ("sig.rs 0", _set("controller.params.sig.rs", 0.0), "sig.rs is 0.0"),
    ("sig.profile 99", _set("controller.params.sig.profile", 99), "unknown signal profile 99"),
    ("sig.h not g's", _set("controller.params.sig.h", 1.0), "sig.h is 1.0; allowed: the value"),
    ("speed not sqrt(alpha / beta)", _params(speed=9.0), "speed is 9.0; allowed: sqrt(alpha / beta)"),
    ("starts not from 0", _params(starts=[4, 8, 16, 24, 32]), "starts is [4, 8, 16, 24, 32]"),
    ("an empty swarm", _params(starts=[0, 8, 8, 24, 32]), "starts is [0, 8, 8, 24, 32]"),
    ("regions inverted", _params(regions=[[10.0, 10.0, 0.0, 0.0]] * 4), "regions [[10.0"),
    ("arena of zero size", _params(arena=[0.0, 0.0, 0.0, 0.0]), "arena is [0.0, 0.0, 0.0, 0.0]; allowed: the regions' union"),
    ("region_cells of one swarm", lambda m: m["controller"]["params"].update(
        region_cells=m["controller"]["params"]["region_cells"][:1]), "region_cells of shape (1,"),
    ("region_cells of the wrong swarm", lambda m: m["controller"]["params"].update(
        region_cells=m["controller"]["params"]["region_cells"][::-1]), "region_cells differ"),
    ("region_cell_count 0", _params(region_cell_count=[0, 0, 0, 0]), "region_cell_count is [0, 0, 0, 0]"),
    ("a missing parameter", lambda m: m["controller"]["params"].pop("window"), "lacks controller.params.window"),
    ("70,000 cars", _params(starts=[0, 70_000], regions=[[0.0, 0.0, 20.0, 20.0]]), "70000 agents; allowed: at most 10000"),
    ("track_alpha 2", _set("station.track_alpha", 2.0), "tracker alpha 2.0"),
    ("extrapolate_max -1", _set("station.extrapolate_max", -1.0), "extrapolate_max in [0, 1000]"),
    ("heading 'abc'", _set("reset.heading_angle", "abc"), "heading_angle a finite angle"),
    ("a bogus MT19937 state", _set("controller.rng", {"bit_generator": "MT19937", "state": {"key": [1], "pos": 0}}),
     "controller.rng is not a MT19937 state"),
    ("a negative PCG64 state", lambda m: m["controller"]["rng"]["state"].update(state=-1),
     "controller.rng is not a PCG64 state"),
]


@pytest.mark.parametrize("mutate, needle", [c[1:] for c in BAD_CONFIGURES], ids=[c[0] for c in BAD_CONFIGURES])
def test_a_configure_message_the_controller_cannot_run_is_refused_with_its_reason(configure, mutate, needle):
    node, lines = _node()
    message = copy.deepcopy(configure)
    payload = mutate(message)
    reply = _configure(node, payload if isinstance(payload, bytes) else message)
    assert reply["ok"] is False and needle in reply["error"], reply
    assert "allowed" in reply["error"], reply
    assert len(lines) == 1 and "\n" not in lines[0] and needle in lines[0]
    assert node.station is None  # nothing of it kept
    assert _configure(node, configure)["ok"] is True and _tick(node, 0) is not None  # and the node serves on


@pytest.mark.parametrize("agents", [MAX_AGENTS + 1, schema.MAX_AGENTS + 1])
def test_a_fleet_beyond_what_the_control_step_serves_is_refused(configure, agents):
    """16,384 cars took seconds a tick and 65,536 more memory than the machine has: a table of
    more than MAX_AGENTS (the simulator's own bound) is refused, before the wire format's limit."""
    message = copy.deepcopy(configure)
    params = params_from_message(message["controller"]["params"])
    cells = params.region_cells[:1] | params.region_cells[1:].any(axis=0)
    big = params._replace(starts=np.array([0, agents]), regions=params.arena[None].copy(),
                          region_cells=cells, region_cell_count=cells.reshape(1, -1).sum(axis=1))
    with pytest.raises(ValueError, match=f"allowed: at most {MAX_AGENTS}"):
        check_params(big)
    check_params(big._replace(starts=np.array([0, MAX_AGENTS])))  # the bound itself is served
    message["controller"]["params"] = params_to_message(big)
    node, lines = _node()
    reply = _configure(node, message)
    assert reply["ok"] is False and f"allowed: at most {MAX_AGENTS}" in reply["error"]
    assert spec_of(SimConfig, "n_agents").bounds.le == MAX_AGENTS  # the simulator never sends more


@pytest.mark.parametrize("field", ["window", "min_samples", "min_agents", "coverage_candidates"])
def test_every_count_is_held_to_at_least_one(configure, field):
    params = params_from_message(configure["controller"]["params"])
    with pytest.raises(ValueError, match=f"{field} is 0"):
        check_params(params._replace(**{field: 0}))


@pytest.mark.parametrize("field", ["R", "alpha", "beta", "l_r", "l_a", "min_flight", "tolerance", "estimate_interval",
                                   "lost_timeout", "max_duration"])
def test_every_divisor_is_held_positive(configure, field):
    params = params_from_message(configure["controller"]["params"])
    with pytest.raises(ValueError, match=f"{field} is 0.0; allowed: a number > 0"):
        check_params(params._replace(**{field: 0.0}))


# -- per tick ------------------------------------------------------------------------------------

def _served(configure) -> tuple[server.Node, list[str]]:
    node, lines = _node()
    assert _configure(node, configure)["ok"] is True
    for k in range(3):
        assert _tick(node, k) is not None
    return node, lines


def test_a_clock_that_fails_a_whole_swarm_is_refused_and_the_run_goes_on(configure):
    node, lines = _served(configure)
    failed = np.zeros(N, bool)
    failed[:8] = True
    assert _tick(node, 3, failed=failed) is None
    assert len(lines) == 1 and "fails every car of swarm 0 (cars 0-7)" in lines[0] and "allowed" in lines[0]
    assert not node.station.failed.any()  # the mask was not half applied
    assert _tick(node, 3) is not None and len(lines) == 1


def test_one_stray_counter_is_refused_and_later_ticks_are_answered(configure):
    node, lines = _served(configure)
    assert _tick(node, 3, seq=2**32 - 1) is None
    assert "tick 4294967295" in lines[-1] and f"at most {server.MAX_SEQ_GAP} ahead" in lines[-1]
    stray = schema.encode_frame(RUN, schema.Frame(2**32 - 1, 0.2, np.ones(N, bool), POSITIONS, None, np.zeros((N, 2))))
    node.handle("frame", stray)
    assert "frame 4294967295" in lines[-1]
    for k in range(3, 6):
        assert _tick(node, k) is not None


def test_a_tick_whose_time_goes_back_is_refused(configure):
    node, lines = _served(configure)
    assert _tick(node, 3, t=-4.0) is None
    assert "times that never go back" in lines[-1]
    assert _tick(node, 3) is not None


def test_an_old_tick_is_dropped_with_a_line(configure):
    node, lines = _served(configure)
    node.handle("clock", schema.encode_clock(RUN, schema.Clock(0, 0.0, 1, 1, 0, np.zeros(N, bool))))
    assert len(lines) == 1 and "tick 0 is older than tick 2" in lines[0]


@pytest.mark.parametrize("kind, changes, needle", [
    ("frame", {"velocities": np.full((N, 2), 1e300)}, "huge velocities"),
    ("readings", {"reading": 1e308}, "huge valid readings"),
    ("frame", {"frame_t": 1e8}, f"at most {server.MAX_LEAD:g} after it"),
    ("frame", {"frame_t": 1e300}, "a finite time within"),
])
def test_inputs_out_of_range_are_refused_and_every_command_stays_finite(configure, kind, changes, needle):
    node, lines = _served(configure)
    assert _tick(node, 3, **changes) is None  # lock-step: the tick waits for its frame and readings
    assert any(line.startswith(f"{kind} message") and needle in line for line in lines), lines
    for k in range(3, 7):  # sent again as they should be
        assert np.all(np.isfinite(_forces(_tick(node, k))))


def test_a_tick_the_controller_cannot_take_stops_that_run_not_the_node(configure, monkeypatch):
    node, lines = _served(configure)

    def broken(seq, t):
        raise FloatingPointError("planted")

    monkeypatch.setattr(node.station, "tick", broken)
    assert _tick(node, 3) is None
    assert "the controller stopped: tick 3 raised FloatingPointError: planted" in lines[-1]
    assert _tick(node, 4) is None and "whose controller stopped" in lines[-1] and "new configure" in lines[-1]
    monkeypatch.undo()
    assert _configure(node, configure)["resumed"] is False  # the same run again, built afresh
    assert _tick(node, 0) is not None


def test_a_state_path_that_is_a_fifo_is_refused_before_it_blocks(tmp_path):
    fifo = tmp_path / "state.fifo"
    os.mkfifo(fifo)
    assert "is not a regular file" in state_path_problem(fifo)
    assert state_path_problem(tmp_path / "new.state") is None


# -- found by the re-check of these fixes ----------------------------------------------------------

def test_a_tick_stamped_far_ahead_is_refused_and_later_ticks_are_answered(configure):
    """Taken, it made every later real tick look as if time went back."""
    node, lines = _served(configure)
    assert _tick(node, 3, t=1e9 / 2) is None
    assert f"at most {server.MAX_TICK_LEAD:g} after it" in lines[-1]
    for k in range(3, 6):
        assert _tick(node, k) is not None


def test_a_waiting_tick_sent_again_with_another_time_is_refused(configure):
    node, lines = _served(configure)
    node.handle("clock", schema.encode_clock(RUN, schema.Clock(3, 0.15, 4, 4, 0, np.zeros(N, bool))))  # waits
    node.handle("clock", schema.encode_clock(RUN, schema.Clock(3, -100.0, 4, 4, 0, np.zeros(N, bool))))
    assert "never go back" in lines[-1]
    assert _tick(node, 3) is not None and schema.decode(node.publisher.sent[-1], schema.COMMAND, RUN, N).t == 0.15


def test_two_frames_a_hair_apart_give_no_infinite_velocity(configure):
    message = copy.deepcopy(configure)
    message["station"].update(track_alpha=0.5, track_beta=0.5)
    node, lines = _node()
    assert _configure(node, message)["ok"] is True
    for seq, t, shift in ((1, 0.0, 0.0), (2, 5e-324, 1.0)):
        node.handle("frame", schema.encode_frame(RUN, schema.Frame(seq, t, np.ones(N, bool), POSITIONS + shift,
                                                                   None, None)))
    node.handle("readings", schema.encode_readings(RUN, schema.Readings(2, 0.0, np.ones(N, bool), np.zeros(N))))
    node.handle("clock", schema.encode_clock(RUN, schema.Clock(0, 0.0, 2, 2, 0, np.zeros(N, bool))))
    assert lines == [] and np.all(np.abs(_forces(node.publisher.sent[-1])) < 1e3)


@pytest.mark.parametrize("mutate, needle", [
    (_params(Q=10**401), "Q is an integer too large"),
    (_set("reset.t", 10**401), "reset"),
    (_set("station.track_alpha", 10**401), "station.track_alpha is not a finite number"),
    (_params(starts=[0, 8, 16, 24, 2**64]), "starts holds a number too large"),
    (_params(windw=5), "windw is not a parameter of the control step"),
    (_set("extra", 1), "has the key 'extra'"),
], ids=["huge Q", "huge reset t", "huge track_alpha", "huge starts", "unknown parameter", "unknown key"])
def test_huge_integers_and_unknown_keys_are_refused_by_name(configure, mutate, needle):
    node, lines = _node()
    message = copy.deepcopy(configure)
    mutate(message)
    reply = _configure(node, message)
    assert reply["ok"] is False and needle in reply["error"] and "allowed" in reply["error"], reply


def test_frames_a_stray_frame_made_old_are_said_to_be_dropped(configure):
    """A frame stamped 0.9 ahead (within the lead) made the next real frames old, car by car, in silence."""
    node, lines = _served(configure)
    stray = schema.encode_frame(RUN, schema.Frame(4, 0.15 + 0.9, np.ones(N, bool), POSITIONS + 1.0, None,
                                                  np.zeros((N, 2))))
    node.handle("frame", stray)
    assert lines == []
    assert _tick(node, 4) is not None  # its own frame (seq 5, t = 0.2) is older than the stray's
    assert len(lines) == 1 and f"{N} of its cars have a newer frame already" in lines[0]


@pytest.mark.parametrize("kind", ["frame", "readings"])
def test_inputs_a_stray_counter_made_old_are_said_to_be_dropped(configure, kind):
    """A frame (or readings) numbered 500 ahead, within the gap, is taken; the real ones after it
    are then older than the last taken and were dropped in silence, the controller going on with
    the stray's data. Each is now dropped with a line; one sent again (the same number) is not."""
    node, lines = _served(configure)
    if kind == "frame":
        stray = schema.encode_frame(RUN, schema.Frame(503, 0.15, np.ones(N, bool), POSITIONS, None, np.zeros((N, 2))))
    else:
        stray = schema.encode_readings(RUN, schema.Readings(503, 0.15, np.ones(N, bool), np.zeros(N)))
    node.handle(kind, stray)
    node.handle(kind, stray)  # sent again: taken once, no line
    assert lines == []
    _tick(node, 3)
    assert len(lines) == 1 and f"{kind} 4 is older than {kind} 503, the last taken; dropped" in lines[0]

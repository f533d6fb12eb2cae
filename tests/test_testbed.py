"""The testbed in the loop, in process (issue 16): profiles, the world-side models, the coping, the schema.

No transport here (tests/test_testbed_node.py runs the controller node over Zenoh):

- adding the ``testbed`` random stream and the ``[testbed]`` table changes nothing of a run
  without a testbed (its streams' numbers, its digest);
- the ideal profile is the identity: a run through the link is the run without it, bit for bit;
- each AMLT profile degrades what the controller sees as specified (noise, latency, lost
  frames, readings and packets), the controller copes (extrapolated poses close to the truth,
  missing readings passed as missing) and the run still finds targets;
- the cars' firmware holds a command and stops safely when it is stale; the generation-1
  adapter only ever commands its three steering states and one speed;
- every message round-trips through the schema, and every malformed one is refused with one line.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json

import numpy as np

import swarmsim
import pytest

from controllers.adapters import DiscreteSteeringAdapter
from controllers.node import schema
from controllers.testbed import DISCRETE, FORCE, PoseEstimator, ReadingInbox, VehicleFirmware
from swarmsim.config import SimConfig, with_overrides
from swarmsim.loop.simulation import RNG_STREAMS, Simulation, make_rngs, run_trial
from swarmsim.testbed import profiles
from swarmsim.testbed.link import LocalClient, TestbedLink
from swarmsim.ui.run import main as run_main, summary_dict

SHORT = dataclasses.replace(SimConfig(), duration=10.0)


def comparable(result, cfg) -> dict:
    summary = summary_dict(result, cfg)
    summary.pop("wall_seconds")
    return json.loads(json.dumps(summary))


def with_testbed(cfg: SimConfig, profile: str, **overrides) -> SimConfig:
    vehicle = profiles.PROFILES[profile].vehicle or cfg.vehicle
    return with_overrides(cfg, {"vehicle": vehicle, "testbed": {"profile": profile, **overrides}})


# -- nothing changes without a testbed ------------------------------------------------------------

def test_the_testbed_stream_leaves_the_other_streams_unchanged():
    assert RNG_STREAMS[:4] == ("targets", "initial_state", "sensor_noise", "controller") and RNG_STREAMS[4] == "testbed"
    for seed in (0, 7, 123456789):
        before = np.random.SeedSequence(seed).spawn(4)  # the streams as they were before issue 16
        rngs = make_rngs(seed)
        for name, child in zip(RNG_STREAMS[:4], before):
            np.testing.assert_array_equal(rngs[name].random(16), np.random.default_rng(child).random(16))


def test_the_testbed_table_is_left_out_of_the_digest_at_its_defaults():
    cfg = SimConfig()
    data = cfg.to_dict()
    assert data["testbed"] == dataclasses.asdict(profiles.TestbedParams())
    del data["testbed"], data["faults"]
    data["swarmsim_version"] = swarmsim.__version__
    expected = hashlib.sha256(json.dumps(data, sort_keys=True, separators=(",", ":")).encode()).hexdigest()[:16]
    assert cfg.digest() == expected
    assert with_testbed(cfg, "ideal", radio_loss=0.1).digest() != cfg.digest()
    assert not cfg.testbed.active and with_testbed(cfg, "amlt-gen2").testbed.active


def test_a_run_without_testbed_is_not_wrapped():
    sim = Simulation(SHORT, 0)
    assert type(sim.controller).__name__ == "SwarmController"


@pytest.mark.parametrize("field, value", [("profile", "gen9"), ("tracker_drop", 1.0), ("radio_loss", -0.1),
                                          ("radio_duplex", "half"), ("command_timeout", 0.0),
                                          ("tracker_velocity", "yes"), ("track_alpha", 0.0),
                                          ("tracker_latency", float("inf"))])
def test_bad_testbed_values_are_refused_naming_the_field(field, value):
    bad = profiles.TestbedParams(**{field: value})
    with pytest.raises(profiles.TestbedConfigError, match=field) as info:
        bad.resolved()
    assert "\n" not in str(info.value) and "must be" in str(info.value)


def test_overrides_take_the_profile_values_otherwise():
    p = profiles.TestbedParams(profile="amlt-gen1", radio_loss=0.2).resolved()
    assert p.radio_loss == 0.2 and p.radio_rate == 13.0 and p.radio_duplex == "one-way"
    assert p.vehicle == "microcar_gen1"


# -- the ideal profile is the identity --------------------------------------------------------------

@pytest.mark.parametrize("vehicle", ["point_mass", "microcar_gen1"])
def test_the_ideal_link_is_the_run_without_it(vehicle):
    cfg = dataclasses.replace(SHORT, vehicle=vehicle)
    base = Simulation(cfg, 1).run()
    sim = Simulation(cfg, 1)
    sim.controller = TestbedLink(LocalClient(sim.controller)).bind(sim)  # reset already done on the controller
    assert comparable(sim.run(), cfg) == comparable(base, cfg)


# -- the AMLT profiles degrade, the controller copes ------------------------------------------------

class _Spy:
    """Wraps a controller to record what it is given against the simulator's truth."""

    def __init__(self, sim):
        self.sim, self.inner = sim, sim.controller.client.controller
        self.pos_err, self.missing, self.steps = [], 0, 0
        inner_call = self.inner.compute_action

        def spy(t, positions, velocities, readings, valid):
            true = np.zeros_like(positions)
            self.sim.world.read_positions(true)
            self.pos_err.append(np.linalg.norm(positions - true, axis=1))
            self.steps += 1
            self.missing += 0 if valid is None else int(np.count_nonzero(~valid))
            assert np.all(np.isfinite(positions)) and np.all(np.isfinite(velocities))
            assert np.all(np.isfinite(readings[valid])) if valid is not None else np.all(np.isfinite(readings))
            return inner_call(t, positions, velocities, readings, valid)

        self.inner.compute_action = spy


@pytest.mark.parametrize("profile", ["amlt-gen1", "amlt-gen2"])
def test_a_profile_degrades_what_the_controller_sees_and_it_copes(profile):
    cfg = with_testbed(dataclasses.replace(SimConfig(), duration=20.0), profile)
    sim = Simulation(cfg, 2)
    assert isinstance(sim.controller, TestbedLink)
    spy = _Spy(sim)
    result = sim.run()
    p = cfg.testbed.resolved()
    err = np.concatenate(spy.pos_err)
    # Noise 0.01 per axis, one tick of latency extrapolated: the pose the controller uses is within a few cm.
    assert 0.003 < float(np.median(err)) < 0.05, np.median(err)
    assert float(np.percentile(err, 99)) < 0.3
    # Readings lost: frames dropped / cars missed (one-way) or radio packets lost (two-way), at about the rates.
    lost = spy.missing / (spy.steps * cfg.n_agents)
    expected = 1 - (1 - p.tracker_drop) * (1 - p.tracker_miss) if p.radio_duplex == "one-way" else p.radio_loss
    assert 0.5 * expected < lost < 2.5 * expected, (lost, expected)
    assert result.metrics.true_found >= 3


def test_profiles_run_through_run_trial_for_sweeps():
    cfg = with_testbed(dataclasses.replace(SimConfig(), duration=5.0), "amlt-gen2")
    a, b = run_trial(cfg, 4), run_trial(cfg, 4)
    assert a["metrics"] == b["metrics"] and a["sim_steps"] == 200


def test_the_replay_of_a_testbed_run_is_identical(tmp_path, capsys):
    path = tmp_path / "run.json"
    assert run_main(["--testbed", "amlt-gen1", "--duration", "4", "--no-rrd", "--quiet", "--summary", str(path)]) == 0
    recorded = json.loads(path.read_text())
    assert recorded["config"]["testbed"]["profile"] == "amlt-gen1" and recorded["config"]["vehicle"] == "microcar_gen1"
    assert run_main(["--replay", str(path), "--no-rrd", "--quiet"]) == 0
    assert "identical" in capsys.readouterr().out


# -- the coping pieces ---------------------------------------------------------------------------------

def test_pose_estimator_extrapolates_a_late_frame_and_holds_after_its_limit():
    est = PoseEstimator(1, alpha=0.5, beta=0.25, extrapolate_max=0.5)
    v = np.array([[2.0, -1.0]])
    for k in range(40):  # frames of a car at constant velocity, captured every 0.05
        t = 0.05 * k
        est.update(t, np.ones(1, dtype=bool), np.array([[1.0, 1.0]]) + v * t, np.zeros(1), None)
    pos, vel, yaw = np.zeros((1, 2)), np.zeros((1, 2)), np.zeros(1)
    est.predict(1.95 + 0.05, pos, vel, yaw)  # one tick after the last frame
    np.testing.assert_allclose(pos, np.array([[1.0, 1.0]]) + v * 2.0, atol=1e-3)
    np.testing.assert_allclose(vel, v, atol=1e-3)
    est.predict(1.95 + 5.0, pos, vel, yaw)  # lost for long: extrapolated only 0.5, then held
    np.testing.assert_allclose(pos, np.array([[1.0, 1.0]]) + v * (1.95 + 0.5), atol=1e-3)


def test_reading_inbox_passes_missing_readings_as_missing():
    inbox = ReadingInbox(3)
    inbox.put(np.array([True, False, True]), np.array([0.5, np.nan, 0.2]))
    readings, valid = inbox.take()
    assert valid.tolist() == [True, False, True] and np.isnan(readings[1]) and readings[0] == 0.5
    readings, valid = inbox.take()  # nothing new since: all missing, none reused
    assert valid.tolist() == [False, False, False] and np.all(np.isnan(readings))
    inbox.put(np.ones(3, dtype=bool), np.array([1.0, 2.0, 3.0]))
    assert inbox.take()[1] is None  # every car has one


def test_firmware_holds_the_newest_command_and_stops_when_it_is_stale():
    fw = VehicleFirmware(2, FORCE, timeout=0.3, stop_gain=4.0)
    vel = np.array([[1.0, 0.0], [0.0, -2.0]])
    fw.output(0.0, vel)
    np.testing.assert_array_equal(fw.out_forces, -4.0 * vel)  # nothing received yet: the safe stop
    fw.receive(np.array([True, True]), 0.0, forces=np.array([[1.0, 2.0], [3.0, 4.0]]))
    fw.receive(np.array([True, False]), 0.1, forces=np.array([[5.0, 6.0], [7.0, 8.0]]))
    fw.receive(np.array([True, True]), 0.05, forces=np.array([[9.0, 9.0], [9.0, 9.0]]))  # late and old: ignored
    fw.output(0.3, vel)
    assert fw.out_forces[0].tolist() == [5.0, 6.0]
    assert fw.out_forces[1].tolist() == [9.0, 9.0]  # newer than the 0.0 one it held
    fw.output(0.45, vel)  # car 0's command is 0.35 old, car 1's 0.4: both stop
    np.testing.assert_array_equal(fw.out_forces, -4.0 * vel)
    car = VehicleFirmware(1, DISCRETE, timeout=0.5, stop_gain=4.0)
    car.receive(np.ones(1, dtype=bool), 1.0, steer=np.array([1], dtype=np.int8), throttle=np.array([1], dtype=np.uint8))
    car.output(1.4, vel[:1])
    assert (car.out_steer[0], car.out_throttle[0]) == (1, 1)
    car.output(1.6, vel[:1])
    assert (car.out_steer[0], car.out_throttle[0]) == (0, 0)


def test_the_generation_1_adapter_commands_only_its_discrete_states():
    params = {"ctrl_lo": np.array([[0.0, -4.0]]), "ctrl_hi": np.array([[2.0, 4.0]])}
    n = 500
    adapter = DiscreteSteeringAdapter(n, params)
    rng = np.random.default_rng(0)
    force, vel, yaw = rng.normal(0, 4, (n, 2)), rng.normal(0, 1.5, (n, 2)), rng.uniform(-9, 9, n)
    out = adapter(force, vel, yaw, None, np.zeros((n, 2)))
    assert {tuple(row) for row in out} <= {(0.0, 0.0), (2.0, -4.0), (2.0, 0.0), (2.0, 4.0)}
    assert len({tuple(row) for row in out}) == 4
    steer, throttle = np.zeros(1, dtype=np.int8), np.zeros(1, dtype=np.uint8)
    v = np.array([[2.0, 0.0]])
    adapter1 = DiscreteSteeringAdapter(1, params)
    adapter1.command(-4.0 * v, v, np.zeros(1), steer, throttle)  # the halt brake: stop
    assert throttle[0] == 0
    adapter1.command(np.array([[0.0, 8.0]]), v, np.zeros(1), steer, throttle)  # asked to go left: go, steer left
    assert (steer[0], throttle[0]) == (1, 1)
    adapter1.command(np.zeros((1, 2)), v, np.array([4 * np.pi]), steer, throttle)  # straight on (heading wraps)
    assert (steer[0], throttle[0]) == (0, 1)
    with pytest.raises(ValueError, match="drive"):
        DiscreteSteeringAdapter(1, {"ctrl_lo": np.array([[-1.0, -4.0]]), "ctrl_hi": np.array([[2.0, 4.0]])})


# -- the schema ------------------------------------------------------------------------------------------

RUN = 0x1234_5678_9ABC_DEF0


def _messages(n: int = 5, s: int = 2):
    rng = np.random.default_rng(3)
    visible = rng.random(n) > 0.3
    frame = schema.Frame(7, 1.25, visible, rng.normal(size=(n, 2)), rng.normal(size=n), rng.normal(size=(n, 2)))
    readings = schema.Readings(9, 1.2, rng.random(n) > 0.5, rng.normal(size=n))
    clock = schema.Clock(25, 1.25, 7, 9, 3, rng.random(n) > 0.8)
    command = schema.Command(25, 1.25, schema.FORCE, rng.normal(size=(n, 2)), None, None, 4, 3,
                             [(1.15, 1, 3.5, 4.25)], np.array([0, 1], dtype=np.int8), rng.normal(size=(s, 2)),
                             rng.normal(size=(s, 2)), np.array([[np.nan, np.nan], [1.0, 2.0]]), rng.normal(size=n),
                             (rng.random(n) > 0.5).astype(np.int8))
    discrete = dataclasses.replace(command, kind=schema.DISCRETE, forces=None,
                                   steer=np.array([-1, 0, 1, 0, 1], dtype=np.int8)[:n],
                                   throttle=np.array([1, 0, 1, 1, 0], dtype=np.uint8)[:n])
    return [(schema.FRAME, schema.encode_frame, frame), (schema.READINGS, schema.encode_readings, readings),
            (schema.CLOCK, schema.encode_clock, clock), (schema.COMMAND, schema.encode_command, command),
            (schema.COMMAND, schema.encode_command, discrete)]


def _same(a, b) -> bool:
    if isinstance(a, np.ndarray):
        return a.shape == b.shape and np.array_equal(a, b, equal_nan=True)
    if isinstance(a, list):
        return len(a) == len(b) and all(tuple(x) == tuple(y) for x, y in zip(a, b))
    return a == b


@pytest.mark.parametrize("index", range(5))
def test_every_message_round_trips_exactly(index):
    kind, encode, message = _messages()[index]
    data = encode(RUN, message)
    back = schema.decode(data, kind, RUN, 5)
    for field in dataclasses.fields(message):
        a, b = getattr(message, field.name), getattr(back, field.name)
        if field.name == "visible" or isinstance(a, np.ndarray) and a.dtype == bool:
            assert np.array_equal(a, b), field.name
        elif isinstance(a, np.ndarray) and field.name == "positions":
            assert np.array_equal(a[message.visible], b[message.visible])
        else:
            assert a is None and b is None or _same(a, b), field.name


def test_the_header_is_the_documented_32_bytes():
    data = schema.encode_clock(RUN, schema.Clock(3, 0.15, 1, 2, 0, np.zeros(4, dtype=bool)))
    assert schema.HEADER.size == 32 and len(data) == 32 + 12 + 4
    assert data[:4] == b"SWRM" and int.from_bytes(data[4:6], "little") == 1 and int.from_bytes(data[8:16], "little") == RUN


def _corruptions():
    kind, encode, frame = _messages()[0]
    good = encode(RUN, frame)
    wrong_version = good[:4] + (9).to_bytes(2, "little") + good[6:]
    return [
        ("empty", b"", schema.FRAME, "shorter than"),
        ("not-ours", b"GET / HTTP/1.1\r\n\r\n" + bytes(40), schema.FRAME, "does not start"),
        ("wrong-version", wrong_version, schema.FRAME, "version 9"),
        ("truncated", good[:-3], schema.FRAME, "truncated"),
        ("trailing", good + b"\0", schema.FRAME, "past its end"),
        ("wrong-kind", good, schema.CLOCK, "frame message where a clock"),
        ("other-run", good, schema.FRAME, "run"),
        ("nan-position", encode(RUN, dataclasses.replace(frame, positions=np.full((5, 2), np.nan))), schema.FRAME,
         "non-finite"),
        ("bad-flags", good[:32] + (8).to_bytes(4, "little") + good[36:], schema.FRAME, "flags"),
        ("bad-mask", good[:36] + b"\x07" + good[37:], schema.FRAME, "0 or 1"),
    ]


@pytest.mark.parametrize("name, data, kind, words", _corruptions(), ids=[c[0] for c in _corruptions()])
def test_a_malformed_message_is_refused_with_one_line(name, data, kind, words):
    run = RUN + 1 if name == "other-run" else RUN
    with pytest.raises(schema.SchemaError) as info:
        schema.decode(data, kind, run, 5)
    text = str(info.value)
    assert words in text and "\n" not in text and "allowed" in text


def test_configure_json_is_checked():
    with pytest.raises(schema.SchemaError, match="schema"):
        schema.decode_json(json.dumps({"schema": "other/9"}).encode(), "configure message")
    with pytest.raises(schema.SchemaError, match="not UTF-8 JSON"):
        schema.decode_json(b"\xff{", "configure message")
    with pytest.raises(ValueError):
        schema.encode_json({"x": float("nan")})


# -- the command line --------------------------------------------------------------------------------------

CLI_ERRORS = [
    ("node-no-scheme", ["--node", "127.0.0.1:7447"], "--node"),
    ("node-not-loopback", ["--node", "tcp/192.168.1.2:7447"], "--node"),
    ("node-all-interfaces", ["--node", "tcp/0.0.0.0:7447"], "--node"),
    ("node-with-local", ["--node", "tcp/127.0.0.1:7447", "--controller", "local"], "--node"),
    ("controller-cloud", ["--controller", "cloud"], "--controller"),
    ("testbed-gen3", ["--testbed", "amlt-gen3"], "--testbed"),
    ("realtime-in-process", ["--realtime"], "--realtime"),
    ("node-timeout-0", ["--controller", "remote", "--node-timeout", "0"], "--node-timeout"),
    ("node-timeout-in-process", ["--node-timeout", "2"], "--node-timeout"),
    ("node-state-with-node", ["--node", "tcp/127.0.0.1:7447", "--node-state", "x.state"], "--node-state"),
    ("config-testbed-loss", ["--config", "{toml}"], "--config"),
]


@pytest.mark.parametrize("name, args, flag", CLI_ERRORS, ids=[c[0] for c in CLI_ERRORS])
def test_bad_testbed_flags_are_one_line_exit_2_and_write_nothing(tmp_path, capsys, name, args, flag):
    toml = tmp_path / "bad.toml"
    toml.write_text("[testbed]\nprofile = \"amlt-gen2\"\nradio_loss = 1.5\n")
    out = tmp_path / "out"
    out.mkdir()
    args = [a.replace("{toml}", str(toml)) for a in args]
    with pytest.raises(SystemExit) as info:
        run_main([*args, "--duration", "1", "--quiet", "--summary", str(out / "s.json"), "--rrd", str(out / "r.rrd")])
    assert info.value.code == 2
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 1 and flag in lines[0], lines
    assert any(words in lines[0] for words in ("allowed", "must be", "choose from")), lines  # names what is allowed
    assert list(out.iterdir()) == []


def test_the_testbed_flag_selects_its_vehicle_unless_one_is_given(tmp_path):
    from swarmsim.ui.run import build_parser, config_from_args

    parser = build_parser()
    cfg = config_from_args(parser.parse_args(["--testbed", "amlt-gen1"]), parser)
    assert cfg.vehicle == "microcar_gen1" and cfg.testbed.profile == "amlt-gen1"
    cfg = config_from_args(parser.parse_args(["--testbed", "amlt-gen1", "--vehicle", "point_mass"]), parser)
    assert cfg.vehicle == "point_mass"
    toml = tmp_path / "t.toml"
    toml.write_text("vehicle = \"microcar\"\n[testbed]\nprofile = \"amlt-gen2\"\nradio_loss = 0.1\n")
    cfg = config_from_args(parser.parse_args(["--config", str(toml)]), parser)
    assert cfg.testbed.resolved().radio_loss == 0.1 and cfg.vehicle == "microcar"


from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402


@settings(max_examples=300, deadline=None)
@given(index=st.integers(0, 4), cuts=st.lists(st.tuples(st.integers(0, 2000), st.integers(0, 255)), max_size=6),
       truncate=st.integers(0, 2000), junk=st.binary(max_size=64))
def test_no_byte_string_makes_a_decoder_raise_anything_but_a_schema_error(index, cuts, truncate, junk):
    kind, encode, message = _messages()[index]
    data = bytearray(encode(RUN, message))
    for at, value in cuts:
        data[at % len(data)] = value
    data = bytes(data[:truncate]) + junk if truncate < len(data) else bytes(data) + junk
    for expect in (kind, schema.FRAME, schema.COMMAND):
        try:
            schema.decode(data, expect, RUN, 5)
        except schema.SchemaError as exc:
            assert "\n" not in str(exc)

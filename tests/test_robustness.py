"""Fault injection, numerical guards and exact replay (issue 8).

- Faults (``config.FaultParams``): failed agents, sensor dropout, Student-t and Laplace
  noise; each validated, each run by the one compiled loop (tests/test_one_path.py and
  tests/test_oracle.py hold it to itself and to the numpy reference), and the
  algorithm still finds targets with each of them in the end-to-end scenario of
  tests/test_search_e2e.py (one swarm of 8, arena 10, 3 targets, 100 time units).
- The numerical guard (``swarmsim.loop.guards``): a NaN or a MuJoCo warning stops the run with a
  one-line error naming the quantity, the agent and the time; the CLI exits 1 and records
  the failure in the summary, leaving no recording behind.
- ``python -m swarmsim.run --replay SUMMARY``: the same summary again, or a one-line refusal.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from controllers.controller import SwarmController
from controllers.filters import FilterParams
from swarmsim.config import ConfigError, FaultParams, SimConfig, with_overrides
from swarmsim.loop.guards import NumericalError
from swarmsim.loop.simulation import Simulation
from swarmsim.world.noise import GaussianNoise, LaplaceNoise, StudentTNoise, make_noise
from swarmsim.world.sensing import SensorModel
from swarmsim.world.targets import TargetField

REPO = Path(__file__).resolve().parent.parent
E2E = SimConfig(arena_size=10.0, n_agents=8, n_swarms=1, n_targets=3, duration=100.0)


def _with_faults(cfg: SimConfig, **faults) -> SimConfig:
    return dataclasses.replace(cfg, faults=FaultParams(**faults))


# -- the config ------------------------------------------------------------------------------
@pytest.mark.parametrize("faults, field", [
    ({"fail_agents": 8}, "fail_agents"), ({"fail_agents": -1}, "fail_agents"), ({"fail_time": -1.0}, "fail_time"),
    ({"fail_time": math.inf}, "fail_time"), ({"sensor_dropout": 1.0}, "sensor_dropout"),
    ({"sensor_dropout": -0.1}, "sensor_dropout"), ({"noise": "cauchy"}, "noise"),
    ({"noise": "student-t", "noise_nu": 2.0}, "noise_nu"), ({"fail_damping": -1.0}, "fail_damping"),
])
def test_bad_faults_are_refused_naming_the_field(faults, field):
    with pytest.raises(ConfigError, match=rf"^faults\.{field} must be .*\(got "):
        _with_faults(SimConfig(), **faults).validate()


def test_faults_are_sweepable_from_toml_and_leave_fault_free_digests_alone():
    cfg = with_overrides(SimConfig(), {"faults": {"fail_agents": 2, "fail_time": 10, "noise": "laplace"}})
    assert cfg.faults == FaultParams(fail_agents=2, fail_time=10.0, noise="laplace")
    cfg.validate()
    assert cfg.digest() != SimConfig().digest()
    # A config at the fault defaults hashes as if the section did not exist.
    import hashlib

    from swarmsim import __version__

    legacy = {k: v for k, v in SimConfig().to_dict().items() if k not in ("faults", "testbed")}
    legacy["swarmsim_version"] = __version__
    text = json.dumps(legacy, sort_keys=True, separators=(",", ":"))
    assert SimConfig().digest() == hashlib.sha256(text.encode()).hexdigest()[:16]


# -- noise families --------------------------------------------------------------------------
@pytest.mark.parametrize("noise", [GaussianNoise(0.3), StudentTNoise(0.3, 3.0), StudentTNoise(0.3, 5.0),
                                   LaplaceNoise(0.3)], ids=["gaussian", "t3", "t5", "laplace"])
def test_every_noise_family_has_the_psnr_variance(noise):
    z = noise.corrupt(np.zeros(400_000), np.random.default_rng(1))
    assert abs(z.mean()) < 0.005
    # Sample std within 3% (t3's variance estimate converges slowly: its kurtosis is infinite).
    assert z.std() == pytest.approx(0.3, rel=0.03 if isinstance(noise, StudentTNoise) else 0.01)
    if isinstance(noise, LaplaceNoise):  # scale sigma / sqrt(2): mean |z| = sigma / sqrt(2)
        assert np.abs(z).mean() == pytest.approx(0.3 / math.sqrt(2), rel=0.01)


def test_student_t_needs_nu_above_2_and_make_noise_knows_the_families():
    with pytest.raises(ValueError):
        StudentTNoise(0.3, 2.0)
    assert make_noise("student-t", 0.3, 4.0) == StudentTNoise(0.3, 4.0)
    assert make_noise("laplace", 0.3) == LaplaceNoise(0.3) and make_noise("gaussian", 0.3) == GaussianNoise(0.3)
    with pytest.raises(ValueError):
        make_noise("cauchy", 0.3)


def test_dropout_loses_readings_at_rate_p_and_keeps_the_noise_stream():
    field = TargetField(np.array([[2.0, 2.0]]), 1.0, 0.5, 1.0)
    plain = SensorModel(field, GaussianNoise(0.3), np.random.default_rng(5), n_agents=32)
    lossy = SensorModel(field, GaussianNoise(0.3), np.random.default_rng(5), dropout=0.2, n_agents=32)
    lost, total = 0, 0
    pos = np.random.default_rng(6).uniform(0, 4, (32, 2))
    for _ in range(2000):
        a, b = plain.read(pos).copy(), lossy.read(pos).copy()
        assert np.all(np.isnan(b) == ~lossy.valid)        # a lost reading has no value ...
        np.testing.assert_array_equal(b[lossy.valid], a[lossy.valid])  # ... the others are unchanged
        lost += int((~lossy.valid).sum())
        total += len(b)
    assert lost / total == pytest.approx(0.2, abs=0.01)  # binomial sd 0.0016
    with pytest.raises(ValueError):
        SensorModel(field, GaussianNoise(0.3), np.random.default_rng(5), dropout=1.0)


# -- the controller with missing readings and failed agents -----------------------------------
def _controller(n_swarms: int = 2, per: int = 6) -> SwarmController:
    cfg = SimConfig()
    soa = np.repeat(np.arange(n_swarms), per)
    regions = np.tile([0.0, 0.0, 20.0, 20.0], (n_swarms, 1))
    c = SwarmController(soa, regions, cfg.swarm, cfg.search, cfg.locating, FilterParams(), 1.0, 0.5, 1.0,
                        np.random.default_rng(0))
    c.reset(0.0)
    return c


def test_missing_readings_are_not_zero_readings():
    c = _controller()
    rng = np.random.default_rng(1)
    pos, vel = rng.uniform(5, 15, (12, 2)), rng.standard_normal((12, 2))
    for _ in range(50):
        c.compute_action(0.0, pos, vel, np.full(12, 0.8))
    f_before, U_before, b_before = c.kalman_f.copy(), c.cusum_U.copy(), c.status_b.copy()
    valid = np.zeros(12, dtype=bool)
    valid[:3] = True
    readings = np.zeros(12)  # a zero where the reading is lost must change nothing
    c.compute_action(0.05, pos, vel, readings, valid)
    np.testing.assert_array_equal(c.kalman_f[3:], f_before[3:])
    np.testing.assert_array_equal(c.cusum_U[3:], U_before[3:])
    np.testing.assert_array_equal(c.status_b[3:], b_before[3:])
    assert np.all(c.kalman_f[:3] < f_before[:3])  # the real zero readings pull f down


def test_failed_agents_are_excluded_from_everything():
    c = _controller()
    rng = np.random.default_rng(2)
    pos, vel = rng.uniform(5, 15, (12, 2)), rng.standard_normal((12, 2))
    for _ in range(60):  # every agent on a strong signal: all at b = 1
        c.compute_action(0.0, pos, vel, np.full(12, 0.9))
    assert np.all(c.status_b == 1)
    failed = np.zeros(12, dtype=bool)
    failed[[4, 5, 10, 11]] = True  # the last two of each swarm
    c.fail_agents(failed)
    assert np.all(c.status_b[failed] == 0)  # no vote
    np.testing.assert_array_equal(c.consensus_count, [1, 1])  # ceil(0.25 * 4 working agents)
    forces = c.compute_action(0.05, pos, vel, np.full(12, 0.9)).copy()
    np.testing.assert_array_equal(forces[failed], 0.0)  # no force
    np.testing.assert_array_equal(c.status_b[failed], 0)  # no readings: b stays 0
    np.testing.assert_allclose(c.centre, [pos[0:4].mean(axis=0), pos[6:10].mean(axis=0)], rtol=1e-12)
    # The others' forces do not depend on where the failed agents are (no interaction).
    moved = pos.copy()
    moved[failed] += rng.uniform(-0.5, 0.5, (4, 2))
    c2 = _controller()
    for _ in range(60):
        c2.compute_action(0.0, pos, vel, np.full(12, 0.9))
    c2.fail_agents(failed)
    np.testing.assert_array_equal(c2.compute_action(0.05, moved, vel, np.full(12, 0.9)), forces)
    with pytest.raises(ValueError):
        c.fail_agents(np.arange(12) < 6)  # swarm 0 would have no working agent left


def _run(cfg: SimConfig, seed: int):
    sim = Simulation(cfg, seed)
    return sim, sim.run()


def test_failed_agents_stop_dead_and_stay_as_obstacles():
    cfg = _with_faults(dataclasses.replace(SimConfig(), duration=6.0), fail_agents=2, fail_time=2.0)
    sim = Simulation(cfg, 3)
    failed = (np.arange(32) % 8) >= 6
    seen = []
    while sim.time < cfg.duration - 1e-9:
        sim.step()
        if sim.time > 2.0:
            np.testing.assert_array_equal(sim.controls[failed], 0.0)  # zero actuation
            assert not sim.sensor.valid[failed].any()                   # no readings
            assert not sim.controller.status_b[failed].any()            # no votes
            seen.append(sim.world.data.qvel[sim.world.qvel_xy].reshape(-1, 2)[failed].copy())
    np.testing.assert_array_equal(sim.failed, failed)
    speed = np.linalg.norm(seen[-1], axis=1)
    assert speed.max() < 1e-3, speed  # fail_damping 5: at rest 4 time units later (was ~2)
    sim.world.read_positions(sim.positions)
    assert np.all((sim.positions[failed] > 0) & (sim.positions[failed] < cfg.arena_size))
    # The failed agents are still collidable bodies: their geoms keep their contact bits.
    model = sim.world.model
    assert all(model.geom_contype[model.body(f"agent{i}/base").geomadr[0]] != 0 for i in np.flatnonzero(failed))


# -- the algorithm keeps working (end-to-end scenario, fixed seeds) -----------------------------
# Over seeds 0-9 of E2E (measured): no fault finds >= 2 of 3 targets on 10/10 seeds with no
# false register; 2 of 8 failed at t = 10 on 9/10; 20% dropout, Student-t (nu = 3) and Laplace
# noise on 10/10, all with no false register. The filters needed no retuning.
def _errors(result) -> list[float]:
    return [float(np.min(np.linalg.norm(result.targets - [r["x"], r["y"]], axis=1)))
            for r in result.metrics.registrations]


def test_swarm_with_two_failed_agents_still_registers_targets():
    cfg = _with_faults(E2E, fail_agents=2, fail_time=10.0)
    sim, result = _run(cfg, seed=1)
    m = result.metrics
    after = [r for r in result.registrations if r.time > 10.0]
    assert len(after) >= 1  # registrations by the six survivors
    assert m.true_found >= 2 and m.false_registers == 0
    assert max(_errors(result)) < 0.3
    assert sim.failed.sum() == 2 and sim.failed[6:].all()


@pytest.mark.parametrize("faults", [{"sensor_dropout": 0.2}, {"noise": "student-t", "noise_nu": 3.0},
                                    {"noise": "laplace"}], ids=["dropout-20%", "student-t-3", "laplace"])
def test_end_to_end_finds_targets_under_dropout_and_heavy_tails(faults):
    result = _run(_with_faults(E2E, **faults), seed=0)[1]
    m = result.metrics
    assert m.true_found >= 2 and m.false_registers == 0
    assert max(_errors(result)) < 0.3  # measured 0.05 (dropout), 0.13 (t3), 0.08 (Laplace)


# -- the numerical guard --------------------------------------------------------------------
def _nan_after(monkeypatch, when: float, dof: int, where: str = "qvel") -> None:
    """After each call of the compiled loop, write a NaN into qvel (or qpos) of ``dof`` once MuJoCo's
    time has passed ``when`` (one control step per call when the run is recorded or stepped)."""
    original = Simulation._advance

    def advance(self, n_steps, early_end):
        reason = original(self, n_steps, early_end)
        if self.world.data.time > when:
            getattr(self.world.data, where)[dof] = np.nan
        return reason

    monkeypatch.setattr(Simulation, "_advance", advance)


def test_guard_names_quantity_agent_and_time(monkeypatch):
    cfg = dataclasses.replace(SimConfig(), duration=3.0)
    sim = Simulation(cfg, 0)
    _nan_after(monkeypatch, 1.02, int(sim.world.qvel_xy[2 * 3 + 1]))  # agent 3, joint y
    with pytest.raises(NumericalError) as info:
        sim.run(on_step=lambda s, r: None)  # one control step per compiled call
    err = info.value
    assert re.fullmatch(r"non-finite qvel of agent 3 \(joint y\) at t=1\.05", str(err)), str(err)
    assert (err.agent, err.quantity) == (3, "qvel") and err.time == pytest.approx(1.05)


def test_guard_reports_non_finite_controls_and_mujoco_warnings():
    sim = Simulation(dataclasses.replace(SimConfig(), duration=1.0), 0)
    sim.controls[5, 1] = np.inf
    with pytest.raises(NumericalError, match=r"^non-finite control of agent 5 \(control 1\) at t=0\.00$"):
        sim.guard.check(0.0)
    sim.controls[:] = 0.0
    sim.world.data.warning.number[5] += 1  # as MuJoCo does on a bad qacc (it then resets the state)
    sim.world.data.warning.lastinfo[5] = int(sim.world.qvel_xy[2 * 7])
    with pytest.raises(NumericalError, match=r"^MuJoCo warning BADQACC of agent 7 \(joint x\) at t=0\.50: "):
        sim.guard.check(0.5)
    sim.guard.check(0.55)  # reported once, then the count is the new baseline


def test_guard_off_and_cheap_state_unchanged():
    cfg = dataclasses.replace(SimConfig(), duration=2.0)
    a, b = Simulation(cfg, 4).run(), Simulation(cfg, 4, guard=False).run()
    np.testing.assert_array_equal(a.final_positions, b.final_positions)  # the guard only reads


def _cli(args: list[str], cwd: Path, timeout: float = 180) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONHASHSEED": "0", "PYTHONPATH": str(REPO)}
    return subprocess.run([sys.executable, "-m", "swarmsim.run", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=timeout, env=env)


def test_cli_numerical_failure_in_process(monkeypatch, tmp_path, capsys):
    from swarmsim.ui import run

    _nan_after(monkeypatch, 0.52, 2 * 3 + 1, where="qvel")  # point mass: qvel row 7 is agent 3's y
    out = tmp_path / "out"
    code = run.main(["--duration", "2", "--quiet", "--seed", "2", "--rrd", str(out / "run.rrd"),
                     "--summary", str(out / "summary.json")])
    err = capsys.readouterr().err
    assert code == 1
    assert err == "python -m swarmsim.run: error: non-finite qvel of agent 3 (joint y) at t=0.55\n"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "failed" and summary["error"] == "non-finite qvel of agent 3 (joint y) at t=0.55"
    assert "metrics" not in summary and summary["seed"] == 2 and summary["sim_time"] == pytest.approx(0.55)
    assert sorted(p.name for p in out.iterdir()) == ["summary.json"]  # no recording, no partial


UNLIMITED_VEHICLE = (REPO / "models/vehicles/point_mass/point_mass.xml").read_text().replace(
    'ctrllimited="true" ctrlrange="-50 50"', 'ctrllimited="false"')


def test_cli_blow_up_exits_1_with_one_line_and_a_failed_summary(tmp_path):
    """An absurd but valid model: unlimited motors and a drag beta = 1000 that the held controls overshoot."""
    assert 'ctrllimited="false"' in UNLIMITED_VEHICLE
    (tmp_path / "unlimited.xml").write_text(UNLIMITED_VEHICLE)
    (tmp_path / "blow.toml").write_text("[swarm]\nbeta = 1000.0\n")
    out = tmp_path / "out"
    proc = _cli(["--duration", "5", "--quiet", "--vehicle", "unlimited.xml", "--config", "blow.toml",
                 "--rrd", "out/run.rrd", "--summary", "out/summary.json"], cwd=tmp_path)
    assert proc.returncode == 1, proc.stderr
    lines = proc.stderr.splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert re.match(r"python -m swarmsim\.run: error: .* of agent \d+ .*at t=\d+\.\d\d", lines[0]), lines[0]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "failed" and lines[0].endswith(summary["error"])
    assert sorted(p.name for p in out.iterdir()) == ["summary.json"]
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()  # MuJoCo's own warning log is silenced


# -- replay ----------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def recorded(tmp_path_factory) -> tuple[Path, dict]:
    root = tmp_path_factory.mktemp("replay")
    proc = _cli(["--duration", "4", "--quiet", "--no-rrd", "--seed", "5", "--fail-agents", "2@1",
                 "--sensor-dropout", "0.2", "--noise", "student-t:3", "--summary", "a.json"], cwd=root)
    assert proc.returncode == 0, proc.stderr
    return root, json.loads((root / "a.json").read_text())


def test_summary_records_versions_and_faults(recorded):
    import mujoco

    from swarmsim import __version__

    _, a = recorded
    assert (a["version"], a["mujoco_version"], a["status"]) == (__version__, mujoco.__version__, "ok")
    assert a["config"]["faults"] == {"fail_agents": 2, "fail_time": 1.0, "fail_damping": 5.0,
                                     "sensor_dropout": 0.2, "noise": "student-t", "noise_nu": 3.0}


def test_replay_gives_the_identical_summary(recorded):
    root, a = recorded
    proc = _cli(["--replay", "a.json", "--quiet", "--no-rrd", "--summary", "b.json"], cwd=root)
    assert proc.returncode == 0, proc.stderr
    assert "identical" in proc.stdout
    b = json.loads((root / "b.json").read_text())
    assert {k: v for k, v in a.items() if k != "wall_seconds"} == {k: v for k, v in b.items() if k != "wall_seconds"}


def _edited(a: dict, **changes) -> str:
    data = json.loads(json.dumps(a))
    for key, value in changes.items():
        if value is None:
            del data[key]
        else:
            data[key] = value
    return json.dumps(data)


@pytest.mark.parametrize("name, text, message", [
    ("swarmsim-version", lambda a: _edited(a, version="0.0.1"), "was written by swarmsim '0.0.1'"),
    ("mujoco-minor", lambda a: _edited(a, mujoco_version="3.1.6"), "was written with MuJoCo '3.1.6'"),
    ("no-mujoco-version", lambda a: _edited(a, mujoco_version=None), "missing key mujoco_version"),
    ("no-config-no-seed", lambda a: _edited(a, config=None, seed=None), "missing keys config, seed"),
    ("malformed", lambda a: '{"version": "0.1.0", ', "is not valid JSON"),
    ("not-an-object", lambda a: "[1, 2]", "is not a run summary"),
    ("bad-config", lambda a: _edited(a, config={"n_agents": "many"}), "has a config that cannot be run"),
    ("bad-seed", lambda a: _edited(a, seed=-1), "has a bad seed"),
])
def test_replay_refuses_unusable_summaries(recorded, name, text, message):
    root, a = recorded
    path = root / f"{name}.json"
    path.write_text(text(a))
    proc = _cli(["--replay", path.name, "--quiet", "--no-rrd", "--summary", f"{name}-out.json"], cwd=root)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("python -m swarmsim.run: error: argument --replay: "), proc.stderr
    assert message in lines[0]
    assert not (root / f"{name}-out.json").exists()


def test_replay_refuses_model_flags(recorded):
    root, _ = recorded
    proc = _cli(["--replay", "a.json", "--seed", "3", "--no-rrd"], cwd=root)
    assert proc.returncode == 2 and "--replay: not allowed with --seed" in proc.stderr


def test_replay_that_differs_exits_1(recorded):
    root, a = recorded
    data = json.loads(json.dumps(a))
    data["final_positions"][0][0] += 1e-9
    (root / "tampered.json").write_text(json.dumps(data))
    proc = _cli(["--replay", "tampered.json", "--quiet", "--no-rrd"], cwd=root)
    assert proc.returncode == 1
    assert proc.stderr.splitlines() == [
        "python -m swarmsim.run: error: replay of tampered.json differs from the recorded summary in: final_positions"]


def test_the_target_lookup_gives_the_sum_over_every_target_bit_for_bit():
    """field_at reads only the targets of an agent's cell (swarmsim.world.sensing.TargetLookup):
    the same terms in the same order as the sum over every target, so the same bits, at random
    points, on cell edges, off the grid and for non-finite positions. Catches a disc left out of a
    cell it reaches into (the first planted defect: no margin and a cell too small) or a wrong
    cell index (the second: x and y swapped)."""
    from numba import njit

    from controllers.signal_model import g_sq, make_signal
    from swarmsim.world.sensing import TargetLookup, field_at, target_lookup

    @njit
    def every_target(px, py, targets, sig):
        total = 0.0
        for j in range(targets.shape[0]):
            dx = px - targets[j, 0]
            dy = py - targets[j, 1]
            d2 = dx * dx + dy * dy
            if d2 < sig.rs_sq or d2 != d2:
                total += g_sq(d2, sig)
        return total

    @njit
    def both(points, lookup, sig, out):
        for i in range(points.shape[0]):
            out[i, 0] = field_at(points[i, 0], points[i, 1], lookup, sig)
            out[i, 1] = every_target(points[i, 0], points[i, 1], lookup.targets, sig)

    rng = np.random.default_rng(8)
    sig = make_signal(1.0, 0.5, 1.0)
    targets = np.vstack([rng.uniform(1.0, 19.0, (40, 2)), [[5.0, 5.0], [5.3, 5.0], [6.0, 6.0]]])
    lookup = target_lookup(targets, sig.rs)
    edges = lookup.lo_x + np.arange(lookup.nx + 1) / lookup.inv_cell
    points = np.vstack([rng.uniform(-1.0, 21.0, (20000, 2)),
                        np.column_stack([np.repeat(edges, 7), rng.uniform(0.0, 20.0, 7 * len(edges))]),
                        targets + rng.normal(0.0, 1e-12, targets.shape), targets + [0.999999999999, 0.0],
                        [[np.nan, 5.0], [5.0, np.inf], [-1e300, 5.0], [1e300, 1e300]]])
    out = np.zeros((len(points), 2))
    both(points, lookup, sig, out)
    assert np.array_equal(out[:, 0], out[:, 1], equal_nan=True)
    assert np.count_nonzero(out[:, 1]) > 1000 and np.isnan(out[-4, 1])

    short = target_lookup(targets, 0.9 * sig.rs)
    missed = lookup._replace(start=short.start, items=short.items, inv_cell=short.inv_cell, nx=short.nx,
                             ny=short.ny, lo_x=short.lo_x, lo_y=short.lo_y)
    swapped = TargetLookup(targets, lookup.lo_y, lookup.lo_x, lookup.inv_cell, lookup.ny, lookup.nx,
                           lookup.start, lookup.items, False)
    for wrong in (missed, swapped):
        both(points, wrong, sig, out)
        assert not np.array_equal(out[:, 0], out[:, 1], equal_nan=True)
    wide = np.vstack([targets, [[3000.0, 3000.0]]])  # spread over more than MAX_LOOKUP_CELLS cells of r_s
    coarse = target_lookup(wide, sig.rs)
    assert 1.0 / coarse.inv_cell > sig.rs
    both(points, coarse, sig, out)
    assert np.array_equal(out[:, 0], out[:, 1], equal_nan=True)
    empty = target_lookup(np.zeros((0, 2)), 1.0)
    both(points[:5], empty, sig, out[:5])
    assert np.all(out[:5] == 0.0)
    broken = target_lookup(np.vstack([targets, [[np.nan, 3.0]]]), sig.rs)  # no grid: every target, NaN
    both(points[:50], broken, sig, out[:50])
    assert np.array_equal(out[:50, 0], out[:50, 1], equal_nan=True) and np.isnan(out[:50, 0]).all()

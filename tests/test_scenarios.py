"""Named scenarios of ``python -m swarmsim.run --scenario``; above all Figure 9's ``flyover``.

Figure 9 of the paper: a swarm of N = 24 with D ~ 13.5 > 4 r_s (r_s = 1.5, p = 25%) flies
over a target without detecting it, because fewer than 25% of its agents are ever inside
the target's sensing disc (Eq. 22 is violated).
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from controllers.swarming import swarm_diameter
from swarmsim.analysis.scaling import diameter_upper_bound
from swarmsim.scenarios import SCENARIOS, flyover
from swarmsim.loop.simulation import Simulation

REPO = Path(__file__).resolve().parent.parent
RERUN = Path(sys.executable).parent / "rerun"
SEEDS = (0, 1, 2)


def _run_cli(*args: str, timeout: float = 180) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONHASHSEED": "0"}
    return subprocess.run([sys.executable, "-m", "swarmsim.run", *args], cwd=REPO, capture_output=True,
                          text=True, timeout=timeout, env=env)


@pytest.fixture(scope="module")
def flyover_runs() -> dict:
    """Each seed's flyover run, with D, the centre's distance to the target and the agents inside."""
    runs = {}
    for seed in SEEDS:
        sim = Simulation(flyover(), seed)
        target = np.asarray(sim.targets[0])
        rs = sim.cfg.sensor.rs
        log = {"t": [], "D": [], "dist": [], "inside": [], "x": [], "phase": False, "b_max": 0}

        def on_step(sim, record):
            pos = record.positions
            log["t"].append(record.time)
            log["D"].append(swarm_diameter(pos))
            log["dist"].append(float(np.hypot(*(pos.mean(axis=0) - target))))
            log["inside"].append(float(np.mean(np.hypot(*(pos - target).T) < rs)))
            log["x"].append(float(pos[:, 0].mean()))
            log["phase"] = log["phase"] or bool(sim.controller.phase.any())
            log["b_max"] = max(log["b_max"], int(np.sum(sim.controller.status_b)))

        result = sim.run(on_step=on_step)
        runs[seed] = {**{k: np.asarray(v) if isinstance(v, list) else v for k, v in log.items()},
                      "result": result, "cfg": sim.cfg}
    return runs


def test_flyover_is_figure9s_setup():
    cfg = flyover()
    assert (cfg.n_agents, cfg.n_swarms, cfg.sensor.rs, cfg.locating.consensus) == (24, 1, 1.5, 0.25)
    assert len(cfg.start.targets) == 1 and cfg.start.heading_deg == 0.0
    cfg.validate()


def test_flyover_swarm_diameter_is_about_13_5_and_violates_eq22(flyover_runs):
    bound = diameter_upper_bound(1.5, 0.25)
    assert bound == pytest.approx(6.0)  # Eq. 22: 4 r_s
    for seed, run in flyover_runs.items():
        near = run["dist"] < 5.0  # while the swarm is over the target
        assert near.any(), f"seed {seed}: the swarm never came near the target"
        D_pass = float(run["D"][near].mean())
        assert 12.0 <= D_pass <= 15.0, f"seed {seed}: D over the target {D_pass:.2f}, paper ~13.5"
        assert D_pass > 4 * run["cfg"].sensor.rs
        assert float(run["D"][run["t"] >= run["t"][-1] / 2].mean()) > bound  # and after the transient too


def test_flyover_swarm_centre_passes_over_the_target(flyover_runs):
    for seed, run in flyover_runs.items():
        rs = run["cfg"].sensor.rs
        k = int(np.argmin(run["dist"]))
        assert run["dist"][k] < rs, f"seed {seed}: closest approach {run['dist'][k]:.2f} >= r_s"
        # it comes from the west and leaves to the east: a flyover, not a stop
        tx = run["cfg"].start.targets[0][0]
        assert run["x"][0] < tx - 10 and run["x"][-1] > tx + 3
        assert 0 < k < len(run["dist"]) - 1


def test_flyover_never_detects_or_registers(flyover_runs):
    for seed, run in flyover_runs.items():
        result = run["result"]
        consensus = run["cfg"].locating.consensus
        assert not run["phase"], f"seed {seed}: the swarm switched to locating"
        assert math.isnan(result.detection_time)
        assert result.registrations == [] and result.metrics.registered == 0
        assert result.sim_time == pytest.approx(run["cfg"].duration)  # ran to the end
        # Why (Section 6.2): fewer than 25% of the agents are ever inside the sensing disc.
        assert run["inside"].max() < consensus, f"seed {seed}: {run['inside'].max():.2f} inside at once"
        assert run["b_max"] < consensus * run["cfg"].n_agents


@pytest.mark.skipif(not RERUN.exists(), reason="rerun CLI not installed next to the interpreter")
def test_flyover_cli_run_and_its_recording(tmp_path):
    rrd, summary = tmp_path / "flyover.rrd", tmp_path / "flyover.json"
    proc = _run_cli("--scenario", "flyover", "--rrd", str(rrd), "--summary", str(summary), "--quiet")
    assert proc.returncode == 0, proc.stderr
    assert "registered 0" in proc.stdout
    assert rrd.exists() and rrd.stat().st_size > 0
    verify = subprocess.run([str(RERUN), "rrd", "verify", str(rrd)], capture_output=True, text=True, timeout=120)
    assert verify.returncode == 0, verify.stdout + verify.stderr
    stats = subprocess.run([str(RERUN), "rrd", "stats", str(rrd)], capture_output=True, text=True, timeout=120)
    assert stats.returncode == 0, stats.stderr
    for entity in ("/targets", "/targets/sensing", "/agents", "/agents/trails", "/swarms/heading"):
        assert f"{entity}:" in stats.stdout, f"{entity} missing from the recording"
    import json

    data = json.loads(summary.read_text())
    assert data["metrics"]["registered"] == 0 and data["targets"] == [[26.0, 20.0]]
    final_x = np.mean([p[0] for p in data["final_positions"]])
    assert final_x > 26.0 + 3  # the swarm ended up past the target


def test_scenario_names_are_listed_by_help():
    proc = _run_cli("--help", timeout=60)
    assert proc.returncode == 0
    text = " ".join(proc.stdout.split())
    for name in SCENARIOS:
        assert name in text
    assert "{" + ",".join(sorted(SCENARIOS)) + "}" in text


def test_unknown_scenario_exits_2_with_one_line(tmp_path):
    proc = _run_cli("--scenario", "nosuch", "--rrd", str(tmp_path / "x.rrd"), timeout=60)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "--scenario" in lines[0] and "flyover" in lines[0], proc.stderr
    assert "Traceback" not in proc.stderr
    assert not (tmp_path / "x.rrd").exists()

"""SwarmRecording writes a loadable .rrd (checked with the `rerun` CLI; no viewer, no network)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from swarmsim.ui.recording import SwarmRecording

RERUN = Path(sys.executable).parent / "rerun"

pytestmark = pytest.mark.skipif(not RERUN.exists(), reason="rerun CLI not installed next to the interpreter")


def _rerun(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([str(RERUN), *args], capture_output=True, text=True, timeout=120)


@pytest.fixture(scope="module", autouse=True)
def _no_analytics():
    proc = _rerun("analytics", "disable")
    assert proc.returncode == 0, proc.stderr


def _synthetic_run(path: Path, *, divide: bool, n_targets: int, with_headings: bool) -> None:
    rng = np.random.default_rng(1)
    N, S, L = 8, 2, 20.0
    swarm_of_agent = np.repeat(np.arange(S), N // S)
    regions = np.array([[0.0, 0.0, L / 2, L], [L / 2, 0.0, L, L]]) if divide else None
    targets = rng.uniform(0, L, (n_targets, 2))
    pos = rng.uniform(0, L, (N, 2))
    with SwarmRecording(
        path, L, swarm_of_agent, regions, targets, sensing_radius=3.0, cusum_B=0.1,
        traced_agents=(0, 1, 2), trail_length=10, recording_id="test-run",
    ) as rec:
        for f in range(100):
            t = 0.1 * f
            pos = np.clip(pos + rng.normal(0.0, 0.2, pos.shape), 0.0, L)
            yaw = rng.uniform(-np.pi, np.pi, N) if with_headings else None
            heading = rng.normal(size=(S, 2))
            heading /= np.linalg.norm(heading, axis=1, keepdims=True)
            centre = np.stack([pos[swarm_of_agent == s].mean(axis=0) for s in range(S)])
            locating = np.array([f >= 50, False])
            b = (rng.random(N) < 0.3).astype(np.int8)
            estimate = np.full((S, 2), np.nan)
            estimate[0] = centre[0] + 0.5 if locating[0] else np.nan
            rec.log_frame(t, pos, yaw, heading, centre, locating, b, estimate)
            for k in range(2):
                true = rng.random(N)
                raw = true + rng.normal(0.0, 0.3, N)
                rec.log_sensor(t + 0.05 * k, raw, true + 0.02, b, true)
            if f in (30, 70):
                rec.log_registration(t, *pos[0], swarm=0, false=(f == 70))


@pytest.mark.parametrize(
    "divide,n_targets,with_headings", [(True, 3, True), (False, 0, False)], ids=["divide", "roam-no-targets"]
)
def test_recording_is_valid_rrd(tmp_path, divide, n_targets, with_headings):
    path = tmp_path / "run.rrd"
    _synthetic_run(path, divide=divide, n_targets=n_targets, with_headings=with_headings)
    assert path.exists() and path.stat().st_size > 0

    verify = _rerun("rrd", "verify", str(path))
    assert verify.returncode == 0, verify.stdout + verify.stderr

    stats = _rerun("rrd", "stats", str(path))
    assert stats.returncode == 0, stats.stderr
    expected = [
        "/agents", "/agents/trails", "/agents/detecting", "/swarms/heading", "/swarms/estimate",
        "/registrations", "/arena/walls",
    ]
    expected += [f"/sensors/agent{i}/{s}" for i in (0, 1, 2) for s in ("raw", "kalman", "true", "b", "B")]
    if divide:
        expected += ["/arena/regions", "/agents/heading"]
    if n_targets:
        expected += ["/targets", "/targets/sensing"]
    for entity in expected:
        assert f"{entity}:" in stats.stdout, f"{entity} missing from rrd stats"
    if not divide:
        assert "/arena/regions:" not in stats.stdout
        assert "/agents/heading:" not in stats.stdout


def test_close_is_idempotent(tmp_path):
    rec = SwarmRecording(tmp_path / "x.rrd", 10.0, np.zeros(3, int), None, np.zeros((0, 2)), 1.0, 0.1)
    rec.log_sensor(0.0, np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3))
    rec.close()
    rec.close()
    assert _rerun("rrd", "verify", str(tmp_path / "x.rrd")).returncode == 0

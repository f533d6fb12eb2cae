"""The command line, ``python -m swarmsim.run``, run as a user runs it (a subprocess).

Bad input: exit status 2, one line on stderr naming the flag, no traceback and nothing
written. Good input: a summary that is a function of the seed alone, and a recording the
rerun CLI accepts.
"""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
RERUN = Path(sys.executable).parent / "rerun"

BROKEN_VEHICLE = """<mujoco model="cart">
  <worldbody>
    <body name="base"><joint name="x" type="slide" axis="1 0 0"/><geom type="sphere" size="0.1"/></body>
  </worldbody>
</mujoco>
"""

# (id, arguments, the flag the error must name)
ERROR_CASES = [
    ("arena-0", ["--arena", "0"], "--arena"),
    ("arena-negative", ["--arena", "-3"], "--arena"),
    ("arena-abc", ["--arena", "abc"], "--arena"),
    ("agents-0", ["--agents", "0"], "--agents"),
    ("swarms-0", ["--swarms", "0"], "--swarms"),
    ("swarms-not-dividing", ["--swarms", "3", "--agents", "32"], "--swarms"),
    ("policy-spiral", ["--policy", "spiral"], "--policy"),
    ("vehicle-unknown", ["--vehicle", "nosuchcar"], "--vehicle"),
    ("vehicle-missing-file", ["--vehicle", "path/to/missing.xml"], "--vehicle"),
    ("vehicle-breaks-contract", ["--vehicle", "{broken_vehicle}"], "--vehicle"),
    ("mu-1", ["--mu", "1"], "--mu"),
    ("mu-3.5", ["--mu", "3.5"], "--mu"),
    ("duration-0", ["--duration", "0"], "--duration"),
    ("targets-negative", ["--targets", "-1"], "--targets"),
    ("rs-0", ["--rs", "0"], "--rs"),
    ("consensus-0", ["--consensus", "0"], "--consensus"),
    ("consensus-150", ["--consensus", "150"], "--consensus"),
    # Faults (issue 8): K < agents per swarm, T >= 0, P in [0, 1), NU > 2.
    ("fail-agents-all", ["--fail-agents", "8@10"], "--fail-agents"),
    ("fail-agents-all-of-4", ["--agents", "8", "--swarms", "2", "--fail-agents", "4@1"], "--fail-agents"),
    ("fail-agents-no-time", ["--fail-agents", "2"], "--fail-agents"),
    ("fail-agents-negative-time", ["--fail-agents", "2@-1"], "--fail-agents"),
    ("fail-agents-negative-k", ["--fail-agents", "-1@3"], "--fail-agents"),
    ("sensor-dropout-1", ["--sensor-dropout", "1"], "--sensor-dropout"),
    ("sensor-dropout-negative", ["--sensor-dropout", "-0.2"], "--sensor-dropout"),
    ("noise-cauchy", ["--noise", "cauchy"], "--noise"),
    ("noise-student-t-no-nu", ["--noise", "student-t"], "--noise"),
    ("noise-student-t-nu-2", ["--noise", "student-t:2"], "--noise"),
    ("replay-missing", ["--replay", "no/such/summary.json"], "--replay"),
]


def _run(args: list[str], timeout: float = 120) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONHASHSEED": "0"}
    return subprocess.run([sys.executable, "-m", "swarmsim.run", *args], cwd=REPO, capture_output=True, text=True,
                          timeout=timeout, env=env)


@pytest.fixture(scope="module")
def error_runs(tmp_path_factory) -> dict:
    """Every error case, run concurrently (each is a fresh interpreter), with its own output dir."""
    root = tmp_path_factory.mktemp("cli_errors")
    broken = root / "broken_vehicle.xml"
    broken.write_text(BROKEN_VEHICLE)

    def one(case):
        name, args, flag = case
        out = root / name
        out.mkdir()
        summary, rrd = out / "summary.json", out / "run.rrd"
        args = [a.replace("{broken_vehicle}", str(broken)) for a in args]
        proc = _run([*args, "--duration", "1", "--quiet", "--summary", str(summary), "--rrd", str(rrd)])
        return name, (proc, out, summary, rrd)

    with ThreadPoolExecutor(max_workers=4) as pool:
        return dict(pool.map(one, ERROR_CASES))


@pytest.mark.parametrize("name, args, flag", ERROR_CASES, ids=[c[0] for c in ERROR_CASES])
def test_bad_input_is_one_line_exit_2_and_writes_nothing(error_runs, name, args, flag):
    proc, out, summary, rrd = error_runs[name]
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    lines = proc.stderr.splitlines()
    assert len(lines) == 1, proc.stderr
    assert flag in lines[0], lines[0]
    assert "Traceback" not in proc.stderr and "Traceback" not in proc.stdout
    assert not summary.exists() and not rrd.exists()
    assert list(out.iterdir()) == []  # no partial or temporary files either


@pytest.fixture(scope="module")
def summaries(tmp_path_factory) -> dict:
    root = tmp_path_factory.mktemp("cli_runs")
    runs = {"A": 7, "B": 7, "C": 8}

    def one(item):
        label, seed = item
        path = root / f"{label}.json"
        proc = _run(["--duration", "3", "--no-rrd", "--quiet", "--seed", str(seed), "--summary", str(path)])
        assert proc.returncode == 0, proc.stderr
        return label, json.loads(path.read_text())

    with ThreadPoolExecutor(max_workers=3) as pool:
        return dict(pool.map(one, runs.items()))


def _without_wall(summary: dict) -> dict:
    return {k: v for k, v in summary.items() if k != "wall_seconds"}


def test_same_seed_same_summary(summaries):
    assert _without_wall(summaries["A"]) == _without_wall(summaries["B"])


def test_different_seed_different_summary(summaries):
    a, c = summaries["A"], summaries["C"]
    assert a["seed"] == 7 and c["seed"] == 8
    assert a["final_positions"] != c["final_positions"]
    assert a["targets"] != c["targets"]


def test_summary_contents(summaries):
    s = summaries["A"]
    for key in ("config", "seed", "sim_steps", "sim_time", "wall_seconds", "final_positions", "swarm_of_agent",
                "metrics", "targets"):
        assert key in s, key
    cfg = s["config"]
    n = cfg["n_agents"]
    assert (n, cfg["n_swarms"], cfg["n_targets"], cfg["duration"]) == (32, 4, 20, 3.0)
    assert s["sim_time"] == pytest.approx(3.0)
    assert s["sim_steps"] == round(3.0 / cfg["timestep"])
    assert isinstance(s["wall_seconds"], float) and s["wall_seconds"] >= 0
    assert len(s["final_positions"]) == n and all(len(p) == 2 for p in s["final_positions"])
    L = cfg["arena_size"]
    assert all(0 <= x <= L and 0 <= y <= L for x, y in s["final_positions"])
    assert s["swarm_of_agent"] == [i // (n // cfg["n_swarms"]) for i in range(n)]
    assert len(s["targets"]) == cfg["n_targets"] and all(len(t) == 2 for t in s["targets"])
    m = s["metrics"]
    for key in ("avg_time", "avg_error", "false_register_pct", "registered", "true_found", "registrations"):
        assert key in m, key
    assert isinstance(m["registered"], int) and isinstance(m["true_found"], int)
    assert 0 <= m["true_found"] <= m["registered"]


@pytest.mark.skipif(not RERUN.exists(), reason="rerun CLI not installed next to the interpreter")
def test_recording_is_verified_by_rerun(tmp_path):
    disable = subprocess.run([str(RERUN), "analytics", "disable"], capture_output=True, text=True, timeout=60)
    assert disable.returncode == 0, disable.stderr
    rrd = tmp_path / "out" / "run.rrd"
    proc = _run(["--duration", "2", "--quiet", "--seed", "3", "--rrd", str(rrd)])
    assert proc.returncode == 0, proc.stderr
    assert rrd.is_file() and rrd.stat().st_size > 0
    assert [p.name for p in rrd.parent.iterdir()] == ["run.rrd"]  # the temporary file was renamed away
    verify = subprocess.run([str(RERUN), "rrd", "verify", str(rrd)], capture_output=True, text=True, timeout=120)
    assert verify.returncode == 0, verify.stdout + verify.stderr


# -- found by the second QA pass (a walk through README) ------------------------------------------

def test_output_into_a_pipe_whose_reader_left_ends_quietly(tmp_path):
    """``... --list-vehicles | head -1`` once ended in a BrokenPipeError traceback."""
    read, write = os.pipe()
    os.close(read)  # the reader is gone before the first line
    try:
        proc = subprocess.run([sys.executable, "-m", "swarmsim.run", "--list-vehicles"], cwd=tmp_path, stdout=write,
                              stderr=subprocess.PIPE, text=True, timeout=120)
    finally:
        os.close(write)
    assert proc.returncode == 141 and proc.stderr == "", proc.stderr  # 128 + SIGPIPE, as a Unix tool ends


def test_the_vehicle_list_is_aligned(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "swarmsim.run", "--list-vehicles"], cwd=tmp_path,
                          capture_output=True, text=True, timeout=120)
    rows = [line.split(None, 2) for line in proc.stdout.splitlines()]
    lines = proc.stdout.splitlines()
    starts = {(line.index(row[1], len(row[0])), line.index(row[2], len(row[0]) + len(row[1])))
              for line, row in zip(lines, rows)}
    assert len(rows) >= 4 and len(starts) == 1, proc.stdout  # each column starts at one place


def test_a_preset_replaces_the_scenarios_algorithm_whole():
    """``--scenario flyover --preset swarmsim`` ran the paper's algorithm under the name swarmsim."""
    from swarmsim.config import SimConfig, apply_preset
    from swarmsim.scenarios import flyover

    ours = apply_preset(flyover(), "swarmsim")
    world = dataclasses.replace(flyover(), preset="swarmsim", locating=SimConfig().locating,
                                filters=SimConfig().filters)
    assert ours.preset == "swarmsim" and ours.locating == SimConfig().locating and ours.filters == SimConfig().filters
    assert ours.swarm.C_r == world.swarm.C_r == 10.0 and ours.arena_size == 40.0  # the scenario's world stays
    assert ours.search.coverage == SimConfig().search.coverage and ours.search.min_flight == 1000.0
    for name in ("swarmsim", "paper"):  # applying a preset twice, or after the other, gives the same config
        assert apply_preset(apply_preset(SimConfig(), name), name) == apply_preset(SimConfig(), name)
        other = "paper" if name == "swarmsim" else "swarmsim"
        assert apply_preset(apply_preset(SimConfig(), other), name) == apply_preset(SimConfig(), name)
    assert apply_preset(SimConfig(), "swarmsim") == SimConfig()


def test_a_replay_keeps_the_recording_of_the_run_it_checks(tmp_path):
    first = subprocess.run([sys.executable, "-m", "swarmsim.run", "--duration", "1", "--summary", "s.json",
                            "--quiet"], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert first.returncode == 0, first.stderr
    recording = tmp_path / "results" / "run_seed0.rrd"
    before = recording.stat().st_mtime_ns
    replay = subprocess.run([sys.executable, "-m", "swarmsim.run", "--replay", "s.json", "--quiet"], cwd=tmp_path,
                            capture_output=True, text=True, timeout=300)
    assert replay.returncode == 0, replay.stderr
    assert recording.stat().st_mtime_ns == before and "recording:" not in replay.stdout
    assert replay.stdout.splitlines()[-1].startswith("replay: the summary is identical")  # the verdict comes last

"""The sweep engine (swarmsim.sweeps) and the tables experiment CLI (swarmsim.experiments).

Fake trial functions (tests/sweep_fakes.py) exercise the machinery in microseconds; the
real run_trial gets one small smoke run where it imports.
"""

from __future__ import annotations

import csv
import dataclasses
import functools
import math
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

TESTS_DIR = Path(__file__).resolve().parent
REPO_ROOT = TESTS_DIR.parent
if str(TESTS_DIR) not in sys.path:  # workers (spawn / forkserver / Dask) inherit sys.path
    sys.path.insert(0, str(TESTS_DIR))

import sweep_fakes  # noqa: E402
from cli_checks import ENV, wait_for  # noqa: E402

from swarmsim.config import SimConfig  # noqa: E402
from swarmsim.sweeps.tables import CASES, ROW_LABELS, paper_rows, parse_rows, table_seed, table_tasks  # noqa: E402
from swarmsim.ui.experiments import main  # noqa: E402
from swarmsim.sweeps import (  # noqa: E402
    DaskEngine,
    ProcessPoolEngine,
    SerialEngine,
    SweepError,
    Task,
    derive_seed,
    mean_ci,
    read_trials,
    run_sweep,
    summarize,
    trial_columns,
)
from swarmsim.sweeps.triallog import _TrialLog  # noqa: E402

FAKE = "sweep_fakes:fake_trial"
METRIC_COLUMNS = ["avg_time", "avg_error", "false_register_pct", "registered", "true_found",
                  "false_registers", "time_per_registration", "sim_steps", "sim_time"]


def _rows(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _tables(out: Path, *extra: str, trial_fn: str = FAKE) -> int:
    return main(["tables", "--out", str(out), "--trial-fn", trial_fn, "--quiet", *extra])


def _small_tasks(n_trials: int = 3, rows=("4*", "16")) -> list[Task]:
    return table_tasks(SimConfig(), [1], list(rows), n_trials, base_seed=7)


def _metrics_by_trial(path: Path) -> dict:
    return {(r["digest"], r["seed"]): tuple(r[c] for c in METRIC_COLUMNS)
            for r in _rows(path) if r["status"] == "ok"}


# --------------------------------------------------------------------------
# seeds and rows
# --------------------------------------------------------------------------
def test_seed_rule_is_the_documented_seedsequence():
    s = derive_seed(5, 1, "4*", 3)
    import hashlib

    word = int.from_bytes(hashlib.sha256(b"4*").digest()[:8], "little")
    expected = int(np.random.SeedSequence(5, spawn_key=(1, word, 3)).generate_state(1, np.uint64)[0]) >> 1
    assert s == expected == table_seed(5, 1, "4*", 3)
    assert 0 <= s < 2**63
    seeds = {table_seed(0, c, r, k) for c in CASES for r in ROW_LABELS for k in range(50)}
    assert len(seeds) == 2 * 9 * 50  # all distinct
    assert table_seed(0, 1, "4*", 0) != table_seed(1, 1, "4*", 0)
    with pytest.raises(ValueError):
        derive_seed(-1, 0)


def test_rows_match_the_paper_tables():
    paper = paper_rows()
    tasks = table_tasks(SimConfig(), [1, 2], list(ROW_LABELS), 1)
    assert len(tasks) == len(paper) == 18
    ours = sorted((t.meta["case"], t.meta["swarms"], t.meta["agents_per_swarm"], t.meta["policy"],
                   t.meta["targets"], t.meta["duration"]) for t in tasks)
    theirs = sorted((p["case"], p["swarms"], p["agents_per_swarm"], p["policy"], p["targets"],
                     p["time_limit"]) for p in paper)
    assert ours == theirs
    for t in tasks:
        cfg = t.config
        assert (cfg.arena_size, cfg.n_agents, cfg.sensor.rs) == (20.0, 32, 1.0)
        assert cfg.n_swarms == t.meta["swarms"] and cfg.search.policy == t.meta["policy"]
        cfg.validate()
    assert len({t.config.digest() for t in tasks}) == 18
    assert parse_rows("16, 4,4*,4") == ["4*", "4", "16"]
    for bad in ("1*", "5", "4**", "", "4,,8"):
        with pytest.raises(ValueError, match="allowed"):
            parse_rows(bad)


def test_mean_ci_ignores_nan_and_is_order_free():
    assert mean_ci([]) == (pytest.approx(math.nan, nan_ok=True), pytest.approx(math.nan, nan_ok=True), 0)
    m, h, n = mean_ci([1.0, float("nan"), 3.0])
    assert (m, n) == (2.0, 2) and h == pytest.approx(12.706204736 * 1.0 / 1.0, rel=1e-6)
    xs = list(np.random.default_rng(0).normal(size=101))
    assert mean_ci(xs) == mean_ci(xs[::-1])


# --------------------------------------------------------------------------
# outputs
# --------------------------------------------------------------------------
def test_outputs_of_a_two_trial_sweep_of_two_rows(tmp_path):
    out = tmp_path / "res"
    assert _tables(out, "--trials", "2", "--rows", "4*,16", "--workers", "2") == 0
    assert sorted(p.name for p in out.iterdir()) == ["figure4.png", "figure5.png", "summary.csv",
                                                     "tables.md", "trials.csv"]
    raw = (out / "trials.csv").read_text()
    assert raw.endswith("\n")
    trials = _rows(out / "trials.csv")
    assert len(trials) == 2 * 2 * 2 and all(r["status"] == "ok" and r["error"] == "" for r in trials)
    assert list(trials[0]) == trial_columns(
        ["case", "row", "swarms", "agents_per_swarm", "policy", "targets", "duration", "trial"])
    for r in trials:  # each row's numbers are exactly what the trial function returned
        cfg = SimConfig(n_swarms=int(r["swarms"]), n_targets=int(r["targets"]), duration=float(r["duration"]),
                        search=dataclasses.replace(SimConfig().search, policy=r["policy"]))
        assert cfg.digest() == r["digest"]
        assert int(r["seed"]) == table_seed(0, int(r["case"]), r["row"], int(r["trial"]))
        want = sweep_fakes.fake_trial(cfg, int(r["seed"]))["metrics"]
        for k, v in want.items():
            assert float(r[k]) == pytest.approx(v, nan_ok=True, rel=0, abs=0)

    summary = _rows(out / "summary.csv")
    assert [(s["case"], s["row"]) for s in summary] == [("1", "4*"), ("1", "16"), ("2", "4*"), ("2", "16")]
    for s in summary:
        assert (s["trials"], s["ok"], s["failed"]) == ("2", "2", "0")
        vals = [float(r["avg_time"]) for r in trials if (r["case"], r["row"]) == (s["case"], s["row"])]
        finite = [v for v in vals if math.isfinite(v)]
        assert int(s["avg_time_n"]) == len(finite)
        if finite:
            assert float(s["avg_time_mean"]) == pytest.approx(np.mean(finite))
        assert "paper_avg_time" in s
    assert float(next(s for s in summary if s["row"] == "4*" and s["case"] == "1")["paper_avg_time"]) == 3.15

    md = (out / "tables.md").read_text()
    assert "## Table 1: Case 1: 20 targets, time limit 50.0" in md
    assert "## Table 2: Case 2: 5 targets, time limit 200.0" in md
    assert ("| Swarms | Agents/swarm | ≥ 4/swarm | Average time | (paper) | ×1.5 | Per-swarm time "
            "| Last reg. / reg. | Average error | (paper) | ×1.5 | False reg. | (paper) | ×1.5 | Duplicates "
            "| Found fraction | Wall-band found | Interior found | Trials | Failed |") in md
    assert "| 4* | 8 |" in md and "| 16 | 2 |" in md and "| 3.15 |" in md and "8.68%" in md

    import matplotlib.image

    for name in ("figure4.png", "figure5.png"):
        data = (out / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n"
        img = matplotlib.image.imread(out / name)
        assert img.shape[0] > 200 and img.shape[1] > 400


def test_only_requested_cases_get_figures(tmp_path):
    out = tmp_path / "res"
    assert _tables(out, "--trials", "1", "--rows", "2", "--cases", "2", "--workers", "0") == 0
    assert (out / "figure5.png").exists() and not (out / "figure4.png").exists()
    assert "Table 1" not in (out / "tables.md").read_text()


# --------------------------------------------------------------------------
# resume
# --------------------------------------------------------------------------
def test_resume_after_kill_gives_the_same_summary(tmp_path):
    args = ("--trials", "4", "--rows", "1,8*,8", "--cases", "1", "--workers", "2")
    full, killed = tmp_path / "full", tmp_path / "killed"
    assert _tables(full, *args) == 0
    assert _tables(killed, *args) == 0
    # Simulate a kill: rows lost (never written) and a torn last line (killed mid-write).
    path = killed / "trials.csv"
    lines = path.read_text().splitlines(keepends=True)
    assert len(lines) == 1 + 12
    path.write_text("".join(lines[:6]) + lines[9][: len(lines[9]) // 2])
    for name in ("summary.csv", "tables.md", "figure4.png"):
        (killed / name).unlink()
    assert _tables(killed, *args) == 0
    assert (killed / "summary.csv").read_bytes() == (full / "summary.csv").read_bytes()
    assert (killed / "tables.md").read_bytes() == (full / "tables.md").read_bytes()
    rows = _rows(path)
    assert len(rows) == 12 and len({(r["digest"], r["seed"]) for r in rows}) == 12
    assert _metrics_by_trial(path) == _metrics_by_trial(full / "trials.csv")
    # Nothing left to do: a rerun runs no trial and rewrites the same summary.
    before = path.read_bytes()
    assert _tables(killed, *args) == 0
    assert path.read_bytes() == before
    assert (killed / "summary.csv").read_bytes() == (full / "summary.csv").read_bytes()
    assert not [p for p in killed.iterdir() if p.name.startswith(".")]  # no temp files left


def test_read_trials_repairs_only_a_torn_last_line(tmp_path):
    cols = trial_columns(["a"])
    good = ",".join(["x"] * len(cols)) + "\n"
    head = ",".join(cols) + "\n"
    p = tmp_path / "trials.csv"
    for tail in ("x,y,z", "x,y\n", good[:-1]):  # no newline / too few fields / no newline
        p.write_text(head + good + tail)
        assert len(read_trials(p, cols, repair=True)) == 1
        assert p.read_text() == head + good
    p.write_text(head[:5])  # killed while writing the header
    assert read_trials(p, cols, repair=True) == [] and p.read_text() == ""
    p.write_text(head + "x,y\n" + good)  # damage before the last line: refuse, touch nothing
    with pytest.raises(SweepError, match="line 2"):
        read_trials(p, cols, repair=True)
    assert p.read_text() == head + "x,y\n" + good
    p.write_text("other,header\n")
    with pytest.raises(SweepError, match="other columns"):
        read_trials(p, cols, repair=True)


def test_second_sweep_on_the_same_file_is_refused(tmp_path):
    cols = trial_columns(["a"])
    log = _TrialLog(tmp_path / "trials.csv", cols)
    try:
        with pytest.raises(SweepError, match="another sweep"):
            _TrialLog(tmp_path / "trials.csv", cols)
    finally:
        log.close()


# --------------------------------------------------------------------------
# failures
# --------------------------------------------------------------------------
def test_failing_trial_is_recorded_retried_once_and_the_sweep_completes(tmp_path):
    tasks = _small_tasks(3)
    bad = tasks[2].seed
    fn = functools.partial(sweep_fakes.failing_trial, fail_seeds=(bad,))
    out = tmp_path / "trials.csv"
    calls = []
    with ProcessPoolEngine(2) as engine:
        res = run_sweep(tasks, out, fn, engine, progress=lambda *a: calls.append(a))
    assert (res.total, res.ok, res.failed, res.attempts) == (6, 5, 1, 7)
    assert calls[-1] == (6, 1, 6)
    rows = _rows(out)
    failed = [r for r in rows if r["status"] == "failed"]
    assert [(int(r["seed"]), r["attempt"]) for r in failed] == [(bad, "1"), (bad, "2")]
    assert all(r["error"].startswith(f"RuntimeError: boom at seed {bad} [sweep_fakes.py:") for r in failed)
    assert all(r["avg_time"] == "" for r in failed)
    rec = next(r for r in res.records if r["seed"] == bad)
    assert rec["status"] == "failed" and rec["attempts"] == 2 and math.isnan(rec["avg_time"])
    summary = summarize(res.records, ["row"])
    assert [(s["row"], s["trials"], s["ok"], s["failed"]) for s in summary] == [("4*", 3, 2, 1), ("16", 3, 3, 0)]
    # On resume, a trial recorded failed twice is done ...
    res2 = run_sweep(tasks, out, fn, SerialEngine())
    assert res2.attempts == 0 and res2.failed == 1
    # ... unless asked to retry failures.
    res3 = run_sweep(tasks, out, sweep_fakes.fake_trial, SerialEngine(), retry_failed=True)
    assert (res3.attempts, res3.failed, res3.ok) == (1, 0, 6)


def test_flaky_trial_succeeds_on_its_retry_and_resume_counts_earlier_failures(tmp_path):
    tasks = _small_tasks(2)
    flaky = tasks[1].seed
    fn = functools.partial(sweep_fakes.flaky_trial, marker_dir=str(tmp_path), flaky_seeds=(flaky,))
    out = tmp_path / "trials.csv"
    res = run_sweep(tasks, out, fn, SerialEngine())
    assert (res.ok, res.failed, res.attempts) == (4, 0, 5)
    statuses = [(r["status"], r["attempt"]) for r in _rows(out) if int(r["seed"]) == flaky]
    assert statuses == [("failed", "1"), ("ok", "2")]
    # A trial that failed once before a kill gets exactly one more attempt on resume.
    lines = out.read_text().splitlines(keepends=True)
    out.write_text("".join(l for l in lines if f",{flaky}," not in l or ",failed," in l))
    always = functools.partial(sweep_fakes.failing_trial, fail_seeds=(flaky,))
    res = run_sweep(tasks, out, always, SerialEngine())
    assert res.attempts == 1 and res.failed == 1
    assert [r["attempt"] for r in _rows(out) if int(r["seed"]) == flaky] == ["1", "2"]


def test_malformed_result_is_a_failed_trial(tmp_path):
    res = run_sweep(_small_tasks(1, rows=("4",)), tmp_path / "t.csv", sweep_fakes.bad_result_trial,
                    SerialEngine())
    assert res.failed == 1
    assert _rows(tmp_path / "t.csv")[0]["error"].startswith("ValueError: trial result lacks avg_time")


def test_worker_crash_charges_only_the_crashing_trial(tmp_path):
    tasks = _small_tasks(4)
    bad = tasks[3].seed
    fn = functools.partial(sweep_fakes.crashing_trial, crash_seeds=(bad,))
    with ProcessPoolEngine(2) as engine:
        res = run_sweep(tasks, tmp_path / "t.csv", fn, engine)
        assert engine.restarts >= 2
    assert (res.ok, res.failed) == (7, 1)
    failed = [r for r in _rows(tmp_path / "t.csv") if r["status"] == "failed"]
    assert [int(r["seed"]) for r in failed] == [bad, bad]
    assert all(r["error"].startswith("BrokenProcessPool") for r in failed)


# --------------------------------------------------------------------------
# executors
# --------------------------------------------------------------------------
def test_seeds_and_results_do_not_depend_on_the_worker_count(tmp_path):
    args = ("--trials", "3", "--rows", "2*,4", "--cases", "1,2")
    runs = {}
    for workers in ("0", "1", "2"):
        out = tmp_path / f"w{workers}"
        assert _tables(out, *args, "--workers", workers) == 0
        runs[workers] = _rows(out / "trials.csv")
    keyed = {w: sorted((r["case"], r["row"], r["trial"], r["digest"], r["seed"], *(r[c] for c in METRIC_COLUMNS))
                       for r in rows) for w, rows in runs.items()}
    assert keyed["0"] == keyed["1"] == keyed["2"]
    assert len(keyed["2"]) == 12
    for r in runs["2"]:
        assert int(r["seed"]) == table_seed(0, int(r["case"]), r["row"], int(r["trial"]))
    # A different base seed changes every seed, and more trials keep the first ones.
    out = tmp_path / "s1"
    assert _tables(out, "--trials", "4", "--rows", "2*,4", "--cases", "1,2", "--seed", "1", "--workers", "0") == 0
    seeds1 = {r["seed"] for r in _rows(out / "trials.csv")}
    assert not seeds1 & {r["seed"] for r in runs["0"]}
    assert {r["seed"] for r in runs["0"]} <= {str(table_seed(0, c, r, k)) for c in (1, 2)
                                              for r in ("2*", "4") for k in range(4)}


@pytest.fixture(scope="module")
def dask_cluster():
    distributed = pytest.importorskip("distributed")
    # One worker of two threads, as `dask worker` starts on a 2-core machine: its trials run on
    # threads at once (the compiled loop releases the GIL; swarmsim.loop.batch).
    cluster = distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=True,
                                       host="127.0.0.1", dashboard_address=None)
    try:
        yield cluster
    finally:
        cluster.close()


def test_dask_cluster_gives_the_process_pool_results(tmp_path, dask_cluster):
    args = ("--trials", "3", "--rows", "1,4*,16", "--cases", "1")
    assert _tables(tmp_path / "dask", *args, "--cluster", dask_cluster.scheduler_address) == 0
    assert _tables(tmp_path / "pool", *args, "--workers", "2") == 0
    dask_rows = _metrics_by_trial(tmp_path / "dask" / "trials.csv")
    assert len(dask_rows) == 9
    assert dask_rows == _metrics_by_trial(tmp_path / "pool" / "trials.csv")
    assert (tmp_path / "dask" / "summary.csv").read_bytes() == (tmp_path / "pool" / "summary.csv").read_bytes()


def test_dask_records_failures_like_the_pool(tmp_path, dask_cluster):
    tasks = _small_tasks(2)
    fn = functools.partial(sweep_fakes.failing_trial, fail_seeds=(tasks[0].seed,))
    with DaskEngine(dask_cluster.scheduler_address) as engine:
        assert engine.capacity == 2
        res = run_sweep(tasks, tmp_path / "t.csv", fn, engine)
    assert (res.ok, res.failed, res.attempts) == (3, 1, 5)


def test_real_run_trial_smoke_same_on_pool_and_dask(tmp_path, dask_cluster):
    """The real trial function, tiny runs, out of process (a crash cannot take pytest down)."""
    base = dataclasses.replace(SimConfig(), duration=2.0, n_targets=3)
    tasks = [Task(dataclasses.replace(base, n_swarms=s), derive_seed(0, s, k), {"swarms": s, "trial": k})
             for s in (4, 16) for k in range(2)]
    with ProcessPoolEngine(2, preload=["swarmsim.loop.simulation"]) as engine:
        pool = run_sweep(tasks, tmp_path / "pool.csv", executor=engine)
    with DaskEngine(dask_cluster.scheduler_address) as engine:
        dask = run_sweep(tasks, tmp_path / "dask.csv", executor=engine)
    assert pool.ok == dask.ok == 4, [r["error"] for r in pool.records + dask.records]
    for a, b in zip(pool.records, dask.records):
        for c in METRIC_COLUMNS:
            assert a[c] == pytest.approx(b[c], nan_ok=True, rel=0, abs=0), c
        assert a["sim_steps"] > 0 and a["wall_seconds"] > 0


# --------------------------------------------------------------------------
# CLI errors and interrupts
# --------------------------------------------------------------------------
BAD_CONFIGS = {
    "unknown key": ("bogus = 1\n", "--config: unknown config key 'bogus'"),
    "unknown section key": ("[sensor]\nfoo = 2\n", "--config: unknown config key 'foo'"),
    "row key": ("n_swarms = 4\n", "--config: key 'n_swarms' is set by each row"),
    "row key in a table": ("[search]\npolicy = 'roam'\n", "--config: key 'search.policy'"),
    "bad value": ("timestep = 5.0\n", "--config: timestep must be"),
    "wrong type": ("n_agents = 'many'\n", "--config: n_agents must be an integer"),
    "not TOML": ("timestep = = 1\n", "--config: "),
    "agents not divisible": ("n_agents = 30\n", "--config: n_swarms must be a divisor"),
}


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["--trials", "0"], "--trials: '0' is out of range; allowed: an integer in [1, 100000]"),
        (["--trials", "many"], "--trials: 'many' is not an integer"),
        (["--cases", "3"], "--cases: '3' is not allowed; allowed: comma-separated case numbers from 1,2"),
        (["--cases", "1,3"], "--cases"),
        (["--rows", "5"], "--rows: unknown row '5'; allowed: comma-separated labels from 1,2*,2,4*,4,8*,8,16*,16"),
        (["--rows", "1*"], "--rows: unknown row '1*'"),
        (["--rows", ""], "--rows"),
        (["--seed", "-1"], "--seed"),
        (["--workers", "-2"], "--workers"),
        (["--cluster", "localhost:8786"], "--cluster: 'localhost:8786' is not an address of the form tcp://HOST:PORT"),
        (["--cluster", "tcp://host:99999"], "--cluster"),
        (["--cluster", "tcp://127.0.0.1:1", "--workers", "2"], "--workers: not allowed with --cluster"),
        (["--config", "/nonexistent/x.toml"], "--config: no such file"),
        (["--trial-fn", "nowhere_module:f"], "--trial-fn: cannot use 'nowhere_module:f'"),
        (["--trial-fn", "no-colon"], "--trial-fn"),
        (["--bogus"], "unrecognized arguments: --bogus"),
    ],
)
def test_cli_errors_exit_2_with_one_line_and_no_output(tmp_path, capsys, argv, needle):
    out = tmp_path / "res"
    assert main(["tables", "--out", str(out), "--trial-fn", FAKE, *argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and needle in err and "Traceback" not in err, err
    assert not out.exists()


@pytest.mark.parametrize("name", sorted(BAD_CONFIGS))
def test_cli_config_errors(tmp_path, capsys, name):
    text, needle = BAD_CONFIGS[name]
    cfg = tmp_path / "c.toml"
    cfg.write_text(text)
    out = tmp_path / "res"
    assert main(["tables", "--out", str(out), "--trial-fn", FAKE, "--config", str(cfg)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and needle in err, err
    assert not out.exists()


def test_cli_config_overrides_the_model(tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text("timestep = 0.02\n[sensor]\npsnr_db = 12.0\n")
    out = tmp_path / "res"
    assert _tables(out, "--trials", "1", "--rows", "4", "--cases", "1", "--config", str(cfg), "--workers", "0") == 0
    want = dataclasses.replace(table_tasks(SimConfig(), [1], ["4"], 1)[0].config, timestep=0.02,
                               sensor=dataclasses.replace(SimConfig().sensor, psnr_db=12.0))
    assert _rows(out / "trials.csv")[0]["digest"] == want.digest()
    assert '"psnr_db": 12.0' in (out / "tables.md").read_text()


def test_cli_error_in_a_subprocess_has_no_traceback(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "swarmsim.experiments", "tables", "--cases", "3",
                           "--out", str(tmp_path / "res")], capture_output=True, text=True, timeout=60,
                          cwd=tmp_path)
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "--cases" in proc.stderr
    assert list(tmp_path.iterdir()) == []


def test_ctrl_c_exits_130_keeps_trials_csv_and_resumes(tmp_path):
    out = tmp_path / "res"
    argv = ["tables", "--out", str(out), "--trial-fn", "sweep_fakes:slow_trial", "--trials", "10",
            "--rows", "4*,4", "--cases", "1", "--workers", "2"]
    proc = subprocess.Popen([sys.executable, "-m", "swarmsim.experiments", *argv], cwd=tmp_path, env=ENV,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    trials = out / "trials.csv"
    try:
        wait_for(lambda: trials.exists() and trials.read_text().count("\n") >= 4, timeout=30,
                 what="the sweep wrote no trials", proc=proc)
    except AssertionError:
        proc.kill()
        raise
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 130, err
    assert err.count("\n") == 1 and "interrupted" in err and "rerun the same command" in err, err
    text = trials.read_text()
    assert text.endswith("\n")
    done = _rows(trials)
    assert 3 <= len(done) < 20 and all(r["status"] == "ok" for r in done)
    assert not (out / "summary.csv").exists()
    assert main([*argv, "--quiet"]) == 0
    rows = _rows(trials)
    assert len(rows) == 20 and len({r["seed"] for r in rows}) == 20


def test_a_trial_function_that_always_fails_stops_the_sweep(tmp_path, capsys):
    out = tmp_path / "res"
    args = ("--trials", "4", "--rows", "4*,4,16", "--cases", "1", "--workers", "0")
    assert _tables(out, *args, trial_fn="sweep_fakes:bad_result_trial") == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "the first 10 trial attempts all failed" in err and "--retry-failed" in err
    assert [r["status"] for r in _rows(out / "trials.csv")] == ["failed"] * 10
    assert not (out / "summary.csv").exists()
    assert _tables(out, *args, "--retry-failed") == 0  # fixed: failures get fresh attempts
    summary = _rows(out / "summary.csv")
    assert [(s["ok"], s["failed"]) for s in summary] == [("4", "0")] * 3


def test_out_folder_of_another_experiment_is_refused_untouched(tmp_path, capsys):
    out = tmp_path / "res"
    out.mkdir()
    (out / "trials.csv").write_text("some,other,header\n1,2,3\n")
    assert _tables(out, "--trials", "1") == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--out:" in err and "other columns" in err
    assert (out / "trials.csv").read_text() == "some,other,header\n1,2,3\n"
    assert sorted(p.name for p in out.iterdir()) == ["trials.csv"]


# --------------------------------------------------------------------------
# tables.md on synthetic records: verdicts, marks and the qualitative checks
# --------------------------------------------------------------------------
def _synthetic_records(case: int, values) -> list[dict]:
    """Three ok trials per row of ``case``; ``values(row)`` gives the row's (fleet time, error,
    false %) means, the trials spread symmetrically around them."""
    from swarmsim.sweeps.tables import table_tasks

    recs = []
    for task in table_tasks(SimConfig(), [case], list(ROW_LABELS), 3):
        time_, error, false = values(task.meta)
        k = task.meta["trial"] - 1  # -1, 0, 1
        recs.append({**task.meta, "digest": task.config.digest(), "seed": task.seed, "status": "ok", "error": "",
                     "attempts": 1, "time_per_registration": time_ * (1 + 0.01 * k),
                     "avg_time": 2 * time_, "avg_error": error * (1 + 0.01 * k),
                     "false_register_pct": false + 0.1 * k, "time_last_per_registration": 0.9 * time_,
                     "registered": 10, "true_found": 9, "false_registers": 1, "duplicates": 1 + k,
                     "found_fraction": 0.45, "time_all_found": float("nan"),
                     "wall_band_found_pct": float("nan") if k else 50.0, "interior_found_pct": 80.0,
                     "sim_time": 50.0})
    return recs


def _table_rows(md: str, case: int) -> dict[str, list[str]]:
    part = md.split(f"## Table {case}:")[1].split("\n## ")[0]
    rows = [l for l in part.splitlines() if l.startswith("| ") and not l.startswith("| Swarms")]
    return {cells[0]: cells for cells in ([c.strip() for c in l.strip("|").split("|")] for l in rows)}


def _check_line(md: str, case: int, finding: str) -> str:
    from swarmsim.sweeps.tables import FINDINGS

    return next(l for l in md.splitlines() if l.startswith(f"| {case} | {FINDINGS[finding]} |"))


def test_tables_md_verdicts_marks_and_findings_on_synthetic_records(tmp_path):
    """Ours = the paper's values x 1.2 (error x 1.6 in row 2*, false % x 0.5 everywhere): the
    x1.5 verdicts must read yes for time, no for error in 2* only, and no for every false %;
    the paper's trends are kept, so every finding holds, for ours and for the paper's values."""
    from swarmsim.sweeps.tables import write_table_outputs

    paper = {p["row"]: p for p in paper_rows() if p["case"] == 1}

    def values(meta):
        p = paper[meta["row"]]
        return 1.2 * p["avg_time"], (1.6 if meta["row"] == "2*" else 1.2) * p["avg_error"], 0.5 * p["false_register_pct"]

    write_table_outputs(tmp_path, _synthetic_records(1, values), [1], 3)
    md = (tmp_path / "tables.md").read_text()
    rows = _table_rows(md, 1)
    assert list(rows) == list(ROW_LABELS)
    for label, cells in rows.items():
        agents = int(cells[1])
        assert cells[2] == ("yes" if agents >= 4 else "–"), label
        assert cells[4] == f"{paper[label]['avg_time']:.2f}"  # the paper's Average time ...
        assert cells[3].startswith(f"{1.2 * paper[label]['avg_time']:.2f} ± ")  # ... beside our fleet-wide time
        assert cells[5] == "yes (1.20)", label
        assert cells[6].startswith(f"{2.4 * paper[label]['avg_time']:.2f}")  # per-swarm time
        assert cells[7].startswith(f"{1.08 * paper[label]['avg_time']:.2f}")  # last registration / registrations
        assert cells[10] == ("no (1.60)" if label == "2*" else "yes (1.20)"), label
        assert cells[13] == "no (0.50)", label
        assert cells[14].startswith("1.00 ± ") and cells[15] == "0.45 ± 0.00"  # duplicates, found fraction
        assert cells[16] == "50.0%" and cells[17] == "80.0% ± 0.0%"  # wall band: one trial of three has any
        assert cells[18:] == ["3", "0"]
    assert "Within ×1.5 of the paper: average time 9 of 9 rows, average error 8 of 9 rows, false reg. 0 of 9 rows." in md
    for finding in ("trend", "four_agents", "divide"):
        line = _check_line(md, 1, finding)
        assert line.count("**holds**") == 2, line  # ours and the paper's values
    summary = _rows(tmp_path / "summary.csv")
    for name in ("duplicates", "found_fraction", "time_all_found", "wall_band_found_pct", "interior_found_pct",
                 "time_last_per_registration"):
        assert f"{name}_mean" in summary[0] and f"{name}_n" in summary[0]
    assert next(r for r in summary if r["row"] == "4*")["wall_band_found_pct_n"] == "1"


def test_tables_md_findings_fail_when_the_rows_contradict_them(tmp_path):
    """Time rising as swarms shrink, swarms of 2 the most accurate, roam faster than divide:
    each of the three findings must read "fails" for ours (and still hold for the paper's)."""
    from swarmsim.sweeps.tables import write_table_outputs

    def values(meta):
        a = meta["agents_per_swarm"]
        slower = 1.0 if meta["policy"] == "divide" else 0.9
        return slower * 40.0 / a, 0.1 + 0.001 * a, 5.0 + 0.1 * a

    write_table_outputs(tmp_path, _synthetic_records(1, values), [1], 3)
    md = (tmp_path / "tables.md").read_text()
    for finding in ("trend", "four_agents", "divide"):
        line = _check_line(md, 1, finding)
        assert line.count("**fails**") == 1 and line.count("**holds**") == 1, line
    assert "divide lower in 0 of 4 paired rows" in _check_line(md, 1, "divide")


def test_qualitative_check_rules_at_their_edges():
    from swarmsim.sweeps.tables import qualitative_checks, within_band

    assert within_band(1.5, 1.0) and within_band(1.0, 1.5) and not within_band(1.51, 1.0)
    assert within_band(1.0, 0.0) is None and within_band(float("nan"), 1.0) is None

    def rows(times, errors, falses, policy="roam", agents=(2, 4, 8, 16, 32)):
        return [{"case": 1, "policy": policy, "swarms": 32 // a, "agents_per_swarm": a, "time": t, "error": e,
                 "false": f} for a, t, e, f in zip(agents, times, errors, falses)]

    def verdict(rs, finding):
        return next(c["holds"] for c in qualitative_checks(rs, [1]) if c["finding"] == finding)

    # One adjacent swap in five rows still is a trend (rho 0.9); a reversed one is not.
    assert verdict(rows([1, 2, 4, 3, 5], [5, 4, 3, 2, 1], [0] * 5), "trend") is True
    assert verdict(rows([5, 4, 3, 2, 1], [5, 4, 3, 2, 1], [0] * 5), "trend") is False
    # Swarms of 2: higher error but a false % equal to the largest of the others' -> fails.
    assert verdict(rows([1] * 5, [0.3, 0.2, 0.1, 0.1, 0.1], [9, 9, 1, 1, 1]), "four_agents") is False
    assert verdict(rows([1] * 5, [0.3, 0.2, 0.1, 0.1, 0.1], [10, 9, 1, 1, 1]), "four_agents") is True
    # Divide better in 2 of 4 pairs is not "most".
    pairs = rows([1, 1, 1, 1, 1], [0] * 5, [0] * 5) + rows([0.5, 0.5, 2, 2], [0] * 4, [0] * 4, "divide",
                                                            agents=(2, 4, 8, 16))
    assert verdict(pairs, "divide") is False
    pairs[-1]["time"] = 0.9
    assert verdict(pairs, "divide") is True


def test_a_server_that_speaks_no_dask_is_one_line(tmp_path):
    """Something other than a Dask scheduler answering at --cluster: the half-built client's clean-up
    used to wait 20 s and print a traceback after the one-line error."""
    import socket
    import subprocess
    import sys
    import threading

    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(5)
    stop = threading.Event()

    def answer():
        server.settimeout(0.2)
        while not stop.is_set():
            try:
                conn, _ = server.accept()
            except OSError:
                continue
            conn.sendall(b"HELLO garbage\r\n" * 3)
            conn.close()

    thread = threading.Thread(target=answer, daemon=True)
    thread.start()
    try:
        proc = subprocess.run([sys.executable, "-m", "swarmsim.experiments", "scaling", "--cluster",
                               f"tcp://127.0.0.1:{server.getsockname()[1]}", "--out", str(tmp_path / "sc")],
                              capture_output=True, text=True, timeout=120)
    finally:
        stop.set()
        thread.join()
        server.close()
    assert proc.returncode == 2 and len(proc.stderr.splitlines()) == 1, proc.stderr
    assert "--cluster: cannot connect" in proc.stderr and "Traceback" not in proc.stderr
    assert "Exception ignored" not in proc.stderr  # the half-built client's clean-up, after the line
    assert not (tmp_path / "sc").exists()

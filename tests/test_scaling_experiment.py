"""The scaling experiment, ``python -m swarmsim.experiments scaling`` (Section 6, Figures 7, 10).

Tiny real sweeps (2 grid points, 3 trials, a short cap) check the outputs, resuming and
bad input; the analysis (the Eq. 26 fit, the simulated optimum) is checked on synthetic
numbers.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarmsim.config import SimConfig, apply_preset
from swarmsim.ui.experiments import main
from swarmsim.analysis.scaling import diameter_upper_bound, fit_tau, optimal_diameter
from swarmsim.sweeps.scaling import (
    DEFAULT_WARMUP,
    DETECTION_COLUMNS,
    DETECTION_META,
    calibration_tasks,
    detection_tasks,
    detection_trial,
    fit_below_bound,
    grid_points,
    scaling_base,
    scaling_summary,
    simulated_optimum,
)
from swarmsim.loop.simulation import Simulation
from swarmsim.sweeps import derive_seed, trial_columns

PAPER = apply_preset(SimConfig(), "paper")  # Section 6 runs the paper's algorithm (experiments scaling)

TINY = ["--points", "2", "--trials", "3", "--cap", "15", "--calibration-trials", "1",
        "--calibration-time", "6"]
SUMMARY_KEYS = {"rs", "p", "agents", "arena", "field_area", "cap", "trials_per_point", "D_upper",
                "D_opt_theory", "d_max_at_opt_theory", "tau", "tau_fit_points", "D_opt_sim",
                "D_opt_sim_parabola", "T_min", "totals", "rows", "calibration"}
ROW_KEYS = {"point", "C_r", "l_r", "D", "D_ci95", "D_search", "D_calibration", "D_start", "trials", "ok", "failed", "detected",
            "undetected", "T_mean", "T_ci95", "T_n", "T_capped_mean", "d_max", "below_bound", "in_fit",
            "T_theory"}


def _rows(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _scaling(out: Path, *extra: str) -> int:
    return main(["scaling", "--out", str(out), "--quiet", *TINY, *extra])


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("scaling") / "res"
    assert _scaling(out, "--workers", "0") == 0
    return out


# --------------------------------------------------------------------------
# grid, configs, seeds
# --------------------------------------------------------------------------
def test_grid_spans_the_papers_range():
    diag = grid_points("diagonal")
    assert len(diag) == 11 and diag[0] == (2.0, 0.2) and diag[-1] == (12.0, 0.7)
    assert diag[4] == (6.0, 0.4)
    assert grid_points("diagonal", 2) == [(2.0, 0.2), (12.0, 0.7)]
    full = grid_points("full")
    assert len(full) == 36 and len(set(full)) == 36
    assert {c for c, _ in full} == {2.0, 4.0, 6.0, 8.0, 10.0, 12.0}
    for bad in (("diagonal", 1), ("spiral", None)):
        with pytest.raises(ValueError):
            grid_points(*bad)


def test_tasks_are_section_6_2s_setup():
    base = scaling_base(SimConfig(), rs=3.0, agents=16, consensus=0.25, cap=300.0)
    points = grid_points("diagonal", 3)
    tasks = detection_tasks(base, points, 2, base_seed=5)
    assert len(tasks) == 6 and [t.meta["trial"] for t in tasks] == [0, 0, 0, 1, 1, 1]
    for t in tasks:
        cfg = t.config
        cfg.validate()
        assert (cfg.arena_size, cfg.n_agents, cfg.n_swarms, cfg.n_targets) == (20.0, 16, 1, 1)
        assert (cfg.start.warmup, cfg.duration) == (DEFAULT_WARMUP, DEFAULT_WARMUP + 300.0)  # warm-up, then the cap
        assert (t.meta["cap"], t.meta["warmup"]) == (300.0, DEFAULT_WARMUP)
        assert cfg.search.policy == "roam" and cfg.sensor.rs == 3.0 and cfg.locating.consensus == 0.25
        assert cfg.start.at_centre and cfg.start.stop_at_detection and not cfg.start.targets
        assert (cfg.swarm.C_r, cfg.swarm.l_r, cfg.swarm.C_a, cfg.swarm.l_a) == (t.meta["C_r"], t.meta["l_r"], 1.0, 1.0)
        label = f"{t.meta['C_r']:g}/{t.meta['l_r']:g}"
        assert t.seed == derive_seed(5, "scaling", "detect", label, t.meta["trial"])
    cal = calibration_tasks(base, points, 2, duration=30.0, base_seed=5)
    assert all(t.config.n_targets == 0 and t.config.duration == 30.0 and not t.config.start.stop_at_detection
               and t.config.start.warmup == 0.0 for t in cal)
    assert not {t.seed for t in cal} & {t.seed for t in tasks}


def test_detection_trial_times_the_consensus_switch():
    base = scaling_base(SimConfig(), rs=3.0, agents=16, consensus=0.25, cap=15.0)
    task = detection_tasks(base, [(4.0, 0.3)], 1)[0]
    out = detection_trial(task.config, task.seed)
    plain = Simulation(task.config, task.seed).run()
    assert out["detection_time"] == pytest.approx(plain.detection_time, nan_ok=True)
    assert out["detected"] == int(math.isfinite(plain.detection_time))
    assert out["sim_steps"] == plain.sim_steps
    assert 0.5 < out["diameter_search"] < 5.0 and 0.0 <= out["inside_frac"] <= 1.0


def test_detection_trial_measures_d_over_the_search_after_the_warm_up():
    """A wide swarm (C_r = 12, l_r = 0.7) starts tight and widens: after a 40-unit warm-up its D
    at the start of the search is the D it had at t = 40 in a plain run of the same seed, and the
    search D is far above the tight start's. T and the theory's hit time count from the warm-up's
    end. Catches D averaged over the warm-up too, and a clock started at t = 0."""
    from controllers.swarming import swarm_diameter

    base = scaling_base(PAPER, rs=3.0, agents=16, consensus=0.25, cap=10.0, warmup=40.0)
    task = detection_tasks(base, [(12.0, 0.7)], 1)[0]
    out = detection_trial(task.config, task.seed)
    seen = {}

    def on_step(sim, record):
        seen.setdefault(round(record.time, 6), swarm_diameter(record.positions))

    Simulation(task.config, task.seed).run(on_step=on_step)
    assert out["diameter_start"] == pytest.approx(seen[40.0], rel=1e-12)
    assert out["diameter_start"] > 1.5 * seen[0.0]
    assert out["diameter_search"] > 0.9 * out["diameter_start"]
    assert out["sim_time"] > 40.0
    T = out["detection_time"]
    assert (math.isnan(T) and out["sim_time"] == pytest.approx(50.0)) or 0.0 <= T <= 10.0
    assert math.isnan(out["theory_hit_time"]) or 0.0 <= out["theory_hit_time"] <= 10.0


# --------------------------------------------------------------------------
# outputs, resume, bad input
# --------------------------------------------------------------------------
def test_tiny_sweep_writes_every_output(tiny):
    assert sorted(p.name for p in tiny.iterdir()) == ["diameters.csv", "figure10.png", "figure7.png",
                                                      "summary.json", "trials.csv"]
    trials = _rows(tiny / "trials.csv")
    assert len(trials) == 2 * 3 and all(r["status"] == "ok" for r in trials)
    assert list(trials[0]) == trial_columns(list(DETECTION_META), DETECTION_COLUMNS)
    for r in trials:
        T = float(r["detection_time"])
        assert (r["detected"] == "1") == math.isfinite(T)
        assert not math.isfinite(T) or 0 <= T <= 15.0
    assert len(_rows(tiny / "diameters.csv")) == 2
    for name in ("figure7.png", "figure10.png"):
        assert (tiny / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    s = json.loads((tiny / "summary.json").read_text())
    assert SUMMARY_KEYS <= set(s)
    assert (s["rs"], s["agents"], s["p"], s["field_area"], s["cap"], s["trials_per_point"]) == (3.0, 16, 0.25, (20.0 - 2 * 2.0) ** 2, 15.0, 3)
    assert s["target_margin"] == 2.0  # the default: A_field is the area the target is drawn from
    assert s["D_upper"] == pytest.approx(12.0)
    D_opt, d_opt = optimal_diameter(3.0, 0.25)
    assert s["D_opt_theory"] == pytest.approx(D_opt) and s["d_max_at_opt_theory"] == pytest.approx(d_opt)
    assert s["D_opt_theory"] == pytest.approx(7.93, abs=0.01)
    assert len(s["rows"]) == 2 and all(ROW_KEYS <= set(r) for r in s["rows"])
    small, large = s["rows"]
    assert small["D"] < large["D"] and 0.5 < small["D"] < 3.0  # measured, C_r = 2, l_r = 0.2
    assert sum(r["detected"] + r["undetected"] for r in s["rows"]) == s["totals"]["ok"] == 6
    for r in s["rows"]:
        assert r["in_fit"] == (r["below_bound"] and r["T_mean"] is not None)


def test_rerun_resumes_and_skips_finished_trials(tiny, tmp_path):
    out = tmp_path / "res"
    out.mkdir()
    for name in ("trials.csv", "diameters.csv"):
        (out / name).write_bytes((tiny / name).read_bytes())
    before = {n: (out / n).read_bytes() for n in ("trials.csv", "diameters.csv")}
    assert _scaling(out, "--workers", "0") == 0
    assert {n: (out / n).read_bytes() for n in before} == before  # nothing rerun
    assert json.loads((out / "summary.json").read_text()) == json.loads((tiny / "summary.json").read_text())

    # a torn last line (killed mid-write) is redone; --trials 4 adds one trial per point only
    data = before["trials.csv"]
    (out / "trials.csv").write_bytes(data[: data.rstrip(b"\n").rfind(b"\n") + 1] + b"1,12.0,0.7,16")
    argv = ["scaling", "--out", str(out), "--quiet", *TINY, "--workers", "2"]
    argv[argv.index("--trials") + 1] = "4"
    assert main(argv) == 0
    rows = _rows(out / "trials.csv")
    assert len(rows) == 2 * 4 and len({(r["digest"], r["seed"]) for r in rows}) == 8
    assert [r["seed"] for r in rows[:5]] == [r["seed"] for r in _rows(tiny / "trials.csv")[:5]]
    assert json.loads((out / "summary.json").read_text())["trials_per_point"] == 4


@pytest.mark.parametrize("args, flag", [
    (["--rs", "0"], "--rs"), (["--rs", "nan"], "--rs"), (["--agents", "1"], "--agents"),
    (["--trials", "0"], "--trials"), (["--points", "1"], "--points"), (["--consensus", "150"], "--consensus"),
    (["--cap", "-5"], "--cap"), (["--grid", "spiral"], "--grid"), (["--arena", "0"], "--arena"),
    (["--calibration-time", "0"], "--calibration-time"), (["--workers", "-1"], "--workers"),
    (["--config", "{reserved}"], "--config"), (["--config", "{missing}"], "--config"),
    (["--trial-fn", "nosuch.module:fn"], "--trial-fn"),
])
def test_bad_input_exits_2_with_one_line_and_writes_nothing(tmp_path, capsys, args, flag):
    reserved = tmp_path / "reserved.toml"
    reserved.write_text("[swarm]\nC_r = 3.0\n")
    args = [a.format(reserved=reserved, missing=tmp_path / "missing.toml") for a in args]
    out = tmp_path / "res"
    assert main(["scaling", "--out", str(out), *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and flag in err[0], err
    assert not out.exists()


def test_out_that_is_a_file_or_a_foreign_csv_is_refused(tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("x")
    assert main(["scaling", "--out", str(f), "--quiet", *TINY]) == 2
    out = tmp_path / "res"
    out.mkdir()
    (out / "trials.csv").write_text("some,other,header\n1,2,3\n")
    assert main(["scaling", "--out", str(out), "--quiet", *TINY]) == 2
    assert sorted(p.name for p in out.iterdir()) == ["trials.csv"]  # no diameters.csv started either
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and all("--out" in line for line in err), err


# --------------------------------------------------------------------------
# the fit and the optimum
# --------------------------------------------------------------------------
D_values = st.floats(min_value=0.05, max_value=30.0, allow_nan=False)
T_values = st.floats(min_value=0.1, max_value=1e3, allow_nan=False)


@settings(max_examples=60, deadline=None)
@given(rs=st.sampled_from([1.0, 1.5, 3.0]), p=st.sampled_from([0.1, 0.25, 0.4]),
       points=st.lists(st.tuples(D_values, T_values), min_size=1, max_size=12),
       junk=st.lists(st.tuples(st.floats(min_value=0.0, max_value=1.0), T_values), max_size=4))
def test_figure7_fit_uses_only_points_below_the_bound(rs, p, points, junk):
    bound = diameter_upper_bound(rs, p)
    D = np.array([d for d, _ in points])
    T = np.array([t for _, t in points])
    tau, used = fit_below_bound(D, T, rs, 400.0, p)
    np.testing.assert_array_equal(used, D < bound)
    if used.any():
        assert tau == pytest.approx(fit_tau(D[used], T[used], rs, 400.0, p), rel=1e-12)
    else:
        assert math.isnan(tau)
    # points above the bound (any T), and points without a mean T, do not move the fit
    D2 = np.concatenate([D, bound * (1.0 + np.array([j for j, _ in junk])) + 1e-9, [1.0]])
    T2 = np.concatenate([T, [t for _, t in junk], [math.nan]])
    tau2, used2 = fit_below_bound(D2, T2, rs, 400.0, p)
    assert used2.sum() == used.sum()
    assert (math.isnan(tau) and math.isnan(tau2)) or tau2 == pytest.approx(tau, rel=1e-12)


def _fake_records(points, D_by_point, T_by_point, n=5):
    cal, det = [], []
    for i, (c, l) in enumerate(points):
        cal.append({"point": i, "C_r": c, "l_r": l, "status": "ok", "diameter": D_by_point[i],
                    "diameter_sd": 0.1, "nn_distance": 1.0, "false_alarm": 0})
        for k in range(n):
            T = T_by_point[i] * (0.8 + 0.1 * k)
            det.append({"point": i, "C_r": c, "l_r": l, "status": "ok", "detection_time": T, "detected": 1,
                        "diameter_search": D_by_point[i], "inside_frac": 0.3, "centre_distance": 2.0,
                        "theory_hit_time": T - 1.0})
    return cal, det


def test_summary_fit_ignores_points_above_the_bound():
    points = grid_points("diagonal", 5)
    D = [1.0, 4.0, 8.0, 13.0, 14.0]
    common = dict(rs=3.0, p=0.25, arena=20.0, cap=300.0, agents=16, trials=5, calibration_trials=1,
                  calibration_time=20.0, grid="diagonal")
    a = scaling_summary(*_fake_records(points, D, [30.0, 25.0, 20.0, 50.0, 90.0]), points, **common)
    b = scaling_summary(*_fake_records(points, D, [30.0, 25.0, 20.0, 5.0, 1e4]), points, **common)
    assert a["tau"] == pytest.approx(b["tau"]) and a["tau_fit_points"] == 3
    assert [r["in_fit"] for r in a["rows"]] == [True, True, True, False, False]
    assert a["rows"][3]["T_theory"] is None and a["rows"][3]["d_max"] is None
    assert a["D_opt_sim"] == pytest.approx(8.0) and a["T_min"] == pytest.approx(20.0)
    assert a["tau"] == pytest.approx(fit_tau(D[:3], [r["T_mean"] for r in a["rows"][:3]], 3.0, 400.0))


def test_simulated_optimum_parabola():
    D = np.array([1.0, 3.0, 5.0, 7.0, 9.0])
    T = 2.0 * (D - 5.6) ** 2 + 10.0
    opt = simulated_optimum(D[::-1], T[::-1])  # any order
    assert opt["D_opt_sim"] == 5.0 and opt["D_opt_sim_parabola"] == pytest.approx(5.6)
    assert simulated_optimum([1.0, 2.0], [1.0, 2.0])["D_opt_sim_parabola"] is None  # minimum at an end
    assert simulated_optimum([1.0, 2.0], [math.nan, math.nan])["D_opt_sim"] is None

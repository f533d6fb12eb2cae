"""The paper preset's calibration (``python -m swarmsim.sweeps.calibration``): its grid, its
refusal of bad flags, a whole (tiny) run, and the preset's values being what it prints."""

from __future__ import annotations

import csv
import json
import math
import subprocess
import sys

import pytest

from swarmsim.presets import PAPER_CALIBRATED
from swarmsim.sweeps import calibration


def test_the_presets_values_are_the_calibrations_candidate():
    chosen = {"U_llr": 10.0, "L_llr": 8.0, "Q_factor": 1.0, "window": 12, "tolerance": 0.015, "warm_start": False}
    values = calibration.candidate_overrides(chosen)
    assert values["filters"]["U_bar"] == pytest.approx(PAPER_CALIBRATED["filters"]["U_bar"], rel=1e-12)
    assert values["filters"]["L_bar"] == pytest.approx(PAPER_CALIBRATED["filters"]["L_bar"], rel=1e-12)
    assert values["filters"]["Q"] == pytest.approx(PAPER_CALIBRATED["filters"]["Q"], rel=1e-12)
    assert {k: values["locating"][k] for k in ("window", "tolerance", "warm_start")} == PAPER_CALIBRATED["locating"]
    assert chosen in calibration.candidates()


def test_windows_and_tolerances_replace_the_rules_part_of_the_grid():
    grid = dict(calibration.GRID, window=(3, 4), tolerance=(0.05,))
    cands = calibration.candidates(grid)
    others = (len(calibration.GRID["U_llr"]) * len(calibration.GRID["L_llr"]) * len(calibration.GRID["Q_factor"])
              * len(calibration.GRID["warm_start"]))
    assert len(cands) == 2 * others
    assert {(c["window"], c["tolerance"]) for c in cands} == {(3, 0.05), (4, 0.05)}
    assert calibration.parse_values("3, 4,3", "locating.window") == (3, 4)
    assert calibration.parse_values("0.05,1e-2", "locating.tolerance") == (0.05, 0.01)


def test_threshold_flags_replace_the_thresholds_part_of_the_grid(tmp_path, monkeypatch):
    assert calibration.parse_values("12, 14,12", calibration.THRESHOLD_UNITS) == (12.0, 14.0)
    seen = {}

    def fake_run_sweep(tasks, *args, **kwargs):  # the grid's tasks, then stop before any trial runs
        seen["U_bar"] = sorted({t.config.filters.U_bar for t in tasks})
        seen["L_bar"] = sorted({t.config.filters.L_bar for t in tasks})
        raise SystemExit(0)

    monkeypatch.setattr(calibration, "run_sweep", fake_run_sweep)
    with pytest.raises(SystemExit):
        calibration.main(["--entry-thresholds", "12,14", "--exit-thresholds", "9", "--windows", "12",
                          "--tolerances", "0.015", "--workers", "1", "--out", str(tmp_path / "cal"), "--quiet"])
    assert seen["U_bar"] == pytest.approx([12 * calibration.LLR, 14 * calibration.LLR])
    assert seen["L_bar"] == pytest.approx([-9 * calibration.LLR])


@pytest.mark.parametrize("flags, name", [
    (["--windows", "0"], "--windows"), (["--windows", "3.5"], "--windows"), (["--windows", "4,"], "--windows"),
    (["--tolerances", "0"], "--tolerances"), (["--tolerances", "nan"], "--tolerances"),
    (["--tolerances", "x"], "--tolerances"), (["--workers", "0"], "--workers"), (["--trials", "0"], "--trials"),
    (["--entry-thresholds", "0"], "--entry-thresholds"), (["--exit-thresholds", "4,x"], "--exit-thresholds"),
    (["--exit-thresholds", "-3"], "--exit-thresholds"), (["--seed", "-1"], "--seed")])
def test_bad_flags_are_refused_in_one_line_before_any_work(tmp_path, capsys, flags, name):
    out = tmp_path / "cal"
    with pytest.raises(SystemExit) as exit_:
        calibration.main([*flags, "--out", str(out)])
    assert exit_.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1  # no usage block
    assert name in err[-1] and ("allowed" in err[-1] or "must be" in err[-1])
    assert not out.exists()


def test_a_bad_flag_from_the_command_line_exits_2_without_a_traceback(tmp_path):
    out = tmp_path / "cal"
    proc = subprocess.run([sys.executable, "-m", "swarmsim.sweeps.calibration", "--tolerances", "0,x", "--out", str(out)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert proc.stderr.strip().splitlines()[-1].endswith("allowed: a comma-separated list of numbers in (0, 10000]")
    assert not out.exists()


def test_a_tiny_calibration_writes_its_choice(tmp_path, capsys):
    out = tmp_path / "cal"
    assert calibration.main(["--trials", "1", "--top", "2", "--confirm", "1", "--windows", "12",
                             "--tolerances", "0.015", "--workers", "1", "--out", str(out), "--quiet"]) == 0
    result = json.loads((out / "calibration.json").read_text())
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1]) == result
    assert (result["chosen"]["window"], result["chosen"]["tolerance"]) == (12, 0.015)
    assert result["preset_values"] == json.loads(json.dumps(calibration.candidate_overrides(result["chosen"])))
    rows = list(csv.DictReader((out / "calibration.csv").open()))
    assert [r["stage"] for r in rows].count("grid") == len(calibration.candidates(dict(
        calibration.GRID, window=(12,), tolerance=(0.015,))))
    confirmed = [r for r in rows if r["stage"] == "confirm"]
    assert len(confirmed) == 2
    # the choice is the confirmed candidate of least loss, on all three metrics together
    best = min(confirmed, key=lambda r: float(r["loss"]))
    assert best["candidate"] == calibration._label(result["chosen"])
    paper = result["paper_row"]
    loss = sum(math.log(max(float(best[m]), 1e-3) / paper[m]) ** 2 for m in calibration.METRICS)
    assert float(best["loss"]) == pytest.approx(loss)


def test_a_config_file_is_the_reading_every_candidate_starts_from(tmp_path, monkeypatch):
    config = tmp_path / "reading.toml"
    config.write_text('preset = "paper"\n[locating]\nfresh_data = true\nlost_timeout = 2.0\n')
    seen = {}

    def fake_run_sweep(tasks, *args, **kwargs):
        seen["fresh"] = {t.config.locating.fresh_data for t in tasks}
        seen["lost"] = {t.config.locating.lost_timeout for t in tasks}
        seen["windows"] = sorted({t.config.locating.window for t in tasks})
        seen["duplicate"] = {t.config.locating.duplicate_radius for t in tasks}
        raise SystemExit(0)

    monkeypatch.setattr(calibration, "run_sweep", fake_run_sweep)
    with pytest.raises(SystemExit):
        calibration.main(["--config", str(config), "--windows", "6,12", "--tolerances", "0.015", "--workers", "1",
                          "--out", str(tmp_path / "cal"), "--quiet"])
    # the file's values, the grid's over them, the paper's rules kept where the file is silent
    assert seen == {"fresh": {True}, "lost": {2.0}, "windows": [6, 12], "duplicate": {0.0}}
    values = calibration.candidate_overrides(calibration.candidates()[0], {"locating": {"fresh_data": True}})
    assert values["locating"]["fresh_data"] is True and values["locating"]["min_agents"] == 1


@pytest.mark.parametrize("text, words", [
    ('preset = "swarmsim"\n', 'preset \'swarmsim\'; allowed: "paper"'),
    ("[locating]\nwindow = 8\n", "'locating.window' is set by each candidate"),
    ("[filters]\nU_bar = 2.0\n", "'filters.U_bar' is set by each candidate"),
    ("n_swarms = 2\n", "'n_swarms' is set by each candidate"),
    ("[locating]\nfresh = true\n", "--config:"),
    ("[locating]\nfresh_data = 3\n", "--config:"),
    ("[locating\n", "is not valid TOML"),
])
def test_a_bad_config_file_is_refused_in_one_line_before_any_work(tmp_path, capsys, text, words):
    config, out = tmp_path / "reading.toml", tmp_path / "cal"
    config.write_text(text)
    with pytest.raises(SystemExit) as exit_:
        calibration.main(["--config", str(config), "--out", str(out)])
    assert exit_.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and words in err[0] and "--config" in err[0], err
    assert not out.exists()
    with pytest.raises(SystemExit) as exit_:
        calibration.main(["--config", str(tmp_path / "absent.toml"), "--out", str(out)])
    assert exit_.value.code == 2 and "no such file" in capsys.readouterr().err and not out.exists()

"""Bad input to the sweep commands (``python -m swarmsim.experiments tables|scaling`` and
``python -m swarmsim.sweeps.calibration``), refused in one stderr line with exit status 2 before
any work, and the calibration's Ctrl-C and SIGTERM answered like the tables command's.

Each case was a defect: counts with no upper bound (a task list that grew memory until the
process was killed), output names that were folders (a traceback after the whole sweep), an
--out the calibration could not use (a traceback), and a value of a scaling flag reported as
--config's. The counts are refused with a bad --trial-fn or --out behind them, so that a
regression fails on the message instead of running a sweep.
"""

from __future__ import annotations

import csv
import os
import signal
import stat
import subprocess
import sys
from pathlib import Path

import pytest

TESTS_DIR = Path(__file__).resolve().parent
if str(TESTS_DIR) not in sys.path:
    sys.path.insert(0, str(TESTS_DIR))
from cli_checks import ENV, one_line, tree, wait_for  # noqa: E402
from swarmsim.sweeps import atomic_write_text, calibration  # noqa: E402
from swarmsim.ui.experiments import main  # noqa: E402

FAKE = ["--workers", "0", "--trial-fn", "sweep_fakes:fake_trial", "--quiet"]
TABLES = ["tables", "--trials", "1", "--rows", "4", "--cases", "1"]
SCALING = ["scaling", "--points", "2", "--trials", "1", "--cap", "5", "--calibration-trials", "1",
           "--calibration-time", "4"]


# -- counts: an upper bound, refused before the task list is built -------------------------------
@pytest.mark.parametrize("argv, needles", [
    (["tables", "--trials", "100001"], ["--trials: '100001' is out of range", "[1, 100000]"]),
    (["tables", "--trials", "99999999999"], ["--trials", "[1, 100000]"]),
    (["scaling", "--points", "2", "--trials", "100001"], ["--trials", "[1, 100000]"]),
    (["scaling", "--points", "2", "--calibration-trials", "100001"], ["--calibration-trials", "[1, 100000]"]),
    (["scaling", "--points", "101"], ["--points", "[2, 100]"]),
    (["scaling", "--points", "99999999"], ["--points", "[2, 100]"]),
    (["tables", "--workers", "1025"], ["--workers", "[0, 1024]"]),
    (["scaling", "--grid", "full", "--points", "100"], ["--points/--trials/--calibration-trials",
                                                        "100 x 100 = 10000 grid points", "at most 2000000"]),
    (["scaling", "--trials", "100000", "--points", "21"], ["--points/--trials/--calibration-trials",
                                                           "at most 2000000"]),
])
def test_counts_have_an_upper_bound(tmp_path, capsys, argv, needles):
    out = tmp_path / "res"
    workers = [] if "--workers" in argv else ["--workers", "0"]
    assert main([*argv, "--out", str(out), *workers, "--trial-fn", "no_such_module:fn"]) == 2
    one_line(capsys.readouterr().err, *needles)
    assert not out.exists()


@pytest.mark.parametrize("flags, needles", [
    (["--trials", "100001"], ["--trials", "[1, 100000]"]),
    (["--confirm", "100001"], ["--confirm", "[1, 100000]"]),
    (["--workers", "1025"], ["--workers", "[1, 1024]"]),
    (["--trials", "100000"], ["--trials", "720 candidates x 100000 trials", "at most 2000000"]),
    (["--top", "720", "--confirm", "100000"], ["--top/--confirm", "at most 2000000"]),
    (["--windows", ",".join(map(str, range(3, 203)))], ["--windows", "= 28800 candidates", "at most 10000"]),
])
def test_calibration_counts_have_an_upper_bound(tmp_path, capsys, flags, needles):
    afile = tmp_path / "afile"  # an --out it cannot use: a regression stops there, not in a sweep
    afile.write_text("x")
    with pytest.raises(SystemExit) as exit_:
        calibration.main([*flags, "--out", str(afile)])
    assert exit_.value.code == 2
    one_line(capsys.readouterr().err, *needles)
    assert tree(tmp_path) == ["afile"]


# -- output files that already exist as folders (or a trials.csv that is not a file) -------------
@pytest.mark.parametrize("name", ["trials.csv", "summary.csv", "tables.md", "figure4.png"])
def test_tables_refuses_an_output_that_is_a_folder_before_the_sweep(tmp_path, capsys, name):
    out = tmp_path / "o"
    (out / name).mkdir(parents=True)
    assert main([*TABLES, "--out", str(out), *FAKE]) == 2
    one_line(capsys.readouterr().err, "--out:", f"{name}' is a folder", "allowed")
    assert tree(out) == [name]  # no trials.csv: refused before the sweep


def test_tables_refuses_a_trials_csv_that_is_not_a_regular_file(tmp_path, capsys):
    out = tmp_path / "o"
    out.mkdir()
    (out / "trials.csv").symlink_to(os.devnull)
    assert main([*TABLES, "--out", str(out), *FAKE]) == 2
    one_line(capsys.readouterr().err, "--out:", "trials.csv' exists and is not a regular file")
    assert tree(out) == ["trials.csv"]


@pytest.mark.parametrize("name", ["diameters.csv", "summary.json", "figure10.png"])
def test_scaling_refuses_an_output_that_is_a_folder_before_the_sweeps(tmp_path, capsys, name):
    out = tmp_path / "o"
    (out / name).mkdir(parents=True)
    assert main([*SCALING, "--out", str(out), *FAKE]) == 2
    one_line(capsys.readouterr().err, "--out:", f"{name}' is a folder")
    assert tree(out) == [name]


def test_a_scaling_flag_off_its_config_range_is_named_not_config(tmp_path, capsys):
    out = tmp_path / "res"
    assert main(["scaling", "--target-margin", "100", "--out", str(out), *FAKE]) == 2
    line = one_line(capsys.readouterr().err, "--target-margin/--arena: sensor.target_margin must be")
    assert "--config" not in line
    assert not out.exists()


def test_a_rule_between_two_flags_names_both(tmp_path, capsys):
    """--arena 1 alone was reported as --target-margin's fault (its default, 2, no longer fits)."""
    out = tmp_path / "res"
    assert main(["scaling", "--arena", "1", "--out", str(out), *FAKE]) == 2
    one_line(capsys.readouterr().err, "--target-margin/--arena:", "arena_size/2 = 0.5")
    assert not out.exists()


# -- the calibration's --out, Ctrl-C and SIGTERM -------------------------------------------------
@pytest.mark.parametrize("kind", ["file", "proc", "folder-in-place"])
def test_calibration_refuses_an_unusable_out_in_one_line(tmp_path, capsys, kind):
    if kind == "file":
        out = tmp_path / "afile"
        out.write_text("x")
    elif kind == "proc":
        out = Path("/proc/swarmsim-no-such-folder")
    else:
        out = tmp_path / "cal"
        (out / "calibration.json").mkdir(parents=True)
    before = tree(tmp_path)
    with pytest.raises(SystemExit) as exit_:
        calibration.main(["--trials", "1", "--windows", "12", "--tolerances", "0.015", "--workers", "1",
                          "--out", str(out), "--quiet"])
    assert exit_.value.code == 2
    one_line(capsys.readouterr().err, "--out", "allowed")
    assert tree(tmp_path) == before


@pytest.mark.parametrize("sig, status, what", [(signal.SIGINT, 130, "interrupted (Ctrl-C)"),
                                               (signal.SIGTERM, 143, "terminated (SIGTERM)")],
                         ids=["ctrl-c", "sigterm"])
def test_calibration_interrupted_keeps_its_trials_in_one_line(tmp_path, sig, status, what):
    args = ["--trials", "20", "--windows", "12", "--tolerances", "0.015", "--workers", "1", "--out", "cal",
            "--quiet"]
    proc = subprocess.Popen([sys.executable, "-m", "swarmsim.sweeps.calibration", *args], cwd=tmp_path, env=ENV,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    trials = tmp_path / "cal" / "trials.csv"
    try:
        wait_for(lambda: trials.exists() and trials.read_text().count("\n") >= 3, timeout=120,
                 what="the sweep did not start", proc=proc)
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == status, err
    one_line(err, f"python -m swarmsim.sweeps.calibration: {what}", "trials recorded in cal/trials.csv",
              "rerun the same command to resume")
    assert out == ""
    rows = list(csv.DictReader(trials.open()))
    assert len(rows) >= 2 and all(r["status"] == "ok" for r in rows)
    assert sorted(p.name for p in (tmp_path / "cal").iterdir()) == ["trials.csv"]


# -- the atomic writes: a FIFO or a device is written through, never renamed over ----------------
def test_an_atomic_write_to_a_fifo_goes_through_it(tmp_path):
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    reader = os.open(fifo, os.O_RDONLY | os.O_NONBLOCK)
    try:
        atomic_write_text(fifo, "hello\n")
        assert os.read(reader, 100) == b"hello\n"
    finally:
        os.close(reader)
    assert stat.S_ISFIFO(os.stat(fifo).st_mode)
    assert tree(tmp_path) == ["pipe"]  # no temporary file left beside it


def test_an_atomic_write_to_a_folder_is_refused_and_leaves_it(tmp_path):
    folder = tmp_path / "summary.csv"
    folder.mkdir()
    with pytest.raises(IsADirectoryError):
        atomic_write_text(folder, "x")
    assert tree(tmp_path) == ["summary.csv"]

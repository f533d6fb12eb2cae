"""Outputs that cannot be written once the work has started: one line, exit 1, nothing lost.

Found by a QA pass (a full disk, simulated on a small tmpfs): a trials.csv append, a figure
or a recording that ran out of space ended in a traceback of 28-62 lines. Here /dev/full
stands in for the full disk (every write to it fails with ENOSPC), and a run killed with
SIGKILL leaves temporaries that the next write of the same output removes.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from cli_checks import ENV, one_line, tree
from swarmsim.sweeps.files import atomic_write_text, remove_stale_temporaries

FULL = Path("/dev/full")
needs_dev_full = pytest.mark.skipif(not FULL.exists(), reason="no /dev/full here")


@needs_dev_full
def test_a_sweep_output_on_a_full_disk_is_one_line_and_keeps_the_trials(tmp_path):
    out = tmp_path / "res"
    out.mkdir()
    (out / "summary.csv").symlink_to(FULL)  # written in place, as a device is: ENOSPC
    args = ["tables", "--trials", "2", "--rows", "4", "--cases", "1", "--workers", "0", "--trial-fn",
            "sweep_fakes:fake_trial", "--out", str(out), "--quiet"]
    proc = subprocess.run([sys.executable, "-m", "swarmsim.experiments", *args], cwd=tmp_path, env=ENV,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1
    one_line(proc, f"cannot write {out / 'summary.csv'} (No space left on device)", "every trial recorded before is kept",
             "rerun the same command to resume")
    assert (out / "trials.csv").read_text().count("\n") == 3  # the header and both trials


@needs_dev_full
def test_a_recording_on_a_full_disk_is_one_line(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "swarmsim.run", "--duration", "1", "--rrd", str(FULL), "--quiet"],
                          cwd=tmp_path, env=ENV, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 1
    one_line(proc, "cannot write /dev/full (No space left on device); nothing was kept")
    assert tree(tmp_path) == []


def test_a_killed_writers_temporaries_go_with_the_next_write(tmp_path):
    gone = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    dead = int(gone.stdout)
    stale = tmp_path / f".summary.csv.{dead}.abc123.tmp"
    live = tmp_path / f".summary.csv.{os.getppid()}.def456.tmp"  # a writer still running keeps its own
    other = tmp_path / f".tables.md.{dead}.ghi789.tmp"             # another output's: left to that output
    for path in (stale, live, other):
        path.write_text("partial")
    atomic_write_text(tmp_path / "summary.csv", "done\n")
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([live.name, other.name, "summary.csv"])
    recording = tmp_path / f".run.partial{dead}.rrd"
    recording.write_text("partial")
    remove_stale_temporaries(tmp_path, ".run.partial", ".rrd")
    assert not recording.exists()


@needs_dev_full
@pytest.mark.parametrize("command", [["swarmsim.run", "--list-vehicles"], ["swarmsim.run", "--help"],
                                     ["swarmsim.config"], ["swarmsim.run", "--duration", "1", "--no-rrd", "--quiet"]],
                         ids=["list-vehicles", "help", "config", "run"])
def test_standard_output_on_a_full_disk_is_one_line(tmp_path, command):
    """A traceback of 15 lines (and, for --help, exit 0 with the output lost) before (re-check of QA pass 2)."""
    with open(FULL, "w") as full:
        proc = subprocess.run([sys.executable, "-m", *command], cwd=tmp_path, env=ENV, stdout=full,
                              stderr=subprocess.PIPE, text=True, timeout=300)
    assert proc.returncode == 1
    one_line(proc, "cannot write to standard output (No space left on device)")

"""Commands in odd surroundings, and inputs a third QA pass found (each a traceback, a hang, a
megabyte-long line or a silent mistake before).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from cli_checks import ENV, one_line, tree

RUN = [sys.executable, "-m", "swarmsim.run"]


def test_a_run_with_stderr_or_stdout_closed_ends_0_with_its_outputs(tmp_path):
    """sys.stderr was None (2>&-): the progress bar's isatty() failed, exit 1 and nothing written."""
    for closed, name in ((2, "a"), (1, "b")):
        proc = subprocess.run([*RUN, "--duration", "1", "--summary", f"{name}.json", "--rrd", f"{name}.rrd"],
                              cwd=tmp_path, env=ENV, timeout=300, pass_fds=(), close_fds=True,
                              preexec_fn=lambda fd=closed: os.close(fd))
        assert proc.returncode == 0
        assert json.loads((tmp_path / f"{name}.json").read_text())["status"] == "ok" and (tmp_path / f"{name}.rrd").exists()


def test_numba_falls_back_to_a_cache_it_can_write(tmp_path):
    """A cache folder it cannot write (a read-only checkout, /proc here) ended in numba's traceback."""
    code = "import controllers, numba; print(numba.config.CACHE_DIR)"
    proc = subprocess.run([sys.executable, "-c", code], env={**ENV, "NUMBA_CACHE_DIR": "/proc/no-cache-here"},
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    cache = Path(proc.stdout.strip())
    assert not str(cache).startswith("/proc") and cache.name == __import__("controllers").kernel_sources_digest()


def test_a_vehicle_name_too_long_for_the_file_system_is_one_line(tmp_path):
    proc = subprocess.run([*RUN, "--vehicle", "a" * 300 + ".xml"], cwd=tmp_path, env=ENV, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 2
    line = one_line(proc, "argument --vehicle", "(304 characters) cannot be used", "allowed")
    assert len(line) < 400 and tree(tmp_path) == []


def test_a_million_targets_out_of_the_arena_are_named_in_a_short_line(tmp_path):
    points = ", ".join("[1.0, 1.0]" for _ in range(20_000)) + ", [99.0, 1.0]"
    (tmp_path / "c.toml").write_text(f"[start]\ntargets = [{points}]\n")
    proc = subprocess.run([*RUN, "--config", "c.toml", "--no-rrd"], cwd=tmp_path, env=ENV, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 2
    line = one_line(proc, "start.targets")
    assert len(line) < 600, len(line)  # it was the whole list, 228 KB for 10,001 points


def test_a_config_that_is_a_fifo_is_refused_not_waited_on(tmp_path):
    os.mkfifo(tmp_path / "c.toml")
    proc = subprocess.run([*RUN, "--config", "c.toml", "--no-rrd"], cwd=tmp_path, env=ENV, capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 2
    one_line(proc, "is a FIFO (a pipe); allowed: a TOML file")


def test_a_field_smaller_than_the_detection_disc_is_refused():
    proc = subprocess.run([sys.executable, "-m", "swarmsim.scaling", "--rs", "3", "--field-area", "1"], env=ENV,
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and proc.stdout == ""
    one_line(proc, "argument --field-area", "not larger than the detection disc")


@pytest.mark.parametrize("table, refused", [('vehicle = "nosuch"', True), ('profile = "amlt-gen1"', False)])
def test_a_testbed_table_chooses_its_vehicle_as_the_flag_does(tmp_path, table, refused):
    """[testbed] vehicle = "nosuch" ran the point mass (exit 0); profile = "amlt-gen1" too."""
    (tmp_path / "c.toml").write_text(f"[testbed]\n{table}\n")
    proc = subprocess.run([*RUN, "--config", "c.toml", "--duration", "1", "--no-rrd", "--summary", "s.json",
                           "--quiet"], cwd=tmp_path, env=ENV, capture_output=True, text=True, timeout=300)
    if refused:
        assert proc.returncode == 2
        one_line(proc, "testbed.vehicle", "unknown vehicle 'nosuch'")
    else:
        assert proc.returncode == 0, proc.stderr
        assert json.loads((tmp_path / "s.json").read_text())["config"]["vehicle"] == "microcar_gen1"

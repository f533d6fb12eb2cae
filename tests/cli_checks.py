"""What the command-line tests check of every failure: one stderr line, nothing left behind.

Shared by the tests that run a command as a user does (a subprocess in its own empty folder,
or ``main([...])``) and then look at its stderr and at the folder it ran in.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

TESTS_DIR = Path(__file__).resolve().parent
REPO = TESTS_DIR.parent
#: A child's environment: this folder (the fake trial functions) and the repository importable.
ENV = {**os.environ,
       "PYTHONPATH": os.pathsep.join([str(TESTS_DIR), str(REPO), os.environ.get("PYTHONPATH", "")])}


def cli(module: str, args: list[str], cwd: Path, timeout: float = 120) -> subprocess.CompletedProcess:
    """``python -m module args`` in ``cwd``, its output captured as text."""
    return subprocess.run([sys.executable, "-m", module, *args], cwd=cwd, capture_output=True, text=True,
                          timeout=timeout, env=ENV)


def tree(folder: Path) -> list[str]:
    """Every path under ``folder``, relative and sorted (empty: nothing was left there)."""
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


def one_line(proc_or_err: subprocess.CompletedProcess | str, *needles: str) -> str:
    """The one line of stderr (a process's, or the text itself), holding every needle.

    Fails on a second line, a traceback or a warning, which the rules for bad input forbid.
    """
    err = proc_or_err if isinstance(proc_or_err, str) else proc_or_err.stderr
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err and "Warning" not in err, err
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])
    return lines[0]


def wait_for(predicate: Callable[[], bool], timeout: float = 60.0, what: str = "the command did not start in time",
             proc: subprocess.Popen | None = None) -> None:
    """Poll ``predicate`` every 50 ms; fail after ``timeout`` s, or at once if ``proc`` has ended."""
    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline, what
        assert proc is None or proc.poll() is None, f"{what}: it ended with status {proc.returncode}"
        time.sleep(0.05)

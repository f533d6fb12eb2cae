"""Long work shows a progress bar on a terminal and writes nothing to a log or a pipe: the sweeps'
bar and the benchmarks' (their rounds, worlds, trials or parts) are ``sweeps.runner.progress_bar``."""

from __future__ import annotations

import io
import sys
from pathlib import Path

from swarmsim.sweeps import progress_bar

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"
#: Scripts that finish in about a second or hand their work to a command with its own bar.
NO_BAR_OF_THEIR_OWN = {"compare_tables": "reads two CSV files", "sweep_time": "the tables sweep's own bar"}


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_the_bar_counts_on_a_terminal(monkeypatch):
    screen = _Terminal()
    monkeypatch.setattr(sys, "stderr", screen)
    with progress_bar(3, "worlds", unit="run") as bar:
        for _ in range(3):
            bar.update()
    assert "worlds" in screen.getvalue() and "3/3" in screen.getvalue()


def test_the_bar_is_silent_when_stderr_is_not_a_terminal(capsys):
    with progress_bar(3, "worlds") as bar:
        bar.update(3)
    assert capsys.readouterr().err == ""


def test_every_benchmark_that_runs_long_shows_a_bar():
    for script in sorted(BENCHMARKS.glob("*.py")):
        text = script.read_text()
        if "def main(" not in text or script.stem in NO_BAR_OF_THEIR_OWN:
            continue
        assert "progress_bar(" in text or "run_sweep(" in text, f"{script.name} shows no progress"
    sweep_time = (BENCHMARKS / "sweep_time.py").read_text()
    assert '"--quiet"' not in sweep_time  # the child sweep's bar is not turned off

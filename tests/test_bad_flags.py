"""Every command line refuses a bad flag in one stderr line that names it, exit 2, before any work:
the benchmarks that README's figures come from, the calibration, the screenshot and
``python -m swarmsim.config`` (the run and experiments CLIs have their own tests, test_cli*.py).

Each benchmark's ``main`` is called in this process, as ``python benchmarks/NAME.py FLAGS`` calls
it, from an empty working folder: nothing may be written there, since the refusal comes first.
"""

from __future__ import annotations

import argparse
import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

from swarmsim.schema import OneLineParser, count_arg

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"
if str(BENCHMARKS) not in sys.path:
    sys.path.append(str(BENCHMARKS))  # they import each other from beside them, as scripts do


def _benchmark(name: str):
    spec = importlib.util.spec_from_file_location(f"benchmark_{name}", BENCHMARKS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _scripts() -> list[str]:
    return sorted(p.stem for p in BENCHMARKS.glob("*.py") if "def main(" in p.read_text())


#: (script, flags, what the one line must name); each was a traceback or a run before.
BAD_VALUES = [
    ("ablation", ["--trials", "0"], "--trials"), ("ablation", ["--seed", "-1"], "--seed"),
    ("ablation", ["--workers", "0"], "--workers"),
    ("batch_eval", ["--seed", "-1"], "--seed"), ("batch_eval", ["--nthread", "0"], "--nthread"),
    ("batch_eval", ["--duration", "nan"], "--duration"),
    ("loop_breakdown", ["--timestep", "5"], "timestep"), ("loop_breakdown", ["--vehicle", "nope"], "vehicle"),
    ("step_cost", ["--seed", "-1"], "--seed"), ("step_cost", ["--control-interval", "0"], "control_interval"),
    ("step_cost", ["--sensor-dropout", "1.5"], "--sensor-dropout"), ("step_cost", ["--vehicle", "nope"], "vehicle"),
    ("step_cost", ["--fail-agents", "9@1"], "fail_agents"),
    ("sweep_time", ["--trials", "0"], "--trials"), ("sweep_time", ["--workers", "0"], "--workers"),
    ("timestep_eval", ["--duration", "-1"], "--duration"),
    # an output that cannot be written, found before the run, not in a traceback after it
    ("timestep_eval", ["--seeds", "1", "--duration", "1", "--out", "/proc/x.json"], "--out"),
    ("sweep_time", ["--trials", "1", "--out", "/proc/x"], "--out"),
    ("ablation", ["--trials", "100001"], "--trials"), ("ablation", ["--workers", "1025"], "--workers"),
    ("ablation", ["--trials", "1", "--out", "/proc/x"], "--out"),
    # a count whose job list would not fit in memory (the bad --duration after it stops a regression)
    ("timestep_eval", ["--seeds", "10000000000", "--duration", "-1"], "--seeds"),
]


def _refused(call, capsys) -> str:
    with pytest.raises(SystemExit) as exit_:
        call()
    assert exit_.value.code == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1, captured.err
    assert "Traceback" not in captured.err and not captured.out
    return lines[0]


@pytest.mark.parametrize("name", _scripts())
def test_every_benchmark_refuses_an_unknown_flag_in_one_line(name, tmp_path, monkeypatch, capsys):
    module = _benchmark(name)
    monkeypatch.chdir(tmp_path)
    line = _refused(lambda: module.main(["--no-such-flag"]), capsys)
    assert "--no-such-flag" in line or "arguments are required" in line  # compare_tables' two folders come first
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("name, flags, named", BAD_VALUES)
def test_a_bad_value_is_refused_in_one_line_before_any_work(name, flags, named, tmp_path, monkeypatch, capsys):
    module = _benchmark(name)
    monkeypatch.chdir(tmp_path)
    line = _refused(lambda: module.main(flags), capsys)
    assert named in line and ("allowed" in line or "must be" in line), line
    assert list(tmp_path.iterdir()) == []


def test_the_one_line_parser_folds_a_message_and_exits_2(capsys):
    p = OneLineParser(prog="prog")
    p.add_argument("--n", type=count_arg(2, 5))
    line = _refused(lambda: p.parse_args(["--n", "9"]), capsys)
    assert line == "prog: error: argument --n: '9' is out of range; allowed: an integer in [2, 5]"
    line = _refused(lambda: p.error("two\n   lines"), capsys)
    assert line == "prog: error: two lines"
    # the planted defect: plain argparse prints its usage block as well
    plain = argparse.ArgumentParser(prog="prog")
    with pytest.raises(SystemExit):
        plain.parse_args(["--n"])
    assert len(capsys.readouterr().err.strip().splitlines()) > 1


@pytest.mark.parametrize("flags, named", [
    (["--time", "nan"], "--time"), (["--time", "60"], "--time"), (["--seed", "-2"], "--seed"),
    (["--window-size", "10x10"], "--window-size"), (["--window-size", "wide"], "--window-size")])
def test_the_screenshot_refuses_bad_flags_before_starting_a_viewer(flags, named, tmp_path, capsys):
    from swarmsim.ui import screenshot

    line = _refused(lambda: screenshot.main([*flags, "--out", str(tmp_path / "shot.png")]), capsys)
    assert named in line and "allowed" in line
    assert list(tmp_path.iterdir()) == []


def test_the_config_listing_refuses_arguments(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "swarmsim.config", "--bogus"], capture_output=True, text=True,
                          timeout=120, cwd=tmp_path)
    assert proc.returncode == 2 and proc.stderr.strip().splitlines() == [
        "python -m swarmsim.config: error: unrecognized arguments: --bogus"]


def test_a_value_that_starts_with_a_dash_is_told_how_to_write_it(capsys):
    """argparse reads ``--fail-agents -1@1`` as a flag without its value; the line says how to give it."""
    from swarmsim.ui.run import build_parser

    with pytest.raises(SystemExit) as exit_:
        build_parser().parse_args(["--fail-agents", "-1@1"])
    assert exit_.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "expected one argument" in lines[0] and "--fail-agents=VALUE" in lines[0]

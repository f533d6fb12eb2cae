"""benchmarks/registration_trace.py traces the tables' own trials: its registrations are those
of ``Simulation.run`` for the same configuration and seed (the same compiled step, so the same
bits), and each record's classification follows from the state it reads."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

from swarmsim.config import SimConfig, apply_preset, with_overrides
from swarmsim.loop.simulation import Simulation
from swarmsim.sweeps.tables import table_config, table_seed

_PATH = Path(__file__).resolve().parents[1] / "benchmarks" / "registration_trace.py"
_spec = importlib.util.spec_from_file_location("registration_trace", _PATH)
trace = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(trace)


@pytest.mark.parametrize("preset, case, label, k, overrides", [
    ("paper", 1, "4*", 0, None), ("paper", 2, "8*", 1, None), ("swarmsim", 1, "16*", 2, None),
    ("paper", 1, "4*", 0, {"locating": {"fresh_data": True, "window": 8}})])  # a --config file's values
def test_trace_sees_the_registrations_of_the_tables_trial(preset, case, label, k, overrides):
    traced = trace.trace_trial(preset, case, label, k, overrides)
    records = traced["registrations"]
    cfg = table_config(with_overrides(apply_preset(SimConfig(), preset), overrides or {}), case, label)
    metrics = Simulation(cfg, table_seed(0, case, label, k)).run().metrics
    assert len(records) == metrics.registered > 0
    assert sum(r["false"] for r in records) == metrics.false_registers
    assert all((r["error"] >= cfg.sensor.rs) == r["false"] for r in records)
    assert all(r["quiet"] >= 0.0 and 0 <= r["sensing"] <= cfg.agents_per_swarm for r in records)
    # a registration ends its phase in these presets (one target per register at most here)
    assert sum(ph["registered"] for ph in traced["phases"]) <= len(records) <= len(traced["phases"]) + cfg.n_swarms


def test_report_shares():
    records = [{"false": True, "error": 1.5, "size": 10, "sensing": 0, "retrigger": True, "quiet": 0.5},
               {"false": False, "error": 0.1, "size": 30, "sensing": 2, "retrigger": False, "quiet": 0.0},
               {"false": False, "error": 0.3, "size": 20, "sensing": 1, "retrigger": True, "quiet": 0.0}]
    phases = [{"retrigger": True, "registered": True}, {"retrigger": True, "registered": False},
              {"retrigger": False, "registered": True}]
    r = trace.row_report(records, trials=2, phases=phases)
    assert r["registrations_per_run"] == 1.5 and r["false_per_run"] == 0.5
    assert r["false_pct"] == pytest.approx(100 / 3) and r["avg_error"] == pytest.approx(0.2)
    assert r["median_register"] == 20 and r["retrigger"] == pytest.approx(2 / 3)
    assert r["false_retrigger"] == 1.0 and r["false_median_quiet"] == 0.5 and r["false_none_sensing"] == 1.0
    assert r["retrigger_phases_per_run"] == 1.0 and r["retrigger_phases_registering"] == 0.5
    # apart by the phase that made them: one first-phase registration, two re-triggered
    assert r["first_per_run"] == 0.5 and r["first_false_pct"] == 0.0 and r["first_avg_error"] == pytest.approx(0.1)
    assert r["retriggered_per_run"] == 1.0 and r["retriggered_false_pct"] == 50.0
    assert r["retriggered_avg_error"] == pytest.approx(0.3) and r["retriggered_p90_error"] == pytest.approx(0.3)
    assert r["first_p90_error"] == pytest.approx(0.1)


@pytest.mark.parametrize("text", ["1:5", "3:4*", "4*", "1:4*,x"])
def test_bad_rows_are_refused_naming_what_is_allowed(text):
    with pytest.raises(ValueError, match="allowed: CASE:LABEL"):
        trace.parse_row_list(text)


@pytest.mark.parametrize("text, words", [("[locating]\nfresh = true\n", "--config:"),
                                         ('preset = "nope"\n', "preset 'nope'; allowed: swarmsim, paper"),
                                         ('preset = ["paper"]\n', "preset ['paper']; allowed"),
                                         ("duration = 10\n", "'duration' is set by each row"),
                                         ("[search]\npolicy = \"roam\"\n", "'search.policy' is set by each row"),
                                         ("[locating\n", "is not valid TOML")])
def test_a_bad_config_file_is_refused_in_one_line(tmp_path, capsys, text, words):
    config = tmp_path / "reading.toml"
    config.write_text(text)
    with pytest.raises(SystemExit) as exit_:
        trace.main(["--config", str(config), "--rows", "1:4*", "--trials", "1"])
    err = capsys.readouterr().err.strip().splitlines()
    assert exit_.value.code == 2 and len(err) == 1 and words in err[0], err


def test_a_signal_stops_the_script_and_its_workers_with_one_line():
    """SIGTERM used to leave its two pool workers behind, waiting on a pipe for good (and Ctrl-C
    printed a traceback): every benchmark script now ends in one line, 143 (130), its workers
    gone (benchmarks/_cli.py)."""
    import signal
    import subprocess
    import sys
    import time

    proc = subprocess.Popen([sys.executable, str(_PATH), "--trials", "200", "--workers", "2"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not _children(proc.pid):
            time.sleep(0.2)
        workers = _children(proc.pid)
        assert workers, "the pool never started"
        time.sleep(1.0)
        proc.send_signal(signal.SIGTERM)
        err = proc.communicate(timeout=60)[1]
    finally:
        proc.kill()
    assert proc.returncode == 143, err
    assert err.strip().splitlines() == ["registration_trace.py: terminated (SIGTERM); stopped before the end, "
                                        "nothing more was written"], err
    time.sleep(0.5)
    assert not [pid for pid in workers if _alive(pid)], workers


def _children(pid: int) -> list[int]:
    try:
        text = Path(f"/proc/{pid}/task/{pid}/children").read_text()
    except OSError:
        return []
    return [int(c) for c in text.split()]


def _alive(pid: int) -> bool:
    """A process that exists and is not a zombie (a zombie has exited; only its parent's reaping is left)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rpartition(")")[2].split()[0] != "Z"
    except OSError:
        return False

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
                                         ('preset = "nope"\n', "unknown preset 'nope'"),
                                         ("[locating\n", "is not valid TOML")])
def test_a_bad_config_file_is_refused_in_one_line(tmp_path, capsys, text, words):
    config = tmp_path / "reading.toml"
    config.write_text(text)
    with pytest.raises(SystemExit) as exit_:
        trace.main(["--config", str(config), "--rows", "1:4*", "--trials", "1"])
    err = capsys.readouterr().err.strip().splitlines()
    assert exit_.value.code == 2 and len(err) == 1 and words in err[0], err

"""Where a preset's registrations, false ones above all, come from: each registration of the
tables' own trials traced to the locating phase that made it (README, "The paper preset").

    python benchmarks/registration_trace.py --preset paper                  # 30 trials a row, 2 workers
    python benchmarks/registration_trace.py --preset paper --rows 1:16*,2:2 --trials 10
    python benchmarks/registration_trace.py --config reading.toml   # a preset and values, as tables --config

Each row (``CASE:LABEL``, e.g. ``1:4*`` for case 1, 4 swarms under divide-and-conquer) runs
the first ``--trials`` trials of the tables sweep (the same configurations and seeds as
``python -m swarmsim.experiments tables --preset NAME``, base seed 0), stepping with
``Simulation.step`` (the compiled step ``Simulation.run`` calls, bit for bit) and ending as
``run`` does when every target has been truly registered. For every registration it records:

- whether it is *false* (not within r_s of any target: the tables' metric);
- its register's size at the control step before (the registration's own step adds at most
  one sample per sensing agent; its return to search empties the register), and how many of
  its swarm's agents were at b = 1 when it was made;
- whether its locating phase started within ``RETRIGGER_WINDOW`` of the same swarm's
  previous registration (a *re-trigger*: with no CUSUM reset the agents still at b = 1 over
  Eq. 20's residual of the target just registered form the consensus again at once);
- how long before it its register last grew (*quiet*: the time since an agent at b = 1 last
  added a reading; the estimates of that stretch are fits of the same samples, so they agree
  exactly, and the stabilisation window spans ``(window - 1) x estimate_interval``).

Printed per row: registrations per run, the false share, the average error (true ones), the
median register size and quiet time; for the false registrations alone, the share that were
re-triggers, their median quiet time and the share made with no agent at b = 1; and the
re-triggered locating phases per run with the share of them that ended in a registration
(the others were lost: no agent at b = 1 for ``lost_timeout``, or cut at ``max_duration``).
Then, apart for the registrations of *first* phases (not re-triggers) and of re-triggered
ones: per run, the false share and the error of the true ones (mean and 90th percentile).
The last line printed is JSON.
"""

from __future__ import annotations

import math
import os
import platform
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout's packages first

from swarmsim.config import PRESET_NAMES, ConfigError, SimConfig, apply_preset, first_key_set, with_overrides  # noqa: E402
from swarmsim.loop.simulation import Simulation  # noqa: E402
from swarmsim.sweeps.tables import CASES, ROW_KEYS, ROW_LABELS, table_config, table_seed  # noqa: E402
from swarmsim.schema import OneLineParser, count_arg  # noqa: E402
from swarmsim.sweeps.runner import progress_bar  # noqa: E402

#: A phase that starts this soon after its swarm's previous registration is a re-trigger.
RETRIGGER_WINDOW = 0.2
DEFAULT_ROWS = "1:4*,1:8*,1:16*,2:2,2:4*,2:8*"


def parse_row_list(text: str) -> list[tuple[int, str]]:
    """``"1:4*,2:2"`` -> ``[(1, "4*"), (2, "2")]``; ValueError naming the bad part and what is allowed."""
    rows = []
    for part in text.split(","):
        case, _, label = part.strip().partition(":")
        if not case.isdigit() or int(case) not in CASES or label not in ROW_LABELS:
            raise ValueError(f"bad row {part.strip()!r}; allowed: CASE:LABEL with CASE in "
                             f"{','.join(map(str, sorted(CASES)))} and LABEL in {','.join(ROW_LABELS)}")
        rows.append((int(case), label))
    return list(dict.fromkeys(rows))


def trace_trial(preset: str, case: int, label: str, k: int, overrides: dict | None = None) -> dict[str, list[dict]]:
    """Trial ``k`` of a tables row: every registration, with where it came from
    (``"registrations"``), and every locating phase that ended, whether it was a re-trigger
    and whether it registered (``"phases"``). ``overrides``: config values over the preset
    (a ``--config`` file's, its ``preset`` key taken out)."""
    cfg = table_config(with_overrides(apply_preset(SimConfig(), preset), overrides or {}), case, label)
    sim = Simulation(cfg, table_seed(0, case, label, k))
    rs = cfg.sensor.rs
    targets = np.asarray(sim.targets, dtype=float).reshape(-1, 2)
    starts = sim.own_controller.params.starts
    st = sim.own_controller.state
    n_swarms = st.phase.shape[0]
    phase = st.phase.copy()
    sizes = st.reg_size.copy()
    n_registered = int(st.n_registered[0])
    started = [0.0] * n_swarms
    last_registration = [-math.inf] * n_swarms
    records = []
    phases = []
    for _ in range(sim.n_control_steps):
        t = sim.time
        sim.step()
        st = sim.own_controller.state
        for s in range(n_swarms):
            if st.phase[s] and not phase[s]:
                started[s] = t
            elif phase[s] and not st.phase[s]:
                registered = any(int(st.reg_swarm[j]) == s for j in range(n_registered, int(st.n_registered[0])))
                phases.append({"retrigger": bool(started[s] - last_registration[s] <= RETRIGGER_WINDOW),
                               "registered": registered})
        for j in range(n_registered, int(st.n_registered[0])):
            s = int(st.reg_swarm[j])
            y = st.registered[j]
            d = float(np.min(np.hypot(targets[:, 0] - y[0], targets[:, 1] - y[1]))) if len(targets) else math.inf
            records.append({
                "false": bool(d >= rs), "error": d, "size": int(sizes[s]),
                "sensing": int(st.status_b[starts[s]:starts[s + 1]].sum()),
                "retrigger": bool(started[s] - last_registration[s] <= RETRIGGER_WINDOW),
                "quiet": t - float(st.last_seen[s]),
            })
            last_registration[s] = t
        phase = st.phase.copy()
        sizes = st.reg_size.copy()
        n_registered = int(st.n_registered[0])
        if sim.all_found():
            break
    return {"registrations": records, "phases": phases}


def _job(args: tuple) -> tuple[tuple[int, str], dict[str, list[dict]]]:
    preset, case, label, k, overrides = args
    return (case, label), trace_trial(preset, case, label, k, overrides)


def _share(records: list[dict], key: str) -> float:
    return float(np.mean([r[key] for r in records])) if records else math.nan


def _kind_report(records: list[dict], trials: int, prefix: str) -> dict:
    """Per run, false share and error (mean and 90th percentile, true ones) of one kind of registration."""
    true = [r["error"] for r in records if not r["false"]]
    return {
        f"{prefix}_per_run": len(records) / trials,
        f"{prefix}_false_pct": 100.0 * _share(records, "false") if records else math.nan,
        f"{prefix}_avg_error": float(np.mean(true)) if true else math.nan,
        f"{prefix}_p90_error": float(np.percentile(true, 90)) if true else math.nan,
    }


def row_report(records: list[dict], trials: int, phases: list[dict] = ()) -> dict:
    false = [r for r in records if r["false"]]
    retriggers = [ph for ph in phases if ph["retrigger"]]
    true = [r for r in records if not r["false"]]
    return {
        "registrations_per_run": len(records) / trials,
        "false_pct": 100.0 * len(false) / len(records) if records else math.nan,
        "false_per_run": len(false) / trials,
        "avg_error": float(np.mean([r["error"] for r in true])) if true else math.nan,
        "median_register": float(np.median([r["size"] for r in records])) if records else math.nan,
        "retrigger": _share(records, "retrigger"),
        "median_quiet": float(np.median([r["quiet"] for r in records])) if records else math.nan,
        "false_retrigger": _share(false, "retrigger"),
        "false_median_quiet": float(np.median([r["quiet"] for r in false])) if false else math.nan,
        "false_none_sensing": float(np.mean([r["sensing"] == 0 for r in false])) if false else math.nan,
        "retrigger_phases_per_run": len(retriggers) / trials,
        "retrigger_phases_registering": _share(retriggers, "registered"),
        **_kind_report([r for r in records if not r["retrigger"]], trials, "first"),
        **_kind_report([r for r in records if r["retrigger"]], trials, "retriggered"),
    }


def main(argv=None) -> dict:
    p = OneLineParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--preset", default=None, help=f"the preset ({', '.join(PRESET_NAMES)}; default: the --config "
                                                  f"file's preset key, else paper)")
    p.add_argument("--config", metavar="FILE", help="TOML file of config values over the preset (and its preset "
                                                    "key), as python -m swarmsim.experiments tables --config")
    p.add_argument("--rows", default=DEFAULT_ROWS, help=f"CASE:LABEL,... (default {DEFAULT_ROWS})")
    p.add_argument("--trials", type=count_arg(1, 100_000), default=30,
                   help="trials per row, the tables' first ones, at most 100000 (default 30)")
    p.add_argument("--workers", type=count_arg(1, 1024), default=2, help="process pool size (default 2)")
    args = p.parse_args(argv)
    from swarmsim.ui.experiments import UsageError, load_overrides

    try:
        overrides = load_overrides(args.config)
    except UsageError as e:
        p.error(str(e))
    file_preset = overrides.pop("preset", "paper")
    if not isinstance(file_preset, str) or file_preset not in PRESET_NAMES:  # checked even when --preset wins
        p.error(f"--config: preset {file_preset!r}; allowed: {', '.join(PRESET_NAMES)}")
    key = first_key_set(overrides, ROW_KEYS)  # each row sets them, as in the tables sweep
    if key is not None:
        p.error(f"--config: key {key!r} is set by each row of the tables; allowed: any key but {', '.join(ROW_KEYS)}")
    args.preset = file_preset if args.preset is None else args.preset
    if args.preset not in PRESET_NAMES:
        p.error(f"unknown preset {args.preset!r}; allowed: {', '.join(PRESET_NAMES)}")
    try:
        rows = parse_row_list(args.rows)
    except ValueError as e:
        p.error(str(e))
    try:
        for c, label in rows:
            table_config(with_overrides(apply_preset(SimConfig(), args.preset), overrides), c, label).validate()
    except ConfigError as e:
        p.error(f"--config: {e}")
    jobs = [(args.preset, c, label, k, overrides) for c, label in rows for k in range(args.trials)]
    results = []
    with ProcessPoolExecutor(args.workers) as pool, progress_bar(len(jobs), "registration_trace") as bar:
        for result in pool.map(_job, jobs):
            results.append(result)
            bar.update()
    report = {}
    for c, label in rows:
        traced = [trace for key, trace in results if key == (c, label)]
        report[f"{c}:{label}"] = row_report([r for tr in traced for r in tr["registrations"]], args.trials,
                                            [ph for tr in traced for ph in tr["phases"]])
    print(f"preset {args.preset}{' with ' + args.config if args.config else ''}, the tables' first {args.trials} trials a row, stepped to the run's end "
          f"(re-trigger: a phase started within {RETRIGGER_WINDOW:g} of the swarm's previous registration)")
    print(f"{'row':6s} {'reg/run':>7s} {'false':>6s} {'error':>6s} {'register':>8s} {'retrig':>6s} {'quiet':>6s}"
          f" | the false: {'retrig':>6s} {'quiet':>6s} {'none at b=1':>11s}"
          f" | re-triggered phases: {'per run':>7s} {'registering':>11s}")
    for name, r in report.items():
        print(f"{name:6s} {r['registrations_per_run']:7.2f} {r['false_pct']:5.1f}% {r['avg_error']:6.3f} "
              f"{r['median_register']:8.0f} {r['retrigger']:6.2f} {r['median_quiet']:6.2f} | {'':10s} "
              f"{r['false_retrigger']:6.2f} {r['false_median_quiet']:6.2f} {r['false_none_sensing']:11.2f} | {'':20s} "
              f"{r['retrigger_phases_per_run']:7.2f} {r['retrigger_phases_registering']:11.2f}")
    print("\nby the phase that made them: per run, false share, error of the true ones (mean, 90th percentile)")
    print(f"{'row':6s} | {'first phases':^29s} | {'re-triggered phases':^29s}")
    for name, r in report.items():
        print(f"{name:6s} | " + " | ".join(
            f"{r[k + '_per_run']:5.2f} {r[k + '_false_pct']:5.1f}% {r[k + '_avg_error']:6.3f} {r[k + '_p90_error']:6.3f}"
            for k in ("first", "retriggered")))
    out = {"preset": args.preset, "config": overrides, "trials": args.trials, "rows": report, "cpus": os.cpu_count(),
           "machine": platform.machine()}
    from benchmarks._cli import print_json

    print_json(out)
    return out


if __name__ == "__main__":
    from _cli import run  # benchmarks/_cli.py: one line and 130 / 143 on a signal

    run(main)

"""Experiments of the paper: ``python -m swarmsim.experiments tables --trials 100 --out results/``.

``tables`` reproduces Section 5 (Tables 1-2, Figures 4-5): case 1 (20 targets, time limit
50) and case 2 (5 targets, time limit 200) in a 20 x 20 arena with r_s = 1 and 32 agents,
for 1, 2, 4, 8 and 16 swarms, ``roam`` for all and ``divide`` (the paper's asterisk) for
2-16 swarms: the 9 rows of each table, N trials each. Into ``--out`` it writes

* ``trials.csv``   one line per trial attempt, appended and fsync'ed as each finishes;
* ``summary.csv``  per row: mean, 95% CI half-width and n of each metric, trials, failed;
* ``tables.md``    Tables 1 and 2 laid out as the paper's, ours (mean +- CI) beside theirs;
* ``figure4.png``, ``figure5.png``  average time and error vs agents per swarm (case 1, 2).

Rows (``--rows``): comma-separated labels ``1, 2*, 2, 4*, 4, 8*, 8, 16*, 16``, the swarm
count with ``*`` for divide-and-conquer (no ``*``: roam), as in the paper's tables; e.g.
``--rows 4*,4,16``. Default: all nine.

Seeds (``--seed BASE``, default 0): trial k of row R in case C uses
``swarmsim.sweeps.derive_seed(BASE, C, R, k)`` (numpy SeedSequence, see there), whatever the
worker count, the executor or ``--trials``: raising ``--trials`` later only adds trials.

Resuming: a trial is identified by (config digest, seed). Rerunning the same command skips
the trials already in trials.csv (status ok, or failed twice), redoes a torn last line, and
rewrites summary.csv, tables.md and the figures (atomically) from trials.csv, so a killed
and resumed sweep gives the same summary as an uninterrupted one. The summaries cover the
trials this command asks for; trials.csv keeps any others (e.g. from other --rows).

Exit status: 0 done (failed trials are recorded and counted, see the summary), 2 bad
input (one line on stderr, nothing written), 130 Ctrl-C (143 SIGTERM): pending trials are
cancelled, trials.csv stays complete; rerun to resume.

``run_sweep`` (in :mod:`swarmsim.sweeps`) is the reusable engine; another experiment builds
its ``Task`` list, calls :func:`run_cli_sweep` with the shared flags of
:func:`add_sweep_arguments`, and writes its own outputs from the records.
"""

from __future__ import annotations

import csv
import dataclasses
import importlib.resources
import json
import math
import os
from collections.abc import Sequence
from pathlib import Path

from swarmsim.config import SimConfig
from swarmsim.sweeps import (
    Task,
    atomic_savefig,
    atomic_write_csv,
    atomic_write_text,
    derive_seed,
    summarize,
)

__all__ = [
    "CASES",
    "ROW_LABELS",
    "paper_rows",
    "parse_rows",
    "row_label",
    "table_config",
    "table_seed",
    "table_tasks",
    "write_table_outputs",
]


#: case -> (targets, time limit), Section 5.
CASES = {1: (20, 50.0), 2: (5, 200.0)}
#: The paper's table rows in its order: swarm count, "*" for divide-and-conquer.
ROW_LABELS = ("1", "2*", "2", "4*", "4", "8*", "8", "16*", "16")
#: The paper's setup shared by both cases.
PAPER_SETUP = {"arena_size": 20.0, "n_agents": 32, "sensor": {"rs": 1.0}}
#: Keys each table row sets; a --config file may not override them.
ROW_KEYS = ("n_swarms", "n_targets", "duration", "search.policy")
FIGURES = {1: "figure4.png", 2: "figure5.png"}
TABLE_META = ("case", "row", "swarms", "agents_per_swarm", "policy", "targets", "duration", "trial")
TABLE_GROUP = TABLE_META[:-1]
METRIC_FORMATS = {"avg_time": ("Average time", 2, ""), "avg_error": ("Average error", 3, ""),
                  "false_register_pct": ("False reg.", 2, "%")}


# --------------------------------------------------------------------------
# the tables experiment
# --------------------------------------------------------------------------
def row_label(swarms: int, policy: str) -> str:
    """The paper's row label: the swarm count, with ``*`` for divide-and-conquer."""
    return f"{swarms}*" if policy == "divide" else str(swarms)


def _label_parts(label: str) -> tuple[int, str]:
    return int(label.rstrip("*")), "divide" if label.endswith("*") else "roam"


def parse_rows(text: str) -> list[str]:
    """``"16,4*,4"`` -> ``["4*", "4", "16"]``: the labels in the paper's order, duplicates dropped."""
    labels = [p.strip() for p in text.split(",")]
    bad = [p for p in labels if p not in ROW_LABELS]
    if not labels or bad:
        raise ValueError(f"unknown row {', '.join(repr(b) for b in bad) or repr(text)}; "
                         f"allowed: comma-separated labels from {','.join(ROW_LABELS)} "
                         "(swarm count, * = divide-and-conquer)")
    return [label for label in ROW_LABELS if label in labels]


def paper_rows() -> list[dict]:
    """The paper's Tables 1-2 (package data ``swarmsim/data/paper_tables.csv``), typed."""
    text = importlib.resources.files("swarmsim").joinpath("data/paper_tables.csv").read_text()
    rows = []
    for r in csv.DictReader(text.splitlines()):
        rows.append({"case": int(r["case"]), "targets": int(r["targets"]),
                     "time_limit": float(r["time_limit"]), "swarms": int(r["swarms"]),
                     "agents_per_swarm": int(r["agents_per_swarm"]), "policy": r["policy"],
                     "row": row_label(int(r["swarms"]), r["policy"]),
                     "avg_time": float(r["avg_time"]), "avg_error": float(r["avg_error"]),
                     "false_register_pct": float(r["false_register_pct"])})
    return rows


def table_config(base: SimConfig, case: int, label: str) -> SimConfig:
    """``base`` with row ``label`` of ``case`` applied (swarms, policy, targets, time limit)."""
    swarms, policy = _label_parts(label)
    targets, duration = CASES[case]
    return dataclasses.replace(base, n_swarms=swarms, n_targets=targets, duration=duration,
                               search=dataclasses.replace(base.search, policy=policy))


def table_seed(base_seed: int, case: int, label: str, k: int) -> int:
    """Seed of trial ``k`` of row ``label`` in ``case``: ``derive_seed(base_seed, case, label, k)``."""
    return derive_seed(base_seed, case, label, k)


def table_tasks(base: SimConfig, cases: Sequence[int], rows: Sequence[str], trials: int,
                base_seed: int = 0) -> list[Task]:
    """The tasks of the tables sweep, trial-major (trial 0 of every row first, ...)."""
    configs = {(c, r): table_config(base, c, r) for c in cases for r in rows}
    tasks = []
    for k in range(trials):
        for c in cases:
            for r in rows:
                cfg = configs[(c, r)]
                meta = {"case": c, "row": r, "swarms": cfg.n_swarms, "agents_per_swarm": cfg.agents_per_swarm,
                        "policy": cfg.search.policy, "targets": cfg.n_targets, "duration": cfg.duration,
                        "trial": k}
                tasks.append(Task(cfg, table_seed(base_seed, c, r, k), meta))
    return tasks


def _fmt(value: float, decimals: int, unit: str = "") -> str:
    return "n/a" if value is None or not math.isfinite(value) else f"{value:.{decimals}f}{unit}"


def _ours(row: dict, metric: str, fmt: tuple[int, str] | None = None) -> str:
    dec, unit = fmt if fmt is not None else METRIC_FORMATS[metric][1:]
    mean, half = row[f"{metric}_mean"], row[f"{metric}_ci95"]
    if not math.isfinite(mean):
        return "n/a"
    return _fmt(mean, dec, unit) + (f" ± {_fmt(half, dec, unit)}" if math.isfinite(half) else "")


def _tables_markdown(summary: list[dict], cases: Sequence[int], trials: int, base_seed: int,
                     overrides: dict | None) -> str:
    lines = ["# Tables 1 and 2 of the paper, reproduced", "",
             f"{trials} trials per row, base seed {base_seed}. *Ours*: mean ± 95% confidence "
             "half-width (Student t) over trials; a trial with no registration has no average "
             "time (and one with no true registration no average error) and is left out of that "
             "column, the n used is in summary.csv. *Time / registration*: the run's duration over its "
             "registrations, the other reading of the paper's average time (README, Metrics). "
             "*Paper*: Tables 1-2 of the paper. "
             "`*` = divide-and-conquer, otherwise the swarms roam the whole arena."]
    if overrides:
        lines += ["", f"Model parameters overridden for every row (--config): `{json.dumps(overrides, sort_keys=True)}`"]
    for case in cases:
        targets, limit = CASES[case]
        lines += ["", f"## Table {case}: Case {case}: {targets} targets, time limit {limit}. "
                      "Asterisks denote the use of the divide-and-conquer tactic.", "",
                  "| Swarms | Agents/swarm | Average time | (paper) | Time / registration | Average error | (paper) "
                  "| False reg. | (paper) | Trials | Failed |",
                  "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
        for row in (r for r in summary if r["case"] == case):
            cells = [row["row"], str(row["agents_per_swarm"])]
            for metric, (_, dec, unit) in METRIC_FORMATS.items():
                cells += [_ours(row, metric), _fmt(row.get(f"paper_{metric}"), dec, unit)]
                if metric == "avg_time":
                    cells.append(_ours(row, "time_per_registration", (2, "")))
            cells += [str(row["trials"]), str(row["failed"])]
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


TIME_UNIT = "dimensionless time units"
LENGTH_UNIT = "dimensionless length units"


def _figure(summary: list[dict], paper: list[dict], case: int):
    """Average time and error against agents per swarm for one case (the paper's Figure 4 or 5),
    ours with 95% CIs beside the paper's values; the legend under both panels, off the data."""
    from matplotlib.figure import Figure

    targets, limit = CASES[case]
    fig = Figure(figsize=(10, 5.2), layout="constrained")
    axes = fig.subplots(1, 2)
    styles = {"divide": ("C0", "-", "o", "divide-and-conquer (*)"), "roam": ("C1", "--", "s", "roam")}
    panels = ((axes[0], "avg_time", f"average time ({TIME_UNIT})"),
              (axes[1], "avg_error", f"average error ({LENGTH_UNIT})"))
    for ax, metric, ylabel in panels:
        for policy, (color, ls, marker, name) in styles.items():
            ours = sorted((r for r in summary if r["case"] == case and r["policy"] == policy),
                          key=lambda r: r["agents_per_swarm"])
            if ours:
                x = [r["agents_per_swarm"] for r in ours]
                y = [r[f"{metric}_mean"] for r in ours]
                e = [r[f"{metric}_ci95"] if math.isfinite(r[f"{metric}_ci95"]) else 0.0 for r in ours]
                ax.errorbar(x, y, yerr=e, color=color, linestyle=ls, marker=".", capsize=3,
                            label=f"ours, {name} (95% CI)")
                if metric == "avg_time":  # the fleet-wide reading of the paper's average time
                    y = [r["time_per_registration_mean"] for r in ours]
                    e = [r["time_per_registration_ci95"] if math.isfinite(r["time_per_registration_ci95"])
                         else 0.0 for r in ours]
                    ax.errorbar(x, y, yerr=e, color=color, linestyle=":", marker="x", capsize=2, alpha=0.8,
                                label=f"ours, fleet time / registration, {name}")
            theirs = sorted((r for r in paper if r["case"] == case and r["policy"] == policy),
                            key=lambda r: r["agents_per_swarm"])
            if theirs:
                ax.plot([r["agents_per_swarm"] for r in theirs], [r[metric] for r in theirs],
                        color=color, linestyle="none", marker=marker, fillstyle="none",
                        markersize=7, label=f"paper, {name}")
        ax.set_xscale("log", base=2)
        ax.set_xticks([2, 4, 8, 16, 32], labels=["2", "4", "8", "16", "32"])
        ax.set_xlabel("agents per swarm (32 agents in all)")
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=3, fontsize=8,
               title="* = divide-and-conquer (the paper's asterisk); otherwise every swarm roams the arena",
               title_fontsize=8)
    fig.suptitle(f"Case {case}: {targets} targets, time limit {limit:g} {TIME_UNIT} (Figure {case + 3} of the paper)")
    return fig


def write_table_outputs(out_dir: str | os.PathLike, records: Sequence[dict | None], cases: Sequence[int],
                        trials: int, base_seed: int = 0, overrides: dict | None = None) -> list[Path]:
    """Write summary.csv, tables.md and figure4/5.png (atomically) from the sweep's records."""
    out_dir = Path(out_dir)
    paper = paper_rows()
    by_row = {(p["case"], p["row"]): p for p in paper}
    summary = summarize(records, TABLE_GROUP)
    for row in summary:
        ref = by_row.get((row["case"], row["row"]), {})
        for metric in METRIC_FORMATS:
            row[f"paper_{metric}"] = ref.get(metric, float("nan"))
    columns = list(summary[0]) if summary else list(TABLE_GROUP)
    written = [out_dir / "summary.csv", out_dir / "tables.md"]
    atomic_write_csv(written[0], columns, summary)
    atomic_write_text(written[1], _tables_markdown(summary, cases, trials, base_seed, overrides))
    for case in cases:
        path = out_dir / FIGURES[case]
        atomic_savefig(_figure(summary, paper, case), path, dpi=120)
        written.append(path)
    return written

"""Experiments of the paper: ``python -m swarmsim.experiments tables --trials 100 --out results/``.

``tables`` reproduces Section 5 (Tables 1-2, Figures 4-5): case 1 (20 targets, time limit
50) and case 2 (5 targets, time limit 200) in a 20 x 20 arena with r_s = 1 and 32 agents,
for 1, 2, 4, 8 and 16 swarms, ``roam`` for all and ``divide`` (the paper's asterisk) for
2-16 swarms: the 9 rows of each table, N trials each (``--trials``, at most 100000: the task
list is built in memory before the first trial). Into ``--out`` it writes

* ``trials.csv``   one line per trial attempt, appended and fsync'ed as each finishes;
* ``summary.csv``  per row: mean, 95% CI half-width and n of each metric, trials, failed;
* ``tables.md``    Tables 1 and 2 laid out as the paper's, ours (mean +- CI) beside theirs, the
  paper's "Average time" against our fleet-wide time per registration, a within-x1.5 verdict
  on each of the paper's three metrics, our extra metrics (per-swarm time, last registration
  over registrations, duplicates, found fraction, wall-band / interior found %), and the
  paper's qualitative findings tested on the rows (:func:`qualitative_checks`);
* ``figure4.png``, ``figure5.png``  average time (fleet-wide; per-swarm dotted) and error vs
  agents per swarm (case 1, 2).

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

Exit status: 0 done, every trial ok; 1 the sweep could not go on (an unusable trials.csv, a
lost cluster, or --fail-fast N: the first N attempts all failed); 2 bad input (one line on
stderr, nothing written; an output name above that is a folder is bad input too, found
before the sweep); 3 done with failed trials (recorded in trials.csv and counted in the last
line; --retry-failed reruns them); 130 Ctrl-C (143 SIGTERM): pending trials are cancelled,
trials.csv stays complete; rerun to resume.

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
    "qualitative_checks",
    "row_label",
    "table_config",
    "table_seed",
    "table_outputs",
    "table_tasks",
    "within_band",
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


#: A row's value is "within x1.5" of the paper's when ours / paper lies in [1/1.5, 1.5].
RATIO_BAND = 1.5
#: The paper's three metrics (its column name -> ours that it is compared with).
PAPER_METRICS = {"avg_time": "time_per_registration", "avg_error": "avg_error",
                 "false_register_pct": "false_register_pct"}
#: Rows with at least this many agents per swarm are the paper's recommended ones (Section 5).
MIN_AGENTS = 4
#: |Spearman rho| (with the predicted sign) for a trend over agents per swarm to hold.
TREND_RHO = 0.7


def within_band(ours: float | None, paper: float | None, band: float = RATIO_BAND) -> bool | None:
    """ours / paper in [1/band, band]; None when either is missing (or the paper's is 0)."""
    if ours is None or paper is None or not (math.isfinite(ours) and math.isfinite(paper)) or paper == 0:
        return None
    ratio = ours / paper
    return 1.0 / band - 1e-12 <= ratio <= band + 1e-12


def _verdict(ours: float, paper: float) -> str:
    ok = within_band(ours, paper)
    if ok is None:
        return "n/a"
    return f"{'yes' if ok else 'no'} ({ours / paper:.2f})"


def _spearman(x: Sequence[float], y: Sequence[float]) -> float:
    from scipy.stats import spearmanr

    if len(x) < 3 or len(set(y)) < 2:
        return math.nan
    return float(spearmanr(x, y)[0])


def qualitative_checks(rows: Sequence[dict], cases: Sequence[int]) -> list[dict]:
    """The paper's qualitative findings of Section 5, each as a test on table rows.

    ``rows``: dicts with case, policy, swarms, agents_per_swarm and the row means ``time`` (the
    fleet-wide time per registration, the paper's "Average time"), ``error`` and ``false``
    (false-register %). Returns one dict per case and finding: case, finding, rule, holds
    (True, False, or None where the rows cannot decide), detail.

    (i) ``trend``: per policy with >= 3 rows, Spearman's rho between agents per swarm and
        the time is >= 0.7 (time falls as swarms shrink) and between agents per swarm and
        the error <= -0.7 (error rises as swarms shrink); holds if it does for every policy.
    (ii) ``four_agents``: every row with 2 agents per swarm has a higher error *and* a higher
        false-register % than every row with >= 4 agents per swarm.
    (iii) ``divide``: in more than half of the swarm counts that have both policies, divide's
        time is lower than roam's.
    """
    out = []
    finite = lambda v: v is not None and math.isfinite(v)  # noqa: E731
    for case in cases:
        here = [r for r in rows if r["case"] == case]
        # (i)
        parts, verdicts = [], []
        for policy in ("divide", "roam"):
            mine = sorted((r for r in here if r["policy"] == policy and finite(r["time"]) and finite(r["error"])),
                          key=lambda r: r["agents_per_swarm"])
            if len(mine) < 3:
                continue
            a = [r["agents_per_swarm"] for r in mine]
            rt, re = _spearman(a, [r["time"] for r in mine]), _spearman(a, [r["error"] for r in mine])
            ok = (math.isfinite(rt) and rt >= TREND_RHO - 1e-9) and (math.isfinite(re) and re <= -TREND_RHO + 1e-9)
            verdicts.append(ok)
            parts.append(f"{policy}: ρ(time) {rt:+.2f}, ρ(error) {re:+.2f}")
        out.append({"case": case, "finding": "trend",
                    "holds": all(verdicts) if verdicts else None, "detail": "; ".join(parts) or "fewer than 3 rows",
                    "rule": (f"per policy with >= 3 rows, Spearman ρ(agents/swarm, time) >= {TREND_RHO} and "
                             f"ρ(agents/swarm, error) <= -{TREND_RHO}; holds if so for every policy")})
        # (ii)
        small = [r for r in here if r["agents_per_swarm"] == 2]
        large = [r for r in here if r["agents_per_swarm"] >= MIN_AGENTS]
        verdicts, parts = [], []
        for key, name, dec in (("error", "error", 3), ("false", "false reg. %", 2)):
            lo = [r[key] for r in small if finite(r[key])]
            hi = [r[key] for r in large if finite(r[key])]
            if lo and hi:
                verdicts.append(min(lo) > max(hi))
                parts.append(f"{name}: 2/swarm min {min(lo):.{dec}f} vs >= {MIN_AGENTS}/swarm max {max(hi):.{dec}f}")
            else:
                verdicts.append(None)
        holds = False if False in verdicts else (None if None in verdicts else True)
        out.append({"case": case, "finding": "four_agents", "holds": holds,
                    "detail": "; ".join(parts) or "no rows of both kinds",
                    "rule": (f"every row with 2 agents/swarm has a higher error and a higher false-register % "
                             f"than every row with >= {MIN_AGENTS} agents/swarm")})
        # (iii)
        by = {(r["swarms"], r["policy"]): r for r in here}
        pairs = [(by[(n, "divide")]["time"], by[(n, "roam")]["time"]) for n in sorted({r["swarms"] for r in here})
                 if (n, "divide") in by and (n, "roam") in by]
        pairs = [(d, r) for d, r in pairs if finite(d) and finite(r)]
        wins = sum(d < r for d, r in pairs)
        out.append({"case": case, "finding": "divide", "holds": wins > len(pairs) / 2 if pairs else None,
                    "detail": f"divide lower in {wins} of {len(pairs)} paired rows" if pairs else "no paired rows",
                    "rule": "divide's fleet-wide time is lower than roam's in more than half of the paired rows "
                            "(same swarm count)"})
    return out


FINDINGS = {"trend": "(i) time falls and error rises as swarms shrink",
            "four_agents": f"(ii) at least {MIN_AGENTS} agents per swarm for low error and few false registers",
            "divide": "(iii) divide-and-conquer a little better than roaming"}


def _check_rows(summary: Sequence[dict], paper: bool) -> list[dict]:
    """The rows of :func:`qualitative_checks` from the summary: ours, or the paper's values of the same rows."""
    if paper:
        keys = {"time": "paper_avg_time", "error": "paper_avg_error", "false": "paper_false_register_pct"}
    else:
        keys = {"time": "time_per_registration_mean", "error": "avg_error_mean", "false": "false_register_pct_mean"}
    return [{"case": r["case"], "policy": r["policy"], "swarms": r["swarms"],
             "agents_per_swarm": r["agents_per_swarm"], **{k: r.get(v) for k, v in keys.items()}} for r in summary]


def _holds(h: bool | None) -> str:
    return "n/a" if h is None else ("**holds**" if h else "**fails**")


#: The extra columns of tables.md beside the paper's: (metric, header, decimals, unit).
EXTRA_COLUMNS = (("duplicates", "Duplicates", 2, ""), ("found_fraction", "Found fraction", 2, ""),
                 ("wall_band_found_pct", "Wall-band found", 1, "%"), ("interior_found_pct", "Interior found", 1, "%"))


def _tables_markdown(summary: list[dict], cases: Sequence[int], trials: int, base_seed: int,
                     overrides: dict | None) -> str:
    lines = ["# Tables 1 and 2 of the paper, reproduced", "",
             f"{trials} trials per row, base seed {base_seed}. *Ours*: mean ± 95% confidence "
             "half-width (Student t) over trials; a trial where a metric is undefined (no registration, "
             "no true registration, no target near a wall, ...) is left out of that column, the n used is "
             "in summary.csv. *Paper*: Tables 1-2 of the paper. "
             "`*` = divide-and-conquer, otherwise the swarms roam the whole arena.", "",
             "- *Average time*: the fleet-wide time per registration (`time_per_registration`: the run's "
             "duration, up to its early end, over its registrations), compared with the paper's Average time "
             "(the reading whose trend over swarm counts matches the paper's tables; README, Metrics).",
             "- *Per-swarm time* (`avg_time`): each registration's time since its swarm's previous one.",
             "- *Last reg. / reg.* (`time_last_per_registration`): the time of the last registration over "
             "the registrations (a run's tail after its last find not counted).",
             f"- *×{RATIO_BAND:g}*: whether ours / paper lies in [1/{RATIO_BAND:g}, {RATIO_BAND:g}] "
             "(the ratio in brackets).",
             f"- *≥ {MIN_AGENTS}/swarm*: the rows with at least {MIN_AGENTS} agents per swarm, the paper's "
             "advice for low error and few false registers.",
             "- *Duplicates*: registrations within r_s of a target that a one-to-one matching of "
             "registrations to targets cannot place; *Found fraction*: true targets found over targets; "
             "*Wall-band found* / *Interior found*: percent of the targets within r_s of a wall / the rest "
             "that were found (swarmsim/analysis/metrics.py)."]
    if overrides:
        lines += ["", f"Model parameters overridden for every row (--config): `{json.dumps(overrides, sort_keys=True)}`"]
    band = f"×{RATIO_BAND:g}"
    for case in cases:
        targets, limit = CASES[case]
        rows = [r for r in summary if r["case"] == case]
        lines += ["", f"## Table {case}: Case {case}: {targets} targets, time limit {limit}. "
                      "Asterisks denote the use of the divide-and-conquer tactic.", "",
                  f"| Swarms | Agents/swarm | ≥ {MIN_AGENTS}/swarm | Average time | (paper) | {band} | Per-swarm time "
                  f"| Last reg. / reg. | Average error | (paper) | {band} | False reg. | (paper) | {band} | "
                  + " | ".join(h for _, h, _, _ in EXTRA_COLUMNS) + " | Trials | Failed |",
                  "|---|---:|:---:|---:|---:|:---:|---:|---:|---:|---:|:---:|---:|---:|:---:|"
                  + "---:|" * len(EXTRA_COLUMNS) + "---:|---:|"]
        counts = {m: [0, 0] for m in PAPER_METRICS}
        for row in rows:
            cells = [row["row"], str(row["agents_per_swarm"]), "yes" if row["agents_per_swarm"] >= MIN_AGENTS else "–"]
            for metric, mine in PAPER_METRICS.items():
                dec, unit = METRIC_FORMATS[metric][1:]
                paper = row.get(f"paper_{metric}")
                cells += [_ours(row, mine, (dec, unit)), _fmt(paper, dec, unit), _verdict(row[f"{mine}_mean"], paper)]
                ok = within_band(row[f"{mine}_mean"], paper)
                if ok is not None:
                    counts[metric][0] += ok
                    counts[metric][1] += 1
                if metric == "avg_time":
                    cells += [_ours(row, "avg_time", (2, "")), _ours(row, "time_last_per_registration", (2, ""))]
            cells += [_ours(row, m, (dec, unit)) for m, _, dec, unit in EXTRA_COLUMNS]
            cells += [str(row["trials"]), str(row["failed"])]
            lines.append("| " + " | ".join(cells) + " |")
        names = {"avg_time": "average time", "avg_error": "average error", "false_register_pct": "false reg."}
        lines += ["", f"Within {band} of the paper: " + ", ".join(
            f"{names[m]} {k} of {n} rows" for m, (k, n) in counts.items()) + "."]
    ours_checks = qualitative_checks(_check_rows(summary, paper=False), cases)
    paper_checks = qualitative_checks(_check_rows(summary, paper=True), cases)
    lines += ["", "## The paper's qualitative findings (Section 5), tested on these rows", "",
              "Each finding is a stated test on the row means (time = the fleet-wide Average time). "
              "The same test on the paper's own values of the same rows shows that the rule reads the "
              "paper as the paper does.", ""]
    for key, title in FINDINGS.items():
        rule = next((c["rule"] for c in ours_checks if c["finding"] == key), "")
        lines.append(f"- {title}: {rule}.")
    lines += ["", "| Case | Finding | Ours | | Paper's values | |", "|---|---|:---:|---|:---:|---|"]
    for mine, theirs in zip(ours_checks, paper_checks):
        lines.append(f"| {mine['case']} | {FINDINGS[mine['finding']]} | {_holds(mine['holds'])} | {mine['detail']} "
                     f"| {_holds(theirs['holds'])} | {theirs['detail']} |")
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
    # The time panel: ours fleet-wide (time per registration, the paper's reading) against the
    # paper's Average time, the per-swarm time dotted beside it.
    panels = ((axes[0], "time_per_registration", "avg_time", f"average time ({TIME_UNIT})"),
              (axes[1], "avg_error", "avg_error", f"average error ({LENGTH_UNIT})"))
    for ax, metric, paper_metric, ylabel in panels:
        for policy, (color, ls, marker, name) in styles.items():
            ours = sorted((r for r in summary if r["case"] == case and r["policy"] == policy),
                          key=lambda r: r["agents_per_swarm"])
            if ours:
                x = [r["agents_per_swarm"] for r in ours]
                y = [r[f"{metric}_mean"] for r in ours]
                e = [r[f"{metric}_ci95"] if math.isfinite(r[f"{metric}_ci95"]) else 0.0 for r in ours]
                what = "fleet time / registration, " if metric == "time_per_registration" else ""
                ax.errorbar(x, y, yerr=e, color=color, linestyle=ls, marker=".", capsize=3,
                            label=f"ours, {what}{name} (95% CI)")
                if metric == "time_per_registration":
                    y = [r["avg_time_mean"] for r in ours]
                    e = [r["avg_time_ci95"] if math.isfinite(r["avg_time_ci95"]) else 0.0 for r in ours]
                    ax.errorbar(x, y, yerr=e, color=color, linestyle=":", marker="x", capsize=2, alpha=0.8,
                                label=f"ours, per-swarm time, {name}")
            theirs = sorted((r for r in paper if r["case"] == case and r["policy"] == policy),
                            key=lambda r: r["agents_per_swarm"])
            if theirs:
                ax.plot([r["agents_per_swarm"] for r in theirs], [r[paper_metric] for r in theirs],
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


def table_outputs(cases: Sequence[int]) -> list[str]:
    """The files :func:`write_table_outputs` writes for ``cases``, in its order (the CLI checks
    each before the sweep starts)."""
    return ["summary.csv", "tables.md", *(FIGURES[case] for case in cases)]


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
    written = [out_dir / name for name in table_outputs(cases)]
    atomic_write_csv(written[0], columns, summary)
    atomic_write_text(written[1], _tables_markdown(summary, cases, trials, base_seed, overrides))
    for case, path in zip(cases, written[2:]):
        atomic_savefig(_figure(summary, paper, case), path, dpi=120)
    return written

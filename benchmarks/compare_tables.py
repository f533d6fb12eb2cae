"""Whether a change of the code moved Tables 1-2: two ``tables`` sweeps' summary.csv, row by row.

    python -m swarmsim.experiments tables --trials 100 --out results/tables-before   # on the old code
    python -m swarmsim.experiments tables --trials 100 --out results/tables          # on the new code
    python benchmarks/compare_tables.py results/tables-before results/tables

For every row both sweeps hold and each metric (the paper's three, the per-swarm time, the
found fraction), prints both means with their 95% confidence half-widths and whether they
agree: the difference of the means within the 95% half-width of a difference of two
independent means, sqrt(ci_a^2 + ci_b^2). The sweeps use the same seeds, but a trial's
trajectory is chaotic, so after a change of even the last bit of one force the two runs of a
seed are as good as independent. With 5 metrics x 18 rows, about 5% of the comparisons are
expected to disagree by chance alone even when nothing changed. The last line printed is JSON.
"""

from __future__ import annotations

import csv
import json
import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout's packages first

from swarmsim.schema import OneLineParser  # noqa: E402

METRICS = ("time_per_registration", "avg_error", "false_register_pct", "avg_time", "found_fraction")


def _refuse(problem: str) -> None:
    print(f"compare_tables: {problem}", file=sys.stderr)
    raise SystemExit(2)


def read_summary(folder: Path) -> dict[tuple[str, str], dict[str, str]]:
    path = folder / "summary.csv"
    if not path.is_file():
        _refuse(f"{path} not found (give two folders written by python -m swarmsim.experiments tables)")
    with open(path, newline="") as f:
        return {(r["case"], r["row"]): r for r in csv.DictReader(f)}


def compare(a: dict, b: dict) -> list[dict]:
    out = []
    for key in (k for k in a if k in b):
        for m in METRICS:
            ma, ca, mb, cb = (float(r[f"{m}_{s}"]) for r in (a[key], b[key]) for s in ("mean", "ci95"))
            if not all(math.isfinite(x) for x in (ma, ca, mb, cb)):
                continue
            bound = math.hypot(ca, cb)
            out.append({"case": key[0], "row": key[1], "metric": m, "a": ma, "a_ci": ca, "b": mb, "b_ci": cb,
                        "agree": abs(ma - mb) <= bound or ma == mb})
    return out


def main(argv=None) -> dict:
    p = OneLineParser(description=__doc__.split("\n\n")[0])
    p.add_argument("before", type=Path, help="folder of the first sweep (its summary.csv)")
    p.add_argument("after", type=Path, help="folder of the second sweep")
    args = p.parse_args(argv)
    rows = compare(read_summary(args.before), read_summary(args.after))
    if not rows:
        _refuse("the two sweeps have no row in common")
    print(f"| case | row | metric | {args.before.name} | {args.after.name} | agree |")
    print("|---|---|---|---:|---:|:---:|")
    for r in rows:
        print(f"| {r['case']} | {r['row']} | {r['metric']} | {r['a']:.4g} ± {r['a_ci']:.2g} | "
              f"{r['b']:.4g} ± {r['b_ci']:.2g} | {'yes' if r['agree'] else '**no**'} |")
    disagree = [f"case {r['case']} row {r['row']} {r['metric']}" for r in rows if not r["agree"]]
    summary = {"comparisons": len(rows), "agree": len(rows) - len(disagree), "disagree": disagree}
    print(json.dumps(summary))
    return summary


if __name__ == "__main__":
    from _cli import run  # benchmarks/_cli.py: one line and 130 / 143 on a signal

    run(main)

"""Robustness of the search to faults (issue 8): the paper's case 1 under each fault, 20 seeds.

    python benchmarks/robustness_table.py                      # results/robustness/, 2 workers
    python benchmarks/robustness_table.py --seeds 40 --workers 4 --out results/robustness40

Case 1 (``SimConfig`` defaults: arena 20, 4 swarms of 8 under divide-and-conquer, 20
targets, time limit 50) with seeds 0..N-1 (the run's own seed, as ``python -m swarmsim.run
--seed K`` takes it), once per condition:

* no fault;
* 25% failed agents: the last 2 of every swarm of 8 fail at t = 10 (``--fail-agents 2@10``);
* 20% sensor dropout (``--sensor-dropout 0.2``);
* Student-t noise with nu = 3 at the PSNR's variance (``--noise student-t:3``);
* Laplace noise at the PSNR's variance (``--noise laplace``).

Each condition is a ``[faults]`` override of the config (the same table a ``--config`` TOML
file gives ``python -m swarmsim.run`` or ``python -m swarmsim.experiments``). The trials run
through the sweep engine (``swarmsim.sweeps.run_sweep``: a process pool, resumable from
``trials.csv``); the table (mean ± 95% Student-t half-width over the seeds, a seed without
a registration left out of the average time, one without a true one out of the error) is
printed as markdown and written to ``table.md``. The same seed gives the same targets,
start and noise in every condition (each random stream has its own child seed; dropout
draws from a child of the sensor's stream), so the conditions are paired comparisons.
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

from swarmsim.config import SimConfig, with_overrides
from swarmsim.sweeps import Task, atomic_write_csv, atomic_write_text, make_engine, run_sweep, summarize
from swarmsim.schema import OneLineParser, count_arg
from swarmsim.sweeps.files import output_folder_arg, sweep_outputs_problem

#: (label, [faults] overrides) in the table's order.
CONDITIONS = (
    ("no fault", {}),
    ("25% agents failed at t = 10 (2 of 8)", {"fail_agents": 2, "fail_time": 10.0}),
    ("20% sensor dropout", {"sensor_dropout": 0.2}),
    ("Student-t noise, nu = 3", {"noise": "student-t", "noise_nu": 3.0}),
    ("Laplace noise", {"noise": "laplace"}),
)
METRICS = (("avg_time", "Average time", 2, ""), ("avg_error", "Average error", 3, ""),
           ("false_register_pct", "False reg.", 2, "%"))


def tasks(seeds: int, base: SimConfig | None = None) -> list[Task]:
    base = base or SimConfig()
    out = []
    for label, faults in CONDITIONS:
        cfg = with_overrides(base, {"faults": faults}) if faults else base
        cfg.validate()
        out += [Task(cfg, seed, {"condition": label, "trial": seed}) for seed in range(seeds)]
    return out


def _cell(row: dict, metric: str, decimals: int, unit: str) -> str:
    mean, half = row[f"{metric}_mean"], row[f"{metric}_ci95"]
    if not math.isfinite(mean):
        return "n/a"
    text = f"{mean:.{decimals}f}{unit}"
    return text + (f" ± {half:.{decimals}f}{unit}" if math.isfinite(half) else "")


def markdown(summary: list[dict], seeds: int, command: str) -> str:
    lines = [f"Case 1 (arena 20, 4 swarms of 8, divide-and-conquer, 20 targets, time limit 50), seeds 0-{seeds - 1}: "
             "mean ± 95% CI half-width (Student t) over the seeds; true targets found and false registers are "
             f"means per run. `{command}`", "",
             "| Condition | " + " | ".join(m[1] for m in METRICS) + " | True found | False regs | Runs (failed) |",
             "|---|" + "---:|" * (len(METRICS) + 3)]
    for row in summary:
        cells = [row["condition"]] + [_cell(row, m, d, u) for m, _, d, u in METRICS]
        cells += [_cell(row, "true_found", 1, ""), _cell(row, "false_registers", 2, ""),
                  f"{row['ok']} ({row['failed']})"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> str:
    p = OneLineParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seeds", type=count_arg(2, 100_000, " (a confidence interval needs two)"), default=20,
                   help="seeds 0..N-1 per condition, at most 100000 (default 20)")
    p.add_argument("--workers", type=count_arg(0, 1024, " (0: this process)"), default=2,
                   help="worker processes (default 2; 0: this process)")
    p.add_argument("--out", type=lambda t: Path(output_folder_arg(t)), default=Path("results/robustness"), help="output folder")
    args = p.parse_args(argv)
    problem = sweep_outputs_problem(args.out, {"trials.csv": None}, ["summary.csv", "table.md"])
    if problem is not None:  # found now, not in a traceback after the sweep
        p.error(f"argument --out: {problem}")
    command = "python benchmarks/robustness_table.py" + (f" --seeds {args.seeds}" if args.seeds != 20 else "")
    args.out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    engine = make_engine(args.workers)
    try:
        result = run_sweep(tasks(args.seeds), args.out / "trials.csv", executor=engine, progress=True,
                           desc="robustness")
    finally:
        engine.close()
    summary = summarize(result.records, ["condition"])
    atomic_write_csv(args.out / "summary.csv", list(summary[0]), summary)
    text = markdown(summary, args.seeds, command)
    atomic_write_text(args.out / "table.md", text)
    print(text)
    print(f"{result.attempts} trials run now, {result.skipped} already recorded; "
          f"{time.perf_counter() - started:.0f} s wall; {args.out / 'table.md'}", file=sys.stderr)
    return text


if __name__ == "__main__":
    from _cli import run  # benchmarks/_cli.py: one line and 130 / 143 on a signal

    run(main)

"""Times the Tables 1-2 sweep end to end and measures its parallel efficiency and memory.

    python benchmarks/sweep_time.py                  # the full sweep: --trials 100, 1,800 trials
    python benchmarks/sweep_time.py --trials 10      # a tenth of it

Runs ``python -m swarmsim.experiments tables`` as a child process into a fresh folder and
reports its wall time; the peak resident memory of the largest process of the sweep (the
parent or a worker: getrusage's RUSAGE_CHILDREN); and, with ``--efficiency``, the parallel
efficiency = throughput with 2 workers / (2 x throughput with 1 worker) on a subset of rows.
The last line printed is JSON.
"""

from __future__ import annotations

import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout's packages first

from swarmsim.schema import OneLineParser, count_arg  # noqa: E402
from swarmsim.sweeps.files import output_folder_arg, sweep_outputs_problem  # noqa: E402
from swarmsim.sweeps.tasks import MAX_TRIALS, MAX_WORKERS  # noqa: E402
from swarmsim.sweeps.tables import table_outputs  # noqa: E402


def timed_sweep(out: Path, trials: int, workers: int | None, rows: str | None = None, cases: str | None = None) -> float:
    # Not --quiet: the sweep's own progress bar shows (on a terminal), as README's command does.
    cmd = [sys.executable, "-m", "swarmsim.experiments", "tables", "--trials", str(trials), "--out", str(out)]
    if workers is not None:
        cmd += ["--workers", str(workers)]
    if rows:
        cmd += ["--rows", rows]
    if cases:
        cmd += ["--cases", cases]
    start = time.perf_counter()
    proc = subprocess.run(cmd)
    if proc.returncode:  # the sweep's own one line says why
        raise SystemExit(proc.returncode)
    return time.perf_counter() - start


def main(argv=None) -> int:
    p = OneLineParser(description=__doc__.splitlines()[0])
    p.add_argument("--trials", type=count_arg(1, MAX_TRIALS), default=100,
                   help="trials per row of the timed tables sweep (default %(default)s, as README's figure)")
    p.add_argument("--workers", type=count_arg(1, MAX_WORKERS), default=None, help="default: every CPU")
    p.add_argument("--out", type=lambda t: Path(output_folder_arg(t)), default=None, help="keep the outputs here (default: a temporary folder)")
    p.add_argument("--efficiency", action="store_true", help="also measure the parallel efficiency (1 vs 2 workers)")
    args = p.parse_args(argv)
    if args.out is not None:  # the sweep would refuse it too, but after this script has started
        problem = sweep_outputs_problem(args.out, {"trials.csv": None}, table_outputs([1, 2]))
        if problem:
            p.error(f"argument --out: {problem}")
    result: dict = {"trials_per_row": args.trials, "trials": 18 * args.trials, "cpus": len(os.sched_getaffinity(0)),
                    "machine": platform.machine()}
    with tempfile.TemporaryDirectory() as tmp:
        out = args.out or Path(tmp) / "tables"
        wall = timed_sweep(out, args.trials, args.workers)
        result["wall_s"] = round(wall, 1)
        result["wall_min"] = round(wall / 60, 2)
        result["peak_rss_mb"] = round(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024, 1)
        print(f"tables --trials {args.trials}: {wall:.1f} s wall ({wall / 60:.2f} min), "
              f"peak RSS of one process {result['peak_rss_mb']} MB")
        if args.efficiency:
            t1 = timed_sweep(Path(tmp) / "eff1", 10, 1, rows="4*,16", cases="1")
            t2 = timed_sweep(Path(tmp) / "eff2", 10, 2, rows="4*,16", cases="1")
            result["efficiency"] = round(t1 / (2 * t2), 3)
            print(f"parallel efficiency (20 trials, 1 vs 2 workers): {t1:.1f} s vs {t2:.1f} s -> {result['efficiency']}")
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    from _cli import run  # benchmarks/_cli.py: one line and 130 / 143 on a signal

    run(main)

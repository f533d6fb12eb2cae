"""The ablation table of README's "Beyond the paper": each of our improvements alone and all together.

    python benchmarks/ablation.py --trials 100 --out results/ablation

Case 1 4* and case 2 4* (the paper's Tables 1-2 rows with 4 swarms of 8 under divide), 100
trials each, for the ``paper`` preset, the project's algorithm before these improvements
(``before``: the default preset with every part off), each part switched on alone, the
default preset (every part on), and the default preset with the wall band of a Lévy turn's
score weighted as open ground (``wall_leg_weight`` 1), with a target found beside a
re-examined registration held to the duplicate radius (``beside_radius`` 0.5, as before
0.6.0), and with an unresolved site not left (``leave_unresolved`` off). Each condition is a config of one
sweep, through the experiments' sweep runner, so a killed run resumes; the cells are mean ±
95% CI over the trials. Prints the markdown table README quotes; writes it to ``--out``/ablation.md.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from swarmsim.config import SimConfig, apply_preset, with_overrides
from swarmsim.sweeps.engines import ProcessPoolEngine, default_workers
from swarmsim.sweeps.files import atomic_write_text, output_folder_arg, sweep_outputs_problem
from swarmsim.sweeps.runner import run_sweep
from swarmsim.sweeps.seeds import derive_seed
from swarmsim.sweeps.stats import mean_ci
from swarmsim.sweeps.tables import table_config
from swarmsim.sweeps.tasks import MAX_TRIALS, MAX_WORKERS, Task
from swarmsim.schema import SEED_SPEC, OneLineParser, arg_type, count_arg

#: Every part off: the default preset as it was before these improvements.
OFF = {"swarm": {"wall_repulsion": 0.0},
       "search": {"wall_clearance": 0.0, "wall_follow": False, "coverage": False, "covered_cut": 0.0,
                  "release_fraction": 2.0, "home_in": False, "home_pull": 0.0},
       "locating": {"refine": False, "multi_target": False}}
#: Each part on its own (on top of OFF), at the default preset's values; the default preset has all of them.
_D = SimConfig()
_WALLS = {"swarm": {"wall_repulsion": _D.swarm.wall_repulsion, "wall_reach": _D.swarm.wall_reach},
          "search": {"wall_clearance": _D.search.wall_clearance}}
PARTS = {
    "walls: outermost-agent clearance and virtual wall": _WALLS,
    "coverage memory (with wall-following legs)": {
        "search": {**_WALLS["search"], "coverage": True, "covered_cut": _D.search.covered_cut,
                   "release_fraction": _D.search.release_fraction, "wall_follow": True,
                   "wall_leg_weight": _D.search.wall_leg_weight},
        "swarm": _WALLS["swarm"]},
    "home in on sensing agents": {"search": {"home_in": True, "home_pull": _D.search.home_pull}},
    "multi-target locating": {"locating": {"multi_target": True}},
    "registration refinement": {"locating": {"refine": True}},
}
METRICS = (("time_per_registration", "time / reg.", 2), ("avg_error", "error", 3),
           ("false_register_pct", "false reg. %", 1), ("found_fraction", "found", 2), ("duplicates", "duplicates", 2),
           ("wall_band_found_pct", "wall-band found %", 0), ("interior_found_pct", "interior found %", 0),
           ("all_found", "all found", 2))


def _merge(a: dict, b: dict) -> dict:
    out = {k: dict(v) if isinstance(v, dict) else v for k, v in a.items()}
    for k, v in b.items():
        out[k] = {**out.get(k, {}), **v} if isinstance(v, dict) else v
    return out


def conditions() -> dict[str, SimConfig]:
    base = SimConfig()
    out = {"paper preset": apply_preset(base, "paper"), "before (every part off)": with_overrides(base, OFF)}
    for name, part in PARTS.items():
        out[f"+ {name} alone"] = with_overrides(base, _merge(OFF, part))
    out["default preset (all parts)"] = base
    out["default preset, wall band weighted 1 (not 4)"] = with_overrides(base, {"search": {"wall_leg_weight": 1.0}})
    out["default preset, a target beside a registration held to 0.5 (not 0.3)"] = with_overrides(
        base, {"locating": {"beside_radius": base.locating.duplicate_radius}})
    out["default preset, an unresolved site not left"] = with_overrides(base, {"locating": {"leave_unresolved": False}})
    return out


def trial(cfg: SimConfig, seed: int) -> dict:
    """run_trial plus whether every target was found (case 2's all-found fraction)."""
    from swarmsim.loop.simulation import run_trial

    result = run_trial(cfg, seed)
    result["metrics"]["all_found"] = float(result["metrics"]["true_found"] == cfg.n_targets)
    return result


def main(argv=None) -> int:
    p = OneLineParser(description=__doc__.split("\n\n")[0])
    # Bounded as the sweep commands' counts are: the task list is built in memory before any trial.
    p.add_argument("--trials", type=count_arg(1, MAX_TRIALS), default=100,
                   help=f"trials per configuration, at most {MAX_TRIALS} (default %(default)s)")
    p.add_argument("--out", type=output_folder_arg, default="results/ablation", help="output folder (default %(default)s)")
    p.add_argument("--seed", type=arg_type(SEED_SPEC), default=0, help="base seed (default %(default)s)")
    p.add_argument("--workers", type=count_arg(1, MAX_WORKERS), default=None,
                   help="worker processes (default: every CPU)")
    args = p.parse_args(argv)
    out = Path(args.out)
    problem = sweep_outputs_problem(out, {"trials.csv": None}, ["ablation.md"])
    if problem is not None:  # found now, not in a traceback after the sweep
        p.error(f"argument --out: {problem}")
    from swarmsim.sweeps.tasks import RESULT_COLUMNS

    columns = {**RESULT_COLUMNS, "all_found": float}
    tasks = []
    for case in (1, 2):
        for name, cfg in conditions().items():
            row = dataclasses.replace(table_config(cfg, case, "4*"), preset=cfg.preset)
            for k in range(args.trials):
                tasks.append(Task(row, derive_seed(args.seed, case, "4*", k), {"case": case, "condition": name,
                                                                                "trial": k}))
    with ProcessPoolEngine(args.workers or default_workers()) as engine:
        result = run_sweep(tasks, out / "trials.csv", trial_fn=trial, executor=engine,
                           progress=True, desc="ablation", result_columns=columns)
    lines = []
    for case in (1, 2):
        lines += [f"#### Case {case}, 4 swarms of 8 under divide ({args.trials} trials each, mean ± 95% CI)", "",
                  "| condition | " + " | ".join(label for _, label, _ in METRICS) + " |",
                  "|---|" + "---:|" * len(METRICS)]
        for name in conditions():
            recs = [r for r in result.records if r and r["status"] == "ok" and r["case"] == case
                    and r["condition"] == name]
            cells = []
            for metric, _, digits in METRICS:
                mean, half, n = mean_ci(r[metric] for r in recs)
                cells.append(f"{mean:.{digits}f} ± {half:.{digits}f}" if n > 1 else "–")
            lines.append(f"| {name} | " + " | ".join(cells) + " |")
        lines.append("")
    text = "\n".join(lines)
    atomic_write_text(out / "ablation.md", text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    from _cli import run  # benchmarks/_cli.py: one line and 130 / 143 on a signal

    run(main)

"""Section 6's experiment: ``python -m swarmsim.experiments scaling --rs 3 --agents 16 --trials 200``.

Figure 7 of the paper: the mean time to detection T of one swarm against its diameter D,
with the Eq. 26 curve (tau fitted by least squares), and Figure 10: d_max against D
(Eq. 25). Set-up (Section 6.2): one swarm of --agents agents starts at the arena centre,
one target is placed uniformly at random at least --target-margin (default 2) from the walls
(``n_targets = 1``; see DEFAULT_TARGET_MARGIN for why), the swarm
roams (Lévy flights over the whole arena) and a trial ends at its first consensus switch
(``StartParams(at_centre=True, stop_at_detection=True)``): T is that time. Arena side
--arena (default 20, so A_field = (20 - 2 * 2)^2 = 256), sensing radius --rs,
consensus --consensus percent of the swarm (default 25, the paper's p).

D is varied as in the paper by the repulsion of Eq. 12 (C_a = l_a = 1):

* ``--grid diagonal`` (default): --points configurations evenly along the diagonal
  C_r = 2 -> 12, l_r = 0.2 -> 0.7 together (default 11 points: C_r = 2, 3, ..., 12 with
  l_r = 0.2, 0.25, ..., 0.7), which gives steady D from about 1.2 to 13 for N = 16;
* ``--grid full``: the --points x --points product (default 6 x 6) of C_r in [2, 12] and
  l_r in [0.2, 0.7].

Warm-up (--warmup W, default 60): Section 6.2 treats D and l as constant in time, but a
swarm that starts as a tight cluster widens for tens of time units: with no target, the wide
swarms of the grid (C_r >= 9) are at 0.84-0.90 of their D over t = 60-100 by t = 20-30 and at
0.96-0.97 by t = 60 (4 runs each), after which they widen only slowly. A detection trial
therefore first runs W time units with every sensor reading exactly 0 (no target, no noise:
``StartParams.warmup``), so the swarm flocks to its steady shape before it can detect
anything; then the clock starts: T counts from the end of the warm-up, and the trial lasts W
+ --cap. W = 60 is the end of the calibration's averaging window (below), so every searching
swarm has the D the calibration reports (within a few percent) or more; its D then changes
by a few percent over the search (``diameter_start`` / ``diameter_end``). The warm-up runs in the compiled loop and
costs little. ``--warmup 0`` starts the clock at the tight start.

D is *measured*, not assumed (Section 6.1's D = max |x_i - x_j|): each detection trial records
its D averaged over every control step of its search, after the warm-up (``diameter_search``;
also its D at the start of the search, ``diameter_start``, and at its end, ``diameter_end``):
the mean over a point's trials is the x axis of Figure 7 (``D`` in summary.json), the D the
swarm had while it searched. As a cross-check, --calibration-trials runs (default 4) of the
same swarm with no target and no warm-up for --calibration-time time units (default 60)
average D over their second half (``diameters.csv``, ``D_calibration`` in summary.json).

Trials (--trials N): N detection trials *per grid point* (the paper: "averaging was
carried out over 200 simulated trials" per plotted point). Bounds, since the task lists are
built in memory before the first trial: --trials and --calibration-trials at most 100000,
--points at most 100, and the grid's points x (--trials + --calibration-trials) at most
2000000 (the full grid has --points squared points). A trial that does not detect
within --cap time units (default 300) of its search is recorded with ``detection_time`` NaN
and ``detected`` 0: it is counted (``undetected``) and left out of the mean T, which is the
mean over detecting trials; ``T_capped_mean`` (undetected trials counted as the cap, a lower
bound on the true mean) is reported beside it. The Eq. 26 fit uses the points with D below
the bound 2 r_s / sqrt(p) (Eq. 22) that have a mean T. Eq. 22 says a swarm wider than the
bound never detects: ``above_bound`` in summary.json counts the trials whose own search D is
above it and how many of those detected anyway.

Outputs in --out: ``trials.csv`` (one line per detection trial attempt), ``diameters.csv``
(calibration runs), ``summary.json`` (theory: D_upper, D_opt, d_max at D_opt; fit: tau;
simulation: D_opt_sim = the D of the smallest mean T and its parabola refinement, T_min;
above_bound; one row per grid point), ``figure7.png`` (mean T against the search D, the
calibration D beside it) and ``figure10.png``. Seeds, resuming and exit
statuses are those of ``tables``: detection trial k of point (C_r, l_r) uses
``derive_seed(BASE, "scaling", "detect", "C_r/l_r", k)`` and calibration run k
``derive_seed(BASE, "scaling", "diameter", "C_r/l_r", k)``.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from swarmsim.config import SimConfig, SwarmParams
from swarmsim.analysis.scaling import diameter_upper_bound, fit_tau, max_detection_distance, optimal_diameter
from swarmsim.sweeps import (
    Task,
    atomic_savefig,
    atomic_write_text,
    derive_seed,
    mean_ci,
)

__all__ = [
    "DETECTION_COLUMNS",
    "DIAMETER_COLUMNS",
    "grid_points",
    "scaling_base",
    "point_config",
    "detection_tasks",
    "calibration_tasks",
    "detection_trial",
    "diameter_trial",
    "fit_below_bound",
    "simulated_optimum",
    "scaling_summary",
    "write_scaling_outputs",
    "SCALING_OUTPUTS",
]

DETECTION_TRIAL_FN = "swarmsim.sweeps.scaling:detection_trial"
DIAMETER_TRIAL_FN = "swarmsim.sweeps.scaling:diameter_trial"

#: The paper's range of the repulsion (Figure 7's caption), C_a = l_a = 1.
C_R_RANGE = (2.0, 12.0)
L_R_RANGE = (0.2, 0.7)
GRIDS = ("diagonal", "full")
DEFAULT_POINTS = {"diagonal": 11, "full": 6}
#: The most points on the diagonal, or per side of the full grid (100 x 100 = 10000 points).
MAX_POINTS = 100
DEFAULT_CAP = 300.0
DEFAULT_CALIBRATION_TIME = 60.0
DEFAULT_CALIBRATION_TRIALS = 4
#: Time every detection trial runs with its sensors reading 0 before the clock starts (module docstring).
DEFAULT_WARMUP = 60.0

#: Columns of trials.csv taken from :func:`detection_trial`'s result.
DETECTION_COLUMNS: dict[str, type] = {
    "detection_time": float,   # time of the first consensus switch; NaN: none before the cap
    "detected": int,           # 1 if it switched
    "diameter_search": float,  # D averaged over every control step of the search (after the warm-up)
    "diameter_start": float,   # D at the first step of the search
    "diameter_end": float,     # D at the last step (the switch, or the cap)
    "nn_distance": float,      # mean nearest-neighbour distance l over the trial
    "centre_distance": float,  # |swarm centre - target| at the last step
    "inside_frac": float,      # fraction of the agents within r_s of the target at the last step
    "theory_hit_time": float,  # first search time the centre came within d_max(D(t)) (Eq. 25); NaN: never
    "sim_steps": int,
    "sim_time": float,
    "wall_seconds": float,
}

#: Columns of diameters.csv taken from :func:`diameter_trial`'s result.
DIAMETER_COLUMNS: dict[str, type] = {
    "diameter": float,     # mean D over the second half of the run
    "diameter_sd": float,  # its standard deviation over those steps
    "nn_distance": float,  # mean nearest-neighbour distance l over the second half
    "false_alarm": int,    # 1 if the swarm switched to locating although there is no target
    "sim_steps": int,
    "sim_time": float,
    "wall_seconds": float,
}

DETECTION_META = ("point", "C_r", "l_r", "agents", "rs", "consensus", "cap", "warmup", "trial")
DIAMETER_META = ("point", "C_r", "l_r", "agents", "duration", "trial")
#: Keys the experiment sets; a --config file may not override them.
RESERVED_KEYS = ("arena_size", "n_agents", "n_swarms", "n_targets", "duration", "search.policy",
                 "sensor.rs", "locating.consensus", "swarm.C_r", "swarm.l_r", "swarm.C_a", "swarm.l_a",
                 "start.at_centre", "start.centres", "start.targets", "start.stop_at_detection", "start.warmup")


# --------------------------------------------------------------------------
# configurations and tasks
# --------------------------------------------------------------------------
def grid_points(grid: str = "diagonal", points: int | None = None) -> list[tuple[float, float]]:
    """The (C_r, l_r) configurations of the sweep, rounded to 6 decimals.

    ``diagonal``: ``points`` evenly spaced on the segment (2, 0.2) -> (12, 0.7);
    ``full``: the ``points`` x ``points`` product of the two ranges (C_r-major).
    """
    if grid not in GRIDS:
        raise ValueError(f"unknown grid {grid!r}; allowed: {', '.join(GRIDS)}")
    n = DEFAULT_POINTS[grid] if points is None else int(points)
    if n < 2:
        raise ValueError(f"points must be >= 2 (got {n})")
    crs = [round(float(x), 6) for x in np.linspace(*C_R_RANGE, n)]
    lrs = [round(float(x), 6) for x in np.linspace(*L_R_RANGE, n)]
    if grid == "diagonal":
        return list(zip(crs, lrs))
    return [(c, l) for c in crs for l in lrs]


#: Targets keep this distance from the walls: a searching swarm's centre keeps wall_margin plus
#: its radius from them (it never grinds along a wall), so with the paper's whole field a large
#: swarm could never bring 25% of its agents over a target near a wall, and Eq. 26, which
#: knows no walls, would be compared with trials that cannot succeed. A_field is then
#: (L - 2 margin)^2, the area the target is drawn from.
DEFAULT_TARGET_MARGIN = 2.0


def point_label(C_r: float, l_r: float) -> str:
    return f"{C_r:g}/{l_r:g}"


def scaling_base(base: SimConfig, rs: float, agents: int, consensus: float, cap: float,
                 arena: float = 20.0, target_margin: float = DEFAULT_TARGET_MARGIN,
                 warmup: float = DEFAULT_WARMUP) -> SimConfig:
    """``base`` set up for Section 6.2: one roaming swarm from the centre, one random target
    at least ``target_margin`` from the walls; ``warmup`` time units with the sensors at 0, then
    at most ``cap`` of search (the duration is their sum)."""
    return dataclasses.replace(
        base, arena_size=float(arena), n_agents=int(agents), n_swarms=1, n_targets=1,
        duration=float(warmup) + float(cap),
        search=dataclasses.replace(base.search, policy="roam"),
        sensor=dataclasses.replace(base.sensor, rs=float(rs), target_margin=float(target_margin)),
        locating=dataclasses.replace(base.locating, consensus=float(consensus)),
        start=dataclasses.replace(base.start, at_centre=True, centres=(), targets=(), stop_at_detection=True,
                                  warmup=float(warmup)))


def point_config(base: SimConfig, C_r: float, l_r: float) -> SimConfig:
    """``base`` with the repulsion of Eq. 12 set to (C_r, l_r) and C_a = l_a = 1."""
    swarm: SwarmParams = dataclasses.replace(base.swarm, C_r=float(C_r), l_r=float(l_r), C_a=1.0, l_a=1.0)
    return dataclasses.replace(base, swarm=swarm)


def calibration_config(cfg: SimConfig, duration: float) -> SimConfig:
    """The same swarm with no target and no warm-up, run for ``duration`` without stopping early."""
    return dataclasses.replace(cfg, n_targets=0, duration=float(duration),
                               start=dataclasses.replace(cfg.start, stop_at_detection=False, warmup=0.0))


def detection_tasks(base: SimConfig, points: Sequence[tuple[float, float]], trials: int,
                    base_seed: int = 0) -> list[Task]:
    """``trials`` detection trials per point, trial-major; ``base`` from :func:`scaling_base`."""
    configs = [point_config(base, c, l) for c, l in points]
    tasks = []
    for k in range(trials):
        for i, ((c, l), cfg) in enumerate(zip(points, configs)):
            meta = {"point": i, "C_r": c, "l_r": l, "agents": cfg.n_agents, "rs": cfg.sensor.rs,
                    "consensus": cfg.locating.consensus, "cap": cfg.duration - cfg.start.warmup,
                    "warmup": cfg.start.warmup, "trial": k}
            tasks.append(Task(cfg, derive_seed(base_seed, "scaling", "detect", point_label(c, l), k), meta))
    return tasks


def calibration_tasks(base: SimConfig, points: Sequence[tuple[float, float]], trials: int,
                      duration: float = DEFAULT_CALIBRATION_TIME, base_seed: int = 0) -> list[Task]:
    """``trials`` target-free runs per point measuring the steady swarm diameter."""
    configs = [calibration_config(point_config(base, c, l), duration) for c, l in points]
    tasks = []
    for k in range(trials):
        for i, ((c, l), cfg) in enumerate(zip(points, configs)):
            meta = {"point": i, "C_r": c, "l_r": l, "agents": cfg.n_agents, "duration": cfg.duration, "trial": k}
            tasks.append(Task(cfg, derive_seed(base_seed, "scaling", "diameter", point_label(c, l), k), meta))
    return tasks


# --------------------------------------------------------------------------
# trial functions (run in the workers)
# --------------------------------------------------------------------------
@functools.lru_cache(maxsize=16)
def _d_max_table(rs: float, p: float) -> tuple[np.ndarray, np.ndarray, float]:
    bound = diameter_upper_bound(rs, p)
    grid = np.linspace(0.0, bound, 401)
    return grid, np.asarray(max_detection_distance(rs, grid, p), dtype=float), bound


def _d_max_at(D: float, table) -> float:
    grid, values, bound = table
    return float(np.interp(D, grid, values)) if D <= bound else math.nan


def detection_trial(cfg: SimConfig, seed: int) -> dict:
    """One detection trial: time of the first consensus switch, and what the swarm looked like.

    The warm-up (``cfg.start.warmup``, sensors at 0) runs through the compiled loop unrecorded;
    then :meth:`Simulation.run` steps the search (``cfg.start.stop_at_detection`` ends it at the
    switch) and measures, every control step, D (Section 6.1), l, the swarm centre's distance to
    the target and whether the centre is within d_max(D) of Eq. 25 (the theory's moment of
    detection, ``theory_hit_time``, counted like T from the end of the warm-up).
    """
    import time

    from controllers.swarming import nearest_neighbour_distance, swarm_diameter
    from swarmsim.loop.simulation import Simulation

    if cfg.n_swarms != 1 or (cfg.n_targets != 1 and len(cfg.start.targets) != 1):
        raise ValueError("the detection trial needs one swarm and one target")
    started = time.perf_counter()
    sim = Simulation(cfg, seed)
    target = np.asarray(sim.targets[0], dtype=float)
    rs = cfg.sensor.rs
    warmup = float(cfg.start.warmup)
    table = _d_max_table(rs, cfg.locating.consensus)
    acc = {"D": 0.0, "l": 0.0, "n": 0, "hit": math.nan, "first": math.nan, "last": None}
    # Control step k runs at k * control_dt; those before the warm-up's end read 0.
    sim.advance(math.ceil(warmup / cfg.control_dt - 1e-9))

    def on_step(sim, record) -> None:
        pos = record.positions
        D = swarm_diameter(pos)
        if acc["n"] == 0:
            acc["first"] = D
        acc["D"] += D
        acc["l"] += nearest_neighbour_distance(pos)
        acc["n"] += 1
        dist = float(np.hypot(*(pos.mean(axis=0) - target)))
        if math.isnan(acc["hit"]) and dist <= _d_max_at(D, table):
            acc["hit"] = record.time - warmup
        acc["last"] = (D, dist, float(np.mean(np.hypot(*(pos - target).T) < rs)))

    result = sim.run(on_step=on_step)
    n = max(acc["n"], 1)
    D_end, dist_end, inside = acc["last"] if acc["last"] is not None else (math.nan,) * 3
    detected = math.isfinite(result.detection_time)
    return {"detection_time": result.detection_time, "detected": int(detected),
            "diameter_search": acc["D"] / n if acc["n"] else math.nan, "diameter_start": acc["first"],
            "diameter_end": D_end, "nn_distance": acc["l"] / n if acc["n"] else math.nan,
            "centre_distance": dist_end, "inside_frac": inside, "theory_hit_time": acc["hit"],
            "sim_steps": result.sim_steps, "sim_time": result.sim_time,
            "wall_seconds": time.perf_counter() - started}


def diameter_trial(cfg: SimConfig, seed: int) -> dict:
    """One calibration run: D and l averaged over the second half of ``cfg.duration``."""
    from controllers.swarming import nearest_neighbour_distance, swarm_diameter
    from swarmsim.loop.simulation import Simulation

    sim = Simulation(cfg, seed)
    half = 0.5 * cfg.duration
    Ds, ls = [], []
    state = {"alarm": False}

    def on_step(sim, record) -> None:
        state["alarm"] = state["alarm"] or bool(sim.controller.phase.any())
        if record.time >= half:
            Ds.append(swarm_diameter(record.positions))
            ls.append(nearest_neighbour_distance(record.positions))

    result = sim.run(on_step=on_step)
    return {"diameter": float(np.mean(Ds)) if Ds else math.nan,
            "diameter_sd": float(np.std(Ds)) if Ds else math.nan,
            "nn_distance": float(np.mean(ls)) if ls else math.nan, "false_alarm": int(state["alarm"]),
            "sim_steps": result.sim_steps, "sim_time": result.sim_time, "wall_seconds": result.wall_seconds}


# --------------------------------------------------------------------------
# analysis
# --------------------------------------------------------------------------
def fit_below_bound(D: Sequence[float], T: Sequence[float], rs: float, field_area: float,
                    p: float = 0.25) -> tuple[float, np.ndarray]:
    """``(tau, used)``: Eq. 26's least-squares tau over the points with 0 < D < 2 r_s/sqrt(p)
    and a finite T (``used`` is that boolean mask); tau is NaN when no point qualifies."""
    D = np.asarray(D, dtype=float).ravel()
    T = np.asarray(T, dtype=float).ravel()
    if D.shape != T.shape:
        raise ValueError("D and T must have the same length")
    used = np.isfinite(D) & np.isfinite(T) & (D > 0) & (D < diameter_upper_bound(rs, p))
    if not used.any():
        return math.nan, used
    return fit_tau(D[used], T[used], rs, field_area, p), used


def simulated_optimum(D: Sequence[float], T: Sequence[float]) -> dict:
    """The simulated D_opt: the D of the smallest finite mean T, and a parabola refinement.

    ``D_opt_sim``: D at the minimum; ``D_opt_sim_parabola``: the vertex of the parabola
    through the minimum and its neighbours in D (None when the minimum is at an end of the
    D range, or the parabola is not convex or its vertex falls outside the neighbours).
    """
    D = np.asarray(D, dtype=float)
    T = np.asarray(T, dtype=float)
    ok = np.isfinite(D) & np.isfinite(T)
    if not ok.any():
        return {"D_opt_sim": None, "D_opt_sim_parabola": None, "T_min": None}
    order = np.argsort(D[ok], kind="stable")
    x, y = D[ok][order], T[ok][order]
    k = int(np.argmin(y))
    out = {"D_opt_sim": float(x[k]), "D_opt_sim_parabola": None, "T_min": float(y[k])}
    if 0 < k < len(x) - 1 and len(set(x[k - 1:k + 2])) == 3:
        a, b, _ = np.polyfit(x[k - 1:k + 2], y[k - 1:k + 2], 2)
        if a > 0:
            vertex = -b / (2 * a)
            if x[k - 1] <= vertex <= x[k + 1]:
                out["D_opt_sim_parabola"] = float(vertex)
    return out


def _finite(x) -> float | None:
    return None if x is None or not math.isfinite(float(x)) else float(x)


def _ok(records: Sequence[Mapping | None]) -> list[Mapping]:
    return [r for r in records if r is not None and r["status"] == "ok"]


def scaling_summary(calibration: Sequence[Mapping | None], detection: Sequence[Mapping | None],
                    points: Sequence[tuple[float, float]], *, rs: float, p: float, arena: float,
                    cap: float, agents: int, trials: int, calibration_trials: int,
                    calibration_time: float, grid: str, base_seed: int = 0,
                    overrides: Mapping | None = None, target_margin: float = 0.0,
                    warmup: float = 0.0) -> dict:
    """The summary.json of the experiment (floats; NaN as None) from the sweeps' records.

    Each row's ``D`` (Figure 7's x axis, the fit's and the optimum's D) is the mean over the
    point's detection trials of their D over the search (``diameter_search``); ``D_calibration``
    is the target-free runs' steady D, the cross-check.
    """
    field_area = (float(arena) - 2.0 * float(target_margin)) ** 2
    bound = diameter_upper_bound(rs, p)
    rows = []
    for i, (c, l) in enumerate(points):
        cal = [r for r in calibration if r is not None and r["point"] == i]
        cal_ok = _ok(cal)
        clean = [r for r in cal_ok if not r["false_alarm"]] or cal_ok
        D_cal, D_cal_ci, D_cal_n = mean_ci(r["diameter"] for r in clean)
        det = [r for r in detection if r is not None and r["point"] == i]
        det_ok = _ok(det)
        D, D_ci, D_n = mean_ci(r["diameter_search"] for r in det_ok)
        hits = [r for r in det_ok if r["detected"]]
        T, T_ci, T_n = mean_ci(r["detection_time"] for r in hits)
        Tc, Tc_ci, _ = mean_ci(r["detection_time"] if r["detected"] else cap for r in det_ok)
        lag, _, _ = mean_ci(r["detection_time"] - r["theory_hit_time"] for r in hits)
        d_max = float(max_detection_distance(rs, D, p)) if math.isfinite(D) else math.nan
        rows.append({
            "point": i, "C_r": c, "l_r": l,
            "D": D, "D_ci95": D_ci, "D_trials": D_n, "D_search": D,
            "D_start": mean_ci(r.get("diameter_start") for r in det_ok)[0],
            "D_end": mean_ci(r.get("diameter_end") for r in det_ok)[0],
            "l": mean_ci(r.get("nn_distance") for r in det_ok)[0],
            "D_calibration": D_cal, "D_calibration_ci95": D_cal_ci, "D_calibration_runs": D_cal_n,
            "D_sd_within": mean_ci(r["diameter_sd"] for r in clean)[0],
            "l_calibration": mean_ci(r["nn_distance"] for r in clean)[0],
            "calibration_false_alarms": sum(int(r["false_alarm"]) for r in cal_ok),
            "trials": len(det), "ok": len(det_ok), "failed": len(det) - len(det_ok),
            "detected": len(hits), "undetected": len(det_ok) - len(hits),
            "T_mean": T, "T_ci95": T_ci, "T_n": T_n, "T_capped_mean": Tc, "T_capped_ci95": Tc_ci,
            "inside_frac_at_detection": mean_ci(r["inside_frac"] for r in hits)[0],
            "centre_distance_at_detection": mean_ci(r["centre_distance"] for r in hits)[0],
            "theory_hit_frac": (sum(1 for r in det_ok if math.isfinite(r["theory_hit_time"])) / len(det_ok)
                                if det_ok else math.nan),
            "lag_after_theory_hit": lag,
            "d_max": d_max, "below_bound": bool(math.isfinite(D) and D < bound),
            "trials_above_bound": sum(1 for r in det_ok if _above(r, bound)),
            "detected_above_bound": sum(1 for r in hits if _above(r, bound)),
        })
    tau, used = fit_below_bound([r["D"] for r in rows], [r["T_mean"] for r in rows], rs, field_area, p)
    for r, u in zip(rows, used):
        r["in_fit"] = bool(u)
        r["T_theory"] = (tau * (field_area / (math.pi * r["d_max"] ** 2) - 1.0)
                         if math.isfinite(tau) and math.isfinite(r["d_max"]) and r["d_max"] > 0 else math.nan)
    D_opt, d_opt = optimal_diameter(rs, p)
    opt = simulated_optimum([r["D"] for r in rows], [r["T_mean"] for r in rows])
    opt_capped = simulated_optimum([r["D"] for r in rows], [r["T_capped_mean"] for r in rows])
    all_det = [r for r in detection if r is not None]
    all_ok = _ok(all_det)
    above = [r for r in all_ok if _above(r, bound)]
    summary = {
        "experiment": "scaling (Section 6, Figures 7 and 10)",
        "rs": rs, "p": p, "agents": agents, "arena": arena, "field_area": field_area, "target_margin": target_margin, "cap": cap,
        "trials_per_point": trials, "grid": grid, "points": len(points), "seed": base_seed,
        "warmup": warmup, "D_axis": "mean over each point's detection trials of D over the search (after the warm-up)",
        "calibration": {"runs_per_point": calibration_trials, "duration": calibration_time,
                        "averaged_over": [0.5 * calibration_time, calibration_time]},
        "D_upper": diameter_upper_bound(rs, p), "D_opt_theory": D_opt, "d_max_at_opt_theory": d_opt,
        "tau": tau, "tau_fit_points": int(np.sum(used)),
        **opt, "D_opt_sim_capped": opt_capped["D_opt_sim"],
        "totals": {"trials": len(all_det), "ok": len(all_ok), "failed": len(all_det) - len(all_ok),
                   "detected": sum(1 for r in all_ok if r["detected"]),
                   "undetected": sum(1 for r in all_ok if not r["detected"])},
        # Eq. 22: a swarm whose D (over its search) exceeds the bound should never detect.
        "above_bound": {"trials": len(above), "detected": sum(1 for r in above if r["detected"]),
                        "points": sum(1 for r in rows if math.isfinite(r["D"]) and not r["below_bound"]),
                        "detected_at_points_above": sum(r["detected"] for r in rows if math.isfinite(r["D"])
                                                        and not r["below_bound"])},
        "overrides": dict(overrides or {}),
        "rows": rows,
    }
    return _json_clean(summary)


def _above(record: Mapping, bound: float) -> bool:
    """The trial's own D over its search is above the bound of Eq. 22."""
    D = record.get("diameter_search")
    return D is not None and math.isfinite(D) and D > bound


def _json_clean(obj):
    if isinstance(obj, dict):
        return {k: _json_clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_clean(v) for v in obj]
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return _finite(obj)
    return obj


def _nan(x) -> float:
    return math.nan if x is None else float(x)


TIME_UNIT = "dimensionless time units"
LENGTH_UNIT = "dimensionless length units"


def figure7(summary: Mapping):
    """Mean T (95% CI) against measured D, the Eq. 26 curve, and the undetected fraction; the
    legend under the panels, off the data."""
    import textwrap

    from matplotlib.figure import Figure

    rs, p, area = summary["rs"], summary["p"], summary["field_area"]
    rows = sorted(summary["rows"], key=lambda r: _nan(r["D"]))
    fig = Figure(figsize=(7.5, 8.0), layout="constrained")
    ax, ax2 = fig.subplots(2, 1, sharex=True, height_ratios=(3, 1))
    D = np.array([_nan(r["D"]) for r in rows])
    T = np.array([_nan(r["T_mean"]) for r in rows])
    E = np.array([_nan(r["T_ci95"]) for r in rows])
    fit = np.array([r["in_fit"] for r in rows], dtype=bool)
    E = np.where(np.isfinite(E), E, 0.0)
    if fit.any():
        ax.errorbar(D[fit], T[fit], yerr=E[fit], fmt="o", color="C0", capsize=3,
                    label="simulation, mean T (95% CI), used in the fit")
    if (~fit).any():
        ax.errorbar(D[~fit], T[~fit], yerr=E[~fit], fmt="o", mfc="none", color="C0", capsize=3,
                    label="simulation, D above the bound (not fitted)")
    Dc = np.array([_nan(r.get("D_calibration")) for r in rows])
    if np.isfinite(Dc).any():
        ax.plot(Dc, T, "d", color="0.55", ms=4, label="same mean T at the calibration runs' steady D")
    Tc = np.array([_nan(r["T_capped_mean"]) for r in rows])
    cens = np.array([r["undetected"] > 0 for r in rows], dtype=bool)
    if cens.any():
        ax.plot(D[cens], Tc[cens], "x", color="C3",
                label=f"undetected trials counted as the cap {summary['cap']:g}")
    bound, D_opt = summary["D_upper"], summary["D_opt_theory"]
    tau = _nan(summary["tau"])
    if math.isfinite(tau):
        x = np.linspace(max(1e-3, 0.02 * bound), bound, 300)
        y = tau * (area / (np.pi * np.asarray(max_detection_distance(rs, x, p)) ** 2) - 1.0)
        ax.plot(x, y, "-", color="C1", label=f"Eq. 26, τ = {tau:.3g} (least squares)")
    ax.axvline(bound, color="k", ls=":", lw=1, label=f"bound 2 r_s/√p = {bound:.3g} (Eq. 22)")
    ax.axvline(D_opt, color="C1", ls="--", lw=1, label=f"theory D_opt = {D_opt:.3g}")
    if summary.get("D_opt_sim") is not None:
        ax.axvline(summary["D_opt_sim"], color="C0", ls="--", lw=1,
                   label=f"simulated D_opt = {summary['D_opt_sim']:.3g} (min mean T)")
    tops = np.concatenate([(T + E)[np.isfinite(T)], Tc[cens & np.isfinite(Tc)]])
    if tops.size:
        ax.set_ylim(0, 1.1 * float(np.max(tops)))
    ax.set_ylabel(f"mean time to detection T̄ ({TIME_UNIT})")
    ax.grid(True, alpha=0.3)
    warm = summary.get("warmup") or 0.0
    clock = (f"T counted after a {warm:g}-unit warm-up without signal" if warm > 0
             else "T counted from the tight start")
    ax.set_title(textwrap.fill(f"N = {summary['agents']}, r_s = {rs:g}, p = {100 * p:g}%, A_field = {area:g} "
                               f"({summary['arena']:g} x {summary['arena']:g} arena, targets "
                               f"{summary.get('target_margin', 0):g} from the walls), "
                               f"{summary['trials_per_point']} trials per point; {clock}", 90), fontsize=8.5)
    fig.suptitle("Figure 7: time to detection against swarm diameter", fontsize=11)
    frac = np.array([r["undetected"] / r["ok"] if r["ok"] else math.nan for r in rows])
    ax2.plot(D, frac, "s-", color="C3", ms=4)
    ax2.axvline(bound, color="k", ls=":", lw=1)
    ax2.set_ylim(-0.03, max(0.1, float(np.nanmax(frac)) * 1.15) if np.isfinite(frac).any() else 1)
    ax2.set_ylabel(f"fraction undetected\nwithin {summary['cap']:g}", fontsize=8)
    ax2.set_xlabel(f"swarm diameter D ({LENGTH_UNIT}; measured over each trial's search, Section 6.1)")
    ax2.grid(True, alpha=0.3)
    handles, labels = ax.get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=2, fontsize=7.5)
    return fig


def figure10(summary: Mapping):
    """d_max (Eq. 25) against D for this r_s and p, with D_opt and the bound marked."""
    from matplotlib.figure import Figure

    rs, p = summary["rs"], summary["p"]
    bound, D_opt, d_opt = summary["D_upper"], summary["D_opt_theory"], summary["d_max_at_opt_theory"]
    x = np.linspace(0.0, bound, 400)
    fig = Figure(figsize=(6.5, 4.2), layout="constrained")
    ax = fig.subplots()
    ax.plot(x, max_detection_distance(rs, x, p), color="C1", label="d_max(D), Eq. 25")
    ax.plot([D_opt], [d_opt], "o", color="C1")
    ax.axvline(D_opt, color="C1", ls="--", lw=1, label=f"D_opt = {D_opt:.3g}, d_max = {d_opt:.3g}")
    ax.axvline(bound, color="k", ls=":", lw=1, label=f"bound 2 r_s/√p = {bound:.3g} (Eq. 22)")
    measured = [r["D"] for r in summary["rows"] if r["D"] is not None]
    if measured:
        ax.plot(measured, np.zeros(len(measured)), "|", color="C0", ms=12, label="measured D of the sweep")
    ax.set_xlim(0, max([bound * 1.1, *(1.04 * m for m in measured)]))
    ax.set_ylim(bottom=0)
    ax.set_xlabel(f"swarm diameter D ({LENGTH_UNIT})")
    ax.set_ylabel(f"largest detecting distance d_max\n({LENGTH_UNIT})")
    ax.set_title(f"Figure 10: d_max against D, r_s = {rs:g}, p = {100 * p:g}%", fontsize=10)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="lower center", bbox_to_anchor=(0.5, 0.06))
    return fig


#: The files :func:`write_scaling_outputs` writes, in its order (the CLI checks each before the sweeps).
SCALING_OUTPUTS = ("summary.json", "figure7.png", "figure10.png")


def write_scaling_outputs(out_dir, summary: Mapping) -> list[Path]:
    """Write summary.json, figure7.png and figure10.png (atomically)."""
    out_dir = Path(out_dir)
    paths = [out_dir / name for name in SCALING_OUTPUTS]
    atomic_write_text(paths[0], json.dumps(summary, indent=1) + "\n")
    atomic_savefig(figure7(summary), paths[1], dpi=120)
    atomic_savefig(figure10(summary), paths[2], dpi=120)
    return paths

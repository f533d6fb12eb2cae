"""The paper's performance measures (Section 5), and ours beside them.

The paper's three:

- ``avg_time`` (per swarm): for each registration, the time its swarm took since that
  swarm's previous registration (or the start of the run), averaged over registrations.
- ``avg_error``: distance from each non-false registration to the nearest true target.
- ``false_register_pct``: registrations not within r_s of any true target, over all.

The paper's wording ("the average time needed for a swarm to detect and locate a target")
also reads as the whole fleet's time per registration; its Tables 1-2 fall with the number
of swarms as that reading does, so we report it too, as ``time_per_registration``: the
run's duration (up to its end, early if every target was found) over its registrations.

Ours (none of them is in the paper):

- ``time_last_per_registration``: the time of the last registration over the number of
  registrations; unlike ``time_per_registration`` it does not count a run's tail after
  its last find.
- ``time_all_found``: the time of the registration that completed the targets (every
  target truly found); NaN when the run ends first.
- ``found_fraction``: true targets found (``true_found``) over targets.
- ``duplicates``: registrations within r_s of a target that a one-to-one matching of
  registrations to targets cannot place: the non-false registrations less the size of a
  maximum bipartite matching (edges: registration-target distance < r_s). False
  registers are never duplicates. Among the maximum matchings the one of least total
  distance is taken (``scipy.optimize.linear_sum_assignment``; a non-edge costs more than
  any set of edges), which fixes which registrations are the duplicates; their number is
  the same for every maximum matching.
- ``wall_band_found_pct`` / ``interior_found_pct``: percent of the targets within r_s of a
  wall of the arena [0, L]^2 (resp. the rest) that were truly found; NaN when the run has
  no such target (a sweep's mean is then over the trials that have one).

A target is *truly found* by a registration within r_s of it that has it as its nearest
target (``true_found``, the loop's early end, ``time_all_found`` and the found rates use
this rule).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: The scalar metrics of a run, in the order of the summary JSON and the sweep columns.
SCALAR_METRICS = ("avg_time", "avg_error", "false_register_pct", "registered", "true_found", "false_registers",
                  "time_per_registration", "time_last_per_registration", "time_all_found", "found_fraction",
                  "duplicates", "wall_band_found_pct", "interior_found_pct")
#: Those that are counts (integers); the rest are floats, NaN where undefined.
INTEGER_METRICS = ("registered", "true_found", "false_registers", "duplicates")

NAN = float("nan")


@dataclass
class Metrics:
    avg_time: float
    avg_error: float
    false_register_pct: float
    registered: int
    true_found: int
    false_registers: int
    time_per_registration: float = NAN
    registrations: list[dict] = field(default_factory=list)
    time_last_per_registration: float = NAN
    time_all_found: float = NAN
    found_fraction: float = NAN
    duplicates: int = 0
    wall_band_found_pct: float = NAN
    interior_found_pct: float = NAN

    def scalars(self) -> dict:
        """The scalar metrics by name (:data:`SCALAR_METRICS`), as plain ints and floats."""
        return {name: (int if name in INTEGER_METRICS else float)(getattr(self, name)) for name in SCALAR_METRICS}


def count_duplicates(points: np.ndarray, targets: np.ndarray, sensing_radius: float) -> int:
    """Registrations ``points`` (K, 2) within r_s of some target that a maximum one-to-one
    matching to ``targets`` (M, 2) (edges where the distance is < r_s) leaves unplaced."""
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    targets = np.asarray(targets, dtype=float).reshape(-1, 2)
    if not len(points) or not len(targets):
        return 0
    from scipy.optimize import linear_sum_assignment

    d = np.linalg.norm(points[:, None, :] - targets[None, :, :], axis=2)
    edge = d < sensing_radius
    near = edge.any(axis=1)
    # A non-edge costs more than all edges together could, so the assignment has as many
    # edges as possible (a maximum matching) and, among those, the least total distance.
    big = 1.0 + sensing_radius * (min(len(points), len(targets)) + 1)
    rows, cols = linear_sum_assignment(np.where(edge, d, big))
    matched = int(np.sum(edge[rows, cols]))
    return int(np.sum(near)) - matched


def compute_metrics(registrations, targets: np.ndarray, sensing_radius: float, elapsed: float | None = None,
                    arena_size: float | None = None) -> Metrics:
    """Metrics of one run from its registrations (objects with time, swarm, x, y), its targets,
    its duration ``elapsed`` and the arena side ``arena_size`` (None: no wall-band split)."""
    targets = np.asarray(targets, dtype=float).reshape(-1, 2)
    n_targets = len(targets)
    rows, intervals, errors, found = [], [], [], set()
    last_time: dict[int, float] = {}
    time_all_found = NAN
    ordered = sorted(registrations, key=lambda r: r.time)
    if n_targets and ordered:  # every registration's distance to every target at once
        where = np.array([[r.x, r.y] for r in ordered], dtype=float)
        distance = np.linalg.norm(targets[None, :, :] - where[:, None, :], axis=2)
        nearest_of = np.argmin(distance, axis=1)
        nearest_distance = distance[np.arange(len(ordered)), nearest_of].tolist()
        nearest_of = nearest_of.tolist()
    for k, reg in enumerate(ordered):
        intervals.append(reg.time - last_time.get(reg.swarm, 0.0))
        last_time[reg.swarm] = reg.time
        if n_targets:
            nearest = nearest_of[k]
            false = bool(nearest_distance[k] >= sensing_radius)
        else:
            false, nearest = True, -1
        if not false:
            errors.append(float(nearest_distance[k]))
            found.add(nearest)
            if len(found) == n_targets and not np.isfinite(time_all_found):
                time_all_found = float(reg.time)
        rows.append({"x": reg.x, "y": reg.y, "swarm": reg.swarm, "time": reg.time, "false": false})
    n = len(rows)
    n_false = sum(r["false"] for r in rows)
    points = np.array([[r["x"], r["y"]] for r in rows], dtype=float).reshape(-1, 2)
    wall_pct = interior_pct = NAN
    if arena_size is not None and n_targets:
        edge_distance = np.minimum(targets, float(arena_size) - targets).min(axis=1)
        in_band = edge_distance < sensing_radius
        hit = np.zeros(n_targets, dtype=bool)
        hit[list(found)] = True
        if in_band.any():
            wall_pct = 100.0 * float(np.mean(hit[in_band]))
        if (~in_band).any():
            interior_pct = 100.0 * float(np.mean(hit[~in_band]))
    return Metrics(
        avg_time=float(np.mean(intervals)) if intervals else NAN,
        avg_error=float(np.mean(errors)) if errors else NAN,
        false_register_pct=100.0 * n_false / n if n else NAN,
        registered=n, true_found=len(found), false_registers=n_false,
        time_per_registration=elapsed / n if n and elapsed is not None else NAN, registrations=rows,
        time_last_per_registration=max(r["time"] for r in rows) / n if n else NAN,
        time_all_found=time_all_found,
        found_fraction=len(found) / n_targets if n_targets else NAN,
        duplicates=count_duplicates(points, targets, sensing_radius),
        wall_band_found_pct=wall_pct, interior_found_pct=interior_pct)

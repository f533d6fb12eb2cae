"""The paper's performance measures (Section 5).

- Average time: for each registration, the time its swarm took since that swarm's
  previous registration (or the start of the run).
- Average error: distance from each non-false registration to the nearest true target.
- False-register percentage: registrations not within r_s of any true target, over all.

The paper's wording ("the average time needed for a swarm to detect and locate a target")
also reads as the whole fleet's time per registration; its Tables 1-2 fall with the number
of swarms as that reading does, so we report it too, as ``time_per_registration``: the
run's duration (up to its end, early if every target was found) over its registrations.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class Metrics:
    avg_time: float
    avg_error: float
    false_register_pct: float
    registered: int
    true_found: int
    false_registers: int
    time_per_registration: float = float("nan")
    registrations: list[dict] = field(default_factory=list)


def compute_metrics(registrations, targets: np.ndarray, sensing_radius: float, elapsed: float | None = None) -> Metrics:
    """Metrics of one run from its registrations (objects with time, swarm, x, y) and its duration."""
    targets = np.asarray(targets, dtype=float).reshape(-1, 2)
    rows, intervals, errors, found = [], [], [], set()
    last_time: dict[int, float] = {}
    for reg in sorted(registrations, key=lambda r: r.time):
        intervals.append(reg.time - last_time.get(reg.swarm, 0.0))
        last_time[reg.swarm] = reg.time
        if len(targets):
            d = np.linalg.norm(targets - np.array([reg.x, reg.y]), axis=1)
            nearest = int(np.argmin(d))
            false = bool(d[nearest] >= sensing_radius)
        else:
            false, nearest = True, -1
        if not false:
            errors.append(float(d[nearest]))
            found.add(nearest)
        rows.append({"x": reg.x, "y": reg.y, "swarm": reg.swarm, "time": reg.time, "false": false})
    n = len(rows)
    n_false = sum(r["false"] for r in rows)
    return Metrics(
        avg_time=float(np.mean(intervals)) if intervals else float("nan"),
        avg_error=float(np.mean(errors)) if errors else float("nan"),
        false_register_pct=100.0 * n_false / n if n else float("nan"),
        registered=n, true_found=len(found), false_registers=n_false,
        time_per_registration=elapsed / n if n and elapsed is not None else float("nan"), registrations=rows)

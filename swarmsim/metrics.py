"""The paper's performance measures (Section 5).

- Average time: for each registration, the time its swarm took since that swarm's
  previous registration (or the start of the run).
- Average error: distance from each non-false registration to the nearest true target.
- False-register percentage: registrations not within r_s of any true target, over all.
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
    registrations: list[dict] = field(default_factory=list)


def compute_metrics(registrations, targets: np.ndarray, sensing_radius: float) -> Metrics:
    """Metrics of one run from its registrations (objects with time, swarm, x, y)."""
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
        registered=n, true_found=len(found), false_registers=n_false, registrations=rows)

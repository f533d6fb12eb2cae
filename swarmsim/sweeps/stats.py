"""Summaries of a sweep's records: means and Student-t confidence intervals."""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

from swarmsim.sweeps.tasks import SUMMARY_METRICS


def mean_ci(values: Iterable[float], confidence: float = 0.95) -> tuple[float, float, int]:
    """(mean, half-width of the Student-t confidence interval, n) of the finite values.

    NaN values (e.g. the average time of a trial with no registration) are left out; the
    half-width is NaN for n < 2 and the mean NaN for n = 0. Sums use math.fsum, so the
    result does not depend on the order of the values.
    """
    xs = [float(v) for v in values if v is not None and math.isfinite(float(v))]
    n = len(xs)
    if n == 0:
        return float("nan"), float("nan"), 0
    mean = math.fsum(xs) / n
    if n < 2:
        return mean, float("nan"), 1
    from scipy.stats import t

    var = math.fsum((x - mean) ** 2 for x in xs) / (n - 1)
    half = float(t.ppf(0.5 + confidence / 2, n - 1)) * math.sqrt(var / n)
    return mean, half, n


def summarize(records: Sequence[Mapping | None], group_by: Sequence[str],
              metrics: Sequence[str] = SUMMARY_METRICS) -> list[dict]:
    """Per configuration (records sharing ``group_by`` values and digest), in first-seen order.

    Each row: the group_by values, digest, ``trials`` (records), ``done`` (recorded),
    ``ok``, ``failed``, then per metric ``<m>_mean``, ``<m>_ci95`` and ``<m>_n`` (the
    finite values used) over the ok trials; plus ``false_register_pct_pooled`` (100 *
    all false registers / all registrations) when those columns are present.
    """
    groups: dict[tuple, list[Mapping | None]] = {}
    heads: dict[tuple, Mapping] = {}
    for rec in records:
        if rec is None:
            continue
        key = (*(rec[k] for k in group_by), rec["digest"])
        groups.setdefault(key, []).append(rec)
        heads.setdefault(key, rec)
    rows = []
    for key, recs in groups.items():
        ok = [r for r in recs if r["status"] == "ok"]
        row: dict[str, Any] = {k: heads[key][k] for k in group_by}
        row.update(digest=key[-1], trials=len(recs), ok=len(ok), failed=len(recs) - len(ok))
        for m in metrics:
            mean, half, n = mean_ci(r.get(m) for r in ok)
            row[f"{m}_mean"], row[f"{m}_ci95"], row[f"{m}_n"] = mean, half, n
        if ok and "false_registers" in ok[0] and "registered" in ok[0]:
            total = sum(int(r["registered"] or 0) for r in ok)
            false = sum(int(r["false_registers"] or 0) for r in ok)
            row["false_register_pct_pooled"] = 100.0 * false / total if total else float("nan")
        rows.append(row)
    return rows


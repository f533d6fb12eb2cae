"""Figures 4, 5 (swarmsim.sweeps.tables._figure), 7 and 10 (swarmsim.sweeps.scaling) on synthetic
summaries: every axis named with its unit, every title and legend inside the figure, and the
asterisk explained. Each check fails on the figures as they were (no units, figure 7's title off
the right edge, "(*)" unexplained)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg

from swarmsim.sweeps.scaling import figure7, figure10
from swarmsim.sweeps.tables import _figure, paper_rows

TIME = "dimensionless time units"
LENGTH = "dimensionless length units"


def _table_summary() -> list[dict]:
    rows = []
    for case in (1, 2):
        for policy in ("divide", "roam"):
            for a in (2, 4, 8, 16, 32) if policy == "roam" else (2, 4, 8, 16):
                rows.append({"case": case, "policy": policy, "agents_per_swarm": a,
                             "avg_time_mean": 2.0 + a / 4, "avg_time_ci95": 0.4,
                             "time_per_registration_mean": 1.0 + a / 8, "time_per_registration_ci95": math.nan,
                             "avg_error_mean": 0.15, "avg_error_ci95": 0.01})
    return rows


def _scaling_summary(rs: float = 3.0, p: float = 0.25) -> dict:
    from swarmsim.analysis.scaling import diameter_upper_bound, optimal_diameter

    D_opt, d_opt = optimal_diameter(rs, p)
    bound = diameter_upper_bound(rs, p)
    rows = []
    for i, D in enumerate(np.linspace(1.0, 1.1 * bound, 12)):
        rows.append({"D": float(D), "T_mean": 20.0 + (D - D_opt) ** 2 / 4, "T_ci95": 4.0, "in_fit": bool(D < bound),
                     "D_search": float(D) + 0.3, "T_capped_mean": 30.0, "undetected": i % 3, "ok": 100})
    return {"rs": rs, "p": p, "field_area": 256.0, "agents": 16, "arena": 20.0, "target_margin": 2.0,
            "trials_per_point": 100, "cap": 300.0, "D_upper": bound, "D_opt_theory": D_opt,
            "d_max_at_opt_theory": d_opt, "tau": 4.2, "D_opt_sim": 10.2, "rows": rows}


FIGURES = {
    "figure4": lambda: _figure(_table_summary(), paper_rows(), 1),
    "figure5": lambda: _figure(_table_summary(), paper_rows(), 2),
    "figure7": lambda: figure7(_scaling_summary()),
    "figure10": lambda: figure10(_scaling_summary()),
}


def _drawn(name):
    fig = FIGURES[name]()
    FigureCanvasAgg(fig)
    fig.canvas.draw()
    return fig, fig.canvas.get_renderer()


def _texts(fig):
    out = [t for t in ([fig._suptitle] if fig._suptitle else []) if t.get_text()]
    for ax in fig.axes:
        out += [t for t in (ax.title, ax._left_title, ax._right_title) if t.get_text()]
    return out


@pytest.mark.parametrize("name", sorted(FIGURES))
def test_every_axis_is_named_with_its_unit(name):
    fig, _ = _drawn(name)
    for ax in fig.axes:
        labelled = [lab for lab in (ax.get_xlabel(), ax.get_ylabel()) if lab]
        assert ax.get_ylabel(), f"{name}: an axis without a y name"
        for lab in labelled:
            unitless = lab.startswith(("agents per swarm", "fraction"))
            assert unitless or TIME in lab or LENGTH in lab, f"{name}: {lab!r} has no unit"
    assert any(ax.get_xlabel() for ax in fig.axes)


@pytest.mark.parametrize("name", sorted(FIGURES))
def test_titles_legends_and_labels_fit_inside_the_figure(name):
    fig, renderer = _drawn(name)
    box = fig.bbox
    assert _texts(fig), f"{name} has no title"
    for text in _texts(fig) + [lg for lg in fig.legends] + [ax.get_legend() for ax in fig.axes if ax.get_legend()]:
        ext = text.get_window_extent(renderer)
        assert box.x0 - 0.5 <= ext.x0 and ext.x1 <= box.x1 + 0.5 and box.y0 - 0.5 <= ext.y0 and ext.y1 <= box.y1 + 0.5, \
            (name, getattr(text, "get_text", lambda: "legend")(), ext, box)
    tight = fig.get_tightbbox(renderer)  # inches
    w, h = fig.get_size_inches()
    assert tight.x0 >= -0.01 and tight.y0 >= -0.01 and tight.x1 <= w + 0.01 and tight.y1 <= h + 0.01, (name, tight)


@pytest.mark.parametrize("name", ["figure4", "figure5"])
def test_the_asterisk_is_explained_in_the_legend(name):
    fig, _ = _drawn(name)
    legends = list(fig.legends) + [ax.get_legend() for ax in fig.axes if ax.get_legend()]
    words = " ".join(t.get_text() for lg in legends for t in [lg.get_title(), *lg.get_texts()])
    assert "(*)" in words and "* = divide-and-conquer" in words

"""SwarmRecording writes a loadable .rrd (checked with the `rerun` CLI; no viewer, no network),
with a y-up arena view whose labels, colours and framing are checked on the blueprint and on what
is logged (captured from RecordingStream.log)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import math

import numpy as np
import pytest
import rerun as rr
import rerun.blueprint as rrb

from swarmsim.ui import recording as recmod
from swarmsim.ui.recording import LABEL_DEPTH, LABEL_HALF_WIDTH, SwarmRecording, contrast_ratio

RERUN = Path(sys.executable).parent / "rerun"

pytestmark = pytest.mark.skipif(not RERUN.exists(), reason="rerun CLI not installed next to the interpreter")


def _rerun(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([str(RERUN), *args], capture_output=True, text=True, timeout=120)


@pytest.fixture(scope="module", autouse=True)
def _no_analytics():
    proc = _rerun("analytics", "disable")
    assert proc.returncode == 0, proc.stderr


def _synthetic_run(path: Path, *, divide: bool, n_targets: int, with_headings: bool) -> None:
    rng = np.random.default_rng(1)
    N, S, L = 8, 2, 20.0
    swarm_of_agent = np.repeat(np.arange(S), N // S)
    regions = np.array([[0.0, 0.0, L / 2, L], [L / 2, 0.0, L, L]]) if divide else None
    targets = rng.uniform(0, L, (n_targets, 2))
    pos = rng.uniform(0, L, (N, 2))
    with SwarmRecording(
        path, L, swarm_of_agent, regions, targets, sensing_radius=3.0, cusum_B=0.1,
        traced_agents=(0, 1, 2), trail_length=10, recording_id="test-run",
    ) as rec:
        for f in range(100):
            t = 0.1 * f
            pos = np.clip(pos + rng.normal(0.0, 0.2, pos.shape), 0.0, L)
            yaw = rng.uniform(-np.pi, np.pi, N) if with_headings else None
            heading = rng.normal(size=(S, 2))
            heading /= np.linalg.norm(heading, axis=1, keepdims=True)
            centre = np.stack([pos[swarm_of_agent == s].mean(axis=0) for s in range(S)])
            locating = np.array([f >= 50, False])
            b = (rng.random(N) < 0.3).astype(np.int8)
            estimate = np.full((S, 2), np.nan)
            estimate[0] = centre[0] + 0.5 if locating[0] else np.nan
            rec.log_frame(t, pos, yaw, heading, centre, locating, b, estimate)
            for k in range(2):
                true = rng.random(N)
                raw = true + rng.normal(0.0, 0.3, N)
                rec.log_sensor(t + 0.05 * k, raw, true + 0.02, b, true)
            if f in (30, 70):
                rec.log_registration(t, *pos[0], swarm=0, false=(f == 70))


@pytest.mark.parametrize(
    "divide,n_targets,with_headings", [(True, 3, True), (False, 0, False)], ids=["divide", "roam-no-targets"]
)
def test_recording_is_valid_rrd(tmp_path, divide, n_targets, with_headings):
    path = tmp_path / "run.rrd"
    _synthetic_run(path, divide=divide, n_targets=n_targets, with_headings=with_headings)
    assert path.exists() and path.stat().st_size > 0

    verify = _rerun("rrd", "verify", str(path))
    assert verify.returncode == 0, verify.stdout + verify.stderr

    stats = _rerun("rrd", "stats", str(path))
    assert stats.returncode == 0, stats.stderr
    expected = [
        "/agents", "/agents/trails", "/agents/detecting", "/swarms/heading", "/swarms/estimate",
        "/registrations", "/arena/walls", "/arena/axes", "/arena/axes/labels", "/swarms/phase", "/key",
    ]
    expected += [f"/sensors/agent{i}/{s}" for i in (0, 1, 2) for s in ("raw", "kalman", "true", "b", "B")]
    if divide:
        expected += ["/arena/regions", "/arena/regions/labels", "/agents/heading"]
    if n_targets:
        expected += ["/targets", "/targets/sensing"]
    for entity in expected:
        assert f"{entity}:" in stats.stdout, f"{entity} missing from rrd stats"
    if not divide:
        assert "/arena/regions:" not in stats.stdout
        assert "/agents/heading:" not in stats.stdout


def test_close_is_idempotent(tmp_path):
    rec = SwarmRecording(tmp_path / "x.rrd", 10.0, np.zeros(3, int), None, np.zeros((0, 2)), 1.0, 0.1)
    rec.log_sensor(0.0, np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3))
    rec.close()
    rec.close()
    assert _rerun("rrd", "verify", str(tmp_path / "x.rrd")).returncode == 0


# --------------------------------------------------------------------------
# what the viewer shows: blueprint and logged data
# --------------------------------------------------------------------------
def _views(node):
    if isinstance(node, rrb.View):
        yield node
        return
    for child in getattr(node, "contents", []):
        yield from _views(child)


def _vec(batch) -> np.ndarray:
    return np.array(batch.as_arrow_array().to_pylist(), dtype=np.float64)


def _rgb(batch) -> list[tuple[int, int, int]]:
    return [((c >> 24) & 255, (c >> 16) & 255, (c >> 8) & 255) for c in batch.as_arrow_array().to_pylist()]


@pytest.fixture
def logged(monkeypatch):
    """Every (entity, archetype) SwarmRecording logs, in order."""
    calls: list[tuple[str, object]] = []
    real = rr.RecordingStream.log

    def spy(self, entity_path, *entities, **kwargs):
        calls.extend((str(entity_path), e) for e in entities)
        return real(self, entity_path, *entities, **kwargs)

    monkeypatch.setattr(rr.RecordingStream, "log", spy)
    return calls


def _last(calls, entity: str):
    found = [a for e, a in calls if e == entity]
    assert found, f"{entity} never logged"
    return found[-1]


def _grid_regions(L: float, n: int) -> np.ndarray:
    """Divide-and-conquer rectangles as the controller makes them (rows <= cols), lower-left first."""
    rows = max(d for d in range(1, math.isqrt(n) + 1) if n % d == 0)
    cols = n // rows
    w, h = L / cols, L / rows
    return np.array([[c * w, r * h, (c + 1) * w, (r + 1) * h] for r in range(rows) for c in range(cols)])


def _default_like(path: Path, n_swarms: int = 4, L: float = 20.0, divide: bool = True) -> SwarmRecording:
    swarm_of_agent = np.repeat(np.arange(n_swarms), 8)
    rng = np.random.default_rng(0)
    rec = SwarmRecording(path, L, swarm_of_agent, _grid_regions(L, n_swarms) if divide else None,
                         rng.uniform(1, L - 1, (20, 2)), 1.0, 0.1, wall_thickness=0.2, agent_radius=0.1)
    n = swarm_of_agent.size
    pos = rng.uniform(0, L, (n, 2))
    heading = np.tile([[1.0, 0.0]], (n_swarms, 1))
    centre = np.stack([pos[swarm_of_agent == s].mean(axis=0) for s in range(n_swarms)])
    locating = np.arange(n_swarms) == 1
    est = np.where(locating[:, None], centre, np.nan)
    rec.log_frame(1.0, pos, rng.uniform(-3, 3, n), heading, centre, locating, np.ones(n), est)
    rec.log_registration(1.0, 3.0, 4.0, 0, False)
    rec.log_registration(1.0, 5.0, 6.0, 1, True)
    return rec


def test_arena_view_is_top_down_with_y_up(tmp_path):
    """Catches Rerun's 2-D view (y down), an eye below the arena or tilted, and a mirrored picture."""
    rec = _default_like(tmp_path / "a.rrd")
    rec.close()
    views = list(_views(rec.blueprint.root_container))
    assert not [v for v in views if isinstance(v, rrb.Spatial2DView)], "a 2-D view draws y down"
    (arena,) = [v for v in views if isinstance(v, rrb.Spatial3DView)]
    eye = arena.properties["EyeControls3D"]
    pos, target, up = _vec(eye.position)[0], _vec(eye.look_target)[0], _vec(eye.eye_up)[0]
    forward = (target - pos) / np.linalg.norm(target - pos)
    np.testing.assert_allclose(forward, [0, 0, -1], atol=1e-9)  # straight down onto z = 0
    np.testing.assert_allclose(up, [0, 1, 0])  # +y up the screen
    np.testing.assert_allclose(np.cross(forward, up), [1, 0, 0], atol=1e-9)  # +x to the right, not mirrored


@pytest.mark.parametrize("n_swarms,L", [(4, 20.0), (16, 20.0), (32, 40.0)])
def test_view_frames_walls_and_every_label(tmp_path, logged, n_swarms, L):
    """The picture (55 degree eye, VIEW_ASPECT) holds the walls, the axis labels and the phase
    column; catches a view clipped at [0, L], like the old 2-D bounds."""
    rec = _default_like(tmp_path / "a.rrd", n_swarms=n_swarms, L=L)
    rec.close()
    (arena,) = [v for v in _views(rec.blueprint.root_container) if isinstance(v, rrb.Spatial3DView)]
    eye = arena.properties["EyeControls3D"]
    pos, target = _vec(eye.position)[0], _vec(eye.look_target)[0]
    half_h = (pos[2] - target[2]) * math.tan(0.5 * recmod.EYE_FOV_Y)
    half_w = recmod.VIEW_ASPECT * half_h
    w, u = 0.2, L / 20.0
    must_show = [np.array([[-w, -w], [L + w, L + w]])]
    must_show.append(_vec(_last(logged, "arena/axes/labels").positions)[:, :2] + [[0, -LABEL_DEPTH * u]])
    must_show.append(_vec(_last(logged, "swarms/phase").positions)[:, :2] + [[0, -LABEL_DEPTH * u]])
    pts = np.concatenate(must_show)
    assert np.all(np.abs(pts[:, 0] - target[0]) < half_w), pts[np.abs(pts[:, 0] - target[0]) >= half_w]
    assert np.all(np.abs(pts[:, 1] - target[1]) < half_h), pts[np.abs(pts[:, 1] - target[1]) >= half_h]
    names = _last(logged, "arena/axes/labels").labels.as_arrow_array().to_pylist()
    assert "x (dimensionless length units)" in names and "y (dimensionless length units)" in names


def test_positions_are_logged_at_true_arena_coordinates(tmp_path, logged):
    """Hovering shows what was logged: x, y as given (catches y flipped in the data)."""
    rec = SwarmRecording(tmp_path / "p.rrd", 20.0, np.zeros(2, int), None, np.array([[3.0, 17.0]]), 1.0, 0.1)
    pos = np.array([[1.0, 19.0], [4.5, 2.5]])
    rec.log_frame(0.0, pos, None, np.array([[0.0, 1.0]]), pos.mean(axis=0, keepdims=True), np.array([False]),
                  np.zeros(2), np.full((1, 2), np.nan))
    rec.close()
    np.testing.assert_allclose(_vec(_last(logged, "agents").positions)[:, :2], pos, atol=1e-6)
    np.testing.assert_allclose(_vec(_last(logged, "agents").positions)[:, 2], 0.0)
    np.testing.assert_allclose(_vec(_last(logged, "targets").positions)[:, :2], [[3.0, 17.0]], atol=1e-6)


@pytest.mark.parametrize("n_swarms,L", [(2, 20.0), (4, 20.0), (8, 20.0), (4, 40.0), (16, 20.0)])
def test_region_labels_lie_inside_their_regions(tmp_path, logged, n_swarms, L):
    """Each label's box (centred under its anchor, LABEL_DEPTH deep) inside its own region; catches
    Boxes2D's labels on the region's border and labels outside the arena."""
    rec = _default_like(tmp_path / "r.rrd", n_swarms=n_swarms, L=L)
    rec.close()
    labels = _last(logged, "arena/regions/labels")
    anchors = _vec(labels.positions)[:, :2]
    names = labels.labels.as_arrow_array().to_pylist()
    regions = _grid_regions(L, n_swarms)
    u = L / 20.0
    assert names == [f"swarm {k}" for k in range(n_swarms)]
    for k, ((x, y), (x0, y0, x1, y1)) in enumerate(zip(anchors, regions)):
        inset = min(LABEL_HALF_WIDTH * u, 0.5 * (x1 - x0))
        assert x0 + inset <= x <= x1 - inset, (k, x, (x0, x1))
        assert y0 + LABEL_DEPTH * u <= y <= y1, (k, y, (y0, y1))
    assert _rgb(labels.colors) == [tuple(c) for c in recmod.swarm_colors(n_swarms)]


def test_every_colour_stands_out_on_the_dark_background(tmp_path, logged):
    """WCAG contrast >= 3 (non-text graphics) against the backgrounds the blueprint sets, for every
    colour logged in the arena and every series; catches the near-black Kalman line and targets."""
    rec = _default_like(tmp_path / "c.rrd", n_swarms=9)
    rec.log_sensor(0.0, np.zeros(72), np.zeros(72), np.zeros(72), np.zeros(72))
    rec.close()
    views = list(_views(rec.blueprint.root_container))
    (arena,) = [v for v in views if isinstance(v, rrb.Spatial3DView)]
    plots = [v for v in views if isinstance(v, rrb.TimeSeriesView)]
    assert len(plots) == 3
    arena_bg = _rgb(arena.properties["Background"].color)[0]
    plot_bgs = {_rgb(v.properties["PlotBackground"].color)[0] for v in plots}
    assert len(plot_bgs) == 1
    (plot_bg,) = plot_bgs
    checked = 0
    for entity, arch in logged:
        colors = getattr(arch, "colors", None)
        if colors is None or entity == "key":
            continue
        bg = plot_bg if entity.startswith("sensors/") else arena_bg
        for c in set(_rgb(colors)):
            assert contrast_ratio(c, bg) >= 3.0, f"{entity}: {c} on {bg} has contrast {contrast_ratio(c, bg):.2f}"
            checked += 1
    assert checked > 20
    series = {e for e, a in logged if e.startswith("sensors/") and getattr(a, "colors", None) is not None}
    assert series == {f"sensors/agent{i}/{s}" for i in (0, 1, 2) for s in ("raw", "kalman", "true", "b", "B")}


def test_contrast_ratio_reference_values():
    assert contrast_ratio((0, 0, 0), (255, 255, 255)) == pytest.approx(21.0)
    assert contrast_ratio((30, 30, 30), recmod.PLOT_BACKGROUND) < 1.5  # the old Kalman colour fails
    assert contrast_ratio((20, 20, 20), recmod.ARENA_BACKGROUND) < 1.5  # the old target colour fails


def test_plots_have_no_legend_and_the_key_names_every_series(tmp_path, logged):
    """Rerun draws a plot legend over the data; the key panel names the series instead."""
    rec = _default_like(tmp_path / "k.rrd")
    rec.close()
    views = list(_views(rec.blueprint.root_container))
    plots = [v for v in views if isinstance(v, rrb.TimeSeriesView)]
    assert plots and all(v.properties["PlotLegend"].visible.as_arrow_array().to_pylist() == [False] for v in plots)
    assert all("time" in str(v.name) for v in plots)
    assert [v for v in views if isinstance(v, rrb.TextDocumentView) and str(v.origin) == "/key"]
    key = _last(logged, "key").text.as_arrow_array().to_pylist()[0]
    for words in ("raw reading", "Kalman", "true signal", "CUSUM b", "B = 0.1", "dimensionless time units",
                  "dimensionless length units", "target", "registration"):
        assert words in key, words
    # No label on anything that moves inside the arena (swarm headings, agents, estimates).
    for entity in ("swarms/heading", "agents", "agents/heading", "swarms/estimate"):
        for arch in (a for e, a in logged if e == entity):
            shown = getattr(arch, "show_labels", None)
            has = getattr(arch, "labels", None)
            assert has is None or (shown is not None and shown.as_arrow_array().to_pylist() == [False]), entity

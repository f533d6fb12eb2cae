"""Rerun (``.rrd``) recording of one swarm-search simulation run.

One :class:`SwarmRecording` writes one run to one ``.rrd`` file, viewable with
``rerun FILE.rrd``.  The file carries a default blueprint: a top-down view of the arena
(walls, divide regions, targets with sensing circles, agents, trails, swarm headings,
estimates ȳ and registrations, as in the paper's Figure 2) beside one time-series
panel per traced agent (raw reading, Kalman output, true signal, CUSUM status ``b``
and the threshold ``B``, as in the paper's Figure 1) and a key to both.

The arena is y-up, like the paper's figures.  Rerun's 2-D views always point y down, so the
arena is a *3-D* view (``Spatial3DView``): everything lies in the plane z ≈ 0 at its true
(x, y), and the eye (``EyeControls3D``) sits straight above the arena looking down with
``eye_up = +y``.  Rerun 0.41 has no orthographic eye, but a plane seen square-on through a
perspective camera is only scaled, so the picture is an undistorted map; hovering anything
shows its true arena coordinates.  The 3-D view has no draw order: layers are separated by
hundredths of a unit in z (``_Z``; agents at exactly z = 0).

Rerun draws a label centred under its anchor point, on an opaque box.  So labels never sit
on moving things: axis ticks, axis names and each swarm's phase ("S0 searching") are drawn
outside the walls, and each region's name sits in the corner of its region farthest from the arena centre.  The plots
show no legend (Rerun draws it over the data); the key panel names every series instead.

Practice follows the Rerun examples (rerun-sdk 0.41):

* an explicit ``rr.RecordingStream`` (never the global one), ``.save()`` with the
  default blueprint called before anything is logged;
* things that never change are logged once with ``static=True``;
* the bulk scalar series go through ``send_columns`` in buffered batches;
* one timeline, ``sim_time``, a *duration* timeline: one second of it is one dimensionless
  time unit of the simulation (the viewer prints it as "s").

Entity tree (positions are (x, y, z) with z the layer, see ``_Z``)::

    arena/walls             Boxes3D, solid, static
    arena/axes              LineStrips3D tick marks, static
    arena/axes/labels       Points3D tick values and axis names (labels only), static
    arena/regions           Boxes3D outlines, static (only under 'divide')
    arena/regions/labels    Points3D "swarm k" inside region k, static
    targets                 Points3D, static
    targets/sensing         LineStrips3D circles of the sensing radius, static
    agents                  Points3D coloured by swarm, radius agent_radius
    agents/locating         white ring behind the agents of swarms in the locating phase
    agents/detecting        yellow halo behind agents with CUSUM status b = 1
    agents/heading          Arrows3D (only when headings are given)
    agents/trails           LineStrips3D, last `trail_length` positions per agent
    swarms/heading          Arrows3D from each swarm centre
    swarms/phase            Points3D outside the arena labelled "S<k> searching|locating"
    swarms/estimate         Points3D of ȳ for locating swarms (Clear when none)
    registrations           LineStrips3D crosses (red = false register), growing set
    sensors/agent{i}/{raw,kalman,true,b,B}   scalar series
    key                     TextDocument (markdown) naming every colour, static
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

# The SDK's own log lines (its file writer's error when the disk fills) would follow the one
# line a failed recording gets (run_with_recording turns the failure into an OSError naming the
# file); a RUST_LOG the user set wins.
os.environ.setdefault("RUST_LOG", "re_sdk=off")

import rerun as rr  # noqa: E402
import rerun.blueprint as rrb  # noqa: E402

__all__ = ["SwarmRecording", "SWARM_PALETTE", "swarm_colors", "contrast_ratio"]

TIMELINE = "sim_time"

# Qualitative palette (Tableau-10 without its red, which is reserved for false registers).
SWARM_PALETTE = np.array(
    [
        [31, 119, 180],  # blue
        [255, 127, 14],  # orange
        [44, 160, 44],  # green
        [148, 103, 189],  # purple
        [23, 190, 207],  # cyan
        [140, 86, 75],  # brown
        [227, 119, 194],  # pink
        [188, 189, 34],  # olive
        [127, 127, 127],  # grey
    ],
    dtype=np.uint8,
)
# Backgrounds, set in the blueprint (not left to the theme), so the contrast of every colour
# against them is known: see contrast_ratio and tests/test_recording.py.
ARENA_BACKGROUND = (14, 16, 20)
PLOT_BACKGROUND = (14, 16, 20)
GRID_COLOR = (255, 255, 255, 28)

FALSE_REGISTER_COLOR = (255, 60, 60)
DETECT_COLOR = (255, 225, 40)
LOCATING_RING_COLOR = (255, 255, 255)
WALL_COLOR = (110, 116, 130)  # models/arena.xml material "wall", lightened for the dark background
TARGET_COLOR = (255, 255, 255)
SENSING_CIRCLE_COLOR = (150, 150, 150)
AXIS_COLOR = (170, 170, 170)

# Figure-1 series (the raw reading is drawn in the agent's swarm colour).
KALMAN_COLOR = (255, 255, 255)
TRUE_SIGNAL_COLOR = (255, 200, 40)
CUSUM_COLOR = (255, 70, 70)
THRESHOLD_COLOR = (120, 150, 255)

LENGTH_UNIT = "dimensionless length units"
TIME_UNIT = "dimensionless time units"

# Layer heights (the 3-D view has no draw order; the eye looks down from +z).
_Z = {
    "walls": -0.10, "regions": -0.09, "axes": -0.09, "sensing": -0.08, "trails": -0.07, "targets": -0.06,
    "detecting": -0.05, "locating": -0.04, "agents": 0.0, "agent_heading": 0.01, "swarm_heading": 0.02,
    "estimate": 0.03, "registrations": 0.04,
}
# Rerun's default eye field of view (re_view_spatial::Eye::DEFAULT_FOV_Y); EyeControls3D cannot set it.
EYE_FOV_Y = math.radians(55.0)
# The arena view's width / height that the eye is framed for (the default layout on a 16:10 or
# 16:9 screen gives 1.1-1.2; narrower windows lose a little of the right-hand margin first).
VIEW_ASPECT = 1.1

# A label's box, in units of L/20 in the default layout: Rerun centres it under its anchor, from
# 5 points below it down to about 30 points (a short label such as "swarm 0" is ~70 points wide).
LABEL_HALF_WIDTH = 1.0
LABEL_DEPTH = 0.8

SENSOR_FLUSH_EVERY = 200
CIRCLE_SEGMENTS = 48


def swarm_colors(n_swarms: int) -> np.ndarray:
    """(S, 3) uint8 colour per swarm, deterministic (palette cycled)."""
    return SWARM_PALETTE[np.arange(n_swarms) % len(SWARM_PALETTE)]


def _luminance(rgb) -> float:
    c = np.asarray(rgb[:3], dtype=np.float64) / 255.0
    lin = np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)
    return float(lin @ [0.2126, 0.7152, 0.0722])


def contrast_ratio(a, b) -> float:
    """WCAG 2 contrast ratio of two sRGB colours (1 = none, 21 = black on white)."""
    la, lb = sorted((_luminance(a), _luminance(b)), reverse=True)
    return (la + 0.05) / (lb + 0.05)


def _xyz(xy: np.ndarray, z: float) -> np.ndarray:
    """(..., 2) -> (..., 3) float32 at height z."""
    xy = np.asarray(xy, dtype=np.float32)
    return np.concatenate([xy, np.full(xy.shape[:-1] + (1,), z, dtype=np.float32)], axis=-1)


def _circle_strips(centres: np.ndarray, radius: float, segments: int = CIRCLE_SEGMENTS) -> np.ndarray:
    """(M, segments+1, 2) closed circles."""
    a = np.linspace(0.0, 2.0 * np.pi, segments + 1)
    ring = radius * np.stack([np.cos(a), np.sin(a)], axis=1)
    return (centres[:, None, :] + ring[None, :, :]).astype(np.float32)


class SwarmRecording:
    """Log one simulation run to an ``.rrd`` file (see the module docstring)."""

    def __init__(
        self,
        path: str | os.PathLike,
        arena_size: float,
        swarm_of_agent: np.ndarray,
        regions: np.ndarray | None,
        targets: np.ndarray,
        sensing_radius: float,
        cusum_B: float,
        traced_agents: Sequence[int] = (0, 1, 2),
        trail_length: int = 20,
        wall_thickness: float = 0.2,
        agent_radius: float = 0.1,
        recording_id: str | None = None,
    ) -> None:
        self.path = Path(path)
        self.arena_size = float(arena_size)
        self.swarm_of_agent = np.asarray(swarm_of_agent, dtype=np.int64).reshape(-1)
        self.n_agents = int(self.swarm_of_agent.size)
        self.n_swarms = int(self.swarm_of_agent.max()) + 1 if self.n_agents else 0
        if regions is not None:
            regions = np.asarray(regions, dtype=np.float64).reshape(-1, 4)
            self.n_swarms = max(self.n_swarms, regions.shape[0])
        self.regions = regions
        self.targets = np.asarray(targets, dtype=np.float64).reshape(-1, 2)
        self.sensing_radius = float(sensing_radius)
        self.cusum_B = float(cusum_B)
        self.traced_agents = np.array(
            sorted({int(i) for i in traced_agents if 0 <= int(i) < self.n_agents}), dtype=np.int64
        )
        self.trail_length = max(int(trail_length), 1)
        self.wall_thickness = float(wall_thickness)
        self.agent_radius = float(agent_radius)

        self.swarm_color = swarm_colors(self.n_swarms)
        self.agent_color = self.swarm_color[self.swarm_of_agent] if self.n_agents else np.zeros((0, 3), np.uint8)
        self._swarm_ids = np.arange(self.n_swarms)
        self._heading_len = max(0.075 * self.arena_size, 6.0 * self.agent_radius)
        self._cross_half = 2.5 * self.agent_radius
        # Labels have a fixed size on screen; margins and offsets are in units of L/20, the
        # default arena (about 40 screen points per unit in the default layout).
        self._u = self.arena_size / 20.0

        # Trail ring buffer: (trail_length, N, 2); _trail_next is the slot written next.
        self._trail = np.zeros((self.trail_length, self.n_agents, 2), dtype=np.float32)
        self._trail_next = 0
        self._trail_count = 0

        # Sensor buffer (only traced agents), flushed with send_columns.
        k = self.traced_agents.size
        self._s_cap = SENSOR_FLUSH_EVERY
        self._s_t = np.empty(self._s_cap, dtype=np.float64)
        self._s_raw = np.empty((self._s_cap, k), dtype=np.float64)
        self._s_kal = np.empty((self._s_cap, k), dtype=np.float64)
        self._s_b = np.empty((self._s_cap, k), dtype=np.float64)
        self._s_true = np.empty((self._s_cap, k), dtype=np.float64)
        self._s_n = 0

        # Registrations: accumulated crosses, two segments each.
        self._reg_strips: list[np.ndarray] = []
        self._reg_colors: list[tuple[int, int, int]] = []

        self._closed = False
        self.rec = rr.RecordingStream(application_id="swarmsim", recording_id=recording_id)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.blueprint = self._blueprint()
        self.rec.save(self.path, default_blueprint=self.blueprint)  # before any log call
        self._log_static()

    # ------------------------------------------------------------------ layout
    def view_rect(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) the arena view is framed on: walls, axis labels and the
        phase column right of the arena."""
        L, w, u = self.arena_size, self.wall_thickness, self._u
        return (-w - 2.0 * u, -w - 2.4 * u, L + w + 4.6 * u, L + w + 1.7 * u)

    def phase_anchors(self) -> np.ndarray:
        """(S, 2) anchor of each swarm's phase label, a column right of the east wall (closer
        together when many swarms would run it below the arena's bottom)."""
        L, w, u = self.arena_size, self.wall_thickness, self._u
        k = np.arange(self.n_swarms)
        top, bottom = L - 0.3 * u, -w - 1.0 * u
        step = min(1.4 * u, (top - bottom) / max(self.n_swarms - 1, 1))
        return np.stack([np.full(k.shape, L + w + 2.3 * u), top - step * k], axis=1)

    def region_label_anchors(self) -> np.ndarray:
        """(R, 2) anchor of each region's label, in the region's corner farthest from the arena
        centre (the corner agents visit least), inset so that the label box Rerun hangs below
        its anchor (about LABEL_HALF_WIDTH either side, LABEL_DEPTH down) stays in the region."""
        if self.regions is None:
            return np.zeros((0, 2))
        reg, u, c = self.regions, self._u, 0.5 * self.arena_size
        lo, hi = reg[:, :2], reg[:, 2:]
        right = (lo[:, 0] + hi[:, 0]) / 2 > c
        top = (lo[:, 1] + hi[:, 1]) / 2 > c
        dx, top_in, bottom_in = (LABEL_HALF_WIDTH + 0.3) * u, 0.15 * u, (LABEL_DEPTH + 0.15) * u
        x = np.where(right, hi[:, 0] - dx, lo[:, 0] + dx)
        y = np.where(top, hi[:, 1] - top_in, lo[:, 1] + bottom_in)
        # A region too small for the inset: its centre.
        x = np.where(hi[:, 0] - lo[:, 0] > 2 * dx, x, 0.5 * (lo[:, 0] + hi[:, 0]))
        y = np.where(hi[:, 1] - lo[:, 1] > top_in + bottom_in, y, 0.5 * (lo[:, 1] + hi[:, 1]) + 0.5 * LABEL_DEPTH * u)
        return np.stack([x, y], axis=1)

    def _eye(self) -> rrb.EyeControls3D:
        x0, y0, x1, y1 = self.view_rect()
        half_h = 0.5 * max(y1 - y0, (x1 - x0) / VIEW_ASPECT)
        height = half_h / math.tan(0.5 * EYE_FOV_Y)
        cx, cy = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
        return rrb.EyeControls3D(
            kind=rrb.Eye3DKind.Orbital,
            position=(cx, cy, height),
            look_target=(cx, cy, 0.0),
            eye_up=(0.0, 1.0, 0.0),
        )

    def _blueprint(self) -> rrb.Blueprint:
        arena = rrb.Spatial3DView(
            name=f"Arena, top-down, y up (x, y in {LENGTH_UNIT})",
            origin="/",
            contents=["+ /arena/**", "+ /targets/**", "+ /agents/**", "+ /swarms/**", "+ /registrations/**"],
            background=rrb.Background(kind=rrb.BackgroundKind.SolidColor, color=ARENA_BACKGROUND),
            line_grid=rrb.LineGrid3D(visible=False),
            spatial_information=rrb.SpatialInformation.from_fields(show_axes=False, show_bounding_box=False),
            eye_controls=self._eye(),
        )
        key = rrb.TextDocumentView(name="Key", origin="/key")
        if self.traced_agents.size == 0:
            return rrb.Blueprint(rrb.Horizontal(arena, key, column_shares=[3, 1]), collapse_panels=True)
        series = [
            rrb.TimeSeriesView(
                name=f"Agent {i}: reading, Kalman, b vs time (Fig. 1)",
                origin=f"/sensors/agent{i}",
                plot_legend=rrb.PlotLegend(visible=False),
                background=rrb.archetypes.PlotBackground(color=PLOT_BACKGROUND, show_grid=True),
            )
            for i in self.traced_agents
        ]
        return rrb.Blueprint(
            rrb.Horizontal(
                arena,
                rrb.Vertical(*series, key, row_shares=[3] * len(series) + [2.5]),
                column_shares=[3, 2],
            ),
            collapse_panels=True,
        )

    def _key_markdown(self) -> str:
        traced = ", ".join(str(i) for i in self.traced_agents) or "none"
        return "\n".join([
            f"**Plots** (paper Fig. 1), agents {traced}: x = simulation time in {TIME_UNIT} (shown as s); "
            "y = sensor signal (dimensionless) and CUSUM status b (0 or 1).  ",
            "dots: raw reading (swarm colour) · white: Kalman output · yellow: true signal · "
            f"red steps: CUSUM b · blue: threshold B = {self.cusum_B:g}",
            "",
            f"**Arena** (paper Fig. 2): x, y in {LENGTH_UNIT}, y up.  ",
            "dots: agents by swarm, with trails · thick arrows: swarm headings · white ring: swarm locating · "
            "yellow halo: b = 1 · large dot: estimate ȳ · white dot in grey circle: target and its sensing "
            "radius · cross: registration (red: false) · right of the arena: each swarm's phase",
        ])

    def _log_static(self) -> None:
        rec, L, w, u = self.rec, self.arena_size, self.wall_thickness, self._u
        # Walls just outside [0, L]^2, as in models/arena.xml (south/north span the corners).
        mins = np.array([[-w, -w], [-w, L], [-w, 0.0], [L, 0.0]])
        maxs = np.array([[L + w, 0.0], [L + w, L + w], [0.0, L], [L + w, L]])
        if w > 0:
            rec.log(
                "arena/walls",
                rr.Boxes3D(
                    centers=_xyz(0.5 * (mins + maxs), _Z["walls"]),
                    half_sizes=_xyz(0.5 * (maxs - mins), 0.0),
                    colors=WALL_COLOR,
                    fill_mode="solid",
                ),
                static=True,
            )

        # Axes: ticks every L/4 under the south wall and left of the west wall, and the axis names.
        ticks = np.linspace(0.0, L, 5)
        tick = 0.35 * u
        x_marks = [[[t, -w], [t, -w - tick]] for t in ticks]
        y_marks = [[[-w, t], [-w - tick, t]] for t in ticks]
        rec.log(
            "arena/axes",
            rr.LineStrips3D(_xyz(np.array(x_marks + y_marks), _Z["axes"]), colors=AXIS_COLOR, radii=-1.0),
            static=True,
        )
        label_xy = [[t, -w - tick - 0.1 * u] for t in ticks]  # hangs below its anchor
        label_xy += [[-w - tick - 0.9 * u, t + 0.35 * u] for t in ticks]  # centred on the tick
        label_xy += [[0.5 * L, -w - 1.35 * u], [2.0 * u, L + w + 1.55 * u]]
        labels = [f"{t:g}" for t in ticks] * 2 + [f"x ({LENGTH_UNIT})", f"y ({LENGTH_UNIT})"]
        rec.log(
            "arena/axes/labels",
            rr.Points3D(_xyz(np.array(label_xy), _Z["axes"]), radii=0.0, colors=AXIS_COLOR, labels=labels,
                        show_labels=True),
            static=True,
        )

        if self.regions is not None and len(self.regions):
            reg = self.regions
            colors = self.swarm_color[: len(reg)]
            rec.log(
                "arena/regions",
                rr.Boxes3D(
                    centers=_xyz(0.5 * (reg[:, :2] + reg[:, 2:]), _Z["regions"]),
                    half_sizes=_xyz(0.5 * (reg[:, 2:] - reg[:, :2]), 0.0),
                    colors=colors,
                    radii=-1.5,  # UI points
                    fill_mode="majorwireframe",
                ),
                static=True,
            )
            rec.log(
                "arena/regions/labels",
                rr.Points3D(
                    _xyz(self.region_label_anchors(), _Z["regions"]),
                    radii=0.0,
                    colors=colors,
                    labels=[f"swarm {s}" for s in range(len(reg))],
                    show_labels=True,
                ),
                static=True,
            )

        if len(self.targets):
            rec.log(
                "targets",
                rr.Points3D(
                    _xyz(self.targets, _Z["targets"]),
                    radii=1.2 * self.agent_radius,
                    colors=TARGET_COLOR,
                    labels=[f"T{j}" for j in range(len(self.targets))],
                    show_labels=False,
                ),
                static=True,
            )
            rec.log(
                "targets/sensing",
                rr.LineStrips3D(
                    _xyz(_circle_strips(self.targets, self.sensing_radius), _Z["sensing"]),
                    radii=-1.0,
                    colors=SENSING_CIRCLE_COLOR,
                ),
                static=True,
            )

        rec.log("key", rr.TextDocument(self._key_markdown(), media_type=rr.MediaType.MARKDOWN), static=True)

        # Styling of the Figure-1 series.
        for i in self.traced_agents:
            base = f"sensors/agent{i}"
            c = self.agent_color[i]
            rec.log(f"{base}/raw", rr.SeriesPoints(colors=c, names="raw reading", markers="circle", marker_sizes=1.5), static=True)
            rec.log(f"{base}/kalman", rr.SeriesLines(colors=KALMAN_COLOR, names="Kalman", widths=1.0), static=True)
            rec.log(f"{base}/true", rr.SeriesLines(colors=TRUE_SIGNAL_COLOR, names="true signal", widths=2.0), static=True)
            rec.log(
                f"{base}/b",
                rr.SeriesLines(colors=CUSUM_COLOR, names="CUSUM b", widths=2.5, interpolation_mode="StepAfter"),
                static=True,
            )
            rec.log(f"{base}/B", rr.SeriesLines(colors=THRESHOLD_COLOR, names=f"B = {self.cusum_B:g}", widths=1.0), static=True)

    # ------------------------------------------------------------------ per frame
    def _push_trail(self, positions: np.ndarray) -> np.ndarray:
        self._trail[self._trail_next] = positions
        self._trail_next = (self._trail_next + 1) % self.trail_length
        self._trail_count = min(self._trail_count + 1, self.trail_length)
        k = self._trail_count
        order = (self._trail_next - k + np.arange(k)) % self.trail_length  # oldest -> newest
        return np.ascontiguousarray(self._trail[order].transpose(1, 0, 2))  # (N, k, 2)

    def log_frame(
        self,
        t: float,
        positions: np.ndarray,
        headings: np.ndarray | None,
        swarm_heading: np.ndarray,
        swarm_centre: np.ndarray,
        locating: np.ndarray,
        status_b: np.ndarray,
        estimate: np.ndarray,
    ) -> None:
        rec, r = self.rec, self.agent_radius
        pos = np.asarray(positions, dtype=np.float32).reshape(self.n_agents, 2)
        locating = np.asarray(locating, dtype=bool).reshape(-1)
        b = np.asarray(status_b).reshape(-1) > 0.5
        rec.set_time(TIMELINE, duration=float(t))

        rec.log("agents", rr.Points3D(_xyz(pos, _Z["agents"]), radii=r, colors=self.agent_color))
        agent_locating = locating[self.swarm_of_agent] if self.n_agents else np.zeros(0, bool)
        rec.log(
            "agents/locating",
            rr.Points3D(_xyz(pos[agent_locating], _Z["locating"]), radii=1.35 * r, colors=LOCATING_RING_COLOR),
        )
        rec.log("agents/detecting", rr.Points3D(_xyz(pos[b], _Z["detecting"]), radii=1.8 * r, colors=DETECT_COLOR))
        if headings is not None:
            yaw = np.asarray(headings, dtype=np.float32).reshape(-1)
            vec = (2.5 * r) * np.stack([np.cos(yaw), np.sin(yaw)], axis=1)
            rec.log(
                "agents/heading",
                rr.Arrows3D(origins=_xyz(pos, _Z["agent_heading"]), vectors=_xyz(vec, 0.0),
                            colors=self.agent_color, radii=-1.0),
            )
        rec.log(
            "agents/trails",
            rr.LineStrips3D(_xyz(self._push_trail(pos), _Z["trails"]), colors=self.agent_color, radii=-1.0),
        )

        centre = np.asarray(swarm_centre, dtype=np.float32).reshape(-1, 2)
        head = np.asarray(swarm_heading, dtype=np.float32).reshape(-1, 2)
        s = centre.shape[0]
        rec.log(
            "swarms/heading",
            rr.Arrows3D(
                origins=_xyz(centre, _Z["swarm_heading"]),
                vectors=_xyz(self._heading_len * head, 0.0),
                colors=self.swarm_color[:s],
                radii=-3.0,
            ),
        )
        rec.log(
            "swarms/phase",
            rr.Points3D(
                _xyz(self.phase_anchors()[:s], _Z["agents"]),
                radii=-4.0,
                colors=self.swarm_color[:s],
                labels=[f"S{k} {'locating' if locating[k] else 'searching'}" for k in range(s)],
                show_labels=True,
            ),
        )

        est = np.asarray(estimate, dtype=np.float64).reshape(-1, 2)
        show = locating[: est.shape[0]] & np.isfinite(est).all(axis=1)
        if show.any():
            ids = np.flatnonzero(show)
            rec.log(
                "swarms/estimate",
                rr.Points3D(
                    _xyz(est[ids], _Z["estimate"]),
                    radii=2.0 * r,
                    colors=self.swarm_color[ids],
                    labels=[f"ȳ{k}" for k in ids],
                    show_labels=False,
                ),
            )
        else:
            rec.log("swarms/estimate", rr.Clear(recursive=False))

    # ------------------------------------------------------------------ sensors
    def log_sensor(
        self, t: float, raw: np.ndarray, kalman: np.ndarray, status_b: np.ndarray, true_signal: np.ndarray
    ) -> None:
        """(N,) arrays each sensing step; only traced agents kept, buffered, and flushed with
        send_columns every ~200 calls and at close."""
        if self.traced_agents.size == 0:
            return
        n, idx = self._s_n, self.traced_agents
        self._s_t[n] = t
        self._s_raw[n] = np.asarray(raw, dtype=np.float64)[idx]
        self._s_kal[n] = np.asarray(kalman, dtype=np.float64)[idx]
        self._s_b[n] = np.asarray(status_b, dtype=np.float64)[idx]
        self._s_true[n] = np.asarray(true_signal, dtype=np.float64)[idx]
        self._s_n = n + 1
        if self._s_n >= self._s_cap:
            self._flush_sensors()

    def _flush_sensors(self) -> None:
        n = self._s_n
        if n == 0:
            return
        times = [rr.TimeColumn(TIMELINE, duration=self._s_t[:n].copy())]
        B = np.full(n, self.cusum_B)
        for j, i in enumerate(self.traced_agents):
            base = f"sensors/agent{i}"
            for name, arr in (("raw", self._s_raw), ("kalman", self._s_kal), ("true", self._s_true), ("b", self._s_b)):
                self.rec.send_columns(f"{base}/{name}", indexes=times, columns=rr.Scalars.columns(scalars=arr[:n, j].copy()))
            self.rec.send_columns(f"{base}/B", indexes=times, columns=rr.Scalars.columns(scalars=B))
        self._s_n = 0

    # ------------------------------------------------------------------ registrations
    def log_registration(self, t: float, x: float, y: float, swarm: int, false: bool) -> None:
        h = self._cross_half
        x, y = float(x), float(y)
        self._reg_strips.append(np.array([[x - h, y - h], [x + h, y + h]], dtype=np.float32))
        self._reg_strips.append(np.array([[x - h, y + h], [x + h, y - h]], dtype=np.float32))
        if false or not (0 <= int(swarm) < self.n_swarms):
            c = FALSE_REGISTER_COLOR if false else (255, 255, 255)
        else:
            c = tuple(int(v) for v in self.swarm_color[int(swarm)])
        self._reg_colors += [c, c]
        self.rec.set_time(TIMELINE, duration=float(t))
        self.rec.log(
            "registrations",
            rr.LineStrips3D(
                _xyz(np.stack(self._reg_strips), _Z["registrations"]),
                colors=np.array(self._reg_colors, dtype=np.uint8),
                radii=-1.5,
            ),
        )

    # ------------------------------------------------------------------ teardown
    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._flush_sensors()
        self.rec.flush()
        self.rec.disconnect()  # closes the file sink, writing the RRD footer

    def __enter__(self) -> SwarmRecording:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close()

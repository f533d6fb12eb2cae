"""Rerun (``.rrd``) recording of one swarm-search simulation run.

One :class:`SwarmRecording` writes one run to one ``.rrd`` file, viewable with
``rerun FILE.rrd``.  The file carries a default blueprint: a 2-D view of the arena
(walls, divide regions, targets with sensing circles, agents, trails, swarm headings,
estimates ȳ and registrations, as in the paper's Figure 2) beside one time-series
panel per traced agent (raw reading, Kalman output, true signal, CUSUM status ``b``
and the threshold ``B``, as in the paper's Figure 1).

Practice follows the Rerun examples (rerun-sdk 0.41):

* an explicit ``rr.RecordingStream`` (never the global one), ``.save()`` with the
  default blueprint called before anything is logged;
* things that never change are logged once with ``static=True``;
* the bulk scalar series go through ``send_columns`` in buffered batches;
* one timeline, ``sim_time``, a *duration* timeline in seconds of simulation time.

Entity tree::

    arena/walls             Boxes2D, static (filled: see _filled_boxes)
    arena/regions           Boxes2D outlines + labels, static (only under 'divide')
    targets                 Points2D, static
    targets/sensing         LineStrips2D circles of the sensing radius, static
    agents                  Points2D coloured by swarm, radius agent_radius
    agents/locating         white ring behind the agents of swarms in the locating phase
    agents/detecting        yellow halo behind agents with CUSUM status b = 1
    agents/heading          Arrows2D (only when headings are given)
    agents/trails           LineStrips2D, last `trail_length` positions per agent
    swarms/heading          Arrows2D from each swarm centre, labelled with the phase
    swarms/estimate         Points2D of ȳ for locating swarms (Clear when none)
    registrations           LineStrips2D crosses (red = false register), growing set
    sensors/agent{i}/{raw,kalman,true,b,B}   scalar series
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

__all__ = ["SwarmRecording", "SWARM_PALETTE", "swarm_colors"]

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
FALSE_REGISTER_COLOR = (230, 20, 20)
DETECT_COLOR = (255, 225, 40)
LOCATING_RING_COLOR = (255, 255, 255)
WALL_COLOR = (89, 94, 107)  # models/arena.xml material "wall"
TARGET_COLOR = (20, 20, 20)
SENSING_CIRCLE_COLOR = (120, 120, 120)

SENSOR_FLUSH_EVERY = 200
CIRCLE_SEGMENTS = 48


def swarm_colors(n_swarms: int) -> np.ndarray:
    """(S, 3) uint8 colour per swarm, deterministic (palette cycled)."""
    return SWARM_PALETTE[np.arange(n_swarms) % len(SWARM_PALETTE)]


def _filled_boxes(mins: np.ndarray, maxs: np.ndarray) -> rr.Boxes2D:
    """Boxes2D that render as filled rectangles.

    Boxes2D has no fill mode in 0.41 (only outlines).  A box shrunk by r on every side and
    outlined with a stroke of radius r = (short half-side)/2 covers the full rectangle.
    """
    half = 0.5 * (maxs - mins)
    centres = 0.5 * (maxs + mins)
    r = 0.5 * half.min(axis=1)
    return rr.Boxes2D(
        centers=centres.astype(np.float32),
        half_sizes=(half - r[:, None]).astype(np.float32),
        radii=r.astype(np.float32),
        colors=WALL_COLOR,
        draw_order=5.0,
    )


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
        self._heading_len = max(0.05 * self.arena_size, 6.0 * self.agent_radius)
        self._cross_half = 2.5 * self.agent_radius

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
        self.rec.save(self.path, default_blueprint=self._blueprint())  # before any log call
        self._log_static()

    # ------------------------------------------------------------------ setup
    def _blueprint(self) -> rrb.Blueprint:
        L = self.arena_size
        arena = rrb.Spatial2DView(
            name="Arena",
            origin="/",
            contents=["+ /arena/**", "+ /targets/**", "+ /agents/**", "+ /swarms/**", "+ /registrations/**"],
            visual_bounds=rrb.VisualBounds2D(x_range=[0.0, L], y_range=[0.0, L]),
        )
        if self.traced_agents.size == 0:
            return rrb.Blueprint(arena, collapse_panels=True)
        series = [
            rrb.TimeSeriesView(name=f"Agent {i} sensor (Fig. 1)", origin=f"/sensors/agent{i}")
            for i in self.traced_agents
        ]
        return rrb.Blueprint(
            rrb.Horizontal(arena, rrb.Vertical(*series), column_shares=[3, 2]),
            collapse_panels=True,
        )

    def _log_static(self) -> None:
        rec, L, w = self.rec, self.arena_size, self.wall_thickness
        # Walls just outside [0, L]^2, as in models/arena.xml (south/north span the corners).
        mins = np.array([[-w, -w], [-w, L], [-w, 0.0], [L, 0.0]])
        maxs = np.array([[L + w, 0.0], [L + w, L + w], [0.0, L], [L + w, L]])
        if w > 0:
            rec.log("arena/walls", _filled_boxes(mins, maxs), static=True)

        if self.regions is not None and len(self.regions):
            reg = self.regions
            rec.log(
                "arena/regions",
                rr.Boxes2D(
                    mins=reg[:, :2].astype(np.float32),
                    sizes=(reg[:, 2:] - reg[:, :2]).astype(np.float32),
                    colors=self.swarm_color[: len(reg)],
                    labels=[f"swarm {s}" for s in range(len(reg))],
                    show_labels=True,
                    radii=-1.5,  # UI points
                    draw_order=6.0,
                ),
                static=True,
            )

        if len(self.targets):
            rec.log(
                "targets",
                rr.Points2D(
                    self.targets.astype(np.float32),
                    radii=1.5 * self.agent_radius,
                    colors=TARGET_COLOR,
                    labels=[f"T{j}" for j in range(len(self.targets))],
                    show_labels=False,
                    draw_order=20.0,
                ),
                static=True,
            )
            rec.log(
                "targets/sensing",
                rr.LineStrips2D(
                    _circle_strips(self.targets, self.sensing_radius),
                    radii=-1.0,
                    colors=SENSING_CIRCLE_COLOR,
                    draw_order=10.0,
                ),
                static=True,
            )

        # Styling of the Figure-1 series.
        for i in self.traced_agents:
            base = f"sensors/agent{i}"
            c = self.agent_color[i]
            rec.log(f"{base}/raw", rr.SeriesPoints(colors=c, names="raw reading", markers="circle", marker_sizes=1.5), static=True)
            rec.log(f"{base}/kalman", rr.SeriesLines(colors=(30, 30, 30), names="Kalman", widths=2.0), static=True)
            rec.log(f"{base}/true", rr.SeriesLines(colors=(150, 150, 150), names="true signal", widths=0.75), static=True)
            rec.log(
                f"{base}/b",
                rr.SeriesLines(colors=(214, 39, 40), names="CUSUM b", widths=2.5, interpolation_mode="StepAfter"),
                static=True,
            )
            rec.log(f"{base}/B", rr.SeriesLines(colors=(90, 90, 200), names=f"B = {self.cusum_B:g}", widths=1.0), static=True)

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

        rec.log("agents", rr.Points2D(pos, radii=r, colors=self.agent_color, draw_order=40.0))
        agent_locating = locating[self.swarm_of_agent] if self.n_agents else np.zeros(0, bool)
        rec.log(
            "agents/locating",
            rr.Points2D(pos[agent_locating], radii=1.35 * r, colors=LOCATING_RING_COLOR, draw_order=38.0),
        )
        rec.log("agents/detecting", rr.Points2D(pos[b], radii=1.8 * r, colors=DETECT_COLOR, draw_order=36.0))
        if headings is not None:
            yaw = np.asarray(headings, dtype=np.float32).reshape(-1)
            vec = (2.5 * r) * np.stack([np.cos(yaw), np.sin(yaw)], axis=1)
            rec.log(
                "agents/heading",
                rr.Arrows2D(origins=pos, vectors=vec, colors=self.agent_color, radii=-1.0, draw_order=42.0),
            )
        rec.log(
            "agents/trails",
            rr.LineStrips2D(self._push_trail(pos), colors=self.agent_color, radii=-1.0, draw_order=30.0),
        )

        centre = np.asarray(swarm_centre, dtype=np.float32).reshape(-1, 2)
        head = np.asarray(swarm_heading, dtype=np.float32).reshape(-1, 2)
        s = centre.shape[0]
        rec.log(
            "swarms/heading",
            rr.Arrows2D(
                origins=centre,
                vectors=self._heading_len * head,
                colors=self.swarm_color[:s],
                labels=[f"S{k} {'locating' if locating[k] else 'searching'}" for k in range(s)],
                radii=-2.0,
                draw_order=45.0,
            ),
        )

        est = np.asarray(estimate, dtype=np.float64).reshape(-1, 2)
        show = locating[: est.shape[0]] & np.isfinite(est).all(axis=1)
        if show.any():
            ids = np.flatnonzero(show)
            rec.log(
                "swarms/estimate",
                rr.Points2D(
                    est[ids].astype(np.float32),
                    radii=2.0 * r,
                    colors=self.swarm_color[ids],
                    labels=[f"ȳ{k}" for k in ids],
                    draw_order=46.0,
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
            c = FALSE_REGISTER_COLOR if false else (0, 0, 0)
        else:
            c = tuple(int(v) for v in self.swarm_color[int(swarm)])
        self._reg_colors += [c, c]
        self.rec.set_time(TIMELINE, duration=float(t))
        self.rec.log(
            "registrations",
            rr.LineStrips2D(
                np.stack(self._reg_strips), colors=np.array(self._reg_colors, dtype=np.uint8), radii=-1.5, draw_order=50.0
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

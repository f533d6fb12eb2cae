"""The controller's parameters and state as named structures of plain numbers and arrays.

:class:`ControlParams` holds every number the control step reads, built once from the
configuration (:func:`make_params`; a testbed rebuilds it from a message with
:func:`params_from_message`). :class:`ControlState` holds everything the control step
changes, one named array per quantity, each updated in place. Both are NamedTuples,
which the compiled step (``controllers.step``) takes as they are, and which a plain
Python loop can read and copy (``state_copy``) with no simulator around.

Capacities: the common registers, the list of registered targets and the block of
uniform random numbers have a fixed size in the state. Before each step the caller asks
:func:`room_for_step` whether one more step fits and, if not, :func:`grow_state` makes a
larger state (the same numbers, more room). Every random number the controller uses is a
uniform double of the block ``rand``, drawn ahead from the controller's Generator
(``rng.random(K)``) and used in order from ``rand_pos[0]``; a refill keeps the unused
tail first, so the stream is the same however the steps are grouped.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from controllers.coverage import region_cell_mask
from controllers.locating import MIN_SPREAD_FRACTION
from controllers.search import outer_sides
from controllers.signal_model import CUT_GAUSSIAN, Signal, make_signal
from controllers.swarming import pair_count, swarm_starts

#: Uniform doubles one control step can take at most, per swarm: a return to search (2), a
#: Lévy turn (3) and the end of a wall-following leg (2).
RANDOM_PER_SWARM_STEP = 8
#: Phases of a swarm.
SEARCHING, LOCATING = 0, 1
#: The coverage map has at most this many cells per side (its cell grows for huge arenas).
MAX_COVERAGE_CELLS = 256


class ControlParams(NamedTuple):
    """Every parameter of the control step (see ``swarmsim.config`` for each value's reason)."""

    sig: Signal              # g of Eq. 1 (the agents' model of the signal)
    Q: float                 # Kalman, Eq. 2-3
    R: float
    B: float                 # CUSUM, Eq. 7-9
    U_bar: float
    L_bar: float
    alpha: float             # force law, Eq. 11-16
    beta: float
    C_r: float
    l_r: float
    C_a: float
    l_a: float
    C_o: float
    C_c: float
    heading_gain: float
    halt_gain: float
    halt_time: float
    speed: float
    wall_repulsion: float    # (ours) a virtual wall's stiffness (0: none)
    wall_reach: float
    mu: float                # search, Eq. 13
    min_flight: float
    wall_margin: float
    region_margin: float
    wall_clearance: float    # > 0: a wall is judged by the outermost agent's distance (ours)
    wall_follow: bool        # follow walls whose band is uncovered (ours)
    follow_gain: float
    wall_leg_weight: float   # a Lévy turn's weight of the wall band it would follow (ours)
    wall_leg_agents: float   # ... for swarms of at least this many agents, proportionally less below
    coverage: bool           # coverage memory (ours, controllers.coverage)
    coverage_cell: float
    coverage_candidates: int
    covered_cut: float
    release_fraction: float
    home_in: bool            # a swarm heads for its agents that sense a target (ours)
    home_pull: float
    consensus: float         # consensus switch and locating, Section 3.3 and 4
    min_samples: int
    window: int
    tolerance: float
    estimate_interval: float
    lost_timeout: float
    max_duration: float
    duplicate_radius: float
    refine: bool             # a stabilised estimate near a registration refines it (ours)
    refine_radius: float
    multi_target: bool       # one or two targets per register, by a likelihood-ratio test (ours)
    min_separation: float
    split_correlation: float
    min_agents: int
    reset_on_return: bool    # a swarm's CUSUM restarts when it returns to search
    beside_radius: float     # a target found beside a re-examined registration: its duplicate radius (ours)
    leave_unresolved: bool   # leave an unresolved pair's site before locating again (ours)
    min_spread_fraction: float
    warm_start: bool         # each Eq. 19 solution starts from the swarm's previous estimate
    fresh_data: bool         # a solution of Eq. 19 is made only when the register grew since the last one
    starts: np.ndarray       # (S + 1,) first agent of each swarm (agents of a swarm are contiguous)
    regions: np.ndarray      # (S, 4) each swarm's assigned region [xmin, ymin, xmax, ymax]
    arena: np.ndarray        # (4,) the whole arena (the union of the regions)
    region_cells: np.ndarray  # (S, G, G) bool: the coverage cells of each assigned region
    region_cell_count: np.ndarray  # (S,) int64

    @property
    def n_swarms(self) -> int:
        return self.starts.shape[0] - 1

    @property
    def n_agents(self) -> int:
        return int(self.starts[-1])


class ControlState(NamedTuple):
    """Everything the control step changes (N agents, S swarms; each array updated in place)."""

    # per agent (N,)
    kalman_f: np.ndarray        # Kalman output f, Eq. 3
    kalman_P: np.ndarray        # its variance P, Eq. 2
    cusum_U: np.ndarray         # Eq. 7
    cusum_L: np.ndarray         # Eq. 8
    status_b: np.ndarray        # int8, Eq. 9
    corrected: np.ndarray       # this step's reading after Eq. 20
    contributed: np.ndarray     # bool: gave samples to its swarm's register this locating phase
    working: np.ndarray         # bool: False once the agent has failed
    # per swarm (S,) or (S, 2)
    phase: np.ndarray           # int8: SEARCHING or LOCATING
    region: np.ndarray          # (S, 4) the region the swarm searches now (its own, or the arena once released)
    wall_side: np.ndarray       # (S, 4) bool: which sides of that region are arena walls
    released: np.ndarray        # bool: the swarm's own region is covered and it searches the arena
    mode: np.ndarray            # int8: search.LEVY or search.FOLLOW (a wall-following leg)
    follow_side: np.ndarray     # int64: the wall followed (0 xmin, 1 ymin, 2 xmax, 3 ymax)
    follow_sign: np.ndarray     # +1 / -1: the direction along it
    covered_since: np.ndarray   # when the flight started crossing covered ground (NaN: it is not)
    heading: np.ndarray         # commanded unit heading of a searching swarm
    next_turn: np.ndarray       # time of the next Lévy turn
    alpha: np.ndarray           # the force law's per-swarm coefficients (Eq. 11 / 15)
    C_o: np.ndarray
    C_c: np.ndarray
    steer_gain: np.ndarray
    brake_gain: np.ndarray
    estimate: np.ndarray        # current estimate y of a locating swarm (NaN when none)
    estimate_for_force: np.ndarray  # the same with NaN -> 0 (Eq. 14's y)
    phase_start: np.ndarray
    last_seen: np.ndarray       # last time an agent of a locating swarm was at b = 1
    next_estimate: np.ndarray   # time of the next solution of Eq. 19
    centre: np.ndarray          # mean position of the swarm's working agents
    radius: np.ndarray          # largest distance of a working agent from the centre
    count: np.ndarray           # int64: agents at b = 1
    consensus_count: np.ndarray  # int64: agents at b = 1 that start locating
    min_contributors: np.ndarray  # int64: distinct agents a registration needs
    # coverage memory (controllers.coverage)
    coverage: np.ndarray        # (S, G, G) bool
    region_covered: np.ndarray  # int64 (S,): covered cells of the assigned region
    # stabilisation monitor (controllers.locating)
    mon_recent: np.ndarray      # (S, window, 2)
    mon_count: np.ndarray       # int64
    mon_next: np.ndarray        # int64
    mon_start: np.ndarray
    # common registers
    reg_pos: np.ndarray         # (S, capacity, 2)
    reg_val: np.ndarray         # (S, capacity)
    reg_size: np.ndarray        # int64 (S,)
    fit_size: np.ndarray        # int64 (S,): the register's size at the swarm's last solution of Eq. 19
    # registrations (the first n_registered[0] rows)
    registered: np.ndarray      # (capacity, 2)
    reg_time: np.ndarray
    reg_swarm: np.ndarray       # int64
    n_registered: np.ndarray    # int64 (1,)
    reg_version: np.ndarray     # int64 (1,): counts every change of the registrations (new or refined)
    suspended: np.ndarray       # int64 (S,): the registration a locating swarm re-examines (-1: none; ours)
    unresolved_site: np.ndarray  # (S, 2) where its last re-examination left a pair unresolved (NaN: none, or left)
    skip: np.ndarray            # int64 (N,): the registration an agent leaves out of Eq. 20 (its swarm's suspended)
    # random numbers and scratch
    rand: np.ndarray            # uniform doubles in [0, 1)
    rand_pos: np.ndarray        # int64 (1,): the next one to use
    lm_work: np.ndarray         # (10,) Levenberg-Marquardt work buffer
    pair_work: np.ndarray       # (pairs of swarm-mates,) the force law's work buffer


def make_params(swarm_of_agent, regions, swarm, search, locating, filters, signal_peak: float, signal_width: float,
                sensing_radius: float, signal_profile: int = CUT_GAUSSIAN) -> ControlParams:
    """The control step's parameters from parameter objects read by attribute.

    ``swarm``: the fields of ``swarmsim.config.SwarmParams`` (alpha, beta, C_r, l_r, C_a, l_a,
    C_o, C_c, heading_gain, halt_gain, halt_time); ``search``: mu, min_flight, wall_margin,
    region_margin and optionally wall_clearance, wall_follow, follow_gain, wall_leg_weight,
    wall_leg_agents, coverage, coverage_cell, coverage_candidates, covered_cut, release_fraction
    (our rules; off when absent); ``locating``: consensus, min_samples, window, tolerance,
    estimate_interval, lost_timeout, max_duration, duplicate_radius, min_agents, reset_on_return;
    ``locating`` may also have refine, refine_radius, multi_target, min_separation,
    beside_radius, leave_unresolved (our rules; off when absent, beside_radius then
    duplicate_radius) and warm_start (off when absent); ``filters``: Q, R, B, U_bar, L_bar.
    """
    starts = swarm_starts(np.asarray(swarm_of_agent, dtype=np.int64))
    regions = np.ascontiguousarray(regions, dtype=float).reshape(-1, 4)
    if regions.shape[0] != starts.shape[0] - 1:
        raise ValueError(f"{regions.shape[0]} regions for {starts.shape[0] - 1} swarms")
    if int(locating.window) < 1:
        raise ValueError("locating.window must be >= 1")
    arena = np.concatenate([regions[:, :2].min(axis=0), regions[:, 2:].max(axis=0)])
    opt = lambda name, default: getattr(search, name, default)  # noqa: E731
    side = float(max(arena[2] - arena[0], arena[3] - arena[1]))
    cell = max(float(opt("coverage_cell", 1.0)), side / MAX_COVERAGE_CELLS)
    grid = max(1, int(math.ceil(side / cell - 1e-9)))
    cells = region_cell_mask(regions, arena, cell, grid)
    params = ControlParams(
        sig=make_signal(signal_peak, signal_width, sensing_radius, signal_profile),
        Q=float(filters.Q), R=float(filters.R), B=float(filters.B), U_bar=float(filters.U_bar),
        L_bar=float(filters.L_bar),
        alpha=float(swarm.alpha), beta=float(swarm.beta), C_r=float(swarm.C_r), l_r=float(swarm.l_r),
        C_a=float(swarm.C_a), l_a=float(swarm.l_a), C_o=float(swarm.C_o), C_c=float(swarm.C_c),
        heading_gain=float(swarm.heading_gain), halt_gain=float(swarm.halt_gain), halt_time=float(swarm.halt_time),
        speed=math.sqrt(swarm.alpha / swarm.beta), wall_repulsion=float(getattr(swarm, "wall_repulsion", 0.0)),
        wall_reach=float(getattr(swarm, "wall_reach", 0.3)),
        mu=float(search.mu), min_flight=float(search.min_flight), wall_margin=float(search.wall_margin),
        region_margin=float(search.region_margin),
        wall_clearance=float(opt("wall_clearance", 0.0)), wall_follow=bool(opt("wall_follow", False)),
        follow_gain=float(opt("follow_gain", 2.0)), wall_leg_weight=float(opt("wall_leg_weight", 1.0)),
        wall_leg_agents=float(opt("wall_leg_agents", 1.0)),
        coverage=bool(opt("coverage", False)), coverage_cell=cell,
        coverage_candidates=int(opt("coverage_candidates", 12)), covered_cut=float(opt("covered_cut", 0.0)),
        release_fraction=float(opt("release_fraction", 2.0)), home_in=bool(opt("home_in", False)),
        home_pull=float(opt("home_pull", 0.0)),
        consensus=float(locating.consensus), min_samples=int(locating.min_samples), window=int(locating.window),
        tolerance=float(locating.tolerance), estimate_interval=float(locating.estimate_interval),
        lost_timeout=float(locating.lost_timeout), max_duration=float(locating.max_duration),
        duplicate_radius=float(locating.duplicate_radius), refine=bool(getattr(locating, "refine", False)),
        refine_radius=float(getattr(locating, "refine_radius", 0.0)),
        multi_target=bool(getattr(locating, "multi_target", False)),
        min_separation=float(getattr(locating, "min_separation", 0.3)),
        split_correlation=float(getattr(locating, "split_correlation", 10.0)), min_agents=int(locating.min_agents),
        reset_on_return=bool(getattr(locating, "reset_on_return", True)),
        beside_radius=float(getattr(locating, "beside_radius", locating.duplicate_radius)),
        leave_unresolved=bool(getattr(locating, "leave_unresolved", False)), min_spread_fraction=float(MIN_SPREAD_FRACTION),
        warm_start=bool(getattr(locating, "warm_start", False)),
        fresh_data=bool(getattr(locating, "fresh_data", False)),
        starts=starts, regions=regions, arena=arena, region_cells=cells,
        region_cell_count=cells.reshape(cells.shape[0], -1).sum(axis=1).astype(np.int64))
    check_params(params)
    return params


def params_to_message(params: ControlParams) -> dict:
    """The parameters as plain JSON-able numbers and lists (for a controller in another process)."""
    out = {}
    for name, value in params._asdict().items():
        if isinstance(value, Signal):
            value = value._asdict()
        elif isinstance(value, np.ndarray):
            value = value.tolist()
        out[name] = value
    return out


def _kind(hint) -> str:
    """'float', 'int', 'bool', 'Signal' or 'np.ndarray': a field's annotation as written (NamedTuple
    keeps it as a ForwardRef under ``from __future__ import annotations``)."""
    return getattr(hint, "__forward_arg__", None) or getattr(hint, "__name__", str(hint))


#: Each parameter's kind, as annotated.
PARAM_KINDS = {name: _kind(hint) for name, hint in ControlParams.__annotations__.items()}


def _scalar(name: str, value, kind: str):
    """``value`` as the parameter's kind, refused if it is another JSON type (True is no number)."""
    if kind == "bool":
        ok = isinstance(value, bool)
    elif kind == "int":
        ok = isinstance(value, int) and not isinstance(value, bool)
    else:
        ok = isinstance(value, (int, float)) and not isinstance(value, bool)
    if not ok:
        noun = {"bool": "true or false", "int": "an integer"}.get(kind, "a number")
        raise ValueError(f"{name} is {value!r}; allowed: {noun}")
    try:
        return bool(value) if kind == "bool" else int(value) if kind == "int" else float(value)
    except OverflowError:  # an integer of hundreds of digits
        raise ValueError(f"{name} is an integer too large for a float; allowed: a finite number within "
                         f"±{MAX_PARAMETER:g}") from None


def _array(name: str, value, dtype, kind: str) -> np.ndarray:
    if not isinstance(value, list):
        raise ValueError(f"{name} is {type(value).__name__}; allowed: a list of {kind}")
    flat = np.asarray(value, dtype=object).ravel()
    want = bool if dtype is bool else int if dtype is np.int64 else float
    if not all(isinstance(x, want if want is not float else (int, float)) and (want is bool or not isinstance(x, bool))
               for x in flat):
        raise ValueError(f"{name} holds something other than {kind} (or rows of unequal length); allowed: {kind}")
    try:
        return np.ascontiguousarray(value, dtype=dtype)
    except OverflowError:
        raise ValueError(f"{name} holds a number too large for its type; allowed: {kind} within "
                         f"±{MAX_COORDINATE:g}") from None


def params_from_message(message: dict) -> ControlParams:
    """Inverse of :func:`params_to_message`, checked by :func:`check_params` (ValueError naming
    the first bad field and its allowed values; KeyError for a missing one)."""
    if not isinstance(message, dict):
        raise ValueError(f"the parameters are {type(message).__name__}; allowed: a table of the control step's parameters")
    fields = dict(message)
    unknown = sorted(set(fields) - set(ControlParams._fields))
    if unknown:
        raise ValueError(f"{unknown[0]} is not a parameter of the control step; allowed: the fields of "
                         f"controllers.state.ControlParams")
    sig = fields["sig"]
    if not isinstance(sig, dict):
        raise ValueError(f"sig is {type(sig).__name__}; allowed: a table of {', '.join(Signal._fields)}")
    fields["sig"] = Signal(*(_scalar(f"sig.{k}", sig[k], "int" if k == "profile" else "float") for k in Signal._fields))
    fields["starts"] = _array("starts", fields["starts"], np.int64, "integers")
    fields["regions"] = _array("regions", fields["regions"], float, "numbers")
    fields["arena"] = _array("arena", fields["arena"], float, "numbers")
    fields["region_cells"] = _array("region_cells", fields["region_cells"], bool, "true or false")
    fields["region_cell_count"] = _array("region_cell_count", fields["region_cell_count"], np.int64, "integers")
    typed = {}
    for name, kind in PARAM_KINDS.items():
        value = fields[name]
        typed[name] = _scalar(name, value, kind) if kind in ("int", "float", "bool") else value
    params = ControlParams(**typed)
    check_params(params)
    return params


#: Magnitude bound of every number in the parameters (the simulator's config allows at most 1e12).
MAX_PARAMETER = 1e12
#: ... and of every coordinate of the regions and the arena.
MAX_COORDINATE = 1e6
#: The most agents a control step serves (swarmsim.config's n_agents holds the simulator to it):
#: a swarm's pair buffer grows as its size squared, and a fleet of 16,384 took seconds a tick.
MAX_AGENTS = 10_000
_POSITIVE = ("R", "alpha", "beta", "l_r", "l_a", "speed", "min_flight", "coverage_cell", "tolerance",
             "estimate_interval", "lost_timeout", "max_duration")
_NON_NEGATIVE = ("Q", "B", "U_bar", "C_r", "C_a", "C_o", "C_c", "heading_gain", "halt_gain", "halt_time",
                 "wall_repulsion", "wall_reach", "wall_margin", "region_margin", "wall_clearance", "follow_gain",
                 "covered_cut", "release_fraction", "home_pull", "duplicate_radius", "refine_radius", "min_separation",
                 "beside_radius", "min_spread_fraction")
_AT_LEAST_ONE = ("wall_leg_weight", "wall_leg_agents", "split_correlation")
#: Integer parameters: their range (the upper bounds keep the state's arrays and each step's loops bounded).
_COUNTS = {"min_samples": 1_000_000, "window": 10_000, "min_agents": 10_000, "coverage_candidates": 360}


def _close(a: float, b: float) -> bool:
    return abs(a - b) <= 1e-9 * max(abs(a), abs(b))


def check_params(params: ControlParams) -> None:
    """ValueError naming the first parameter the control step cannot run with, and what is allowed.

    What :func:`make_params` builds from a valid configuration always passes; a parameter
    table from another process (``params_from_message``) is held to the same: every number
    finite and within :data:`MAX_PARAMETER`, divisors positive, counts at least 1, swarms of
    contiguous agents from 0, regions of positive size, and every derived field (the arena,
    the coverage cells, g's constants, the cruise speed) the one its primary fields give.
    """
    for name, kind in PARAM_KINDS.items():
        value = getattr(params, name)
        if kind == "float" and not (math.isfinite(value) and abs(value) <= MAX_PARAMETER):
            raise ValueError(f"{name} is {value!r}; allowed: a finite number within ±{MAX_PARAMETER:g}")
    for name in _POSITIVE:
        if not getattr(params, name) > 0.0:
            raise ValueError(f"{name} is {getattr(params, name)!r}; allowed: a number > 0")
    for name in _NON_NEGATIVE:
        if not getattr(params, name) >= 0.0:
            raise ValueError(f"{name} is {getattr(params, name)!r}; allowed: a number >= 0")
    for name in _AT_LEAST_ONE:
        if not getattr(params, name) >= 1.0:
            raise ValueError(f"{name} is {getattr(params, name)!r}; allowed: a number >= 1")
    for name, most in _COUNTS.items():
        if not 1 <= getattr(params, name) <= most:
            raise ValueError(f"{name} is {getattr(params, name)!r}; allowed: an integer in [1, {most}]")
    if not params.L_bar <= 0.0:
        raise ValueError(f"L_bar is {params.L_bar!r}; allowed: a number <= 0")
    if not 0.0 < params.consensus <= 1.0:
        raise ValueError(f"consensus is {params.consensus!r}; allowed: a fraction in (0, 1]")
    if not 1.0 < params.mu < 3.0:
        raise ValueError(f"mu is {params.mu!r}; allowed: a number in (1, 3) (Eq. 13)")
    if not _close(params.speed, math.sqrt(params.alpha / params.beta)):
        raise ValueError(f"speed is {params.speed!r}; allowed: sqrt(alpha / beta) = {math.sqrt(params.alpha / params.beta)!r}")
    sig = params.sig
    for field in Signal._fields:
        value = getattr(sig, field)
        if not (math.isfinite(value) and abs(value) <= MAX_PARAMETER) or (field in ("peak", "width", "rs") and value <= 0):
            more = " and > 0" if field in ("peak", "width", "rs") else ""
            raise ValueError(f"sig.{field} is {value!r}; allowed: a finite number within ±{MAX_PARAMETER:g}{more}")
    try:
        model = make_signal(sig.peak, sig.width, sig.rs, sig.profile)
    except ValueError as exc:
        raise ValueError(f"sig.profile: {exc}") from None
    for field in ("h", "rs_sq", "e_s", "scale"):
        if not _close(getattr(sig, field), getattr(model, field)):
            raise ValueError(f"sig.{field} is {getattr(sig, field)!r}; allowed: the value peak, width, rs and profile "
                             f"give, {getattr(model, field)!r}")
    starts = params.starts
    if starts.ndim != 1 or len(starts) < 2 or starts[0] != 0 or np.any(np.diff(starts) < 1):
        raise ValueError(f"starts is {starts.tolist()}; allowed: 0 first, then each swarm's end, increasing "
                         f"(at least one agent a swarm)")
    if starts[-1] > MAX_AGENTS:
        raise ValueError(f"starts gives {int(starts[-1])} agents; allowed: at most {MAX_AGENTS}")
    s = len(starts) - 1
    regions, arena = params.regions, params.arena
    if regions.shape != (s, 4) or arena.shape != (4,):
        raise ValueError(f"regions of shape {regions.shape} and arena of shape {arena.shape} for {s} swarms; allowed: "
                         f"({s}, 4) and (4,)")
    if not (np.all(np.isfinite(regions)) and np.all(np.abs(regions) <= MAX_COORDINATE)) or \
            np.any(regions[:, 2:] <= regions[:, :2]):
        raise ValueError(f"regions {regions.tolist()}; allowed: [xmin, ymin, xmax, ymax] rows, finite within "
                         f"±{MAX_COORDINATE:g}, of positive size")
    union = np.concatenate([regions[:, :2].min(axis=0), regions[:, 2:].max(axis=0)])
    if not np.array_equal(arena, union):
        raise ValueError(f"arena is {arena.tolist()}; allowed: the regions' union {union.tolist()}")
    side = float(max(arena[2] - arena[0], arena[3] - arena[1]))
    if params.coverage_cell * (1 + 1e-9) < side / MAX_COVERAGE_CELLS:
        raise ValueError(f"coverage_cell is {params.coverage_cell!r}; allowed: at least {side / MAX_COVERAGE_CELLS!r} "
                         f"(at most {MAX_COVERAGE_CELLS} cells a side)")
    grid = max(1, int(math.ceil(side / params.coverage_cell - 1e-9)))
    cells = params.region_cells
    if cells.shape != (s, grid, grid):
        raise ValueError(f"region_cells of shape {cells.shape}; allowed: ({s}, {grid}, {grid}), the cells the regions "
                         f"and coverage_cell give")
    if not np.array_equal(cells, region_cell_mask(regions, arena, params.coverage_cell, grid)):
        raise ValueError("region_cells differ from the cells whose centres lie in each region; allowed: those cells")
    count = cells.reshape(s, -1).sum(axis=1)
    if params.region_cell_count.shape != (s,) or not np.array_equal(params.region_cell_count, count):
        raise ValueError(f"region_cell_count is {params.region_cell_count.tolist()}; allowed: each region's cells, "
                         f"{count.tolist()}")


def _consensus_counts(params: ControlParams, working: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Agents at b = 1 that start locating (the fraction p of each swarm's working agents,
    at least 1) and the distinct contributors a registration needs (min_agents, or the
    working swarm if smaller)."""
    counts = np.add.reduceat(working.astype(np.int64), params.starts[:-1])
    need = np.maximum(np.ceil(params.consensus * counts - 1e-9), 1).astype(np.int64)
    return need, np.minimum(params.min_agents, counts).astype(np.int64)


def new_state(params: ControlParams, register_capacity: int = 1024, registered_capacity: int = 64) -> ControlState:
    """A fresh state: every swarm searching, filters at rest (P = R), no register, no registration.

    Headings and flight times are set by :func:`controllers.step.reset_swarms`, which takes
    them from the random block.
    """
    n, s, w = params.n_agents, params.n_swarms, params.window
    working = np.ones(n, dtype=bool)
    consensus_count, min_contributors = _consensus_counts(params, working)
    per_swarm = int(np.diff(params.starts).max()) if s else 0
    capacity = max(register_capacity, 2 * per_swarm)
    return ControlState(
        kalman_f=np.zeros(n), kalman_P=np.full(n, params.R), cusum_U=np.zeros(n), cusum_L=np.zeros(n),
        status_b=np.zeros(n, dtype=np.int8), corrected=np.zeros(n), contributed=np.zeros(n, dtype=bool),
        working=working,
        phase=np.zeros(s, dtype=np.int8), region=params.regions.copy(),
        wall_side=np.ascontiguousarray(outer_sides(params.regions)), released=np.zeros(s, dtype=bool),
        mode=np.zeros(s, dtype=np.int8), follow_side=np.zeros(s, dtype=np.int64), follow_sign=np.ones(s),
        covered_since=np.full(s, np.nan), heading=np.zeros((s, 2)), next_turn=np.zeros(s),
        alpha=np.full(s, params.alpha), C_o=np.full(s, params.C_o), C_c=np.zeros(s),
        steer_gain=np.full(s, params.heading_gain), brake_gain=np.zeros(s),
        estimate=np.full((s, 2), np.nan), estimate_for_force=np.zeros((s, 2)), phase_start=np.zeros(s),
        last_seen=np.zeros(s), next_estimate=np.zeros(s), centre=np.zeros((s, 2)), radius=np.zeros(s),
        count=np.zeros(s, dtype=np.int64), consensus_count=consensus_count, min_contributors=min_contributors,
        coverage=np.zeros((s,) + params.region_cells.shape[1:], dtype=bool),
        region_covered=np.zeros(s, dtype=np.int64), mon_recent=np.zeros((s, w, 2)), mon_count=np.zeros(s, dtype=np.int64), mon_next=np.zeros(s, dtype=np.int64),
        mon_start=np.zeros(s),
        reg_pos=np.zeros((s, capacity, 2)), reg_val=np.zeros((s, capacity)), reg_size=np.zeros(s, dtype=np.int64),
        fit_size=np.zeros(s, dtype=np.int64),
        reg_version=np.zeros(1, dtype=np.int64), suspended=np.full(s, -1, dtype=np.int64),
        unresolved_site=np.full((s, 2), np.nan),
        skip=np.full(n, -1, dtype=np.int64),
        registered=np.zeros((registered_capacity, 2)), reg_time=np.zeros(registered_capacity),
        reg_swarm=np.zeros(registered_capacity, dtype=np.int64), n_registered=np.zeros(1, dtype=np.int64),
        rand=np.zeros(0), rand_pos=np.zeros(1, dtype=np.int64), lm_work=np.zeros(10),
        pair_work=np.zeros(max(pair_count(params.starts), 1)))


def state_copy(state: ControlState) -> ControlState:
    """A deep copy (every array copied)."""
    return ControlState(*(np.array(a, copy=True) for a in state))


#: What :func:`room_for_step` can ask for.
ROOM_OK, NEED_RANDOM, NEED_REGISTER, NEED_REGISTERED = 0, 1, 2, 3


@njit(cache=True)
def room_for_step(params, state):
    """ROOM_OK if one more control step has every resource it may need, else what to grow."""
    n_swarms = state.phase.shape[0]
    if state.rand_pos[0] + RANDOM_PER_SWARM_STEP * n_swarms > state.rand.shape[0]:
        return NEED_RANDOM
    capacity = state.reg_pos.shape[1]
    for s in range(n_swarms):
        if state.reg_size[s] + (params.starts[s + 1] - params.starts[s]) > capacity:
            return NEED_REGISTER
    if state.n_registered[0] + n_swarms > state.registered.shape[0]:
        return NEED_REGISTERED
    return ROOM_OK


def grow_state(state: ControlState, need: int, rng: np.random.Generator, random_block: int = 4096) -> ControlState:
    """A state with what :func:`room_for_step` said is missing (``need``); the same numbers."""
    if need == NEED_RANDOM:
        tail = state.rand[state.rand_pos[0]:]
        state.rand_pos[0] = 0
        return state._replace(rand=np.concatenate([tail, rng.random(random_block)]))
    if need == NEED_REGISTER:
        s, capacity = state.reg_pos.shape[0], 2 * state.reg_pos.shape[1]
        pos, val = np.zeros((s, capacity, 2)), np.zeros((s, capacity))
        pos[:, :state.reg_pos.shape[1]] = state.reg_pos
        val[:, :state.reg_val.shape[1]] = state.reg_val
        return state._replace(reg_pos=pos, reg_val=val)
    if need == NEED_REGISTERED:
        grown = {}
        for name in ("registered", "reg_time", "reg_swarm"):
            old = getattr(state, name)
            new = np.zeros((2 * old.shape[0],) + old.shape[1:], dtype=old.dtype)
            new[:old.shape[0]] = old
            grown[name] = new
        return state._replace(**grown)
    return state


def fail_agents(params: ControlParams, state: ControlState, failed: np.ndarray) -> None:
    """Agents where ``failed`` (N,) is True stop for good, in place.

    They give no readings and their status drops to b = 0 (no vote); the consensus threshold
    and the contributor minimum are recomputed from each swarm's working agents; they are
    left out of their swarm's centre, radius and force law. Every swarm must keep at least
    one working agent. Samples a failed agent added to a register before it failed stay.
    """
    working = state.working & ~np.asarray(failed, dtype=bool)
    counts = np.add.reduceat(working.astype(np.int64), params.starts[:-1])
    if np.any(counts < 1):
        raise ValueError("every swarm must keep at least one working agent")
    state.working[:] = working
    state.status_b[~working] = 0
    state.cusum_U[~working] = 0.0
    state.cusum_L[~working] = 0.0
    need, contributors = _consensus_counts(params, working)
    state.consensus_count[:] = need
    state.min_contributors[:] = contributors

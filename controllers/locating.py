"""Target locating of Section 4: the swarm's common register of readings, the
least-squares estimate of Eq. 19, and the rule that decides when the estimate
has stabilised (the target is located) or the target is lost.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from controllers.fused import append_sensing, fit_target
from controllers.signal_model import gaussian_signal

MIN_SAMPLES_FOR_FIT = 3
# Relative to r_s: a cloud thinner than this in its narrowest direction is
# treated as a single point or a line, which leaves the target unresolved
# (a line gives two mirror-image solutions).
MIN_SPREAD_FRACTION = 1e-3


class ReadingRegister:
    """A swarm's common register (Section 4) of (position, Kalman output f)
    samples of its agents with b = 1, since the locating phase began.

    Storage is preallocated and doubles when full, so appending every sensing
    step does not allocate. ``positions`` and ``values`` are views of the
    filled part: take them afresh after ``append`` or ``clear``.
    """

    def __init__(self, capacity: int = 4096):
        if capacity < 1:
            raise ValueError("capacity must be positive")
        self._positions = np.empty((capacity, 2))
        self._values = np.empty(capacity)
        self._size = 0

    def __len__(self) -> int:
        return self._size

    @property
    def capacity(self) -> int:
        return self._values.shape[0]

    @property
    def positions(self) -> np.ndarray:
        return self._positions[: self._size]

    @property
    def values(self) -> np.ndarray:
        return self._values[: self._size]

    def clear(self) -> None:
        self._size = 0

    def append(self, positions: np.ndarray, values: np.ndarray) -> int:
        """Add k samples, positions (k, 2) and values (k,). Rows with a
        non-finite entry are dropped, so one bad reading cannot spoil the
        whole locating phase. Returns the number of rows stored."""
        positions = np.asarray(positions, dtype=float).reshape(-1, 2)
        values = np.asarray(values, dtype=float).reshape(-1)
        if positions.shape[0] != values.shape[0]:
            raise ValueError("positions and values must have the same number of rows")
        finite = np.isfinite(values) & np.isfinite(positions).all(axis=1)
        if not finite.all():
            positions = positions[finite]
            values = values[finite]
        k = values.shape[0]
        needed = self._size + k
        if needed > self.capacity:
            self._grow(needed)
        self._positions[self._size : needed] = positions
        self._values[self._size : needed] = values
        self._size = needed
        return k

    def append_sensing(self, status_b: np.ndarray, a: int, b: int, positions: np.ndarray, values: np.ndarray,
                       contributed: np.ndarray) -> int:
        """``append(positions[a:b][m], values[a:b][m])`` with m = ``status_b[a:b] == 1``, and
        ``contributed[a:b] |= m``, in one kernel call. Returns the number of agents in m."""
        if self._size + (b - a) > self.capacity:
            self._grow(self._size + (b - a))
        n, self._size = append_sensing(status_b, a, b, positions, values, self._positions, self._values,
                                       self._size, contributed)
        return n

    def _grow(self, needed: int) -> None:
        capacity = self.capacity
        while capacity < needed:
            capacity *= 2
        positions = np.empty((capacity, 2))
        values = np.empty(capacity)
        positions[: self._size] = self.positions
        values[: self._size] = self.values
        self._positions, self._values = positions, values


def _weighted_centre(positions: np.ndarray, values: np.ndarray) -> np.ndarray:
    weights = np.clip(values, 0.0, None)
    total = weights.sum()
    if not total > 0.0:
        return positions.mean(axis=0)
    return weights @ positions / total


def _has_planar_spread(positions: np.ndarray, tolerance: float) -> bool:
    centred = positions - positions.mean(axis=0)
    # Smallest singular value / sqrt(n): the std of the cloud across its narrowest direction.
    narrowest = np.linalg.svd(centred, compute_uv=False)[-1] / np.sqrt(positions.shape[0])
    return bool(narrowest >= tolerance)


def estimate_target(
    positions: np.ndarray,
    values: np.ndarray,
    peak: float,
    width: float,
    sensing_radius: float,
    start: np.ndarray | None = None,
    fast: bool = True,
) -> tuple[np.ndarray, bool]:
    """Least-squares target position of Eq. 19,

        y_bar = argmin_y  sum_k [ g(|y - x_k|) - f_k ]^2,

    with g the Gaussian of Eq. 1 cut off at r_s (``gaussian_signal``).

    Because g and its gradient vanish beyond r_s, the solver only sees samples
    within r_s of the current iterate; it therefore starts inside the cloud,
    by default at the f-weighted mean of the positions (negative f clipped to
    0), and is bounded to the cloud's bounding box grown by r_s (a target
    further out could not have produced any of the readings).

    Returns ``(y, ok)``; ``y`` is always finite. ``ok`` is False, without
    raising, when: fewer than 3 samples; non-finite input; the positions do
    not span a plane (narrowest std below 1e-3 r_s: one point, or a line,
    whose mirror-image ambiguity cannot be resolved); the solver fails; or the
    solution is at least r_s from every sample. On failure ``y`` is the start
    point (or the origin if that is not finite either).

    ``fast`` (default) runs all of this in one numba kernel (``controllers.fused.fit_target``,
    Eq. 19 by its own Levenberg-Marquardt with least_squares' stopping tolerances, about
    11 µs a fit instead of 1.7 ms); False runs the readable numpy closures below through
    ``scipy.optimize.least_squares(method="lm")`` (MINPACK). The two agree to the solvers'
    tolerance, not to the bit (tests/test_fast_paths.py).
    """
    positions = np.asarray(positions, dtype=float).reshape(-1, 2)
    values = np.asarray(values, dtype=float).reshape(-1)
    fallback = np.zeros(2)
    if start is not None:
        start = np.asarray(start, dtype=float).reshape(2)
        if np.isfinite(start).all():
            fallback = start.copy()
    n = values.shape[0]
    if n < MIN_SAMPLES_FOR_FIT or positions.shape[0] != n:
        return fallback, False
    if fast:
        has_start = start is not None
        s0, s1 = (float(start[0]), float(start[1])) if has_start else (0.0, 0.0)
        ok, y0, y1, f0, f1 = fit_target(np.ascontiguousarray(positions), np.ascontiguousarray(values), n,
                                        float(peak), float(width), float(sensing_radius), has_start, s0, s1,
                                        MIN_SPREAD_FRACTION, np.empty(10))
        return (np.array([y0, y1]), True) if ok else (np.array([f0, f1]), False)
    finite = np.isfinite(positions).all() and np.isfinite(values).all()
    if not finite:
        return fallback, False
    if not (peak > 0 and width > 0 and sensing_radius > 0):
        return fallback, False
    centre = None
    if start is None or not np.isfinite(start).all():
        with np.errstate(all="ignore"):
            start = centre = _weighted_centre(positions, values)
        if not np.isfinite(start).all():  # coordinates so large that their mean overflows
            return fallback, False
        fallback = start.copy()
    tolerance = MIN_SPREAD_FRACTION * sensing_radius
    with np.errstate(all="ignore"):
        planar = _has_planar_spread(positions, tolerance)
    if not planar:
        return fallback, False

    lower = positions.min(axis=0) - sensing_radius
    upper = positions.max(axis=0) + sensing_radius
    # least_squares needs the start strictly inside the bounds.
    start = np.clip(start, lower + 1e-9 * sensing_radius, upper - 1e-9 * sensing_radius)
    inverse_width_sq = 1.0 / (width * width)

    def residuals(y: np.ndarray) -> np.ndarray:
        distance = np.hypot(y[0] - positions[:, 0], y[1] - positions[:, 1])
        return gaussian_signal(distance, peak, width, sensing_radius) - values

    def jacobian(y: np.ndarray) -> np.ndarray:
        offset = y - positions
        distance = np.hypot(offset[:, 0], offset[:, 1])
        signal = gaussian_signal(distance, peak, width, sensing_radius)
        # d/dy exp(-|y-x|^2 / 2w^2) = -exp(...) (y - x) / w^2; zero beyond the cut-off.
        return offset * (-signal * inverse_width_sq)[:, None]


    # The cut-off makes the cost flat wherever a sample is beyond r_s, so a solver started
    # from the previous estimate can stay in a local minimum while the swarm moves on:
    # also start from the f-weighted centre of the register and keep the cheaper answer.
    if centre is None:
        with np.errstate(all="ignore"):
            centre = _weighted_centre(positions, values)
    starts = [start] if not np.isfinite(centre).all() or np.allclose(centre, start) else [start, centre]
    best, best_cost = None, np.inf
    for y0 in starts:
        try:
            # Degenerate registers can overflow inside the solver; its result is checked below.
            with np.errstate(all="ignore"):
                # Levenberg-Marquardt (MINPACK) is several times cheaper than the bounded
                # trust-region solver at these sizes; the box is enforced on the answer instead.
                result = least_squares(residuals, y0, jac=jacobian, method="lm")
        except (ValueError, np.linalg.LinAlgError):
            continue
        y = result.x
        if result.status <= 0 or not np.isfinite(y).all() or np.any(y < lower) or np.any(y > upper):
            continue
        nearest = np.min(np.hypot(y[0] - positions[:, 0], y[1] - positions[:, 1]))
        if nearest < sensing_radius and result.cost < best_cost:
            best, best_cost = y.copy(), result.cost
    if best is None:
        return fallback, False
    return best, True


@dataclass(frozen=True)
class StabilisationRule:
    """When the locating phase ends (Section 4). The simulator's values, and why, are in
    ``swarmsim.config.LocatingParams`` (which has these same fields and can be passed as is).

    - ``min_samples``: register size below which no estimate counts.
    - ``window``: number of consecutive successful estimates that must agree.
    - ``tolerance``: all of them within this distance of their mean.
    - ``estimate_interval``: time between estimates.
    - ``lost_timeout``: time with no agent of the swarm at b = 1 after which the
      target counts as lost (the CUSUM itself needs ~1 time unit to declare an exit).
    - ``max_duration``: cap on the locating phase, after which the swarm gives
      up and returns to searching without registering a target.
    """

    min_samples: int
    window: int
    tolerance: float
    estimate_interval: float
    lost_timeout: float
    max_duration: float


class LocatingVerdict(enum.Enum):
    CONTINUE = "continue"
    LOCATED = "located"
    LOST = "lost"
    TIMED_OUT = "timed_out"


def estimates_agree(estimates: np.ndarray, tolerance: float) -> bool:
    """True if every estimate (k, 2) lies within ``tolerance`` of their mean."""
    offsets = estimates - estimates.mean(axis=0)
    return bool(np.all(np.hypot(offsets[:, 0], offsets[:, 1]) <= tolerance))


class StabilisationMonitor:
    """Follows one swarm's estimates during one locating phase and decides
    whether the target is located, lost, or the phase has run too long.

    Call ``start(t)`` when the phase begins, ``record(y, ok)`` after each
    estimate (every ``rule.estimate_interval``), then ``verdict(...)``.
    A failed estimate breaks the run: stabilised means ``window`` consecutive
    successful estimates that agree.
    """

    def __init__(self, rule: StabilisationRule):
        self.rule = rule
        self._recent = np.zeros((self.rule.window, 2))
        self._count = 0
        self._next = 0
        self._started_at = 0.0

    def start(self, time: float) -> None:
        self._count = 0
        self._next = 0
        self._started_at = time

    def record(self, estimate: np.ndarray, ok: bool) -> None:
        if not ok or not np.isfinite(estimate).all():
            self._count = 0
            return
        self._recent[self._next] = estimate
        self._next = (self._next + 1) % self.rule.window
        self._count = min(self._count + 1, self.rule.window)

    def stabilised(self, n_samples: int) -> bool:
        if n_samples < self.rule.min_samples or self._count < self.rule.window:
            return False
        return estimates_agree(self._recent, self.rule.tolerance)

    def latest(self) -> np.ndarray | None:
        """The most recent successful estimate of the current run, or None."""
        if self._count == 0:
            return None
        return self._recent[(self._next - 1) % self.rule.window].copy()

    def verdict(self, time: float, n_samples: int, last_sensing_time: float) -> LocatingVerdict:
        """``last_sensing_time``: the last time any agent of the swarm had b = 1."""
        if self.stabilised(n_samples):
            return LocatingVerdict.LOCATED
        if time - last_sensing_time >= self.rule.lost_timeout:
            return LocatingVerdict.LOST
        if time - self._started_at >= self.rule.max_duration:
            return LocatingVerdict.TIMED_OUT
        return LocatingVerdict.CONTINUE

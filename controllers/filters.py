"""Per-agent sensor processing of Sections 2 and 4: Eq. 20 (the registered targets'
model signal subtracted), the scalar Kalman filter (Eq. 2-3) and the two-sided CUSUM
threshold check (Eq. 7-9).

Each equation has a readable numpy function (the specification and test oracle:
:func:`subtract_registered`, :func:`kalman_step`, :func:`cusum_step`); the control step
runs :func:`filter_agents`, one compiled pass over the agents doing all three.
They work on whole-fleet state arrays of shape (N,), in place. A reading may be
missing (sensor dropout, failed agent): pass ``valid=False`` for it, or give a
non-finite value. A missing reading is never treated as a zero reading.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from numba import njit

from controllers.signal_model import CUT_GAUSSIAN, g_sq, max_slope, noise_sigma_from_psnr, signal

# Paper Fig. 1: B = 0.1 at peak 1. It sits below the disc-edge value
# peak * exp(-2) = 0.135 (width = r_s / 2), so a reading anywhere inside the
# sensing disc pushes U upwards on average.
BASELINE_FRACTION_OF_PEAK = 0.1
# Thresholds in log-likelihood units: the paper drops the factor 2B/sigma^2 of
# Eq. 6 (Z = (2B/sigma^2)(s - B)); thresholds on the unscaled sum therefore are
# lambda * sigma^2 / (2B). The in-control run length of a CUSUM grows roughly as
# exp(lambda) and only weakly on B/sigma, which is why the rule scales this way.
ENTRY_THRESHOLD_LLR = 8.0
EXIT_THRESHOLD_LLR = 4.5


def subtract_registered(positions: np.ndarray, readings: np.ndarray, registered: np.ndarray, peak: float,
                        width: float, sensing_radius: float, profile: int = CUT_GAUSSIAN,
                        skip: np.ndarray | None = None) -> np.ndarray:
    """Eq. 20: the readings (N,) less the model signal g of every registered target (M', 2);
    ``skip`` (N,): the registration an agent does not subtract (-1: none; ours, see
    ``controllers.step.start_locating``)."""
    out = np.array(readings, dtype=float)
    if len(registered):
        diff = positions[:, None, :] - registered[None, :, :]
        r = np.sqrt(np.einsum("ijk,ijk->ij", diff, diff))
        g = signal(r, peak, width, sensing_radius, profile)
        if skip is not None:
            g[np.asarray(skip)[:, None] == np.arange(len(registered))[None, :]] = 0.0
        out -= g.sum(axis=1)
    return out


def _missing_mask(s: np.ndarray, valid: np.ndarray | None) -> np.ndarray:
    usable = np.isfinite(s)
    if valid is not None:
        usable &= valid
    return usable


def kalman_step(
    f: np.ndarray,
    P: np.ndarray,
    s: np.ndarray,
    Q: float,
    R: float,
    valid: np.ndarray | None = None,
) -> None:
    """One step of the scalar Kalman filter of Eq. 2-3 for all agents, in place.

    Eq. 2:  P_k = P_{k-1} R / (P_{k-1} + R) + Q
    Eq. 3:  f_k = f_{k-1} + P_k (s_k - f_{k-1}) / (P_k + R)

    ``P`` is the paper's P: the *prior* (predicted) variance of step k, the one
    the gain of Eq. 3 uses. Eq. 2 folds the previous reading into the variance
    lazily (``P R/(P+R)`` is the posterior of step k-1) and then predicts (+Q).
    Initialise ``P`` with, e.g., :func:`kalman_steady_state_variance`.

    Missing readings (``valid`` False, or ``s`` not finite) are Eq. 2-3 with
    R_i(t_k) -> infinity (the paper lets R vary per step): the gain is zero, so
    ``f`` is kept, and Eq. 2 reduces to prediction only, ``P_k = P_{k-1} + Q``.
    A run of m missing readings therefore grows P by m Q: the filter trusts its
    old estimate less the longer it has had no data. (In this lazy form the
    last reading before a gap is folded into P only at the first reading after
    it, so P is slightly above a textbook predict-only filter's during a gap
    and slightly below it just after; with no gaps and constant R the
    recursion is the textbook filter exactly, see tests/test_filters.py.)
    """
    usable = _missing_mask(s, valid)
    posterior = P * R / (P + R)
    # Missing reading: R -> inf makes Eq. 2's first term P itself.
    np.copyto(posterior, P, where=~usable)
    np.add(posterior, Q, out=P)
    gain = P / (P + R)
    innovation = np.subtract(s, f, out=posterior)
    innovation *= gain
    np.add(f, innovation, out=f, where=usable)


def kalman_steady_state_variance(Q: float, R: float) -> float:
    """Fixed point of Eq. 2, P = P R/(P + R) + Q, i.e. P = (Q + sqrt(Q^2 + 4 Q R)) / 2."""
    return 0.5 * (Q + math.sqrt(Q * Q + 4.0 * Q * R))


def cusum_step(
    U: np.ndarray,
    L: np.ndarray,
    b: np.ndarray,
    s: np.ndarray,
    B: float,
    U_bar: float,
    L_bar: float,
    valid: np.ndarray | None = None,
) -> np.ndarray:
    """One step of the two-sided CUSUM of Eq. 7-9 on raw readings, in place.

    Eq. 7:  U_k = max(0, s_k - B + U_{k-1})
    Eq. 8:  L_k = min(0, s_k - B + L_{k-1})
    Eq. 9:  b_k = 1 if b_{k-1} = 0 and U_k > U_bar;
            b_k = 0 if b_{k-1} = 1 and L_k < L_bar;  else b_k = b_{k-1}.

    On any status change both U and L restart at 0 (the paper resets "the
    corresponding" one). The reset that matters is of the statistic watching
    for the *next* change: a long stay outside drives L far negative, so
    without resetting L on 0 -> 1 the agent would drop back to b = 0 at once;
    a long stay inside drives U far positive, so U must restart on 1 -> 0.
    Resetting the other statistic as well changes no decision (it is not read
    until it is reset again) and keeps both near zero after a change.

    ``b`` may be bool or an integer dtype. Missing readings (``valid`` False or
    ``s`` not finite) leave U, L and b unchanged.

    Returns a new bool array (N,): True where b changed at this step.
    """
    usable = _missing_mask(s, valid)
    excess = s - B
    np.add(U, excess, out=U, where=usable)
    np.maximum(U, 0.0, out=U)
    np.add(L, excess, out=L, where=usable)
    np.minimum(L, 0.0, out=L)
    outside = b == 0
    entered = usable & outside & (U > U_bar)
    left = usable & ~outside & (L < L_bar)
    changed = entered | left
    b[entered] = 1
    b[left] = 0
    np.copyto(U, 0.0, where=changed)
    np.copyto(L, 0.0, where=changed)
    return changed


def _default_sigma() -> float:
    return noise_sigma_from_psnr(1.0, 10.5)


@dataclass(frozen=True)
class FilterParams:
    """Parameters of the Kalman filter (Q, R) and of the CUSUM (B, U_bar, L_bar).

    The defaults are ``FilterParams.for_noise(sigma)`` at the project's noise,
    sigma = 10**(-10.5/20) ~ 0.2985, peak 1, width 0.5, r_s 1, one reading per
    0.05 length units travelled: B = 0.1, U_bar ~ 3.57, L_bar ~ -2.01,
    Q ~ 3.68e-3, R ~ 8.91e-2. Measured by Monte Carlo (4e7 agent-steps of pure
    noise; 4000 agents per step level):

    - false entries (0 -> 1) on pure noise: ~3.4e-5 per agent-step;
    - entry delay after a step to 0.43 (in-radius mean): mean ~10.7 readings
      (p99 ~19); to 0.3: mean ~17 (p99 ~36); to the edge value 0.135: ~74;
    - exit delay after a step 0.43 -> 0: mean ~19 readings (p99 ~55);
    - false exits (1 -> 0) at a steady 0.43: ~5e-8 per agent-step; at 0.3:
      ~2e-5; near the disc edge (0.135) ~8e-3, i.e. the status flickers there.

    The Kalman filter at these Q, R has steady-state gain ~0.18 and reduces
    pure noise to a standard deviation of ~0.095 ~ sigma/3.
    """

    B: float = BASELINE_FRACTION_OF_PEAK
    U_bar: float = ENTRY_THRESHOLD_LLR * _default_sigma() ** 2 / (2 * BASELINE_FRACTION_OF_PEAK)
    L_bar: float = -EXIT_THRESHOLD_LLR * _default_sigma() ** 2 / (2 * BASELINE_FRACTION_OF_PEAK)
    Q: float = (math.exp(-0.5) / 0.5 * 0.05) ** 2
    R: float = _default_sigma() ** 2

    @classmethod
    def for_noise(
        cls,
        sigma: float,
        peak: float = 1.0,
        width: float = 0.5,
        step_length: float = 0.05,
        sensing_radius: float | None = None,
        profile: int = CUT_GAUSSIAN,
    ) -> "FilterParams":
        """Derive the parameters from the noise level and the signal model.

        - R = sigma^2 (Section 2.1: the square of the noise amplitude).
        - B = 0.1 peak (Fig. 1), below the disc-edge value peak exp(-2).
        - U_bar = 8 sigma^2/(2B), L_bar = -4.5 sigma^2/(2B): fixed thresholds
          in the log-likelihood units of Eq. 6. By Siegmund's approximation
          the false-entry rate on pure noise is then ~2 x^2 exp(-(8 + 2.33 x))
          with x = B/sigma, whose maximum over all sigma is ~7e-5 per
          agent-step (x ~ 0.86); measured 6.7e-5 at sigma = 0.117, 3.4e-5 at
          0.2985, 1.2e-5 at 0.6. The entry delay grows with sigma^2 instead.
        - Q = (max |g'| * step_length)^2 (max |g'| = peak exp(-1/2)/width for the
          cut Gaussian; ``signal_model.max_slope`` for any profile): the square of the
          largest change of the signal between two readings (Section 2.1),
          ``step_length`` = speed * sensing interval. ``sensing_radius`` defaults to
          2 width.
        """
        if not (sigma > 0 and peak > 0 and width > 0 and step_length > 0):
            raise ValueError("sigma, peak, width and step_length must be positive")
        B = BASELINE_FRACTION_OF_PEAK * peak
        llr_unit = sigma**2 / (2.0 * B)
        slope = max_slope(peak, width, 2.0 * width if sensing_radius is None else sensing_radius, profile)
        return cls(
            B=B,
            U_bar=ENTRY_THRESHOLD_LLR * llr_unit,
            L_bar=-EXIT_THRESHOLD_LLR * llr_unit,
            Q=(slope * step_length) ** 2,
            R=sigma**2,
        )


@njit(cache=True)
def filter_agents(positions, readings, valid, working, registered, n_registered, skip, sig, Q, R, B, U_bar, L_bar,
                  kalman_f, kalman_P, cusum_U, cusum_L, status_b, corrected):
    """Eq. 20, 2-3 and 7-9 for every agent in one pass, in place (the control step's filters).

    ``corrected`` gets the reading less the model signal of the first ``n_registered`` rows of
    ``registered`` (Eq. 20), but for row ``skip[i]`` of agent i (-1: none); then Eq. 2-3 on
    ``kalman_f``/``kalman_P`` and Eq. 7-9 on ``cusum_U``/``cusum_L``/``status_b``, exactly as :func:`kalman_step` and
    :func:`cusum_step` define them (a reading is missing where ``valid`` is False or the
    corrected value is not finite, and for every agent not ``working``: prediction only,
    CUSUM unchanged).
    """
    for i in range(positions.shape[0]):
        s = readings[i]
        px = positions[i, 0]
        py = positions[i, 1]
        for k in range(n_registered):
            if k == skip[i]:
                continue
            dx = px - registered[k, 0]
            dy = py - registered[k, 1]
            d2 = dx * dx + dy * dy
            if d2 < sig.rs_sq or d2 != d2:
                s -= g_sq(d2, sig)
        corrected[i] = s
        usable = valid[i] and working[i] and math.isfinite(s)
        p = kalman_P[i]
        if usable:
            p = p * R / (p + R)
        p += Q
        kalman_P[i] = p
        u = cusum_U[i]
        lo = cusum_L[i]
        if usable:
            f = kalman_f[i]
            kalman_f[i] = f + (s - f) * (p / (p + R))
            excess = s - B
            u = max(0.0, u + excess)
            lo = min(0.0, lo + excess)
            if status_b[i] == 0:
                if u > U_bar:
                    status_b[i] = 1
                    u = 0.0
                    lo = 0.0
            elif lo < L_bar:
                status_b[i] = 0
                u = 0.0
                lo = 0.0
        cusum_U[i] = u
        cusum_L[i] = lo

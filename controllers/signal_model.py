"""The agents' model of a target's signal, g(r) of Eq. 1.

The paper assumes g is isotropic, smooth, decaying, identical for all targets,
known to the agents (Section 4) and cut off at the sensing radius r_s. Section 5
says the signals are Gaussian. Two profiles, both Gaussian of width w inside r_s
(``profile`` codes):

- ``CUT_GAUSSIAN`` (0): g(r) = peak exp(-r^2 / 2w^2) for r < r_s, else 0. With
  w = r_s / 2 it jumps from peak e^-2 = 0.135 peak to 0 at r_s.
- ``TAPERED_GAUSSIAN`` (1): the Gaussian less its first-order expansion in r^2 at
  r_s^2, renormalised to the same peak,

      g(r) = peak [E(r^2) - E_s (1 + (r_s^2 - r^2) / 2w^2)] / [1 - E_s (1 + r_s^2 / 2w^2)],

  E(u) = exp(-u / 2w^2), E_s = E(r_s^2), for r < r_s, else 0. It is smooth inside,
  decreasing, and reaches 0 at r_s with zero slope (g and g' continuous), which is
  what the paper's "drops to zero at some r_s" and "smooth" ask for, while keeping the
  Gaussian shape Section 5 names.

The world (``swarmsim.world.sensing``) evaluates the true field with this same g,
which is what "the form of g(r) is known by the agents" means. Each profile has a
readable numpy function (:func:`signal`) and the compiled ones the control step uses
(:func:`g_sq`, :func:`g_and_slope_sq`), which take the squared distance: Eq. 19's fit
needs no square root. Eq. 19's sums over a register use :func:`g_sq_vec` and
:func:`g_and_slope_sq_vec`, the same g with an exp that vectorises with the loop
(``controllers.vector_math``).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from controllers import vector_math

CUT_GAUSSIAN = 0
TAPERED_GAUSSIAN = 1
PROFILES = {"cut-gaussian": CUT_GAUSSIAN, "tapered-gaussian": TAPERED_GAUSSIAN}


def _taper(width: float, sensing_radius: float) -> tuple[float, float]:
    """(E_s, 1 / normalisation) of the tapered profile."""
    e_s = math.exp(-0.5 * (sensing_radius / width) ** 2)
    norm = 1.0 - e_s * (1.0 + 0.5 * (sensing_radius / width) ** 2)
    return e_s, 1.0 / norm


def signal(r: np.ndarray | float, peak: float, width: float, sensing_radius: float,
           profile: int = CUT_GAUSSIAN) -> np.ndarray:
    """Signal strength g(r) at distance ``r`` from one target (Eq. 1), zero from r_s on."""
    r = np.asarray(r, dtype=float)
    gauss = np.exp(-0.5 * (r / width) ** 2)
    if profile == TAPERED_GAUSSIAN:
        e_s, inv_norm = _taper(width, sensing_radius)
        gauss = (gauss - e_s * (1.0 + 0.5 * (sensing_radius**2 - r**2) / width**2)) * inv_norm
    return np.where(r < sensing_radius, peak * gauss, 0.0)


def gaussian_signal(r, peak: float, width: float, sensing_radius: float) -> np.ndarray:
    """The cut Gaussian profile (``signal`` with ``CUT_GAUSSIAN``)."""
    return signal(r, peak, width, sensing_radius, CUT_GAUSSIAN)


def max_slope(peak: float, width: float, sensing_radius: float, profile: int = CUT_GAUSSIAN) -> float:
    """max_r |g'(r)|: the largest change of the signal per unit distance (for the Kalman Q).

    The Gaussian's slope peaks at r = w with peak e^-1/2 / w. The tapered profile's slope is
    the Gaussian's less the linear term's, -g'(r) = peak r (E(r^2) - E_s) / (w^2 norm),
    maximised numerically on a fine grid (it is smooth and unimodal on [0, r_s]).
    """
    if profile == CUT_GAUSSIAN:
        return peak * math.exp(-0.5) / width
    r = np.linspace(0.0, sensing_radius, 20001)
    e_s, inv_norm = _taper(width, sensing_radius)
    slope = peak * r * (np.exp(-0.5 * (r / width) ** 2) - e_s) * inv_norm / width**2
    return float(slope.max())


def noise_sigma_from_psnr(peak: float, psnr_db: float) -> float:
    """Noise standard deviation for a peak signal-to-noise ratio PSNR = 20 log10(peak / sigma) (Section 5)."""
    return float(peak / 10.0 ** (psnr_db / 20.0))


class Signal(NamedTuple):
    """g's constants, computed once (:func:`make_signal`): what the compiled kernels take."""

    peak: float
    width: float
    rs: float
    profile: int
    h: float        # 1 / 2w^2
    rs_sq: float
    e_s: float      # E(r_s^2) (tapered profile)
    scale: float    # peak / normalisation (tapered profile)


def make_signal(peak: float, width: float, sensing_radius: float, profile: int = CUT_GAUSSIAN) -> Signal:
    if profile not in PROFILES.values():
        raise ValueError(f"unknown signal profile {profile!r}; allowed: {sorted(PROFILES.values())}")
    e_s, inv_norm = _taper(width, sensing_radius)
    return Signal(float(peak), float(width), float(sensing_radius), int(profile), 0.5 / (width * width),
                  sensing_radius * sensing_radius, e_s, peak * inv_norm)


@njit(cache=True, inline="always")
def _g_of(e, d2, sig):
    """g at squared distance d2 < r_s^2 from E = exp(-d2 / 2w^2)."""
    if sig.profile == TAPERED_GAUSSIAN:
        return sig.scale * (e - sig.e_s * (1.0 + (sig.rs_sq - d2) * sig.h))
    return sig.peak * e


@njit(cache=True, inline="always")
def _g_and_slope_of(e, d2, sig):
    """(g, dg/d(d2)) at squared distance d2 < r_s^2 from E = exp(-d2 / 2w^2)."""
    g = _g_of(e, d2, sig)
    if sig.profile == TAPERED_GAUSSIAN:
        return g, sig.scale * sig.h * (sig.e_s - e)
    return g, -sig.h * g


@njit(cache=True, inline="always")
def g_sq(d2, sig):
    """g at squared distance ``d2`` (compiled; :func:`signal` of sqrt(d2)); NaN in, NaN out."""
    if not d2 < sig.rs_sq:
        return 0.0 if d2 == d2 else d2
    return _g_of(math.exp(-d2 * sig.h), d2, sig)


@njit(cache=True, inline="always")
def g_and_slope_sq(d2, sig):
    """(g, dg/d(d2)) at squared distance ``d2``; both 0 from r_s on (Eq. 19's Jacobian)."""
    if not d2 < sig.rs_sq:
        return 0.0, 0.0
    return _g_and_slope_of(math.exp(-d2 * sig.h), d2, sig)


@njit(cache=True, inline="always")
def g_sq_vec(d2, sig):
    """:func:`g_sq` for a loop compiled to be vectorised (``controllers.vector_math``: its exp
    inlines; elsewhere, one call at a time, libm's is faster)."""
    if not d2 < sig.rs_sq:
        return 0.0 if d2 == d2 else d2
    return _g_of(vector_math.exp(-d2 * sig.h), d2, sig)


@njit(cache=True, inline="always")
def g_and_slope_sq_vec(d2, sig):
    """:func:`g_and_slope_sq` for a loop compiled to be vectorised (as :func:`g_sq_vec`)."""
    if not d2 < sig.rs_sq:
        return 0.0, 0.0
    return _g_and_slope_of(vector_math.exp(-d2 * sig.h), d2, sig)

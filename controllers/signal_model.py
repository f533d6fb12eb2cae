"""The agents' model of a target's signal, g(r) of Eq. 1.

The paper assumes g is isotropic, smooth, decaying, identical for all targets,
known to the agents (Section 4) and cut off at the sensing radius r_s. Section 5
says the signals are Gaussian. We use

    g(r) = peak * exp(-r**2 / (2 * width**2))   for r < r_s,   0 otherwise.

The world (``swarmsim.world.sensing``) evaluates the true field with this same
function, which is what "the form of g(r) is known by the agents" means.
"""

from __future__ import annotations

import numpy as np


def gaussian_signal(r: np.ndarray | float, peak: float, width: float, sensing_radius: float) -> np.ndarray:
    """Signal strength g(r) at distance ``r`` from one target (Eq. 1), with the hard cut-off at r_s."""
    r = np.asarray(r, dtype=float)
    return np.where(r < sensing_radius, peak * np.exp(-0.5 * (r / width) ** 2), 0.0)


def noise_sigma_from_psnr(peak: float, psnr_db: float) -> float:
    """Noise standard deviation for a peak signal-to-noise ratio PSNR = 20 log10(peak / sigma) (Section 5)."""
    return float(peak / 10.0 ** (psnr_db / 20.0))

"""Targets and their true signal field: the world side of Eq. 1 without the noise.

Targets sit at uniformly random positions (overlaps allowed); every target emits the same
signal g(r) of ``controllers.signal_model`` (the agents know its form, Section 4).
:class:`TargetField` is the readable numpy field; the sensor's compiled kernel
(``swarmsim.world.sensing``) computes the same sum.
"""

from __future__ import annotations

import numpy as np

from controllers.signal_model import CUT_GAUSSIAN, signal


def place_targets(rng: np.random.Generator, n_targets: int, arena_size: float, margin: float = 0.0) -> np.ndarray:
    """M target positions uniform in [margin, L - margin]^2, (M, 2)."""
    return rng.uniform(margin, arena_size - margin, size=(n_targets, 2))


class TargetField:
    """The true signal field: the sum over targets in range of g(|y_j - x|) (Eq. 1 without noise)."""

    def __init__(self, targets: np.ndarray, peak: float, width: float, sensing_radius: float,
                 profile: int = CUT_GAUSSIAN):
        self.targets = np.asarray(targets, dtype=float).reshape(-1, 2)
        self.peak, self.width, self.rs, self.profile = peak, width, sensing_radius, profile

    def signal(self, positions: np.ndarray) -> np.ndarray:
        """Noise-free signal (N,) at each position (N, 2)."""
        if len(self.targets) == 0:
            return np.zeros(len(positions))
        diff = positions[:, None, :] - self.targets[None, :, :]
        r = np.sqrt(np.einsum("ijk,ijk->ij", diff, diff))
        return signal(r, self.peak, self.width, self.rs, self.profile).sum(axis=1)

"""Targets, their signal field and the sensor noise: the world side of Eq. 1.

Targets sit at uniformly random positions (overlaps allowed); every target emits the
same signal g(r) of ``controllers.signal_model`` (the agents know its form, Section 4).
Noise is a pluggable ``corrupt(value, rng)`` so other noise families drop in.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from controllers.fused import sense
from controllers.signal_model import gaussian_signal


class Noise(Protocol):
    def corrupt(self, value: np.ndarray, rng: np.random.Generator) -> np.ndarray: ...


@dataclass(frozen=True)
class GaussianNoise:
    """Independent Gaussian white noise n_i(t_k) of Eq. 1, per agent per sensing step."""

    sigma: float

    def corrupt(self, value: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Add the noise to ``value`` in place and return it."""
        value += self.sigma * rng.standard_normal(value.shape)
        return value


def place_targets(rng: np.random.Generator, n_targets: int, arena_size: float, margin: float = 0.0) -> np.ndarray:
    """M target positions uniform in [margin, L - margin]^2, (M, 2)."""
    return rng.uniform(margin, arena_size - margin, size=(n_targets, 2))


class TargetField:
    """The true signal field: the sum over targets in range of g(|y_j - x|) (Eq. 1 without noise)."""

    def __init__(self, targets: np.ndarray, peak: float, width: float, sensing_radius: float):
        self.targets = np.asarray(targets, dtype=float).reshape(-1, 2)
        self.peak, self.width, self.rs = peak, width, sensing_radius

    def signal(self, positions: np.ndarray) -> np.ndarray:
        """Noise-free signal (N,) at each position (N, 2)."""
        if len(self.targets) == 0:
            return np.zeros(len(positions))
        diff = positions[:, None, :] - self.targets[None, :, :]
        r = np.sqrt(np.einsum("ijk,ijk->ij", diff, diff))
        return gaussian_signal(r, self.peak, self.width, self.rs).sum(axis=1)


class SensorModel:
    """Raw readings s_i(t_k) of Eq. 1: true field plus noise."""

    #: Sensing steps of Gaussian noise drawn at once on the fast path.
    NOISE_BLOCK = 256

    def __init__(self, field: TargetField, noise: Noise, rng: np.random.Generator, fast: bool = True):
        self.field, self.noise, self.rng = field, noise, rng
        self.true_signal = np.zeros(0)
        # Fast path (Gaussian noise only): one numba kernel for the field and the noise, with
        # the standard normals drawn NOISE_BLOCK steps at a time. A Generator fills a (K, N)
        # block with the same numbers as K draws of (N,), so the readings are the same bits.
        self.fast = fast and type(noise) is GaussianNoise
        self._z = np.zeros((0, 0))
        self._z_row = 0
        self._scratch = np.zeros(max(1, len(field.targets)))

    def read(self, positions: np.ndarray) -> np.ndarray:
        if self.fast:
            return self._read_fast(positions)
        self.true_signal = self.field.signal(positions)
        return self.noise.corrupt(self.true_signal.copy(), self.rng)

    def _read_fast(self, positions: np.ndarray) -> np.ndarray:
        n = positions.shape[0]
        if self._z_row >= self._z.shape[0] or self._z.shape[1] != n:
            self._z = self.rng.standard_normal((self.NOISE_BLOCK, n))
            self._z_row = 0
        z = self._z[self._z_row]
        self._z_row += 1
        f = self.field
        self.true_signal = np.empty(n)
        readings = np.empty(n)
        sense(positions, f.targets, f.peak, f.width, f.rs, self.noise.sigma, z, self._scratch, self.true_signal, readings)
        return readings

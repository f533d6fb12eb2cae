"""Targets, their signal field and the sensor noise: the world side of Eq. 1.

Targets sit at uniformly random positions (overlaps allowed); every target emits the
same signal g(r) of ``controllers.signal_model`` (the agents know its form, Section 4).
Noise is a pluggable ``corrupt(value, rng)`` so other noise families drop in: Gaussian
(the paper's), Student-t and Laplace, all with the variance sigma^2 the PSNR prescribes
(:func:`make_noise`). The sensor may also lose readings (``dropout``, issue 8).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import math

import numpy as np

from controllers.fused import sense
from controllers.signal_model import gaussian_signal


class Noise(Protocol):
    def corrupt(self, value: np.ndarray, rng: np.random.Generator) -> np.ndarray: ...


class ScaledNoise:
    """Noise ``sigma * z`` with z drawn i.i.d. of zero mean and unit variance by :meth:`standard`.

    Every family below is one: ``corrupt`` adds ``sigma * standard(rng, shape)``, and the
    sensor's fast path draws the same z in blocks (a Generator fills a (K, N) block with the
    numbers of K draws of (N,), element by element) and adds ``sigma * z`` in its kernel: the
    same operations, so the same bits as ``corrupt``.
    """

    sigma: float

    def standard(self, rng: np.random.Generator, shape) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def corrupt(self, value: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Add the noise to ``value`` in place and return it."""
        value += self.sigma * self.standard(rng, value.shape)
        return value


@dataclass(frozen=True)
class GaussianNoise(ScaledNoise):
    """Independent Gaussian white noise n_i(t_k) of Eq. 1, per agent per sensing step."""

    sigma: float

    def standard(self, rng: np.random.Generator, shape) -> np.ndarray:
        return rng.standard_normal(shape)


@dataclass(frozen=True)
class StudentTNoise(ScaledNoise):
    """Heavy-tailed noise: Student-t with ``nu`` > 2 degrees of freedom, scaled to variance sigma^2.

    A t variate has variance nu / (nu - 2); z = sqrt((nu - 2) / nu) t has unit variance.
    """

    sigma: float
    nu: float

    def __post_init__(self):
        if not (self.nu > 2 and math.isfinite(self.nu)):
            raise ValueError(f"Student-t noise needs a finite nu > 2 for a finite variance (got {self.nu!r})")

    def standard(self, rng: np.random.Generator, shape) -> np.ndarray:
        return math.sqrt((self.nu - 2.0) / self.nu) * rng.standard_t(self.nu, shape)


@dataclass(frozen=True)
class LaplaceNoise(ScaledNoise):
    """Laplace (double-exponential) noise with variance sigma^2: scale sigma / sqrt(2)."""

    sigma: float

    def standard(self, rng: np.random.Generator, shape) -> np.ndarray:
        return rng.laplace(0.0, 1.0 / math.sqrt(2.0), shape)


def make_noise(family: str, sigma: float, nu: float = 3.0) -> ScaledNoise:
    """The noise of ``FaultParams.noise``: "gaussian", "student-t" (with ``nu``) or "laplace"."""
    if family == "gaussian":
        return GaussianNoise(sigma)
    if family == "student-t":
        return StudentTNoise(sigma, nu)
    if family == "laplace":
        return LaplaceNoise(sigma)
    raise ValueError(f"unknown noise family {family!r}; allowed: gaussian, student-t, laplace")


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
    """Raw readings s_i(t_k) of Eq. 1: true field plus noise, some of them lost.

    ``dropout`` P: each reading is lost with probability P, independently per agent per
    step; ``disabled`` (N,) bool, settable: agents (failed ones) that give no reading at all.
    After :meth:`read`, ``valid`` (N,) says which readings exist; a lost reading is NaN in
    the returned array as well (it has no value), and the controller is passed ``valid``.
    The dropout draws come from ``dropout_rng``, a child of the sensor's Generator
    (``rng.spawn(1)``, which draws nothing from ``rng``), so the noise stream, and with it
    every reading that is not lost, is the same as without dropout, on both paths.
    """

    #: Sensing steps of noise drawn at once on the fast path.
    NOISE_BLOCK = 256

    def __init__(self, field: TargetField, noise: Noise, rng: np.random.Generator, fast: bool = True,
                 dropout: float = 0.0):
        if not 0.0 <= dropout < 1.0:
            raise ValueError(f"dropout must be a probability in [0, 1) (got {dropout!r})")
        self.field, self.noise, self.rng = field, noise, rng
        self.true_signal = np.zeros(0)
        self.dropout = float(dropout)
        self.dropout_rng = rng.spawn(1)[0] if dropout > 0 else None
        self.disabled: np.ndarray | None = None
        self.valid: np.ndarray | None = None  # None: every reading of the last step exists
        # Fast path (noise sigma * z with a `standard` z, i.e. every ScaledNoise): one numba
        # kernel for the field and the noise, with z drawn NOISE_BLOCK steps at a time. A
        # Generator fills a (K, N) block with the same numbers as K draws of (N,), so the
        # readings are the same bits as the reference's.
        self.fast = fast and isinstance(noise, ScaledNoise)
        self._z = np.zeros((0, 0))
        self._z_row = 0
        self._scratch = np.zeros(max(1, len(field.targets)))

    def read(self, positions: np.ndarray) -> np.ndarray:
        if self.fast:
            readings = self._read_fast(positions)
        else:
            self.true_signal = self.field.signal(positions)
            readings = self.noise.corrupt(self.true_signal.copy(), self.rng)
        if self.dropout_rng is None and self.disabled is None:
            self.valid = None
            return readings
        valid = np.ones(positions.shape[0], dtype=bool)
        if self.dropout_rng is not None:
            np.greater_equal(self.dropout_rng.random(positions.shape[0]), self.dropout, out=valid)
        if self.disabled is not None:
            valid &= ~self.disabled
        readings[~valid] = np.nan
        self.valid = valid
        return readings

    def _read_fast(self, positions: np.ndarray) -> np.ndarray:
        n = positions.shape[0]
        if self._z_row >= self._z.shape[0] or self._z.shape[1] != n:
            self._z = self.noise.standard(self.rng, (self.NOISE_BLOCK, n))
            self._z_row = 0
        z = self._z[self._z_row]
        self._z_row += 1
        f = self.field
        self.true_signal = np.empty(n)
        readings = np.empty(n)
        sense(positions, f.targets, f.peak, f.width, f.rs, self.noise.sigma, z, self._scratch, self.true_signal, readings)
        return readings

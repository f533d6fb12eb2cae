"""Sensor noise n_i(t_k) of Eq. 1: a pluggable ``corrupt(value, rng)`` per noise family.

Gaussian (the paper's), Student-t and Laplace, all with the variance sigma^2 the PSNR
prescribes (:func:`make_noise`). Every family is a :class:`ScaledNoise`: ``sigma * z``
with z of zero mean and unit variance drawn by ``standard(rng, shape)``, which is what
lets the sensor draw whole blocks of z ahead (``swarmsim.world.sensing``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np


class Noise(Protocol):
    def corrupt(self, value: np.ndarray, rng: np.random.Generator) -> np.ndarray: ...


class ScaledNoise:
    """Noise ``sigma * z`` with z drawn i.i.d. of zero mean and unit variance by :meth:`standard`.

    Every family below is one: ``corrupt`` adds ``sigma * standard(rng, shape)``; the sensor
    draws the same z in blocks (a Generator fills a (K, N) block with the numbers of K draws
    of (N,), element by element) and adds ``sigma * z`` in its compiled kernel.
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

"""controllers.vector_math.exp: libm's exp to 1 ulp, in a vectorised loop and called alone.

What a wrong implementation would show: a wrong polynomial coefficient or a lost low part of
ln 2 moves results by far more than 1 ulp (the planted defects below); a wrong exponent bias
by a factor 2; a wrong range guard turns NaN into a number or e^-750 into garbage.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from numba import njit

from controllers import vector_math
from controllers.vector_math import VECTOR_FASTMATH, exp
from test_oracle import compile_variant


def _kernels(exp_fn):
    @njit(fastmath=VECTOR_FASTMATH)
    def in_loop(x, out):  # the way Eq. 19's sums call it: vectorised by LLVM
        for i in range(x.shape[0]):
            out[i] = exp_fn(x[i])

    @njit
    def alone(x, out):  # one call at a time, no fast-math flags
        for i in range(x.shape[0]):
            out[i] = exp_fn(x[i])

    return in_loop, alone


IN_LOOP, ALONE = _kernels(exp)


@njit
def _libm(x, out):
    for i in range(x.shape[0]):
        out[i] = math.exp(x[i])


def ulps_from_libm(kernel, x):
    ours, libm = np.empty_like(x), np.empty_like(x)
    kernel(x, ours)
    _libm(x, libm)
    return np.abs(ours - libm) / np.spacing(libm)


@pytest.mark.parametrize("kernel", [IN_LOOP, ALONE], ids=["vectorised", "alone"])
@pytest.mark.parametrize("low, high", [(-708.0, 709.0), (-30.0, 0.0), (-2.0, 0.0), (-1e-3, 1e-3)])
def test_exp_within_one_ulp_of_libm(kernel, low, high):
    x = np.random.default_rng(7).uniform(low, high, 100_000)
    assert ulps_from_libm(kernel, x).max() <= 1.0


@pytest.mark.parametrize("kernel", [IN_LOOP, ALONE], ids=["vectorised", "alone"])
def test_exp_exact_points_and_range_ends(kernel):
    x = np.array([0.0, -0.0, 1.0, -1.0, math.log(2.0), -708.0, 709.0, 710.0, 1e300,
                  -708.5, -745.1, -1e300, -math.inf, math.inf, math.nan])
    out = np.empty_like(x)
    kernel(x, out)
    assert out[0] == 1.0 and out[1] == 1.0
    assert abs(out[2] - math.e) <= np.spacing(math.e) and abs(out[3] - 1.0 / math.e) <= np.spacing(1.0 / math.e)
    assert abs(out[4] - 2.0) <= np.spacing(2.0)
    assert abs(out[5] - math.exp(-708.0)) <= np.spacing(math.exp(-708.0))
    assert abs(out[6] - math.exp(709.0)) <= np.spacing(math.exp(709.0))
    assert np.all(out[7:9] == out[6])            # held at e^709: finite, never inf
    assert np.all(out[9:13] == 0.0)              # below the normal range: 0
    assert out[13] == out[6] and math.isnan(out[14])


@pytest.mark.parametrize("old, new", [
    ("1.0 / 120,", "1.0 / 121,"),                                   # a Taylor coefficient wrong
    ("    r = (x - k * _LN2_HI) - k * _LN2_LO\n", "    r = x - k * _LN2_HI\n"),   # ln 2's low part lost
    ("(int(k) + 1023) << 52", "(int(k) + 1022) << 52"),            # the exponent's bias off by one
], ids=["coefficient", "ln2-low-part", "bias"])
def test_planted_defects_in_exp_are_caught(old, new):
    variant = compile_variant(vector_math, [(old, new)])
    in_loop, _ = _kernels(variant.exp)
    x = np.random.default_rng(7).uniform(-30.0, 0.0, 100_000)
    assert ulps_from_libm(in_loop, x).max() > 1.0

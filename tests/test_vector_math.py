"""controllers.vector_math: exp, sincos and atan2 against libm's, in a vectorised loop and called alone.

Measured here: exp within 1 ulp of libm's, sin, cos and atan2 within 2. Asserted: 2 and 4, which
leaves room for another machine's libm (glibc's exp is itself within 0.52 ulp of the true value,
other libraries' less tightly) and for another target's choice of fused multiply-adds; every
planted defect below is off by far more. What a wrong implementation would show: a wrong
polynomial coefficient or a lost low part of ln 2 or pi / 2 moves results by far more (the
planted defects below); a wrong exponent bias by a factor 2; a quadrant mixed up by a sign or
a swap; a wrong range guard turns NaN into a number or e^-750 into garbage.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from numba import njit

from controllers import vector_math
from controllers.vector_math import VECTOR_FASTMATH, atan2, exp, sincos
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
EXP_ULPS = 2.0    # asserted bounds (module docstring)
TRIG_ULPS = 4.0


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
def test_exp_within_two_ulp_of_libm(kernel, low, high):
    x = np.random.default_rng(7).uniform(low, high, 100_000)
    assert ulps_from_libm(kernel, x).max() <= EXP_ULPS


@pytest.mark.parametrize("kernel", [IN_LOOP, ALONE], ids=["vectorised", "alone"])
def test_exp_exact_points_and_range_ends(kernel):
    x = np.array([0.0, -0.0, 1.0, -1.0, math.log(2.0), -708.0, 709.0, 710.0, 1e300,
                  -708.5, -745.1, -1e300, -math.inf, math.inf, math.nan])
    out = np.empty_like(x)
    kernel(x, out)
    assert out[0] == 1.0 and out[1] == 1.0
    assert abs(out[2] - math.e) <= 2 * np.spacing(math.e) and abs(out[3] - 1 / math.e) <= 2 * np.spacing(1 / math.e)
    assert abs(out[4] - 2.0) <= 2 * np.spacing(2.0)
    assert abs(out[5] - math.exp(-708.0)) <= 2 * np.spacing(math.exp(-708.0))
    assert abs(out[6] - math.exp(709.0)) <= 2 * np.spacing(math.exp(709.0))
    assert np.all(out[7:9] == out[6])            # held at e^709: finite, never inf
    assert np.all(out[9:13] == 0.0)              # below the normal range: 0
    assert out[13] == out[6] and math.isnan(out[14])


@pytest.mark.parametrize("old, new", [
    ("1.0 / 24, 1.0 / 120, 1.0 / 720", "1.0 / 24, 1.0 / 121, 1.0 / 720"),    # a Taylor coefficient wrong
    ("    r = (x - k * _LN2_HI) - k * _LN2_LO\n", "    r = x - k * _LN2_HI\n"),   # ln 2's low part lost
    ("(int(k) + 1023) << 52", "(int(k) + 1022) << 52"),            # the exponent's bias off by one
], ids=["coefficient", "ln2-low-part", "bias"])
def test_planted_defects_in_exp_are_caught(old, new):
    variant = compile_variant(vector_math, [(old, new)])
    in_loop, _ = _kernels(variant.exp)
    x = np.random.default_rng(7).uniform(-30.0, 0.0, 100_000)
    assert ulps_from_libm(in_loop, x).max() > 100 * EXP_ULPS


# -- sincos and atan2 (the vehicle adapters' headings) -------------------------------------------

def _trig_kernels(sincos_fn, atan2_fn):
    @njit(fastmath=VECTOR_FASTMATH)
    def sin_cos(x, s, c):
        for i in range(x.shape[0]):
            s[i], c[i] = sincos_fn(x[i])

    @njit(fastmath=VECTOR_FASTMATH)
    def angle(y, x, out):
        for i in range(x.shape[0]):
            out[i] = atan2_fn(y[i], x[i])

    return sin_cos, angle


SIN_COS, ANGLE = _trig_kernels(sincos, atan2)


@njit
def _libm_trig(x, y, s, c, a):
    for i in range(x.shape[0]):
        s[i] = math.sin(x[i])
        c[i] = math.cos(x[i])
        a[i] = math.atan2(y[i], x[i])


def trig_ulps(sin_cos, angle, x, y):
    """max ulps from libm's of sin x, cos x and atan2(y, x)."""
    s, c, a, ls, lc, la = (np.empty_like(x) for _ in range(6))
    sin_cos(x, s, c)
    angle(y, x, a)
    _libm_trig(x, y, ls, lc, la)
    return tuple(float((np.abs(ours - libm) / np.spacing(np.abs(libm))).max())
                 for ours, libm in ((s, ls), (c, lc), (a, la)))


@pytest.mark.parametrize("scale", [1.0, 4.0, 1e3, 1e6])
def test_sincos_and_atan2_within_four_ulp_of_libm(scale):
    rng = np.random.default_rng(11)
    x = rng.uniform(-scale, scale, 100_000)
    y = rng.normal(size=x.size) * 10.0 ** rng.uniform(-6, 6, x.size)
    assert max(trig_ulps(SIN_COS, ANGLE, x, y)) <= TRIG_ULPS


def test_sincos_and_atan2_at_exact_points():
    x = np.array([0.0, math.pi / 2, math.pi, -math.pi / 2, 2e6, math.inf, math.nan])
    s, c = np.empty_like(x), np.empty_like(x)
    SIN_COS(x, s, c)
    assert s[0] == 0.0 and c[0] == 1.0
    assert abs(s[1] - 1.0) <= 4e-16 and abs(c[1]) <= 4e-16 and abs(s[2]) <= 4e-16 and abs(c[2] + 1.0) <= 4e-16
    assert abs(s[3] + 1.0) <= 4e-16
    assert np.isnan(s[4:]).all() and np.isnan(c[4:]).all()   # beyond 1.6e6, inf, NaN: NaN
    ys = np.array([0.0, -0.0, 1.0, -1.0, 0.0, -0.0, 3.0, -3.0, 1e-300, 1e300])
    xs = np.array([1.0, 1.0, 0.0, 0.0, -1.0, -1.0, -3.0, -3.0, 1.0, 1e-300])
    out = np.empty_like(xs)
    ANGLE(ys, xs, out)
    expected = np.array([math.atan2(a, b) for a, b in zip(ys, xs)])
    assert np.all(np.abs(out - expected) <= TRIG_ULPS * np.spacing(np.abs(expected)))
    assert np.array_equal(np.signbit(out), np.signbit(expected))


@pytest.mark.parametrize("old, new, which", [
    ("(-1.0 / 6, 1.0 / 120, -1.0 / 5040,", "(-1.0 / 6, 1.0 / 120, -1.0 / 5041,", 0),           # a sine coefficient
    ("    r = ((x - k * _PIO2_1) - k * _PIO2_2) - k * _PIO2_3\n",
     "    r = (x - k * _PIO2_1) - k * _PIO2_3\n", 1),                                            # pi / 2's middle part lost
    ("    c = -sin_r if q == 1.0", "    c = sin_r if q == 1.0", 1),                              # a quadrant's sign
    ("-1.228866684490136173410e2", "-1.228866684490136173410e1", 2),                          # an atan coefficient
    ("    a = _PI - a if math.copysign(1.0, x) < 0.0 else a\n", "", 2),                          # x < 0 not mirrored
], ids=["sin-coefficient", "pio2-part", "cos-quadrant", "atan-coefficient", "atan2-half-plane"])
def test_planted_defects_in_trig_are_caught(old, new, which):
    variant = compile_variant(vector_math, [(old, new)])
    rng = np.random.default_rng(11)
    x = rng.uniform(-1e3, 1e3, 100_000)
    y = rng.normal(size=x.size)
    assert trig_ulps(*_trig_kernels(variant.sincos, variant.atan2), x, y)[which] > 100 * TRIG_ULPS

"""exp, sin and cos, atan2 for the loops the compiler vectorises: Eq. 19's sums over a register,
the pair force of Eq. 12, the vehicle adapters' headings.

numba calls libm for ``math.exp`` and the rest: one call per element, which keeps LLVM from
vectorising the loop around it (numba's PyPI build has no vector maths library). These are the
same functions in plain arithmetic, which LLVM inlines and vectorises with the loop, four or eight
elements at a time: :func:`exp` (Cody-Waite reduction x = k ln 2 + r, |r| <= ln 2 / 2, e^r by its
Taylor polynomial to degree 13, 2^k from the exponent bits), :func:`sincos` and :func:`atan2`.
They agree with libm's to 1 ulp (exp) and 2 (the others) on the machine they were measured on
(tests/test_vector_math.py asserts 2 and 4, room for another libm), not to the bit: the results
they feed are held to the numpy reference at a tolerance, as everywhere (README, Tests). Called
on their own, outside a vectorised loop, they are slower than libm's.

A loop that uses them is compiled with :data:`VECTOR_FASTMATH`: reassociation, so that LLVM
may split its sums into vector lanes, and contraction into fused multiply-adds. The sums of a
register then come out in an order fixed by the compiled code (the same bits on every run of
it on one machine), not in the order of the samples.
"""

from __future__ import annotations

import math

from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

#: numba fastmath flags of a loop that is to be vectorised (no 'nnan' / 'ninf': NaN must propagate).
VECTOR_FASTMATH = {"reassoc", "contract"}

_LOG2E = 1.4426950408889634
_LN2_HI = 6.93147180369123816490e-01   # ln 2 split so that k * _LN2_HI is exact for |k| < 2^11
_LN2_LO = 1.90821492927058770002e-10
_LOWEST = -708.0   # exp(-708) = 3.3e-308: below it 2^k is no longer a normal number
_HIGHEST = 709.0   # exp(709) = 8.2e307 < the largest double

# 1 / j! for j = 2 ... 13 (the terms of degree 0 and 1 are 1).
_C2, _C3, _C4, _C5, _C6, _C7 = (1.0 / 2, 1.0 / 6, 1.0 / 24, 1.0 / 120, 1.0 / 720, 1.0 / 5040)
_C8, _C9, _C10, _C11, _C12, _C13 = (1.0 / math.factorial(j) for j in range(8, 14))


@intrinsic
def _double_from_bits(typingctx, bits):
    """The float64 whose bit pattern is the int64 ``bits`` (a bitcast, which vectorises)."""
    sig = types.float64(types.int64)

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.DoubleType())

    return sig, codegen


@njit(cache=True, inline="always")
def exp(x):
    """e^x to 1 ulp of libm's for x in [-708, 709], 0 below -708 (where libm's result is
    subnormal, under 3.3e-308: 0 to every caller, a signal that far below its peak), e^709
    above 709, NaN for NaN."""
    if not x >= _LOWEST:  # below the range, or NaN
        return x if x != x else 0.0
    x = min(x, _HIGHEST)
    k = math.floor(x * _LOG2E + 0.5)
    r = (x - k * _LN2_HI) - k * _LN2_LO
    # Horner's scheme: with fused multiply-adds each step rounds once.
    p = _C12 + _C13 * r
    p = _C11 + p * r
    p = _C10 + p * r
    p = _C9 + p * r
    p = _C8 + p * r
    p = _C7 + p * r
    p = _C6 + p * r
    p = _C5 + p * r
    p = _C4 + p * r
    p = _C3 + p * r
    p = _C2 + p * r
    p = 1.0 + p * r
    p = 1.0 + p * r
    return p * _double_from_bits((int(k) + 1023) << 52)


# -- sin and cos together, and atan2: the vehicle adapters' headings ---------------------------

_TWO_OVER_PI = 0.6366197723675814
# pi / 2 in three parts of 32, 32 and 53 bits, so that k * each is exact for |k| < 2^20 (|x| < 1.6e6)
_PIO2_1 = 1.5707963267341256
_PIO2_2 = 6.077100506303966e-11
_PIO2_3 = 2.0222662487959506e-21
_S3, _S5, _S7, _S9 = (-1.0 / 6, 1.0 / 120, -1.0 / 5040, 1.0 / 362880)
_S11, _S13, _S15, _S17 = (-1.0 / math.factorial(11), 1.0 / math.factorial(13), -1.0 / math.factorial(15),
                          1.0 / math.factorial(17))
_K2, _K4, _K6, _K8 = (-1.0 / 2, 1.0 / 24, -1.0 / 720, 1.0 / 40320)
_K10, _K12, _K14, _K16, _K18 = (-1.0 / math.factorial(10), 1.0 / math.factorial(12), -1.0 / math.factorial(14),
                                1.0 / math.factorial(16), -1.0 / math.factorial(18))


@njit(cache=True, inline="always")
def sincos(x):
    """(sin x, cos x) to 2 ulp of libm's for |x| < 1.6e6 (a heading of a quarter of a million
    turns); NaN beyond, and for NaN or an infinite x.

    x = k pi/2 + r with |r| <= pi/4 (pi/2 in three parts), sin r and cos r by their Taylor
    polynomials to degree 17 and 18, and the quadrant k mod 4 by selection, not branches.
    """
    k = math.floor(x * _TWO_OVER_PI + 0.5)
    r = ((x - k * _PIO2_1) - k * _PIO2_2) - k * _PIO2_3
    z = r * r
    ps = _S15 + _S17 * z
    ps = _S13 + ps * z
    ps = _S11 + ps * z
    ps = _S9 + ps * z
    ps = _S7 + ps * z
    ps = _S5 + ps * z
    ps = _S3 + ps * z
    sin_r = r + (ps * z) * r
    pc = _K16 + _K18 * z
    pc = _K14 + pc * z
    pc = _K12 + pc * z
    pc = _K10 + pc * z
    pc = _K8 + pc * z
    pc = _K6 + pc * z
    pc = _K4 + pc * z
    pc = _K2 + pc * z
    cos_r = 1.0 + pc * z
    q = k - 4.0 * math.floor(0.25 * k)  # k mod 4, as a float: 0, 1, 2 or 3
    s = cos_r if q == 1.0 else (-sin_r if q == 2.0 else (-cos_r if q == 3.0 else sin_r))
    c = -sin_r if q == 1.0 else (-cos_r if q == 2.0 else (sin_r if q == 3.0 else cos_r))
    inside = abs(x) < 1.6e6  # beyond (and for inf, NaN): NaN
    return (s if inside else math.nan), (c if inside else math.nan)


# atan by Cephes' rational function (atan.c: |x| reduced to [0, 0.66] through tan(3 pi / 8))
_T3P8 = 2.41421356237309504880
_MOREBITS = 6.123233995736765886130e-17
_AP0, _AP1, _AP2, _AP3, _AP4 = (-8.750608600031904122785e-1, -1.615753718733365076637e1,
                                -7.500855792314704667340e1, -1.228866684490136173410e2,
                                -6.485021904942025371773e1)
_AQ0, _AQ1, _AQ2, _AQ3, _AQ4 = (2.485846490142306297962e1, 1.650270098316988542046e2,
                                4.328810604912902668951e2, 4.853903996359136964868e2,
                                1.945506571482613964425e2)
_PI = 3.141592653589793
_PIO2 = 1.5707963267948966
_PIO4 = 0.7853981633974483


@njit(cache=True, inline="always")
def atan2(y, x):
    """The angle of (x, y) in [-pi, pi], to 2 ulp of libm's ``atan2`` for finite x and y, each
    0 or normal (atan2(+-0, +-0) as libm's), by selection, not branches, so that it vectorises.
    No division can be by zero, so it needs no ``error_model`` of its caller's."""
    ax = abs(x)
    ay = abs(y)
    t = ay / max(ax, 1e-300) if ay > 0.0 else 0.0  # |y| / |x| in [0, inf]
    big = t > _T3P8
    mid = t > 0.66
    u = -1.0 / max(t, 1.0) if big else ((t - 1.0) / (t + 1.0) if mid else t)
    base = _PIO2 if big else (_PIO4 if mid else 0.0)
    more = _MOREBITS if big else (0.5 * _MOREBITS if mid else 0.0)
    z = u * u
    num = (((_AP0 * z + _AP1) * z + _AP2) * z + _AP3) * z + _AP4
    den = ((((z + _AQ0) * z + _AQ1) * z + _AQ2) * z + _AQ3) * z + _AQ4
    a = base + ((u * (z * num / den) + u) + more)  # atan(|y| / |x|) in [0, pi/2]
    a = _PI - a if math.copysign(1.0, x) < 0.0 else a
    return math.copysign(a, y)

"""exp for the loops the compiler vectorises (the Eq. 19 fit's sums over a register).

numba calls libm's ``exp`` for ``math.exp``: one call per element, which keeps LLVM from
vectorising the loop around it (numba's PyPI build has no vector maths library). :func:`exp`
is the same function in plain arithmetic (Cody-Waite reduction x = k ln 2 + r, |r| <= ln 2 / 2,
e^r by its Taylor polynomial to degree 13, 2^k from the exponent bits), which LLVM inlines
and vectorises with the loop, so a register's samples go through it four or eight at a time.
It agrees with libm's ``exp`` to 1 ulp over [-708, 709] (tests/test_vector_math.py), not to
the bit: the results it feeds are held to the numpy reference at a tolerance, as everywhere
(README, Tests). Called on its own, outside a vectorised loop, it is no faster than libm.

A loop that uses it is compiled with :data:`VECTOR_FASTMATH`: reassociation, so that LLVM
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

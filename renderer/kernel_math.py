"""Inline float math for the numba kernels without libm calls.

A loop that calls ``log2f`` cannot be vectorized (LLVM has no vector log2 without a vector
math library); :func:`log2_positive` is straight-line float64 arithmetic (exponent and
mantissa split by a bit cast, a short odd polynomial in atanh form), so a loop over it
compiles to SIMD code where the loop has no other branch — with ``error_model="numpy"``: the
default "python" model adds a zero check (a branch) to each division. Its error is below
1e-12 before rounding, so its float32 is within one ulp of the correctly rounded logarithm,
as ``log2f`` is (tests/test_kernel_math.py).
"""

from __future__ import annotations

import math

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

_MANTISSA = np.int64((1 << 52) - 1)
_ONE_BITS = np.int64(1023 << 52)
_SQRT2 = math.sqrt(2.0)
_LN2 = math.log(2.0)
# 2 / (k ln 2), k = 1, 3, …, 13: log2 m = (2 / ln 2) atanh s, s = (m − 1) / (m + 1)
_A1, _A3, _A5, _A7, _A9, _A11, _A13 = (2.0 / (k * _LN2) for k in (1, 3, 5, 7, 9, 11, 13))


@intrinsic
def _bits(typingctx, x):  # noqa: ANN001, ANN202, ARG001
    """The IEEE-754 bits of a float64 as an int64."""
    sig = types.int64(types.float64)

    def codegen(context, builder, signature, args):  # noqa: ANN001, ANN202, ARG001
        return builder.bitcast(args[0], ir.IntType(64))

    return sig, codegen


@intrinsic
def _from_bits(typingctx, i):  # noqa: ANN001, ANN202, ARG001
    """The float64 whose IEEE-754 bits are the int64 ``i``."""
    sig = types.float64(types.int64)

    def codegen(context, builder, signature, args):  # noqa: ANN001, ANN202, ARG001
        return builder.bitcast(args[0], ir.DoubleType())

    return sig, codegen


@njit(cache=True, inline="always")
def log2_positive(x: float) -> float:
    """log2 x (float64) of a positive, finite, normal float64 x (every positive float32 is
    one). |error| < 1e-12 + 1e-15 |log2 x|."""
    b = _bits(np.float64(x))
    e = np.float64(((b >> 52) & 0x7FF) - 1023)
    m = _from_bits((b & _MANTISSA) | _ONE_BITS)  # [1, 2)
    if m > _SQRT2:
        m = m * 0.5
        e += 1.0
    s = (m - 1.0) / (m + 1.0)  # |s| ≤ 0.1716
    s2 = s * s
    poly = _A11 + s2 * _A13
    poly = _A9 + s2 * poly
    poly = _A7 + s2 * poly
    poly = _A5 + s2 * poly
    poly = _A3 + s2 * poly
    return e + s * (_A1 + s2 * poly)

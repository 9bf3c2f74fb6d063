"""Inline float math for the numba kernels without libm calls.

A loop that calls ``log2f`` or ``powf`` cannot be vectorized (LLVM has no vector log2 without
a vector math library); :func:`log2_positive` is straight-line float64 arithmetic (exponent
and mantissa split by a bit cast, a short odd polynomial in atanh form), and so are
:func:`exp2` and :func:`power` built on it, so a loop over them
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


# ln2^j / j!, j = 0, …, 12: 2^f = e^(f ln 2) by its Taylor series, |f ln 2| < ln 2 on [0, 1)
_EXP2_TAYLOR = tuple(_LN2**j / math.factorial(j) for j in range(13))
_E0, _E1, _E2, _E3, _E4, _E5, _E6, _E7, _E8, _E9, _E10, _E11, _E12 = _EXP2_TAYLOR
_MIN_EXPONENT = -1022.0
_MAX_EXPONENT = 1023.0


@njit(cache=True, inline="always")
def exp2(y: float) -> float:
    """2^y (float64), straight-line code (selects, no libm call) so that loops over it
    vectorize. 2^k (k = ⌊y⌋) by a bit cast, 2^f (f = y − k ∈ [0, 1)) by the Taylor series of
    e^(f ln 2) to the 12th power: relative error < 3e-12. y < −1022 gives 0 (the float64
    subnormals are flushed), y ≥ 1024 gives inf, NaN gives NaN."""
    k = np.floor(y)
    # clamped so that the bit cast below stays an exponent (NaN lands on the lower bound)
    k = k if k > _MIN_EXPONENT else _MIN_EXPONENT
    k = k if k < _MAX_EXPONENT else _MAX_EXPONENT
    f = y - k
    p = _E11 + f * _E12
    p = _E10 + f * p
    p = _E9 + f * p
    p = _E8 + f * p
    p = _E7 + f * p
    p = _E6 + f * p
    p = _E5 + f * p
    p = _E4 + f * p
    p = _E3 + f * p
    p = _E2 + f * p
    p = _E1 + f * p
    p = _E0 + f * p
    r = p * _from_bits((np.int64(k) + 1023) << 52)
    r = 0.0 if y < _MIN_EXPONENT else r
    r = np.inf if y >= _MAX_EXPONENT + 1.0 else r
    return y if y != y else r


@njit(cache=True, inline="always")
def power(x: np.float32, n: np.float32) -> float:
    """x^n (float64) of float32 x ≥ 0 (or NaN) and float32 n, as powf answers it, without its
    call: exp2(n log2 x) (:func:`log2_positive`, :func:`exp2`); rounded to float32, within a
    few ulps of the correctly rounded power where |n log2 x| < 126 (its relative error is
    about 2e-12 (1 + |n|)). powf's special cases by selects: x^0 = 1 and 1^n = 1 (NaN included),
    otherwise NaN in → NaN out; 0^n = 0 for n > 0, inf for n < 0; inf^n = inf for n > 0,
    0 for n < 0; overflow gives inf, underflow 0."""
    xd = np.float64(x)
    nd = np.float64(n)
    finite = xd > 0.0 and xd < np.inf
    r = exp2(nd * log2_positive(xd if finite else 1.0))
    r = r if finite else (np.inf if (nd > 0.0) == (xd > 0.0) else 0.0)
    r = r if (xd == xd and nd == nd) else np.nan
    r = 1.0 if (nd == 0.0 or xd == 1.0) else r
    return r

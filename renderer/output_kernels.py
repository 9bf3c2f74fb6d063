"""Compiled kernel of the 8-bit encode (numba): premultiplied linear RGBA → straight-alpha
sRGB (or linear) codes, exactly the codes of renderer.outputs' numpy reference (the same
table on the float's top bits, the same comparison in the bins that straddle a code step),
rows in parallel, no temporaries. It has no serial twin (renderer.kernels): compiled without
``parallel=True`` it took 2.5× as long on one thread (1054 against 426 µs at 256²)."""

from __future__ import annotations

import numpy as np
from numba import njit, prange


@njit(cache=True, inline="always")
def _clip01(v):  # noqa: ANN001, ANN202 - np.clip's semantics: NaN stays NaN
    if v < 0:
        return np.float32(0.0)
    if v > 1:
        return np.float32(1.0)
    return v


@njit(cache=True, inline="always")
def _srgb_code(bits, v, table, step, shift):  # noqa: ANN001, ANN202
    """The sRGB code of v (clipped to [0, 1] or NaN) from its float32 bit pattern ``bits``."""
    b = np.int64((bits & np.uint32(0x7FFFFFFF)) >> np.uint32(shift))
    if b >= table.shape[0]:  # NaN: the last bin (255)
        b = table.shape[0] - 1
    entry = table[b]
    code = np.int64(entry) & 0xFF
    if entry >= 0x100 and v >= step[b]:
        code += 1
    return code


@njit(cache=True, parallel=True)
def rgba8_kernel(color, color_bits, srgb, table, step, shift, out):  # noqa: ANN001
    """(H, W, 4) float32 premultiplied linear colour → (H, W, 4) uint8 ``out``.

    Args:
        color_bits: ``color`` viewed as uint32 (its float32 bit patterns).
        srgb: encode rgb with the sRGB curve (else linear codes).
        table: (B,) int16 code of each bin of float32 patterns ``>> shift`` (bit 8 set where
            the bin straddles a step); step: (B,) float32 smallest value of the upper code in
            straddling bins.
    """
    h, w = color.shape[0], color.shape[1]
    for y in prange(h):
        value = np.empty(1, np.float32)
        value_bits = value.view(np.uint32)
        for x in range(w):
            if (
                color_bits[y, x, 0]
                | color_bits[y, x, 1]
                | color_bits[y, x, 2]
                | color_bits[y, x, 3]
            ) == 0:  # empty (every value +0.0): code 0 in every channel, as below
                for c in range(4):
                    out[y, x, c] = 0
                continue
            a = color[y, x, 3]
            partial = a > 0 and a < 1
            for c in range(3):
                v = color[y, x, c]
                if partial:
                    v = np.float32(v / a)
                clipped = _clip01(v)
                if srgb:
                    if partial or clipped != v:
                        value[0] = clipped
                        bits = value_bits[0]
                    else:  # the input's own pattern (no store and reload)
                        bits = color_bits[y, x, c]
                    out[y, x, c] = np.uint8(_srgb_code(bits, clipped, table, step, shift))
                else:
                    out[y, x, c] = np.uint8(np.rint(clipped * np.float32(255.0)))
            out[y, x, 3] = np.uint8(np.rint(_clip01(a) * np.float32(255.0)))

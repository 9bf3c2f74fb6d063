"""Compiled kernel of the 8-bit encode (numba): premultiplied linear RGBA → straight-alpha
sRGB (or linear) codes, exactly the codes of renderer.outputs' numpy reference (the same
table on the float's top bits, the same comparison in the bins that straddle a code step),
rows in parallel, no temporaries."""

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


@njit(cache=True, parallel=True)
def rgba8_kernel(color, srgb, table, step, out):  # noqa: ANN001
    """(H, W, 4) float32 premultiplied linear colour → (H, W, 4) uint8 ``out``.

    Args:
        srgb: encode rgb with the sRGB curve (else linear codes).
        table: (B,) int16 code of each float32 bin (bit 8 set where the bin straddles a step);
        step: (B,) float32 smallest value of the upper code in straddling bins.
    """
    h, w = color.shape[0], color.shape[1]
    last = table.shape[0] - 1
    for y in prange(h):
        value = np.empty(1, np.float32)
        bits = value.view(np.uint32)
        for x in range(w):
            a = color[y, x, 3]
            partial = a > 0 and a < 1
            for c in range(3):
                v = color[y, x, c]
                if partial:
                    v = np.float32(v / a)
                v = _clip01(v)
                if srgb:
                    value[0] = v
                    b = np.int64((bits[0] & np.uint32(0x7FFFFFFF)) >> np.uint32(12))
                    if b > last:  # NaN: the last bin (255)
                        b = last
                    entry = table[b]
                    code = np.int64(entry) & 0xFF
                    if entry >= 0x100 and v >= step[b]:
                        code += 1
                    out[y, x, c] = np.uint8(code)
                else:
                    out[y, x, c] = np.uint8(np.rint(v * np.float32(255.0)))
            out[y, x, 3] = np.uint8(np.rint(_clip01(a) * np.float32(255.0)))

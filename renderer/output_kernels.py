"""Compiled kernel of the 8-bit encode (numba): premultiplied linear RGBA → straight-alpha
sRGB (or linear) codes, exactly the codes of renderer.outputs' numpy reference (the same
table on the float's top bits, the same comparison in the bins that straddle a code step),
rows in parallel, no temporaries. Both kernels have serial twins (renderer.kernels), compiled
without numba's runtime: with it (reference counts on every array handed to the inlined
helpers) the serial encode took 2.5× as long as the parallel kernel on one thread (1054
against 426 µs at 256²)."""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from renderer.kernels import with_serial_twins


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
def rgba8_kernel(color, color_bits, srgb, table, step, shift, scratch, out):  # noqa: ANN001
    """(H, W, 4) float32 premultiplied linear colour → (H, W, 4) uint8 ``out``.

    Args:
        color_bits: ``color`` viewed as uint32 (its float32 bit patterns).
        srgb: encode rgb with the sRGB curve (else linear codes).
        table: (B,) int16 code of each bin of float32 patterns ``>> shift`` (bit 8 set where
            the bin straddles a step); step: (B,) float32 smallest value of the upper code in
            straddling bins.
        scratch: (H,) float32, one value per row to read a computed float's bit pattern from
            (the kernel allocates nothing).
    """
    h, w = color.shape[0], color.shape[1]
    for y in prange(h):
        value = scratch[y : y + 1]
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


TONE_NONE, TONE_KHR_PBR_NEUTRAL, TONE_ACES = 0, 1, 2
"""The tone maps of tone_map_kernel, in the order of settings.ToneMapping after ``auto``."""
_NEUTRAL_START = np.float32(0.8 - 0.04)
_NEUTRAL_DESATURATION = np.float32(0.15)


@njit(cache=True, inline="always")
def _khr_pbr_neutral(r, g, b):  # noqa: ANN001, ANN202
    """Khronos PBR Neutral (KhronosGroup/ToneMapping, PBR_Neutral/README.md) of one colour."""
    x = min(r, min(g, b))
    offset = x - np.float32(6.25) * x * x if x < np.float32(0.08) else np.float32(0.04)
    r, g, b = r - offset, g - offset, b - offset
    peak = max(r, max(g, b))
    if peak < _NEUTRAL_START:
        return r, g, b
    d = np.float32(1.0) - _NEUTRAL_START
    new_peak = np.float32(1.0) - d * d / (peak + d - _NEUTRAL_START)
    scale = new_peak / peak
    mix = np.float32(1.0) - np.float32(1.0) / (
        _NEUTRAL_DESATURATION * (peak - new_peak) + np.float32(1.0)
    )
    keep = np.float32(1.0) - mix
    return (
        r * scale * keep + new_peak * mix,
        g * scale * keep + new_peak * mix,
        b * scale * keep + new_peak * mix,
    )


@njit(cache=True, inline="always")
def _aces_narkowicz(v):  # noqa: ANN001, ANN202
    """Narkowicz's fit of the ACES filmic curve, x (2.51 x + 0.03) / (x (2.43 x + 0.59) + 0.14),
    clamped to [0, 1] (as the glTF Sample Viewer's toneMapACES_Narkowicz: no 0.6 pre-scale)."""
    y = (v * (np.float32(2.51) * v + np.float32(0.03))) / (
        v * (np.float32(2.43) * v + np.float32(0.59)) + np.float32(0.14)
    )
    return min(max(y, np.float32(0.0)), np.float32(1.0))


@njit(cache=True, parallel=True)
def tone_map_kernel(color, scale, kind, out):  # noqa: ANN001
    """(H, W, 4) float32 premultiplied linear colour → ``out``: the straight colour × ``scale``
    (2^exposure) through tone map ``kind`` (TONE_*), premultiplied again; alpha unchanged."""
    h, w = color.shape[0], color.shape[1]
    zero = np.float32(0.0)
    for y in prange(h):
        for x in range(w):
            a = color[y, x, 3]
            out[y, x, 3] = a
            if not a > 0:
                for c in range(3):
                    out[y, x, c] = color[y, x, c]
                continue
            inv = np.float32(1.0) / a if a < 1 else np.float32(1.0)
            r = max(color[y, x, 0] * inv * scale, zero)
            g = max(color[y, x, 1] * inv * scale, zero)
            b = max(color[y, x, 2] * inv * scale, zero)
            if kind == TONE_KHR_PBR_NEUTRAL:
                r, g, b = _khr_pbr_neutral(r, g, b)
            elif kind == TONE_ACES:
                r, g, b = _aces_narkowicz(r), _aces_narkowicz(g), _aces_narkowicz(b)
            out[y, x, 0] = r * a
            out[y, x, 1] = g * a
            out[y, x, 2] = b * a


with_serial_twins(globals())  # serial twins for one-thread renders (renderer.kernels)

"""Compiled numba kernels for :func:`renderer.textures.sampling.sample_texture`.

One parallel kernel, :func:`sample_kernel`, samples N pixels with any of the five filters and
any pair of wrap modes; the filter and the wrap modes are small integers, so there is one
specialization for all calls (the wrapper makes every array contiguous with a fixed dtype).
Pixels go in blocks of :data:`BLOCK`; ``prange`` runs over the blocks in a scrambled order so
that the threads' static shares each cover the whole frame (a perspective plane is cheap at
the bottom and expensive near the horizon; contiguous halves would leave one thread idle).

Within a block each filter has its own serial loop (``_block_*``) with every per-pixel helper
inlined: no per-pixel calls, no numpy temporaries per pixel (small per-block scratch arrays
only), and no per-pixel reference counting of the arrays (the loops that read them are
written out in the block functions). The trilinear, anisotropic and summed-area loops make
two passes over a block (λ or footprints first, then the texel reads), which lets the CPU
overlap the pixels' long dependency chains; those first passes and the anisotropic taps' texel
coordinates are branch-free loops over unit-stride arrays, which LLVM compiles to SIMD code;
so are the bilinear and trilinear texel coordinates, in a pass of their own (the texel reads
kept out of it), the trilinear ones once a scalar loop has gathered each pixel's levels into
scratch rows (a read indexed by a per-pixel level keeps a loop scalar: :func:`_block_trilinear`).
Texels are read and blended as one 4-lane float32 vector each (:mod:`texel_simd`; numba
would read and blend the four channels one by one), bit for bit the scalar arithmetic.

The helpers named after a reference helper (``_finite``, ``_finite_derivative``, ``_block_lods``,
``_normalize_coord``, ``_texel_axis``, ``_wrap_one``, ``_integral_terms``, ``_box_terms``,
``_shift_to_base_period``) are its per-pixel (scalar) twins in
:mod:`renderer.textures.sampling`, with the same operations in the same order and the same
float32/float64 types, so the results agree to rounding (the tests compare both paths within
1e-5). The reference's helpers are array code (``np.clip``, ``np.where``, ``astype``, string
modes) that numba cannot run on scalars, hence the two shapes; the numpy path stays the
readable reference. Deliberate differences, by rounding only, are documented where they are
(anisotropic λ and weights in float32, GL's per-texel wrap of the taps, the two levels
blended once per pixel; products by reciprocals).

The compiled code is cached on disk (``cache=True``, in ``__pycache__`` beside this file): the
first call in a fresh environment compiles (~10 s), later processes load it (:func:`warm_up`).
"""

from __future__ import annotations

import time

import numpy as np
from numba import njit, prange

from renderer.kernel_math import log2_positive
from renderer.kernels import with_serial_twins
from renderer.textures.sampling import FILTERS, MAX_COORD, MAX_DERIVATIVE, WRAP_MODES
from renderer.textures.texel_simd import (
    rgba4_divide,
    rgba4_lerp,
    rgba4_store,
    rgba4_zero,
    texel_bilinear,
    texel_weighted_sum,
)

BLOCK = 1024
"""Pixels per parallel work item."""

REPEAT = WRAP_MODES.index("repeat")
MIRRORED = WRAP_MODES.index("mirrored_repeat")
CLAMP = WRAP_MODES.index("clamp_to_edge")
NEAREST = FILTERS.index("nearest")
BILINEAR = FILTERS.index("bilinear")
TRILINEAR = FILTERS.index("trilinear")
SUMMED_AREA = FILTERS.index("summed_area")
ANISOTROPIC = FILTERS.index("anisotropic")

_F0 = np.float32(0.0)
_F1 = np.float32(1.0)
_F2 = np.float32(2.0)
_HALF = np.float32(0.5)
_MAX_COORD = np.float32(MAX_COORD)
_MAX_COORD64 = float(MAX_COORD)
_MAX_DERIVATIVE = np.float32(MAX_DERIVATIVE)
_RHO2_MIN = np.float32(1e-30)
_P_MIN = np.float32(1e-12)
_TAP_SLACK = np.float32(0.01)
_LANE_COORD = float(1 << 30)
"""Anisotropic taps at texel coordinates beyond ±this take the reference's per-tap float64
steps (below it, float64 holds u·n − ½ + d·t to < 1e-6 texel)."""


# --- scalar twins of the reference helpers ---------------------------------------------------


@njit(cache=True)
def _finite(x):
    """``sampling._finite`` for one float32: NaN/inf → 0."""
    return x if np.isfinite(x) else _F0


@njit(cache=True)
def _finite_derivative(x):
    """``sampling._finite_derivative`` for one float32: NaN/inf → 0, clipped to ±MAX_DERIVATIVE."""
    return min(max(_finite(x), -_MAX_DERIVATIVE), _MAX_DERIVATIVE)


@njit(cache=True)
def _normalize_coord(u, mode):
    """``sampling._normalize_coord`` for one coordinate (float32, or float64 for the
    anisotropic taps, as in the reference)."""
    if mode == REPEAT:
        return u - np.floor(u)
    if mode == CLAMP:
        return min(max(u, _F0), _F1)
    m = u - _F2 * np.floor(u * _HALF)
    m = min(m, _F2 - m)
    return min(max(m, _F0), _F1)


@njit(cache=True)
def _texel_axis(u01, nf, repeat):
    """``sampling._texel_axis``: normalized coordinate → (i0, i1, weight of i1)."""
    x = u01 * nf - _HALF
    if not repeat:
        x = min(max(x, _F0), nf - _F1)
    x0 = np.floor(x)
    frac = x - x0
    if repeat:
        i0 = x0 + nf if x0 < 0 else x0
        i1 = x0 + _F1
        if i1 >= nf:
            i1 -= nf
    else:
        i0 = x0
        i1 = min(x0 + _F1, nf - _F1)
    return np.int64(i0), np.int64(i1), frac


@njit(cache=True)
def _wrap_one(x, n, mode):
    """``sampling._wrap_one`` for one float32 texel coordinate: the nearest texel's index."""
    x0 = np.floor(min(max(x, -_MAX_COORD), _MAX_COORD))
    nf = np.float32(n)
    if mode == CLAMP:
        i = min(max(x0, _F0), nf - _F1)
    elif mode == REPEAT:
        i = x0 - nf * np.floor(x0 / nf)
        i = min(i, nf - _F1)
    else:
        period = np.float32(2 * n)
        m = x0 - period * np.floor(x0 / period)
        i = min(m, period - _F1 - m)
        i = min(max(i, _F0), nf - _F1)
    return np.int64(i)


@njit(cache=True)
def _lerp(a, b, f):
    """a + (b − a)·f rounded to float32 as the reference's in-place ``t -= a; t *= f; t += a``
    (f may be float64: numpy multiplies in float64 and stores float32)."""
    return a + np.float32((b - a) * f)


@njit(cache=True, inline="always")
def _level(offsets, widths, heights, k):
    """Level k's (width, first texel, width as float32, height as float32)."""
    return np.int64(widths[k]), offsets[k], np.float32(widths[k]), np.float32(heights[k])


@njit(cache=True, inline="always")
def _bilinear_at(texels, w, base, wf, hf, u, v, ws, wt, single):
    """``sampling._bilinear`` (``normalized=True``) on one level: RGBA as a 4-tuple.

    ``single``: round the blend weights to float32 first (the anisotropic taps: their
    coordinates are float64 as in the reference, their weights then cost float32 arithmetic;
    the difference is < 1e-7).
    """
    i0, i1, fx = _texel_axis(u, wf, ws == REPEAT)
    j0, j1, fy = _texel_axis(v, hf, wt == REPEAT)
    if single:
        fx = np.float32(fx)
        fy = np.float32(fy)
    r0 = j0 * w + base
    r1 = j1 * w + base
    # unsigned indices: numba then skips its negative-index wraparound on each read
    a00, a01 = np.uint64(r0 + i0), np.uint64(r0 + i1)
    a10, a11 = np.uint64(r1 + i0), np.uint64(r1 + i1)
    c0 = _lerp(
        _lerp(texels[a00, 0], texels[a01, 0], fx), _lerp(texels[a10, 0], texels[a11, 0], fx), fy
    )
    c1 = _lerp(
        _lerp(texels[a00, 1], texels[a01, 1], fx), _lerp(texels[a10, 1], texels[a11, 1], fx), fy
    )
    c2 = _lerp(
        _lerp(texels[a00, 2], texels[a01, 2], fx), _lerp(texels[a10, 2], texels[a11, 2], fx), fy
    )
    c3 = _lerp(
        _lerp(texels[a00, 3], texels[a01, 3], fx), _lerp(texels[a10, 3], texels[a11, 3], fx), fy
    )
    return c0, c1, c2, c3


@njit(cache=True, inline="always")
def _blend(lo, hi, frac):
    return (
        _lerp(lo[0], hi[0], frac),
        _lerp(lo[1], hi[1], frac),
        _lerp(lo[2], hi[2], frac),
        _lerp(lo[3], hi[3], frac),
    )


@njit(cache=True, inline="always")
def _mip_levels(count, lam):
    """``sampling._trilinear``'s level choice: (level0, level1, frac) for unclamped λ."""
    last = count - 1
    lam = min(max(lam, _F0), np.float32(last))
    level0 = np.floor(lam)
    k = np.int64(level0)
    return k, min(k + 1, last), lam - level0


@njit(cache=True, inline="always")
def _trilinear(texels, offsets, widths, heights, lam, u, v, ws, wt):
    """``sampling._trilinear`` at one pixel (u, v already normalized; λ unclamped)."""
    k0, k1, frac = _mip_levels(offsets.shape[0], lam)
    w, base, wf, hf = _level(offsets, widths, heights, k0)
    lo = _bilinear_at(texels, w, base, wf, hf, u, v, ws, wt, False)
    if not frac > 0:
        return lo
    w, base, wf, hf = _level(offsets, widths, heights, k1)
    return _blend(lo, _bilinear_at(texels, w, base, wf, hf, u, v, ws, wt, False), frac)


@njit(cache=True, inline="always")
def _quad(w, base, wf, hf, u, v, ws, wt):
    """The 2 × 2 texels (indices) and float32 blend weights of a bilinear lookup."""
    i0, i1, fx = _texel_axis(u, wf, ws == REPEAT)
    j0, j1, fy = _texel_axis(v, hf, wt == REPEAT)
    r0 = j0 * w + base
    r1 = j1 * w + base
    return (
        np.uint64(r0 + i0),
        np.uint64(r0 + i1),
        np.uint64(r1 + i0),
        np.uint64(r1 + i1),
        np.float32(fx),
        np.float32(fy),
    )


@njit(cache=True, inline="always")
def _bilinear4(texels, w, base, wf, hf, u, v, ws, wt):
    """:func:`_bilinear_at` of float32 coordinates (bit for bit), the texels read and blended
    as 4-lane vectors (texel_simd)."""
    a00, a01, a10, a11, fx, fy = _quad(w, base, wf, hf, u, v, ws, wt)
    return texel_bilinear(texels, a00, a01, a10, a11, fx, fy)


@njit(cache=True)
def _integral_terms(x, n, mode):
    """``sampling._integral_terms`` for one float64 coordinate: (c_n, i, c_b, c_c)."""
    nf = float(n)
    if mode == CLAMP:
        xi = min(max(x, 0.0), nf)
        i = min(np.floor(xi), nf - 1.0)
        f = xi - i
        c_n, c_b, c_c = 0.0, 1.0 - f, f
        if x < 0.0:
            c_b, c_c = 0.0, x
        if x > nf:
            excess = x - nf
            c_n, c_b, c_c = 1.0 + excess, -excess, 0.0
        return c_n, np.int64(i), c_b, c_c
    if mode == REPEAT:
        q = np.floor(x * (1.0 / nf))  # a product (the reference divides): an edge case off
        r = min(max(x - q * nf, 0.0), nf)  # by one period still integrates the same
        i = min(np.floor(r), nf - 1.0)
        f = r - i
        return q, np.int64(i), 1.0 - f, f
    period = 2.0 * nf
    q = np.floor(x * (0.5 / nf))
    r = min(max(x - q * period, 0.0), period)
    second = r > nf
    rr = period - r if second else r
    sign = -1.0 if second else 1.0
    i = min(np.floor(rr), nf - 1.0)
    f = rr - i
    c_n = 2.0 * q + (2.0 if second else 0.0)
    return c_n, np.int64(i), sign * (1.0 - f), sign * f


@njit(cache=True)
def _box_terms(lo, hi, n, mode):
    """``sampling._box_terms`` for one box: 5 SAT indices and 5 coefficients (slot 0 P[n])."""
    cn1, i1, b1, c1 = _integral_terms(hi, n, mode)
    cn0, i0, b0, c0 = _integral_terms(lo, n, mode)
    idx = (np.int64(n), i1, i1 + 1, i0, i0 + 1)
    coef = (cn1 - cn0, b1, c1, -b0, -c0)
    return idx, coef


@njit(cache=True)
def _shift_to_base_period(c, n, mode):
    """``sampling._shift_to_base_period`` for one float64 box centre."""
    if mode == CLAMP:
        return c
    period = float(n if mode == REPEAT else 2 * n)
    return c - period * np.floor(c * (1.0 / period))


@njit(cache=True, inline="always")
def _sat_box(sw, sh, u, v, has_d, dx0, dx1, dy0, dy1, ws, wt):
    """``sampling._summed_area``'s box at one pixel (float64): per axis 5 SAT indices and
    coefficients (slot 0: whole periods), and the box area."""
    cx = np.float64(u) * sw
    cy = np.float64(v) * sh
    if has_d:
        half_x = 0.5 * np.float64(abs(dx0) + abs(dy0)) * sw
        half_y = 0.5 * np.float64(abs(dx1) + abs(dy1)) * sh
    else:
        half_x = 0.5
        half_y = 0.5
    half_x = min(max(half_x, 0.5), float(sw))
    half_y = min(max(half_y, 0.5), float(sh))
    cx = _shift_to_base_period(min(max(cx, -_MAX_COORD64), _MAX_COORD64), sw, ws)
    cy = _shift_to_base_period(min(max(cy, -_MAX_COORD64), _MAX_COORD64), sh, wt)
    ix, kx = _box_terms(cx - half_x, cx + half_x, sw, ws)
    iy, ky = _box_terms(cy - half_y, cy + half_y, sh, wt)
    return ix, kx, iy, ky, 4.0 * half_x * half_y


# --- the kernel ------------------------------------------------------------------------------


@njit(cache=True, inline="always")
def _pixel(uv, dx, dy, has_d, p):
    """Pixel p's uv and derivatives after the reference's non-finite handling."""
    u = _finite(uv[p, 0])
    v = _finite(uv[p, 1])
    if has_d:
        return (
            u,
            v,
            _finite_derivative(dx[p, 0]),
            _finite_derivative(dx[p, 1]),
            _finite_derivative(dy[p, 0]),
            _finite_derivative(dy[p, 1]),
        )
    return u, v, _F0, _F0, _F0, _F0


@njit(cache=True, inline="always")
def _store(out, p, s):
    out[p, 0] = s[0]
    out[p, 1] = s[1]
    out[p, 2] = s[2]
    out[p, 3] = s[3]


# One serial loop per filter (every helper inlined: no per-pixel calls, no per-pixel reference
# counting of the arrays, and each loop's code stays small).


@njit(cache=True)
def _block_nearest(uv, texels, widths, heights, ws, wt, start, stop, out):
    w0 = np.int64(widths[0])
    wf = np.float32(widths[0])
    hf = np.float32(heights[0])
    for p in range(start, stop):
        i = _wrap_one(_finite(uv[p, 0]) * wf, w0, ws)
        j = _wrap_one(_finite(uv[p, 1]) * hf, heights[0], wt)
        k = j * w0 + i
        for c in range(4):
            out[p, c] = texels[k, c]


TAPS_SUB = 256
"""Pixels of one pass of :func:`_block_bilinear` and :func:`_block_trilinear` (their scratch
rows stay in the first-level cache)."""


@njit(cache=True)
def _uv_at(flat_uv, q, ws, wt):
    """Pixel q's normalized (u, v) from ``flat_uv`` (u, v pairs)."""
    p = np.uint64(2 * q)
    return _normalize_coord(_finite(flat_uv[p]), ws), _normalize_coord(_finite(flat_uv[p + 1]), wt)


@njit(cache=True)
def _store_quad(ints, taps_row, levels, weights_row, q, w, base, wf, hf, u, v, ws, wt):
    """:func:`_quad` of pixel q into the scratch rows: its 2 × 2 texels into ``ints`` rows
    taps_row … taps_row + 3, its weights into ``levels`` rows weights_row, weights_row + 1
    (rows of TAPS_SUB; constant rows at every call, so the loops stay free of alias checks)."""
    a00, a01, a10, a11, fx, fy = _quad(w, base, wf, hf, u, v, ws, wt)
    ints[taps_row * TAPS_SUB + q] = a00
    ints[(taps_row + 1) * TAPS_SUB + q] = a01
    ints[(taps_row + 2) * TAPS_SUB + q] = a10
    ints[(taps_row + 3) * TAPS_SUB + q] = a11
    levels[weights_row * TAPS_SUB + q] = fx
    levels[(weights_row + 1) * TAPS_SUB + q] = fy


@njit(cache=True)
def _stored_bilinear(texels, ints, taps_row, levels, weights_row, q):
    """The bilinear lookup of pixel q from the texels and weights :func:`_store_quad` put in
    those rows (4-lane texels)."""
    return texel_bilinear(
        texels,
        np.uint64(ints[taps_row * TAPS_SUB + q]),
        np.uint64(ints[(taps_row + 1) * TAPS_SUB + q]),
        np.uint64(ints[(taps_row + 2) * TAPS_SUB + q]),
        np.uint64(ints[(taps_row + 3) * TAPS_SUB + q]),
        levels[weights_row * TAPS_SUB + q],
        levels[(weights_row + 1) * TAPS_SUB + q],
    )


@njit(cache=True)
def _block_bilinear(uv, texels, offsets, widths, heights, ws, wt, start, stop, out):
    """Per TAPS_SUB pixels, their 2 × 2 texels and weights on level 0 in a loop LLVM
    vectorizes (as :func:`_block_trilinear`'s pass (b)), then the texels read and blended."""
    w, base, wf, hf = _level(offsets, widths, heights, 0)
    levels = np.empty(2 * TAPS_SUB, np.float32)  # fx fy
    ints = np.empty(4 * TAPS_SUB, np.int64)  # the 4 texel rows
    m = stop - start
    for sub in range(0, m, TAPS_SUB):
        n = min(TAPS_SUB, m - sub)
        flat = uv[start + sub : start + sub + n].reshape(-1)
        _bilinear_taps(flat, n, ws, wt, w, base, wf, hf, levels, ints)
        for q in range(n):
            rgba4_store(out, start + sub + q, _stored_bilinear(texels, ints, 0, levels, 0, q))


@njit(cache=True, inline="always", error_model="numpy")
def _bilinear_taps(flat_uv, n, ws, wt, w, base, wf, hf, levels, ints):
    """:func:`_block_bilinear`'s coordinates: per pixel q < n of ``flat_uv`` (u, v pairs),
    the 2 × 2 texels of one level (``ints`` rows 0-3) and their weights (``levels`` rows
    0-1)."""
    for q in range(n):
        un, vn = _uv_at(flat_uv, q, ws, wt)
        _store_quad(ints, 0, levels, 0, q, w, base, wf, hf, un, vn, ws, wt)


@njit(cache=True, error_model="numpy")
def _block_lods(dx, dy, wf, hf, bias, start, m, lams):
    """``sampling._raw_lod`` + bias of pixels start … start + m − 1 into ``lams[:m]``, as
    two loops that LLVM vectorizes (ρ², then λ): a magnified pixel (ρ ≤ 1, bias ≤ 0: λ ≤ 0,
    which every filter clamps to level 0) takes λ = bias by a select, not a branch; no libm
    call (kernel_math.log2_positive in place of ``log2f``, as close to the exact logarithm);
    no division check (``error_model="numpy"``; log2_positive's one divisor is never 0)."""
    w2 = wf * wf
    h2 = hf * hf
    flat_dx = dx[start : start + m].reshape(-1)  # unit-stride reads from 0 (see
    flat_dy = dy[start : start + m].reshape(-1)  # _block_footprints)
    for q in range(m):  # ρ² first: with the logarithm in the same loop, it stays scalar
        p = np.uint64(2 * q)
        dx0 = _finite_derivative(flat_dx[p])
        dx1 = _finite_derivative(flat_dx[p + 1])
        dy0 = _finite_derivative(flat_dy[p])
        dy1 = _finite_derivative(flat_dy[p + 1])
        rho2_x = dx0 * dx0 * w2 + dx1 * dx1 * h2
        rho2_y = dy0 * dy0 * w2 + dy1 * dy1 * h2
        lams[q] = max(max(rho2_x, rho2_y), _RHO2_MIN)
    for q in range(m):
        rho2 = lams[q]
        lam = np.float32(log2_positive(rho2)) * _HALF + bias
        lams[q] = bias if rho2 <= _F1 and bias <= _F0 else lam


@njit(cache=True, inline="always", error_model="numpy")
def _trilinear_taps(flat_uv, n, ws, wt, levels, ints):
    """:func:`_block_trilinear`'s pass (b): per pixel q < n of ``flat_uv`` (u, v pairs), the
    2 × 2 texels of both levels (:func:`_quad`; ``ints`` rows 4-7, then 8-11) and their
    weights (``levels`` rows 5-8) from the levels' sizes and first texels (rows 0-3 of each)."""
    for q in range(n):
        un, vn = _uv_at(flat_uv, q, ws, wt)
        w0, base0 = ints[q], ints[TAPS_SUB + q]
        wf0, hf0 = levels[q], levels[TAPS_SUB + q]
        w1, base1 = ints[2 * TAPS_SUB + q], ints[3 * TAPS_SUB + q]
        wf1, hf1 = levels[2 * TAPS_SUB + q], levels[3 * TAPS_SUB + q]
        _store_quad(ints, 4, levels, 5, q, w0, base0, wf0, hf0, un, vn, ws, wt)
        _store_quad(ints, 8, levels, 7, q, w1, base1, wf1, hf1, un, vn, ws, wt)


@njit(cache=True)
def _block_trilinear(
    uv, dx, dy, has_d, texels, offsets, widths, heights, ws, wt, bias, start, stop, out
):
    """Two passes over the block, as the anisotropic one: λ of every pixel, then the taps."""
    m = stop - start
    lams = np.empty(m, np.float32)
    if has_d:
        _block_lods(dx, dy, np.float32(widths[0]), np.float32(heights[0]), bias, start, m, lams)
    else:
        lams[:] = bias
    count = offsets.shape[0]
    # per sub-block of TAPS_SUB pixels: (a) each pixel's two levels (a scalar loop: its
    # reads of the level tables are gathers, which keep a loop scalar); (b) their texels and
    # weights, a loop LLVM vectorizes (one scratch array per type at constant row offsets: no
    # run-time alias checks between its rows; the wrap modes' branches are the same for every
    # pixel, and constants for them cost 3 s more compile per kernel for 10-15 % less time
    # here); (c) the texels read and blended.
    levels = np.empty(9 * TAPS_SUB, np.float32)  # wf0 hf0 wf1 hf1 frac fx0 fy0 fx1 fy1
    ints = np.empty(12 * TAPS_SUB, np.int64)  # w0 base0 w1 base1, then the 8 texel rows
    for sub in range(0, m, TAPS_SUB):
        n = min(TAPS_SUB, m - sub)
        for q in range(n):
            k0, k1, frac = _mip_levels(count, lams[sub + q])
            w, base, wf, hf = _level(offsets, widths, heights, k0)
            levels[q], levels[TAPS_SUB + q] = wf, hf
            ints[q], ints[TAPS_SUB + q] = w, base
            w, base, wf, hf = _level(offsets, widths, heights, k1)
            levels[2 * TAPS_SUB + q], levels[3 * TAPS_SUB + q] = wf, hf
            ints[2 * TAPS_SUB + q], ints[3 * TAPS_SUB + q] = w, base
            levels[4 * TAPS_SUB + q] = frac
        flat = uv[start + sub : start + sub + n].reshape(-1)
        _trilinear_taps(flat, n, ws, wt, levels, ints)
        for q in range(n):  # _trilinear, bit for bit, on 4-lane texels
            lo = _stored_bilinear(texels, ints, 4, levels, 5, q)
            frac = levels[4 * TAPS_SUB + q]
            if frac > 0:
                lo = rgba4_lerp(lo, _stored_bilinear(texels, ints, 8, levels, 7, q), frac)
            rgba4_store(out, start + sub + q, lo)


@njit(cache=True, inline="always")
def _wrap_params(n, mode):
    """An axis of n texels (a float32 count) under ``mode`` as :func:`_tap_texels` takes it:
    (n, period, 1 / period, mirror_from) as float64; clamp_to_edge has period 0 (no wrap),
    only mirrored_repeat reflects (texels beyond mirror_from)."""
    nf = np.float64(n)
    if mode == REPEAT:
        return nf, nf, 1.0 / nf, np.inf
    if mode == MIRRORED:
        return nf, 2.0 * nf, 0.5 / nf, nf - 1.0
    return nf, 0.0, 0.0, np.inf


@njit(cache=True, inline="always")
def _tap_texels(x, nf, period, inv_period, mirror_from):
    """The two texels and the blend weight of texel coordinate x (float64, texel centres at
    integers, unwrapped) on an axis (:func:`_wrap_params`): (i0, i1, weight of i1), float64.

    GL's per-texel wrap, i0 = wrap(⌊x⌋), i1 = wrap(⌊x⌋ + 1), written without branches (the
    tap loop compiles to SIMD code for every wrap mode): repeat and mirrored_repeat reduce
    modulo the period (one period off at most after the product's rounding, corrected),
    mirrored_repeat reflects texel r > n − 1 to 2n − 1 − r, and every index is clamped to
    [0, n − 1] (the clamp_to_edge rule; a no-op for the others). This equals the reference's
    wrap of the coordinate followed by ``_texel_axis`` up to the rounding of the weight (a
    reflected weight is 1 − f on the swapped texels)."""
    x0 = np.floor(x)
    f = x - x0
    last = nf - 1.0
    r = x0 - period * np.floor(x0 * inv_period)
    r = r - period if r >= period else r  # clamp_to_edge (period 0): r ≥ 0 − 0
    r = r + period if r < 0.0 else r
    r1 = r + 1.0
    r1 = r1 - period if r1 >= period else r1
    r = period - 1.0 - r if r > mirror_from else r
    r1 = period - 1.0 - r1 if r1 > mirror_from else r1
    return min(max(r, 0.0), last), min(max(r1, 0.0), last), f


@njit(cache=True, error_model="numpy")
def _block_footprints(dx, dy, has_d, wf, hf, bias, max_aniso, count, start, m, feet):
    """``sampling._anisotropic``'s footprints of pixels start … start + m − 1 into
    ``feet[:m]`` (m, 4) float32: the tap count, λ's level0 + frac (then split by the caller:
    see below) and the major axis (du, dv).

    Row q after the call: (taps, λ clamped to [0, L − 1], du, dv). The tap count is computed
    exactly as the reference (float32); λ in float32 where the reference promotes to float64
    (a difference < 1e-6 in λ, far below 1e-5 in colour), with kernel_math.log2_positive in
    place of ``log2f`` (within one float32 ulp). Two loops that LLVM vectorizes, as
    :func:`_block_lods` (each stores one interleaved stream: more separate streams and LLVM
    gives up its runtime overlap checks, and the loop stays scalar)."""
    top = np.float32(max_aniso)
    if has_d:
        flat_dx = dx[start : start + m].reshape(-1)  # (2m,): LLVM vectorizes unit-stride
        flat_dy = dy[start : start + m].reshape(-1)  # reads from 0, not rows of (N, 2)
        for q in range(m):
            p = np.uint64(2 * q)
            dx0 = _finite_derivative(flat_dx[p])
            dx1 = _finite_derivative(flat_dx[p + 1])
            dy0 = _finite_derivative(flat_dy[p])
            dy1 = _finite_derivative(flat_dy[p + 1])
            ax, ay, bx, by = dx0 * wf, dx1 * hf, dy0 * wf, dy1 * hf  # float32, squared exactly
            len_x = np.sqrt(ax * ax + ay * ay)
            len_y = np.sqrt(bx * bx + by * by)
            major_is_x = len_x >= len_y
            p_max = max(len_x, len_y)
            taps = np.ceil(p_max / max(min(len_x, len_y), _P_MIN) - _TAP_SLACK)
            taps = min(max(taps, _F1), top)
            f = np.uint64(4 * q)
            feet[f] = taps
            feet[f + 1] = max(p_max / taps, _RHO2_MIN)  # λ's argument, for now
            feet[f + 2] = dx0 if major_is_x else dy0
            feet[f + 3] = dx1 if major_is_x else dy1
    else:
        for q in range(m):  # no derivatives: a point footprint, one tap
            f = np.uint64(4 * q)
            feet[f] = _F1
            feet[f + 1] = _RHO2_MIN
            feet[f + 2] = _F0
            feet[f + 3] = _F0
    last = np.float32(count - 1)
    for q in range(m):
        f = np.uint64(4 * q + 1)
        ratio = feet[f]
        lam = np.float32(log2_positive(ratio)) + bias
        lam = bias if ratio <= _F1 and bias <= _F0 else lam  # as _block_lods
        feet[f] = min(max(lam, _F0), last)


@njit(cache=True)
def _block_anisotropic(
    uv, dx, dy, has_d, texels, offsets, widths, heights, ws, wt, bias, max_aniso, start, stop,
    out,
):  # fmt: skip
    """The mean of ``taps`` trilinear samples along the major axis (du, dv) per pixel, as
    ``sampling._anisotropic``: the footprints of the whole block first
    (:func:`_block_footprints`, SIMD), then per pixel and level (both levels of a tap share
    λ) three loops over the taps:

    1. and 2. per axis, the two texels and the weight of every tap at texel coordinate
       c + d·t_k (c = u·n − ½ of the pixel centre, d = du·n, t_k = (k + ½)/taps − ½, float64
       as the reference's tap positions) by GL's per-texel wrap (:func:`_tap_texels`,
       branch-free: LLVM turns each loop into SIMD code, 4 taps a step);
    3. the texel rows and weights summed on 4-lane RGBA vectors (texel_simd).

    The levels' sums are blended once (Σ lo + (Σ hi − Σ lo)·frac, the reference blends per
    tap) and divided by taps. Pixels with texel coordinates beyond ±2³⁰ (uv far outside
    [0, 1], where u·n − ½ no longer holds the half texel) take the reference's per-tap
    float64 steps instead. The results differ from the reference by rounding (< 1e-6).
    """
    m = stop - start
    feet = np.empty(4 * m, np.float32)
    _block_footprints(
        dx, dy, has_d, np.float32(widths[0]), np.float32(heights[0]), bias, max_aniso,
        offsets.shape[0], start, m, feet,
    )  # fmt: skip
    last = offsets.shape[0] - 1
    most = 4  # the block's most taps, rounded up to whole SIMD steps (the scratch's length)
    for q in range(m):
        most = max(most, (np.int64(feet[4 * q]) + 3) // 4 * 4)
    rows = np.empty((4, most), np.int64)
    weights = np.empty((2, most), np.float32)
    for q in range(m):  # the taps (written out here: inlined from a helper, numba would
        # reference-count the arrays per pixel)
        p = start + q
        u = _finite(uv[p, 0])
        v = _finite(uv[p, 1])
        taps = np.int64(feet[4 * q])
        lam = feet[4 * q + 1]
        au = feet[4 * q + 2]
        av = feet[4 * q + 3]
        level0 = np.floor(lam)
        frac = lam - level0
        k0 = np.int64(level0)
        step = 1.0 / taps  # t = (k + ½)/taps − ½ to ~1e-16 (the reference divides)
        lo = rgba4_zero()
        acc = rgba4_zero()
        for level in range(2 if frac > 0 else 1):
            lo = acc
            acc = rgba4_zero()
            w0, base0, wf0, hf0 = _level(
                offsets, widths, heights, k0 if level == 0 else min(k0 + 1, last)
            )
            cx = np.float64(u) * wf0 - 0.5  # texel coordinates of the pixel centre
            cy = np.float64(v) * hf0 - 0.5
            if abs(cx) < _LANE_COORD and abs(cy) < _LANE_COORD:
                lanes = (taps + 3) // 4 * 4  # no scalar remainder after the SIMD steps
                nx, px, ipx, mx = _wrap_params(wf0, ws)
                ny, py, ipy, my = _wrap_params(hf0, wt)
                du = au * nx
                dv = av * ny
                base = np.float64(base0)
                for k in range(lanes):  # one axis a loop (SIMD, 4 taps a step)
                    i0, i1, f = _tap_texels(cx + du * ((k + 0.5) * step - 0.5), nx, px, ipx, mx)
                    rows[0, k] = np.int64(i0)
                    rows[1, k] = np.int64(i1)
                    weights[0, k] = np.float32(f)
                for k in range(lanes):
                    j0, j1, g = _tap_texels(cy + dv * ((k + 0.5) * step - 0.5), ny, py, ipy, my)
                    rows[2, k] = np.int64(j0 * nx + base)
                    rows[3, k] = np.int64(j1 * nx + base)
                    weights[1, k] = np.float32(g)
                for k in range(taps):
                    fx = weights[0, k]
                    fy = weights[1, k]
                    gx = _F1 - fx
                    gy = _F1 - fy
                    i0 = rows[0, k]
                    i1 = rows[1, k]
                    r0 = rows[2, k]
                    r1 = rows[3, k]
                    acc = texel_weighted_sum(
                        acc, texels, np.uint64(r0 + i0), np.uint64(r0 + i1),
                        np.uint64(r1 + i0), np.uint64(r1 + i1),
                        gx * gy, fx * gy, gx * fy, fx * fy,
                    )  # fmt: skip
                continue
            for k in range(taps):  # far outside [0, 1]: the reference's float64 steps
                t = (np.float32(k) + _HALF) * step - _HALF
                us = _normalize_coord(u + au * t, ws)
                vs = _normalize_coord(v + av * t, wt)
                a00, a01, a10, a11, fx, fy = _quad(w0, base0, wf0, hf0, us, vs, ws, wt)
                gx = _F1 - fx
                gy = _F1 - fy
                acc = texel_weighted_sum(
                    acc, texels, a00, a01, a10, a11, gx * gy, fx * gy, gx * fy, fx * fy
                )
        if frac > 0:
            acc = rgba4_lerp(lo, acc, frac)
        rgba4_store(out, p, acc if taps == 1 else rgba4_divide(acc, np.float32(taps)))


@njit(cache=True)
def _block_summed_area(uv, dx, dy, has_d, sat, sat_w, sat_h, ws, wt, start, stop, out):
    """``sampling._summed_area``: Σ kx[a]·ky[b]·SAT[iy[b], ix[a]] / area per pixel, over
    a, b ≥ 1 when the box has no whole-period term (4 × 4 reads), else all 5 × 5. (The sum is
    written out here: inlined from a helper, numba would reference-count the table per pixel.)"""
    stride = sat_w + 1
    for p in range(start, stop):
        u, v, dx0, dx1, dy0, dy1 = _pixel(uv, dx, dy, has_d, p)
        ix, kx, iy, ky, area = _sat_box(sat_w, sat_h, u, v, has_d, dx0, dx1, dy0, dy1, ws, wt)
        first = 1 if kx[0] == 0.0 and ky[0] == 0.0 else 0
        s0 = 0.0
        s1 = 0.0
        s2 = 0.0
        s3 = 0.0
        for b in range(first, 5):
            row = iy[b] * stride
            for a in range(first, 5):
                weight = kx[a] * ky[b]
                k = np.uint64(row + ix[a])
                s0 += weight * sat[k, 0]
                s1 += weight * sat[k, 1]
                s2 += weight * sat[k, 2]
                s3 += weight * sat[k, 3]
        f32 = np.float32
        _store(out, p, (f32(s0 / area), f32(s1 / area), f32(s2 / area), f32(s3 / area)))


@njit(cache=True, parallel=True, fastmath=False)
def sample_kernel(
    mode, uv, dx, dy, has_d, texels, offsets, widths, heights, sat, sat_w, sat_h,
    ws, wt, bias, max_aniso, order_step, out,
):  # fmt: skip
    """Samples ``out[p] = texture(uv[p])`` for every pixel p, blocks of pixels in ``prange``.

    Args:
        mode: the filter that runs (an index into ``FILTERS``; the caller has already turned
            "no derivatives" into bilinear or trilinear as the reference does).
        uv, dx, dy: (N, 2) float32 (dx, dy (0, 2) when ``has_d`` is False); raw values, the
            non-finite handling happens here.
        texels, offsets, widths, heights: the ``MipPyramid`` arrays.
        sat, sat_w, sat_h: the summed-area table as (T, 4) float64 and its level's size
            (a dummy when mode is not summed_area).
        ws, wt: wrap mode indices (into ``WRAP_MODES``); bias: float32 λ bias;
        max_aniso: ≥ 1; order_step: a step coprime with the block count (block order).
        out: (N, 4) float32.
    """
    n = uv.shape[0]
    blocks = (n + BLOCK - 1) // BLOCK
    for q in prange(blocks):
        start = ((q * order_step) % blocks) * BLOCK
        stop = min(start + BLOCK, n)
        if mode == NEAREST:
            _block_nearest(uv, texels, widths, heights, ws, wt, start, stop, out)
        elif mode == BILINEAR:
            _block_bilinear(uv, texels, offsets, widths, heights, ws, wt, start, stop, out)
        elif mode == TRILINEAR:
            _block_trilinear(
                uv, dx, dy, has_d, texels, offsets, widths, heights, ws, wt, bias, start, stop,
                out,
            )  # fmt: skip
        elif mode == ANISOTROPIC:
            _block_anisotropic(
                uv, dx, dy, has_d, texels, offsets, widths, heights, ws, wt, bias, max_aniso,
                start, stop, out,
            )  # fmt: skip
        else:
            _block_summed_area(uv, dx, dy, has_d, sat, sat_w, sat_h, ws, wt, start, stop, out)


_NO_DERIVATIVES = np.zeros((0, 2), np.float32)
_NO_SAT = np.zeros((1, 4), np.float64)


def warm_up() -> float:
    """Compiles :func:`sample_kernel` (or loads it from numba's on-disk cache) by sampling a
    1 × 1 texture; one specialization serves every filter. Returns the seconds it took."""
    from renderer.textures.texture import Texture

    start = time.perf_counter()
    tex = Texture(np.zeros((1, 1, 4), np.float32), "warm-up")
    uv = np.zeros((1, 2), np.float32)
    sample_numba(tex, uv, uv, uv, "trilinear", "repeat", "repeat", 0.0, 16)
    return time.perf_counter() - start


def block_order_step(n: int) -> int:
    """A step coprime with the block count near its golden section (scrambles the blocks)."""
    blocks = max(1, -(-n // BLOCK))
    step = max(1, int(blocks * 0.6180339887))
    while np.gcd(step, blocks) != 1:
        step += 1
    return step


def sample_numba(
    tex,
    uv: np.ndarray,
    dx: np.ndarray | None,
    dy: np.ndarray | None,
    kind: str,
    wrap_s: str,
    wrap_t: str,
    lod_bias: float,
    max_anisotropy: int,
) -> np.ndarray:
    """Runs :func:`sample_kernel` for ``sample_texture`` (arguments already checked; ``kind``
    the filter that runs, from ``sampling._effective_filter``)."""
    n = uv.shape[0]
    out = np.empty((n, 4), np.float32)
    if n == 0:
        return out
    pyr = tex.pyramid
    has_d = dx is not None
    if kind == "summed_area":
        sat = tex.sat
        table, sat_w, sat_h = sat.table.reshape(-1, 4), sat.width, sat.height
    else:
        table, sat_w, sat_h = _NO_SAT, 1, 1
    sample_kernel(
        FILTERS.index(kind),
        np.ascontiguousarray(uv, np.float32),
        np.ascontiguousarray(dx, np.float32) if has_d else _NO_DERIVATIVES,
        np.ascontiguousarray(dy, np.float32) if has_d else _NO_DERIVATIVES,
        has_d,
        np.ascontiguousarray(pyr.texels, np.float32),
        np.ascontiguousarray(pyr.offsets, np.int64),
        np.ascontiguousarray(pyr.widths, np.int32),
        np.ascontiguousarray(pyr.heights, np.int32),
        np.ascontiguousarray(table, np.float64),
        int(sat_w),
        int(sat_h),
        WRAP_MODES.index(wrap_s),
        WRAP_MODES.index(wrap_t),
        np.float32(lod_bias),
        max(1, int(max_anisotropy)),
        block_order_step(n),
        out,
    )
    return out


# serial twins for one-thread renders (renderer.kernels); sample_kernel's keeps numba's runtime
# for the filter helpers it calls, which allocate: compiled first from a twin without it (as
# make install's processes may), they failed to compile
with_serial_twins(globals(), allocating={"sample_kernel"})

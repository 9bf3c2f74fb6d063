"""The 4-lane RGBA intrinsics of renderer.textures.texel_simd (bit for bit the scalar float32
arithmetic they replace) and the anisotropic taps' per-texel wrap (the reference's wrap of the
coordinate followed by its texel lookup)."""

from __future__ import annotations

import numpy as np
import pytest
from numba import njit

from renderer.textures import WRAP_MODES
from renderer.textures import sampling as ref
from renderer.textures import sampling_kernels as sk
from renderer.textures.texel_simd import (
    rgba4_channels,
    rgba4_divide,
    rgba4_lerp,
    rgba4_store,
    rgba4_zero,
    texel_bilinear,
    texel_weighted_sum,
)

F32 = np.float32


@njit
def _bilinear_rows(texels, rows, fx, fy, out):
    for k in range(rows.shape[0]):
        v = texel_bilinear(texels, rows[k, 0], rows[k, 1], rows[k, 2], rows[k, 3], fx[k], fy[k])
        rgba4_store(out, k, v)


@njit
def _weighted_rows(texels, rows, weights, out):
    acc = rgba4_zero()
    for k in range(rows.shape[0]):
        acc = texel_weighted_sum(
            acc, texels, rows[k, 0], rows[k, 1], rows[k, 2], rows[k, 3],
            weights[k, 0], weights[k, 1], weights[k, 2], weights[k, 3],
        )  # fmt: skip
        rgba4_store(out, k, acc)


@njit
def _lerp_divide(texels, a, b, f, divisor):
    lo = texel_bilinear(texels, a, a, a, a, F32(0.0), F32(0.0))  # = texel a
    hi = texel_bilinear(texels, b, b, b, b, F32(0.0), F32(0.0))
    return rgba4_channels(rgba4_lerp(lo, hi, f)), rgba4_channels(rgba4_divide(hi, divisor))


def _texels(n: int, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-2.0, 3.0, (n, 4)).astype(F32)


def test_texel_bilinear_is_the_scalar_lerps_bit_for_bit():
    texels = _texels(50, 0)
    rng = np.random.default_rng(1)
    rows = rng.integers(0, 50, (200, 4))
    fx, fy = rng.random((2, 200), dtype=F32)
    out = np.full((200, 4), np.nan, F32)
    _bilinear_rows(texels, rows, fx, fy, out)
    t = [texels[rows[:, c]] for c in range(4)]
    wx, wy = fx[:, None], fy[:, None]
    top = t[0] + (t[1] - t[0]) * wx  # float32 throughout, as sampling_kernels._lerp
    bottom = t[2] + (t[3] - t[2]) * wx
    np.testing.assert_array_equal(out, top + (bottom - top) * wy)


def test_texel_weighted_sum_accumulates_left_to_right_in_float32():
    texels = _texels(30, 2)
    rng = np.random.default_rng(3)
    rows = rng.integers(0, 30, (64, 4)).astype(np.uint64)
    weights = rng.random((64, 4), dtype=F32)
    out = np.empty((64, 4), F32)
    _weighted_rows(texels, rows, weights, out)
    acc = np.zeros(4, F32)
    for k in range(64):
        t = texels[rows[k].astype(np.int64)]
        w = weights[k]
        acc = acc + (((w[0] * t[0] + w[1] * t[1]) + w[2] * t[2]) + w[3] * t[3])
        np.testing.assert_array_equal(out[k], acc)


def test_lerp_divide_and_channels():
    texels = np.array([[1, 2, 3, 4], [5, 10, -3, 0]], F32)
    lerped, divided = _lerp_divide(texels, 0, 1, F32(0.25), F32(3.0))
    assert lerped == (2.0, 4.0, 1.5, 3.0)  # 1 + (5 − 1)/4, 2 + 8/4, 3 − 6/4, 4 − 4/4
    assert divided == tuple(F32(x) / F32(3.0) for x in (5, 10, -3, 0))


@njit
def _tap_texels_of(xs, n, mode, out):
    nf, period, inv, mirror_from = sk._wrap_params(F32(n), mode)
    for k in range(xs.shape[0]):
        out[k, 0], out[k, 1], out[k, 2] = sk._tap_texels(xs[k], nf, period, inv, mirror_from)


@pytest.mark.parametrize("mode", WRAP_MODES)
@pytest.mark.parametrize("n", [1, 2, 3, 8])
def test_per_texel_wrap_reads_the_references_texels_with_its_weights(mode, n):
    """The taps' texels and weights (i0, i1, f: 1 − f on i0, f on i1) against the reference's
    path for the same coordinate: u = (x + ½)/n wrapped by ``_normalize_coord``, then
    ``_texel_axis``. Texel coordinates x over three periods either side, texel centres and
    edges included; both sides as {texel: weight}."""
    xs = np.concatenate([np.arange(-3 * n, 3 * n, 0.125), np.arange(-3 * n, 3 * n) + 1e-9])
    out = np.empty((xs.shape[0], 3))
    _tap_texels_of(xs, n, WRAP_MODES.index(mode), out)
    u = (xs + 0.5) / n
    i0, i1, f = ref._texel_axis(ref._normalize_coord(u, mode), n, float(n), mode == "repeat")
    for k in range(xs.shape[0]):
        mine: dict[int, float] = {}
        theirs: dict[int, float] = {}
        for texel, weight in ((out[k, 0], 1 - out[k, 2]), (out[k, 1], out[k, 2])):
            mine[int(texel)] = mine.get(int(texel), 0.0) + weight
        for texel, weight in ((i0[k], 1 - f[k]), (i1[k], f[k])):
            theirs[int(texel)] = theirs.get(int(texel), 0.0) + weight
        assert all(0 <= t < n for t in mine)
        keys = set(mine) | set(theirs)
        for t in keys:
            assert abs(mine.get(t, 0.0) - theirs.get(t, 0.0)) < 1e-9, (xs[k], mine, theirs)

"""renderer.kernel_math's inline log2 and the trilinear λ pass built on it, against numpy's
float64 logarithm and λ computed by hand."""

from __future__ import annotations

import numpy as np
from numba import njit

from renderer.kernel_math import log2_positive
from renderer.textures.sampling_kernels import _block_lods


@njit(cache=False)
def _log2_all(x: np.ndarray, out: np.ndarray) -> None:
    for i in range(x.shape[0]):
        out[i] = log2_positive(x[i])


def test_log2_positive_is_the_logarithm_over_the_float32_range() -> None:
    rng = np.random.default_rng(7)
    tiny = float(np.finfo(np.float32).smallest_subnormal)
    x = np.concatenate(
        [
            2.0 ** np.arange(-149, 128, dtype=np.float64),  # exact powers: exact logarithms
            [float(np.nextafter(np.float32(1.0), np.float32(2.0)))],  # 1 + 2^-23
            np.sqrt(2.0) * np.array([1 - 1e-16, 1.0, 1 + 1e-16]),  # the mantissa fold
            [tiny, float(np.finfo(np.float32).tiny), float(np.finfo(np.float32).max)],
            rng.random(20_000).astype(np.float32).astype(np.float64) + tiny,
            np.exp(rng.uniform(-100, 88, 20_000)).astype(np.float32).astype(np.float64),
        ]
    )
    got = np.empty_like(x)
    _log2_all(x, got)
    expected = np.log2(x)
    np.testing.assert_array_equal(got[:277], np.arange(-149, 128))
    assert np.all(np.abs(got - expected) <= 1e-12 + 1e-15 * np.abs(expected))
    # rounded to float32: within one ulp of the correctly rounded logarithm (as log2f is)
    x32 = x[(x >= tiny) & (x <= np.finfo(np.float32).max)].astype(np.float32)
    got32 = np.empty(x32.shape, np.float64)
    _log2_all(x32.astype(np.float64), got32)
    ulps = np.abs(
        got32.astype(np.float32).view(np.int32).astype(np.int64)
        - np.log2(x32.astype(np.float64)).astype(np.float32).view(np.int32).astype(np.int64)
    )
    assert ulps.max() <= 1


def test_block_lods_is_half_the_log2_of_the_larger_footprint() -> None:
    """λ = ½ log2 max(|∂uv/∂x|², |∂uv/∂y|²) in texels, + bias; a magnified pixel (ρ ≤ 1) with
    bias ≤ 0 gets the bias; non-finite derivatives count as 0 (ρ² floored at 1e-30)."""
    w, h = 256, 64
    dx = np.array([[1 / 64, 0], [0, 1 / 16], [1 / 512, 0], [np.nan, 0], [3 / 256, 4 / 64]])
    dy = np.array([[0, 1 / 64], [0, 0], [0, 1 / 128], [0, 0], [0, 0]])
    dx, dy = dx.astype(np.float32), dy.astype(np.float32)
    # by hand, in texels: (4, 0) | (0, 1): 16; (0, 4): 16; (0.5, 0) | (0, 0.5): 0.25; NaN → 0;
    # (3, 4): 25
    texel = np.array([16.0, 16.0, 0.25, 0.0, 25.0])
    for bias in (0.0, -0.5, 1.5):
        lams = np.full(6, 99.0, np.float32)  # one past the end: left alone
        _block_lods(dx, dy, np.float32(w), np.float32(h), np.float32(bias), 0, 5, lams)
        expected = 0.5 * np.log2(np.maximum(texel, 1e-30)) + bias
        if bias <= 0:
            expected[texel <= 1] = bias
        np.testing.assert_allclose(lams[:5], expected, rtol=0, atol=1e-6)
        assert lams[5] == 99.0
    lams = np.empty(3, np.float32)
    _block_lods(dx, dy, np.float32(w), np.float32(h), np.float32(0), 2, 3, lams)  # from pixel 2
    np.testing.assert_allclose(lams, [0.0, 0.0, np.log2(5.0)], atol=1e-6)

"""renderer.kernel_math's inline log2, exp2 and power, and the trilinear λ pass built on
them, against numpy's float64 logarithm, exponential and power, C99's special cases of pow
(Annex F.9.4.4) and λ computed by hand."""

from __future__ import annotations

import numpy as np
from numba import njit

from renderer.kernel_math import exp2, log2_positive, power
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


@njit(cache=False)
def _exp2_all(y: np.ndarray, out: np.ndarray) -> None:
    for i in range(y.shape[0]):
        out[i] = exp2(y[i])


@njit(cache=False, error_model="numpy")
def _power_all(x: np.ndarray, n: np.ndarray, out: np.ndarray) -> None:
    for i in range(x.shape[0]):
        out[i] = power(x[i], n[i])


def test_exp2_is_the_exponential_over_the_float64_normals() -> None:
    rng = np.random.default_rng(11)
    y = np.concatenate(
        [
            np.arange(-1022, 1024, dtype=np.float64),  # integers: exact powers of two
            rng.uniform(-1022, 1024, 50_000),
            rng.uniform(-1, 1, 20_000),
            [-1e-300, 1e-300, np.nextafter(1024.0, 0.0), np.nextafter(-1022.0, 0.0)],
        ]
    )
    got = np.empty_like(y)
    _exp2_all(y, got)
    np.testing.assert_array_equal(got[:2046], 2.0 ** np.arange(-1022, 1024))
    expected = np.exp2(y)
    assert np.all(np.abs(got - expected) <= 3e-12 * expected)
    edges = np.array([-1022.5, -2000.0, -np.inf, 1024.0, 5000.0, np.inf, np.nan])
    got = np.empty_like(edges)
    _exp2_all(edges, got)
    np.testing.assert_array_equal(got[:6], [0.0, 0.0, 0.0, np.inf, np.inf, np.inf])
    assert np.isnan(got[6])


def test_power_is_powf_over_the_float32_range() -> None:
    """Against numpy's float64 power of the same float32 operands: relative error below
    2e-12 (3 + |n|) in float64, so a few float32 ulps where the result is a normal float32
    (the Phong exponents reach 2 / 0.05⁴ − 2 ≈ 320 000)."""
    rng = np.random.default_rng(5)
    x = np.concatenate(
        [
            rng.random(30_000),  # cosines of the lobe
            np.exp(rng.uniform(-80, 80, 30_000)),
            rng.random(10_000) * 1e-30,
        ]
    ).astype(np.float32)
    n = np.concatenate(
        [
            rng.uniform(0, 320_000, 30_000),
            rng.uniform(-1, 1, 30_000),
            rng.uniform(0, 4, 10_000),
        ]
    ).astype(np.float32)
    got = np.empty(x.shape, np.float64)
    _power_all(x, n, got)
    expected = x.astype(np.float64) ** n.astype(np.float64)
    normal = (expected > 2.0**-1000) & (expected < 2.0**1000)
    assert normal.sum() > 40_000
    err = np.abs(got[normal] - expected[normal]) / expected[normal]
    assert np.all(err <= 2e-12 * (3 + np.abs(n[normal].astype(np.float64))))
    # rounded to float32 where the power is a normal float32 and n is a Phong exponent's
    # size (≤ 1000): within 2 ulps of the correctly rounded float32
    f32 = normal & (expected > 2.0**-126) & (expected < 2.0**127) & (np.abs(n) <= 1000)
    ulps = np.abs(
        got[f32].astype(np.float32).view(np.int32).astype(np.int64)
        - expected[f32].astype(np.float32).view(np.int32).astype(np.int64)
    )
    assert f32.sum() > 20_000 and ulps.max() <= 2
    assert np.all(got[~normal & (expected < 1)] < 2.0**-900)  # underflow: 0 or nearly


def test_power_keeps_powfs_special_cases() -> None:
    """C99 F.9.4.4, for x ≥ 0 or NaN: pow(x, ±0) = 1 for any x, pow(1, n) = 1 for any n,
    pow(+0, n) = +0 for n > 0 and +inf for n < 0, pow(+inf, n) = +inf for n > 0 and +0 for
    n < 0, NaN otherwise where an operand is NaN; pow(x, ±inf) = +0 / +inf for x < 1 / > 1."""
    nan, inf = np.nan, np.inf
    cases = [
        (0.0, 0.0, 1.0), (nan, 0.0, 1.0), (inf, 0.0, 1.0), (0.3, -0.0, 1.0),
        (1.0, nan, 1.0), (1.0, inf, 1.0), (1.0, -7.5, 1.0),
        (0.0, 2.5, 0.0), (0.0, 1e-3, 0.0), (0.0, -2.0, inf), (0.0, -inf, inf),
        (inf, 3.0, inf), (inf, -3.0, 0.0),
        (nan, 2.0, nan), (0.5, nan, nan), (0.0, nan, nan), (nan, nan, nan),
        (0.5, inf, 0.0), (2.0, inf, inf), (0.5, -inf, inf), (2.0, -inf, 0.0),
        (0.5, 2.0, 0.25), (2.0, 10.0, 1024.0), (4.0, 0.5, 2.0), (8.0, -1.0 / 3.0, 0.5),
        (1e-30, 5.0, 0.0), (1e30, 5.0, inf),  # under- and overflow of float32
    ]  # fmt: skip
    x = np.array([c[0] for c in cases], np.float32)
    n = np.array([c[1] for c in cases], np.float32)
    expected = np.array([c[2] for c in cases])
    got = np.empty(x.shape, np.float64)
    _power_all(x, n, got)
    with np.errstate(over="ignore"):  # 1e150 → inf, as powf overflows
        got32 = got.astype(np.float32)
    np.testing.assert_allclose(got32[:-2], expected[:-2], rtol=1e-6, atol=0)
    np.testing.assert_array_equal(np.isnan(got32), np.isnan(expected))
    assert got32[-2] < np.finfo(np.float32).tiny and got32[-1] == inf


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

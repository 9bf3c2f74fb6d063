"""Texture sampling: expected values computed independently (GL formulas by hand, per sample)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from renderer.kernels import KERNELS, KERNELS_ENV
from renderer.scene.model import Sampler, TextureTransform
from renderer.textures import (
    Texture,
    apply_texture_transform,
    build_pyramid,
    filter_for_sampler,
    sample_texture,
    texture_lod,
)

RNG = np.random.default_rng(1234)


@pytest.fixture(autouse=True, params=KERNELS)
def kernels(request, monkeypatch):
    """Every test here runs on the numba kernels and on the numpy reference."""
    monkeypatch.setenv(KERNELS_ENV, request.param)
    return request.param


def random_texture(h: int, w: int, seed: int = 0) -> tuple[Texture, np.ndarray]:
    data = np.random.default_rng(seed).random((h, w, 4)).astype(np.float32)
    return Texture(data.copy(), "test"), data.astype(np.float64)


def gl_wrap(i: int, n: int, mode: str) -> int:
    """The GL spec's wrap table, one integer at a time (independent of the implementation)."""
    if mode == "repeat":
        return i % n
    if mode == "clamp_to_edge":
        return min(max(i, 0), n - 1)
    m = i % (2 * n) - n
    mirror = m if m >= 0 else -(1 + m)
    return (n - 1) - mirror


def gl_nearest(data: np.ndarray, u: float, v: float, ws: str, wt: str) -> np.ndarray:
    h, w = data.shape[:2]
    return data[gl_wrap(math.floor(v * h), h, wt), gl_wrap(math.floor(u * w), w, ws)]


def gl_bilinear(data: np.ndarray, u: float, v: float, ws: str, wt: str) -> np.ndarray:
    h, w = data.shape[:2]
    x, y = u * w - 0.5, v * h - 0.5
    i0, j0 = math.floor(x), math.floor(y)
    a, b = x - i0, y - j0
    i1, j1 = gl_wrap(i0 + 1, w, ws), gl_wrap(j0 + 1, h, wt)
    i0, j0 = gl_wrap(i0, w, ws), gl_wrap(j0, h, wt)
    return (
        (1 - a) * (1 - b) * data[j0, i0]
        + a * (1 - b) * data[j0, i1]
        + (1 - a) * b * data[j1, i0]
        + a * b * data[j1, i1]
    )


MODES = ["repeat", "mirrored_repeat", "clamp_to_edge"]


@pytest.mark.parametrize("shape", [(5, 7), (16, 16), (3, 1), (1, 9)])
def test_nearest_returns_the_analytic_texel_non_power_of_two(shape):
    tex, data = random_texture(*shape, seed=3)
    h, w = shape
    jj, ii = np.mgrid[0:h, 0:w]
    frac = RNG.uniform(0.05, 0.95, (2, h, w))
    uv = np.stack([(ii + frac[0]) / w, (jj + frac[1]) / h], -1).reshape(-1, 2)
    out = sample_texture(tex, uv, filter="nearest")
    np.testing.assert_array_equal(out, data.reshape(-1, 4).astype(np.float32))


@pytest.mark.parametrize("ws", MODES)
@pytest.mark.parametrize("wt", MODES)
def test_wrap_modes_match_gl_definitions_outside_unit_square(ws, wt):
    tex, data = random_texture(5, 6, seed=7)
    coords = [-0.25, 1.3, 2.75, -1.63, 0.53, 0.04, 0.97, -3.01, 5.53]  # off texel edges
    uv = np.array([(u, v) for u in coords for v in coords], np.float32)
    for filt, ref in (("nearest", gl_nearest), ("bilinear", gl_bilinear)):
        out = sample_texture(tex, uv, filter=filt, wrap_s=ws, wrap_t=wt)
        expected = np.array([ref(data, float(u), float(v), ws, wt) for u, v in uv])
        np.testing.assert_allclose(out, expected, atol=2e-6, err_msg=filt)


def test_bilinear_matches_hand_formula_at_random_points():
    tex, data = random_texture(9, 13, seed=11)
    uv = RNG.uniform(-2, 3, (500, 2)).astype(np.float32)
    out = sample_texture(tex, uv, filter="bilinear")
    expected = np.array([gl_bilinear(data, float(u), float(v), "repeat", "repeat") for u, v in uv])
    np.testing.assert_allclose(out, expected, atol=2e-6)


def test_bilinear_at_texel_centre_and_midpoint():
    data = np.zeros((2, 2, 4), np.float32)
    data[0, 0, 0], data[0, 1, 0], data[1, 0, 0], data[1, 1, 0] = 1.0, 3.0, 5.0, 9.0
    tex = Texture(data, "t")
    uv = np.array([[0.25, 0.25], [0.5, 0.25], [0.5, 0.5], [0.75, 0.75]], np.float32)
    out = sample_texture(tex, uv, filter="bilinear", wrap_s="clamp_to_edge",
                         wrap_t="clamp_to_edge")[:, 0]  # fmt: skip
    np.testing.assert_allclose(out, [1.0, 2.0, 4.5, 9.0], atol=1e-6)


@settings(max_examples=60, deadline=None)
@given(
    u=st.floats(-20, 20, allow_nan=False),
    v=st.floats(-20, 20, allow_nan=False),
    mode=st.sampled_from(MODES),
)
def test_wrap_properties_hold_for_any_coordinate(u, v, mode):
    tex, data = random_texture(4, 3, seed=5)
    uv = np.array([[u, v]], np.float32)
    got = sample_texture(tex, uv, filter="bilinear", wrap_s=mode, wrap_t=mode)[0]
    uu, vv = float(uv[0, 0]), float(uv[0, 1])
    np.testing.assert_allclose(got, gl_bilinear(data, uu, vv, mode, mode), atol=1e-4)
    if mode == "repeat":  # periodic with period 1
        shifted = sample_texture(tex, uv + np.float32(3.0), filter="bilinear")[0]
        np.testing.assert_allclose(got, shifted, atol=1e-4)
    if mode == "mirrored_repeat":  # symmetric about 0 and periodic with period 2
        mirrored = sample_texture(tex, -uv, filter="bilinear", wrap_s=mode, wrap_t=mode)[0]
        np.testing.assert_allclose(got, mirrored, atol=1e-4)
    if mode == "clamp_to_edge":
        clipped = sample_texture(tex, np.clip(uv, 0, 1), filter="bilinear", wrap_s=mode,
                                 wrap_t=mode)[0]  # fmt: skip
        np.testing.assert_allclose(got, clipped, atol=1e-4)


def checkerboard(n: int) -> Texture:
    jj, ii = np.mgrid[0:n, 0:n]
    value = ((ii + jj) % 2).astype(np.float32)
    data = np.repeat(value[..., None], 4, axis=2)
    data[..., 3] = 1.0
    return Texture(data, "checker")


def minified_grid(n_tex: int, factor: int, pixels: int):
    """uv of a pixels² screen where each pixel step moves ``factor`` texels."""
    py, px = np.mgrid[0:pixels, 0:pixels].astype(np.float32)
    step = np.float32(factor / n_tex)
    uv = np.stack([(px + 0.5) * step, (py + 0.5) * step], -1).reshape(-1, 2)
    dx = np.tile(np.array([[step, 0.0]], np.float32), (uv.shape[0], 1))
    dy = np.tile(np.array([[0.0, step]], np.float32), (uv.shape[0], 1))
    return uv, dx, dy


def test_trilinear_minified_checkerboard_is_uniform_grey_and_nearest_aliases():
    tex = checkerboard(256)
    uv, dx, dy = minified_grid(256, 8, 64)
    np.testing.assert_allclose(texture_lod(tex, dx, dy), 3.0, atol=1e-5)
    tri = sample_texture(tex, uv, dx, dy, filter="trilinear")[:, 0]
    assert tri.std() < 0.03
    assert abs(tri.mean() - 0.5) < 0.01
    near = sample_texture(tex, uv, dx, dy, filter="nearest")[:, 0]
    # every nearest sample lands on the same parity: a solid colour instead of the mean grey
    assert abs(near.mean() - 0.5) > 0.4
    # a non-integer step: nearest gives a high-contrast moiré, trilinear stays grey
    uv2, dx2, dy2 = minified_grid(256, 8, 64)
    uv2 *= np.float32(1.13)
    dx2 *= np.float32(1.13)
    dy2 *= np.float32(1.13)
    assert sample_texture(tex, uv2, dx2, dy2, filter="nearest")[:, 0].std() > 0.4
    assert sample_texture(tex, uv2, dx2, dy2, filter="trilinear")[:, 0].std() < 0.03


def test_trilinear_blends_the_two_nearest_levels_and_magnification_is_bilinear():
    tex, data = random_texture(16, 16, seed=2)
    level1 = data.reshape(8, 2, 8, 2, 4).mean(axis=(1, 3))
    level2 = data.reshape(4, 4, 4, 4, 4).mean(axis=(1, 3))
    # λ = 1.5 at the centre of level-2 texel (1, 2): texel centres of both levels nearby
    rho = 2**1.5
    d = np.float32(rho / 16)
    u, v = (2 + 0.5) / 4, (1 + 0.5) / 4  # centre of level-2 texel (row 1, col 2)
    uv = np.array([[u, v]], np.float32)
    out = sample_texture(tex, uv, np.array([[d, 0]], np.float32), np.array([[0, d]], np.float32))
    l1 = gl_bilinear(level1, u, v, "repeat", "repeat")
    l2 = level2[1, 2]
    np.testing.assert_allclose(out[0], 0.5 * l1 + 0.5 * l2, atol=1e-5)
    # magnification (ρ < 1): bilinear on level 0
    small = np.float32(0.3 / 16)
    uv = RNG.uniform(0, 1, (50, 2)).astype(np.float32)
    dx = np.tile(np.array([[small, 0]], np.float32), (50, 1))
    out = sample_texture(tex, uv, dx, dx[:, ::-1].copy(), filter="trilinear")
    np.testing.assert_allclose(out, sample_texture(tex, uv, filter="bilinear"), atol=1e-6)


def test_mip_levels_are_box_filtered_for_even_and_odd_sizes():
    data = np.random.default_rng(4).random((12, 5, 4)).astype(np.float32)
    pyr = build_pyramid(data)
    sizes = [(int(h), int(w)) for h, w in zip(pyr.heights, pyr.widths, strict=True)]
    assert sizes == [(12, 5), (6, 2), (3, 1), (1, 1)]
    # level 1: rows pair up; the 5 columns split at 2.5: weights (1, 1, .5) and (.5, 1, 1) / 2.5
    rows = 0.5 * (data[0::2] + data[1::2]).astype(np.float64)
    col0 = (rows[:, 0] + rows[:, 1] + 0.5 * rows[:, 2]) / 2.5
    col1 = (0.5 * rows[:, 2] + rows[:, 3] + rows[:, 4]) / 2.5
    np.testing.assert_allclose(pyr.level(1)[:, 0], col0, atol=1e-6)
    np.testing.assert_allclose(pyr.level(1)[:, 1], col1, atol=1e-6)
    # every level keeps the mean (area-weighted box filter)
    for k in range(pyr.count):
        np.testing.assert_allclose(pyr.level(k).mean(axis=(0, 1)), data.mean(axis=(0, 1)),
                                   atol=1e-5)  # fmt: skip


def test_summed_area_at_exact_4x_minification_equals_block_means():
    tex, data = random_texture(32, 32, seed=9)
    means = data.reshape(8, 4, 8, 4, 4).mean(axis=(1, 3))
    jj, ii = np.mgrid[0:8, 0:8]
    uv = np.stack([(4 * ii + 2) / 32, (4 * jj + 2) / 32], -1).reshape(-1, 2).astype(np.float32)
    d = np.float32(4 / 32)
    dx = np.tile(np.array([[d, 0]], np.float32), (64, 1))
    dy = np.tile(np.array([[0, d]], np.float32), (64, 1))
    out = sample_texture(tex, uv, dx, dy, filter="summed_area")
    np.testing.assert_allclose(out, means.reshape(-1, 4), atol=1e-6)


@pytest.mark.parametrize("mode", MODES)
def test_summed_area_box_across_the_edge_follows_the_wrap_mode(mode):
    tex, data = random_texture(8, 8, seed=21)
    # a 4-texel box straddling u = 0: texels -2..1 (and rows 2..5)
    uv = np.array([[0.0, 0.5]], np.float32)
    d = np.float32(4 / 8)
    out = sample_texture(tex, uv, np.array([[d, 0]], np.float32), np.array([[0, d]], np.float32),
                         filter="summed_area", wrap_s=mode, wrap_t=mode)  # fmt: skip
    cols = [gl_wrap(i, 8, mode) for i in (-2, -1, 0, 1)]
    expected = data[2:6][:, cols].mean(axis=(0, 1))
    np.testing.assert_allclose(out[0], expected, atol=1e-6)


def test_summed_area_with_fractional_box_integrates_texels_exactly():
    tex, data = random_texture(8, 8, seed=22)
    # box [1.5, 4.0] × [2.0, 3.0] texels: half of column 1, columns 2, 3 in full; row 2
    u, v = 2.75 / 8, 2.5 / 8
    out = sample_texture(tex, np.array([[u, v]], np.float32),
                         np.array([[2.5 / 8, 0]], np.float32), np.array([[0, 1 / 8]], np.float32),
                         filter="summed_area")  # fmt: skip
    expected = (0.5 * data[2, 1] + data[2, 2] + data[2, 3]) / 2.5
    np.testing.assert_allclose(out[0], expected, atol=1e-6)


def stripes_along_v(n: int = 256, period: int = 8) -> Texture:
    rows = 0.5 + 0.5 * np.sin(2 * np.pi * (np.arange(n) + 0.5) / period)
    data = np.ones((n, n, 4), np.float32)
    data[..., :3] = rows[:, None, None]
    return Texture(data, "stripes")


def test_anisotropic_footprint_summed_area_and_anisotropic_keep_detail_trilinear_blurs():
    tex = stripes_along_v()
    n = 256
    # footprint 16 texels along u, 1 texel along v; pattern varies along v only
    py, px = np.mgrid[0:64, 0:16].astype(np.float32)
    uv = np.stack([(px * 16 + 8) / n, (py + 0.5) / n], -1).reshape(-1, 2).astype(np.float32)
    m = uv.shape[0]
    dx = np.tile(np.array([[16 / n, 0]], np.float32), (m, 1))
    dy = np.tile(np.array([[0, 1 / n]], np.float32), (m, 1))
    reference = sample_texture(tex, uv, filter="nearest")[:, 0]
    var_ref = reference.var()
    kept = {
        f: sample_texture(tex, uv, dx, dy, filter=f)[:, 0].var() / var_ref
        for f in ("summed_area", "anisotropic", "trilinear")
    }
    assert kept["summed_area"] > 0.9
    assert kept["anisotropic"] > 0.6
    assert kept["trilinear"] < 0.05


def test_filter_precedence():
    assert filter_for_sampler(None, "summed_area") == "summed_area"
    assert filter_for_sampler(Sampler(mag_filter="LINEAR", min_filter="LINEAR"), "trilinear") == (
        "trilinear"
    )
    assert filter_for_sampler(Sampler(mag_filter="NEAREST", min_filter="NEAREST"), "trilinear") == (
        "nearest"
    )
    assert filter_for_sampler(Sampler(mag_filter=9728, min_filter=9984), "anisotropic") == "nearest"
    assert filter_for_sampler(Sampler(mag_filter="NEAREST"), "bilinear") == "nearest"
    assert (
        filter_for_sampler(Sampler(mag_filter="NEAREST", min_filter="LINEAR_MIPMAP_LINEAR"),
                           "trilinear") == "trilinear"
    )  # fmt: skip
    assert filter_for_sampler(Sampler(), "bilinear") == "bilinear"
    with pytest.raises(ValueError):
        filter_for_sampler(None, "cubic")


def test_texture_transform_by_hand():
    t = TextureTransform(offset=(0.5, 0.0), rotation=math.pi / 2, scale=(2.0, 1.0))
    uv = np.array([[1.0, 0.0], [0.0, 1.0]], np.float32)
    d = np.array([[0.1, 0.0], [0.0, 0.2]], np.float32)
    out, dx, dy = apply_texture_transform(uv, t, d, d)
    # scale → (2, 0), (0, 1); rotate by KHR's [[c, s], [−s, c]] → (0, −2), (1, 0); + offset
    np.testing.assert_allclose(out, [[0.5, -2.0], [1.5, 0.0]], atol=1e-6)
    np.testing.assert_allclose(dx, [[0.0, -0.2], [0.2, 0.0]], atol=1e-6)
    same, none_dx, _ = apply_texture_transform(uv, None, None, None)
    assert same is not None and none_dx is None
    np.testing.assert_array_equal(same, uv)


def test_non_finite_and_huge_coordinates_do_not_crash():
    tex, data = random_texture(4, 4, seed=1)
    uv = np.array([[np.nan, 0.5], [np.inf, -np.inf], [1e30, -1e30], [0.1, 0.1]], np.float32)
    d = np.array([[np.nan, 0.0], [1e30, 0], [0, 0], [0.01, 0]], np.float32)
    for f in ("nearest", "bilinear", "trilinear", "summed_area", "anisotropic"):
        for mode in MODES:
            out = sample_texture(tex, uv, d, d, filter=f, wrap_s=mode, wrap_t=mode)
            assert out.shape == (4, 4) and np.isfinite(out).all()
            assert (out >= -1e-6).all() and (out <= 1 + 1e-6).all()


def test_large_n_is_chunked_consistently():
    tex, _ = random_texture(64, 48, seed=8)
    from renderer.textures import sampling

    n = sampling.CHUNK * 2 + 17
    uv = np.random.default_rng(2).uniform(-1, 2, (n, 2)).astype(np.float32)
    d = np.random.default_rng(3).uniform(0, 0.2, (n, 2)).astype(np.float32)
    full = sample_texture(tex, uv, d, d[:, ::-1].copy(), filter="trilinear")
    part = sample_texture(tex, uv[-100:], d[-100:], d[-100:, ::-1].copy(), filter="trilinear")
    np.testing.assert_array_equal(full[-100:], part)


def test_bad_arguments_raise_value_error():
    tex, _ = random_texture(2, 2)
    uv = np.zeros((3, 2), np.float32)
    with pytest.raises(ValueError):
        sample_texture(tex, uv, filter="cubic")
    with pytest.raises(ValueError):
        sample_texture(tex, uv, wrap_s="clamp")
    with pytest.raises(ValueError):
        sample_texture(tex, np.zeros((3, 3), np.float32))
    with pytest.raises(ValueError):
        sample_texture(tex, uv, uv, None)


def test_summed_area_on_a_coarser_level_for_huge_textures(monkeypatch):
    from renderer.textures import texture as texture_module

    monkeypatch.setattr(texture_module, "SAT_MAX_TEXELS", 64)  # 16² → the SAT is on level 1
    tex, data = random_texture(16, 16, seed=30)
    assert (tex.sat.level, tex.sat.width, tex.sat.height) == (1, 8, 8)
    # an 8×8-texel box of level 0 aligned to 2×2 blocks is exact on level 1 too
    uv = np.array([[0.5, 0.5]], np.float32)
    d = np.float32(8 / 16)
    out = sample_texture(tex, uv, np.array([[d, 0]], np.float32), np.array([[0, d]], np.float32),
                         filter="summed_area")  # fmt: skip
    np.testing.assert_allclose(out[0], data[4:12, 4:12].mean(axis=(0, 1)), atol=1e-6)


@settings(max_examples=80, deadline=None)
@given(
    x0=st.integers(-20, 20),
    width=st.integers(1, 12),
    y0=st.integers(-20, 20),
    height=st.integers(1, 10),
    ws=st.sampled_from(MODES),
    wt=st.sampled_from(MODES),
)
def test_summed_area_box_mean_equals_brute_force_for_any_wrap(x0, width, y0, height, ws, wt):
    tex, data = random_texture(5, 6, seed=40)  # H = 5, W = 6
    cu, cv = (x0 + width / 2) / 6, (y0 + height / 2) / 5
    dx = np.array([[width / 6, 0.0]], np.float32)
    dy = np.array([[0.0, height / 5]], np.float32)
    out = sample_texture(tex, np.array([[cu, cv]], np.float32), dx, dy, filter="summed_area",
                         wrap_s=ws, wrap_t=wt)[0]  # fmt: skip
    texels = [data[gl_wrap(j, 5, wt), gl_wrap(i, 6, ws)]
              for j in range(y0, y0 + height) for i in range(x0, x0 + width)]  # fmt: skip
    np.testing.assert_allclose(out, np.mean(texels, axis=0), atol=1e-5)


def test_lod_bias_shifts_the_level():
    tex, data = random_texture(16, 16, seed=50)
    level1 = data.reshape(8, 2, 8, 2, 4).mean(axis=(1, 3))
    uv = np.random.default_rng(5).uniform(0, 1, (40, 2)).astype(np.float32)
    out = sample_texture(tex, uv, None, None, filter="trilinear", lod_bias=1.0)
    expected = np.array([gl_bilinear(level1, float(u), float(v), "repeat", "repeat")
                         for u, v in uv])  # fmt: skip
    np.testing.assert_allclose(out, expected, atol=1e-5)


def test_anisotropic_with_an_isotropic_footprint_is_trilinear():
    tex, _ = random_texture(32, 32, seed=51)
    rng = np.random.default_rng(6)
    uv = rng.uniform(-1, 2, (300, 2)).astype(np.float32)
    scale = rng.uniform(0.5, 6, (300, 1)).astype(np.float32) / 32
    angle = rng.uniform(0, 2 * np.pi, (300, 1))
    dx = (np.hstack([np.cos(angle), np.sin(angle)]) * scale).astype(np.float32)
    dy = (np.hstack([-np.sin(angle), np.cos(angle)]) * scale).astype(np.float32)
    np.testing.assert_allclose(
        sample_texture(tex, uv, dx, dy, filter="anisotropic"),
        sample_texture(tex, uv, dx, dy, filter="trilinear"),
        atol=1e-5,
    )


def test_sample_ref_reads_the_right_uv_set_with_transform_and_sampler():
    import io

    from PIL import Image

    from renderer.scene.model import TextureImage, TextureRef
    from renderer.textures import TextureCache, sample_ref

    pixels = np.zeros((2, 2, 3), np.uint8)
    pixels[0, 1] = 255  # top-right texel white
    buf = io.BytesIO()
    Image.fromarray(pixels).save(buf, "PNG")
    ref = TextureRef(
        image=TextureImage(buf.getvalue(), "/images/0"),
        sampler=Sampler(
            wrap_s="clamp_to_edge",
            wrap_t="clamp_to_edge",
            mag_filter="NEAREST",
            min_filter="NEAREST",
        ),  # fmt: skip
        texcoord=0,
        transform=TextureTransform(offset=(0.5, 0.0), texcoord=1),
        srgb=True,
    )
    uv0 = np.array([[0.9, 0.9]], np.float32)  # would read the bottom-right (black)
    uv1 = np.array([[0.25, 0.25]], np.float32)  # + offset (0.5, 0) → (0.75, 0.25): white
    out = sample_ref(ref, [uv0, uv1], None, None, texture_filter="trilinear", max_pixels=16,
                     cache=TextureCache())  # fmt: skip
    np.testing.assert_allclose(out, [[1.0, 1.0, 1.0, 1.0]])

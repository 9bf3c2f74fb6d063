"""Environment maps: docs/textures.md's equirectangular map, rotation, blur, cube faces."""

from __future__ import annotations

import math

import numpy as np
import pytest

from renderer.errors import SettingsError
from renderer.shading.environment import (
    EnvironmentMap,
    cube_face_coords,
    decode_environment,
    environment_background,
    environment_from_cube_faces,
    roughness_lod,
    sample_environment,
)
from tests.helpers import png_base64

W, H = 64, 32


def coordinate_image() -> np.ndarray:
    """Pixel (row j, column i) holds (i, j, 0): the image encodes its own coordinates."""
    jj, ii = np.mgrid[0:H, 0:W].astype(np.float32)
    return np.stack([ii, jj, np.zeros_like(ii)], -1)


def api_uv(d: np.ndarray) -> tuple[float, float]:
    """docs/textures.md: u = 0.5 + atan2(x, −z)/2π, v = acos(y)/π (d unit)."""
    x, y, z = d / np.linalg.norm(d)
    return 0.5 + math.atan2(x, -z) / (2 * math.pi), math.acos(y) / math.pi


def random_directions(n: int, seed: int) -> np.ndarray:
    d = np.random.default_rng(seed).normal(size=(n, 3))
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def test_direction_maps_to_the_pixel_api_md_says():
    env = EnvironmentMap.from_array(coordinate_image())
    dirs = random_directions(400, 0)
    got = sample_environment(env, dirs, roughness=0.0)
    checked = 0
    for d, (r, g, _) in zip(dirs, got, strict=True):
        u, v = api_uv(d)
        x, y = u * W - 0.5, v * H - 0.5
        if not (0.5 < x < W - 1.5 and 0.5 < y < H - 1.5):
            continue  # bilinear is linear in the coordinate except at the seam and the poles
        assert r == pytest.approx(x, abs=2e-3)
        assert g == pytest.approx(y, abs=2e-3)
        checked += 1
    assert checked > 300


def test_cardinal_directions():
    env = EnvironmentMap.from_array(coordinate_image())
    # −Z: u = 0.5 (centre column), horizon v = 0.5; +X: u = 0.75; −X: u = 0.25; +Y top row
    dirs = np.array([[0, 0, -1], [1, 0, 0], [-1, 0, 0], [0, 1, 0]], np.float64)
    got = sample_environment(env, dirs)
    np.testing.assert_allclose(got[:3, 0], [0.5 * W - 0.5, 0.75 * W - 0.5, 0.25 * W - 0.5],
                               atol=1e-3)  # fmt: skip
    np.testing.assert_allclose(got[:3, 1], 0.5 * H - 0.5, atol=1e-3)
    assert got[3, 1] == pytest.approx(0.0)  # row 0, clamped at the top edge


def test_rotation_moves_the_image_as_documented():
    base = EnvironmentMap.from_array(coordinate_image())
    turned = EnvironmentMap.from_array(coordinate_image(), rotation_deg=90.0)
    # documented: a lookup along d reads u(d) + θ/360, i.e. the θ = 0 view along R_y(−θ)·d ...
    dirs = random_directions(200, 1)
    t = math.radians(-90.0)
    rot = np.array([[math.cos(t), 0, math.sin(t)], [0, 1, 0], [-math.sin(t), 0, math.cos(t)]])
    np.testing.assert_allclose(sample_environment(turned, dirs),
                               sample_environment(base, dirs @ rot.T), atol=2e-3)  # fmt: skip
    # ... so what −Z saw at θ = 0 (the centre column) is seen along R_y(90°)·(−Z) = −X
    centre = sample_environment(base, np.array([[0.0, 0.0, -1.0]]))
    np.testing.assert_allclose(sample_environment(turned, np.array([[-1.0, 0.0, 0.0]])), centre,
                               atol=1e-3)  # fmt: skip


def test_rougher_surfaces_read_blurrier_levels():
    rng = np.random.default_rng(3)
    noise = rng.random((128, 256, 3)).astype(np.float32)
    env = EnvironmentMap.from_array(noise)
    dirs = random_directions(3000, 4)
    spread = [sample_environment(env, dirs, r).std() for r in (0.0, 0.3, 0.6, 1.0)]
    assert spread[0] > spread[1] > spread[2] > spread[3]
    lods = roughness_lod(env, np.array([0.0, 0.1, 0.5, 1.0]), 4)
    expected = np.log2(np.maximum(256 / math.pi * 0.83 * np.array([0, 0.01, 0.25, 1.0]), 1.0))
    np.testing.assert_allclose(lods, expected, rtol=1e-5)
    # a constant environment stays that constant at every roughness, scaled by intensity
    flat = EnvironmentMap.from_array(np.full((16, 32, 3), 0.25, np.float32))
    out = sample_environment(flat, dirs, rng.random(3000), intensity=2.0)
    np.testing.assert_allclose(out, 0.5, atol=1e-6)


def test_background_is_the_sharp_map():
    env = EnvironmentMap.from_array(coordinate_image())
    dirs = random_directions(50, 5)
    np.testing.assert_array_equal(environment_background(env, dirs), sample_environment(env, dirs))


def test_gl_cube_face_convention():
    dirs = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1],
                     [0.5, 0.5, 1.0], [1.0, 0.25, -0.5]])  # fmt: skip
    face, s, t = cube_face_coords(dirs)
    assert face.tolist() == [0, 1, 2, 3, 4, 5, 4, 0]
    np.testing.assert_allclose(s[:6], 0.5)
    np.testing.assert_allclose(t[:6], 0.5)
    # +Z: sc = +x, tc = −y → (0.75, 0.25): right, upper part of the face image
    assert (s[6], t[6]) == pytest.approx((0.75, 0.25))
    # +X: sc = −z, tc = −y → s = (0.5 + 1)/2, t = (−0.25 + 1)/2
    assert (s[7], t[7]) == pytest.approx((0.75, 0.375))


def test_environment_from_cube_faces_looks_up_each_face():
    colours = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 0], [0, 1, 1], [1, 0, 1]], float)
    faces = np.broadcast_to(colours[:, None, None, :], (6, 8, 8, 3)).astype(np.float32)
    env = environment_from_cube_faces(faces)
    assert (env.width, env.height) == (32, 16)
    dirs = np.array([[1, 0.1, 0.1], [-1, 0.1, 0.1], [0.1, 1, 0.1], [0.1, -1, 0.1],
                     [0.1, 0.1, 1], [0.1, 0.1, -1]], float)  # fmt: skip
    np.testing.assert_allclose(sample_environment(env, dirs), colours, atol=1e-5)


def test_decode_environment_from_base64_png_is_srgb_decoded():
    img = np.full((8, 16, 3), 188, np.uint8)
    env = decode_environment(png_base64(img), rotation_deg=30.0, max_pixels=1000, cache=None)
    assert env.rotation_deg == 30.0
    linear = ((188 / 255 + 0.055) / 1.055) ** 2.4
    np.testing.assert_allclose(sample_environment(env, random_directions(10, 6)), linear,
                               rtol=1e-5)  # fmt: skip
    with pytest.raises(SettingsError) as err:
        decode_environment("not base64!!", max_pixels=1000, cache=None)
    assert err.value.errors[0]["loc"] == ["settings", "environment", "image"]


def test_environment_from_settings_model():
    from renderer.settings import EnvironmentSettings
    from renderer.shading.environment import environment_from_settings

    img = np.zeros((4, 8, 3), np.uint8)
    img[:, 6:] = 255  # the right quarter: u ∈ [0.75, 1) → directions around +X … +Z
    settings = EnvironmentSettings(image=png_base64(img), intensity=2.0, rotation_deg=90.0)
    env = environment_from_settings(settings, max_pixels=100, cache=None)
    assert env.rotation_deg == 90.0
    # rotation 90 reads u(d) + 0.25. Just left of −Z: u = 0.5⁻ → 0.75⁻, texel coordinate
    # 5.5⁻: half black column 5, half white column 6 → 0.5, × intensity 2.
    # +Z: u = 1.0 → 1.25 → 0.25, coordinate 1.5: black columns 1 and 2.
    got = sample_environment(env, np.array([[-0.0001, 0.0, -1.0], [0.0, 0.0, 1.0]]), 0.0, 2.0)
    np.testing.assert_allclose(got[0], 1.0, atol=0.01)
    np.testing.assert_allclose(got[1], 0.0, atol=1e-6)

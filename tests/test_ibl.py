"""Image-based lighting tables and lookups (renderer/shading/ibl.py, ibl_kernels.py) against
integrals computed here independently: midpoint quadrature over the sphere or hemisphere."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydantic import ValidationError

from renderer.settings import EnvironmentSettings, RenderSettings
from renderer.shading import ibl
from renderer.shading import ibl_kernels as ik
from renderer.shading.environment import (
    NEUTRAL_SOFTBOXES,
    EnvironmentMap,
    built_in_environment,
    decode_environment,
    environment_from_settings,
    equirect_to_direction,
    neutral_environment_image,
    sample_environment,
)
from tests.helpers import png_base64


def random_directions(n: int, seed: int) -> np.ndarray:
    d = np.random.default_rng(seed).normal(size=(n, 3))
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def sphere_grid(h: int) -> tuple[np.ndarray, np.ndarray]:
    """Midpoint directions (N, 3) of an h × 2h equirectangular grid and their solid angles."""
    w = 2 * h
    jj, ii = np.mgrid[0:h, 0:w]
    uv = np.stack([(ii.ravel() + 0.5) / w, (jj.ravel() + 0.5) / h], axis=1)
    theta = (jj.ravel() + 0.5) / h * math.pi
    omega = (2 * math.pi / w) * (math.pi / h) * np.sin(theta)
    return equirect_to_direction(uv), omega


def diffuse_at(tables: ibl.IBLTables, normals: np.ndarray, rotation_deg: float = 0.0):
    t = math.radians(rotation_deg)
    c, s = np.float32(math.cos(t)), np.float32(math.sin(t))
    f = np.float32
    return np.array([ik.ibl_diffuse(tables.sh, c, s, f(x), f(y), f(z)) for x, y, z in normals])


def polynomial_radiance(d: np.ndarray) -> np.ndarray:
    """A radiance of bands 0-2 only (SH9 holds it exactly), (N, 3), all positive."""
    x, y, z = d[:, 0], d[:, 1], d[:, 2]
    r = 1.0 + 0.5 * x + 0.3 * y * z + 0.2 * (3 * y * y - 1)
    g = 0.8 + 0.4 * y - 0.2 * x * z
    b = 0.6 + 0.3 * z + 0.25 * (x * x - y * y)
    return np.stack([r, g, b], axis=1)


def irradiance_by_quadrature(radiance, normals: np.ndarray, h: int = 256) -> np.ndarray:
    """E(N)/π = (1/π) ∫ L(ω) max(N·ω, 0) dω, midpoint rule."""
    dirs, omega = sphere_grid(h)
    lum = radiance(dirs)
    cos = np.maximum(normals @ dirs.T, 0.0) * omega  # (M, N)
    return cos @ lum / math.pi


def test_sh_of_a_constant_map_is_that_constant():
    env = EnvironmentMap.from_array(np.full((32, 64, 3), [0.7, 0.25, 1.5], np.float32))
    got = diffuse_at(ibl.ibl_tables(env), random_directions(40, 0))
    # exact but for the projection's midpoint rule over 32 rows (its band-2 leak: 5e-4)
    np.testing.assert_allclose(got, np.broadcast_to([0.7, 0.25, 1.5], got.shape), rtol=1e-3)


def test_irradiance_of_a_polynomial_map_matches_the_integral():
    h = 64
    dirs, _ = sphere_grid(h)
    img = polynomial_radiance(dirs).reshape(h, 2 * h, 3).astype(np.float32)
    normals = random_directions(30, 1)
    expected = irradiance_by_quadrature(polynomial_radiance, normals)
    env = EnvironmentMap.from_array(img)
    # the map is sampled at texel centres: its own midpoint sums differ from the smooth
    # function's integral by O(1/h²); 0.5 % covers that
    np.testing.assert_allclose(diffuse_at(ibl.ibl_tables(env), normals), expected, rtol=5e-3)


def test_irradiance_follows_the_rotation():
    h = 32
    dirs, _ = sphere_grid(h)
    img = polynomial_radiance(dirs).reshape(h, 2 * h, 3).astype(np.float32)
    turned = EnvironmentMap.from_array(img, rotation_deg=90.0)
    normals = random_directions(20, 2)
    # a lookup along d at θ reads the map's R_y(−θ)·d: for θ = 90°, (x, y, z) → (−z, y, x)
    in_map = np.stack([-normals[:, 2], normals[:, 1], normals[:, 0]], axis=1)
    expected = irradiance_by_quadrature(polynomial_radiance, in_map)
    got = diffuse_at(ibl.ibl_tables(turned), normals, rotation_deg=90.0)
    np.testing.assert_allclose(got, expected, rtol=1e-2)


def test_irradiance_of_a_bright_cap():
    """Not band-limited: a cap of radiance 1 within 60° of +Y. E/π at N = +Y is
    ∫_0^60° cos θ sin θ dθ · 2 = sin²60° = 0.75; at N = −Y 0. SH9 rings a little: the
    documented error of 9 coefficients on such a map is a few hundredths."""
    h = 128
    dirs, _ = sphere_grid(h)
    img = np.repeat((dirs[:, 1] > 0.5).astype(np.float32)[:, None], 3, 1).reshape(h, 2 * h, 3)
    got = diffuse_at(ibl.ibl_tables(EnvironmentMap.from_array(img)), np.array([[0, 1.0, 0]]))
    assert got[0, 0] == pytest.approx(0.75, abs=0.03)
    side = diffuse_at(ibl.ibl_tables(EnvironmentMap.from_array(img)), np.array([[1.0, 0, 0]]))
    expected_side = irradiance_by_quadrature(
        lambda d: np.repeat((d[:, 1] > 0.5).astype(float)[:, None], 3, 1), np.array([[1.0, 0, 0]])
    )
    assert side[0, 0] == pytest.approx(expected_side[0, 0], abs=0.03)


def test_prefiltered_levels_keep_a_constant_and_the_mirror_is_the_map():
    env = EnvironmentMap.from_array(np.full((32, 64, 3), 0.4, np.float32))
    tables = ibl.ibl_tables(env)
    assert tables.prefiltered.count == ik.LEVELS - 1
    assert [int(w) for w in tables.prefiltered.widths] == [32] * 5
    assert ibl.prefiltered_sizes(2048, 1024) == [(256, 128), (128, 64), (64, 32), (32, 16)] + [
        (32, 16)
    ]
    np.testing.assert_allclose(tables.prefiltered.texels[:, :3], 0.4, rtol=1e-5)
    # roughness 0: level 0 of the map itself, as sample_environment's mirror lookup
    rng = np.random.default_rng(3)
    noise = EnvironmentMap.from_array(rng.random((32, 64, 3)).astype(np.float32), 30.0)
    t = ibl.ibl_tables(noise)
    pyr, pre = noise.texture.pyramid, t.prefiltered
    dirs = random_directions(50, 4).astype(np.float32)
    expected = sample_environment(noise, dirs, 0.0)
    for d, want in zip(dirs, expected, strict=True):
        got = ik.prefiltered_radiance(
            pyr.texels, pyr.offsets, pyr.widths, pyr.heights,
            pre.texels, pre.offsets, pre.widths, pre.heights,
            np.float32(30.0 / 360.0), d[0], d[1], d[2], np.float32(0.0),
        )  # fmt: skip
        np.testing.assert_allclose(got, want, atol=1e-5)


def ggx_lobe_integral(radiance, n: np.ndarray, roughness: float, h: int = 256) -> float:
    """Karis's prefiltered value about N (N = V = R): ∫ L D(H) (N·L) dω / ∫ D(H) (N·L) dω."""
    dirs, omega = sphere_grid(h)
    n_dot_l = dirs @ n
    half = dirs + n
    half /= np.linalg.norm(half, axis=1, keepdims=True)
    n_dot_h = half @ n
    a2 = roughness**4
    d = a2 / (math.pi * (n_dot_h**2 * (a2 - 1) + 1) ** 2)
    w = np.where(n_dot_l > 0, d * n_dot_l * omega, 0.0)
    return float((radiance(dirs)[:, 0] * w).sum() / w.sum())


def test_a_prefiltered_level_is_the_ggx_convolution():
    """A smooth map (the polynomial) at roughness 0.6 and 1.0 against direct quadrature."""
    h = 128
    dirs, _ = sphere_grid(h)
    img = polynomial_radiance(dirs).reshape(h, 2 * h, 3).astype(np.float32)
    env = EnvironmentMap.from_array(img)
    tables = ibl.ibl_tables(env)
    pyr, pre = env.texture.pyramid, tables.prefiltered
    for roughness in (0.6, 1.0):
        for n in random_directions(6, 5):
            d = n.astype(np.float32)
            got = ik.prefiltered_radiance(
                pyr.texels, pyr.offsets, pyr.widths, pyr.heights,
                pre.texels, pre.offsets, pre.widths, pre.heights,
                np.float32(0.0), d[0], d[1], d[2], np.float32(roughness),
            )  # fmt: skip
            want = ggx_lobe_integral(polynomial_radiance, n, roughness)
            assert got[0] == pytest.approx(want, rel=0.03), (roughness, n)


def specular_albedo(mu: float, roughness: float, f0: float, n_theta: int = 600) -> float:
    """∫ F D Vis (N·L) dω over the hemisphere of L (midpoint rule in θ, φ), Schlick F with
    F90 = 1, glTF Appendix B's D and height-correlated Vis: the white-furnace value."""
    a2 = roughness**4
    theta = (np.arange(n_theta) + 0.5) / n_theta * (math.pi / 2)
    n_phi = 2 * n_theta
    phi = (np.arange(n_phi) + 0.5) / n_phi * 2 * math.pi
    tt, pp = np.meshgrid(theta, phi, indexing="ij")
    lx, ly, lz = np.sin(tt) * np.cos(pp), np.sin(tt) * np.sin(pp), np.cos(tt)
    v = np.array([math.sqrt(1 - mu * mu), 0.0, mu])
    hx, hy, hz = lx + v[0], ly + v[1], lz + v[2]
    norm = np.sqrt(hx * hx + hy * hy + hz * hz)
    n_dot_h = hz / norm
    v_dot_h = (hx * v[0] + hz * v[2]) / norm
    d = a2 / (math.pi * (n_dot_h**2 * (a2 - 1) + 1) ** 2)
    vis = 0.5 / (lz * np.sqrt(mu * mu * (1 - a2) + a2) + mu * np.sqrt(lz * lz * (1 - a2) + a2))
    f = f0 + (1 - f0) * (1 - v_dot_h) ** 5
    d_omega = (math.pi / 2 / n_theta) * (2 * math.pi / n_phi) * np.sin(tt)
    return float((f * d * vis * lz * d_omega).sum())


@pytest.mark.parametrize("roughness", [0.3, 0.5, 0.75, 1.0])
@pytest.mark.parametrize("mu", [0.2, 0.5, 0.9])
def test_split_sum_table_is_the_specular_albedo(roughness: float, mu: float):
    lut = ibl.split_sum_table()
    a, b = ik.split_sum(lut, np.float32(mu), np.float32(roughness))
    for f0 in (1.0, 0.04):
        # 1.5 %: the table's 1024 samples per cell and its bilinear interpolation
        assert f0 * a + b == pytest.approx(specular_albedo(mu, roughness, f0), rel=0.015)


def test_split_sum_of_a_mirror_is_one():
    a, b = ik.split_sum(ibl.split_sum_table(), np.float32(0.7), np.float32(0.0))
    assert a + b == pytest.approx(1.0, abs=1e-3)


def test_neutral_environment_is_the_documented_studio():
    img = neutral_environment_image(256)
    assert img.shape == (128, 256, 3)
    np.testing.assert_array_equal(img, neutral_environment_image(256))  # deterministic
    np.testing.assert_array_equal(img[..., 0], img[..., 1])  # grey
    np.testing.assert_array_equal(img[..., 0], img[..., 2])

    def at(d: np.ndarray) -> float:
        return float(sample_environment(EnvironmentMap.from_array(img), d[None])[0, 0])

    assert at(np.array([0.0, 1.0, 0.0])) == pytest.approx(3.30, abs=0.02)  # top light + walls
    assert at(np.array([0.0, -1.0, 0.0])) == pytest.approx(0.08, abs=0.01)  # floor
    az, el, *_, value = NEUTRAL_SOFTBOXES[0]
    a, e = math.radians(az), math.radians(el)
    key = np.array([math.cos(e) * math.sin(a), math.sin(e), math.cos(e) * math.cos(a)])
    walls = 0.45 - 0.15 * math.sin(e)
    assert at(key) == pytest.approx(value + walls, abs=0.05)


def test_tables_are_built_once_per_environment_image():
    img = np.random.default_rng(7).integers(0, 255, (16, 32, 3), dtype=np.uint8)
    from renderer.textures.texture import TextureCache

    cache = TextureCache()
    first = decode_environment(png_base64(img), max_pixels=10_000, cache=cache)
    tables = ibl.ibl_tables(first)
    again = decode_environment(png_base64(img), rotation_deg=45.0, max_pixels=10_000, cache=cache)
    assert ibl.ibl_tables(again) is tables
    assert again.texture.builds["ibl"] == 1
    assert cache.info()["bytes"] >= tables.nbytes  # the cache's bound counts them
    assert ibl.ibl_tables(built_in_environment("neutral")) is ibl.ibl_tables(
        built_in_environment("neutral")
    )


def test_environment_settings_shapes():
    assert RenderSettings(environment="neutral").environment == EnvironmentSettings(name="neutral")
    assert RenderSettings(environment="none").environment == "none"
    assert RenderSettings().environment is None
    s = RenderSettings(environment={"name": "neutral", "intensity": 2, "rotation_deg": 90})
    env = environment_from_settings(s.environment, max_pixels=1)
    assert env is not None and (env.intensity, env.rotation_deg) == (2.0, 90.0)
    assert env.texture is built_in_environment("neutral").texture
    assert environment_from_settings("none", max_pixels=1) is None
    # unset with a background "environment": the neutral default is behind
    assert RenderSettings(background="environment").environment is None
    for bad in (
        {"environment": "studio"},
        {"environment": {"name": "neutral", "image": "AAAA"}},
        {"environment": {"intensity": 2}},
        {"environment": {"name": "none"}},
        {"environment": "none", "background": "environment"},
    ):
        with pytest.raises(ValidationError):
            RenderSettings(**bad)

"""The one glTF → Phong mapping (renderer.shading.phong): the per-material terms and the
per-pixel terms the shading stage gathers agree, overrides included."""

from __future__ import annotations

import numpy as np
import pytest
from numba import njit

from renderer.pipeline.geometry import gather_geometry
from renderer.scene.model import Material
from renderer.shading import phong
from renderer.shading.lighting_kernels import light_block
from renderer.shading.materials import MaterialTable
from tests.helpers import mesh_scene

MATERIALS = [
    Material(base_color=np.float32([0.8, 0.2, 0.1, 1.0]), metallic=0.0, roughness=0.5),
    Material(base_color=np.float32([0.3, 0.6, 0.9, 1.0]), metallic=1.0, roughness=0.01),
    Material(
        base_color=np.float32([0.5, 0.5, 0.5, 1.0]),
        metallic=0.3,
        roughness=0.8,
        emissive=np.float32([0.1, 0.0, 0.2]),
    ),  # fmt: skip
    Material(metallic=0.2, roughness=0.4, phong={"kd": np.float32([0.1, 0.2, 0.3])}),
    Material(
        phong={
            "ka": np.float32([0.5, 0.5, 0.5]),
            "ks": np.float32([0.2, 0.2, 0.2]),
            "shininess": 12.0,
            "ke": np.float32([0.0, 0.1, 0.0]),
        }
    ),  # fmt: skip
]


def test_the_mapping_by_hand() -> None:
    base = np.array([0.5, 0.25, 1.0])
    np.testing.assert_allclose(phong.diffuse(base, 0.25), base * 0.75)
    np.testing.assert_allclose(phong.specular(base, 0.25), 0.04 * 0.75 + base * 0.25)
    assert phong.shininess(0.5) == pytest.approx(2 / 0.5**4 - 2)
    assert phong.shininess(0.0) == pytest.approx(2 / 0.05**4 - 2)  # roughness clamped
    assert phong.roughness_for_shininess(phong.shininess(0.5)) == pytest.approx(0.5)


@pytest.mark.parametrize("material", MATERIALS)
def test_material_terms_and_the_per_pixel_table_agree(material: Material) -> None:
    tri = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32)
    table = MaterialTable.from_geometry(
        gather_geometry(mesh_scene(tri, [0, 1, 2], material=material))
    )
    gathered = table.item_terms
    expected = material.phong_terms()
    for name in ("ka", "kd", "ks", "ke"):
        np.testing.assert_allclose(getattr(gathered, name)[:, 0], expected[name], rtol=1e-6)
    assert gathered.shininess[0] == pytest.approx(expected["shininess"], rel=1e-5)
    if "kd" in material.phong and "ka" not in material.phong:
        np.testing.assert_array_equal(expected["ka"], expected["kd"])


def test_every_shading_setting_has_one_mode() -> None:
    from typing import get_args

    from renderer.settings import Shading
    from renderer.shading.modes import SHADING_MODES

    assert sorted(SHADING_MODES) == sorted(get_args(Shading))
    assert all(mode.name == name for name, mode in SHADING_MODES.items())


@pytest.mark.parametrize("reflectance", ["phong", "blinn_phong"])
def test_the_specular_lobe_edge_is_the_formula_with_both_kernels(reflectance, monkeypatch):
    """max(V·R, 0)^n at the lobe's edge: a zero base (0^n = 0, but 0^0 = 1), a base whose
    n-th power is subnormal in float32 (the kernel flushes it to 0: below 1.2e-38 of the
    colour), normal values — both kernels against the formula in float64."""
    from renderer.shading.lighting import headlight, light_sums

    n = np.array([0.0, 0.0, 1.0], np.float32)
    # light along −z: L = +z = N, so R = N and V·R = cos θ (Blinn–Phong: N·H = cos θ/2)
    light = headlight(np.array([0.0, 0.0, -1.0]))
    cos = np.array([-0.5, -0.5, 0.06, 0.06, 0.5, 1.0], np.float32)
    exponent = np.array([32.0, 0.0, 32.0, 8.0, 32.0, 32.0], np.float32)
    theta = np.arccos(cos.astype(np.float64))
    views = np.stack([np.sin(theta), np.zeros(6), np.cos(theta)]).astype(np.float32)
    dots = np.cos(theta) if reflectance == "phong" else np.cos(theta / 2)
    expected = np.maximum(dots, 0.0) ** exponent.astype(np.float64)
    expected[expected < np.finfo(np.float32).tiny] = 0.0  # 0.06^32 ≈ 8e-40 → 0
    expected[1] = 1.0 if reflectance == "phong" else expected[1]  # 0^0
    for kernels in ("numpy", "numba"):
        monkeypatch.setenv("RENDER_KERNELS", kernels)
        sums = light_sums(
            np.zeros((3, 6), np.float32),
            np.repeat(n[:, None], 6, axis=1),
            views,
            [light],
            exponent,
            reflectance,
        )
        np.testing.assert_allclose(sums.specular[0], expected, rtol=1e-5, atol=1e-37)
        np.testing.assert_array_equal(sums.diffuse[0], np.ones(6, np.float32))


@njit(cache=False, error_model="numpy")
def _run_light_block(lights, blinn, points, normals, views, exponent, shade, m, f):  # noqa: ANN001
    for p in range(m):
        for c in range(3):
            f[c * m + p] = points[c, p]
            f[(3 + c) * m + p] = normals[c, p]
            f[(6 + c) * m + p] = views[c, p]
        f[9 * m + p] = exponent[p]
        f[10 * m + p] = shade[p]
    f[11 * m :] = 0
    for i in range(lights.shape[0]):
        light_block(
            lights, i, blinn, m, f, 0, m, 2 * m, 3 * m, 4 * m, 5 * m, 6 * m, 7 * m, 8 * m,
            9 * m, 10 * m, 11 * m, 12 * m, 13 * m, 14 * m, 15 * m, 16 * m,
        )  # fmt: skip


def _light_block_sums(lights, blinn, points, normals, views, exponent, shade):  # noqa: ANN001, ANN202
    """lighting_kernels.light_block over m points (the fused kernel's vectorized light pass),
    laid out as the kernel lays its scratch: one flat array, a row per field. Returns the
    diffuse and specular sums, (3, m) each."""
    m = points.shape[1]
    f = np.empty(17 * m, np.float32)
    _run_light_block(lights, blinn, points, normals, views, exponent, shade, m, f)
    return f[11 * m : 14 * m].reshape(3, m), f[14 * m :].reshape(3, m)


@pytest.mark.parametrize("blinn", [False, True])
def test_the_vectorized_light_pass_keeps_the_lobes_special_cases(blinn: bool) -> None:
    """light_block (exp2(n log2 x) in place of powf) at the lobe's edges, against the formula
    in float64 and C's pow: 0^n = 0 (n > 0), x^0 = 1, x^NaN = NaN, 0^−1 = inf, x^−1 = 1/x,
    a subnormal lobe flushed to 0, and 0 where N·L ≤ 0 whatever the exponent."""
    from renderer.shading.lighting import headlight, pack_lights

    # light along −z: L = +z; N = +z (N·L = 1) but for the last two points (N·L = −1)
    lights = pack_lights([headlight(np.array([0.0, 0.0, -1.0]))])
    cos = np.array([-0.5, -0.5, 0.06, 0.5, 1.0, 0.5, 0.5, -0.5, 0.5, 0.5, 0.5], np.float32)
    exponent = np.array(
        [32.0, 0.0, 32.0, 32.0, 32.0, np.nan, -1.0, -1.0, 0.0, 8.0, np.nan], np.float32
    )
    m = cos.shape[0]
    theta = np.arccos(cos.astype(np.float64))
    views = np.stack([np.sin(theta), np.zeros(m), np.cos(theta)]).astype(np.float32)
    normals = np.repeat(np.float32([[0.0], [0.0], [1.0]]), m, axis=1)
    normals[2, -2:] = -1.0
    dots = np.cos(theta) if not blinn else np.cos(theta / 2)
    with np.errstate(divide="ignore"):
        expected = np.maximum(dots, 0.0) ** exponent.astype(np.float64)
    expected[expected < np.finfo(np.float32).tiny] = 0.0  # 0.06^32 ≈ 8e-40 → 0
    expected[-2:] = 0.0  # N·L = −1: no lobe
    shade = np.ones(m, np.float32)
    dif, spe = _light_block_sums(lights, blinn, np.zeros((3, m), np.float32), normals, views,
                                 exponent, shade)  # fmt: skip
    for c in range(3):
        np.testing.assert_allclose(spe[c], expected, rtol=1e-5, atol=0)  # float32 V, L: × n
        np.testing.assert_array_equal(dif[c], np.r_[np.ones(m - 2), 0.0, 0.0])
    if not blinn:
        assert spe[0, 1] == 1.0 and spe[0, 7] == np.inf  # 0^0 and 0^−1 (V·R = −0.5 → 0)


def test_the_vectorized_light_pass_is_the_formula_for_point_and_spot_lights() -> None:
    """A point light of range 4 at (0, 0, 2) over the origin (N = V = +z): L = +z, 1 / d² = 1/4,
    the window (1 − (2/4)⁴)² = 0.9375²; V·R = 1, so diffuse = specular = 0.25 × 0.9375² times
    the radiance and the shadow factor. A spot light (cone 0.2 / 0.6 rad) along −z from the
    same place: the cone factor 1 on its axis; at x = 2 tan 0.4 (the cone's middle) cd =
    cos 0.4, ((cd − cos 0.6) / (cos 0.2 − cos 0.6))² of the falloff."""
    from renderer.scene.model import Light, WorldLight
    from renderer.shading.lighting import pack_lights

    down = np.array([0.0, 0.0, -1.0])
    top = np.array([0.0, 0.0, 2.0])
    point = Light(type="point", color=np.float32([1.0, 0.5, 0.25]), intensity=2.0, range=4.0)
    spot = Light(type="spot", intensity=1.0, inner_cone=0.2, outer_cone=0.6)
    x = 2 * np.tan(0.4)
    points = np.float32([[0.0, x], [0.0, 0.0], [0.0, 0.0]])
    normals = np.float32([[0.0, 0.0], [0.0, 0.0], [1.0, 1.0]])
    views = normals.copy()
    shade = np.float32([1.0, 0.5])
    exponent = np.float32([8.0, 8.0])
    dif, spe = _light_block_sums(pack_lights([WorldLight(point, top, down)]), False, points[:, :1],
                                 normals[:, :1], views[:, :1], exponent[:1], shade[:1])  # fmt: skip
    w = 0.25 * 0.9375**2
    np.testing.assert_allclose(dif[:, 0], w * np.array([2.0, 1.0, 0.5]), rtol=1e-6)
    np.testing.assert_allclose(spe[:, 0], w * np.array([2.0, 1.0, 0.5]), rtol=1e-6)
    dif, spe = _light_block_sums(pack_lights([WorldLight(spot, top, down)]), False, points,
                                 normals, views, exponent, shade)  # fmt: skip
    d2 = 4.0 + x * x
    cd = np.cos(0.4)
    cone = ((cd - np.cos(0.6)) / (np.cos(0.2) - np.cos(0.6))) ** 2
    n_dot_l = 2.0 / np.sqrt(d2)  # N = +z, L = (−x, 0, 2) / d
    r_z = 2 * n_dot_l * 1.0 - 2.0 / np.sqrt(d2)  # V·R = R_z, R = 2 (N·L) N − L, V = +z
    np.testing.assert_allclose(dif[0], [0.25, 0.5 * n_dot_l * cone / d2], rtol=1e-5)
    np.testing.assert_allclose(spe[0], [0.25, 0.5 * r_z**8 * cone / d2], rtol=1e-5)

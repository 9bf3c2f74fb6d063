"""The one glTF → Phong mapping (renderer.shading.phong): the per-material terms and the
per-pixel terms the shading stage gathers agree, overrides included."""

from __future__ import annotations

import numpy as np
import pytest

from renderer.pipeline.geometry import gather_geometry
from renderer.scene.model import Material
from renderer.shading import phong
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

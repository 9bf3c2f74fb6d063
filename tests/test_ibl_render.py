"""Image-based lighting in renders: the white furnace (a sphere in a uniform white environment
reflects what the BRDF's directional albedo, integrated here by quadrature, says), the mirror
sphere (matches today's Phong reflection of the map), the neutral default and "none"."""

from __future__ import annotations

import math

import numpy as np
import pytest

from renderer.pipeline.render import render
from renderer.scene.native import load_native
from renderer.settings import RenderSettings
from tests.helpers import png_base64
from tests.test_ibl import specular_albedo

S = 48
ORTHO = {"eye": [0, 0, 4], "target": [0, 0, 0], "projection": "orthographic", "ymag": 1.05}
WHITE = png_base64(np.full((8, 16, 3), 255, np.uint8))  # sRGB 255: radiance 1.0


def sphere(material: dict) -> dict:
    return {
        "meshes": [{"type": "sphere", "segments": 96, "rings": 48, "material": 0}],
        "materials": [material],
        "camera": ORTHO,
    }


def furnace(material: dict, **settings) -> tuple[np.ndarray, np.ndarray]:  # noqa: ANN003
    """(K, 3) colours and (K,) N·V of the sphere's pixels with N·V > 0.15 (V = +Z)."""
    base = {"width": S, "height": S, "reflectance": "pbr", "headlight": False,
            "environment": {"image": WHITE}, "tone_mapping": "none"}  # fmt: skip
    result = render(load_native(sphere(material)), RenderSettings(**{**base, **settings}))
    mu = result.normals[..., 2]
    inside = (result.color[..., 3] == 1) & (mu > 0.15)
    assert inside.sum() > 0.5 * math.pi / 4 * S * S
    return result.color[inside][:, :3].astype(np.float64), mu[inside].astype(np.float64)


def albedo_curve(roughness: float, f0: float):  # noqa: ANN201
    """E(μ) by quadrature at 24 μ, interpolated (E is smooth in μ)."""
    mus = np.linspace(0.1, 1.0, 24)
    values = [specular_albedo(m, roughness, f0, n_theta=500) for m in mus]
    return lambda mu: np.interp(mu, mus, values)


@pytest.mark.parametrize("roughness", [0.25, 0.5, 1.0])
def test_white_furnace_metal(roughness: float):
    """F0 = 1: the pixel is ∫ D Vis N·L dω, 1 minus the single-scattering BRDF's loss (0.6 at
    roughness 1 and N·V = 0.5). Tolerance 2 %: the split-sum table's sampling and bilinear
    interpolation (the prefiltered constant is exact)."""
    rgb, mu = furnace({"color": [1, 1, 1, 1], "metallic": 1.0, "roughness": roughness})
    want = albedo_curve(roughness, 1.0)(mu)
    np.testing.assert_allclose(rgb, np.repeat(want[:, None], 3, 1), rtol=0.02)
    if roughness == 1.0:
        assert want.min() < 0.7  # the loss is really there, and reproduced


@pytest.mark.parametrize("roughness", [0.3, 0.8])
def test_white_furnace_dielectric(roughness: float):
    """F0 = 0.04, base 0.5: E_s + (1 − E_s) × 0.5 × E/π with E/π = 1 (SH of the constant);
    a white base (1.0) reflects everything: 1."""
    rgb, mu = furnace({"color": [0.5, 0.5, 0.5, 1], "metallic": 0.0, "roughness": roughness})
    e_s = albedo_curve(roughness, 0.04)(mu)
    want = e_s + (1 - e_s) * 0.5
    np.testing.assert_allclose(rgb, np.repeat(want[:, None], 3, 1), rtol=0.02)
    white, _ = furnace({"color": [1, 1, 1, 1], "metallic": 0.0, "roughness": roughness})
    np.testing.assert_allclose(white, 1.0, rtol=0.01)


def test_occlusion_free_intensity_scales_the_light():
    rgb, mu = furnace({"color": [1, 1, 1, 1], "metallic": 1.0, "roughness": 0.5})
    rgb2, _ = furnace(
        {"color": [1, 1, 1, 1], "metallic": 1.0, "roughness": 0.5},
        environment={"image": WHITE, "intensity": 2.5},
    )
    np.testing.assert_allclose(rgb2, 2.5 * rgb, rtol=1e-5)


def coordinate_map() -> str:
    """A map whose pixels tell where they are: R by column, G by row (sRGB bytes)."""
    jj, ii = np.mgrid[0:32, 0:64]
    img = np.stack([ii * 4, jj * 8, np.full_like(ii, 128)], -1).astype(np.uint8)
    return png_base64(img)


def test_mirror_sphere_matches_the_phong_reflection():
    """Roughness 0, metal, white: the PBR path reads the map along R unfiltered, times
    F0 A + F90 B = 1, as the Phong path reflects it (K_S = 1, the sharp level)."""
    env = {"image": coordinate_map(), "rotation_deg": 30.0}
    material = {"color": [1, 1, 1, 1], "metallic": 1.0, "roughness": 0.0}
    common = {"width": S, "height": S, "headlight": False, "environment": env,
              "tone_mapping": "none", "ambient": [0, 0, 0]}  # fmt: skip
    scene = load_native(sphere(material))
    pbr = render(scene, RenderSettings(reflectance="pbr", **common))
    phong = render(scene, RenderSettings(reflectance="phong", **common))
    inside = (pbr.color[..., 3] == 1) & (pbr.normals[..., 2] > 0.2)
    np.testing.assert_allclose(pbr.color[inside], phong.color[inside], atol=2e-3)
    assert pbr.color[inside][:, 0].std() > 0.1  # the map's detail is there


def test_neutral_is_the_default_for_pbr_and_none_turns_it_off():
    material = {"color": [0.8, 0.8, 0.8, 1], "metallic": 0.0, "roughness": 0.6}
    scene = load_native(sphere(material))
    common = {"width": 16, "height": 16, "headlight": False, "tone_mapping": "none",
              "reflectance": "pbr", "ambient": [0.1, 0.1, 0.1]}  # fmt: skip
    default = render(scene, RenderSettings(**common)).color[8, 8, :3]
    named = render(scene, RenderSettings(environment="neutral", **common)).color[8, 8, :3]
    off = render(scene, RenderSettings(environment="none", **common)).color[8, 8, :3]
    np.testing.assert_array_equal(default, named)
    np.testing.assert_allclose(off, 0.8 * 0.1, rtol=1e-6)  # the ambient I_AL instead
    assert default[0] > 0.5  # the studio's light: E/π ≈ 1 facing the camera (+Z)


def test_phong_materials_do_not_reflect_the_default_environment():
    material = {"color": [0.8, 0.8, 0.8, 1], "metallic": 1.0, "roughness": 0.2}
    scene = load_native(sphere(material))
    common = {"width": 16, "height": 16, "headlight": False, "reflectance": "phong"}
    unset = render(scene, RenderSettings(**common)).color
    off = render(scene, RenderSettings(environment="none", **common)).color
    np.testing.assert_array_equal(unset, off)
    named = render(scene, RenderSettings(environment="neutral", **common)).color
    assert unset[..., 0].max() == 0.0  # a metal: no K_D, no light
    assert named[..., 0].mean() > 0.05  # a named one is reflected, as an image is


def test_background_environment_with_a_named_or_default_environment():
    behind = {"type": "plane", "size": 0.1, "translation": [0, 0, 5]}  # out of view
    empty = load_native({"meshes": [behind], "camera": {"eye": [0, 0, 0], "target": [0, 0, -1]}})
    common = {"width": 8, "height": 8, "background": "environment", "tone_mapping": "none"}
    named = render(empty, RenderSettings(environment="neutral", **common)).color
    default = render(empty, RenderSettings(**common)).color
    np.testing.assert_array_equal(named, default)
    # row 2 looks down −Z, 8.8° above the horizon (below the rim light, above the floor's
    # blend): the neutral walls, 0.45 − 0.15 sin(elevation); row 0 sees the rim light
    elevation = math.atan(1.5 / 4 * math.tan(math.radians(22.5)))
    assert named[2, 3:5, 0] == pytest.approx(0.45 - 0.15 * math.sin(elevation), abs=0.01)
    assert named[2, 4, 3] == 1.0
    assert named[0, 4, 0] > 1.0


def test_every_lit_mode_and_both_kernel_sets_light_a_plane_alike():
    """A plane facing the orthographic camera (N = V everywhere) in the white furnace: one
    value, ∫ D Vis N·L dω at N·V = 1, from the fused kernel, the stage path (numpy kernels),
    Gouraud (per vertex) and flat (per face)."""
    doc = {
        "meshes": [{"type": "plane", "size": 2, "rotation": [0.7071068, 0, 0, 0.7071068],
                    "material": 0}],
        "materials": [{"color": [0.9, 0.6, 0.3, 1], "metallic": 1.0, "roughness": 0.5}],
        "camera": {"eye": [0, 0, 3], "target": [0, 0, 0], "projection": "orthographic",
                   "ymag": 0.5},
    }  # fmt: skip
    scene = load_native(doc)
    want = np.array([0.9, 0.6, 0.3]) * specular_albedo(1.0, 0.5, 1.0)  # F0 = base: F ≈ F0
    common = {"width": 8, "height": 8, "reflectance": "pbr", "headlight": False,
              "environment": {"image": WHITE}, "tone_mapping": "none"}  # fmt: skip
    fused = render(scene, RenderSettings(**common)).color[..., :3].reshape(-1, 3)
    # at N·V = 1, F = F0 + (1 − F0)(1 − V·H)⁵ ≈ F0 over the lobe: within 2 % of F0 × E
    np.testing.assert_allclose(fused, np.broadcast_to(want, fused.shape), rtol=0.02)
    for shading, kernels in (("phong", "numpy"), ("gouraud", "numba"), ("flat", "numba")):
        got = render(scene, RenderSettings(shading=shading, **common), kernels=kernels)
        rgb = got.color[..., :3].reshape(-1, 3)
        np.testing.assert_allclose(rgb, fused, rtol=1e-5, err_msg=f"{shading} {kernels}")

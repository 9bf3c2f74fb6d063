"""KHR_materials_clearcoat and KHR_materials_sheen (docs/gltf.md) over the PBR BRDF: a flat
plane facing an orthographic camera under one directional light, every pixel the lobe formulas
evaluated by hand in numpy (glTF Appendix B for the base and the coat, Charlie with
Ashikhmin's visibility for the sheen)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from renderer.errors import SceneError
from renderer.pipeline.render import render
from renderer.scene.gltf import load_gltf
from renderer.settings import RenderSettings
from renderer.shading.layers import sheen_albedo_table
from tests.test_gltf_builder import QUAD_INDICES, QUAD_POSITIONS, QUAD_UVS, GltfBuilder, png_bytes

SIZE = 32
CAMERA = {"eye": [0, 0, 5], "target": [0, 0, 0], "projection": "orthographic", "ymag": 0.5}
BASE = np.array([0.5, 0.4, 0.3])
ROUGHNESS = 0.5
EMISSIVE = np.array([0.1, 0.0, 0.05])
LIGHT_ANGLE = math.radians(60.0)  # the light's direction from the normal, in the y-z plane
N = np.array([0.0, 0.0, 1.0])
V = np.array([0.0, 0.0, 1.0])
L = np.array([0.0, math.sin(LIGHT_ANGLE), math.cos(LIGHT_ANGLE)])
H = (V + L) / np.linalg.norm(V + L)


def plane(extensions: dict, textures: list[bytes] = ()) -> GltfBuilder:
    """A 2 × 2 m quad at z = 0 (filling the frame) under a white directional light of
    intensity 1 coming from L."""
    b = GltfBuilder()
    for data in textures:
        b.texture(data, sampler={"magFilter": 9728, "minFilter": 9728})
    b.add(
        "materials",
        {
            "pbrMetallicRoughness": {
                "baseColorFactor": [*BASE.tolist(), 1],
                "metallicFactor": 0.0,
                "roughnessFactor": ROUGHNESS,
            },
            "emissiveFactor": EMISSIVE.tolist(),
            "extensions": extensions,
        },
    )
    b.mesh(QUAD_POSITIONS, QUAD_INDICES, material=0, TEXCOORD_0=QUAD_UVS)
    b.doc["extensions"] = {"KHR_lights_punctual": {"lights": [{"type": "directional"}]}}
    half = -LIGHT_ANGLE / 2  # -Z turned by -60° about x: along (0, -sin 60°, -cos 60°) = -L
    light = b.node(
        rotation=[math.sin(half), 0, 0, math.cos(half)],
        extensions={"KHR_lights_punctual": {"light": 0}},
    )
    b.scene(b.node(mesh=0), light)
    return b


def draw(b: GltfBuilder) -> np.ndarray:
    settings = RenderSettings(
        width=SIZE, height=SIZE, camera=CAMERA, ambient=[0, 0, 0], reflectance="pbr"
    )
    return render(load_gltf(b.glb()), settings).color[..., :3]


def ggx(alpha2: float, n_dot_h: float) -> float:
    return alpha2 / (math.pi * (n_dot_h**2 * (alpha2 - 1) + 1) ** 2)


def smith(alpha2: float, n_dot_l: float, n_dot_v: float) -> float:
    gv = n_dot_l * math.sqrt(n_dot_v**2 * (1 - alpha2) + alpha2)
    gl = n_dot_v * math.sqrt(n_dot_l**2 * (1 - alpha2) + alpha2)
    return 0.5 / (gv + gl)


def base_colour() -> np.ndarray:
    """glTF Appendix B: K_E + ((1 − F) c_diff / π + F D Vis) N·L E, F0 = 0.04, E = 1."""
    n_dot_l, n_dot_h, v_dot_h = N @ L, N @ H, V @ H
    f = 0.04 + 0.96 * (1 - v_dot_h) ** 5
    alpha2 = ROUGHNESS**4
    specular = f * ggx(alpha2, n_dot_h) * smith(alpha2, n_dot_l, N @ V)
    return EMISSIVE + ((1 - f) * BASE / math.pi + specular) * n_dot_l


def sheen_albedo(mu: float, roughness: float) -> float:
    """E_s(μ, r) = ∫ D_s V_s N·L dω_L, integrated afresh on a finer grid than the renderer's."""
    alpha = max(roughness, 0.05) ** 2
    theta = (np.arange(400) + 0.5) * (np.pi / 2 / 400)
    phi = (np.arange(400) + 0.5) * (2 * np.pi / 400)
    t, p = np.meshgrid(theta, phi, indexing="ij")
    light = np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], axis=-1)
    view = np.array([math.sqrt(1 - mu * mu), 0.0, mu])
    half = light + view
    n_dot_h = half[..., 2] / np.linalg.norm(half, axis=-1)
    d = (2 + 1 / alpha) * (1 - n_dot_h**2) ** (0.5 / alpha) / (2 * np.pi)
    vis = 1 / (4 * (light[..., 2] + mu - light[..., 2] * mu))
    d_omega = np.sin(t) * (np.pi / 2 / 400) * (2 * np.pi / 400)
    return float(np.sum(d * vis * light[..., 2] * d_omega))


def sheen_lobe(roughness: float) -> float:
    """Charlie D_s × Ashikhmin V_s × N·L, E = 1."""
    alpha = roughness**2
    d = (2 + 1 / alpha) * (1 - (N @ H) ** 2) ** (0.5 / alpha) / (2 * math.pi)
    n_dot_l, n_dot_v = N @ L, N @ V
    return d / (4 * (n_dot_l + n_dot_v - n_dot_l * n_dot_v)) * n_dot_l


def coat_lobe(roughness: float) -> float:
    alpha2 = roughness**4
    return ggx(alpha2, N @ H) * smith(alpha2, N @ L, N @ V) * (N @ L)


def assert_uniform(color: np.ndarray, expected: np.ndarray, atol: float = 2e-5) -> None:
    np.testing.assert_allclose(color, np.broadcast_to(expected, color.shape), atol=atol)


def test_the_base_is_appendix_b() -> None:
    assert_uniform(draw(plane({})), base_colour())


def test_clearcoat_layers_a_ggx_lobe_and_darkens_the_base() -> None:
    coat = {"clearcoatFactor": 0.8, "clearcoatRoughnessFactor": 0.6}
    color = draw(plane({"KHR_materials_clearcoat": coat}))
    fc = 0.04  # 0.04 + 0.96 (1 − N·V)⁵ at normal view
    expected = (1 - 0.8 * fc) * base_colour() + 0.8 * fc * coat_lobe(0.6)
    assert 0.8 * fc * coat_lobe(0.6) > 100 * 2e-5  # the lobe's share is well over the tolerance
    assert_uniform(color, expected)


def test_sheen_adds_the_charlie_lobe_and_scales_the_base() -> None:
    colour = np.array([0.8, 0.4, 0.2])
    sheen = {"sheenColorFactor": colour.tolist(), "sheenRoughnessFactor": 0.5}
    color = draw(plane({"KHR_materials_sheen": sheen}))
    scaling = 1 - 0.8 * sheen_albedo(1.0, 0.5)
    expected = EMISSIVE + scaling * (base_colour() - EMISSIVE) + colour * sheen_lobe(0.5)
    assert_uniform(color, expected, atol=1e-3)  # the albedo table: 32² samples, bilinear


def test_the_renderers_sheen_albedo_table_is_the_integral() -> None:
    table = sheen_albedo_table()
    size = table.shape[0]
    for mu_i, r_i in [(size - 1, size // 2), (size // 2, size // 4), (3, size - 1)]:
        mu, r = mu_i / (size - 1), r_i / (size - 1)
        assert table[r_i, mu_i] == pytest.approx(sheen_albedo(mu, r), rel=2e-3, abs=2e-4)


def test_clearcoat_over_sheen() -> None:
    colour = np.array([0.6, 0.6, 0.6])
    color = draw(
        plane(
            {
                "KHR_materials_sheen": {
                    "sheenColorFactor": colour.tolist(),
                    "sheenRoughnessFactor": 0.7,
                },
                "KHR_materials_clearcoat": {
                    "clearcoatFactor": 1.0,
                    "clearcoatRoughnessFactor": 0.2,
                },
            }
        )
    )
    scaling = 1 - 0.6 * sheen_albedo(1.0, 0.7)
    sheened = EMISSIVE + scaling * (base_colour() - EMISSIVE) + colour * sheen_lobe(0.7)
    expected = (1 - 0.04) * sheened + 0.04 * coat_lobe(0.2)
    assert_uniform(color, expected, atol=1e-3)


def test_layer_textures_per_pixel() -> None:
    # texture 0: left texel (R, G, B, A) = (255, 128, 0, 255), right (0, 255, 0, 64);
    # clearcoat = 1 × R, its roughness = 0.6 × G; sheen colour = factor × RGB (sRGB), sheen
    # roughness = 1 × A
    texels = np.array([[[255, 128, 0, 255], [0, 255, 0, 64]]], np.uint8)
    b = plane(
        {
            "KHR_materials_clearcoat": {
                "clearcoatFactor": 1.0,
                "clearcoatTexture": {"index": 0},
                "clearcoatRoughnessFactor": 0.6,
                "clearcoatRoughnessTexture": {"index": 0},
            },
        },
        textures=[png_bytes(texels)],
    )
    color = draw(b)
    left = (1 - 0.04) * base_colour() + 0.04 * coat_lobe(0.6 * 128 / 255)
    assert_uniform(color[:, : SIZE // 2 - 2], left)
    assert_uniform(color[:, SIZE // 2 + 2 :], base_colour())  # clearcoat 0: no layer
    sheen = plane(
        {
            "KHR_materials_sheen": {
                "sheenColorFactor": [1, 1, 1],
                "sheenColorTexture": {"index": 0},
                "sheenRoughnessFactor": 1.0,
                "sheenRoughnessTexture": {"index": 0},
            },
        },
        textures=[png_bytes(texels)],
    )
    color = draw(sheen)
    srgb = np.array([1.0, (128 / 255 / 1.055 + 0.055 / 1.055) ** 2.4, 0.0])  # decoded by hand
    r = 64 / 255
    right_colour = np.array([0.0, 1.0, 0.0])
    right = (1 - sheen_albedo(1.0, r)) * (base_colour() - EMISSIVE) + EMISSIVE
    right = right + right_colour * sheen_lobe(r)
    left = (1 - sheen_albedo(1.0, 1.0)) * (base_colour() - EMISSIVE) + EMISSIVE
    left = left + srgb * sheen_lobe(1.0)
    assert_uniform(color[:, : SIZE // 2 - 2], left, atol=2e-3)
    assert_uniform(color[:, SIZE // 2 + 2 :], right, atol=2e-3)


def test_layers_need_the_pbr_brdf() -> None:
    # under Phong the layers are not drawn: the same pixels as without them
    coat = {"KHR_materials_clearcoat": {"clearcoatFactor": 1.0}}
    settings = RenderSettings(width=8, height=8, camera=CAMERA, reflectance="phong")
    with_coat = render(load_gltf(plane(coat).glb()), settings).color
    without = render(load_gltf(plane({}).glb()), settings).color
    np.testing.assert_array_equal(with_coat, without)


def test_parsed_layers() -> None:
    b = plane(
        {
            "KHR_materials_clearcoat": {"clearcoatFactor": 0.5, "clearcoatRoughnessFactor": 0.2},
            "KHR_materials_sheen": {"sheenColorFactor": [0.1, 0.2, 0.3]},
        }
    )
    b.doc["extensionsRequired"] = ["KHR_materials_clearcoat", "KHR_materials_sheen"]
    m = load_gltf(b.glb()).materials[0]
    assert (m.clearcoat.factor, m.clearcoat.roughness) == (0.5, 0.2)
    np.testing.assert_allclose(m.sheen.color, [0.1, 0.2, 0.3], rtol=1e-6)
    assert m.sheen.roughness == 0.0
    off = load_gltf(
        plane(
            {
                "KHR_materials_clearcoat": {"clearcoatFactor": 0.0},
                "KHR_materials_sheen": {"sheenRoughnessFactor": 0.5},
            }
        ).glb()
    ).materials[0]
    assert off.clearcoat is None and off.sheen is None  # factor 0 / black: disabled


@pytest.mark.parametrize(
    ("extensions", "loc"),
    [
        ({"KHR_materials_clearcoat": {"clearcoatFactor": 2}}, "clearcoat/clearcoatFactor"),
        (
            {"KHR_materials_clearcoat": {"clearcoatRoughnessFactor": -1}},
            "clearcoat/clearcoatRoughnessFactor",
        ),
        (
            {"KHR_materials_clearcoat": {"clearcoatNormalTexture": {"index": 3}}},
            "clearcoat/clearcoatNormalTexture/index",
        ),
        ({"KHR_materials_sheen": {"sheenColorFactor": [1, 2]}}, "sheen/sheenColorFactor"),
        ({"KHR_materials_sheen": {"sheenRoughnessFactor": 1.5}}, "sheen/sheenRoughnessFactor"),
    ],
)
def test_bad_values_name_their_gltf_path(extensions, loc) -> None:
    with pytest.raises(SceneError) as err:
        load_gltf(plane(extensions).glb())
    assert err.value.errors[0]["loc"].startswith(f"/materials/0/extensions/KHR_materials_{loc}")


def test_the_clearcoat_normal_map_tilts_the_coat_only() -> None:
    # texel (128, 200, 200): tangent-space n ∝ (2·128/255 − 1, 2·200/255 − 1, 2·200/255 − 1),
    # the generated tangent frame of the quad's uvs is T = +x, B = +y: the coat's normal leans
    # towards the light (+y), the base keeps N
    texels = np.array([[[128, 200, 200, 255]]], np.uint8)
    coat = {
        "clearcoatFactor": 1.0,
        "clearcoatRoughnessFactor": 0.4,
        "clearcoatNormalTexture": {"index": 0},
    }
    color = draw(plane({"KHR_materials_clearcoat": coat}, textures=[png_bytes(texels)]))
    t = np.array([128, 200, 200]) * 2 / 255 - 1
    nc = t / np.linalg.norm(t)  # in (T, B, N) = (x, y, z)
    alpha2 = 0.4**4
    n_dot_l, n_dot_v, n_dot_h = nc @ L, nc @ V, nc @ H
    lobe = ggx(alpha2, n_dot_h) * smith(alpha2, n_dot_l, n_dot_v) * n_dot_l
    fc = 0.04 + 0.96 * (1 - n_dot_v) ** 5
    expected = (1 - fc) * base_colour() + fc * lobe
    untilted = (1 - 0.04) * base_colour() + 0.04 * coat_lobe(0.4)
    assert np.abs(expected - untilted).max() > 20 * 2e-4  # the tilt shows
    assert_uniform(color, expected, atol=2e-4)  # 8-bit texel decoding


def test_the_layer_kernel_has_one_compiled_specialization() -> None:
    """Perspective and orthographic views, shadows or none, textured layers or not: the one
    signature the warm-up compiles (renderer.kernels.compile_kernels)."""
    from renderer.shading import layer_kernels

    texels = np.array([[[255, 128, 0, 255], [0, 255, 0, 64]]], np.uint8)
    both = {
        "KHR_materials_clearcoat": {"clearcoatFactor": 1.0, "clearcoatTexture": {"index": 0}},
        "KHR_materials_sheen": {"sheenColorFactor": [1, 1, 1]},
    }
    scene = load_gltf(plane(both, textures=[png_bytes(texels)]).glb())
    perspective = {"eye": [0, 0, 3], "target": [0, 0, 0]}
    for camera in (CAMERA, perspective):
        for shadows in (False, True):
            settings = RenderSettings(
                width=8, height=8, camera=camera, shadows=shadows, reflectance="pbr"
            )
            render(scene, settings)
    assert len(layer_kernels.layer_kernel.signatures) == 1

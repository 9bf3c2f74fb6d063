"""KHR_materials_transmission and KHR_materials_volume (docs/gltf.md): a transmissive glTF
plane in front of a coloured wall, every pixel computed by hand from the README's Phong
mapping, K_D × (1 − τ) and K_T = τ (1 − metallic) base × attenuationColor^(thickness / distance).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from renderer.errors import SceneError
from renderer.pipeline.render import render
from renderer.scene.gltf import load_gltf
from renderer.settings import RenderSettings
from tests.test_gltf_builder import QUAD_INDICES, QUAD_POSITIONS, QUAD_UVS, GltfBuilder, png_bytes

SIZE = 64
CAMERA = {"eye": [0, 0, 5], "target": [0, 0, 0], "projection": "orthographic", "ymag": 1.0}
WALL_RGB = np.array([0.9, 0.5, 0.2], np.float32)
BASE = np.array([0.8, 0.6, 0.4], np.float32)
AMBIENT = 0.2
INSIDE = np.s_[18:46, 18:46]  # within the glass's ±0.5 m = pixels 16..47


def glass_scene(
    glass: dict, *, wall_colors: np.ndarray | None = None, glass_rotation_deg: float = 0.0
) -> GltfBuilder:
    """An unlit wall (4 × 4 m at z = −1, WALL_RGB or ``wall_colors`` per vertex) behind a 1 × 1 m
    glass quad through the origin with material ``glass`` (turned about +Y by the angle)."""
    b = GltfBuilder()
    wall = {
        "pbrMetallicRoughness": {"baseColorFactor": [1, 1, 1, 1]},
        "extensions": {"KHR_materials_unlit": {}},
    }
    if wall_colors is None:
        wall["pbrMetallicRoughness"]["baseColorFactor"] = [*WALL_RGB.tolist(), 1]
    b.add("materials", wall)
    b.add("materials", glass)
    extra = {} if wall_colors is None else {"COLOR_0": wall_colors}
    b.mesh(QUAD_POSITIONS * [2, 2, 0] + [0, 0, -1], QUAD_INDICES, material=0, **extra)
    b.mesh(QUAD_POSITIONS * 0.5, QUAD_INDICES, material=1, TEXCOORD_0=QUAD_UVS)
    half = math.radians(glass_rotation_deg) / 2
    b.scene(b.node(mesh=0), b.node(mesh=1, rotation=[0, math.sin(half), 0, math.cos(half)]))
    return b


def material(extensions: dict, base=BASE, metallic: float = 0.0) -> dict:
    return {
        "pbrMetallicRoughness": {
            "baseColorFactor": [*np.asarray(base).tolist(), 1],
            "metallicFactor": metallic,
            "roughnessFactor": 1.0,  # Phong n = 2 / r⁴ − 2 = 0: K_S (V·R)⁰ = K_S where lit
        },
        "extensions": extensions,
    }


def draw(b: GltfBuilder, **settings) -> np.ndarray:
    """The linear colour under the README's Phong mapping (``reflectance`` "phong")."""
    base = {
        "width": SIZE,
        "height": SIZE,
        "camera": CAMERA,
        "ambient": [AMBIENT] * 3,
        "reflectance": "phong",
    }
    return render(load_gltf(b.glb()), RenderSettings(**{**base, **settings})).color


def lit_glass(tau: float | np.ndarray, kt: np.ndarray) -> np.ndarray:
    """The glass under the headlight (N·L = V·R = 1): K_A I_AL + K_D + K_S + K_T I_T with
    K_A = K_D = base (1 − τ), K_S = 0.04, I_T the wall."""
    return BASE * (1 - tau) * (AMBIENT + 1.0) + 0.04 + kt * WALL_RGB


def test_transmission_factor_weights_the_diffuse_and_passes_the_tinted_wall() -> None:
    b = glass_scene(material({"KHR_materials_transmission": {"transmissionFactor": 0.75}}))
    color = draw(b)
    expected = lit_glass(0.75, 0.75 * BASE)
    np.testing.assert_allclose(
        color[INSIDE][..., :3], np.broadcast_to(expected, (28, 28, 3)), atol=1e-5
    )
    np.testing.assert_array_equal(color[INSIDE][..., 3], 1.0)
    np.testing.assert_allclose(color[2, 2, :3], WALL_RGB, atol=1e-6)  # the wall beside it


@pytest.mark.parametrize("kernels", ["numba", "numpy"])
def test_under_the_pbr_brdf(kernels: str, monkeypatch: pytest.MonkeyPatch) -> None:
    # glTF Appendix B at normal incidence (N·L = N·V = N·H = V·H = 1) under the PBR headlight
    # of π lux, roughness 1 (α = 1): F = F0 = 0.04, D = 1 / π, Vis = 0.5 / 2, so the specular
    # is E F D Vis = 0.01 and the diffuse E (1 − F) c_diff / π = 0.96 c_diff with
    # c_diff = base (1 − τ); K_A = c_diff; what passes through is (1 − F) K_T
    monkeypatch.setenv("RENDER_KERNELS", kernels)
    b = glass_scene(material({"KHR_materials_transmission": {"transmissionFactor": 0.75}}))
    color = draw(b, reflectance="pbr")
    c_diff = BASE * 0.25
    expected = c_diff * (0.96 + AMBIENT) + 0.01 + 0.96 * 0.75 * BASE * WALL_RGB
    np.testing.assert_allclose(
        color[INSIDE][..., :3], np.broadcast_to(expected, (28, 28, 3)), atol=1e-5
    )


def test_metals_do_not_transmit() -> None:
    b = glass_scene(
        material({"KHR_materials_transmission": {"transmissionFactor": 1.0}}, metallic=0.5)
    )
    # K_D = base (1 − m)(1 − τ) = 0, K_S = 0.04 (1 − m) + base m, K_T = τ (1 − m) base
    expected = 0.02 + 0.5 * BASE + 0.5 * BASE * WALL_RGB
    color = draw(b)
    np.testing.assert_allclose(
        color[INSIDE][..., :3], np.broadcast_to(expected, (28, 28, 3)), atol=1e-5
    )


def test_volume_attenuates_by_beer_lambert() -> None:
    volume = {
        "thicknessFactor": 0.5,
        "attenuationDistance": 0.25,
        "attenuationColor": [0.5, 0.8, 1.0],
    }
    b = glass_scene(
        material(
            {
                "KHR_materials_transmission": {"transmissionFactor": 1.0},
                "KHR_materials_volume": volume,
            }
        )
    )
    attenuation = np.array([0.5, 0.8, 1.0]) ** (0.5 / 0.25)  # (0.25, 0.64, 1)
    color = draw(b, headlight=False, ambient=[0, 0, 0])
    expected = BASE * attenuation * WALL_RGB  # unlit glass: only K_T I_T
    np.testing.assert_allclose(
        color[INSIDE][..., :3], np.broadcast_to(expected, (28, 28, 3)), atol=1e-6
    )


def test_transmission_and_thickness_textures_per_pixel() -> None:
    # one texture, R = transmission, G = thickness (the usual packing): left texel (255, 128),
    # right texel (0, 255); nearest sampling, so the quad's left half is the left texel
    b = glass_scene({})
    texels = np.array([[[255, 128, 0, 255], [0, 255, 0, 255]]], np.uint8)
    texture = b.texture(png_bytes(texels), sampler={"magFilter": 9728, "minFilter": 9728})
    glass = material(
        {
            "KHR_materials_transmission": {
                "transmissionFactor": 0.5,
                "transmissionTexture": {"index": texture},
            },
            "KHR_materials_volume": {
                "thicknessFactor": 2.0,
                "thicknessTexture": {"index": texture},
                "attenuationDistance": 1.0,
                "attenuationColor": [0.5, 0.5, 0.25],
            },
        }
    )
    b.doc["materials"][1] = glass
    color = draw(b)
    thickness = 2.0 * 128 / 255  # the data texture is linear
    left = lit_glass(0.5, 0.5 * BASE * np.array([0.5, 0.5, 0.25]) ** thickness)
    right = lit_glass(0.0, np.zeros(3))
    np.testing.assert_allclose(
        color[18:46, 18:30, :3], np.broadcast_to(left, (28, 12, 3)), atol=1e-5
    )
    np.testing.assert_allclose(
        color[18:46, 34:46, :3], np.broadcast_to(right, (28, 12, 3)), atol=1e-5
    )


def gradient_wall() -> np.ndarray:
    """COLOR_0 of the wall's corners: red = (x + 2) / 4 across the 4 m wall."""
    return np.array([[0, 0.5, 0], [1, 0.5, 0], [1, 0.5, 0], [0, 0.5, 0]], np.float32)


def test_thin_walled_glass_does_not_bend_the_ray() -> None:
    # tilted 30°: without a volume the wall behind shows unshifted (native kt would refract)
    glass = material({"KHR_materials_transmission": {"transmissionFactor": 1.0}}, base=[1, 1, 1])
    b = glass_scene(glass, wall_colors=gradient_wall(), glass_rotation_deg=30.0)
    color = draw(b, headlight=False, ambient=[0, 0, 0])
    x = (np.arange(SIZE) + 0.5 - SIZE / 2) / (SIZE / 2)
    cols = np.abs(x) < 0.38  # inside the glass's projection |x| < 0.5 cos 30°
    np.testing.assert_allclose(
        color[INSIDE[0]][:, cols, 0],
        np.broadcast_to(((x + 2) / 4)[cols], (28, cols.sum())),  # the wall at the pixel itself
        atol=1e-5,
    )
    np.testing.assert_allclose(color[INSIDE[0]][:, cols, 1], 0.5, atol=1e-6)


def test_a_volume_refracts_with_its_ior() -> None:
    angle, ior = math.radians(30.0), 1.4
    volume = {"thicknessFactor": 0.1}  # no attenuation distance: nothing absorbed
    glass = material(
        {
            "KHR_materials_transmission": {"transmissionFactor": 1.0},
            "KHR_materials_volume": volume,
            "KHR_materials_ior": {"ior": ior},
        },
        base=[1, 1, 1],
    )
    b = glass_scene(glass, wall_colors=gradient_wall(), glass_rotation_deg=30.0)
    color = draw(b, headlight=False, ambient=[0, 0, 0])
    # Snell's law by hand: T = η V + (η cos θ − √(1 − η² sin² θ)) N, followed to z = −1
    n = np.array([math.sin(angle), 0.0, math.cos(angle)])
    v = np.array([0.0, 0.0, -1.0])
    eta = 1 / ior
    cos_i = -(n @ v)
    t = eta * v + (eta * cos_i - math.sqrt(1 - eta**2 * (1 - cos_i**2))) * n
    x = (np.arange(SIZE) + 0.5 - SIZE / 2) / (SIZE / 2)
    p_z = -x * math.tan(angle)
    q_x = x + t[0] * (-1.0 - p_z) / t[2]
    cols = np.abs(x) < 0.38
    assert np.abs(q_x - x)[cols].min() * SIZE / 2 > 1.5  # a visible shift
    np.testing.assert_allclose(
        color[INSIDE[0]][:, cols, 0],
        np.broadcast_to(((q_x + 2) / 4)[cols], (28, cols.sum())),
        atol=1e-5,
    )


@pytest.mark.parametrize(
    ("extensions", "loc"),
    [
        (
            {"KHR_materials_transmission": {"transmissionFactor": 1.5}},
            "KHR_materials_transmission/transmissionFactor",
        ),
        (
            {
                "KHR_materials_transmission": {},
                "KHR_materials_volume": {"attenuationDistance": 0},
            },
            "KHR_materials_volume/attenuationDistance",
        ),
        (
            {
                "KHR_materials_transmission": {},
                "KHR_materials_volume": {"thicknessFactor": -1},
            },
            "KHR_materials_volume/thicknessFactor",
        ),
        (
            {
                "KHR_materials_transmission": {},
                "KHR_materials_volume": {"attenuationColor": [1, 2, 1]},
            },
            "KHR_materials_volume/attenuationColor",
        ),
        (
            {"KHR_materials_transmission": {}, "KHR_materials_ior": {"ior": 0.5}},
            "KHR_materials_ior/ior",
        ),
        (
            {"KHR_materials_transmission": {"transmissionTexture": {"index": 4}}},
            "KHR_materials_transmission/transmissionTexture/index",
        ),
    ],
)
def test_bad_values_name_their_gltf_path(extensions, loc) -> None:
    with pytest.raises(SceneError) as err:
        load_gltf(glass_scene(material(extensions)).glb())
    assert err.value.errors[0]["loc"].startswith(f"/materials/1/extensions/{loc}")


def test_parsed_material() -> None:
    b = glass_scene(
        material(
            {
                "KHR_materials_transmission": {"transmissionFactor": 0.5},
                "KHR_materials_volume": {"attenuationColor": [0.5, 0.5, 0.5]},
            }
        )
    )
    b.doc["extensionsRequired"] = ["KHR_materials_transmission", "KHR_materials_volume"]
    m = load_gltf(b.glb()).materials[1]
    t = m.gltf_transmission
    assert (t.factor, t.thickness, t.attenuation_distance, m.ior) == (0.5, 0.0, math.inf, 1.5)
    assert m.refraction_ior == 1.0 and m.transmissive
    np.testing.assert_allclose(m.transmission, 0.5 * BASE, rtol=1e-6)

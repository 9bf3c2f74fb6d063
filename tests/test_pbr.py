"""The PBR reflectance (glTF 2.0 Appendix B), exposure and tone mapping, against values computed
here independently: the BRDF written again in numpy (float64) on the true sphere (ray-sphere
intersection per pixel, analytic normals), the tone maps' formulas by hand."""

from __future__ import annotations

import base64
import json
import struct

import numpy as np
import pytest

from renderer.loading import load_scene_bytes
from renderer.outputs import encode_output, output_planes, tone_mapped
from renderer.render import render
from renderer.scene.native import load_native
from renderer.settings import RenderSettings
from tests.helpers import png_base64, unit_sphere_hits

W, H, FOV = 160, 120, 40.0
CENTRES = [np.array([-1.1, 0.0, -5.0]), np.array([1.1, 0.0, -5.0])]
DIELECTRIC = {"color": [0.8, 0.3, 0.2, 1.0], "metallic": 0.0, "roughness": 0.5}
METAL = {"color": [0.95, 0.7, 0.35, 1.0], "metallic": 1.0, "roughness": 0.35}
LIGHTS = [
    {"type": "directional", "direction": [-0.4, -0.6, -0.7], "intensity": 2.0},
    {"type": "point", "position": [2.0, 2.5, -1.5], "intensity": 30.0, "color": [1, 0.9, 0.8]},
]


def sphere_doc(materials: list[dict], **extra: dict) -> dict:
    return {
        "meshes": [
            {
                "type": "sphere",
                "segments": 256,
                "rings": 128,
                "translation": c.tolist(),
                "material": i,
            }
            for i, c in enumerate(CENTRES)
        ],  # fmt: skip
        "materials": materials,
        "lights": LIGHTS,
        "camera": {"eye": [0, 0, 0], "target": [0, 0, -1], "yfov_deg": FOV},
        **extra,
    }


def ggx_brdf_reference(n, v, l, base, metallic, roughness, f0_dielectric=0.04, f90=1.0):  # noqa: ANN001, ANN201
    """(N, 3) BRDF × N·L of unit vectors (N, 3), numpy float64, Appendix B's implementation
    form: (1 − F) c_diff / π + F D Vis, F0 = mix(0.04, base, metallic)."""
    h = v + l
    h /= np.linalg.norm(h, axis=1, keepdims=True)
    nl = np.einsum("ij,ij->i", n, l)
    nv = np.maximum(np.einsum("ij,ij->i", n, v), 1e-4)
    nh = np.clip(np.einsum("ij,ij->i", n, h), 0, None)
    vh = np.clip(np.einsum("ij,ij->i", v, h), 0, None)
    a = max(roughness, 0.05) ** 2
    a2 = a * a
    d = a2 / (np.pi * (nh**2 * (a2 - 1) + 1) ** 2)
    vis = 0.5 / (nl * np.sqrt(nv**2 * (1 - a2) + a2) + nv * np.sqrt(nl**2 * (1 - a2) + a2))
    base = np.asarray(base, float)
    f0 = (1 - metallic) * np.asarray(f0_dielectric, float) + metallic * base
    f90 = (1 - metallic) * f90 + metallic
    f = f0 + (f90 - f0) * ((1 - vh) ** 5)[:, None]
    c_diff = base * (1 - metallic)
    brdf = (1 - f) * c_diff / np.pi + f * (d * vis)[:, None]
    return np.where(nl[:, None] > 0, brdf * nl[:, None], 0.0)


def reference_image(materials: list[dict], **factors: float) -> tuple[np.ndarray, np.ndarray]:
    """(H·W, 3) linear radiance of the two true spheres and (H·W,) bool pixels well inside one
    (away from the silhouettes, where coverage of the tessellation differs)."""
    out = np.zeros((W * H, 3))
    inside = np.zeros(W * H, bool)
    best = np.full(W * H, np.inf)
    for centre, material in zip(CENTRES, materials, strict=True):
        rays, t, disc = unit_sphere_hits(W, H, FOV, centre)
        hit = (disc > 0.02) & (t < best)
        best[hit] = t[hit]
        p = rays[hit] * t[hit, None]
        n = (p - centre) / np.linalg.norm(p - centre, axis=1, keepdims=True)
        v = -rays[hit]
        colour = np.zeros((hit.sum(), 3))
        for light in LIGHTS:
            radiance = light["intensity"] * np.asarray(light.get("color", [1, 1, 1]), float)
            if light["type"] == "directional":
                l = -np.asarray(light["direction"], float)
                l = np.broadcast_to(l / np.linalg.norm(l), p.shape)
                e = np.broadcast_to(radiance, p.shape)
            else:
                d = np.asarray(light["position"]) - p
                dist2 = (d**2).sum(axis=1, keepdims=True)
                l = d / np.sqrt(dist2)
                e = radiance / dist2
            colour += e * ggx_brdf_reference(
                n, v, l, material["color"][:3], material["metallic"], material["roughness"],
                **factors,
            )  # fmt: skip
        out[hit] = colour
        inside |= hit
    return out, inside


def psnr(a: np.ndarray, b: np.ndarray) -> float:
    peak = max(float(b.max()), 1e-6)
    return float(10 * np.log10(peak**2 / np.mean((a - b) ** 2)))


@pytest.mark.parametrize("shading", ["phong"])
def test_pbr_spheres_match_appendix_b_on_the_true_sphere(shading: str) -> None:
    scene = load_native(sphere_doc([DIELECTRIC, METAL]))
    settings = RenderSettings(
        width=W,
        height=H,
        reflectance="pbr",
        ambient=[0, 0, 0],
        shading=shading,
        environment="none",  # direct light only (image-based lighting: tests/test_ibl_render.py)
    )
    result = render(scene, settings)
    got = result.color[..., :3].reshape(-1, 3).astype(np.float64)
    want, inside = reference_image([DIELECTRIC, METAL])
    assert inside.sum() > 0.2 * W * H
    assert (result.color[..., 3].reshape(-1)[inside] == 1).all()
    assert psnr(got[inside], want[inside]) >= 40.0
    # the highlight is there: the metal's brightest pixel is far above its diffuse-free floor
    assert want[inside].max() > 0.5 and got[inside].max() > 0.5
    # the EXR is scene-linear: the same floats whatever the tone mapping
    exr = output_planes(result, "image.exr", settings)
    np.testing.assert_array_equal(exr["R"], result.color[..., 0])


def test_gouraud_and_flat_evaluate_the_brdf_per_vertex_and_per_face() -> None:
    """A plane under a directional light seen orthographically: V and L are the same at every
    point, so the BRDF is one value; every mode gives it (flat at the centroid, Gouraud at the
    vertices, Phong per pixel)."""
    doc = {
        "meshes": [{"type": "plane", "size": 2, "rotation": [0.7071068, 0, 0, 0.7071068],
                    "material": 0}],
        "materials": [DIELECTRIC],
        "lights": [{"type": "directional", "direction": [0.0, -0.6, -0.8], "intensity": 3.0}],
        "camera": {"eye": [0, 0, 3], "target": [0, 0, 0], "projection": "orthographic",
                   "ymag": 0.5},
    }  # fmt: skip
    scene = load_native(doc)
    n = np.array([[0.0, 0.0, 1.0]])
    v = np.array([[0.0, 0.0, 1.0]])
    l = np.array([[0.0, 0.6, 0.8]])
    want = 3.0 * ggx_brdf_reference(n, v, l, DIELECTRIC["color"][:3], 0.0, 0.5)[0]
    for shading in ("phong", "gouraud", "flat"):
        settings = RenderSettings(
            width=8,
            height=8,
            reflectance="pbr",
            ambient=[0, 0, 0],
            shading=shading,
            environment="none",
        )
        got = render(scene, settings).color[..., :3].reshape(-1, 3)
        np.testing.assert_allclose(
            got, np.broadcast_to(want, got.shape), rtol=2e-5, err_msg=shading
        )


def test_pbr_ambient_is_the_diffuse_colour_times_ambient() -> None:
    """No lights, no headlight, no environment: base × (1 − metallic) × ambient + emissive."""
    doc = sphere_doc([DIELECTRIC, {**METAL, "emissive": [0.1, 0.2, 0.3]}], lights=[])
    settings = RenderSettings(
        width=W,
        height=H,
        reflectance="pbr",
        ambient=[0.5, 0.25, 1.0],
        headlight=False,
        environment="none",
    )
    rgb = render(load_native(doc), settings).color[..., :3]
    left, right = rgb[H // 2, W // 4], rgb[H // 2, 3 * W // 4]
    np.testing.assert_allclose(left, np.array([0.8, 0.3, 0.2]) * [0.5, 0.25, 1.0], rtol=1e-6)
    np.testing.assert_allclose(right, [0.1, 0.2, 0.3], rtol=1e-6)


# --- glTF: auto, KHR_materials_ior, KHR_materials_specular -------------------------------


def quad_gltf(material: dict, extensions: list[str] = ()) -> bytes:  # noqa: B006
    """A .gltf of one square at z = 0 facing +Z (2 × 2), a directional light along −Z and an
    orthographic camera looking down −Z at it."""
    positions = np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], np.float32)
    normals = np.tile(np.array([0, 0, 1], np.float32), (4, 1))
    indices = np.array([0, 1, 2, 0, 2, 3], np.uint16)
    blob = positions.tobytes() + normals.tobytes() + indices.tobytes()
    doc = {
        "asset": {"version": "2.0"},
        "extensionsUsed": ["KHR_lights_punctual", *extensions],
        "extensions": {"KHR_lights_punctual": {"lights": [
            {"type": "directional", "intensity": 2.0}]}},
        "scene": 0,
        "scenes": [{"nodes": [0, 1, 2]}],
        "nodes": [
            {"mesh": 0},
            {"extensions": {"KHR_lights_punctual": {"light": 0}}},
            {"camera": 0, "translation": [0, 0, 3]},
        ],
        "cameras": [{"type": "orthographic",
                     "orthographic": {"xmag": 0.5, "ymag": 0.5, "znear": 0.1, "zfar": 10}}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0, "NORMAL": 1}, "indices": 2,
                                    "material": 0}]}],
        "materials": [material],
        "buffers": [{"byteLength": len(blob), "uri": "data:application/octet-stream;base64,"
                     + base64.b64encode(blob).decode()}],
        "bufferViews": [
            {"buffer": 0, "byteOffset": 0, "byteLength": 48},
            {"buffer": 0, "byteOffset": 48, "byteLength": 48},
            {"buffer": 0, "byteOffset": 96, "byteLength": 12},
        ],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": 4, "type": "VEC3",
             "min": [-1, -1, 0], "max": [1, 1, 0]},
            {"bufferView": 1, "componentType": 5126, "count": 4, "type": "VEC3"},
            {"bufferView": 2, "componentType": 5123, "count": 6, "type": "SCALAR"},
        ],
    }  # fmt: skip
    return json.dumps(doc).encode()


def head_on(base: list[float], metallic: float, roughness: float, f0: np.ndarray, f90: float):
    """The BRDF × N·L × 2 lux with N = V = L (V·H = 1: F = F0 exactly)."""
    n = np.array([[0.0, 0.0, 1.0]])
    return 2.0 * ggx_brdf_reference(n, n, n, base, metallic, roughness, f0, f90)[0]


def quad_colour(gltf: bytes, **settings) -> np.ndarray:  # noqa: ANN003
    scene = load_scene_bytes(gltf, "quad.gltf")
    defaults = {"width": 4, "height": 4, "ambient": [0, 0, 0], "tone_mapping": "none",
                "environment": "none"}  # fmt: skip
    result = render(scene, RenderSettings(**{**defaults, **settings}))
    return result.color[1, 1, :3].astype(np.float64)


BASE = [0.6, 0.4, 0.2, 1.0]
PLAIN = {"pbrMetallicRoughness": {"baseColorFactor": BASE, "metallicFactor": 0.0,
                                  "roughnessFactor": 0.6}}  # fmt: skip


def test_auto_draws_gltf_with_pbr_and_native_with_phong() -> None:
    want_pbr = head_on(BASE[:3], 0.0, 0.6, np.full(3, 0.04), 1.0)
    np.testing.assert_allclose(quad_colour(quad_gltf(PLAIN)), want_pbr, rtol=1e-5)
    np.testing.assert_allclose(
        quad_colour(quad_gltf(PLAIN), reflectance="pbr"), want_pbr, rtol=1e-5
    )
    # Phong forced, and auto on a glTF material with explicit Phong terms: K_D N·L E + K_S E
    n = 2.0 / 0.6**4 - 2.0
    want_phong = 2.0 * (np.array(BASE[:3]) + 0.04 * 1.0**n)
    np.testing.assert_allclose(
        quad_colour(quad_gltf(PLAIN), reflectance="phong"), want_phong, rtol=1e-5
    )
    explicit = {**PLAIN, "extras": {"phong": {"ks": [0.04, 0.04, 0.04]}}}
    np.testing.assert_allclose(quad_colour(quad_gltf(explicit)), want_phong, rtol=1e-5)
    # a native scene under auto: Phong's value
    native = {
        "meshes": [{"type": "plane", "size": 2, "rotation": [0.7071068, 0, 0, 0.7071068],
                    "material": 0}],
        "materials": [{"color": BASE, "metallic": 0.0, "roughness": 0.6}],
        "lights": [{"type": "directional", "direction": [0, 0, -1], "intensity": 2.0}],
        "camera": {"eye": [0, 0, 3], "target": [0, 0, 0], "projection": "orthographic",
                   "ymag": 0.5},
    }  # fmt: skip
    settings = RenderSettings(width=4, height=4, ambient=[0, 0, 0])
    got = render(load_native(native), settings).color[1, 1, :3]
    np.testing.assert_allclose(got, want_phong, rtol=1e-5)


def test_khr_materials_ior_sets_the_dielectric_f0() -> None:
    ior = 2.0
    material = {**PLAIN, "extensions": {"KHR_materials_ior": {"ior": ior}}}
    f0 = ((ior - 1) / (ior + 1)) ** 2  # 1/9
    want = head_on(BASE[:3], 0.0, 0.6, np.full(3, f0), 1.0)
    got = quad_colour(quad_gltf(material, ["KHR_materials_ior"]))
    np.testing.assert_allclose(got, want, rtol=1e-5)
    assert not np.allclose(got, head_on(BASE[:3], 0.0, 0.6, np.full(3, 0.04), 1.0), rtol=1e-3)


def test_khr_materials_specular_scales_f0_and_f90() -> None:
    spec = {"specularFactor": 0.5, "specularColorFactor": [1.0, 0.5, 0.25]}
    material = {
        **PLAIN,
        "extensions": {"KHR_materials_specular": spec, "KHR_materials_ior": {"ior": 1.8}},
    }
    f0_ior = (0.8 / 2.8) ** 2
    f0 = np.minimum(f0_ior * np.array([1.0, 0.5, 0.25]), 1.0) * 0.5
    want = head_on(BASE[:3], 0.0, 0.6, f0, 0.5)
    got = quad_colour(quad_gltf(material, ["KHR_materials_specular", "KHR_materials_ior"]))
    np.testing.assert_allclose(got, want, rtol=1e-5)
    # a metal ignores both: F0 = base
    metal = {**material, "pbrMetallicRoughness": {**PLAIN["pbrMetallicRoughness"],
                                                  "metallicFactor": 1.0}}  # fmt: skip
    got = quad_colour(quad_gltf(metal, ["KHR_materials_specular", "KHR_materials_ior"]))
    np.testing.assert_allclose(got, head_on(BASE[:3], 1.0, 0.6, np.zeros(3), 1.0), rtol=1e-5)


def test_specular_textures_multiply_the_factors() -> None:
    """specularTexture's A and specularColorTexture's RGB (sRGB) scale the factors."""
    spec_png = np.full((2, 2, 4), [255, 255, 255, 128], np.uint8)  # A = 128/255
    colour_png = np.full((2, 2, 3), [255, 188, 0], np.uint8)  # sRGB 188 → 0.5029
    images = [png_base64(spec_png), png_base64(colour_png)]
    material = {
        **PLAIN,
        "extensions": {"KHR_materials_specular": {
            "specularTexture": {"index": 0}, "specularColorTexture": {"index": 1}}},
    }  # fmt: skip
    doc = json.loads(quad_gltf(material, ["KHR_materials_specular"]))
    doc["images"] = [{"uri": "data:image/png;base64," + i} for i in images]
    doc["textures"] = [{"source": 0}, {"source": 1}]
    # texture coordinates: constant (0.5, 0.5)
    uv = np.full((4, 2), 0.5, np.float32).tobytes()
    blob = base64.b64decode(doc["buffers"][0]["uri"].split(",")[1]) + uv
    doc["buffers"][0] = {"byteLength": len(blob), "uri": "data:application/octet-stream;base64,"
                         + base64.b64encode(blob).decode()}  # fmt: skip
    doc["bufferViews"].append({"buffer": 0, "byteOffset": 108, "byteLength": 32})
    doc["accessors"].append({"bufferView": 3, "componentType": 5126, "count": 4, "type": "VEC2"})
    doc["meshes"][0]["primitives"][0]["attributes"]["TEXCOORD_0"] = 3
    got = quad_colour(json.dumps(doc).encode(), texture_filter="nearest")

    def srgb_to_linear(c: float) -> float:
        c = c / 255
        return c / 12.92 if c <= 0.04045 else ((c + 0.055) / 1.055) ** 2.4

    weight = 128 / 255
    colour = np.array([srgb_to_linear(255), srgb_to_linear(188), 0.0])
    want = head_on(BASE[:3], 0.0, 0.6, np.minimum(0.04 * colour, 1.0) * weight, weight)
    np.testing.assert_allclose(got, want, rtol=2e-4)


# --- exposure and tone mapping -------------------------------------------------------------


def khr_pbr_neutral(c: np.ndarray) -> np.ndarray:
    """The Khronos PBR Neutral specification (KhronosGroup/ToneMapping, PBR_Neutral/README)."""
    ks, kd, f90 = 0.8 - 0.04, 0.15, 0.04
    x = c.min()
    f = x - x * x / (4 * f90) if x <= 2 * f90 else f90
    p = (c - f).max()
    if p <= ks:
        return c - f
    pn = 1 - (1 - ks) ** 2 / (p + 1 - 2 * ks)
    g = 1 / (kd * (p - pn) + 1)
    return (c - f) * pn / p * g + pn * (1 - g)


def aces_narkowicz(c: np.ndarray) -> np.ndarray:
    return np.clip(c * (2.51 * c + 0.03) / (c * (2.43 * c + 0.59) + 0.14), 0, 1)


SAMPLES = np.array(
    [[0.0, 0.0, 0.0], [0.02, 0.05, 0.5], [0.3, 0.2, 0.1], [0.9, 0.5, 0.2], [4.0, 1.0, 0.3],
     [20.0, 20.0, 20.0]]
)  # fmt: skip


@pytest.mark.parametrize("tone", ["khr_pbr_neutral", "aces", "none"])
def test_tone_maps_match_their_formulas(tone: str) -> None:
    colour = np.ones((1, len(SAMPLES), 4), np.float32)
    colour[0, :, :3] = SAMPLES
    got = tone_mapped(colour, 0.0, tone)[0, :, :3]
    formula = {"khr_pbr_neutral": khr_pbr_neutral, "aces": aces_narkowicz, "none": lambda c: c}
    want = np.array([formula[tone](c) for c in SAMPLES])
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-6)


def test_tone_mapping_works_on_the_straight_colour_of_partial_coverage() -> None:
    colour = np.array([[[0.45, 0.1, 2.0, 0.5]]], np.float32)  # straight (0.9, 0.2, 4.0)
    got = tone_mapped(colour, 1.0, "khr_pbr_neutral")[0, 0]
    want = khr_pbr_neutral(np.array([1.8, 0.4, 8.0])) * 0.5
    np.testing.assert_allclose(got[:3], want, rtol=1e-5)
    assert got[3] == 0.5


def test_exposure_doubles_the_colour_per_stop() -> None:
    scene = load_native(sphere_doc([DIELECTRIC, METAL]))
    base = RenderSettings(width=40, height=30, reflectance="pbr", tone_mapping="none",
                          color_space="linear")  # fmt: skip
    result = render(scene, base)
    linear = result.color[..., :3].astype(np.float64)
    for ev in (-1.0, 1.0, 2.0):
        settings = base.model_copy(update={"exposure": ev})
        png = output_planes(result, "color.png", settings)["png"][..., :3]
        want = np.rint(np.clip(linear * 2.0**ev, 0, 1) * 255)
        assert np.abs(png.astype(int) - want).max() <= 1, ev


def test_tone_mapping_defaults_to_neutral_with_pbr_and_none_with_phong() -> None:
    gltf = quad_gltf(
        {
            **PLAIN,
            "pbrMetallicRoughness": {
                **PLAIN["pbrMetallicRoughness"],
                "baseColorFactor": [1, 1, 1, 1],
            },
        }
    )
    scene = load_scene_bytes(gltf, "quad.gltf")
    for reflectance, tone in (("auto", "khr_pbr_neutral"), ("phong", "none")):
        settings = RenderSettings(width=4, height=4, reflectance=reflectance,
                                  color_space="linear")  # fmt: skip
        result = render(scene, settings)
        assert result.stats["tone_mapping"] == tone
        linear = result.color[1, 1, :3].astype(np.float64)
        want = khr_pbr_neutral(linear) if tone != "none" else linear
        got = output_planes(result, "color.png", settings)["png"][1, 1, :3]
        np.testing.assert_array_equal(got, np.rint(np.clip(want, 0, 1) * 255))
    # the PNG and the EXR of one render: the EXR keeps the linear floats
    exr = encode_output(result, "image.exr", settings)
    assert struct.unpack("<I", exr[:4])[0] == 20000630  # OpenEXR magic

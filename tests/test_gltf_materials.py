"""Material mapping (docs/gltf.md): factors, textures and their slots, samplers, texture transforms,
alpha modes, unlit, emissive strength, extras.phong / solid_texture, images."""

from __future__ import annotations

import io
import math

import numpy as np
import pytest
from PIL import Image

from renderer.errors import LimitError, SceneError
from renderer.scene.gltf import load_gltf
from renderer.scene.model import DEFAULT_MATERIAL, TextureTransform
from renderer.settings import Limits
from tests.test_gltf_builder import QUAD_INDICES, QUAD_POSITIONS, QUAD_UVS, GltfBuilder, png_bytes

RED_PNG = png_bytes(np.tile(np.array([255, 0, 0, 255], np.uint8), (4, 4, 1)))


def with_material(material: dict, b: GltfBuilder | None = None) -> GltfBuilder:
    b = b or GltfBuilder()
    index = b.add("materials", material)
    b.mesh(
        QUAD_POSITIONS,
        QUAD_INDICES,
        material=index,
        NORMAL=np.tile([0, 0, 1], (4, 1)).astype(np.float32),
        TEXCOORD_0=QUAD_UVS,
        TEXCOORD_1=QUAD_UVS * 2,
    )
    b.scene(b.node(mesh=0))
    return b


def test_factors_and_flags() -> None:
    b = with_material(
        {
            "name": "paint",
            "pbrMetallicRoughness": {
                "baseColorFactor": [0.5, 0.25, 1, 0.75],
                "metallicFactor": 0.2,
                "roughnessFactor": 0.6,
            },
            "emissiveFactor": [1, 0.5, 0],
            "alphaMode": "MASK",
            "alphaCutoff": 0.3,
            "doubleSided": True,
        }
    )
    scene = load_gltf(b.glb())
    m = scene.materials[0]
    assert scene.meshes[0].primitives[0].material == 0
    assert m.name == "paint"
    np.testing.assert_array_equal(m.base_color, [0.5, 0.25, 1, 0.75])
    assert (m.metallic, m.roughness) == (0.2, 0.6)
    np.testing.assert_array_equal(m.emissive, [1, 0.5, 0])
    assert (m.alpha_mode, m.alpha_cutoff, m.double_sided, m.unlit) == ("mask", 0.3, True, False)
    assert m.textures == {}
    # README: K_D = base (1 − m), K_S = 0.04 (1 − m) + base m, n = 2 / r⁴ − 2
    terms = m.phong_terms()
    np.testing.assert_allclose(terms["kd"], [0.4, 0.2, 0.8], rtol=1e-6)
    np.testing.assert_allclose(terms["ks"], [0.132, 0.082, 0.232], rtol=1e-6)
    assert terms["shininess"] == pytest.approx(2 / 0.6**4 - 2)


def test_gltf_defaults() -> None:
    m = load_gltf(with_material({}).glb()).materials[0]
    np.testing.assert_array_equal(m.base_color, [1, 1, 1, 1])
    assert (m.metallic, m.roughness, m.alpha_mode, m.alpha_cutoff) == (1.0, 1.0, "opaque", 0.5)
    assert (m.double_sided, m.unlit) == (False, False)
    np.testing.assert_array_equal(m.emissive, [0, 0, 0])


def test_no_material_means_the_pipeline_default() -> None:
    b = GltfBuilder()
    b.mesh(QUAD_POSITIONS, QUAD_INDICES)
    b.scene(b.node(mesh=0))
    scene = load_gltf(b.glb())
    assert scene.materials == [] and scene.meshes[0].primitives[0].material is None
    assert scene.draw_items()[0].material is DEFAULT_MATERIAL


def test_blend_unlit_and_emissive_strength() -> None:
    b = with_material(
        {
            "alphaMode": "BLEND",
            "emissiveFactor": [0.5, 1, 0.25],
            "extensions": {
                "KHR_materials_unlit": {},
                "KHR_materials_emissive_strength": {"emissiveStrength": 4},
            },
        }
    )
    m = load_gltf(b.glb()).materials[0]
    assert m.alpha_mode == "blend" and m.unlit
    np.testing.assert_array_equal(m.emissive, [2, 4, 1])


def test_every_texture_slot() -> None:
    b = GltfBuilder()
    textures = [b.texture(RED_PNG) for _ in range(5)]
    b = with_material(
        {
            "pbrMetallicRoughness": {
                "baseColorTexture": {"index": textures[0]},
                "metallicRoughnessTexture": {"index": textures[1], "texCoord": 1},
            },
            "normalTexture": {"index": textures[2], "scale": 0.5},
            "occlusionTexture": {"index": textures[3], "strength": 0.25},
            "emissiveTexture": {"index": textures[4], "texCoord": 1},
        },
        b,
    )
    t = load_gltf(b.glb()).materials[0].textures
    assert sorted(t) == ["base_color", "emissive", "metallic_roughness", "normal", "occlusion"]
    assert [
        t[k].srgb for k in ("base_color", "metallic_roughness", "normal", "occlusion", "emissive")
    ] == [True, False, False, False, True]
    assert t["normal"].scale == 0.5 and t["occlusion"].scale == 0.25
    assert t["base_color"].scale == 1.0
    assert (t["base_color"].texcoord, t["metallic_roughness"].texcoord, t["emissive"].texcoord) == (
        0,
        1,
        1,
    )
    assert t["base_color"].image.name == "/images/0"
    assert t["emissive"].image.name == "/images/4"
    assert t["base_color"].image.data == RED_PNG
    assert t["base_color"].image.mime == "image/png"


def test_shared_image_is_one_texture_image() -> None:
    b = GltfBuilder()
    image = b.image(RED_PNG)
    t0 = b.add("textures", {"source": image})
    t1 = b.add("textures", {"source": image})
    b = with_material(
        {
            "pbrMetallicRoughness": {"baseColorTexture": {"index": t0}},
            "emissiveTexture": {"index": t1},
        },
        b,
    )
    t = load_gltf(b.glb()).materials[0].textures
    assert t["base_color"].image is t["emissive"].image


@pytest.mark.parametrize(
    ("sampler", "expected"),
    [
        ({}, ("repeat", "repeat", None, None)),
        (
            {"wrapS": 33071, "wrapT": 33648, "magFilter": 9728, "minFilter": 9987},
            ("clamp_to_edge", "mirrored_repeat", "NEAREST", "LINEAR_MIPMAP_LINEAR"),
        ),
        (
            {"wrapS": 10497, "wrapT": 33071, "magFilter": 9729, "minFilter": 9984},
            ("repeat", "clamp_to_edge", "LINEAR", "NEAREST_MIPMAP_NEAREST"),
        ),
        ({"minFilter": 9985}, ("repeat", "repeat", None, "LINEAR_MIPMAP_NEAREST")),
        ({"minFilter": 9986}, ("repeat", "repeat", None, "NEAREST_MIPMAP_LINEAR")),
    ],
)
def test_samplers(sampler, expected) -> None:
    b = GltfBuilder()
    tex = b.texture(RED_PNG, sampler)
    b = with_material({"pbrMetallicRoughness": {"baseColorTexture": {"index": tex}}}, b)
    s = load_gltf(b.glb()).materials[0].textures["base_color"].sampler
    assert (s.wrap_s, s.wrap_t, s.mag_filter, s.min_filter) == expected


def test_bad_sampler_wrap() -> None:
    b = GltfBuilder()
    tex = b.texture(RED_PNG, {"wrapS": 1234})
    b = with_material({"pbrMetallicRoughness": {"baseColorTexture": {"index": tex}}}, b)
    with pytest.raises(SceneError) as err:
        load_gltf(b.glb())
    assert err.value.errors[0]["loc"] == "/samplers/0/wrapS"


def test_texture_transform_and_texcoord_override() -> None:
    b = GltfBuilder()
    tex = b.texture(RED_PNG)
    transform = {"offset": [0.5, -0.25], "rotation": math.pi / 2, "scale": [2, 3], "texCoord": 1}
    b = with_material(
        {
            "pbrMetallicRoughness": {
                "baseColorTexture": {
                    "index": tex,
                    "texCoord": 0,
                    "extensions": {"KHR_texture_transform": transform},
                }
            }
        },
        b,
    )
    ref = load_gltf(b.glb()).materials[0].textures["base_color"]
    assert ref.transform == TextureTransform((0.5, -0.25), math.pi / 2, (2.0, 3.0), 1)
    assert ref.texcoord == 1  # the override wins
    # uv (1, 0): scaled (2, 0), rotated by +90° per the extension (u' = cos u + sin v ...)
    np.testing.assert_allclose(ref.transform.matrix() @ [1, 0, 1], [0.5, -2.25, 1], atol=1e-12)


def test_phong_and_solid_texture_extras() -> None:
    b = with_material(
        {
            "extras": {
                "phong": {"kd": [0.1, 0.2, 0.3], "ks": 0.5, "shininess": 64},
                "solid_texture": {
                    "type": "checker3d",
                    "scale": 4,
                    "colors": [[1, 0, 0], [0, 0, 1]],
                },
            }
        }
    )
    m = load_gltf(b.glb()).materials[0]
    np.testing.assert_allclose(m.phong["kd"], [0.1, 0.2, 0.3], rtol=1e-6)
    np.testing.assert_array_equal(m.phong["ks"], [0.5, 0.5, 0.5])
    assert m.phong["shininess"] == 64
    terms = m.phong_terms()
    np.testing.assert_allclose(terms["ka"], [0.1, 0.2, 0.3], rtol=1e-6)  # K_A follows K_D
    assert m.solid_texture.type == "checker3d" and m.solid_texture.scale == 4
    assert m.solid_texture.colors == ((1, 0, 0), (0, 0, 1))


@pytest.mark.parametrize(
    ("extras", "loc"),
    [
        ({"phong": {"kd": [1, 2]}}, "/materials/0/extras/phong/kd"),
        ({"phong": {"shine": 3}}, "/materials/0/extras/phong/shine"),
        ({"phong": {"shininess": -1}}, "/materials/0/extras/phong/shininess"),
        ({"solid_texture": {"type": "plaid"}}, "/materials/0/extras/solid_texture/type"),
        (
            {"solid_texture": {"type": "wood", "colors": [[1, 1, 1]]}},
            "/materials/0/extras/solid_texture/colors",
        ),
        (
            {"solid_texture": {"type": "wood", "colors": [[1, 1, 1], [0, "x", 0]]}},
            "/materials/0/extras/solid_texture/colors/1/1",
        ),
    ],
)
def test_bad_extras(extras, loc) -> None:
    with pytest.raises(SceneError) as err:
        load_gltf(with_material({"extras": extras}).glb())
    assert err.value.errors[0]["loc"] == loc


@pytest.mark.parametrize(
    ("material", "loc"),
    [
        ({"alphaMode": "CUTOUT"}, "/materials/0/alphaMode"),
        (
            {"pbrMetallicRoughness": {"baseColorFactor": [1, 1, 1]}},
            "/materials/0/pbrMetallicRoughness/baseColorFactor",
        ),
        (
            {"pbrMetallicRoughness": {"metallicFactor": 2}},
            "/materials/0/pbrMetallicRoughness/metallicFactor",
        ),
        ({"doubleSided": "yes"}, "/materials/0/doubleSided"),
        ({"normalTexture": {"index": 7}}, "/materials/0/normalTexture/index"),
        ({"emissiveFactor": [1, 1, float("nan")]}, "/materials/0/emissiveFactor/2"),
    ],
)
def test_bad_materials(material, loc) -> None:
    with pytest.raises(SceneError) as err:
        load_gltf(with_material(material).gltf())
    assert err.value.errors[0]["loc"] == loc


def texture_doc(image_bytes: bytes, mime: str | None) -> GltfBuilder:
    b = GltfBuilder()
    tex = b.add("textures", {"source": b.image(image_bytes, mime)})
    return with_material({"pbrMetallicRoughness": {"baseColorTexture": {"index": tex}}}, b)


def jpeg_bytes() -> bytes:
    out = io.BytesIO()
    Image.new("RGB", (8, 8), (0, 255, 0)).save(out, format="JPEG")
    return out.getvalue()


def test_images_are_sniffed_whatever_their_label() -> None:
    # Drake labels PNGs application/octet-stream
    for data, label, sniffed in [
        (RED_PNG, "application/octet-stream", "image/png"),
        (jpeg_bytes(), "image/png", "image/jpeg"),
        (RED_PNG, None, "image/png"),
    ]:
        ref = load_gltf(texture_doc(data, label).glb()).materials[0].textures["base_color"]
        assert ref.image.mime == sniffed
        assert ref.image.data == data


def test_image_as_data_uri_and_as_asset() -> None:
    import base64

    b = GltfBuilder()
    b.add(
        "images",
        {"uri": "data:application/octet-stream;base64," + base64.b64encode(RED_PNG).decode()},
    )
    b.add("images", {"uri": "tex%20one.png"})
    t0 = b.add("textures", {"source": 0})
    t1 = b.add("textures", {"source": 1})
    b = with_material(
        {
            "pbrMetallicRoughness": {"baseColorTexture": {"index": t0}},
            "emissiveTexture": {"index": t1},
        },
        b,
    )
    doc, assets = b.gltf_with_file()
    assets["tex one.png"] = RED_PNG
    t = load_gltf(doc, assets).materials[0].textures
    assert t["base_color"].image.data == RED_PNG
    assert t["emissive"].image.data == RED_PNG


def test_not_an_image() -> None:
    with pytest.raises(SceneError) as err:
        load_gltf(texture_doc(b"GIF89a not really", "image/png").glb())
    assert err.value.errors[0]["loc"] == "/images/0"


def test_corrupt_png() -> None:
    broken = bytearray(RED_PNG)
    broken[30] ^= 0xFF  # inside the IHDR chunk: CRC mismatch
    with pytest.raises(SceneError) as err:
        load_gltf(texture_doc(bytes(broken), "image/png").glb())
    assert err.value.errors[0]["loc"] == "/images/0"


def test_truncated_png() -> None:
    with pytest.raises(SceneError) as err:
        load_gltf(texture_doc(RED_PNG[:20], "image/png").glb())
    assert err.value.errors[0]["loc"] == "/images/0"


def test_texture_pixel_limit() -> None:
    big = png_bytes(np.zeros((64, 64, 3), np.uint8))
    doc = texture_doc(big, "image/png").glb()
    assert load_gltf(doc, limits=Limits(max_texture_pixels=64 * 64)).materials[0].textures
    with pytest.raises(LimitError) as err:
        load_gltf(doc, limits=Limits(max_texture_pixels=64 * 63))
    assert err.value.errors[0]["loc"] == "/images/0"
    assert err.value.status == 413


def test_decompression_bomb_header() -> None:
    # a PNG header claiming 100000 × 100000 pixels (a few hundred bytes): refused on the header
    import struct
    import zlib

    def chunk(kind: bytes, body: bytes) -> bytes:
        return (
            struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body))
        )

    bomb = (
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", struct.pack(">IIBBBBB", 100000, 100000, 8, 0, 0, 0, 0))
        + chunk(b"IDAT", zlib.compress(b"\x00" * 1000))
        + chunk(b"IEND", b"")
    )
    with pytest.raises(LimitError) as err:
        load_gltf(texture_doc(bomb, "image/png").glb(), limits=Limits(max_texture_pixels=10**12))
    assert err.value.errors[0]["loc"] == "/images/0"


def test_texture_without_source_is_skipped_with_a_warning() -> None:
    b = GltfBuilder()
    tex = b.add("textures", {"extensions": {"MSFT_texture_dds": {"source": 0}}})
    b = with_material({"pbrMetallicRoughness": {"baseColorTexture": {"index": tex}}}, b)
    scene = load_gltf(b.glb())
    assert scene.materials[0].textures == {}
    assert scene.warnings == ["/textures/0: texture has no image we can read; ignored"]


def test_missing_texcoord_set_is_an_error_naming_the_texture() -> None:
    b = GltfBuilder()
    tex = b.texture(RED_PNG)
    b.add("materials", {"emissiveTexture": {"index": tex, "texCoord": 1}})
    b.mesh(QUAD_POSITIONS, QUAD_INDICES, material=0, TEXCOORD_0=QUAD_UVS)
    b.scene(b.node(mesh=0))
    with pytest.raises(SceneError) as exc:
        load_gltf(b.glb())
    assert exc.value.errors[0]["loc"] == "/meshes/0/primitives/0/attributes"
    assert "emissive texture (/images/0) with TEXCOORD_1" in exc.value.errors[0]["msg"]

"""KHR_texture_basisu: KTX2 textures (tests/fixtures/ktx2, made by its make_fixtures.sh with
Binomial's basisu encoder from a texture drawn by formula) render what the PNG renders.

The quad of tests/test_gltf_render.py seen from distance 5 with tan(yfov/2) = 0.4 spans pixel
rows and columns 16..47 of a 64 × 64 frame: with the 32 × 32 texture and nearest filtering each
covered pixel shows one texel, pixel (16 + r, 16 + c) texel (r, c). The texels are compared in
8-bit sRGB codes against the formula of make_fixtures.texture(); the bounds are the codecs'
measured errors on this texture rounded up (UASTC: at most 1 code; ETC1S at quality 255: at
most 24 codes on the red gradient, 8 on average).
"""

from __future__ import annotations

import json
import math
import random
from pathlib import Path

import numpy as np
import pytest

from renderer.errors import LimitError, SceneError
from renderer.loading import load_scene_bytes
from renderer.render import render
from renderer.scene.gltf import load_gltf
from renderer.settings import CameraSettings, Limits, RenderSettings
from renderer.textures.images import decode_ktx2_rgba8
from tests.fixtures.ktx2.make_fixtures import quad, texture

FIXTURES = Path(__file__).resolve().parent / "fixtures" / "ktx2"
CODECS = ("etc1s", "uastc")
MAX_ERROR = {"etc1s": 32, "uastc": 2}
"""The largest |code − formula| allowed per channel, in 8-bit codes."""
MEAN_ERROR = {"etc1s": 10.0, "uastc": 1.0}
SETTINGS = RenderSettings(
    width=64,
    height=64,
    camera=CameraSettings(
        eye=[0, 0, 5], target=[0, 0, 0], yfov_deg=math.degrees(2 * math.atan(0.4))
    ),
    texture_filter="nearest",
)
QUAD = (slice(16, 48), slice(16, 48))


def _ktx2(codec: str) -> bytes:
    return (FIXTURES / f"texture_{codec}.ktx2").read_bytes()


def _srgb_codes(linear: np.ndarray) -> np.ndarray:
    """Linear [0, 1] → 8-bit sRGB codes (IEC 61966-2-1 encoding curve), as int."""
    c = np.clip(linear, 0.0, 1.0).astype(np.float64)
    encoded = np.where(c <= 0.0031308, 12.92 * c, 1.055 * c ** (1 / 2.4) - 0.055)
    return np.rint(encoded * 255).astype(int)


def _render(name: str):
    scene = load_scene_bytes((FIXTURES / f"{name}.glb").read_bytes(), f"{name}.glb")
    assert scene.warnings == []
    return scene, render(scene, SETTINGS)


@pytest.mark.parametrize("codec", CODECS)
def test_transcoded_texels_are_the_formula_within_the_codec_error(codec: str) -> None:
    rgba = decode_ktx2_rgba8(_ktx2(codec), name="/images/0", max_pixels=32 * 32)
    assert rgba.shape == (32, 32, 4) and rgba.dtype == np.uint8
    error = np.abs(rgba[..., :3].astype(int) - texture().astype(int))
    assert error.max() <= MAX_ERROR[codec], error.max()
    assert error.mean() <= MEAN_ERROR[codec], error.mean()
    assert (rgba[..., 3] == 255).all()  # no alpha in the file: opaque


@pytest.mark.parametrize("codec", CODECS)
def test_ktx2_quad_renders_the_png_quad(codec: str) -> None:
    _, png = _render("quad_png")
    scene, ktx2 = _render(f"quad_{codec}")
    assert scene.materials[0].textures["base_color"].image.mime == "image/ktx2"
    # the PNG quad shows the formula's texels exactly: the frame's geometry is as described
    np.testing.assert_array_equal(_srgb_codes(png.color[QUAD][..., :3]), texture())
    np.testing.assert_array_equal(png.color[..., 3], ktx2.color[..., 3])  # coverage
    assert (png.color[QUAD][..., 3] == 1).all() and png.color[..., 3].sum() == 32 * 32
    np.testing.assert_array_equal(png.depth, ktx2.depth)
    error = np.abs(_srgb_codes(ktx2.color[QUAD][..., :3]) - texture().astype(int))
    assert error.max() <= MAX_ERROR[codec], error.max()
    assert error.mean() <= MEAN_ERROR[codec], error.mean()


def test_a_client_that_reads_ktx2_uses_the_extension_source_over_the_fallback() -> None:
    # glTF KHR_texture_basisu: with the extension used but not required the core source is
    # the fallback for clients without it; we read KTX2, so the extension's image is the one
    blob = (FIXTURES / "quad_uastc_fallback.glb").read_bytes()
    doc = json.loads(blob[20 : 20 + int.from_bytes(blob[12:16], "little")])
    assert "KHR_texture_basisu" in doc["extensionsUsed"] and "extensionsRequired" not in doc
    assert doc["textures"][0]["source"] == 1 and doc["images"][1]["mimeType"] == "image/png"
    scene, fallback = _render("quad_uastc_fallback")
    image = scene.materials[0].textures["base_color"].image
    assert (image.name, image.mime) == ("/images/0", "image/ktx2")
    _, uastc = _render("quad_uastc")
    np.testing.assert_array_equal(fallback.color, uastc.color)
    # a fallback of another colour (flat black) would show: it does not
    black = np.zeros((32, 32, 3), np.uint8)
    from tests.test_gltf_builder import png_bytes

    doc = quad(
        [(_ktx2("uastc"), "image/ktx2"), (png_bytes(black), "image/png")],
        {"source": 1, "extensions": {"KHR_texture_basisu": {"source": 0}}},
        required=False,
    )
    np.testing.assert_array_equal(render(load_gltf(doc), SETTINGS).color, uastc.color)


def test_the_size_is_checked_before_the_payload_is_transcoded() -> None:
    # a header claiming 65536 × 65536 over a payload of garbage: the limit, not a decode error
    header = bytearray(_ktx2("uastc"))
    header[20:28] = (65536).to_bytes(4, "little") * 2
    header[80:] = b"\xff" * (len(header) - 80)
    with pytest.raises(LimitError) as error:
        load_gltf(quad([(bytes(header), "image/ktx2")], _basisu_texture(), required=True))
    assert error.value.errors[0]["loc"] == "/images/0"
    limits = Limits(max_texture_pixels=32 * 32 - 1)
    doc = quad([(_ktx2("etc1s"), "image/ktx2")], _basisu_texture(), required=True)
    with pytest.raises(LimitError) as error:
        load_gltf(doc, limits=limits)
    assert error.value.errors[0]["loc"] == "/images/0"


def _basisu_texture() -> dict:
    return {"extensions": {"KHR_texture_basisu": {"source": 0}}}


@pytest.mark.parametrize("codec", CODECS)
def test_truncated_and_damaged_ktx2_is_a_scene_error_naming_the_image(codec: str) -> None:
    # every truncation (by 7-byte steps) and 60 seeded trials of 1..8 bytes overwritten: each
    # is a SceneError at /images/0, or (damage the codec cannot see) a texture that decodes
    data = _ktx2(codec)
    for n in range(0, len(data), 7):
        with pytest.raises(SceneError) as error:
            decode_ktx2_rgba8(data[:n], name="/images/0", max_pixels=4096 * 4096)
        assert error.value.errors[0]["loc"] == "/images/0"
    rng = random.Random(11)
    for _ in range(60):
        copy = bytearray(data)
        for _ in range(rng.randint(1, 8)):
            copy[rng.randrange(len(copy))] = rng.randrange(256)
        try:
            rgba = decode_ktx2_rgba8(bytes(copy), name="/images/0", max_pixels=4096 * 4096)
        except (SceneError, LimitError) as error:
            assert error.errors[0]["loc"] == "/images/0"
        else:
            assert rgba.ndim == 3 and rgba.shape[2] == 4


def test_a_ktx2_array_or_cube_map_is_refused() -> None:
    data = bytearray(_ktx2("uastc"))
    data[32:36] = (6).to_bytes(4, "little")  # faceCount
    with pytest.raises(SceneError, match="one 2D image") as error:
        load_gltf(quad([(bytes(data), "image/ktx2")], _basisu_texture(), required=True))
    assert error.value.errors[0]["loc"] == "/images/0"


def test_a_ktx2_image_by_uri_is_read_from_the_uploaded_assets() -> None:
    glb_scene = load_scene_bytes((FIXTURES / "quad_uastc.glb").read_bytes(), "quad_uastc.glb")
    blob = (FIXTURES / "quad_uastc.glb").read_bytes()
    length = int.from_bytes(blob[12:16], "little")
    doc = json.loads(blob[20 : 20 + length])
    binary = blob[20 + length + 8 :]  # the BIN chunk's data
    doc["images"][0] = {"uri": "texture_uastc.ktx2"}  # the view stays, unreferenced
    doc["buffers"][0]["uri"] = "scene.bin"
    scene = load_gltf(doc, {"scene.bin": binary, "texture_uastc.ktx2": _ktx2("uastc")})
    image = scene.materials[0].textures["base_color"].image
    assert image.data == glb_scene.materials[0].textures["base_color"].image.data
    np.testing.assert_array_equal(render(scene, SETTINGS).color, render(glb_scene, SETTINGS).color)


def test_a_ktx2_that_is_not_basis_universal_is_refused() -> None:
    # vkFormat 37 (VK_FORMAT_R8G8B8A8_UNORM): a plain KTX2, not ETC1S / UASTC (glTF's
    # KHR_texture_basisu allows only those)
    data = bytearray(_ktx2("etc1s"))
    data[12:16] = (37).to_bytes(4, "little")
    with pytest.raises(SceneError, match="cannot decode the KTX2 texture") as error:
        decode_ktx2_rgba8(bytes(data), name="/images/0", max_pixels=32 * 32)
    assert error.value.errors[0]["loc"] == "/images/0"

"""Decoding, limits, errors and the texture cache; inputs built in the tests."""

from __future__ import annotations

import io
import struct
import zlib

import numpy as np
import OpenEXR
import pytest
from PIL import Image

from renderer.errors import LimitError, SceneError
from renderer.scene.model import TextureImage
from renderer.textures import (
    TextureCache,
    decode_radiance_hdr,
    decode_texture,
    sample_texture,
)


def png_bytes(array: np.ndarray, mode: str | None = None) -> bytes:
    buf = io.BytesIO()
    img = Image.fromarray(array)
    (img if mode is None else img.convert(mode)).save(buf, "PNG")
    return buf.getvalue()


def iec_srgb_to_linear(c: float) -> float:
    """IEC 61966-2-1 (independent scalar transcription)."""
    return c / 12.92 if c <= 0.04045 else ((c + 0.055) / 1.055) ** 2.4


def decode(data: bytes, srgb: bool = True, max_pixels: int = 1 << 24, name: str = "/images/0"):
    return decode_texture(TextureImage(data, name), srgb=srgb, max_pixels=max_pixels, cache=None)


def test_srgb_decode_matches_iec_formula_for_every_8_bit_value():
    grey = np.arange(256, dtype=np.uint8).reshape(16, 16)
    tex = decode(png_bytes(grey))
    expected = np.array([iec_srgb_to_linear(i / 255) for i in range(256)]).reshape(16, 16)
    for ch in range(3):
        np.testing.assert_allclose(tex.base[..., ch], expected, rtol=1e-6, atol=1e-7)
    np.testing.assert_array_equal(tex.base[..., 3], 1.0)
    linear = decode(png_bytes(grey), srgb=False)
    np.testing.assert_allclose(linear.base[..., 0], grey / 255.0, atol=1e-7)


def test_modes_expand_to_rgba_and_alpha_stays_linear():
    rgba = np.zeros((2, 3, 4), np.uint8)
    rgba[..., 0], rgba[..., 1], rgba[..., 2], rgba[..., 3] = 10, 128, 255, 64
    tex = decode(png_bytes(rgba))
    expected = [iec_srgb_to_linear(10 / 255), iec_srgb_to_linear(128 / 255), 1.0, 64 / 255]
    np.testing.assert_allclose(tex.base[0, 0], expected, rtol=1e-6)
    la = np.zeros((2, 2, 2), np.uint8)
    la[..., 0], la[..., 1] = 200, 100
    buf = io.BytesIO()
    Image.fromarray(la, "LA").save(buf, "PNG")
    out = decode(buf.getvalue(), srgb=False).base
    np.testing.assert_allclose(out[1, 1], [200 / 255] * 3 + [100 / 255], rtol=1e-6)
    pal = Image.new("P", (2, 1))
    pal.putpalette([255, 0, 0, 0, 0, 255])
    pal.putpixel((1, 0), 1)
    buf = io.BytesIO()
    pal.save(buf, "PNG")
    out = decode(buf.getvalue(), srgb=False).base
    np.testing.assert_allclose(out[0], [[1, 0, 0, 1], [0, 0, 1, 1]])
    rgb = np.full((3, 5, 3), 51, np.uint8)
    out = decode(png_bytes(rgb), srgb=False).base
    assert out.shape == (3, 5, 4)
    np.testing.assert_allclose(out[..., :3], 0.2, atol=1e-7)
    np.testing.assert_array_equal(out[..., 3], 1.0)


def test_sixteen_bit_grey_png_scales_by_65535():
    values = np.array([[0, 1000, 65535]], np.uint16)
    buf = io.BytesIO()
    Image.fromarray(values).save(buf, "PNG")
    out = decode(buf.getvalue(), srgb=False).base
    np.testing.assert_allclose(out[0, :, 0], values[0] / 65535.0, rtol=1e-6)


def test_jpeg_decodes_the_mime_is_ignored():
    img = np.full((8, 8, 3), 128, np.uint8)
    buf = io.BytesIO()
    Image.fromarray(img).save(buf, "JPEG", quality=95)
    tex = decode_texture(TextureImage(buf.getvalue(), "/images/1", mime="image/png"),
                         srgb=False, max_pixels=100, cache=None)  # fmt: skip
    np.testing.assert_allclose(tex.base[..., :3], 128 / 255, atol=2 / 255)


def exr_bytes(channels: dict) -> bytes:
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    buf = io.BytesIO()
    OpenEXR.File(header, {k: np.ascontiguousarray(v) for k, v in channels.items()}).write(buf)
    return buf.getvalue()


def test_exr_decodes_exact_linear_floats_without_srgb():
    r = np.array([[0.0, 1.5], [100.0, 0.25]], np.float32)
    g, b = r * 2, r * 3
    tex = decode(exr_bytes({"R": r, "G": g, "B": b}), srgb=True)
    np.testing.assert_array_equal(tex.base[..., 0], r)
    np.testing.assert_array_equal(tex.base[..., 2], b)
    np.testing.assert_array_equal(tex.base[..., 3], 1.0)
    grey = decode(exr_bytes({"Y": r}), srgb=False)
    np.testing.assert_array_equal(grey.base[..., 1], r)


def test_exr_over_the_pixel_limit_is_refused_from_the_header():
    data = exr_bytes({"R": np.zeros((10, 10), np.float32), "G": np.zeros((10, 10), np.float32),
                      "B": np.zeros((10, 10), np.float32)})  # fmt: skip
    with pytest.raises(LimitError) as err:
        decode(data, max_pixels=99, name="/images/3")
    assert err.value.errors[0]["loc"] == "/images/3"


def rgbe_encode(rgb: np.ndarray) -> np.ndarray:
    """Reference float → RGBE (Ward): e = ⌈log2 max⌉ + 128, m = ⌊v / 2^(e−136)⌋."""
    out = np.zeros(rgb.shape[:2] + (4,), np.uint8)
    for idx in np.ndindex(rgb.shape[:2]):
        v = float(rgb[idx].max())
        if v < 1e-32:
            continue
        mant, exp = np.frexp(v)  # v = mant · 2^exp, mant ∈ [0.5, 1)
        scale = 2.0 ** (8 - exp)
        out[idx][:3] = np.floor(rgb[idx] * scale).astype(np.uint8)
        out[idx][3] = exp + 128
    return out


def hdr_file(rgbe: np.ndarray, rle: bool) -> bytes:
    h, w = rgbe.shape[:2]
    body = bytearray()
    for row in rgbe:
        if not rle:
            body += row.tobytes()
            continue
        body += bytes([2, 2, w >> 8, w & 255])
        for ch in range(4):
            values = row[:, ch].tolist()
            i = 0
            while i < w:  # runs of ≥ 3 equal values, else literals (test-side encoder)
                j = i
                while j < w and values[j] == values[i] and j - i < 127:
                    j += 1
                if j - i >= 3:
                    body += bytes([128 + j - i, values[i]])
                    i = j
                    continue
                start = i
                while i < w and i - start < 128:
                    if i + 2 < w and values[i] == values[i + 1] == values[i + 2]:
                        break
                    i += 1
                body += bytes([i - start]) + bytes(values[start:i])
    head = f"#?RADIANCE\nFORMAT=32-bit_rle_rgbe\nEXPOSURE=1.0\n\n-Y {h} +X {w}\n".encode()
    return head + bytes(body)


@pytest.mark.parametrize("rle", [False, True])
def test_radiance_hdr_decodes_rgbe_by_formula(rle):
    rng = np.random.default_rng(5)
    rgb = rng.uniform(0, 40, (6, 20, 3))
    rgb[:, 5:14] = [1.0, 2.0, 0.5]  # runs for the RLE encoder
    rgb[2, 3] = 0.0
    rgbe = rgbe_encode(rgb)
    tex = decode(hdr_file(rgbe, rle), srgb=True)
    e = rgbe[..., 3].astype(np.float64)
    expected = np.where(e[..., None] == 0, 0.0,
                        (rgbe[..., :3] + 0.5) * 2.0 ** (e[..., None] - 136))  # fmt: skip
    np.testing.assert_allclose(tex.base[..., :3], expected, rtol=1e-6)
    # the shared exponent quantizes each channel to 1/256 of the pixel's largest channel
    error = np.abs(tex.base[..., :3] - rgb)
    assert (error <= rgb.max(axis=2, keepdims=True) / 128 + 1e-9).all()


def test_radiance_hdr_corrupt_and_limits():
    rgbe = rgbe_encode(np.ones((4, 16, 3)))
    good = hdr_file(rgbe, True)
    with pytest.raises(SceneError):
        decode_radiance_hdr(good[:-10], name="env", max_pixels=1000)
    with pytest.raises(LimitError):
        decode_radiance_hdr(good, name="env", max_pixels=10)
    with pytest.raises(SceneError):
        decode_radiance_hdr(b"#?RADIANCE\nFORMAT=32-bit_rle_xyze\n\n-Y 1 +X 1\n\0\0\0\0",
                            name="env", max_pixels=10)  # fmt: skip


def test_not_an_image_names_the_texture():
    with pytest.raises(SceneError) as err:
        decode(b"hello, this is text", name="/images/7")
    assert err.value.errors[0]["loc"] == "/images/7"
    truncated = png_bytes(np.zeros((32, 32, 3), np.uint8))[:60]
    with pytest.raises(SceneError) as err:
        decode(truncated, name="/images/8")
    assert err.value.errors[0]["loc"] == "/images/8"


def png_with_size(width: int, height: int) -> bytes:
    """A valid 1×1 PNG whose IHDR claims width × height (CRC fixed up)."""
    data = bytearray(png_bytes(np.zeros((1, 1, 3), np.uint8)))
    ihdr = 8 + 8  # signature, length + type
    struct.pack_into(">II", data, ihdr, width, height)
    crc = zlib.crc32(bytes(data[12 : ihdr + 13]))
    struct.pack_into(">I", data, ihdr + 13, crc)
    return bytes(data)


def test_decompression_bomb_and_over_limit_are_limit_errors_naming_the_texture():
    with pytest.raises(LimitError) as err:
        decode(png_with_size(40000, 40000), name="/images/2", max_pixels=1 << 40)
    assert err.value.errors[0]["loc"] == "/images/2"
    assert err.value.status == 413
    with pytest.raises(LimitError) as err:
        decode(png_with_size(5000, 5000), name="/textures/bricks", max_pixels=4096 * 4096)
    assert err.value.errors[0]["loc"] == "/textures/bricks"
    assert "/textures/bricks" in err.value.errors[0]["msg"]
    with pytest.raises(LimitError):
        decode(png_bytes(np.zeros((64, 64, 3), np.uint8)), max_pixels=1000)


def test_cache_builds_pyramid_and_sat_once_per_texture():
    cache = TextureCache(max_entries=4)
    data = png_bytes(np.random.default_rng(0).integers(0, 255, (16, 16, 3), dtype=np.uint8))
    first = decode_texture(TextureImage(data, "a"), srgb=True, max_pixels=1000, cache=cache)
    second = decode_texture(TextureImage(data, "b"), srgb=True, max_pixels=1000, cache=cache)
    assert second is first
    assert cache.info()["hits"] == 1 and cache.info()["misses"] == 1
    linear = decode_texture(TextureImage(data, "c"), srgb=False, max_pixels=1000, cache=cache)
    assert linear is not first  # the key includes srgb
    uv = np.full((10, 2), 0.3, np.float32)
    d = np.full((10, 2), 0.2, np.float32)
    for _ in range(3):  # three "frames"
        tex = decode_texture(TextureImage(data, "a"), srgb=True, max_pixels=1000, cache=cache)
        sample_texture(tex, uv, d, d, filter="trilinear")
        sample_texture(tex, uv, d, d, filter="summed_area")
    assert first.builds == {"pyramid": 1, "sat": 1}
    assert cache.info()["hits"] == 4
    # a cached texture is still checked against a smaller limit
    with pytest.raises(LimitError):
        decode_texture(TextureImage(data, "a"), srgb=True, max_pixels=100, cache=cache)


def test_cache_is_bounded():
    cache = TextureCache(max_entries=2)
    images = [png_bytes(np.full((4, 4, 3), i, np.uint8)) for i in range(3)]
    for data in images:
        decode_texture(TextureImage(data, "x"), srgb=True, max_pixels=100, cache=cache)
    assert cache.info()["entries"] == 2
    small = TextureCache(max_entries=10, max_bytes=1)
    for data in images:
        decode_texture(TextureImage(data, "x"), srgb=True, max_pixels=100, cache=small)
    assert small.info()["entries"] == 1  # the newest stays even when over the byte bound


def test_the_digest_is_remembered_per_image_and_follows_new_data():
    from renderer.textures.texture import _digest

    data = png_bytes(np.zeros((2, 2, 3), np.uint8))
    image = TextureImage(data, "x")
    first = _digest(image)
    assert _digest(image) is first
    image.data = png_bytes(np.ones((2, 2, 3), np.uint8))
    assert _digest(image) != first


def test_textures_pickle_for_worker_processes():
    import pickle

    from renderer.textures import Texture

    tex = Texture(np.random.default_rng(1).random((4, 6, 4)).astype(np.float32), "p")
    assert tex.pyramid.count == 3
    copy = pickle.loads(pickle.dumps(tex))
    assert copy.levels[1].shape == (2, 3, 4)
    uv = np.array([[0.3, 0.6]], np.float32)
    np.testing.assert_array_equal(sample_texture(copy, uv), sample_texture(tex, uv))
    assert copy.sat.table.shape == (5, 7, 4)

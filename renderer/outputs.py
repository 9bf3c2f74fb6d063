"""Writers: PNG (8-bit sRGB RGBA, 16-bit depth and labels) and EXR (float32 channels).

Same input, same bytes: encoders are deterministic (fixed compression, no timestamps).
"""

from __future__ import annotations

import io
import tempfile
from pathlib import Path

import numpy as np
from PIL import Image

from renderer.settings import RenderSettings

PNG_COMPRESS_LEVEL = 1
"""Pillow level 1: ~4× faster than 6 for ~15 % larger files (measured in shared/NOTES.md)."""

MEDIA_TYPES = {
    "png": "image/png", "exr": "image/x-exr", "depth_png": "image/png",
    "depth_exr": "image/x-exr",
}
OUTPUT_MEDIA_TYPES = {
    "color.png": "image/png", "image.exr": "image/x-exr", "depth.exr": "image/x-exr",
    "depth.png": "image/png", "label.png": "image/png", "normal.exr": "image/x-exr",
}


def linear_to_srgb(c: np.ndarray) -> np.ndarray:
    """IEC 61966-2-1 transfer curve on linear values in [0, 1]."""
    c = np.clip(c, 0.0, 1.0)
    return np.where(c <= 0.0031308, 12.92 * c, 1.055 * np.power(c, 1.0 / 2.4) - 0.055)


def _srgb_thresholds() -> np.ndarray:
    """(257,) float32 linear values where the rounded 8-bit sRGB code steps up: code k covers
    [t[k], t[k + 1]); t[0] = -inf, t[256] = +inf."""
    k = np.arange(1, 256, dtype=np.float64)
    s = (k - 0.5) / 255.0
    lin = np.where(s <= 0.04045, s / 12.92, ((s + 0.055) / 1.055) ** 2.4)
    t = np.concatenate([[-np.inf], lin, [np.inf]]).astype(np.float32)
    # Float32 rounding of a threshold must not move a value across it: nudge each threshold to
    # the smallest float32 whose code by the formula (in float64) is k.
    for i in range(1, 256):
        while i > 0 and _srgb_code(np.float32(t[i])) < i:
            t[i] = np.nextafter(t[i], np.float32(np.inf))
        while _srgb_code(np.nextafter(t[i], np.float32(-np.inf))) >= i:
            t[i] = np.nextafter(t[i], np.float32(-np.inf))
    return t


def _srgb_code(c: np.float32) -> int:
    return int(np.rint(linear_to_srgb(np.float64(c)) * 255.0))


_SRGB_T = _srgb_thresholds()
_LUT_SIZE = 1 << 16
_SRGB_LUT = np.searchsorted(_SRGB_T, (np.arange(_LUT_SIZE, dtype=np.float64) / (_LUT_SIZE - 1))
                            .astype(np.float32), side="right").astype(np.int16) - 1


def encode_srgb8(linear: np.ndarray) -> np.ndarray:
    """Linear values → uint8 sRGB codes, exactly round(255 · srgb(clip(c, 0, 1))): a 64k-entry
    table gives the code to within one, and the two neighbouring thresholds correct it."""
    c = np.clip(linear.astype(np.float32, copy=False), 0.0, 1.0)
    code = _SRGB_LUT[(c * np.float32(_LUT_SIZE - 1)).astype(np.int32)].astype(np.int16)
    code += c >= _SRGB_T[np.minimum(code + 1, 256)]
    code -= c < _SRGB_T[code]
    return code.astype(np.uint8)


def color_to_rgba8(color: np.ndarray, color_space: str = "srgb") -> np.ndarray:
    """(H, W, 4) premultiplied linear float → (H, W, 4) uint8 straight-alpha RGBA."""
    alpha = color[..., 3]
    out = np.empty(color.shape, np.uint8)
    rgb = color[..., :3]
    if not np.all(alpha == 1.0):
        rgb = np.where(alpha[..., None] > 0, rgb / np.where(alpha > 0, alpha, 1.0)[..., None],
                       0.0)
    if color_space == "srgb":
        out[..., :3] = encode_srgb8(rgb)
    else:
        out[..., :3] = np.rint(np.clip(rgb, 0, 1) * 255.0)
    out[..., 3] = np.rint(np.clip(alpha, 0, 1) * 255.0)
    return out


def encode_png(array: np.ndarray) -> bytes:
    """PNG bytes of an (H, W, C) uint8 or (H, W) uint16/uint8 array."""
    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(array)).save(buf, format="PNG",
                                                      compress_level=PNG_COMPRESS_LEVEL)
    return buf.getvalue()


def depth_to_mm16(depth: np.ndarray) -> np.ndarray:
    """(H, W) depth in scene units (metres) → uint16 millimetres; 0 where empty or > 65.535 m."""
    mm = np.rint(np.where(np.isfinite(depth), depth, 0.0) * 1000.0)
    return np.where((mm > 65535) | (mm < 0), 0, mm).astype(np.uint16)


def encode_exr(channels: dict[str, np.ndarray]) -> bytes:
    """EXR bytes (ZIP compression) of float32 (H, W) channels, written by the OpenEXR bindings."""
    import OpenEXR

    prepared = {name: np.ascontiguousarray(v, dtype=np.float32) for name, v in channels.items()}
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "out.exr"
        OpenEXR.File(header, dict(prepared)).write(str(path))
        return path.read_bytes()


def encode_output(result, name: str, settings: RenderSettings) -> bytes:  # noqa: ANN001
    """Bytes of one named output (API.md "Outputs") of a RenderResult."""
    if name == "color.png":
        return encode_png(color_to_rgba8(result.color, settings.color_space))
    if name == "depth.png":
        return encode_png(depth_to_mm16(result.depth))
    if name == "label.png":
        return encode_png(np.clip(result.labels, 0, 65535).astype(np.uint16))
    if name == "depth.exr":
        return encode_exr({"Z": result.depth})
    if name == "image.exr":
        c = result.color
        return encode_exr({"R": c[..., 0], "G": c[..., 1], "B": c[..., 2], "A": c[..., 3],
                           "Z": result.depth})
    if name == "normal.exr":
        n = result.normals
        return encode_exr({"N.X": n[..., 0], "N.Y": n[..., 1], "N.Z": n[..., 2]})
    raise ValueError(f"unknown output {name!r}")


FORMAT_OUTPUTS = {"png": "color.png", "exr": "image.exr", "depth_png": "depth.png",
                  "depth_exr": "depth.exr"}


def encode_format(result, settings: RenderSettings) -> tuple[bytes, str]:  # noqa: ANN001
    """The body of ``POST /v1/render``: bytes and media type for ``settings.format``."""
    return encode_output(result, FORMAT_OUTPUTS[settings.format], settings), MEDIA_TYPES[
        settings.format]

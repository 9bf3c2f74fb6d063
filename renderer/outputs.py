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


def color_to_rgba8(color: np.ndarray, color_space: str = "srgb") -> np.ndarray:
    """(H, W, 4) premultiplied linear float → (H, W, 4) uint8 straight-alpha RGBA."""
    alpha = color[..., 3:4]
    rgb = np.where(alpha > 0, color[..., :3] / np.where(alpha > 0, alpha, 1.0), 0.0)
    if color_space == "srgb":
        rgb = linear_to_srgb(rgb)
    out = np.concatenate([np.clip(rgb, 0, 1), np.clip(alpha, 0, 1)], axis=-1)
    return np.rint(out * 255.0).astype(np.uint8)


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

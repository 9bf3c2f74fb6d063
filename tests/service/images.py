"""Decoding the service's outputs independently of the renderer (Pillow, OpenEXR)."""

from __future__ import annotations

import io

import numpy as np
import OpenEXR
from PIL import Image


def png(data: bytes) -> np.ndarray:
    """PNG bytes → array as stored: (H, W, C) uint8 or (H, W) uint16 for 16-bit grey."""
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    image = Image.open(io.BytesIO(data))
    return np.array(image)


def png_mode(data: bytes) -> str:
    return Image.open(io.BytesIO(data)).mode


def exr(data: bytes) -> dict[str, np.ndarray]:
    """EXR bytes → {channel name: (H, W) float32}."""
    assert data[:4] == b"\x76\x2f\x31\x01"
    with OpenEXR.File(io.BytesIO(data), separate_channels=True) as f:
        return {name: np.array(ch.pixels, np.float32) for name, ch in f.channels().items()}


def tiff(data: bytes) -> np.ndarray:
    image = Image.open(io.BytesIO(data))
    assert image.format == "TIFF"
    return np.array(image)

"""Decoded textures: the base image, its box-filtered mip pyramid and summed-area table, cached.

A :class:`Texture` is built once per distinct image (keyed by the SHA-256 of the encoded bytes
and the sRGB flag) and kept in a bounded LRU (:data:`TEXTURE_CACHE`), so a texture used by
many frames, materials or requests of one worker process is decoded, mip-mapped and
summed-area-tabled once. The pyramid and the table are built lazily, on first use, under a
per-texture lock.
"""

from __future__ import annotations

import base64
import binascii
import contextlib
import hashlib
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from renderer.errors import LimitError, SettingsError, loc_path
from renderer.lru import BoundedLRU
from renderer.scene.model import TextureImage
from renderer.textures.images import decode_image_rgba

SAT_MAX_TEXELS = 1 << 22
"""The summed-area table is float64 RGBA (32 bytes per texel, 128 MiB at 2048²). For larger
textures it is built on the first mip level with at most this many texels."""


@dataclass(frozen=True)
class MipPyramid:
    """All mip levels in one flat array, so one gather can read texels of per-pixel levels.

    Attributes:
        texels: (T, 4) float32, level after level, each row-major.
        offsets: (L,) int64 index of each level's first texel in ``texels``.
        widths, heights: (L,) int32 level sizes (level k: max(1, W >> k) × max(1, H >> k)).
    """

    texels: np.ndarray
    offsets: np.ndarray
    widths: np.ndarray
    heights: np.ndarray

    @property
    def nbytes(self) -> int:
        return self.texels.nbytes

    @property
    def offsets32(self) -> np.ndarray:
        """``offsets`` as int32 (every pyramid here has fewer than 2³¹ texels)."""
        return self.offsets.astype(np.int32)

    @property
    def count(self) -> int:
        return int(self.offsets.shape[0])

    def level(self, k: int) -> np.ndarray:
        """Level k as an (h, w, 4) view."""
        h, w = int(self.heights[k]), int(self.widths[k])
        start = int(self.offsets[k])
        return self.texels[start : start + h * w].reshape(h, w, 4)


@dataclass(frozen=True)
class SummedAreaTable:
    """Crow's summed-area table of one mip level.

    Attributes:
        table: (h + 1, w + 1, 4) float64; ``table[y, x]`` = sum of texels [0, y) × [0, x)
            (row 0 and column 0 are zero). float64 keeps box sums exact to ~1e-16 relative.
        level: which mip level it tabulates (0 unless the texture exceeds SAT_MAX_TEXELS).
        width, height: that level's size in texels.
    """

    table: np.ndarray
    level: int
    width: int
    height: int


def downsample_box(img: np.ndarray) -> np.ndarray:
    """One mip step: (h, w, C) → (max(1, h // 2), max(1, w // 2), C), area-weighted box filter.

    Even sizes average texel pairs. Odd sizes n = 2m + 1 → m use the exact area weights of each
    output texel's footprint (n/m input texels): output j = ((m − j)·a[2j] + m·a[2j+1] +
    (j + 1)·a[2j+2]) / n, so every input texel contributes the same total weight (no texel is
    dropped, the mean is preserved).
    """
    out = img
    for axis in (0, 1):
        out = _downsample_axis(out, axis)
    return out


def _downsample_axis(a: np.ndarray, axis: int) -> np.ndarray:
    n = a.shape[axis]
    if n == 1:
        return a
    a = np.moveaxis(a, axis, 0)
    if n % 2 == 0:
        res = (a[0::2] + a[1::2]) * np.float32(0.5)
    else:
        m = n // 2
        j = np.arange(m, dtype=np.float32)
        shape = (m,) + (1,) * (a.ndim - 1)
        w0 = ((m - j) / n).reshape(shape)
        w1 = np.float32(m / n)
        w2 = ((j + 1) / n).reshape(shape)
        res = a[0 : 2 * m : 2] * w0 + a[1 : 2 * m : 2] * w1 + a[2 : 2 * m + 1 : 2] * w2
    return np.ascontiguousarray(np.moveaxis(res.astype(np.float32), 0, axis))


def build_pyramid(base: np.ndarray) -> MipPyramid:
    """The full mip chain of ``base`` (h, w, 4) float32 down to 1 × 1, as a :class:`MipPyramid`."""
    levels = [np.ascontiguousarray(base, np.float32)]
    while levels[-1].shape[0] > 1 or levels[-1].shape[1] > 1:
        levels.append(downsample_box(levels[-1]))
    sizes = np.array([lv.shape[0] * lv.shape[1] for lv in levels], np.int64)
    offsets = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)
    texels = np.empty((int(sizes.sum()), 4), np.float32)
    for lv, start, size in zip(levels, offsets, sizes, strict=True):
        texels[start : start + size] = lv.reshape(-1, 4)
    return MipPyramid(
        texels=texels,
        offsets=offsets,
        widths=np.array([lv.shape[1] for lv in levels], np.int32),
        heights=np.array([lv.shape[0] for lv in levels], np.int32),
    )


def build_sat(level: np.ndarray, level_index: int = 0) -> SummedAreaTable:
    """Summed-area table of an (h, w, 4) image (float64 cumulative sums with a zero border)."""
    h, w = level.shape[:2]
    table = np.zeros((h + 1, w + 1, 4), np.float64)
    np.cumsum(level, axis=0, dtype=np.float64, out=table[1:, 1:])
    np.cumsum(table[1:, 1:], axis=1, out=table[1:, 1:])
    return SummedAreaTable(table=table, level=level_index, width=w, height=h)


class Texture:
    """A decoded texture: linear float32 RGBA, with lazily built pyramid and SAT.

    Attributes:
        name: where the image came from (for messages).
        width, height: level-0 size in texels.
        pyramid: the :class:`MipPyramid` (built on first access, once).
        levels: the mip levels as a list of (h, w, 4) float32 views into ``pyramid``.
        sat: the :class:`SummedAreaTable` (built on first access, once).
    """

    def __init__(self, rgba: np.ndarray, name: str = ""):
        if rgba.ndim != 3 or rgba.shape[2] != 4:
            raise ValueError(f"texture data must be (H, W, 4), got {rgba.shape}")
        self.name = name
        self.height, self.width = int(rgba.shape[0]), int(rgba.shape[1])
        self._base: np.ndarray | None = np.ascontiguousarray(rgba, np.float32)
        self._pyramid: MipPyramid | None = None
        self._sat: SummedAreaTable | None = None
        self._derived: dict[str, Any] = {}
        self._lock = threading.Lock()
        self.builds = {"pyramid": 0, "sat": 0}

    def __getstate__(self) -> dict:
        """Pickles without the lock (textures may travel to worker processes)."""
        state = self.__dict__.copy()
        del state["_lock"]
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self.__dict__.setdefault("_derived", {})
        self._lock = threading.Lock()

    @property
    def base(self) -> np.ndarray:
        """Level 0, (H, W, 4) float32."""
        if self._pyramid is not None:
            return self._pyramid.level(0)
        assert self._base is not None
        return self._base

    @property
    def pyramid(self) -> MipPyramid:
        if self._pyramid is None:
            with self._lock:
                if self._pyramid is None:
                    self._pyramid = build_pyramid(self.base)
                    self._base = None  # level 0 now lives in the pyramid
                    self.builds["pyramid"] += 1
        return self._pyramid

    @property
    def levels(self) -> list[np.ndarray]:
        pyr = self.pyramid
        return [pyr.level(k) for k in range(pyr.count)]

    @property
    def sat(self) -> SummedAreaTable:
        if self._sat is None:
            pyr = self.pyramid
            with self._lock:
                if self._sat is None:
                    k = 0
                    while int(pyr.widths[k]) * int(pyr.heights[k]) > SAT_MAX_TEXELS:
                        k += 1
                    self._sat = build_sat(pyr.level(k), k)
                    self.builds["sat"] += 1
        return self._sat

    def derived(self, name: str, build: Callable[[Texture], Any]) -> Any:
        """A table computed from this texture once by ``build(self)`` (an environment's
        image-based-lighting tables), kept with it, and counted in :attr:`nbytes`, for as
        long as the texture is (so a cached texture's tables are cached with it)."""
        value = self._derived.get(name)
        if value is None:
            with self._lock:
                value = self._derived.get(name)
            if value is None:
                built = build(self)  # outside the lock: build reads the pyramid
                with self._lock:
                    value = self._derived.setdefault(name, built)
                    if value is built:
                        self.builds[name] = self.builds.get(name, 0) + 1
        return value

    @property
    def nbytes(self) -> int:
        """Bytes held now (base or pyramid, plus the SAT and derived tables if built)."""
        total = self._pyramid.nbytes if self._pyramid is not None else 0
        if self._base is not None:
            total += self._base.nbytes
        if self._sat is not None:
            total += self._sat.table.nbytes
        total += sum(int(getattr(v, "nbytes", 0)) for v in self._derived.values())
        return total

    def __repr__(self) -> str:
        return f"Texture({self.name!r}, {self.width}×{self.height})"


TEXTURE_CACHE_BYTES = 1 << 30
"""The default bound of a process's decoded textures (the service's
``RENDER_TEXTURE_CACHE_BYTES``): DamagedHelmet's five 2048² textures hold 0.43 GB as float32
RGBA pyramids, so a budget under that decodes them again for every frame."""


class TextureCache(BoundedLRU[tuple[bytes, bool], Texture]):
    """The LRU of decoded textures by (content hash, srgb), bounded by entries and by bytes held.

    The byte count is re-measured on each access (pyramids and SATs grow textures lazily);
    least recently used entries are dropped while over ``max_bytes`` (the most recent entry
    always stays, so one oversized texture still works).
    """

    def __init__(self, max_entries: int = 64, max_bytes: int = TEXTURE_CACHE_BYTES):
        super().__init__(
            lambda tex: tex.nbytes,
            keep_oversized=True,
            max_entries=max_entries,
            max_bytes=max_bytes,
        )


TEXTURE_CACHE = TextureCache()
"""The process-wide cache used by :func:`decode_texture` (each worker process has its own)."""


def texture_key(data: bytes, srgb: bool) -> tuple[bytes, bool]:
    """The cache key of an encoded image: (SHA-256 of the bytes, srgb)."""
    return hashlib.sha256(data).digest(), bool(srgb)


def _digest(image: TextureImage) -> bytes:
    """SHA-256 of ``image.data``, remembered on the image so repeated frames hash once."""
    memo = getattr(image, "_render_digest", None)
    if memo is not None and memo[0] is image.data:
        return memo[1]
    digest = hashlib.sha256(image.data).digest()
    with contextlib.suppress(AttributeError):  # a slotted image type: hash each time
        image._render_digest = (image.data, digest)  # type: ignore[attr-defined]
    return digest


def decode_texture(
    image: TextureImage,
    *,
    srgb: bool,
    max_pixels: int,
    cache: TextureCache | None = TEXTURE_CACHE,
) -> Texture:
    """The decoded texture of ``image``, from the cache when the same bytes were seen before.

    Args:
        image: the encoded image (its ``mime`` is ignored: the bytes are sniffed).
        srgb: decode colour channels with the sRGB curve (colour textures: base colour,
            emissive); False for data (normal, metallic-roughness, occlusion, bump maps).
        max_pixels: the largest width × height accepted (``Limits.max_texture_pixels``).
        cache: the LRU to use (None: decode afresh, uncached).
    Raises:
        SceneError (loc = ``image.name``): not an image, or corrupt.
        LimitError (loc = ``image.name``): over ``max_pixels`` or a decompression bomb.
    """
    key = (_digest(image), bool(srgb))
    tex = cache.get(key) if cache is not None else None
    if tex is not None:
        if tex.width * tex.height > max_pixels:
            raise LimitError(
                image.name,
                f"texture {image.name} is {tex.width}×{tex.height} = "
                f"{tex.width * tex.height} pixels > {max_pixels}",
            )
        return tex
    rgba = decode_image_rgba(image.data, name=image.name, srgb=srgb, max_pixels=max_pixels)
    tex = Texture(rgba, name=image.name)
    return cache.put(key, tex) if cache is not None else tex


def decode_settings_image(
    text: str,
    name: str,
    *,
    srgb: bool,
    max_pixels: int,
    cache: TextureCache | None = TEXTURE_CACHE,
) -> Texture:
    """The decoded texture of an image given in the settings as base64 text (optionally a
    ``data:`` URI), as the environment map, the toon ramp and the tonal art maps are.

    Args:
        text: base64 of a PNG, JPEG, WebP, EXR or HDR file.
        name: the setting's dotted path (``settings.toon.ramp``): the errors' location.
        srgb, max_pixels, cache: as :func:`decode_texture`.
    Raises:
        SettingsError (loc = ``name``): text that is not base64.
        SceneError / LimitError (loc = ``name``): not an image, corrupt, too many pixels.
    """
    body = text.strip()
    if body.startswith("data:"):
        body = body.split(",", 1)[-1]
    try:
        data = base64.b64decode(body, validate=True)
    except (binascii.Error, ValueError):
        raise SettingsError(loc_path(name), "not valid base64") from None
    return decode_texture(TextureImage(data, name), srgb=srgb, max_pixels=max_pixels, cache=cache)

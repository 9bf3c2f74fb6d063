"""Writers: PNG (8-bit sRGB RGBA, 16-bit depth and labels) and EXR (float32 channels).

Same input, same bytes: encoders are deterministic (fixed compression, no timestamps).
"""

from __future__ import annotations

import struct
import tempfile
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
from isal import isal_zlib

from renderer.kernels import KERNEL_LOCK, prefers_serial, resolve_kernels, serial_kernels
from renderer.settings import RenderSettings

PNG_COMPRESS_LEVEL = 1
"""Deflate level 1 of ISA-L (``isal``, Intel's deflate): on a 256² RGBA frame 0.17 ms
against zlib level 1's 1.07 ms, for a 6 % smaller file (BENCHMARKS.md, "PNG encoding")."""

MEDIA_TYPES = {
    "png": "image/png",
    "exr": "image/x-exr",
    "depth_png": "image/png",
    "depth_exr": "image/x-exr",
}
OUTPUT_MEDIA_TYPES = {
    "color.png": "image/png",
    "image.exr": "image/x-exr",
    "depth.exr": "image/x-exr",
    "depth.png": "image/png",
    "label.png": "image/png",
    "normal.exr": "image/x-exr",
}


def linear_to_srgb(c: np.ndarray) -> np.ndarray:
    """IEC 61966-2-1 transfer curve on linear values in [0, 1]."""
    c = np.clip(c, 0.0, 1.0)
    return np.where(c <= 0.0031308, 12.92 * c, 1.055 * np.power(c, 1.0 / 2.4) - 0.055)


def _srgb_codes(c: np.ndarray) -> np.ndarray:
    """round(255 · srgb(c)) by the formula, in float64: (N,) int16."""
    return np.rint(linear_to_srgb(c.astype(np.float64)) * 255.0).astype(np.int16)


SRGB_BIN_SHIFT = 16
"""The sRGB table's bins are float32 bit patterns ``>> SRGB_BIN_SHIFT``: 16 257 bins (32 KB
of codes, 64 KB of thresholds: they stay in cache), the coarsest bins in which no bin
straddles two code steps (the closest steps are about 90 000 float32 values apart)."""


def _srgb_table() -> tuple[np.ndarray, np.ndarray]:
    """A table indexed by a float32's bit pattern ``>> SRGB_BIN_SHIFT`` (for values in [0, 1]
    the pattern orders like the value): each bin's sRGB code, with bit 8 set where the bin
    straddles a code step, and for those bins the smallest float32 of the upper code."""
    low_bits = (1 << SRGB_BIN_SHIFT) - 1
    bins = np.arange((0x3F800000 >> SRGB_BIN_SHIFT) + 1, dtype=np.uint32)
    lo = (bins << SRGB_BIN_SHIFT).view(np.float32)
    hi = ((bins << SRGB_BIN_SHIFT) | low_bits).view(np.float32)
    hi = np.minimum(hi, np.float32(1.0))
    code_lo, code_hi = _srgb_codes(lo), _srgb_codes(hi)
    assert int((code_hi - code_lo).max()) <= 1, "a bin straddles two code steps"
    step = np.flatnonzero(code_hi != code_lo)
    threshold = np.full(bins.size, np.inf, np.float32)
    for b in step:  # ~255 bins: find the first float32 of the upper code by bisection
        a, z = int(b) << SRGB_BIN_SHIFT, (int(b) << SRGB_BIN_SHIFT) | low_bits
        target = code_lo[b] + 1
        while a < z:
            m = (a + z) // 2
            if _srgb_codes(np.array([m], np.uint32).view(np.float32))[0] >= target:
                z = m
            else:
                a = m + 1
        threshold[b] = np.array([a], np.uint32).view(np.float32)[0]
    table = code_lo.copy()
    table[step] |= 0x100
    return table, threshold


_SRGB_TABLE, _SRGB_STEP = _srgb_table()


def encode_srgb8(linear: np.ndarray) -> np.ndarray:
    """Linear values → uint8 sRGB codes, exactly round(255 · srgb(clip(c, 0, 1))): one table
    lookup on the float's top bits, and a comparison in the few bins that straddle a step."""
    c = np.ascontiguousarray(np.clip(linear.astype(np.float32, copy=False), 0.0, 1.0))
    bits = (c.view(np.uint32) & np.uint32(0x7FFFFFFF)) >> SRGB_BIN_SHIFT  # -0.0 is 0.0
    entry = _SRGB_TABLE[np.minimum(bits, _SRGB_TABLE.size - 1)]  # NaN: 255
    code = (entry & 0xFF).astype(np.uint8)
    straddle = np.flatnonzero(entry.reshape(-1) >= 0x100)
    if straddle.size:
        flat_c, flat_code = c.reshape(-1), code.reshape(-1)
        bins = flat_c[straddle].view(np.uint32) >> SRGB_BIN_SHIFT
        flat_code[straddle] += (flat_c[straddle] >= _SRGB_STEP[bins]).astype(np.uint8)
    return code


def color_to_rgba8(
    color: np.ndarray, color_space: str = "srgb", kernels: str | None = None
) -> np.ndarray:
    """(H, W, 4) premultiplied linear float → (H, W, 4) uint8 straight-alpha RGBA (big images
    in two threads, one half of the rows each; the numba kernel runs rows in parallel, or its
    serial twin for a small image or one kernel thread)."""
    if resolve_kernels(kernels) == "numba":
        from renderer import output_kernels  # numba: only where colour is converted

        out = np.empty(color.shape, np.uint8)
        color = np.ascontiguousarray(color, np.float32)
        # one parallel region at a time per process; a small image or one kernel thread: the
        # serial twin (renderer.kernels.prefers_serial)
        with KERNEL_LOCK, serial_kernels(prefers_serial(color.shape[0] * color.shape[1])):
            output_kernels.rgba8_kernel(
                color,
                color.view(np.uint32),
                color_space == "srgb",
                _SRGB_TABLE,
                _SRGB_STEP,
                SRGB_BIN_SHIFT,
                np.empty(color.shape[0], np.float32),
                out,
            )
        return out
    h = color.shape[0]
    if color.shape[0] * color.shape[1] >= PARALLEL_ENCODE_PIXELS and h >= 2:
        mid = h // 2
        top = _encoder_pool().submit(_color_to_rgba8, color[:mid], color_space)
        bottom = _color_to_rgba8(color[mid:], color_space)
        return np.concatenate([top.result(), bottom])
    return _color_to_rgba8(color, color_space)


def tone_mapped(color: np.ndarray, exposure: float, tone_mapping: str) -> np.ndarray:
    """The 8-bit outputs' colour (README "Exposure and tone mapping"): (H, W, 4) premultiplied
    linear RGBA whose straight colour is × 2^exposure, then through ``tone_mapping`` (``none``,
    ``khr_pbr_neutral``, ``aces``; resolved, not ``auto``); ``color`` itself when neither
    changes anything. One compiled kernel (renderer.output_kernels), rows in parallel (its
    serial twin for a small image or one kernel thread)."""
    if exposure == 0 and tone_mapping == "none":
        return color
    from renderer import output_kernels

    kinds = {
        "none": output_kernels.TONE_NONE,
        "khr_pbr_neutral": output_kernels.TONE_KHR_PBR_NEUTRAL,
        "aces": output_kernels.TONE_ACES,
    }
    color = np.ascontiguousarray(color, np.float32)
    out = np.empty_like(color)
    with KERNEL_LOCK, serial_kernels(prefers_serial(color.shape[0] * color.shape[1])):
        output_kernels.tone_map_kernel(color, np.float32(2.0**exposure), kinds[tone_mapping], out)
    return out


def display_color(result, settings: RenderSettings) -> np.ndarray:  # noqa: ANN001
    """A RenderResult's colour as the 8-bit outputs encode it: exposure and the frame's tone
    mapping (``result.stats["tone_mapping"]``, ``auto`` resolved by the render) applied."""
    tone = settings.tone_mapping
    if tone == "auto":
        tone = result.stats.get("tone_mapping", "none")
    return tone_mapped(result.color, settings.exposure, tone)


def _color_to_rgba8(color: np.ndarray, color_space: str) -> np.ndarray:
    alpha = color[..., 3]
    out = np.empty(color.shape, np.uint8)
    rgb = color[..., :3]
    flat_a = alpha.reshape(-1)
    partial = np.flatnonzero((flat_a > 0) & (flat_a < 1))
    if partial.size:
        # Un-premultiply where coverage is partial; nothing to divide where it is 1, and a
        # premultiplied colour is already 0 where alpha is.
        rgb = np.ascontiguousarray(rgb)
        flat_rgb = rgb.reshape(-1, 3)
        flat_rgb[partial] /= flat_a[partial, None]
    if color_space == "srgb":
        out[..., :3] = encode_srgb8(rgb)
    else:
        out[..., :3] = np.rint(np.clip(rgb, 0, 1) * 255.0)
    out[..., 3] = np.rint(np.clip(alpha, 0, 1) * 255.0)
    return out


PNG_COLOR_TYPES = {1: 0, 2: 4, 3: 2, 4: 6}  # channels → grey, grey+alpha, RGB, RGBA


def _png_chunk(kind: bytes, data: bytes) -> bytes:
    return (
        struct.pack(">I", len(data))
        + kind
        + data
        + struct.pack(">I", isal_zlib.crc32(kind + data) & 0xFFFFFFFF)
    )


PARALLEL_ENCODE_PIXELS = 1 << 18
"""Images at least this large are converted and compressed in two threads (numpy and ISA-L
release the GIL): one half of the rows each."""
_ENCODER_POOL: ThreadPoolExecutor | None = None


def _encoder_pool() -> ThreadPoolExecutor:
    global _ENCODER_POOL
    if _ENCODER_POOL is None:
        _ENCODER_POOL = ThreadPoolExecutor(max_workers=2, thread_name_prefix="encode")
    return _ENCODER_POOL


def _png_rows(a: np.ndarray) -> tuple[np.ndarray, int, int, int]:
    """(H, W, C) uint8 or (H, W) uint8/uint16 → rows (H, W·bpp) uint8, bit depth, channels,
    bytes per pixel."""
    if a.ndim == 2:
        a = a[..., None]
    if a.dtype == np.uint16:
        if a.shape[2] != 1:
            raise ValueError("16-bit PNGs are grey only here")
        rows = np.ascontiguousarray(a.astype(">u2")).view(np.uint8).reshape(a.shape[0], -1)
        return rows, 16, 1, 2
    if a.dtype == np.uint8:
        return np.ascontiguousarray(a).reshape(a.shape[0], -1), 8, a.shape[2], a.shape[2]
    raise ValueError(f"PNG needs uint8 or uint16 data, not {a.dtype}")


def _filter_sub(rows: np.ndarray, bpp: int) -> np.ndarray:
    """PNG scanlines with filter type Sub: each byte minus the byte bpp to its left (mod 256)."""
    h, n = rows.shape
    raw = np.empty((h, n + 1), np.uint8)
    raw[:, 0] = 1
    raw[:, 1 : bpp + 1] = rows[:, :bpp]
    np.subtract(rows[:, bpp:], rows[:, :-bpp], out=raw[:, bpp + 1 :])
    return raw


def _deflate_part(raw: np.ndarray, last: bool) -> bytes:
    """A raw deflate segment; non-final segments end on a full flush (byte-aligned, no shared
    history), so segments compressed independently concatenate into one valid stream."""
    c = isal_zlib.compressobj(PNG_COMPRESS_LEVEL, isal_zlib.DEFLATED, -15)
    return c.compress(raw) + c.flush(isal_zlib.Z_FINISH if last else isal_zlib.Z_FULL_FLUSH)


def encode_png(array: np.ndarray) -> bytes:
    """PNG bytes of an (H, W, C) uint8 (C = 1 to 4) or (H, W) uint8/uint16 array.

    Every row uses PNG's "Sub" filter (a numpy subtraction) and ISA-L's deflate at level 1
    (the zlib format at several times zlib's speed); big images are filtered and compressed
    as two halves in two threads, concatenated into one zlib stream as pigz does.
    Deterministic: the same array gives the same bytes.
    """
    rows, depth, channels, bpp = _png_rows(array)
    h = rows.shape[0]
    if rows.size >= PARALLEL_ENCODE_PIXELS * 3 and h >= 2:
        mid = h // 2
        pool = _encoder_pool()
        top = pool.submit(_filter_sub, rows[:mid], bpp)
        low = _filter_sub(rows[mid:], bpp)
        high = top.result()
        head = pool.submit(_deflate_part, high, False)
        tail = _deflate_part(low, True)
        body = head.result() + tail
        checksum = isal_zlib.adler32(low, isal_zlib.adler32(high))
        stream = b"\x78\x01" + body + struct.pack(">I", checksum & 0xFFFFFFFF)
    else:
        stream = isal_zlib.compress(_filter_sub(rows, bpp), PNG_COMPRESS_LEVEL)
    header = struct.pack(
        ">IIBBBBB", rows.shape[1] // bpp, h, depth, PNG_COLOR_TYPES[channels], 0, 0, 0
    )
    return b"".join(
        [
            b"\x89PNG\r\n\x1a\n",
            _png_chunk(b"IHDR", header),
            _png_chunk(b"IDAT", stream),
            _png_chunk(b"IEND", b""),
        ]
    )


DEPTH_PNG_MAX = 65535
"""The largest count of depth.png; 0 means "no surface"."""


def depth_to_counts16(depth: np.ndarray, depth_scale: float = 0.001) -> np.ndarray:
    """(H, W) depth in scene units (metres) → uint16 counts of ``depth_scale`` metres (default
    millimetres): 0 where nothing is, DEPTH_PNG_MAX (saturated) for depths beyond its range."""
    finite = np.isfinite(depth)
    counts = np.rint(np.where(finite, depth, 0.0) / depth_scale)
    counts = np.clip(counts, 0, DEPTH_PNG_MAX)
    return np.where(finite, counts, 0).astype(np.uint16)


def output_warnings(result, names: Sequence[str], settings: RenderSettings) -> list[str]:  # noqa: ANN001
    """What the outputs ``names`` of a RenderResult lose, as warnings (the response's
    ``X-Render-Warnings``, a job's ``stats.warnings``): depth.png pixels beyond its range."""
    warnings = []
    if "depth.png" in names:
        far = DEPTH_PNG_MAX * settings.depth_scale
        depth = result.depth
        beyond = int(
            np.count_nonzero(np.isfinite(depth) & (depth > far + 0.5 * settings.depth_scale))
        )
        if beyond:
            warnings.append(
                f"depth.png: depths beyond {far:g} m ({DEPTH_PNG_MAX} × depth_scale"
                f" {settings.depth_scale:g} m) saturate at {DEPTH_PNG_MAX}; a larger"
                " depth_scale keeps them"
            )
    return warnings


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
    """Bytes of one named output (docs/service.md) of a RenderResult."""
    return pack_output(name, output_planes(result, name, settings))


Planes = dict[str, np.ndarray]
"""An output before compression: ``{"png": (H, W[, C]) uint8/uint16}`` for a PNG, float32
(H, W) channels by name for an EXR. Row r of every plane is row r of the image, so the planes
of tiles of rows stitch into the frame's (stitch_planes)."""


def output_planes(result, name: str, settings: RenderSettings) -> Planes:  # noqa: ANN001
    """The pixels of one named output of a RenderResult, converted (8-bit sRGB, depth counts of
    ``settings.depth_scale``, 16-bit labels) but not yet compressed (pack_output)."""
    if name == "color.png":
        return {"png": color_to_rgba8(display_color(result, settings), settings.color_space)}
    if name == "depth.png":
        return {"png": depth_to_counts16(result.depth, settings.depth_scale)}
    if name == "label.png":
        return {"png": np.clip(result.labels, 0, 65535).astype(np.uint16)}
    if name == "depth.exr":
        return {"Z": result.depth}
    if name == "image.exr":
        c = result.color
        return {"R": c[..., 0], "G": c[..., 1], "B": c[..., 2], "A": c[..., 3], "Z": result.depth}
    if name == "normal.exr":
        n = result.normals
        return {"N.X": n[..., 0], "N.Y": n[..., 1], "N.Z": n[..., 2]}
    raise ValueError(f"unknown output {name!r}")


def pack_output(name: str, planes: Planes) -> bytes:
    """The file bytes of an output's planes (output_planes): PNG or EXR by its name."""
    if name not in OUTPUT_MEDIA_TYPES:
        raise ValueError(f"unknown output {name!r}")
    if name.endswith(".png"):
        return encode_png(planes["png"])
    return encode_exr(planes)


def stitch_planes(tiles: list[Planes]) -> Planes:
    """The planes of a frame from those of its tiles of rows (top first)."""
    return {key: np.concatenate([t[key] for t in tiles]) for key in tiles[0]}


FORMAT_OUTPUTS = {
    "png": "color.png",
    "exr": "image.exr",
    "depth_png": "depth.png",
    "depth_exr": "depth.exr",
}


def encode_format(result, settings: RenderSettings) -> tuple[bytes, str]:  # noqa: ANN001
    """The body of ``POST /v1/render``: bytes and media type for ``settings.format``."""
    return encode_output(result, FORMAT_OUTPUTS[settings.format], settings), MEDIA_TYPES[
        settings.format
    ]

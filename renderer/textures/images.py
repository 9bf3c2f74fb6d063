"""Decoding encoded images (PNG, JPEG, WebP, KTX2, OpenEXR, Radiance HDR) to linear float32 RGBA.

Pure functions of the bytes: the format is sniffed from the first bytes (the declared MIME type
is ignored), the pixel count is checked against the caller's limit *before* the pixels are
decoded, and every failure becomes a :class:`~renderer.errors.SceneError` (not an image, a
truncated or corrupt file) or a :class:`~renderer.errors.LimitError` (too many pixels, a
decompression bomb) whose ``loc`` is the texture's name.

8-bit and 16-bit sources are scaled to [0, 1]; with ``srgb=True`` the colour channels (never
alpha) go through the IEC 61966-2-1 decoding curve. EXR and HDR are linear by definition and
are never curve-decoded. Grey, grey+alpha, palette and RGB images expand to RGBA (alpha 1 where
the source has none).
"""

from __future__ import annotations

import io
import struct
import warnings

import numpy as np
from PIL import Image, UnidentifiedImageError

from renderer.errors import LimitError, SceneError

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
JPEG_MAGIC = b"\xff\xd8\xff"
EXR_MAGIC = b"\x76\x2f\x31\x01"
HDR_MAGICS = (b"#?RADIANCE", b"#?RGBE")
KTX2_MAGIC = b"\xabKTX 20\xbb\r\n\x1a\n"
KTX2_HEADER_BYTES = 80
"""KTX 2.0 §3.1: identifier, 9 uint32 fields, then the index (DFD, KVD, SGD offsets)."""
PILLOW_FORMATS = ("PNG", "JPEG", "WEBP")
FLOAT_CLIP = 65504.0
"""Non-finite EXR/HDR values are replaced: NaN by 0, ±inf by ±65504 (the largest half)."""


def sniff_format(data: bytes) -> str | None:
    """``"png"``, ``"jpeg"``, ``"webp"``, ``"ktx2"``, ``"exr"``, ``"hdr"`` from the magic bytes,
    else None."""
    if data.startswith(PNG_MAGIC):
        return "png"
    if data.startswith(JPEG_MAGIC):
        return "jpeg"
    if len(data) >= 12 and data[:4] == b"RIFF" and data[8:12] == b"WEBP":
        return "webp"
    if data.startswith(KTX2_MAGIC):
        return "ktx2"
    if data.startswith(EXR_MAGIC):
        return "exr"
    if any(data.startswith(m) for m in HDR_MAGICS):
        return "hdr"
    return None


def srgb_to_linear(c: np.ndarray) -> np.ndarray:
    """IEC 61966-2-1 decoding: c/12.92 for c ≤ 0.04045, else ((c + 0.055)/1.055)^2.4.

    Args:
        c: any shape, encoded values in [0, 1].
    Returns:
        float32 linear values, same shape.
    """
    c = np.asarray(c, np.float32)
    return np.where(
        c <= 0.04045, c / np.float32(12.92), ((c + np.float32(0.055)) / np.float32(1.055)) ** 2.4
    ).astype(np.float32)


_SRGB_LUT_8 = srgb_to_linear(np.arange(256, dtype=np.float64) / 255.0)


def decode_image_rgba(data: bytes, *, name: str, srgb: bool, max_pixels: int) -> np.ndarray:
    """Decodes an image's bytes to linear float32 RGBA.

    Args:
        data: the encoded bytes (PNG, JPEG, WebP, KTX2, EXR, Radiance HDR; sniffed).
        name: the texture's name (a glTF path or native field) used as the errors' ``loc``.
        srgb: apply the sRGB decoding curve to the colour channels (8/16-bit sources only).
        max_pixels: the largest width × height accepted.
    Returns:
        (H, W, 4) float32, row 0 the top row of the image.
    Raises:
        SceneError: not an image of a supported format, or corrupt/truncated.
        LimitError: more than ``max_pixels`` pixels, or a Pillow decompression bomb.
    """
    kind = sniff_format(data)
    if kind is None:
        raise SceneError(name, "not a PNG, JPEG, WebP, KTX2, OpenEXR or Radiance HDR image")
    if kind == "ktx2":
        return _expand_rgba(
            decode_ktx2_rgba8(data, name=name, max_pixels=max_pixels), srgb=srgb, eight_bit=True
        )
    if kind == "exr":
        rgba = _decode_exr(data, name=name, max_pixels=max_pixels)
    elif kind == "hdr":
        rgba = decode_radiance_hdr(data, name=name, max_pixels=max_pixels)
    else:
        return _decode_pillow(data, name=name, srgb=srgb, max_pixels=max_pixels)
    return np.nan_to_num(rgba, nan=0.0, posinf=FLOAT_CLIP, neginf=-FLOAT_CLIP)


def _check_size(width: int, height: int, *, name: str, max_pixels: int) -> None:
    if width <= 0 or height <= 0:
        raise SceneError(name, f"the image has no pixels ({width}×{height})")
    if width * height > max_pixels:
        raise LimitError(
            name, f"texture {name} is {width}×{height} = {width * height} pixels > {max_pixels}"
        )


def _decode_pillow(data: bytes, *, name: str, srgb: bool, max_pixels: int) -> np.ndarray:
    """PNG/JPEG/WebP through Pillow (formats restricted; first frame of animations)."""
    with warnings.catch_warnings():
        warnings.simplefilter("error", Image.DecompressionBombWarning)
        try:
            img = Image.open(io.BytesIO(data), formats=list(PILLOW_FORMATS))
            _check_size(img.width, img.height, name=name, max_pixels=max_pixels)
            img.load()
        except (Image.DecompressionBombError, Image.DecompressionBombWarning):
            raise LimitError(  # Pillow's own threshold is not the configured limit: quote ours
                name,
                f"texture {name} is over the limit of {max_pixels} pixels"
                " (a decompression bomb by its header)",
            ) from None
        except (UnidentifiedImageError, OSError, ValueError, SyntaxError, EOFError) as exc:
            raise SceneError(name, f"cannot decode the image: {exc}") from None
    mode = img.mode
    if mode in ("I;16", "I;16B", "I;16L", "I;16N", "I"):
        grey = np.asarray(img).astype(np.float32) / np.float32(65535.0)
        channels = np.clip(grey, 0.0, 1.0)[..., None]
        scale_lut = None
    elif mode == "F":
        channels = np.asarray(img, np.float32)[..., None]
        scale_lut = None
    else:
        if mode not in ("L", "LA", "RGB", "RGBA"):
            img = img.convert("RGBA")
        channels = np.asarray(img)  # uint8 (H, W[, C])
        if channels.ndim == 2:
            channels = channels[..., None]
        scale_lut = True
    return _expand_rgba(channels, srgb=srgb, eight_bit=scale_lut is not None)


def _expand_rgba(channels: np.ndarray, *, srgb: bool, eight_bit: bool) -> np.ndarray:
    """(H, W, C) with C in {1, 2, 3, 4} (uint8 when ``eight_bit``, else float) → (H, W, 4)."""
    h, w, c = channels.shape
    out = np.empty((h, w, 4), np.float32)
    colour = channels[..., :1] if c in (1, 2) else channels[..., :3]
    alpha = channels[..., c - 1] if c in (2, 4) else None
    if eight_bit:
        lut = _SRGB_LUT_8 if srgb else (np.arange(256, dtype=np.float32) / np.float32(255.0))
        colour_lin = lut[colour]
    else:
        colour_lin = srgb_to_linear(colour) if srgb else colour.astype(np.float32)
    out[..., :3] = colour_lin
    if alpha is None:
        out[..., 3] = 1.0
    elif eight_bit:
        out[..., 3] = alpha.astype(np.float32) / np.float32(255.0)
    else:
        out[..., 3] = alpha
    return out


# --- KTX2 (KHR_texture_basisu) --------------------------------------------------------------


def ktx2_header_size(data: bytes, *, name: str) -> tuple[int, int, int]:
    """(width, height, levels) of a KTX2 file's level 0, read from its 80-byte header only.

    Raises:
        SceneError: truncated header, or a 3D / array / cube texture (glTF images are 2D).
    """
    if len(data) < KTX2_HEADER_BYTES or not data.startswith(KTX2_MAGIC):
        raise SceneError(name, f"truncated KTX2 header ({len(data)} bytes)")
    width, height, depth, layers, faces, levels = struct.unpack_from("<6I", data, 20)
    if depth > 0 or layers > 0 or faces != 1:
        raise SceneError(
            name,
            f"a KTX2 texture for glTF is one 2D image (this one has depth {depth}, "
            f"{layers} layers, {faces} faces)",
        )
    return width, height, max(levels, 1)


def decode_ktx2_rgba8(data: bytes, *, name: str, max_pixels: int) -> np.ndarray:
    """Level 0 of a Basis Universal (ETC1S or UASTC) KTX2 file, transcoded to RGBA8.

    The size in the header is checked against ``max_pixels`` before the transcoder sees the
    payload; the file's own mip levels are not read (the sampler builds its pyramid from
    level 0). Rows run top to bottom as KTX2 stores them (glTF's default orientation).

    Args:
        data: the KTX2 bytes.
        name: the errors' ``loc`` (the glTF image path).
        max_pixels: the largest width × height accepted.
    Returns:
        (H, W, 4) uint8, colour channels as encoded (the sRGB curve is the caller's).
    Raises:
        SceneError: truncated or corrupt, not 2D, or a payload that is not ETC1S / UASTC LDR.
        LimitError: more than ``max_pixels`` pixels.
    """
    import opengl_basisu

    width, height, levels = ktx2_header_size(data, name=name)
    _check_size(width, height, name=name, max_pixels=max_pixels)
    if levels > max(width, height).bit_length():
        raise SceneError(name, f"a {width}×{height} KTX2 texture cannot have {levels} mip levels")
    try:
        texture = opengl_basisu.open(bytes(data))
        if (texture.width, texture.height) != (width, height):  # the transcoder's own reading
            raise opengl_basisu.BasisuError("the header's size is inconsistent")
        image = texture.transcode(opengl_basisu.Target.RGBA8, level=0)
    except Exception as exc:  # BasisuError / UnsupportedError, and whatever else it raises
        raise SceneError(name, f"cannot decode the KTX2 texture: {exc}") from None
    return np.ascontiguousarray(image.data, dtype=np.uint8).reshape(height, width, 4)


# --- OpenEXR ---------------------------------------------------------------------------------


def exr_data_window(data: bytes, *, name: str) -> tuple[int, int]:
    """(width, height) of an EXR file's (first part's) ``dataWindow``, read from the header only.

    Raises:
        SceneError: the header is malformed or has no dataWindow.
    """
    if len(data) < 8:
        raise SceneError(name, "truncated OpenEXR header")
    pos = 8
    end = len(data)
    while pos < end:
        if data[pos] == 0:  # end of header
            break
        name_end = data.find(b"\x00", pos, min(end, pos + 256))
        type_end = -1
        if name_end >= 0:
            type_end = data.find(b"\x00", name_end + 1, min(end, name_end + 257))
        if name_end < 0 or type_end < 0 or type_end + 4 > end:
            raise SceneError(name, "malformed OpenEXR header")
        attr = data[pos:name_end]
        size = struct.unpack_from("<i", data, type_end + 1)[0]
        value_at = type_end + 5
        if size < 0 or value_at + size > end:
            raise SceneError(name, "malformed OpenEXR header")
        if attr == b"dataWindow" and size == 16:
            xmin, ymin, xmax, ymax = struct.unpack_from("<4i", data, value_at)
            return xmax - xmin + 1, ymax - ymin + 1
        pos = value_at + size
    raise SceneError(name, "OpenEXR header has no dataWindow")


def _decode_exr(data: bytes, *, name: str, max_pixels: int) -> np.ndarray:
    """EXR via the OpenEXR bindings; R, G, B, A channels (or Y / a single channel as grey)."""
    import OpenEXR

    width, height = exr_data_window(data, name=name)
    _check_size(width, height, name=name, max_pixels=max_pixels)
    try:
        exr = OpenEXR.File(io.BytesIO(data), separate_channels=True)
        channels = {k: np.asarray(v.pixels) for k, v in exr.parts[0].channels.items()}
    except Exception as exc:  # the bindings raise RuntimeError and friends for corrupt files
        raise SceneError(name, f"cannot decode the OpenEXR image: {exc}") from None

    def pick(*names: str) -> np.ndarray | None:
        for key in names:
            for ch, arr in channels.items():
                if ch.split(".")[-1] == key and arr.ndim == 2:
                    return arr.astype(np.float32)
        return None

    r, g, b, a = pick("R", "r"), pick("G", "g"), pick("B", "b"), pick("A", "a")
    if r is None or g is None or b is None:
        grey = pick("Y", "y", "L")
        if grey is None:
            grey = next((v.astype(np.float32) for v in channels.values() if v.ndim == 2), None)
        if grey is None:
            raise SceneError(name, "OpenEXR image has no R, G, B or Y channel")
        r = g = b = grey
    h, w = r.shape
    _check_size(w, h, name=name, max_pixels=max_pixels)
    out = np.empty((h, w, 4), np.float32)
    out[..., 0], out[..., 1], out[..., 2] = r, g, b
    out[..., 3] = 1.0 if a is None else a
    return out


# --- Radiance HDR (RGBE) ---------------------------------------------------------------------


def decode_radiance_hdr(data: bytes, *, name: str, max_pixels: int) -> np.ndarray:
    """Decodes a Radiance ``.hdr`` (RGBE, ``32-bit_rle_rgbe``) file to linear float32 RGBA.

    Supports flat scanlines and the "new" adaptive run-length encoding (per scanline, per
    channel), the ``-Y H +X W`` (top-down) and ``+Y H +X W`` (bottom-up) orientations and
    ``+X``/``-X``. Old-style RLE, XYZE and column-major orientations are refused. A value is
    ``(m + 0.5) · 2^(e − 136)`` (Radiance's ``colr_color``), 0 when e = 0. EXPOSURE is ignored.

    The RLE decoding is vectorized per scanline (a loop over rows, bounded by the height): the
    chain of run/literal headers is followed by pointer doubling, so the work per row is
    O(W log W) numpy operations whatever the content.

    Raises:
        SceneError: malformed header or pixel data. LimitError: too many pixels.
    """
    header_end = data.find(b"\n\n")
    if header_end < 0 or header_end > 65536:
        raise SceneError(name, "malformed Radiance HDR header")
    header = data[:header_end].decode("latin-1").split("\n")
    for line in header:
        if line.startswith("FORMAT=") and line.strip() != "FORMAT=32-bit_rle_rgbe":
            raise SceneError(name, f"unsupported Radiance HDR format {line.strip()!r}")
    res_end = data.find(b"\n", header_end + 2)
    if res_end < 0:
        raise SceneError(name, "Radiance HDR has no resolution line")
    fields = data[header_end + 2 : res_end].decode("latin-1").split()
    if (
        len(fields) != 4
        or fields[0] not in ("-Y", "+Y")
        or fields[2] not in ("+X", "-X")
        or not fields[1].isdigit()
        or not fields[3].isdigit()
    ):
        raise SceneError(name, "unsupported Radiance HDR resolution line")
    height, width = int(fields[1]), int(fields[3])
    _check_size(width, height, name=name, max_pixels=max_pixels)
    pixels = np.frombuffer(data, np.uint8, offset=res_end + 1)
    rgbe = _decode_rgbe_scanlines(pixels, width, height, name=name)
    if fields[0] == "+Y":
        rgbe = rgbe[::-1]
    if fields[2] == "-X":
        rgbe = rgbe[:, ::-1]
    exponent = rgbe[..., 3].astype(np.int32)
    scale = np.where(exponent == 0, 0.0, np.ldexp(1.0, exponent - 136)).astype(np.float32)
    out = np.empty((height, width, 4), np.float32)
    out[..., :3] = (rgbe[..., :3].astype(np.float32) + np.float32(0.5)) * scale[..., None]
    out[..., 3] = 1.0
    return out


def _decode_rgbe_scanlines(buf: np.ndarray, width: int, height: int, *, name: str) -> np.ndarray:
    """(height, width, 4) uint8 RGBE from the pixel bytes (flat or new-RLE scanlines)."""
    out = np.empty((height, width, 4), np.uint8)
    pos = 0
    n = buf.shape[0]
    rle_ok = 8 <= width < 32768
    for row in range(height):
        if (
            rle_ok
            and pos + 4 <= n
            and buf[pos] == 2
            and buf[pos + 1] == 2
            and (int(buf[pos + 2]) << 8 | int(buf[pos + 3])) == width
        ):
            values, used = _decode_rle_scanline(buf[pos + 4 : pos + 4 + 8 * width], 4 * width)
            if values is None:
                raise SceneError(name, f"corrupt run-length data in scanline {row}")
            out[row] = values.reshape(4, width).T
            pos += 4 + used
        else:
            if pos + 4 * width > n:
                raise SceneError(name, f"truncated Radiance HDR pixel data at scanline {row}")
            flat = buf[pos : pos + 4 * width].reshape(width, 4)
            if rle_ok and np.any((flat[:, 0] == 1) & (flat[:, 1] == 1) & (flat[:, 2] == 1)):
                raise SceneError(name, "old-style Radiance run-length encoding is not supported")
            out[row] = flat
            pos += 4 * width
    return out


def _decode_rle_scanline(window: np.ndarray, count: int) -> tuple[np.ndarray | None, int]:
    """Decodes ``count`` values of new-style RLE from ``window`` (uint8).

    A segment header c > 128 is a run of c − 128 copies of the next byte; 0 < c ≤ 128 is c
    literal bytes. Returns (values (count,) uint8, bytes used) or (None, 0) when corrupt.
    """
    length = window.shape[0]
    if length == 0:
        return None, 0
    c = window.astype(np.int64)
    is_run = c > 128
    step = np.where(is_run, 2, 1 + c)
    nxt = np.minimum(np.arange(length) + step, length)  # ``length`` is the sentinel
    jump = np.append(nxt, length)
    on_path = np.zeros(length + 1, bool)
    on_path[0] = True
    reach = 1
    while reach < length:  # pointer doubling: after k rounds every node within 2^k steps
        on_path[jump[np.flatnonzero(on_path)]] = True
        jump = jump[jump]
        reach *= 2
    on_path[jump[np.flatnonzero(on_path)]] = True
    heads = np.flatnonzero(on_path[:length])
    counts = np.where(is_run[heads], c[heads] - 128, c[heads])
    if np.any(counts == 0):
        first_zero = int(np.argmax(counts == 0))
        heads, counts = heads[:first_zero], counts[:first_zero]
    total = np.cumsum(counts)
    if total.shape[0] == 0 or total[-1] < count:
        return None, 0
    last = int(np.searchsorted(total, count))  # the segment that completes the scanline
    if total[last] != count:
        return None, 0
    heads, counts = heads[: last + 1], counts[: last + 1]
    runs = is_run[heads]
    starts = np.repeat(heads + 1, counts)
    within = np.arange(count) - np.repeat(total[: last + 1] - counts, counts)
    positions = starts + np.where(np.repeat(runs, counts), 0, within)
    if positions[-1] >= length or positions.max() >= length:
        return None, 0
    used = int(heads[-1] + (2 if runs[-1] else 1 + counts[-1]))
    return window[positions], used

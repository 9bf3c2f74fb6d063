"""Compressed glTF geometry: EXT_meshopt_compression buffer views (the ``meshoptimizer``
package's decoder, its filters here in numpy) and KHR_draco_mesh_compression primitives
(DracoPy). Every failure is a :class:`SceneError` naming the glTF path; sizes are checked
before the decoders allocate."""

from __future__ import annotations

import numpy as np

from renderer.errors import LimitError, SceneError
from renderer.scene.gltf._json import child, get_enum, get_index, get_int, get_object

MESHOPT = "EXT_meshopt_compression"
DRACO = "KHR_draco_mesh_compression"
_MODES = {k: k for k in ("ATTRIBUTES", "TRIANGLES", "INDICES")}
_FILTERS = {k: k for k in ("NONE", "OCTAHEDRAL", "QUATERNION", "EXPONENTIAL")}


def meshopt_view(view: dict, loc: str) -> dict | None:
    """The bufferView's EXT_meshopt_compression object, or None."""
    extensions = get_object(view, "extensions", loc) or {}
    return get_object(extensions, MESHOPT, child(loc, "extensions"))


def decode_meshopt(ext: dict, loc: str, buffers, max_count: int) -> bytes:
    """The decoded bytes (``count`` × ``byteStride``) of one EXT_meshopt_compression view.

    Args:
        ext: the extension object; ``loc`` its glTF path.
        buffers: the document's :class:`BufferSource` (the compressed bytes' buffer).
        max_count: the most elements accepted (a :class:`LimitError` beyond), as accessors.
    """
    import meshoptimizer

    buffer = get_index(ext, "buffer", loc, len(buffers), "buffers", required=True)
    offset = get_int(ext, "byteOffset", loc, 0, minimum=0)
    length = get_int(ext, "byteLength", loc, minimum=1)
    stride = get_int(ext, "byteStride", loc, minimum=1, maximum=256)
    count = get_int(ext, "count", loc, minimum=1)
    mode = get_enum(ext, "mode", loc, _MODES)
    filter_name = get_enum(ext, "filter", loc, _FILTERS, "NONE")
    if count > max_count:
        raise LimitError(child(loc, "count"), f"count {count} is over the limit of {max_count}")
    if mode == "ATTRIBUTES" and stride % 4:
        raise SceneError(child(loc, "byteStride"), "ATTRIBUTES need a multiple of 4 bytes")
    if mode != "ATTRIBUTES" and (stride not in (2, 4) or filter_name != "NONE"):
        raise SceneError(child(loc, "byteStride"), f"{mode} need byteStride 2 or 4, no filter")
    data = buffers.get(buffer)
    if offset + length > len(data):
        raise SceneError(
            child(loc, "byteLength"),
            f"bytes {offset}..{offset + length} run past the end of buffer {buffer}",
        )
    encoded = data[offset : offset + length]
    try:
        if mode == "ATTRIBUTES":
            raw = meshoptimizer.decode_vertex_buffer(count, stride, encoded, np.dtype(f"V{stride}"))
            raw = raw.view(np.uint8).reshape(count, stride)
        else:
            decode = (
                meshoptimizer.decode_index_buffer
                if mode == "TRIANGLES"
                else meshoptimizer.decode_index_sequence
            )
            # The encoded stream does not depend on the index size; the wrapper's output array
            # is uint32 whatever size it is told, so decode 4-byte indices and narrow them.
            raw = decode(count, 4, encoded).astype(np.uint16 if stride == 2 else np.uint32)
    except (RuntimeError, ValueError) as exc:
        raise SceneError(loc, f"corrupt {MESHOPT} data ({mode}): {exc}") from None
    if filter_name == "OCTAHEDRAL":
        raw = _octahedral(raw, stride, loc)
    elif filter_name == "QUATERNION":
        raw = _quaternion(raw, stride, loc)
    elif filter_name == "EXPONENTIAL":
        raw = _exponential(raw)
    return raw.tobytes()


def _octahedral(raw: np.ndarray, stride: int, loc: str) -> np.ndarray:
    """The spec's OCTAHEDRAL filter: 4 × i8 or 4 × i16 (x, y, one, w) → unit (x, y, z, w)."""
    if stride not in (4, 8):
        raise SceneError(child(loc, "byteStride"), "OCTAHEDRAL needs byteStride 4 or 8")
    dtype = np.int8 if stride == 4 else np.int16
    v = raw.reshape(-1).view(dtype).reshape(-1, 4)
    peak = float(np.iinfo(dtype).max)
    x, y = v[:, 0].astype(np.float32), v[:, 1].astype(np.float32)
    z = v[:, 2].astype(np.float32) - np.abs(x) - np.abs(y)
    t = np.minimum(z, 0.0)
    x = x + np.where(x >= 0, t, -t)
    y = y + np.where(y >= 0, t, -t)
    scale = peak / np.maximum(np.sqrt(x * x + y * y + z * z), np.float32(1e-30))
    out = v.copy()
    out[:, 0], out[:, 1], out[:, 2] = (np.round(c * scale) for c in (x, y, z))
    return out


def _quaternion(raw: np.ndarray, stride: int, loc: str) -> np.ndarray:
    """The spec's QUATERNION filter: three components and (max index | scale) → 4 × i16."""
    if stride != 8:
        raise SceneError(child(loc, "byteStride"), "QUATERNION needs byteStride 8")
    v = raw.reshape(-1).view(np.int16).reshape(-1, 4)
    scale = np.float32(1.0 / np.sqrt(2.0)) / (v[:, 3].astype(np.int32) | 3).astype(np.float32)
    xyz = v[:, :3].astype(np.float32) * scale[:, None]
    w = np.sqrt(np.maximum(1.0 - (xyz * xyz).sum(axis=1), 0.0))
    largest = (v[:, 3] & 3).astype(np.int64)
    out = np.empty_like(v)
    rows = np.arange(v.shape[0])
    for k in range(3):
        out[rows, (largest + 1 + k) & 3] = np.round(xyz[:, k] * 32767.0)
    out[rows, largest] = np.round(w * 32767.0)
    return out


def _exponential(raw: np.ndarray) -> np.ndarray:
    """The spec's EXPONENTIAL filter: signed 24-bit mantissa × 2^(signed 8-bit exponent)."""
    v = raw.reshape(-1).view(np.int32)
    mantissa = (v << 8) >> 8
    exponent = v >> 24
    return np.ldexp(mantissa.astype(np.float32), exponent).astype(np.float32)


def decode_draco(data: bytes, attribute_ids: dict[str, int], loc: str) -> tuple[dict, np.ndarray]:
    """A KHR_draco_mesh_compression primitive's attributes and faces.

    Args:
        data: the compressed bufferView's bytes.
        attribute_ids: glTF attribute name → Draco unique attribute id.

    Returns:
        ({name: (V, C) array in the decoder's dtype}, (T, 3) int64 faces).
    """
    import DracoPy

    try:
        mesh = DracoPy.decode(data)
    except Exception as exc:  # DracoPy raises its own exception types, not a common base
        raise SceneError(loc, f"corrupt {DRACO} data: {exc}") from None
    faces = np.asarray(mesh.faces, np.int64).reshape(-1, 3)
    attributes = {}
    for name, unique_id in attribute_ids.items():
        found = mesh.get_attribute_by_unique_id(unique_id)
        if found is None:
            raise SceneError(
                f"{loc}/attributes/{name}", f"the Draco data has no attribute id {unique_id}"
            )
        values = np.asarray(found["data"])
        attributes[name] = values.reshape(values.shape[0], -1)
    return attributes, faces

"""Accessor decoding (glTF 2.0 §3.6): typed, strided views of buffer views, sparse substitution.

Every accessor is decoded as one numpy view of its bytes (``np.ndarray`` with the buffer
view's stride), never element by element; every byte range is checked against its buffer
view and buffer before anything is read.
"""

from __future__ import annotations

import numpy as np

from renderer.errors import LimitError, SceneError
from renderer.scene.gltf._json import child, get_enum, get_index, get_int, get_object, get_objects
from renderer.scene.gltf.compression import decode_meshopt, meshopt_view
from renderer.scene.gltf.container import BufferSource

COMPONENT_DTYPES: dict[int, np.dtype] = {
    5120: np.dtype("<i1"),
    5121: np.dtype("<u1"),
    5122: np.dtype("<i2"),
    5123: np.dtype("<u2"),
    5125: np.dtype("<u4"),
    5126: np.dtype("<f4"),
}
"""glTF componentType → little-endian numpy dtype."""

TYPE_SIZES: dict[str, int] = {
    "SCALAR": 1,
    "VEC2": 2,
    "VEC3": 3,
    "VEC4": 4,
    "MAT2": 4,
    "MAT3": 9,
    "MAT4": 16,
}
"""glTF accessor type → number of components."""

_NORMALIZE_DIVISORS = {5120: 127.0, 5121: 255.0, 5122: 32767.0, 5123: 65535.0}


class AccessorReader:
    """Decodes accessors of one document, caching each by index (the arrays are read-only).

    Args:
        document: the glTF JSON.
        buffers: the document's buffer bytes.
        max_elements: the largest ``count`` accepted (a :class:`LimitError` beyond).
        max_total_elements: the most elements decoded over all accessors together (many
            primitives each reading a large view through tiny index lists would otherwise
            multiply one upload's size in memory); default 8 × ``max_elements``.
    """

    def __init__(
        self,
        document: dict,
        buffers: BufferSource,
        max_elements: int,
        max_total_elements: int | None = None,
    ):
        self.accessors = get_objects(document, "accessors", "")
        self.buffer_views = get_objects(document, "bufferViews", "")
        self.buffers = buffers
        self.max_elements = max_elements
        self.max_total_elements = max_total_elements or 8 * max_elements
        self.elements_decoded = 0
        self._cache: dict[tuple[int, bool], np.ndarray] = {}
        self._decoded_views: dict[int, bytes] = {}

    def info(self, index: int) -> tuple[str, int, int, bool]:
        """(type, componentType, count, normalized) of accessor ``index``, validated."""
        loc = f"/accessors/{index}"
        accessor = self.accessors[index]
        kind = get_enum(accessor, "type", loc, {k: k for k in TYPE_SIZES})
        component = get_enum(accessor, "componentType", loc, {k: k for k in COMPONENT_DTYPES})
        count = get_int(accessor, "count", loc, minimum=1)
        if count > self.max_elements:
            raise LimitError(
                child(loc, "count"), f"count {count} is over the limit of {self.max_elements}"
            )
        normalized = accessor.get("normalized", False)
        if not isinstance(normalized, bool):
            raise SceneError(child(loc, "normalized"), "must be true or false")
        if normalized and component not in _NORMALIZE_DIVISORS:
            raise SceneError(
                child(loc, "normalized"), "only byte and short components may be normalized"
            )
        return kind, component, count, normalized

    def read(self, index: int, *, as_float: bool = True) -> np.ndarray:
        """Accessor ``index`` as a (count, components) array.

        Args:
            as_float: float32 values, normalized integers mapped to [0, 1] / [-1, 1] (glTF
                §3.11); False: the raw components in their own dtype (indices).
        """
        key = (index, as_float)
        if key in self._cache:
            return self._cache[key]
        kind, component, count, normalized = self.info(index)
        loc = f"/accessors/{index}"
        self.elements_decoded += count
        if self.elements_decoded > self.max_total_elements:
            raise LimitError(
                child(loc, "count"),
                f"the accessors read so far hold {self.elements_decoded} elements, over the "
                f"limit of {self.max_total_elements}",
            )
        accessor = self.accessors[index]
        ncomp = TYPE_SIZES[kind]
        dtype = COMPONENT_DTYPES[component]
        view_index = get_index(accessor, "bufferView", loc, len(self.buffer_views), "bufferViews")
        if view_index is None:
            raw = np.zeros((count, ncomp), dtype)
        else:
            byte_offset = get_int(accessor, "byteOffset", loc, 0, minimum=0)
            raw = self._view_elements(view_index, byte_offset, count, kind, dtype, loc)
        sparse = get_object(accessor, "sparse", loc)
        if sparse is not None:
            raw = self._apply_sparse(raw, sparse, child(loc, "sparse"), kind, dtype)
        return self._finish(key, raw, component, normalized)

    def provide(self, index: int, raw: np.ndarray) -> None:
        """Accessor ``index``'s elements decoded elsewhere (a Draco primitive), (count, C) in any
        dtype: cast to the accessor's componentType and cached as if read."""
        kind, component, count, normalized = self.info(index)
        loc = f"/accessors/{index}"
        if raw.shape != (count, TYPE_SIZES[kind]):
            raise SceneError(
                loc,
                f"the compressed data holds {raw.shape[0]}×{raw.shape[1]} values; the "
                f"accessor says {count} {kind}",
            )
        raw = raw.astype(COMPONENT_DTYPES[component], copy=False)
        for as_float in (False, True):
            self._finish((index, as_float), raw, component, normalized)

    def _finish(
        self, key: tuple[int, bool], raw: np.ndarray, component: int, normalized: bool
    ) -> np.ndarray:
        if key[1]:
            if normalized:
                values = np.maximum(raw.astype(np.float32) / _NORMALIZE_DIVISORS[component], -1.0)
            else:
                values = raw.astype(np.float32)
        else:
            values = np.ascontiguousarray(raw)
        values.setflags(write=False)
        self._cache[key] = values
        return values

    def _view_bytes(self, view_index: int) -> tuple[bytes, int, int, int | None]:
        """(buffer bytes, view offset, view length, byteStride or None), range-checked."""
        loc = f"/bufferViews/{view_index}"
        view = self.buffer_views[view_index]
        buffer_index = get_index(view, "buffer", loc, len(self.buffers), "buffers", required=True)
        offset = get_int(view, "byteOffset", loc, 0, minimum=0)
        length = get_int(view, "byteLength", loc, minimum=1)
        stride = get_int(view, "byteStride", loc, None, minimum=4, maximum=252)
        meshopt = meshopt_view(view, loc)
        if meshopt is not None:
            if view_index not in self._decoded_views:
                self._decoded_views[view_index] = decode_meshopt(
                    meshopt,
                    f"{loc}/extensions/EXT_meshopt_compression",
                    self.buffers,
                    self.max_elements,
                )
            decoded = self._decoded_views[view_index]
            if len(decoded) < length:
                raise SceneError(
                    child(loc, "byteLength"),
                    f"byteLength {length} but the compressed data decodes to {len(decoded)}",
                )
            return decoded, 0, length, stride
        data = self.buffers.get(buffer_index)
        if offset + length > len(data):
            raise SceneError(
                child(loc, "byteLength"),
                f"bytes {offset}..{offset + length} run past the end of buffer "
                f"{buffer_index} ({len(data)} bytes)",
            )
        return data, offset, length, stride

    def view_data(self, view_index: int) -> bytes:
        """The bytes of buffer view ``view_index`` (images stored in a buffer view)."""
        data, offset, length, _ = self._view_bytes(view_index)
        return data[offset : offset + length]

    def _view_elements(
        self, view_index: int, byte_offset: int, count: int, kind: str, dtype: np.dtype, loc: str
    ) -> np.ndarray:
        """(count, components) view of ``count`` elements at ``byte_offset`` in a buffer view."""
        data, view_offset, view_length, stride = self._view_bytes(view_index)
        ncomp = TYPE_SIZES[kind]
        csize = dtype.itemsize
        # Matrix columns start on 4-byte boundaries (glTF §3.6.2.4): MAT2/MAT3 of bytes, MAT3
        # of shorts carry padding after each column.
        rows = {"MAT2": 2, "MAT3": 3, "MAT4": 4}.get(kind)
        column_bytes = -(-rows * csize // 4) * 4 if rows else 0
        element_size = column_bytes * rows if rows else ncomp * csize
        if stride is None:
            stride = element_size
        elif stride < element_size:
            raise SceneError(
                f"/bufferViews/{view_index}/byteStride",
                f"byteStride {stride} is smaller than accessor {loc[11:]}'s element "
                f"({element_size} bytes)",
            )
        end = byte_offset + stride * (count - 1) + element_size
        if end > view_length:
            raise SceneError(
                child(loc, "count"),
                f"{count} elements of {element_size} bytes (stride {stride}) from byte "
                f"{byte_offset} need {end} bytes; bufferView {view_index} has {view_length}",
            )
        start = view_offset + byte_offset
        if rows and column_bytes != rows * csize:
            columns = [
                np.ndarray((count, rows), dtype, data, start + c * column_bytes, (stride, csize))
                for c in range(rows)
            ]
            return np.concatenate(columns, axis=1)
        return np.ndarray((count, ncomp), dtype, data, start, (stride, csize))

    def _apply_sparse(
        self, raw: np.ndarray, sparse: dict, loc: str, kind: str, dtype: np.dtype
    ) -> np.ndarray:
        """``raw`` with the sparse substitutions of glTF §3.6.2.3 applied (a copy)."""
        count = get_int(sparse, "count", loc, minimum=1)
        if count > raw.shape[0]:
            raise SceneError(
                child(loc, "count"), f"{count} substitutions for {raw.shape[0]} elements"
            )
        indices_info = get_object(sparse, "indices", loc, required=True)
        values_info = get_object(sparse, "values", loc, required=True)
        iloc, vloc = child(loc, "indices"), child(loc, "values")
        index_type = get_enum(
            indices_info, "componentType", iloc, {5121: 5121, 5123: 5123, 5125: 5125}
        )
        nviews = len(self.buffer_views)
        iview = get_index(indices_info, "bufferView", iloc, nviews, "bufferViews", required=True)
        vview = get_index(values_info, "bufferView", vloc, nviews, "bufferViews", required=True)
        indices = self._view_elements(
            iview,
            get_int(indices_info, "byteOffset", iloc, 0, minimum=0),
            count,
            "SCALAR",
            COMPONENT_DTYPES[index_type],
            iloc,
        )[:, 0].astype(np.int64)
        values = self._view_elements(
            vview, get_int(values_info, "byteOffset", vloc, 0, minimum=0), count, kind, dtype, vloc
        )
        if indices.max() >= raw.shape[0]:
            bad = int(np.argmax(indices >= raw.shape[0]))
            raise SceneError(
                iloc,
                f"sparse index {int(indices[bad])} (item {bad}) is out of range for "
                f"{raw.shape[0]} elements",
            )
        if count > 1 and not np.all(indices[1:] > indices[:-1]):
            raise SceneError(iloc, "sparse indices must be strictly increasing")
        out = raw.copy()
        out[indices] = values
        return out

"""A small glTF writer for the tests (numpy arrays → buffer views, accessors, GLB / data URIs),
and tests of the bytes it writes against the GLB layout of glTF 2.0 §4.4.

The tests of the importer build their inputs with :class:`GltfBuilder`; the layouts that
matter (strides, offsets, sparse blocks) are spelled out byte by byte in those tests.
"""

from __future__ import annotations

import base64
import io
import json
import struct
from typing import Any

import numpy as np
from PIL import Image

COMPONENT_TYPES = {
    np.dtype("int8"): 5120,
    np.dtype("uint8"): 5121,
    np.dtype("int16"): 5122,
    np.dtype("uint16"): 5123,
    np.dtype("uint32"): 5125,
    np.dtype("float32"): 5126,
}
KINDS = {1: "SCALAR", 2: "VEC2", 3: "VEC3", 4: "VEC4", 16: "MAT4"}


class GltfBuilder:
    """Accumulates a glTF document and one binary buffer."""

    def __init__(self) -> None:
        self.doc: dict[str, Any] = {"asset": {"version": "2.0"}}
        self.bin = bytearray()

    def add(self, key: str, obj: dict) -> int:
        """Appends ``obj`` to the top-level array ``key``; returns its index."""
        items = self.doc.setdefault(key, [])
        items.append(obj)
        return len(items) - 1

    def view(self, data: bytes, *, stride: int | None = None, align: int = 4) -> int:
        """A buffer view over ``data``, appended to the buffer at an ``align``-byte boundary."""
        self.bin.extend(b"\x00" * ((-len(self.bin)) % align))
        view: dict[str, Any] = {"buffer": 0, "byteOffset": len(self.bin), "byteLength": len(data)}
        if stride is not None:
            view["byteStride"] = stride
        self.bin.extend(data)
        return self.add("bufferViews", view)

    def accessor(self, array: np.ndarray, *, normalized: bool = False, **extra: Any) -> int:
        """A tightly packed accessor holding ``array`` (N,) or (N, C), its own buffer view."""
        array = np.ascontiguousarray(array)
        columns = 1 if array.ndim == 1 else array.shape[1]
        obj: dict[str, Any] = {
            "bufferView": self.view(array.astype(array.dtype.newbyteorder("<")).tobytes()),
            "componentType": COMPONENT_TYPES[array.dtype],
            "count": int(array.shape[0]),
            "type": KINDS[columns],
        }
        if normalized:
            obj["normalized"] = True
        obj.update(extra)
        return self.add("accessors", obj)

    def mesh(
        self,
        positions: np.ndarray,
        indices: np.ndarray | None = None,
        *,
        material: int | None = None,
        mode: int | None = None,
        **attributes: np.ndarray,
    ) -> int:
        """A one-primitive mesh; ``attributes`` by glTF name (NORMAL, TEXCOORD_0, ...)."""
        attrs = {"POSITION": self.accessor(np.asarray(positions, np.float32))}
        for name, values in attributes.items():
            attrs[name] = self.accessor(values)
        prim: dict[str, Any] = {"attributes": attrs}
        if indices is not None:
            prim["indices"] = self.accessor(np.asarray(indices).reshape(-1))
        if material is not None:
            prim["material"] = material
        if mode is not None:
            prim["mode"] = mode
        return self.add("meshes", {"primitives": [prim]})

    def node(self, **fields: Any) -> int:
        return self.add("nodes", fields)

    def scene(self, *roots: int) -> int:
        index = self.add("scenes", {"nodes": list(roots)})
        self.doc.setdefault("scene", index)
        return index

    def image(self, data: bytes, mime: str | None = "image/png") -> int:
        """An image stored in a buffer view."""
        obj: dict[str, Any] = {"bufferView": self.view(data)}
        if mime:
            obj["mimeType"] = mime
        return self.add("images", obj)

    def texture(self, data: bytes, sampler: dict | None = None) -> int:
        tex: dict[str, Any] = {"source": self.image(data)}
        if sampler is not None:
            tex["sampler"] = self.add("samplers", sampler)
        return self.add("textures", tex)

    def _with_buffer(self, uri: str | None) -> dict:
        doc = json.loads(json.dumps(self.doc))
        if self.bin:
            buffer: dict[str, Any] = {"byteLength": len(self.bin)}
            if uri is not None:
                buffer["uri"] = uri
            doc["buffers"] = [buffer]
        return doc

    def glb(self) -> bytes:
        """The binary glTF: header, JSON chunk (space-padded), BIN chunk (zero-padded)."""
        doc = self._with_buffer(None)
        return pack_glb(json.dumps(doc).encode(), bytes(self.bin) if self.bin else None)

    def gltf(self) -> dict:
        """The JSON document with the buffer as a base64 ``data:`` URI."""
        uri = "data:application/octet-stream;base64," + base64.b64encode(self.bin).decode()
        return self._with_buffer(uri)

    def gltf_with_file(self, name: str = "scene.bin") -> tuple[dict, dict[str, bytes]]:
        """The JSON document referring to the buffer as file ``name``, and the assets."""
        return self._with_buffer(name), {name: bytes(self.bin)}


def pack_glb(json_bytes: bytes, bin_bytes: bytes | None, version: int = 2) -> bytes:
    """GLB bytes: 12-byte header, JSON chunk padded with spaces, BIN chunk with zeros."""
    json_bytes = json_bytes + b" " * ((-len(json_bytes)) % 4)
    chunks = struct.pack("<II", len(json_bytes), 0x4E4F534A) + json_bytes
    if bin_bytes is not None:
        bin_bytes = bin_bytes + b"\x00" * ((-len(bin_bytes)) % 4)
        chunks += struct.pack("<II", len(bin_bytes), 0x004E4942) + bin_bytes
    return struct.pack("<4sII", b"glTF", version, 12 + len(chunks)) + chunks


def png_bytes(rgba: np.ndarray) -> bytes:
    """An (H, W, 4) or (H, W, 3) uint8 array encoded as PNG."""
    out = io.BytesIO()
    Image.fromarray(np.asarray(rgba, np.uint8)).save(out, format="PNG")
    return out.getvalue()


QUAD_POSITIONS = np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], np.float32)
QUAD_INDICES = np.array([0, 1, 2, 0, 2, 3], np.uint16)
QUAD_UVS = np.array([[0, 1], [1, 1], [1, 0], [0, 0]], np.float32)


def test_glb_layout_is_the_specified_one() -> None:
    data = pack_glb(b'{"a":1}', b"\x01\x02\x03")
    # header: magic, version 2, total length
    assert data[:12] == b"glTF" + struct.pack("<II", 2, len(data))
    # JSON chunk: 7 bytes padded to 8 with one space
    assert data[12:20] == struct.pack("<II", 8, 0x4E4F534A)
    assert data[20:28] == b'{"a":1} '
    # BIN chunk: 3 bytes padded to 4 with one zero
    assert data[28:36] == struct.pack("<II", 4, 0x004E4942)
    assert data[36:] == b"\x01\x02\x03\x00"
    assert len(data) == 40


def test_builder_aligns_views_and_packs_little_endian() -> None:
    b = GltfBuilder()
    b.accessor(np.array([1, 2, 3], np.uint8))
    b.accessor(np.array([258], np.uint16))
    assert b.doc["bufferViews"][1]["byteOffset"] == 4
    assert bytes(b.bin) == b"\x01\x02\x03\x00\x02\x01"

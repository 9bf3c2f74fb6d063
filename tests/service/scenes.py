"""Test scenes built in the tests (no shared files): glTF documents with known geometry.

Every scene here is a camera at the origin looking down -Z (glTF convention) and axis-aligned
quads facing it, so depths and coverage follow from the geometry by hand.
"""

from __future__ import annotations

import base64
import json
import math
import struct

import numpy as np


def _data_uri(data: bytes) -> str:
    return "data:application/octet-stream;base64," + base64.b64encode(data).decode()


def gltf_document(
    meshes: list[tuple[np.ndarray, np.ndarray, list[float]]],
    *,
    yfov: float = math.radians(60.0),
    aspect: float | None = 1.0,
    camera_matrix: list[float] | None = None,
    unlit: bool = True,
    uri_mode: str = "data",
) -> tuple[dict, bytes]:
    """A glTF document with one node per mesh ``(positions (V,3), indices (T,3), rgba)``
    and a perspective camera node; returns (document, the binary buffer).

    ``uri_mode``: ``"data"`` embeds the buffer as a data: URI, ``"file"`` names ``scene.bin``
    (an uploaded asset), ``"glb"`` leaves the URI out (for a GLB's BIN chunk).
    """
    blob = bytearray()
    accessors, views, gltf_meshes, nodes, materials = [], [], [], [], []
    for index, (positions, indices, rgba) in enumerate(meshes):
        positions = np.asarray(positions, np.float32)
        indices = np.asarray(indices, np.uint32).reshape(-1)
        for array, target in ((positions, 34962), (indices, 34963)):
            while len(blob) % 4:
                blob.append(0)
            views.append(
                {"buffer": 0, "byteOffset": len(blob), "byteLength": array.nbytes, "target": target}
            )
            blob.extend(array.tobytes())
        accessors.append(
            {
                "bufferView": len(views) - 2,
                "componentType": 5126,
                "count": int(positions.shape[0]),
                "type": "VEC3",
                "min": positions.min(0).tolist(),
                "max": positions.max(0).tolist(),
            }
        )
        accessors.append(
            {
                "bufferView": len(views) - 1,
                "componentType": 5125,
                "count": int(indices.size),
                "type": "SCALAR",
            }
        )
        material = {
            "pbrMetallicRoughness": {
                "baseColorFactor": list(rgba),
                "metallicFactor": 0.0,
                "roughnessFactor": 1.0,
            }
        }
        if unlit:
            material["extensions"] = {"KHR_materials_unlit": {}}
        materials.append(material)
        gltf_meshes.append(
            {
                "primitives": [
                    {
                        "attributes": {"POSITION": 2 * index},
                        "indices": 2 * index + 1,
                        "material": index,
                    }
                ]
            }
        )
        nodes.append({"mesh": index, "name": f"object{index}"})
    camera = {"type": "perspective", "perspective": {"yfov": yfov, "znear": 0.05, "zfar": 100.0}}
    if aspect is not None:
        camera["perspective"]["aspectRatio"] = aspect
    camera_node = {"camera": 0, "name": "Camera Node"}
    if camera_matrix is not None:
        camera_node["matrix"] = camera_matrix
    nodes.append(camera_node)
    buffer = {"byteLength": len(blob)}
    if uri_mode == "data":
        buffer["uri"] = _data_uri(bytes(blob))
    elif uri_mode == "file":
        buffer["uri"] = "scene.bin"
    doc = {
        "asset": {"version": "2.0"},
        "scene": 0,
        "scenes": [{"nodes": list(range(len(nodes)))}],
        "nodes": nodes,
        "meshes": gltf_meshes,
        "materials": materials,
        "accessors": accessors,
        "bufferViews": views,
        "buffers": [buffer],
        "cameras": [camera],
    }
    if unlit:
        doc["extensionsUsed"] = ["KHR_materials_unlit"]
    return doc, bytes(blob)


def quad(z: float, half: float, x0: float = 0.0, y0: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """A square facing +Z (towards the camera) centred on (x0, y0, z), side 2·half."""
    positions = np.array(
        [
            [x0 - half, y0 - half, z],
            [x0 + half, y0 - half, z],
            [x0 + half, y0 + half, z],
            [x0 - half, y0 + half, z],
        ],
        np.float32,
    )
    return positions, np.array([[0, 1, 2], [0, 2, 3]], np.uint32)


def grid(n: int, z: float, half: float) -> tuple[np.ndarray, np.ndarray]:
    """An n × n grid of quads (2 n² triangles) filling the square of side 2·half at depth z."""
    ticks = np.linspace(-half, half, n + 1, dtype=np.float32)
    xs, ys = np.meshgrid(ticks, ticks)
    positions = np.stack([xs.ravel(), ys.ravel(), np.full(xs.size, z, np.float32)], 1)
    i, j = np.meshgrid(np.arange(n), np.arange(n))
    a = (j * (n + 1) + i).ravel()
    b, c, d = a + 1, a + n + 2, a + n + 1
    indices = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)]).astype(np.uint32)
    return positions.astype(np.float32), indices


def glb_bytes(doc: dict, blob: bytes) -> bytes:
    """A binary glTF: header, JSON chunk, BIN chunk (the document's buffer 0 has no URI)."""
    doc = json.loads(json.dumps(doc))
    doc["buffers"] = [{"byteLength": len(blob)}]
    text = json.dumps(doc).encode()
    text += b" " * (-len(text) % 4)
    binary = blob + b"\0" * (-len(blob) % 4)
    total = 12 + 8 + len(text) + 8 + len(binary)
    return (
        struct.pack("<4sII", b"glTF", 2, total)
        + struct.pack("<I4s", len(text), b"JSON")
        + text
        + struct.pack("<I4s", len(binary), b"BIN\0")
        + binary
    )


def two_quads_scene() -> dict:
    """A red quad at z = -2 (covers the centre) and a green one at z = -4 behind it, right."""
    red = quad(-2.0, 0.5)
    green = quad(-4.0, 1.0, x0=2.0)
    doc, _ = gltf_document([(*red, [1.0, 0.0, 0.0, 1.0]), (*green, [0.0, 1.0, 0.0, 1.0])])
    return doc


def projected_x(x: float, z: float, width: int, yfov: float = math.radians(60.0)) -> float:
    """The pixel column of camera-frame point (x, ·, z) for a square image and ``yfov``."""
    f = (width / 2) / math.tan(yfov / 2)
    return width / 2 + f * x / -z

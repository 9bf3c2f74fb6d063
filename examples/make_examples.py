"""Writes the sample files the README's and docs' examples use (run from any directory):

- ``examples/lamp/``: a multi-file glTF 2.0 of our own making — ``lamp.gltf`` naming
  ``lamp.bin`` (geometry), ``base_color.png`` and ``normal.png`` (textures) by relative
  URI — a textured floor, a pedestal and a lamp shade lit by KHR_lights_punctual (a spot
  and a point light): the multipart example uploads all four files;
- ``examples/small_scene.glb``: the benchmark's small scene (``bench/scenes.py``);
- ``examples/arm.gltf``: a square bar skinned to two joints (the upper half bends about
  the joint at y = 1) with an animation ``bend``: 0° → 90° about +z over 2 s, LINEAR;
- ``examples/khr_materials.gltf``: a wall behind a glass pane (KHR_materials_transmission,
  _volume, _ior), a box with KHR_materials_variants ``red``, ``blue`` and ``glass``, a
  lacquered box (KHR_materials_clearcoat) and a velvet one (KHR_materials_sheen).

The files are committed (a few KB each); this script is how they were made, and it makes
them again byte for byte. usage: python examples/make_examples.py
"""

from __future__ import annotations

import base64
import io
import json
import math
import sys
from pathlib import Path

import numpy as np
from PIL import Image

HERE = Path(__file__).resolve().parent
COMPONENT_TYPES = {np.float32: 5126, np.uint16: 5123, np.uint8: 5121}
"""glTF accessor componentType codes of the numpy dtypes the files use."""


def add_accessor(
    blob: bytearray, views: list[dict], accessors: list[dict], array: np.ndarray, kind: str, **extra
) -> int:
    """Appends ``array`` to ``blob`` (4-byte aligned) as a bufferView and an accessor of type
    ``kind`` (with ``extra`` fields such as min and max); returns the accessor's index."""
    blob.extend(b"\0" * (-len(blob) % 4))
    data = array.tobytes()
    views.append({"buffer": 0, "byteOffset": len(blob), "byteLength": len(data)})
    blob.extend(data)
    accessors.append(
        {
            "bufferView": len(views) - 1,
            "componentType": COMPONENT_TYPES[array.dtype.type],
            "count": int(array.shape[0]),
            "type": kind,
            **extra,
        }
    )
    return len(accessors) - 1


def embedded_buffer(blob: bytearray) -> dict:
    """The glTF buffer holding ``blob`` as a base64 data URI."""
    return {
        "byteLength": len(blob),
        "uri": "data:application/octet-stream;base64," + base64.b64encode(blob).decode(),
    }


def box(center, size):
    """24 vertices (4 per face, outward normals), 12 triangles, uvs per face."""
    cx, cy, cz = center
    sx, sy, sz = (s / 2 for s in size)
    faces = [  # normal, u axis, v axis
        ((1, 0, 0), (0, 0, -1), (0, 1, 0)),
        ((-1, 0, 0), (0, 0, 1), (0, 1, 0)),
        ((0, 1, 0), (1, 0, 0), (0, 0, -1)),
        ((0, -1, 0), (1, 0, 0), (0, 0, 1)),
        ((0, 0, 1), (1, 0, 0), (0, 1, 0)),
        ((0, 0, -1), (-1, 0, 0), (0, 1, 0)),
    ]
    pos, nor, uv, idx = [], [], [], []
    half = np.array([sx, sy, sz])
    for n, u, v in faces:
        n, u, v = (np.array(a, float) for a in (n, u, v))
        base = len(pos)
        for du, dv in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
            p = (n + du * u + dv * v) * half + (cx, cy, cz)
            pos.append(p)
            nor.append(n)
            uv.append(((du + 1) / 2, (1 - dv) / 2))
        idx += [base, base + 1, base + 2, base, base + 2, base + 3]
    return np.array(pos), np.array(nor), np.array(uv), np.array(idx)


def cone(apex, radius, height, segments=24):
    """An open cone (a lamp shade), its apex up; outward normals."""
    ax, ay, az = apex
    pos, nor, uv, idx = [], [], [], []
    slope = radius / height
    for i in range(segments + 1):
        a = 2 * math.pi * i / segments
        c, s = math.cos(a), math.sin(a)
        n = np.array([c, slope, s]) / math.hypot(1, slope)
        pos += [(ax, ay, az), (ax + radius * c, ay - height, az + radius * s)]
        nor += [n, n]
        uv += [(i / segments, 0), (i / segments, 1)]
    for i in range(segments):
        a, b, c2, d = 2 * i, 2 * i + 1, 2 * i + 2, 2 * i + 3
        idx += [a, c2, b, b, c2, d]
    return np.array(pos), np.array(nor), np.array(uv), np.array(idx)


def textures() -> tuple[bytes, bytes]:
    n = 64
    y, x = np.mgrid[0:n, 0:n]
    checker = ((x // 8 + y // 8) % 2).astype(np.float64)
    rgb = np.stack([0.55 + 0.35 * checker, 0.45 + 0.3 * checker, 0.35 + 0.2 * checker], -1)
    base = Image.fromarray((rgb * 255).round().astype(np.uint8))
    bumps = np.sin(x / n * 8 * math.pi) * 0.35  # ridges along x: a tangent-space normal map
    normal = np.stack([bumps, np.zeros_like(bumps), np.sqrt(1 - bumps**2)], -1)
    normal_img = Image.fromarray(((normal * 0.5 + 0.5) * 255).round().astype(np.uint8))
    out = []
    for image in (base, normal_img):
        buffer = io.BytesIO()
        image.save(buffer, format="PNG", optimize=True)
        out.append(buffer.getvalue())
    return out[0], out[1]


def lamp(directory: Path) -> None:
    parts = [
        ("floor", box((0, -0.05, 0), (4, 0.1, 4)), 0),
        ("pedestal", box((0, 0.5, 0), (0.3, 1.0, 0.3)), 1),
        ("shade", cone((0, 1.6, 0), 0.45, 0.45), 2),
    ]
    blob = bytearray()
    accessors, views, meshes = [], [], []

    def add(array: np.ndarray, ctype: int, kind: str, target: int) -> int:
        data = np.ascontiguousarray(array, np.float32 if ctype == 5126 else np.uint16).tobytes()
        while len(blob) % 4:
            blob.append(0)
        views.append(
            {"buffer": 0, "byteOffset": len(blob), "byteLength": len(data), "target": target}
        )
        blob.extend(data)
        accessor = {
            "bufferView": len(views) - 1,
            "componentType": ctype,
            "count": len(array),
            "type": kind,
        }
        if kind == "VEC3" and ctype == 5126:
            accessor["min"] = [float(v) for v in array.min(0)]
            accessor["max"] = [float(v) for v in array.max(0)]
        accessors.append(accessor)
        return len(accessors) - 1

    for name, (pos, nor, uv, idx), material in parts:
        attributes = {
            "POSITION": add(pos, 5126, "VEC3", 34962),
            "NORMAL": add(nor, 5126, "VEC3", 34962),
            "TEXCOORD_0": add(uv, 5126, "VEC2", 34962),
        }
        indices = add(idx, 5123, "SCALAR", 34963)
        meshes.append(
            {
                "name": name,
                "primitives": [
                    {"attributes": attributes, "indices": indices, "material": material}
                ],
            }
        )
    base_png, normal_png = textures()
    doc = {
        "asset": {"version": "2.0", "generator": "render-service examples/make_examples.py"},
        "extensionsUsed": ["KHR_lights_punctual"],
        "extensions": {
            "KHR_lights_punctual": {
                "lights": [
                    {
                        "type": "spot",
                        "color": [1, 0.85, 0.6],
                        "intensity": 12,
                        "spot": {"innerConeAngle": 0.5, "outerConeAngle": 0.8},
                    },
                    {"type": "point", "color": [0.6, 0.7, 1], "intensity": 8},
                ]
            }
        },
        "scene": 0,
        "scenes": [{"nodes": [0, 1, 2, 3, 4, 5]}],
        "nodes": [
            {"mesh": 0},
            {"mesh": 1},
            {"mesh": 2},
            {
                "name": "bulb",
                "translation": [0, 1.45, 0],
                "rotation": [-0.7071068, 0, 0, 0.7071068],
                "extensions": {"KHR_lights_punctual": {"light": 0}},
            },
            {
                "name": "fill",
                "translation": [2, 2.5, 2],
                "extensions": {"KHR_lights_punctual": {"light": 1}},
            },
            {
                "name": "camera",
                "camera": 0,
                "translation": [2.6, 2.0, 2.6],
                "rotation": [-0.1985, 0.3734, 0.0841, 0.9023],
            },
        ],
        "cameras": [
            {
                "type": "perspective",
                "perspective": {"yfov": 0.8, "znear": 0.05, "zfar": 50, "aspectRatio": 1},
            }
        ],
        "meshes": meshes,
        "materials": [
            {
                "name": "floor",
                "pbrMetallicRoughness": {
                    "baseColorTexture": {"index": 0},
                    "metallicFactor": 0,
                    "roughnessFactor": 0.8,
                },
                "normalTexture": {"index": 1},
            },
            {
                "name": "pedestal",
                "pbrMetallicRoughness": {
                    "baseColorFactor": [0.2, 0.2, 0.25, 1],
                    "metallicFactor": 0.6,
                    "roughnessFactor": 0.4,
                },
            },
            {
                "name": "shade",
                "doubleSided": True,
                "pbrMetallicRoughness": {
                    "baseColorFactor": [0.9, 0.3, 0.2, 1],
                    "metallicFactor": 0,
                    "roughnessFactor": 0.6,
                },
            },
        ],
        "textures": [{"source": 0, "sampler": 0}, {"source": 1, "sampler": 0}],
        "samplers": [{"wrapS": 10497, "wrapT": 10497}],
        "images": [{"uri": "base_color.png"}, {"uri": "normal.png"}],
        "buffers": [{"uri": "lamp.bin", "byteLength": len(blob)}],
        "bufferViews": views,
        "accessors": accessors,
    }
    directory.mkdir(parents=True, exist_ok=True)
    (directory / "lamp.gltf").write_text(json.dumps(doc, indent=1) + "\n")
    (directory / "lamp.bin").write_bytes(bytes(blob))
    (directory / "base_color.png").write_bytes(base_png)
    (directory / "normal.png").write_bytes(normal_png)


def arm(path: Path) -> None:
    """A 0.4 × 2 × 0.4 bar in 8 segments along +y, skinned to joints at y = 0 and y = 1."""

    rings = np.linspace(0.0, 2.0, 9)
    corners = np.array([[-0.2, -0.2], [0.2, -0.2], [0.2, 0.2], [-0.2, 0.2]])  # (x, z)
    positions = np.array([[x, y, z] for y in rings for x, z in corners], np.float32)
    faces = []
    for r in range(len(rings) - 1):
        for c in range(4):
            a, b = 4 * r + c, 4 * r + (c + 1) % 4
            faces += [a, b + 4, b, a, a + 4, b + 4]  # outward, counter-clockwise
    faces += [0, 1, 2, 0, 2, 3]  # bottom cap (−y)
    top = 4 * (len(rings) - 1)
    faces += [top, top + 2, top + 1, top, top + 3, top + 2]
    indices = np.array(faces, np.uint16)
    upper = np.clip((positions[:, 1] - 0.75) / 0.5, 0.0, 1.0)  # blend over y 0.75..1.25
    joints = np.tile(np.array([0, 1, 0, 0], np.uint8), (len(positions), 1))
    weights = np.zeros((len(positions), 4), np.float32)
    weights[:, 0], weights[:, 1] = 1.0 - upper, upper
    inverse_bind = np.stack([np.eye(4), np.eye(4)]).astype(np.float32)
    inverse_bind[1, 3, 1] = -1.0  # column-major T(0, −1, 0): the translation in row 3
    s45 = math.sin(math.pi / 4)
    times = np.array([0.0, 2.0], np.float32)
    rotations = np.array([[0, 0, 0, 1], [0, 0, s45, s45]], np.float32)
    blob = bytearray()
    views, accessors = [], []
    for array, kind, extra in [
        (positions, "VEC3", {"min": positions.min(0).tolist(), "max": positions.max(0).tolist()}),
        (indices, "SCALAR", {}),
        (joints, "VEC4", {}),
        (weights, "VEC4", {}),
        (inverse_bind, "MAT4", {}),
        (times, "SCALAR", {"min": [0.0], "max": [2.0]}),
        (rotations, "VEC4", {}),
    ]:
        add_accessor(blob, views, accessors, array, kind, **extra)
    doc = {
        "asset": {"version": "2.0", "generator": "examples/make_examples.py"},
        "scene": 0,
        "scenes": [{"nodes": [0, 1]}],
        "nodes": [
            {"name": "arm", "mesh": 0, "skin": 0},
            {"name": "shoulder", "children": [2]},
            {"name": "elbow", "translation": [0, 1, 0]},
        ],
        "meshes": [
            {
                "primitives": [
                    {
                        "attributes": {"POSITION": 0, "JOINTS_0": 2, "WEIGHTS_0": 3},
                        "indices": 1,
                        "material": 0,
                    }
                ]
            }
        ],
        "materials": [
            {
                "pbrMetallicRoughness": {
                    "baseColorFactor": [0.2, 0.5, 0.9, 1],
                    "metallicFactor": 0,
                    "roughnessFactor": 0.5,
                }
            }
        ],
        "skins": [{"joints": [1, 2], "inverseBindMatrices": 4}],
        "animations": [
            {
                "name": "bend",
                "channels": [{"sampler": 0, "target": {"node": 2, "path": "rotation"}}],
                "samplers": [{"input": 5, "output": 6, "interpolation": "LINEAR"}],
            }
        ],
        "buffers": [embedded_buffer(blob)],
        "bufferViews": views,
        "accessors": accessors,
    }
    path.write_text(json.dumps(doc, indent=1) + "\n")


def khr_materials(path: Path) -> None:
    """A wall behind a glass pane (KHR_materials_transmission + _volume + _ior), a box with
    KHR_materials_variants "red" (its default), "blue" and "glass", a lacquered box
    (KHR_materials_clearcoat) and a velvet one (KHR_materials_sheen); a directional light."""

    parts = [
        box((0.0, 0.0, -1.5), (6.0, 4.0, 0.1)),  # the wall
        box((-1.2, 0.0, 0.0), (1.6, 2.0, 0.1)),  # the pane
        box((1.2, -0.2, 0.0), (1.2, 1.2, 1.2)),  # the box with variants
        box((-0.45, -0.45, 0.9), (0.5, 0.5, 0.5)),  # lacquer: clearcoat
        box((0.3, -0.45, 1.1), (0.5, 0.5, 0.5)),  # velvet: sheen
    ]
    blob = bytearray()
    views, accessors, meshes = [], [], []
    for m, (pos, nor, _, idx) in enumerate(parts):
        attributes = {}
        for name, array in (
            ("POSITION", pos.astype(np.float32)),
            ("NORMAL", nor.astype(np.float32)),
            ("indices", idx.astype(np.uint16)),
        ):
            kind = "VEC3" if array.ndim == 2 else "SCALAR"
            extra = {}
            if name == "POSITION":
                extra = {"min": array.min(0).tolist(), "max": array.max(0).tolist()}
            attributes[name] = add_accessor(blob, views, accessors, array, kind, **extra)
        primitive = {
            "attributes": {"POSITION": attributes["POSITION"], "NORMAL": attributes["NORMAL"]},
            "indices": attributes["indices"],
            "material": [0, 1, 2, 4, 5][m],
        }
        if m == 2:
            primitive["extensions"] = {
                "KHR_materials_variants": {
                    "mappings": [
                        {"material": 2, "variants": [0]},
                        {"material": 3, "variants": [1]},
                        {"material": 1, "variants": [2]},
                    ]
                }
            }
        meshes.append({"primitives": [primitive]})

    def plain(name: str, rgb: list[float], roughness: float) -> dict:
        return {
            "name": name,
            "pbrMetallicRoughness": {
                "baseColorFactor": [*rgb, 1],
                "metallicFactor": 0,
                "roughnessFactor": roughness,
            },
        }

    glass = plain("glass", [1.0, 1.0, 1.0], 0.1)
    glass["extensions"] = {
        "KHR_materials_transmission": {"transmissionFactor": 1.0},
        "KHR_materials_volume": {
            "thicknessFactor": 0.1,
            "attenuationDistance": 0.2,
            "attenuationColor": [0.6, 0.9, 0.7],
        },
        "KHR_materials_ior": {"ior": 1.5},
    }
    lacquer = plain("lacquer", [0.05, 0.1, 0.4], 0.8)
    lacquer["extensions"] = {
        "KHR_materials_clearcoat": {"clearcoatFactor": 1.0, "clearcoatRoughnessFactor": 0.05}
    }
    velvet = plain("velvet", [0.3, 0.02, 0.05], 1.0)
    velvet["extensions"] = {
        "KHR_materials_sheen": {"sheenColorFactor": [1.0, 0.6, 0.6], "sheenRoughnessFactor": 0.4}
    }
    s45 = math.sin(math.pi / 8)
    doc = {
        "asset": {"version": "2.0", "generator": "examples/make_examples.py"},
        "extensionsUsed": [
            "KHR_materials_variants",
            "KHR_materials_transmission",
            "KHR_materials_volume",
            "KHR_materials_ior",
            "KHR_materials_clearcoat",
            "KHR_materials_sheen",
            "KHR_lights_punctual",
        ],
        "extensions": {
            "KHR_materials_variants": {
                "variants": [{"name": "red"}, {"name": "blue"}, {"name": "glass"}]
            },
            "KHR_lights_punctual": {"lights": [{"type": "directional", "intensity": 1.5}]},
        },
        "scene": 0,
        "scenes": [{"nodes": [0, 1, 2, 3, 4, 5, 6]}],
        "nodes": [
            {"name": "wall", "mesh": 0},
            {"name": "pane", "mesh": 1},
            {"name": "box", "mesh": 2},
            {"name": "lacquer", "mesh": 3},
            {"name": "velvet", "mesh": 4},
            {"name": "camera", "camera": 0, "translation": [0, 0.6, 5]},
            {  # shining down and away from the camera, turned 45° about x
                "name": "sun",
                "rotation": [-s45, 0, 0, math.cos(math.pi / 8)],
                "extensions": {"KHR_lights_punctual": {"light": 0}},
            },
        ],
        "cameras": [{"type": "perspective", "perspective": {"yfov": 0.7, "znear": 0.1}}],
        "meshes": meshes,
        "materials": [
            plain("wall", [0.9, 0.45, 0.15], 0.8),
            glass,
            plain("red", [0.8, 0.1, 0.1], 0.4),
            plain("blue", [0.1, 0.2, 0.8], 0.4),
            lacquer,
            velvet,
        ],
        "buffers": [embedded_buffer(blob)],
        "bufferViews": views,
        "accessors": accessors,
    }
    path.write_text(json.dumps(doc, indent=1) + "\n")


def main() -> int:
    lamp(HERE / "lamp")
    arm(HERE / "arm.gltf")
    khr_materials(HERE / "khr_materials.gltf")
    sys.path.insert(0, str(HERE.parent / "bench"))
    from scenes import SCENES

    target = HERE / "small_scene.glb"
    SCENES["small_scene"](target)
    made = [*(HERE / "lamp").iterdir(), target, HERE / "arm.gltf", HERE / "khr_materials.gltf"]
    for path in sorted(made):
        print(path.relative_to(HERE.parent), path.stat().st_size)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Compressed glTF files (tests/fixtures/compressed, made by its make_fixtures.sh with
gltf-transform from examples/small_scene.glb and examples/lamp/lamp.gltf) render what the
originals render: identical coverage and labels, depth within the quantization bound.

The bound: both encoders quantize POSITION to 14 bits over the mesh's largest extent E
(Draco: E / (2¹⁴ − 1) per step; gltf-transform's quantize for meshopt: [−1, 1] over the half
extent in steps of 1 / (2¹³ − 1), i.e. E / 16382), so a vertex moves at most
ε = √3/2 · E / 16382 (half a step on each axis) times the node's largest scale. Every point
of a triangle is a convex combination of its corners, so the surface moves at most ε, and a
pixel's depth along a ray at angle θ to the surface normal at most ε / cos θ: checked where
cos θ ≥ 0.5 (θ per pixel, from its ray and the flat-shaded face normal; 1.25× slack for
the tilt of the quantized triangle).
"""

from __future__ import annotations

import json
import math
import random
from pathlib import Path

import numpy as np
import pytest

from renderer.errors import LimitError, SceneError
from renderer.loading import load_scene_bytes, load_scene_file
from renderer.pipeline.camera import resolve_camera
from renderer.pipeline.geometry import gather_geometry
from renderer.render import render
from renderer.scene.gltf import load_gltf
from renderer.scene.posing import world_matrices
from renderer.settings import Limits, RenderSettings
from tests.helpers import pixel_rays
from tests.test_gltf_builder import QUAD_INDICES, QUAD_POSITIONS, GltfBuilder

ROOT = Path(__file__).resolve().parents[1]
FIXTURES = ROOT / "tests" / "fixtures" / "compressed"
ORIGINALS = {
    "small_scene": ROOT / "examples/small_scene.glb",
    "lamp": ROOT / "examples/lamp/lamp.gltf",
}
SETTINGS = RenderSettings(
    width=96, height=96, camera={"auto": True, "azimuth_deg": 30, "elevation_deg": 25}
)


def position_error_bound(scene) -> float:
    """ε: the largest distance a 14-bit quantized vertex of ``scene`` can move (world units)."""
    world = world_matrices(scene.nodes)
    bound = 0.0
    for node, matrix in zip(scene.nodes, world, strict=True):
        if node.mesh is None:
            continue
        scale = np.linalg.svd(matrix[:3, :3], compute_uv=False).max()
        for prim in scene.meshes[node.mesh].primitives:
            extent = float((prim.positions.max(0) - prim.positions.min(0)).max())
            bound = max(bound, math.sqrt(3) / 2 * extent / 16382 * scale)
    return bound


COMPRESSED = ["small_scene_draco", "small_scene_meshopt", "lamp_draco", "lamp_meshopt"]


def _pair(name: str):
    original = load_scene_file(ORIGINALS[name.rsplit("_", 1)[0]])
    compressed = load_scene_bytes((FIXTURES / f"{name}.glb").read_bytes(), f"{name}.glb")
    assert compressed.warnings == []
    return original, compressed


@pytest.mark.parametrize("name", COMPRESSED)
def test_every_vertex_within_the_quantization_bound(name: str) -> None:
    original, compressed = _pair(name)
    a = gather_geometry(original).positions.astype(np.float64)
    b = gather_geometry(compressed).positions.astype(np.float64)
    # the encoders may reorder and merge vertices: each original vertex's nearest decoded one
    nearest = np.sqrt(((a[:, None, :] - b[None, :, :]) ** 2).sum(axis=-1)).min(axis=1)
    assert nearest.max() <= position_error_bound(original)


@pytest.mark.parametrize("name", COMPRESSED)
def test_compressed_geometry_renders_the_same(name: str) -> None:
    original, compressed = _pair(name)
    settings = SETTINGS.model_copy(update={"shading": "flat"})  # normals out: face normals
    a, b = render(original, settings), render(compressed, settings)
    covered = a.color[..., 3] > 0
    np.testing.assert_array_equal(covered, b.color[..., 3] > 0)
    np.testing.assert_array_equal(a.labels, b.labels)
    camera = resolve_camera(original, settings)
    rays = pixel_rays(settings.width, settings.height, 45.0) @ camera.view[:3, :3]
    rays /= np.linalg.norm(rays, axis=-1, keepdims=True)
    cos = np.abs((a.normals * rays).sum(axis=-1))
    facing = covered & (cos >= 0.5)
    assert facing.sum() > 0.6 * covered.sum()
    bound = 1.25 * position_error_bound(original) / cos[facing]  # 1.25: the triangle's tilt
    error = np.abs(a.depth[facing] - b.depth[facing])
    assert (error <= bound).all(), (error.max(), bound.min())


def test_lossless_webp_textures_render_identically() -> None:
    original = load_scene_file(ORIGINALS["lamp"])
    webp = load_scene_bytes((FIXTURES / "lamp_webp.glb").read_bytes(), "lamp_webp.glb")
    assert webp.warnings == []
    assert {t.image.mime for m in webp.materials for t in m.textures.values()} == {"image/webp"}
    a, b = render(original, SETTINGS), render(webp, SETTINGS)
    np.testing.assert_array_equal(a.color, b.color)
    np.testing.assert_array_equal(a.depth, b.depth)


# -- malformed compressed data -----------------------------------------------------------


def _meshopt_quad(encoded: bytes, count: int = 4) -> GltfBuilder:
    """The quad with POSITION in an EXT_meshopt_compression view holding ``encoded``."""
    b = GltfBuilder()
    b.mesh(QUAD_POSITIONS, QUAD_INDICES)
    data = b.view(encoded)
    b.doc["bufferViews"][0]["extensions"] = {
        "EXT_meshopt_compression": {
            "buffer": 0,
            "byteOffset": b.doc["bufferViews"][data]["byteOffset"],
            "byteLength": len(encoded),
            "byteStride": 12,
            "count": count,
            "mode": "ATTRIBUTES",
        }
    }
    b.doc["extensionsRequired"] = ["EXT_meshopt_compression"]
    return b


def test_meshopt_round_trip_and_corrupt_data() -> None:
    import meshoptimizer

    encoded = meshoptimizer.encode_vertex_buffer(QUAD_POSITIONS, 4, 12)
    scene = load_gltf(_meshopt_quad(bytes(encoded)).gltf())
    np.testing.assert_array_equal(scene.meshes[0].primitives[0].positions, QUAD_POSITIONS)
    with pytest.raises(SceneError) as error:
        load_gltf(_meshopt_quad(b"\xa0" + b"\x07" * 20).gltf())
    assert error.value.errors[0]["loc"] == "/bufferViews/0/extensions/EXT_meshopt_compression"
    assert "corrupt EXT_meshopt_compression data" in error.value.errors[0]["msg"]


def test_meshopt_count_is_checked_before_decoding() -> None:
    b = _meshopt_quad(b"\xa0" + b"\x00" * 20, count=10**9)
    with pytest.raises(LimitError) as error:
        load_gltf(b.gltf(), limits=Limits(max_triangles=1000))
    loc = error.value.errors[0]["loc"]
    assert loc == "/bufferViews/0/extensions/EXT_meshopt_compression/count"


@pytest.mark.parametrize("name", ["small_scene_draco", "small_scene_meshopt"])
def test_random_byte_damage_is_a_scene_error_or_a_valid_scene(name: str) -> None:
    # 40 seeded trials of 1..8 bytes overwritten inside one compressed stream: every outcome is
    # a SceneError naming a glTF path, or a scene that loads (damage the codec cannot see)
    blob = (FIXTURES / f"{name}.glb").read_bytes()
    length = int.from_bytes(blob[12:16], "little")
    doc = json.loads(blob[20 : 20 + length])
    streams = [
        v["extensions"]["EXT_meshopt_compression"]
        for v in doc["bufferViews"]
        if "EXT_meshopt_compression" in v.get("extensions", {})
    ] + [
        doc["bufferViews"][p["extensions"]["KHR_draco_mesh_compression"]["bufferView"]]
        for m in doc["meshes"]
        for p in m["primitives"]
        if "KHR_draco_mesh_compression" in p.get("extensions", {})
    ]
    rng = random.Random(9)
    for _ in range(40):
        damaged = bytearray(blob)
        stream = rng.choice(streams)
        start = 20 + length + 8 + stream.get("byteOffset", 0)
        for _ in range(rng.randint(1, 8)):
            damaged[start + rng.randrange(stream["byteLength"])] = rng.randrange(256)
        try:
            load_gltf(bytes(damaged))
        except SceneError as error:
            assert str(error.errors[0]["loc"]).startswith(
                ("/meshes/", "/bufferViews/", "/accessors/")
            )


def test_corrupt_draco_data_names_the_primitive() -> None:
    b = GltfBuilder()
    b.mesh(QUAD_POSITIONS, QUAD_INDICES)
    prim = b.doc["meshes"][0]["primitives"][0]
    prim["extensions"] = {
        "KHR_draco_mesh_compression": {
            "bufferView": b.view(b"DRACO\x02\x02" + b"\xff" * 40),
            "attributes": {"POSITION": 0},
        }
    }
    with pytest.raises(SceneError) as error:
        load_gltf(b.gltf())
    loc = error.value.errors[0]["loc"]
    assert loc == "/meshes/0/primitives/0/extensions/KHR_draco_mesh_compression"


def test_draco_round_trip_by_hand() -> None:
    # DracoPy's own encoder (no quantization of floats: lossless) → the quad's exact corners
    import DracoPy

    encoded = DracoPy.encode(QUAD_POSITIONS, QUAD_INDICES.reshape(-1, 3), preserve_order=True)
    b = GltfBuilder()
    b.mesh(QUAD_POSITIONS, QUAD_INDICES)
    prim = b.doc["meshes"][0]["primitives"][0]
    for accessor in (prim["attributes"]["POSITION"], prim["indices"]):
        del b.doc["accessors"][accessor]["bufferView"]
    position_id = DracoPy.decode(encoded).get_attribute_by_type(0)["unique_id"]
    prim["extensions"] = {
        "KHR_draco_mesh_compression": {
            "bufferView": b.view(encoded),
            "attributes": {"POSITION": position_id},
        }
    }
    got = load_gltf(b.gltf()).meshes[0].primitives[0]
    # 14-bit quantization over [−1, 1] puts ±1 on the grid: the corners come back exactly,
    # the same triangles with the same winding (each rotated to start at its least corner)
    assert _triangles(got.positions, got.indices) == _triangles(
        QUAD_POSITIONS, QUAD_INDICES.reshape(-1, 3)
    )


def _triangles(positions: np.ndarray, faces: np.ndarray) -> list[tuple]:
    out = []
    for face in np.asarray(faces):
        corners = [tuple(np.round(positions[i], 6).tolist()) for i in face]
        k = corners.index(min(corners))
        out.append(tuple(corners[k:] + corners[:k]))
    return sorted(out)

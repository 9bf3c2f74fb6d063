"""Primitive modes, computed normals and generated tangents."""

from __future__ import annotations

import numpy as np
import pytest

from renderer.scene.gltf import load_gltf
from tests.test_gltf_builder import QUAD_INDICES, QUAD_POSITIONS, QUAD_UVS, GltfBuilder, png_bytes

STRIP = np.array([[0, 0, 0], [0, 1, 0], [1, 0, 0], [1, 1, 0], [2, 0, 0]], np.float32)


def load_first(b: GltfBuilder):
    b.scene(b.node(mesh=0))
    scene = load_gltf(b.glb())
    return scene, scene.meshes[0].primitives[0]


def signed_areas(prim) -> np.ndarray:
    p = prim.positions.astype(np.float64)
    a, b_, c = (p[prim.indices[:, k]] for k in range(3))
    return np.cross(b_ - a, c - a)[:, 2] / 2


def test_triangle_strip_alternates_winding_to_stay_ccw() -> None:
    # zig-zag 0(0,0) 1(0,1) 2(1,0) 3(1,1) 4(2,0): the first triangle (0,1,2) is clockwise seen
    # from +Z; the spec's ordering (0,1,2), (1,3,2), (2,3,4) keeps all three wound alike
    b = GltfBuilder()
    b.mesh(STRIP, np.arange(5, dtype=np.uint8), mode=5)
    _, prim = load_first(b)
    np.testing.assert_array_equal(prim.indices, [[0, 1, 2], [1, 3, 2], [2, 3, 4]])
    areas = signed_areas(prim)
    np.testing.assert_allclose(areas, [-0.5, -0.5, -0.5])


def test_triangle_fan() -> None:
    fan = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [-1, 1, 0]], np.float32)
    b = GltfBuilder()
    b.mesh(fan, np.arange(5, dtype=np.uint16), mode=6)
    _, prim = load_first(b)
    # glTF: triangle i = (v_{i+1}, v_{i+2}, v_0)
    np.testing.assert_array_equal(prim.indices, [[1, 2, 0], [2, 3, 0], [3, 4, 0]])
    np.testing.assert_allclose(signed_areas(prim), [0.5, 0.5, 0.5])


def test_strip_drops_stitching_degenerates() -> None:
    b = GltfBuilder()
    b.mesh(STRIP, np.array([0, 1, 2, 2, 3, 4], np.uint8), mode=5)
    _, prim = load_first(b)
    # candidates (0,1,2), (1,2,2), (2,2,3), (2,4,3): the two with a repeated vertex go
    np.testing.assert_array_equal(prim.indices, [[0, 1, 2], [2, 4, 3]])


def test_non_indexed_strip_without_normals_is_flattened() -> None:
    b = GltfBuilder()
    b.mesh(STRIP, mode=5)
    _, prim = load_first(b)
    # 3 triangles, de-indexed to 9 vertices with one face normal each
    assert prim.positions.shape == (9, 3)
    np.testing.assert_array_equal(prim.indices, np.arange(9).reshape(3, 3))
    np.testing.assert_array_equal(prim.positions[3:6], STRIP[[1, 3, 2]])
    np.testing.assert_array_equal(prim.normals, np.tile([0, 0, -1], (9, 1)))


@pytest.mark.parametrize(
    ("mode", "lines", "points"),
    [(0, None, [0, 1, 2, 0, 2, 3]), (1, [[0, 1], [2, 0], [2, 3]], None)],
)
def test_points_and_lines_keep_their_vertices_and_no_triangles(mode, lines, points) -> None:
    b = GltfBuilder()
    b.mesh(QUAD_POSITIONS, QUAD_INDICES)
    b.doc["meshes"][0]["primitives"].append(dict(b.doc["meshes"][0]["primitives"][0], mode=mode))
    scene, _ = load_first(b)
    prim = scene.meshes[0].primitives[1]
    assert prim.indices.shape == (0, 3) and scene.warnings == []
    assert (None if prim.lines is None else prim.lines.tolist()) == lines
    assert (None if prim.points is None else prim.points.tolist()) == points


def test_flat_normals_for_unindexed_triangles() -> None:
    # two triangles of a tent: x-z slope facing (−1, 0, 1)/√2 and (1, 0, 1)/√2
    tent = np.array([[-1, 0, 0], [0, 0, 1], [0, 1, 1], [0, 0, 1], [1, 0, 0], [0, 1, 1]], np.float32)
    b = GltfBuilder()
    b.mesh(tent)
    _, prim = load_first(b)
    s = 1 / np.sqrt(2)
    expected = np.array([[-s, 0, s]] * 3 + [[s, 0, s]] * 3)
    np.testing.assert_allclose(prim.normals, expected, atol=1e-6)
    np.testing.assert_array_equal(prim.indices, [[0, 1, 2], [3, 4, 5]])


def test_smooth_area_weighted_normals_for_indexed_triangles() -> None:
    # shared edge vertices 1 and 2; triangle A (area 0.5) faces (-1,0,1)/√2 scaled by a large
    # triangle B (area 2) facing (1,0,1)/√2 ... area weighting makes the shared normal lean to B
    positions = np.array([[-1, 0, 0], [0, 0, 1], [0, 1, 1], [2, 0, -1]], np.float32)
    b = GltfBuilder()
    b.mesh(positions, np.array([0, 1, 2, 1, 3, 2], np.uint8))
    _, prim = load_first(b)
    n_a = np.cross(positions[1] - positions[0], positions[2] - positions[0])
    n_b = np.cross(positions[3] - positions[1], positions[2] - positions[1])
    shared = (n_a + n_b) / np.linalg.norm(n_a + n_b)
    np.testing.assert_allclose(prim.normals[0], n_a / np.linalg.norm(n_a), atol=1e-6)
    np.testing.assert_allclose(prim.normals[3], n_b / np.linalg.norm(n_b), atol=1e-6)
    np.testing.assert_allclose(prim.normals[1], shared, atol=1e-6)
    np.testing.assert_allclose(prim.normals[2], shared, atol=1e-6)
    assert np.linalg.norm(n_b) > np.linalg.norm(n_a)  # the weighting matters


def test_supplied_normals_are_renormalized() -> None:
    b = GltfBuilder()
    b.mesh(QUAD_POSITIONS, QUAD_INDICES, NORMAL=np.tile([0, 0, 2], (4, 1)).astype(np.float32))
    _, prim = load_first(b)
    np.testing.assert_array_equal(prim.normals, np.tile([0, 0, 1], (4, 1)))


def normal_mapped_quad(uvs: np.ndarray, tangents: np.ndarray | None = None) -> GltfBuilder:
    b = GltfBuilder()
    tex = b.texture(png_bytes(np.full((2, 2, 3), 128)))
    b.add("materials", {"normalTexture": {"index": tex, "scale": 0.5}})
    attrs = {"NORMAL": np.tile([0, 0, 1], (4, 1)).astype(np.float32), "TEXCOORD_0": uvs}
    if tangents is not None:
        attrs["TANGENT"] = tangents
    b.mesh(QUAD_POSITIONS, QUAD_INDICES, material=0, **attrs)
    return b


def test_generated_tangents_follow_du_with_right_handedness() -> None:
    # standard glTF mapping: u grows along +x, v grows along −y (v runs down the image)
    _, prim = load_first(normal_mapped_quad(QUAD_UVS))
    assert prim.tangents.shape == (4, 4)
    np.testing.assert_allclose(prim.tangents, np.tile([1, 0, 0, 1], (4, 1)), atol=1e-6)
    # bitangent = cross(N, T) × w points up the image: along −dP/dv = +y
    bitangent = np.cross(prim.normals, prim.tangents[:, :3]) * prim.tangents[:, 3:]
    np.testing.assert_allclose(bitangent, np.tile([0, 1, 0], (4, 1)), atol=1e-6)


def test_generated_tangents_for_mirrored_uvs_flip_handedness() -> None:
    mirrored = QUAD_UVS.copy()
    mirrored[:, 0] = 1 - mirrored[:, 0]  # u grows along −x
    _, prim = load_first(normal_mapped_quad(mirrored))
    np.testing.assert_allclose(prim.tangents, np.tile([-1, 0, 0, -1], (4, 1)), atol=1e-6)


def test_generated_tangents_are_orthogonal_to_curved_normals() -> None:
    # a bent quad: normals tilted towards ±x; tangents must be ⟂ N, unit, and close to dP/du
    normals = np.array([[-0.6, 0, 0.8], [0.6, 0, 0.8], [0.6, 0, 0.8], [-0.6, 0, 0.8]], np.float32)
    b = GltfBuilder()
    tex = b.texture(png_bytes(np.full((2, 2, 3), 128)))
    b.add("materials", {"normalTexture": {"index": tex}})
    b.mesh(QUAD_POSITIONS, QUAD_INDICES, material=0, NORMAL=normals, TEXCOORD_0=QUAD_UVS)
    _, prim = load_first(b)
    t = prim.tangents[:, :3]
    np.testing.assert_allclose(np.sum(t * prim.normals, axis=1), 0, atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(t, axis=1), 1, atol=1e-6)
    # Gram-Schmidt of (1, 0, 0) against (∓0.6, 0, 0.8): (0.8, 0, ±0.6)
    np.testing.assert_allclose(
        t, [[0.8, 0, 0.6], [0.8, 0, -0.6], [0.8, 0, -0.6], [0.8, 0, 0.6]], atol=1e-6
    )


def test_supplied_tangents_are_kept() -> None:
    tangents = np.tile([0, 1, 0, -1], (4, 1)).astype(np.float32)
    _, prim = load_first(normal_mapped_quad(QUAD_UVS, tangents))
    np.testing.assert_array_equal(prim.tangents, tangents)


def test_no_tangents_without_a_normal_map() -> None:
    b = GltfBuilder()
    b.mesh(QUAD_POSITIONS, QUAD_INDICES, TEXCOORD_0=QUAD_UVS)
    _, prim = load_first(b)
    assert prim.tangents is None
    assert prim.material is None


@pytest.mark.parametrize("indexed", [True, False])
def test_array_types_and_shapes(indexed) -> None:
    b = normal_mapped_quad(QUAD_UVS)
    prim_doc = b.doc["meshes"][0]["primitives"][0]
    colours = b.accessor(np.tile(np.array([255, 128, 0], np.uint8), (4, 1)), normalized=True)
    prim_doc["attributes"]["COLOR_0"] = colours
    if not indexed:
        del prim_doc["indices"]
        del prim_doc["attributes"]["NORMAL"]
    _, prim = load_first(b)
    v = prim.positions.shape[0]
    assert v == (4 if indexed else 3)  # non-indexed: 4 vertices = one triangle, flattened
    for array, shape in [
        (prim.positions, (v, 3)),
        (prim.normals, (v, 3)),
        (prim.uvs[0], (v, 2)),
        (prim.colors, (v, 4)),
        (prim.tangents, (v, 4)),
    ]:
        assert array.dtype == np.float32 and array.shape == shape
    assert prim.indices.dtype == np.int64 and prim.indices.shape[1] == 3
    np.testing.assert_allclose(prim.colors[0], [1, 128 / 255, 0, 1], rtol=1e-6)


def test_morph_targets_with_default_mesh_weights() -> None:
    # rest pose = base + Σ wᵢ·targetᵢ; target 0 lifts vertex 2 by 1 in z, target 1 moves all +x
    b = GltfBuilder()
    b.mesh(QUAD_POSITIONS, QUAD_INDICES, NORMAL=np.tile([0, 0, 1], (4, 1)).astype(np.float32))
    lift = np.zeros((4, 3), np.float32)
    lift[2, 2] = 1
    shift = np.tile([1, 0, 0], (4, 1)).astype(np.float32)
    b.doc["meshes"][0]["primitives"][0]["targets"] = [
        {"POSITION": b.accessor(lift)},
        {"POSITION": b.accessor(shift)},
    ]
    b.doc["meshes"][0]["weights"] = [0.5, 0.25]
    scene, prim = load_first(b)
    expected = QUAD_POSITIONS + 0.5 * lift + 0.25 * shift
    np.testing.assert_allclose(prim.positions, expected, atol=1e-7)
    np.testing.assert_array_equal(prim.normals, np.tile([0, 0, 1], (4, 1)))  # no NORMAL deltas
    assert scene.warnings == []


def test_warnings_are_capped() -> None:
    b = GltfBuilder()
    b.mesh(QUAD_POSITIONS, QUAD_INDICES)
    b.doc["meshes"][0]["primitives"] += [{"attributes": {}}] * 30
    scene, _ = load_first(b)
    assert len(scene.warnings) == 21
    assert scene.warnings[19] == "/meshes/0/primitives/20: no POSITION attribute; skipped"
    assert scene.warnings[20] == "... and 10 more warnings"

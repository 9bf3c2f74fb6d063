"""renderer.scene.meshops: the one implementation of normals, tangents and node matrices that
glTF and native scenes share (expected values worked out by hand)."""

from __future__ import annotations

import base64
import math

import numpy as np
import pytest

from renderer.pipeline.geometry import gather_geometry
from renderer.scene.gltf import load_gltf
from renderer.scene.meshops import generate_tangents, quaternion_matrix, trs_matrix
from renderer.scene.native import load_native
from renderer.scene.primitives import uv_sphere
from tests.test_gltf_builder import GltfBuilder, png_bytes


def test_tangents_by_hand_angle_weighted_gram_schmidt_and_handedness() -> None:
    # Four triangles facing +Z (glTF uvs: v runs down the image, so B = −∂P/∂v points up).
    positions = np.array(
        [
            [0, 0, 0], [1, 0, 0], [0, 1, 0], [-1, 1, 0],  # A = (0, 1, 2), B = (0, 2, 3)
            [2, 0, 0], [3, 0, 0], [2, 1, 0],  # C: u mirrored
            [5, 0, 0], [5, 1, 0], [4, 0, 0],  # D: tilted vertex normals
        ],
        np.float64,
    )  # fmt: skip
    uvs = np.array(
        [
            [0, 0], [1, 0], [0, -1], [-1, -2],
            [0, 0], [-1, 0], [0, -1],
            [0, 0], [1, 0], [0, -1],
        ],
        np.float64,
    )  # fmt: skip
    # A: u = x, v = −y → ∂P/∂u = +X, ∂P/∂v = −Y. B (sharing vertices 0 and 2 with A):
    # (0, 1, 0) = 0·∂P/∂u − 1·∂P/∂v and (−1, 1, 0) = −1·∂P/∂u − 2·∂P/∂v → ∂P/∂u = (1, 1, 0).
    indices = np.array([[0, 1, 2], [0, 2, 3], [4, 5, 6], [7, 8, 9]], np.int64)
    normals = np.tile([0.0, 0.0, 1.0], (10, 1))
    normals[7:] = [0.0, 0.6, 0.8]
    t = generate_tangents(positions, normals, uvs, indices)
    assert t.dtype == np.float32 and t.shape == (10, 4)
    x, xy = np.array([1.0, 0, 0]), np.array([1.0, 1, 0]) / math.sqrt(2)

    def unit(v: np.ndarray) -> list[float]:
        return list(v / np.linalg.norm(v))

    expected = np.array(
        [
            # vertex 0: A's corner is 90°, B's 45° → T ∝ (π/2)·X + (π/4)·(X + Y)/√2
            [*unit(math.pi / 2 * x + math.pi / 4 * xy), 1],
            [1, 0, 0, 1],  # only in A
            # vertex 2: A's corner is 45°, B's 90°
            [*unit(math.pi / 4 * x + math.pi / 2 * xy), 1],
            [*xy, 1],  # only in B
            # C: ∂P/∂u = −X, cross(N, T) = −Y against B = +Y → w = −1
            [-1, 0, 0, -1],
            [-1, 0, 0, -1],
            [-1, 0, 0, -1],
            # D: ∂P/∂u = +Y made orthogonal to N = (0, .6, .8): Y − .6 N = (0, .64, −.48) → unit
            [0, 0.8, -0.6, 1],
            [0, 0.8, -0.6, 1],
            [0, 0.8, -0.6, 1],
        ]
    )
    np.testing.assert_allclose(t, expected, atol=1e-6)
    # the area-weighted average (the implementation this one replaced for glTF) gives
    # (X + (X + Y)/√2)/|…| at vertex 0 (equal areas): the corner-angle weights are MikkTSpace's
    assert abs(t[0, 0] - unit(x + xy)[0]) > 0.03


def _bumpy_mesh() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A distorted uv sphere: irregular triangles, normals not the face normals, uvs skewed."""
    prim = uv_sphere(1.0, 12, 8)
    p = prim.positions.astype(np.float64)
    p = p * (1.0 + 0.15 * np.sin(3.0 * p[:, :1]) * np.cos(2.0 * p[:, 1:2]))
    uv = prim.uvs[0].astype(np.float64)
    uv = np.stack([uv[:, 0] + 0.3 * uv[:, 1] ** 2, uv[:, 1] - 0.2 * uv[:, 0]], axis=1)
    return (
        p.astype(np.float32),
        prim.normals.astype(np.float32),
        uv.astype(np.float32),
        prim.indices.astype(np.int64),
    )


def test_gltf_and_native_scenes_of_the_same_mesh_get_identical_tangents() -> None:
    positions, normals, uvs, indices = _bumpy_mesh()
    normal_map = png_bytes(np.full((2, 2, 4), [128, 128, 255, 255], np.uint8))

    b = GltfBuilder()
    image = b.image(normal_map)
    texture = b.add("textures", {"source": image})
    material = b.add("materials", {"normalTexture": {"index": texture}})
    mesh = b.mesh(positions, indices.astype(np.uint32), material=material,
                  NORMAL=normals, TEXCOORD_0=uvs)  # fmt: skip
    b.scene(b.node(mesh=mesh))
    gltf_scene = load_gltf(b.glb())

    native_scene = load_native(
        {
            "meshes": [
                {
                    "type": "mesh",
                    "positions": positions.tolist(),
                    "indices": indices.tolist(),
                    "normals": normals.tolist(),
                    "uvs": uvs.tolist(),
                    "material": 0,
                }
            ],
            "materials": [
                {"textures": {"normal": {"image": base64.b64encode(normal_map).decode()}}}
            ],
        }
    )
    from_gltf = gather_geometry(gltf_scene).tangents
    from_native = gather_geometry(native_scene).tangents
    assert from_gltf.shape == from_native.shape == (positions.shape[0], 4)
    assert np.any(from_gltf[:, 3] != 0)
    np.testing.assert_array_equal(from_gltf, from_native)
    # and both are the meshops tangents of the mesh
    direct = generate_tangents(positions, normals, uvs, indices)
    np.testing.assert_allclose(from_native, direct, atol=1e-6)


def test_quaternion_and_trs_matrices_by_hand() -> None:
    h = math.sqrt(0.5)
    # 90° about +Z maps +X to +Y; the quaternion is normalized first
    np.testing.assert_allclose(
        quaternion_matrix([0, 0, 2 * h, 2 * h]), [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-15
    )
    m = trs_matrix([1, 2, 3], [0, 0, h, h], [2, 3, 4])
    # T · R · S applied to (1, 0, 0): scaled to (2, 0, 0), rotated to (0, 2, 0), moved
    np.testing.assert_allclose(m @ [1, 0, 0, 1], [1, 4, 3, 1], atol=1e-12)
    np.testing.assert_allclose(m @ [0, 1, 0, 1], [-2, 2, 3, 1], atol=1e-12)
    np.testing.assert_array_equal(trs_matrix(), np.eye(4))


@pytest.mark.parametrize("rotation", [[0.0, 0.0, 0.0, 1.0], [0.1, -0.7, 0.3, 0.6]])
def test_gltf_and_native_nodes_place_a_mesh_identically(rotation: list[float]) -> None:
    tri = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32)
    placement = {"translation": [0.5, -1.0, 2.0], "rotation": rotation, "scale": [1.0, 2.0, 3.0]}
    b = GltfBuilder()
    b.scene(b.node(mesh=b.mesh(tri, np.array([0, 1, 2], np.uint16)), **placement))
    native = load_native({"meshes": [{"type": "mesh", "positions": tri.tolist(), **placement}]})
    np.testing.assert_allclose(
        gather_geometry(load_gltf(b.glb())).positions,
        gather_geometry(native).positions,
        atol=1e-12,
    )

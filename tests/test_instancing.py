"""Instanced draws (issue 10): a scene of many placed copies of a few meshes renders exactly as
the same triangles flattened by hand into one mesh: the same depth bits, the same colours and
normals, the same coverage, and triangle ids that map one to one (the instanced scene's in
object order, each object's label its index + 1), with both kernel implementations.

The placements are exact in float32 (translations in quarters; permutations, mirrors and
power-of-two scales), so the flattened world positions equal the instanced ones bit for bit,
and the objects stand apart (no depth ties whose winner depends on triangle order)."""

from __future__ import annotations

import numpy as np
import pytest

from renderer.loading import load_scene_document
from renderer.render import render
from renderer.scene import primitives
from renderer.scene.gltf import load_gltf
from renderer.scene.model import Mesh, Node, Primitive, Scene
from renderer.settings import RenderSettings
from tests.test_gltf_builder import GltfBuilder

LINEAR = [  # linear parts (rows), exact in float32
    np.eye(3),
    np.array([[0.0, 1, 0], [0, 0, 1], [1, 0, 0]]),  # a rotation permuting the axes
    np.diag([-1.0, 1, 1]),  # a mirror: the winding flips
    np.diag([2.0, 0.5, 1]),
    np.array([[0.0, 0, -2], [0, 1, 0], [0.5, 0, 0]]),
]
FACING = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])  # 90° about X: +Y → +Z
MATERIALS = [
    {"color": [0.9, 0.2, 0.1, 1], "roughness": 0.4},
    {"color": [0.1, 0.8, 0.2, 0.5], "alpha_mode": "blend"},
    {"color": [0.2, 0.3, 0.9, 0.3], "alpha_mode": "mask", "alpha_cutoff": 0.5},  # discarded
    {"color": [0.7, 0.7, 0.2, 0.8], "alpha_mode": "mask", "alpha_cutoff": 0.5},  # kept
]
LIGHTS = [
    {"type": "directional", "direction": [-0.3, -1, -0.5], "intensity": 1.5},
    {"type": "point", "position": [2, 3, 6], "intensity": 20},
]
CAMERA = {"eye": [1.0, 2.0, 14.0], "target": [0.0, 0.0, -1.0], "yfov_deg": 60}


def _objects() -> list[tuple[str, np.ndarray, int | None]]:
    """(kind, (4, 4) placement, material) of 36 objects: cubes of every linear part and
    material, every seventh a plane turned to face the camera (+Y to +Z)."""
    out = []
    for i in range(36):
        m = np.eye(4)
        plane = i % 7 == 3
        m[:3, :3] = FACING if plane else LINEAR[i % len(LINEAR)]
        m[:3, 3] = [2.5 * (i % 6) - 6.25, 2.5 * (i // 6) - 6.25, -(i % 4)]
        material = None if i % 5 == 4 else i % len(MATERIALS)
        out.append(("plane" if plane else "cube", m, material))
    return out


def _native(objects: list) -> dict:
    meshes = []
    for kind, m, material in objects:
        mesh = {"type": kind, "matrix": m.T.reshape(-1).tolist()}  # column-major
        if kind == "cube":
            mesh["size"] = 1.0
        else:
            mesh.update(size=1.5, subdivisions=2)
        if material is not None:
            mesh["material"] = material
        meshes.append(mesh)
    return {"meshes": meshes, "materials": MATERIALS, "lights": LIGHTS}


def _generated(kind: str) -> Primitive:
    return primitives.cube(1.0) if kind == "cube" else primitives.plane(1.5, 2)


def _flattened(
    objects: list, like: Scene, extra_nodes: list[Node]
) -> tuple[Scene, np.ndarray, np.ndarray]:
    """The objects as one mesh (a primitive per material, world positions and normals by
    hand), the nodes ``extra_nodes`` (lights) beside it; with the flattened triangle id of
    every instanced triangle and the object of every instanced triangle."""
    groups: dict[int | None, list] = {}
    first = 0
    owner = []
    for index, (kind, m, material) in enumerate(objects):
        prim = _generated(kind)
        linear, t = m[:3, :3], m[:3, 3]
        p = prim.positions.astype(np.float64) @ linear.T + t
        n = prim.normals.astype(np.float64) @ np.linalg.inv(linear)  # (L⁻ᵀ n) as rows
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        f = prim.indices if np.linalg.det(linear) > 0 else prim.indices[:, [0, 2, 1]]
        groups.setdefault(material, []).append((p, n, f, prim.uvs[0], first))
        first += f.shape[0]
        owner += [index] * f.shape[0]
    flat_id = np.empty(first, np.int64)
    prims, next_id = [], 0
    for material, parts in groups.items():
        base = 0
        for _, _, f, _, start in parts:
            flat_id[start : start + f.shape[0]] = next_id + np.arange(f.shape[0])
            next_id += f.shape[0]
        faces = []
        for p, _, f, _, _ in parts:
            faces.append(f + base)
            base += p.shape[0]
        prims.append(
            Primitive(
                positions=np.concatenate([q[0] for q in parts]).astype(np.float32),
                indices=np.concatenate(faces),
                normals=np.concatenate([q[1] for q in parts]).astype(np.float32),
                uvs=[np.concatenate([q[3] for q in parts])],
                material=material,
            )
        )
    nodes = [Node(mesh=0), *extra_nodes]
    scene = Scene(
        meshes=[Mesh(primitives=prims)],
        materials=like.materials,
        nodes=nodes,
        roots=list(range(len(nodes))),
        lights=like.lights,
    )
    return scene, flat_id, np.array(owner)


def _assert_same(instanced, flat, flat_id: np.ndarray, owner: np.ndarray) -> None:
    covered = instanced.triangle_ids >= 0
    np.testing.assert_array_equal(covered, flat.triangle_ids >= 0)
    assert covered.sum() > 500  # the objects fill a good part of the frame
    np.testing.assert_array_equal(instanced.depth, flat.depth)  # bit for bit, inf included
    np.testing.assert_array_equal(
        flat_id[instanced.triangle_ids[covered]], flat.triangle_ids[covered]
    )
    np.testing.assert_array_equal(
        instanced.labels[covered], owner[instanced.triangle_ids[covered]] + 1
    )
    np.testing.assert_array_equal(instanced.color, flat.color)
    np.testing.assert_array_equal(instanced.normals, flat.normals)


SETTINGS = [
    {"shading": "phong", "shadows": True},
    {"shading": "gouraud", "samples": 4},
    {"shading": "flat", "cull_backfaces": True},
]


@pytest.mark.parametrize("kernels", ["numba", "numpy"])
@pytest.mark.parametrize("extra", SETTINGS, ids=[s["shading"] for s in SETTINGS])
def test_native_objects_render_as_the_same_triangles_in_one_mesh(kernels: str, extra: dict):
    objects = _objects()
    instanced_scene = load_scene_document(_native(objects))
    draws = instanced_scene.instanced_draws()
    assert len(draws) == 2  # the cubes (of every material) and the planes: two draws
    assert sorted(d.count for d in draws) == [5, 31]
    flat_scene, flat_id, owner = _flattened(
        objects, instanced_scene, instanced_scene.nodes[len(objects) :]
    )
    settings = RenderSettings(width=96, height=96, camera=CAMERA, **extra)
    instanced = render(instanced_scene, settings, kernels=kernels)
    flat = render(flat_scene, settings, kernels=kernels)
    assert instanced.stats["triangles"] == flat.stats["triangles"] == owner.size
    _assert_same(instanced, flat, flat_id, owner)
    seen = set(np.unique(instanced.labels)) - {0}
    hidden = {i + 1 for i, (_, _, m) in enumerate(objects) if m == 2}  # masked away
    assert seen and not seen & hidden


def test_gltf_nodes_sharing_a_mesh_render_as_one_flattened_mesh():
    cube = _generated("cube")
    b = GltfBuilder()
    b.mesh(cube.positions, cube.indices.astype(np.uint16), NORMAL=cube.normals)
    # a parent scaling by 2 and moving; children placed in its frame, some mirrored
    children = []
    for i in range(12):
        scale = [-1.0, 1.0, 1.0] if i % 3 == 1 else [1.0, 1.0, 1.0]
        children.append(
            b.node(
                mesh=0, translation=[1.5 * (i % 4) - 2.25, 1.5 * (i // 4) - 1.5, 0.0], scale=scale
            )
        )
    root = b.node(children=children, translation=[0.0, 0.5, -1.0], scale=[2.0, 2.0, 2.0])
    b.scene(root)
    scene = load_gltf(b.glb())
    (draw,) = scene.instanced_draws()
    assert draw.count == 12 and list(draw.nodes) == children
    objects = []
    for i in range(12):
        m = np.eye(4)
        m[:3, :3] = np.diag([-2.0 if i % 3 == 1 else 2.0, 2.0, 2.0])
        m[:3, 3] = [3.0 * (i % 4) - 4.5, 3.0 * (i // 4) - 3.0 + 0.5, -1.0]
        objects.append(("cube", m, None))
    flat_scene, flat_id, owner = _flattened(objects, scene, [])
    settings = RenderSettings(width=64, height=48, camera=CAMERA)
    instanced, flat = render(scene, settings), render(flat_scene, settings)
    covered = instanced.triangle_ids >= 0
    assert covered.sum() > 300
    np.testing.assert_array_equal(instanced.depth, flat.depth)
    np.testing.assert_array_equal(
        flat_id[instanced.triangle_ids[covered]], flat.triangle_ids[covered]
    )
    np.testing.assert_array_equal(instanced.color, flat.color)
    # glTF labels: node index + 1 of each child
    np.testing.assert_array_equal(
        instanced.labels[covered], np.array(children)[owner[instanced.triangle_ids[covered]]] + 1
    )

"""Vertex stage input: every drawn primitive gathered into one world-space triangle list.

Concatenating the scene's primitives lets every later stage run as whole-array operations
instead of a loop over objects. Attributes a primitive lacks are filled with neutral values.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from renderer.errors import SceneError
from renderer.kernels import resolve_kernels
from renderer.pipeline import vertex_kernels
from renderer.scene.meshops import generate_tangents, smooth_normals
from renderer.scene.model import DrawItem, Scene
from renderer.shading.surface import project_uvs


@dataclass
class WorldGeometry:
    """All triangles of a scene in world space.

    Attributes:
        positions: (V, 3) float64 world positions.
        object_positions: (V, 3) float32 object-space positions (for solid textures).
        normals: (V, 3) float32 world unit normals.
        uvs: two (V, 2) float32 texture coordinate sets (zeros where a primitive has none).
        colors: (V, 4) float32 linear RGBA vertex colours (ones where a primitive has none).
        tangents: (V, 4) float32 world tangents with handedness, zeros where none were given.
        faces: (T, 3) int64 vertex indices, counter-clockwise seen from the front in world space.
        face_item: (T,) int32 index of the draw item each triangle came from.
        items: the draw items (material, label, node) indexed by ``face_item``.
        item_uv_sets: (I,) int8 number of uv sets each item's primitive has.
    """

    positions: np.ndarray
    object_positions: np.ndarray
    normals: np.ndarray
    uvs: list[np.ndarray]
    colors: np.ndarray
    tangents: np.ndarray
    faces: np.ndarray
    face_item: np.ndarray
    items: list[DrawItem]
    item_uv_sets: np.ndarray

    @property
    def triangle_count(self) -> int:
        return int(self.faces.shape[0])


def gather_geometry(scene: Scene) -> WorldGeometry:
    """Transforms every draw item to world space and concatenates them.

    Raises:
        SceneError: non-finite positions or indices out of range, naming the node.
    """
    items = scene.draw_items()
    pos, obj, nrm, uv0, uv1, col, tan, faces, face_item, uv_sets = ([] for _ in range(10))
    offset = 0
    i = 0
    while i < len(items):
        run = _shared_run(items, i)
        if run > 1:  # consecutive items sharing one primitive's arrays: one batch
            parts = _gather_run(items[i : i + run], i, offset)
            for out, part in zip(
                (pos, obj, nrm, uv0, uv1, col, tan, faces, face_item), parts, strict=True
            ):
                out.append(part)
            uv_sets.extend([len(items[i].primitive.uvs[:2])] * run)
            offset += run * items[i].primitive.positions.reshape(-1, 3).shape[0]
            i += run
            continue
        item = items[i]
        i += 1
        prim = item.primitive
        loc = ["scene", "nodes", item.node, "mesh"]
        p = np.asarray(prim.positions, np.float64).reshape(-1, 3)
        f = np.asarray(prim.indices, np.int64).reshape(-1, 3)
        if not np.all(np.isfinite(p)):
            raise SceneError(loc, "positions contain NaN or infinity")
        if f.size and (f.min() < 0 or f.max() >= p.shape[0]):
            raise SceneError(loc, f"an index is out of range (vertex count {p.shape[0]})")
        world = np.asarray(item.world, np.float64)
        if not np.all(np.isfinite(world)):
            raise SceneError(["scene", "nodes", item.node, "matrix"], "matrix is not finite")
        linear = world[:3, :3]
        flip = np.linalg.det(linear) < 0
        if flip:
            f = f[:, [0, 2, 1]]
        n = prim.normals if prim.normals is not None else smooth_normals(p, f)
        try:
            normal_matrix = np.linalg.inv(linear).T
        except np.linalg.LinAlgError:
            normal_matrix = linear
        v = p.shape[0]
        origin = np.zeros(3)
        pos.append(transform(p, linear, world[:3, 3], np.float64))
        obj.append(np.asarray(prim.positions, np.float32).reshape(-1, 3))
        nrm.append(transform(np.asarray(n).reshape(-1, 3), normal_matrix, origin, normalize=True))
        uvs = [np.asarray(u, np.float32).reshape(-1, 2) for u in prim.uvs[:2]]
        material = item.material
        if not uvs and material.uv_projection is not None:
            uvs = [
                project_uvs(p, np.asarray(n, np.float64), material.uv_projection).astype(np.float32)
            ]
        uv0.append(uvs[0] if len(uvs) > 0 else np.zeros((v, 2), np.float32))
        uv1.append(uvs[1] if len(uvs) > 1 else (uvs[0] if uvs else np.zeros((v, 2), np.float32)))
        uv_sets.append(len(uvs))
        if prim.colors is not None:
            c = np.asarray(prim.colors, np.float32).reshape(v, -1)
            if c.shape[1] == 3:
                c = np.concatenate([c, np.ones((v, 1), np.float32)], axis=1)
            col.append(c)
        else:
            col.append(np.ones((v, 4), np.float32))
        if prim.tangents is not None:
            tan.append(_world_tangents(np.asarray(prim.tangents).reshape(v, 4), linear, flip))
        elif uvs and ("normal" in material.textures or "bump" in material.textures):
            t = generate_tangents(p, np.asarray(n, np.float64), uvs[0], f)
            tan.append(_world_tangents(t, linear, flip))
        else:
            tan.append(np.zeros((v, 4), np.float32))
        faces.append(f + offset)
        face_item.append(np.full(f.shape[0], i - 1, np.int32))
        offset += v

    def cat(parts: list[np.ndarray], shape: tuple[int, ...], dtype: type) -> np.ndarray:
        if len(parts) == 1:  # one draw item: no copy
            return np.ascontiguousarray(parts[0], dtype)
        return np.concatenate(parts).astype(dtype, copy=False) if parts else np.zeros(shape, dtype)

    return WorldGeometry(
        positions=cat(pos, (0, 3), np.float64),
        object_positions=cat(obj, (0, 3), np.float32),
        normals=cat(nrm, (0, 3), np.float32),
        uvs=[cat(uv0, (0, 2), np.float32), cat(uv1, (0, 2), np.float32)],
        colors=cat(col, (0, 4), np.float32),
        tangents=cat(tan, (0, 4), np.float32),
        faces=cat(faces, (0, 3), np.int64),
        face_item=cat(face_item, (0,), np.int32),
        items=items,
        item_uv_sets=np.asarray(uv_sets, np.int8),
    )


def _run_key(item: DrawItem) -> tuple | None:
    """What items must share to be gathered as one batch (None: never batched)."""
    prim, material = item.primitive, item.material
    if prim.tangents is not None or prim.normals is None or prim.colors is not None:
        return None
    if len(prim.uvs) == 0 and material.uv_projection is not None:
        return None
    if "normal" in material.textures or "bump" in material.textures:
        return None
    return (id(prim.positions), id(prim.indices), id(prim.normals), *map(id, prim.uvs[:2]))


def _shared_run(items: list[DrawItem], start: int) -> int:
    """How many items from ``start`` on share one primitive's arrays (1: none)."""
    key = _run_key(items[start])
    if key is None:
        return 1
    end = start + 1
    while end < len(items) and _run_key(items[end]) == key:
        end += 1
    return end - start


def _gather_run(run: list[DrawItem], first: int, offset: int) -> list[np.ndarray]:
    """The vertex stage of ``run`` (items sharing a primitive's arrays) as whole-array
    operations over (items, vertices): the same arithmetic, in the same order, as
    :func:`transform` item by item, so the result is identical to the loop's."""
    prim = run[0].primitive
    k = len(run)
    p = np.asarray(prim.positions, np.float64).reshape(-1, 3)
    f = np.asarray(prim.indices, np.int64).reshape(-1, 3)
    v = p.shape[0]
    loc = ["scene", "nodes", run[0].node, "mesh"]
    if not np.all(np.isfinite(p)):
        raise SceneError(loc, "positions contain NaN or infinity")
    if f.size and (f.min() < 0 or f.max() >= v):
        raise SceneError(loc, f"an index is out of range (vertex count {v})")
    worlds = np.stack([np.asarray(item.world, np.float64) for item in run])
    finite = np.isfinite(worlds).all(axis=(1, 2))
    if not finite.all():
        node = run[int(np.argmin(finite))].node
        raise SceneError(["scene", "nodes", node, "matrix"], "matrix is not finite")
    linear = worlds[:, :3, :3]
    flip = np.linalg.det(linear) < 0
    try:
        normal_matrices = np.linalg.inv(linear).transpose(0, 2, 1)
    except np.linalg.LinAlgError:  # a singular one among them: each alone, as the loop does
        normal_matrices = np.empty_like(linear)
        for j in range(k):
            try:
                normal_matrices[j] = np.linalg.inv(linear[j]).T
            except np.linalg.LinAlgError:
                normal_matrices[j] = linear[j]

    def apply(points: np.ndarray, m: np.ndarray, t: np.ndarray | None) -> np.ndarray:
        x, y, z = (points[None, :, c : c + 1] for c in range(3))
        out = x * m[:, None, :, 0] + y * m[:, None, :, 1] + z * m[:, None, :, 2]
        if t is not None:
            out = out + t[:, None, :]
        return out

    world_positions = apply(p, linear, worlds[:, :3, 3]).reshape(-1, 3)
    n = apply(np.asarray(prim.normals, np.float64).reshape(-1, 3), normal_matrices, None)
    n = n + np.zeros(3)  # the loop adds a zero offset: keep its rounding of -0.0
    length = np.sqrt(n[..., 0:1] * n[..., 0:1] + n[..., 1:2] * n[..., 1:2] + n[..., 2:3] ** 2)
    n = n * np.where(length > 0, 1.0 / np.where(length > 0, length, 1.0), 0.0)
    item_faces = np.broadcast_to(f, (k, *f.shape)).copy()
    item_faces[flip] = item_faces[flip][:, :, [0, 2, 1]]
    item_faces += offset + (np.arange(k, dtype=np.int64) * v)[:, None, None]
    uvs = [np.asarray(u, np.float32).reshape(-1, 2) for u in prim.uvs[:2]]
    uv_a = uvs[0] if uvs else np.zeros((v, 2), np.float32)
    uv_b = uvs[1] if len(uvs) > 1 else uv_a

    def tile(a: np.ndarray) -> np.ndarray:
        return np.broadcast_to(a, (k, *a.shape)).reshape(-1, a.shape[-1])

    return [
        world_positions,
        tile(np.asarray(prim.positions, np.float32).reshape(-1, 3)),
        n.reshape(-1, 3).astype(np.float32),
        tile(uv_a),
        tile(uv_b),
        np.ones((k * v, 4), np.float32),
        np.zeros((k * v, 4), np.float32),
        item_faces.reshape(-1, 3),
        np.repeat(np.arange(first, first + k, dtype=np.int32), f.shape[0]),
    ]


def transform(
    points: np.ndarray,
    matrix: np.ndarray,
    offset: np.ndarray,
    dtype: type = np.float32,
    *,
    normalize: bool = False,
) -> np.ndarray:
    """``matrix · p + offset`` for each of the (V, 3) points, in float64 summed left to right
    (no BLAS: its fused multiply-adds round differently from the compiled kernel), then
    scaled to unit length if ``normalize`` (zero vectors stay zero).

    Returns:
        (V, 3) ``dtype``.
    """
    m = np.ascontiguousarray(matrix, np.float64)
    t = np.ascontiguousarray(offset, np.float64)
    if resolve_kernels() == "numba":
        out = np.empty((points.shape[0], 3), dtype)
        vertex_kernels.transform_kernel(np.ascontiguousarray(points), m, t, normalize, out)
        return out
    p = np.asarray(points, np.float64)
    x, y, z = (p[:, k : k + 1] for k in range(3))
    out = x * m[:, 0] + y * m[:, 1] + z * m[:, 2] + t
    if normalize:
        length = np.sqrt(out[:, 0:1] * out[:, 0:1] + out[:, 1:2] * out[:, 1:2] + out[:, 2:3] ** 2)
        out = out * np.where(length > 0, 1.0 / np.where(length > 0, length, 1.0), 0.0)
    return out.astype(dtype, copy=False)


def _world_tangents(tangents: np.ndarray, linear: np.ndarray, flip: bool) -> np.ndarray:
    """(V, 4) object tangents (xyz, handedness) → world unit tangents, handedness flipped with
    a mirroring transform."""
    out = np.empty((tangents.shape[0], 4), np.float32)
    out[:, :3] = transform(tangents[:, :3], linear, np.zeros(3), normalize=True)
    out[:, 3] = tangents[:, 3] * (-1.0 if flip else 1.0)
    return out


def to_clip(
    positions: np.ndarray, view: np.ndarray, projection: np.ndarray, kernels: str | None = None
) -> np.ndarray:
    """World (V, 3) → clip (V, 4) float64 homogeneous coordinates.

    Each coordinate is ``x·m0 + y·m1 + z·m2 + m3`` summed left to right (no BLAS, whose fused
    multiply-adds would round differently from the compiled kernel).
    """
    m = np.ascontiguousarray(projection @ view, np.float64)
    positions = np.ascontiguousarray(positions, np.float64)
    if resolve_kernels(kernels) == "numba":
        out = np.empty((positions.shape[0], 4))
        vertex_kernels.to_clip_kernel(positions, m, out)
        return out
    x, y, z = (positions[:, k : k + 1] for k in range(3))
    return x * m[:, 0] + y * m[:, 1] + z * m[:, 2] + m[:, 3]

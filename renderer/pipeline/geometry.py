"""Vertex stage input: every drawn primitive gathered into one world-space triangle list.

Concatenating the scene's primitives lets every later stage run as whole-array operations
instead of a loop over objects. Attributes a primitive lacks are filled with neutral values.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from renderer.errors import SceneError
from renderer.kernels import kernel_input, resolve_kernels
from renderer.pipeline import vertex_kernels
from renderer.scene.meshops import generate_tangents, smooth_normals
from renderer.scene.model import DEFAULT_MATERIAL, InstancedDraw, Material, Primitive, Scene
from renderer.shading.surface import project_uvs


@dataclass
class WorldGeometry:
    """All triangles of a scene in world space, and what each drawn instance is.

    Attributes:
        positions: (V, 3) float64 world positions.
        object_positions: (V, 3) float32 object-space positions (for solid textures).
        normals: (V, 3) float32 world unit normals.
        uvs: two (V, 2) float32 texture coordinate sets (zeros where a primitive has none).
        colors: (V, 4) float32 linear RGBA vertex colours (ones where a primitive has none).
        tangents: (V, 4) float32 world tangents with handedness, zeros where none were given.
        faces: (T, 3) int64 vertex indices, counter-clockwise seen from the front in world space.
        face_item: (T,) int32 index of the draw item (one instance of a primitive) each
            triangle came from; items are numbered in node walk order.
        face_material: (T,) int32 material slot of each triangle: its index in ``materials``.
        materials: the materials the items use (the scene's, then the default material).
        item_material: (I,) int32 index into ``materials`` of each item.
        item_label: (I,) int32 label of each item (its node index + 1).
        item_uv_sets: (I,) int8 number of uv sets each item's primitive has.
        segments: (S, 2) int64 vertex indices of line segments (glTF line modes), with
            segment_item (S,) int32 their items; points: (P,) int64 vertex indices of points,
            with point_item (P,) int32. :func:`renderer.pipeline.lines.expand_lines_and_points`
            turns both into triangles for a camera.
        screen_aligned: (T,) bool the triangles that are such expanded lines and points (they
            cast no shadow), or None when there are none.
    """

    positions: np.ndarray
    object_positions: np.ndarray
    normals: np.ndarray
    uvs: list[np.ndarray]
    colors: np.ndarray
    tangents: np.ndarray
    faces: np.ndarray
    face_item: np.ndarray
    face_material: np.ndarray
    materials: list[Material]
    item_material: np.ndarray
    item_label: np.ndarray
    item_uv_sets: np.ndarray
    segments: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), np.int64))
    segment_item: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int32))
    points: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    point_item: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int32))
    screen_aligned: np.ndarray | None = None

    @property
    def triangle_count(self) -> int:
        return int(self.faces.shape[0])


RUN_VERTICES = 1 << 20
"""Vertices the vertex stage transforms in one pass over a draw's instances (bounds the
pass's temporaries)."""


def gather_geometry(scene: Scene) -> WorldGeometry:
    """Transforms every instance of every draw (:meth:`Scene.instanced_draws`) to world space
    and lays them out in node walk order, each draw's instances in whole-array passes.

    Raises:
        SceneError: non-finite positions or indices out of range, naming the node.
    """
    draws = sorted(scene.instanced_draws(), key=lambda d: int(d.order[0]))
    items = sum(d.count for d in draws)
    item_vertices = np.zeros(items, np.int64)
    item_triangles = np.zeros(items, np.int64)
    for d in draws:
        item_vertices[d.order] = d.primitive.positions.reshape(-1, 3).shape[0]
        item_triangles[d.order] = d.primitive.indices.reshape(-1, 3).shape[0]
    first_vertex = np.cumsum(item_vertices) - item_vertices
    first_face = np.cumsum(item_triangles) - item_triangles
    out = _Gathered(int(item_vertices.sum()), int(item_triangles.sum()), items)
    materials = [*scene.materials, DEFAULT_MATERIAL]
    segments: list[np.ndarray] = []
    segment_item: list[np.ndarray] = []
    points: list[np.ndarray] = []
    point_item: list[np.ndarray] = []
    for d in draws:
        out.item_material[d.order] = np.where(d.materials < 0, len(scene.materials), d.materials)
        out.item_label[d.order] = d.nodes + 1
        _gather_draw(d, materials, first_vertex, first_face, out)
        base = first_vertex[d.order]  # (k,) each instance's first vertex
        for local, into, items in (
            (d.primitive.lines, segments, segment_item),
            (d.primitive.points, points, point_item),
        ):
            if local is None or not local.size:
                continue
            v = d.primitive.positions.reshape(-1, 3).shape[0]
            if local.min() < 0 or local.max() >= v:
                raise SceneError(
                    ["scene", "nodes", int(d.nodes[0]), "mesh"],
                    f"a line or point index is out of range (vertex count {v})",
                )
            shape = (1,) * local.ndim
            into.append((local[None] + base.reshape(-1, *shape)).reshape(-1, *local.shape[1:]))
            items.append(np.repeat(d.order.astype(np.int32), local.shape[0]))
    return WorldGeometry(
        positions=out.positions,
        object_positions=out.object_positions,
        normals=out.normals,
        uvs=out.uvs,
        colors=out.colors,
        tangents=out.tangents,
        faces=out.faces,
        face_item=out.face_item,
        face_material=out.item_material[out.face_item],
        materials=materials,
        item_material=out.item_material,
        item_label=out.item_label,
        item_uv_sets=out.item_uv_sets,
        segments=np.concatenate(segments) if segments else np.zeros((0, 2), np.int64),
        segment_item=np.concatenate(segment_item) if segment_item else np.zeros(0, np.int32),
        points=np.concatenate(points) if points else np.zeros(0, np.int64),
        point_item=np.concatenate(point_item) if point_item else np.zeros(0, np.int32),
    )


class _Gathered:
    """The output arrays of :func:`gather_geometry`, written instance by instance."""

    def __init__(self, vertices: int, triangles: int, items: int):
        self.positions = np.empty((vertices, 3), np.float64)
        self.object_positions = np.empty((vertices, 3), np.float32)
        self.normals = np.empty((vertices, 3), np.float32)
        self.uvs = [np.zeros((vertices, 2), np.float32), np.zeros((vertices, 2), np.float32)]
        self.colors = np.empty((vertices, 4), np.float32)
        self.tangents = np.zeros((vertices, 4), np.float32)
        self.faces = np.empty((triangles, 3), np.int64)
        self.face_item = np.empty(triangles, np.int32)
        self.item_material = np.zeros(items, np.int32)
        self.item_label = np.zeros(items, np.int32)
        self.item_uv_sets = np.zeros(items, np.int8)
        self.vertices = vertices


def _rows(first: np.ndarray, count: int) -> slice | np.ndarray:
    """The output rows of instances starting at rows ``first`` (k,), ``count`` each: a slice
    when they follow one another, else (k·count,) indices."""
    k = first.shape[0]
    if (
        k == 1
        or int(first[-1]) - int(first[0]) == (k - 1) * count
        and bool(np.all(np.diff(first) == count))
    ):
        return slice(int(first[0]), int(first[0]) + k * count)
    return (first[:, None] + np.arange(count)).reshape(-1)


def _tile(target: np.ndarray, rows: slice | np.ndarray, values: np.ndarray, k: int) -> None:
    """Writes (count, C) ``values`` into the rows of k instances."""
    count = values.shape[0]
    if isinstance(rows, slice):
        target[rows].reshape(k, count, -1)[:] = values
    else:
        target[rows] = np.broadcast_to(values, (k, *values.shape)).reshape(-1, values.shape[1])


def _gather_draw(
    draw: InstancedDraw,
    materials: list[Material],
    first_vertex: np.ndarray,
    first_face: np.ndarray,
    out: _Gathered,
) -> None:
    """One draw's instances into ``out``: checked once, object-space attributes derived once
    per kind of instance (mirrored or not, per the material's needs), transformed in runs."""
    prim = draw.primitive
    node = int(draw.nodes[0])
    p = np.asarray(prim.positions, np.float64).reshape(-1, 3)
    f = np.asarray(prim.indices, np.int64).reshape(-1, 3)
    v = p.shape[0]
    loc = ["scene", "nodes", node, "mesh"]
    if not np.all(np.isfinite(p)):
        raise SceneError(loc, "positions contain NaN or infinity")
    if f.size and (f.min() < 0 or f.max() >= v):
        raise SceneError(loc, f"an index is out of range (vertex count {v})")
    finite = np.isfinite(draw.worlds).all(axis=(1, 2))
    if not finite.all():
        bad = int(draw.nodes[int(np.argmin(finite))])
        raise SceneError(["scene", "nodes", bad, "matrix"], "matrix is not finite")
    linear = np.ascontiguousarray(draw.worlds[:, :3, :3])
    normal_matrices, det = normal_matrix(linear)
    flip = det < 0
    material_of = np.where(draw.materials < 0, len(materials) - 1, draw.materials)
    used, which = np.unique(material_of, return_inverse=True)
    recipes: dict[tuple, int] = {}
    recipe_of = np.array(
        [recipes.setdefault(_recipe(prim, materials[int(m)]), len(recipes)) for m in used]
    )[which]
    # instances differ in their object-space attributes only by their recipe, and by their
    # mirroring where normals or tangents are computed from the (flipped) faces
    matters = np.array([_mirror_matters(prim, r) for r in recipes])
    kind = recipe_of * 2 + (flip & matters[recipe_of])
    colors = None
    if prim.colors is not None:
        colors = np.asarray(prim.colors, np.float32).reshape(v, -1)
        if colors.shape[1] == 3:
            colors = np.concatenate([colors, np.ones((v, 1), np.float32)], axis=1)
    by_kind = np.argsort(kind, kind="stable")
    bounds = np.flatnonzero(np.diff(kind[by_kind], prepend=-1))
    recipe_list = list(recipes)
    for chosen in np.split(by_kind, bounds[1:]):
        recipe = recipe_list[int(recipe_of[chosen[0]])]
        mirrored = bool(kind[chosen[0]] % 2)
        attrs = _object_attributes(prim, p, f[:, [0, 2, 1]] if mirrored else f, recipe)
        group = _Kind(chosen, v)
        start = 0
        while start < chosen.size:
            run = chosen[start : start + _shared_run(group, start)]
            start += run.size
            _transform_run(
                draw,
                run,
                p,
                f,
                (linear, normal_matrices, flip),
                attrs,
                colors,
                first_vertex,
                first_face,
                out,
            )


@dataclass
class _Kind:
    """Instances of a draw sharing their object-space attributes: (k,) positions in the
    draw, ``vertices`` each."""

    instances: np.ndarray
    vertices: int


def normal_matrix(linear: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The (N, 3, 3) inverse transposes of the (N, 3, 3) linear parts of world matrices, what
    normals are transformed by (the cofactor matrix over the determinant; a singular one is
    left as it is), and the (N,) determinants."""
    a, b, c = linear[:, 0], linear[:, 1], linear[:, 2]  # rows
    cofactors = np.stack([np.cross(b, c), np.cross(c, a), np.cross(a, b)], axis=1)
    det = np.einsum("ij,ij->i", a, cofactors[:, 0])
    regular = det != 0
    if regular.all():
        return cofactors / det[:, None, None], det
    out = linear.copy()
    out[regular] = cofactors[regular] / det[regular, None, None]
    return out, det


def _recipe(prim: Primitive, material: Material) -> tuple[str | None, bool]:
    """What an instance's material adds to its primitive: a uv projection (when the primitive
    has no uvs) and whether tangents are generated (normal or bump maps on a primitive with uvs
    but no tangents)."""
    projection = material.uv_projection if not prim.uvs else None
    has_uvs = bool(prim.uvs) or projection is not None
    maps = "normal" in material.textures or "bump" in material.textures
    return projection, prim.tangents is None and has_uvs and maps


def _mirror_matters(prim: Primitive, recipe: tuple[str | None, bool]) -> bool:
    """Whether mirrored instances get other object-space attributes: normals or tangents
    computed from the faces, which a mirroring world matrix flips."""
    return prim.normals is None or recipe[1]


@dataclass
class _ObjectAttributes:
    """A primitive's object-space attributes for one kind of instance."""

    normals: np.ndarray  # (V, 3)
    uvs: list[np.ndarray]  # 0, 1 or 2 sets of (V, 2) float32
    tangents: np.ndarray | None  # (V, 4) object tangents, or None (zeros)


def _object_attributes(
    prim: Primitive, p: np.ndarray, faces: np.ndarray, recipe: tuple[str | None, bool]
) -> _ObjectAttributes:
    projection, generate = recipe
    n = prim.normals if prim.normals is not None else smooth_normals(p, faces)
    uvs = [np.asarray(u, np.float32).reshape(-1, 2) for u in prim.uvs[:2]]
    if projection is not None:
        uvs = [project_uvs(p, np.asarray(n, np.float64), projection).astype(np.float32)]
    tangents = None
    if prim.tangents is not None:
        tangents = np.asarray(prim.tangents).reshape(-1, 4)
    elif generate:
        tangents = generate_tangents(p, np.asarray(n, np.float64), uvs[0], faces)
    return _ObjectAttributes(np.asarray(n).reshape(-1, 3), uvs, tangents)


def _shared_run(group: _Kind, start: int) -> int:
    """How many of the group's instances from ``start`` on one pass transforms: as many as
    keep its temporaries to :data:`RUN_VERTICES` vertices (at least one)."""
    left = group.instances.size - start
    return max(1, min(left, RUN_VERTICES // max(group.vertices, 1)))


def _transform_run(
    draw: InstancedDraw,
    run: np.ndarray,
    p: np.ndarray,
    f: np.ndarray,
    matrices: tuple[np.ndarray, np.ndarray, np.ndarray],
    attrs: _ObjectAttributes,
    colors: np.ndarray | None,
    first_vertex: np.ndarray,
    first_face: np.ndarray,
    out: _Gathered,
) -> None:
    """The vertex stage of the draw's instances ``run`` (k,): world positions, normals and
    tangents in one pass each (:func:`transform_instances`), the rest copied."""
    k, v, t = run.size, p.shape[0], f.shape[0]
    items = draw.order[run]
    linear, normal_matrices, flip = (m[run] for m in matrices)
    first = first_vertex[items]
    rows = _rows(first, v)
    zero = np.zeros((k, 3))
    transform_instances(p, linear, draw.worlds[run, :3, 3], first, out.positions)
    transform_instances(attrs.normals, normal_matrices, zero, first, out.normals, normalize=True)
    _tile(out.object_positions, rows, np.asarray(draw.primitive.positions, np.float32), k)
    uvs = attrs.uvs
    if uvs:
        _tile(out.uvs[0], rows, uvs[0], k)
        _tile(out.uvs[1], rows, uvs[1] if len(uvs) > 1 else uvs[0], k)
    if colors is not None:
        _tile(out.colors, rows, colors, k)
    else:
        out.colors[rows] = 1.0
    if attrs.tangents is not None:
        tangents = attrs.tangents
        transform_instances(tangents[:, :3], linear, zero, first, out.tangents, normalize=True)
        handedness = np.where(flip, -1.0, 1.0)[:, None] * tangents[None, :, 3]
        out.tangents[rows, 3] = handedness.reshape(-1)
    out.item_uv_sets[items] = len(uvs)
    faces = np.broadcast_to(f, (k, t, 3)).copy()
    mirrored = flip
    if mirrored.any():
        faces[mirrored] = faces[mirrored][:, :, [0, 2, 1]]
    faces += first[:, None, None]
    face_rows = _rows(first_face[items], t)
    out.faces[face_rows] = faces.reshape(-1, 3)
    out.face_item[face_rows] = np.repeat(items.astype(np.int32), t)


def transform_instances(
    points: np.ndarray,
    linear: np.ndarray,
    offset: np.ndarray,
    first_row: np.ndarray,
    out: np.ndarray,
    *,
    normalize: bool = False,
) -> None:
    """Writes ``linear[n] · p + offset[n]`` for each of the (V, 3) points and each of the N
    instances ((N, 3, 3) ``linear``, (N, 3) ``offset``) into rows ``first_row[n]`` + 0..V-1
    of ``out`` (its dtype), in float64 summed left to right (no BLAS: its fused multiply-adds
    round differently from the compiled kernel), then scaled to unit length if ``normalize``
    (zero vectors stay zero)."""
    m = kernel_input(linear, np.float64)
    t = kernel_input(offset, np.float64)
    if resolve_kernels() == "numba":
        rows = kernel_input(first_row, np.int64)
        points = kernel_input(points, np.float64)
        vertex_kernels.instances_kernel(points, m, t, rows, normalize, out)
        return
    p = np.asarray(points, np.float64)
    x, y, z = (p[None, :, c : c + 1] for c in range(3))
    values = x * m[:, None, :, 0] + y * m[:, None, :, 1] + z * m[:, None, :, 2] + t[:, None, :]
    if normalize:
        a, b, c = values[..., 0:1], values[..., 1:2], values[..., 2:3]
        length = np.sqrt(a * a + b * b + c**2)
        values = values * np.where(length > 0, 1.0 / np.where(length > 0, length, 1.0), 0.0)
    out[_rows(np.asarray(first_row, np.int64), p.shape[0]), :3] = values.reshape(-1, 3)


def clip_matrix(view: np.ndarray, projection: np.ndarray) -> np.ndarray:
    """(4, 4) float64 ``projection · view``: world → clip space."""
    return np.ascontiguousarray(projection @ view, np.float64)


def to_clip(
    positions: np.ndarray, view: np.ndarray, projection: np.ndarray, kernels: str | None = None
) -> np.ndarray:
    """World (V, 3) → clip (V, 4) float64 homogeneous coordinates.

    Each coordinate is ``x·m0 + y·m1 + z·m2 + m3`` summed left to right (no BLAS, whose fused
    multiply-adds would round differently from the compiled kernel).
    """
    m = clip_matrix(view, projection)
    positions = np.ascontiguousarray(positions, np.float64)
    if resolve_kernels(kernels) == "numba":
        out = np.empty((positions.shape[0], 4))
        vertex_kernels.to_clip_kernel(positions, m, out)
        return out
    x, y, z = (positions[:, k : k + 1] for k in range(3))
    return x * m[:, 0] + y * m[:, 1] + z * m[:, 2] + m[:, 3]

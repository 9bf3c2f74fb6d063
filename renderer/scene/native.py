"""The native JSON scene format: pydantic models, their JSON Schema, and conversion to a Scene.

A native scene is ``{"meshes": [...], "materials": [...], "lights": [...], "camera": {...}}``.
Each mesh is a generated primitive (``cube``, ``sphere``, ``plane``, ``cylinder``, ``cone``,
``torus``) or an inline ``mesh`` with positions and indices, placed by an optional transform;
each becomes one node of the scene (its label in ``label.png`` is its index + 1).
"""

from __future__ import annotations

import base64
import binascii
from collections import Counter
from collections.abc import Callable, Iterable
from itertools import chain
from operator import attrgetter
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, TypeAdapter, ValidationError

from renderer.errors import LimitError, RenderCancelled, SceneError, SettingsError
from renderer.pipeline.camera import look_at
from renderer.scene.meshops import normalize_rows, trs_matrix
from renderer.scene.model import (
    COLOR_SLOTS,
    AlphaMode,
    Camera,
    Light,
    LightType,
    Material,
    Mesh,
    Node,
    Primitive,
    Sampler,
    Scene,
    SolidTexture,
    SolidTextureType,
    TextureImage,
    TextureRef,
    TextureSlot,
    UvProjection,
    WrapMode,
)
from renderer.settings import CameraSettings, Limits
from renderer.shading.phong import PHONG_COLOURS

Vec2 = Annotated[list[float], Field(min_length=2, max_length=2)]
Vec3 = Annotated[list[float], Field(min_length=3, max_length=3)]
Vec4 = Annotated[list[float], Field(min_length=4, max_length=4)]
ColorRGBA = Annotated[list[float], Field(min_length=3, max_length=4)]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class Placement(_Strict):
    """Where a mesh goes: ``matrix`` (16 numbers, column-major as in glTF) or translation,
    rotation (unit quaternion x, y, z, w) and scale, composed as T · R · S."""

    name: str = ""
    material: int | str | None = Field(None, description="material index or name")
    translation: Vec3 = Field(default_factory=lambda: [0.0, 0.0, 0.0])
    rotation: Vec4 = Field(default_factory=lambda: [0.0, 0.0, 0.0, 1.0])
    scale: Vec3 | float = 1.0
    matrix: Annotated[list[float], Field(min_length=16, max_length=16)] | None = None


class CubeMesh(Placement):
    type: Literal["cube"]
    size: float = Field(1.0, gt=0)


class SphereMesh(Placement):
    type: Literal["sphere"]
    radius: float = Field(1.0, gt=0)
    kind: Literal["uv", "ico"] = "uv"
    segments: int = Field(48, ge=3, le=8192)
    rings: int = Field(24, ge=2, le=8192)
    subdivisions: int = Field(3, ge=0, le=8, description="icosphere subdivisions")


class PlaneMesh(Placement):
    type: Literal["plane"]
    size: float = Field(2.0, gt=0)
    subdivisions: int = Field(1, ge=1, le=4096)


class CylinderMesh(Placement):
    type: Literal["cylinder"]
    radius: float = Field(0.5, gt=0)
    height: float = Field(1.0, gt=0)
    segments: int = Field(48, ge=3, le=8192)
    caps: bool = True


class ConeMesh(Placement):
    type: Literal["cone"]
    radius: float = Field(0.5, gt=0)
    height: float = Field(1.0, gt=0)
    segments: int = Field(48, ge=3, le=8192)


class TorusMesh(Placement):
    type: Literal["torus"]
    major_radius: float = Field(1.0, gt=0)
    minor_radius: float = Field(0.25, gt=0)
    segments: int = Field(64, ge=3, le=8192)
    rings: int = Field(32, ge=3, le=8192)


class InlineMesh(Placement):
    """Triangles given inline: indices as triples or a flat list (counter-clockwise front)."""

    type: Literal["mesh"]
    positions: list[Vec3] = Field(..., min_length=1)
    indices: list[Annotated[list[int], Field(min_length=3, max_length=3)]] | list[int] | None = None
    normals: list[Vec3] | None = None
    uvs: list[Vec2] | None = None
    uvs1: list[Vec2] | None = None
    colors: list[ColorRGBA] | None = Field(None, description="linear RGB or RGBA per vertex")
    lines: list[Annotated[list[int], Field(min_length=2, max_length=2)]] | None = Field(
        None,
        description="line segments as vertex index pairs, drawn line_width pixels wide (with"
        " lines or points and no indices the mesh has no triangles)",
    )
    points: list[int] | None = Field(
        None, description="vertex indices drawn as squares of point_size pixels"
    )


NativeMesh = Annotated[
    CubeMesh | SphereMesh | PlaneMesh | CylinderMesh | ConeMesh | TorusMesh | InlineMesh,
    Field(discriminator="type"),
]


class NativeTexture(_Strict):
    """A texture image as base64 PNG/JPEG, with its sampling state."""

    image: str = Field(..., min_length=1, description="base64 PNG or JPEG")
    wrap_s: WrapMode = "repeat"
    wrap_t: WrapMode = "repeat"
    texcoord: int = Field(0, ge=0, le=1)
    scale: float = 1.0


class NativeSolidTexture(_Strict):
    type: SolidTextureType
    scale: float = Field(1.0, gt=0)
    colors: Annotated[list[Vec3], Field(min_length=2, max_length=2)] = Field(
        default_factory=lambda: [[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]]
    )


class NativeMaterial(_Strict):
    """A material: glTF-style base colour, metallic and roughness (mapped onto Phong as the README
    says), or explicit Phong terms ``ka``, ``kd``, ``ks``, ``shininess``, ``ke``."""

    name: str = ""
    color: ColorRGBA = Field(default_factory=lambda: [0.8, 0.8, 0.8, 1.0])
    metallic: float = Field(0.0, ge=0, le=1)
    roughness: float = Field(0.5, ge=0, le=1)
    emissive: Vec3 = Field(default_factory=lambda: [0.0, 0.0, 0.0])
    ka: Vec3 | None = None
    kd: Vec3 | None = None
    ks: Vec3 | None = None
    shininess: float | None = Field(None, ge=0)
    ke: Vec3 | None = None
    alpha_mode: AlphaMode = "opaque"
    alpha_cutoff: float = 0.5
    double_sided: bool = False
    unlit: bool = False
    solid_texture: NativeSolidTexture | None = None
    uv_projection: UvProjection | None = None
    textures: dict[TextureSlot, NativeTexture] = Field(default_factory=dict)
    kt: (
        Annotated[float, Field(ge=0, le=1)]
        | Annotated[list[Annotated[float, Field(ge=0, le=1)]], Field(min_length=3, max_length=3)]
    ) = Field(
        0.0,
        description="K_T, the transmission: what lies behind shows through, refracted by ior"
        " (a number or RGB; 0: opaque)",
    )
    ior: float = Field(1.5, ge=1.0, le=5.0, description="index of refraction of kt")


class NativeLight(_Strict):
    """A punctual light; radiance = colour × intensity, ÷ d² for point and spot lights."""

    type: LightType = "directional"
    color: Vec3 = Field(default_factory=lambda: [1.0, 1.0, 1.0])
    intensity: float = Field(1.0, ge=0)
    position: Vec3 = Field(default_factory=lambda: [0.0, 0.0, 0.0])
    direction: Vec3 = Field(
        default_factory=lambda: [0.0, 0.0, -1.0], description="the direction the light travels"
    )
    range: float | None = Field(None, gt=0)
    inner_cone_deg: float = Field(0.0, ge=0, le=90)
    outer_cone_deg: float = Field(45.0, gt=0, le=90)


class NativeScene(_Strict):
    """A scene in the native JSON format."""

    meshes: list[NativeMesh] = Field(..., description="the objects of the scene")
    materials: list[NativeMaterial] = Field(default_factory=list)
    lights: list[NativeLight] = Field(default_factory=list)
    camera: CameraSettings | None = None


def native_schema() -> dict[str, Any]:
    """The JSON Schema of the native scene format."""
    return NativeScene.model_json_schema()


def _shape_key(mesh: BaseModel, i: int) -> tuple:
    """(type, what shapes its arrays): equal for objects whose primitives are the same
    arrays; an inline mesh's is its own (type, index, triangle count)."""
    kind = type(mesh)
    if kind is InlineMesh:
        return (InlineMesh, i, _expected_triangles(mesh))
    return (kind, _SHAPE_FIELDS[kind](mesh))


def _material_index(ref: int | str, names: dict[str, int], scene: Scene, i: int) -> int:
    index = names.get(ref) if isinstance(ref, str) else ref
    if index is None or not 0 <= index < len(scene.materials):
        raise SceneError(["scene", "meshes", i, "material"], f"no material {ref!r}")
    return index


def _expected_triangles(mesh: BaseModel | tuple) -> int:
    """The triangle count of a mesh, or of a :func:`_shape_key`."""
    if isinstance(mesh, tuple):
        kind, shape = mesh[0], mesh[1:]
        if kind is InlineMesh:
            return shape[1]
        values = _as_tuple(shape[0])
        mesh = kind.model_construct(**dict(zip(_SHAPE_NAMES[kind], values, strict=True)))
    if isinstance(mesh, SphereMesh):
        return 2 * mesh.segments * mesh.rings if mesh.kind == "uv" else 20 * 4**mesh.subdivisions
    if isinstance(mesh, PlaneMesh):
        return 2 * mesh.subdivisions**2
    if isinstance(mesh, CylinderMesh | ConeMesh):
        return 4 * mesh.segments
    if isinstance(mesh, TorusMesh):
        return 2 * mesh.segments * mesh.rings
    if isinstance(mesh, InlineMesh):
        if mesh.indices is None:
            return len(mesh.positions) // 3
        return len(mesh.indices) if isinstance(mesh.indices[0], list) else len(mesh.indices) // 3
    return 12


def _document_path(doc: Any, loc: tuple) -> list:
    """Pydantic's error location as a path into the document: a discriminated union's tag
    (``meshes.0.sphere.radius``) is not a key of the document and is left out."""
    path: list = []
    node = doc
    for part in loc:
        if isinstance(node, dict) and isinstance(part, str) and part not in node:
            if path and isinstance(path[-1], int) and node.get("type") == part:
                continue  # the union's tag
            path.append(part)
            node = None
            continue
        path.append(part)
        if isinstance(node, dict):
            node = node.get(part)
        elif isinstance(node, list) and isinstance(part, int) and 0 <= part < len(node):
            node = node[part]
        else:
            node = None
    return path


def load_native(
    doc: dict[str, Any],
    limits: Limits | None = None,
    *,
    cancel: Callable[[], bool] | None = None,
) -> Scene:
    """Converts a native scene document into a Scene (``cancel`` polled every
    :data:`OBJECTS_PER_POLL` objects validated and converted: a True answer raises
    RenderCancelled).

    Raises:
        SceneError: schema errors (loc ``["scene", ...]``), bad arrays, unknown materials.
        LimitError: more triangles than ``limits.max_triangles``, before generating any.
    """
    limits = limits or Limits()
    try:
        model = _validate(doc, cancel)
    except ValidationError as exc:
        errs = [
            {"loc": ["scene", *_document_path(doc, e["loc"])], "msg": e["msg"]}
            for e in exc.errors(include_url=False, include_context=False, include_input=False)
        ]  # the input is not formatted: a body of junk is answered fast
        first = errs[0]
        raise SceneError(first["loc"], first["msg"], more=errs[1:]) from None
    # objects of one shape share one set of arrays, and one mesh per material: the
    # per-object work is a key, a lookup and a node, each pass a map in C where it can be
    meshes = model.meshes
    keys = list(map(_shape_key, meshes, range(len(meshes))))
    counts = Counter(keys)
    total = sum(_expected_triangles(key) * n for key, n in counts.items())
    if total > limits.max_triangles:
        raise LimitError(["scene", "meshes"], f"{total} triangles > {limits.max_triangles}")

    scene = Scene()
    names = {m.name: i for i, m in enumerate(model.materials) if m.name}
    scene.materials = [_material(m, i) for i, m in enumerate(model.materials)]
    generated: dict[tuple, Primitive] = {}  # one set of arrays per distinct primitive shape
    placements = list(_placements(meshes))  # (4, 4) views
    combined = list(zip(keys, map(attrgetter("material"), meshes), strict=True))
    first = dict(zip(reversed(combined), range(len(combined) - 1, -1, -1), strict=True))
    mesh_of: dict[tuple, int] = {}  # (shape, material reference) -> mesh index
    for key in dict.fromkeys(combined):  # in the order of the objects that first use them
        i = first[key]
        if len(mesh_of) % 1024 == 1023 and cancel is not None and cancel():
            raise RenderCancelled()
        prim = _shared_primitive(meshes[i], i, generated)
        if key[1] is not None:
            prim.material = _material_index(key[1], names, scene, i)
            _check_texcoords(scene.materials[prim.material], prim, ["scene", "meshes", i])
        mesh_of[key] = len(scene.meshes)
        scene.meshes.append(Mesh(name=meshes[i].name, primitives=[prim]))
    index = list(map(mesh_of.__getitem__, combined))
    names_of = list(map(attrgetter("name"), meshes))
    for start in range(0, len(meshes), OBJECTS_PER_POLL):
        if start and cancel is not None and cancel():
            raise RenderCancelled()
        end = start + OBJECTS_PER_POLL
        scene.nodes.extend(map(Node, names_of[start:end], placements[start:end], index[start:end]))
    for i, light in enumerate(model.lights):
        scene.lights.append(
            Light(
                type=light.type,
                color=np.asarray(light.color, np.float32),
                intensity=light.intensity,
                range=light.range,
                inner_cone=np.radians(light.inner_cone_deg),
                outer_cone=np.radians(light.outer_cone_deg),
            )
        )
        scene.nodes.append(
            Node(name=f"light {i}", light=i, matrix=_light_pose(light, ["scene", "lights", i]))
        )
    if model.camera is not None:
        _add_camera(scene, model.camera)
    scene.roots = list(range(len(scene.nodes)))
    scene.scenes = [list(scene.roots)]
    return scene


OBJECTS_PER_POLL = 4096
"""Objects of a native scene validated between two polls of the cancel flag."""

_MESH_LIST = TypeAdapter(list[NativeMesh])


def _validate(doc: Any, cancel: Callable[[], bool] | None) -> NativeScene:
    """``NativeScene.model_validate(doc)``, the meshes :data:`OBJECTS_PER_POLL` at a time with
    ``cancel`` polled between; any error is that of validating the whole document (the same
    errors, in the same order)."""
    meshes = doc.get("meshes") if isinstance(doc, dict) else None
    if cancel is None or not isinstance(meshes, list) or len(meshes) <= OBJECTS_PER_POLL:
        return NativeScene.model_validate(doc)
    validated: list = []
    try:
        for start in range(0, len(meshes), OBJECTS_PER_POLL):
            if cancel():
                raise RenderCancelled()
            validated += _MESH_LIST.validate_python(meshes[start : start + OBJECTS_PER_POLL])
        model = NativeScene.model_validate({**doc, "meshes": []})
    except ValidationError:
        return NativeScene.model_validate(doc)  # raises, naming every field as a whole would
    model.meshes = validated
    return model


def _check_texcoords(material: Material, prim: Primitive, loc: list) -> None:
    """Every texture must read a uv set the mesh has (or gets from ``uv_projection``)."""
    sets = len(prim.uvs) or (1 if material.uv_projection is not None else 0)
    for slot, ref in material.textures.items():
        if ref.texcoord >= sets:
            what = f"uv set {ref.texcoord}" if sets else "uvs"
            raise SceneError(
                loc + ["uvs" if ref.texcoord == 0 else "uvs1"],
                f"the {slot} texture ({ref.image.name}) reads {what}, which this "
                "mesh lacks (give uvs, or a uv_projection on the material)",
            )


def _add_camera(scene: Scene, cam: CameraSettings) -> None:
    loc = ["scene", "camera"]
    if cam.gltf_camera is not None or cam.eye is None:
        raise SceneError(loc, "a native camera needs 'eye' (gltf_camera is a render setting)")
    pose = look_at(np.array(cam.eye), np.array(cam.target), np.array(cam.up), loc)
    if cam.fx is not None:
        camera = Camera(
            projection="intrinsics",
            znear=cam.znear,
            zfar=cam.zfar,
            fx=cam.fx,
            fy=cam.fy,
            cx=cam.cx,
            cy=cam.cy,
        )
    elif cam.projection == "orthographic":
        if cam.ymag is None:
            raise SceneError(loc + ["ymag"], "an orthographic camera needs ymag")
        camera = Camera(projection="orthographic", znear=cam.znear, zfar=cam.zfar, ymag=cam.ymag)
    else:
        camera = Camera(yfov=np.radians(cam.yfov_deg), znear=cam.znear, zfar=cam.zfar)
    scene.cameras.append(camera)
    scene.nodes.append(Node(name="camera", matrix=pose, camera=0))


def _light_pose(light: NativeLight, loc: list) -> np.ndarray:
    """A node matrix placing the light at ``position`` shining along ``direction`` (-Z)."""
    d = np.asarray(light.direction, np.float64)
    norm = np.linalg.norm(d)
    if not np.isfinite(norm) or norm < 1e-12:
        raise SceneError(loc + ["direction"], "direction must be a non-zero finite vector")
    p = np.asarray(light.position, np.float64)
    if not np.all(np.isfinite(p)):
        raise SceneError(loc + ["position"], "position must be finite")
    up = np.array([0.0, 1.0, 0.0]) if abs(d[1] / norm) < 0.99 else np.array([1.0, 0.0, 0.0])
    try:
        return look_at(p, p + d / norm, up, loc)
    except SettingsError as exc:  # pragma: no cover - guarded above
        raise SceneError(loc, str(exc)) from None


def _placements(meshes: list) -> np.ndarray:
    """(N, 4, 4) placements of every mesh: T · R · S of all of them as whole-array operations
    (the same arithmetic as :func:`trs_matrix`), a ``matrix`` taken as given; a mesh with a bad
    placement is checked alone, so its error names it."""
    out = np.empty((len(meshes), 4, 4))
    composed = [i for i, mesh in enumerate(meshes) if mesh.matrix is None]
    for i, mesh in enumerate(meshes):
        if mesh.matrix is not None:
            out[i] = _placement(mesh, i)
    if not composed:
        return out
    chosen = [meshes[i] for i in composed]

    def rows(values: Iterable[list[float]], width: int) -> np.ndarray:
        flat = np.fromiter(chain.from_iterable(values), np.float64, width * len(chosen))
        return flat.reshape(-1, width)

    t = rows(map(attrgetter("translation"), chosen), 3)
    q = rows(map(attrgetter("rotation"), chosen), 4)
    s = rows(
        ([s] * 3 if isinstance(s, int | float) else s for s in map(attrgetter("scale"), chosen)),
        3,
    )
    length = np.sqrt(np.sum(q * q, axis=1))
    good = np.isfinite(t).all(1) & np.isfinite(q).all(1) & np.isfinite(s).all(1)
    good &= np.linalg.norm(q, axis=1) >= 1e-12
    if not good.all():
        j = composed[int(np.argmin(good))]
        _placement(meshes[j], j)  # raises, naming the field
    x, y, z, w = (q / length[:, None]).T
    r = np.empty((len(composed), 3, 3))
    r[:, 0, 0] = 1 - 2 * (y * y + z * z)
    r[:, 0, 1] = 2 * (x * y - z * w)
    r[:, 0, 2] = 2 * (x * z + y * w)
    r[:, 1, 0] = 2 * (x * y + z * w)
    r[:, 1, 1] = 1 - 2 * (x * x + z * z)
    r[:, 1, 2] = 2 * (y * z - x * w)
    r[:, 2, 0] = 2 * (x * z - y * w)
    r[:, 2, 1] = 2 * (y * z + x * w)
    r[:, 2, 2] = 1 - 2 * (x * x + y * y)
    m = np.zeros((len(composed), 4, 4))
    m[:, 3, 3] = 1.0
    m[:, :3, :3] = r * s[:, None, :]
    m[:, :3, 3] = t
    out[composed] = m
    return out


def _placement(mesh: Placement, i: int) -> np.ndarray:
    loc = ["scene", "meshes", i]
    if mesh.matrix is not None:
        m = np.asarray(mesh.matrix, np.float64).reshape(4, 4).T
        if not np.all(np.isfinite(m)):
            raise SceneError(loc + ["matrix"], "matrix must be finite")
        return m
    t = np.asarray(mesh.translation, np.float64)
    q = np.asarray(mesh.rotation, np.float64)
    s = np.broadcast_to(np.asarray(mesh.scale, np.float64), (3,))
    for name, value in (("translation", t), ("rotation", q), ("scale", s)):
        if not np.all(np.isfinite(value)):
            raise SceneError(loc + [name], f"{name} must be finite")
    qn = np.linalg.norm(q)
    if qn < 1e-12:
        raise SceneError(loc + ["rotation"], "rotation must be a non-zero quaternion")
    return trs_matrix(t, q, s)


_SHAPE_NAMES = {  # the fields of each generated primitive that shape its arrays
    cls: [name for name in cls.model_fields if name not in Placement.model_fields]
    for cls in (CubeMesh, SphereMesh, PlaneMesh, CylinderMesh, ConeMesh, TorusMesh)
}
_SHAPE_FIELDS = {cls: attrgetter(*names) for cls, names in _SHAPE_NAMES.items()}


def _as_tuple(values: object) -> tuple:
    """attrgetter's result as a tuple (one field gives the value itself)."""
    return values if isinstance(values, tuple) else (values,)


def _shared_primitive(mesh: BaseModel, i: int, generated: dict[tuple, Primitive]) -> Primitive:
    """The primitive of ``mesh``; generated ones with the same shape share their arrays (never
    written after loading), so cubes by the thousand cost one cube's generation, and the
    vertex stage transforms them as one batch (renderer.pipeline.geometry)."""
    if isinstance(mesh, InlineMesh):
        return _mesh_primitive(mesh, i)
    key = _shape_key(mesh, i)
    first = generated.get(key)
    if first is None:
        first = generated[key] = _mesh_primitive(mesh, i)
    return Primitive(
        first.positions, first.indices, first.normals, list(first.uvs), first.colors, first.tangents
    )


def _mesh_primitive(mesh: BaseModel, i: int) -> Primitive:
    from renderer.scene import primitives as gen

    if isinstance(mesh, CubeMesh):
        return gen.cube(mesh.size)
    if isinstance(mesh, SphereMesh):
        if mesh.kind == "ico":
            return gen.icosphere(mesh.radius, mesh.subdivisions)
        return gen.uv_sphere(mesh.radius, mesh.segments, mesh.rings)
    if isinstance(mesh, PlaneMesh):
        return gen.plane(mesh.size, mesh.subdivisions)
    if isinstance(mesh, CylinderMesh):
        return gen.cylinder(mesh.radius, mesh.height, mesh.segments, mesh.caps)
    if isinstance(mesh, ConeMesh):
        return gen.cone(mesh.radius, mesh.height, mesh.segments)
    if isinstance(mesh, TorusMesh):
        return gen.torus(mesh.major_radius, mesh.minor_radius, mesh.segments, mesh.rings)
    assert isinstance(mesh, InlineMesh)
    return _inline_primitive(mesh, ["scene", "meshes", i])


def _inline_primitive(mesh: InlineMesh, loc: list) -> Primitive:
    positions = np.asarray(mesh.positions, np.float64)
    if not np.all(np.isfinite(positions)):
        bad = int(np.flatnonzero(~np.isfinite(positions).all(axis=1))[0])
        raise SceneError(loc + ["positions", bad], "position is NaN or infinite")
    v = positions.shape[0]

    def vertex_indices(name: str, values: list | None, width: int) -> np.ndarray | None:
        if values is None:
            return None
        flat = np.asarray(values, np.int64).reshape(-1)
        bad = np.flatnonzero((flat < 0) | (flat >= v))
        if bad.size:
            raise SceneError(
                loc + [name, int(bad[0]) // width],
                f"index {int(flat[bad[0]])} out of range (vertex count {v})",
            )
        return flat.reshape(-1, width) if width > 1 else flat

    lines = vertex_indices("lines", mesh.lines, 2)
    points = vertex_indices("points", mesh.points, 1)
    if mesh.indices is None and (lines is not None or points is not None):
        indices = np.zeros((0, 3), np.int64)
    elif mesh.indices is None:
        if v % 3:
            raise SceneError(
                loc + ["positions"], "without indices, the vertex count must be a multiple of 3"
            )
        indices = np.arange(v, dtype=np.int64).reshape(-1, 3)
    else:
        flat = np.asarray(mesh.indices, np.int64).reshape(-1)
        if flat.size % 3:
            raise SceneError(loc + ["indices"], "the index count must be a multiple of 3")
        bad = np.flatnonzero((flat < 0) | (flat >= v))
        if bad.size:
            raise SceneError(
                loc + ["indices", int(bad[0])],
                f"index {int(flat[bad[0]])} out of range (vertex count {v})",
            )
        indices = flat.reshape(-1, 3)

    def per_vertex(name: str, values: list | None, width: int) -> np.ndarray | None:
        if values is None:
            return None
        if len(values) != v:
            raise SceneError(loc + [name], f"{len(values)} values for {v} vertices")
        if width == 4:
            arr = np.array([list(c) + [1.0] * (4 - len(c)) for c in values], np.float32)
        else:
            arr = np.asarray(values, np.float32)
        if not np.all(np.isfinite(arr)):
            raise SceneError(loc + [name], "values must be finite")
        return arr

    normals = per_vertex("normals", mesh.normals, 3)
    if normals is not None:  # unit length, as the glTF loader makes them (zero rows: +Z)
        normals = normalize_rows(normals).astype(np.float32)
    uvs = [
        u
        for u in (per_vertex("uvs", mesh.uvs, 2), per_vertex("uvs1", mesh.uvs1, 2))
        if u is not None
    ]
    return Primitive(
        positions=positions.astype(np.float32),
        indices=indices,
        normals=normals,
        uvs=uvs,
        colors=per_vertex("colors", mesh.colors, 4),
        lines=lines,
        points=points,
    )


def _material(m: NativeMaterial, i: int) -> Material:
    color = list(m.color) + [1.0] * (4 - len(m.color))
    phong: dict[str, np.ndarray | float] = {}
    for key in PHONG_COLOURS:
        value = getattr(m, key)
        if value is not None:
            phong[key] = np.asarray(value, np.float32)
    if m.shininess is not None:
        phong["shininess"] = float(m.shininess)
    textures = {}
    for slot, tex in m.textures.items():
        name = f"/materials/{i}/textures/{slot}"
        try:
            data = base64.b64decode(tex.image, validate=True)
        except (binascii.Error, ValueError):
            raise SceneError(
                ["scene", "materials", i, "textures", slot, "image"], "not valid base64"
            ) from None
        textures[slot] = TextureRef(
            image=TextureImage(data=data, name=name),
            sampler=Sampler(wrap_s=tex.wrap_s, wrap_t=tex.wrap_t),
            texcoord=tex.texcoord,
            scale=tex.scale,
            srgb=slot in COLOR_SLOTS,
        )
    solid = None
    if m.solid_texture is not None:
        st = m.solid_texture
        solid = SolidTexture(
            type=st.type, scale=st.scale, colors=(tuple(st.colors[0]), tuple(st.colors[1]))
        )
    return Material(
        name=m.name,
        base_color=np.asarray(color, np.float32),
        metallic=m.metallic,
        roughness=m.roughness,
        emissive=np.asarray(m.emissive, np.float32),
        phong=phong,
        textures=textures,
        alpha_mode=m.alpha_mode,
        alpha_cutoff=m.alpha_cutoff,
        double_sided=m.double_sided,
        unlit=m.unlit,
        solid_texture=solid,
        uv_projection=m.uv_projection,
        transmission=np.broadcast_to(np.asarray(m.kt, np.float32), (3,)).copy(),
        ior=float(m.ior),
    )

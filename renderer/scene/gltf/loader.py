"""glTF 2.0 document → :class:`renderer.scene.model.Scene`: meshes, nodes, scenes, cameras,
lights."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence

import numpy as np

from renderer.errors import LimitError, RenderCancelled, SceneError
from renderer.scene.gltf._json import (
    as_numbers,
    child,
    get_enum,
    get_index,
    get_int,
    get_number,
    get_numbers,
    get_object,
    get_objects,
    get_str,
)
from renderer.scene.gltf.accessors import AccessorReader
from renderer.scene.gltf.compression import DRACO, decode_draco
from renderer.scene.gltf.container import BufferSource, Container, check_assets, parse_container
from renderer.scene.gltf.geometry import line_segments, triangulate
from renderer.scene.gltf.khr_materials import MATERIAL_EXTENSIONS
from renderer.scene.gltf.materials import MaterialBuilder
from renderer.scene.gltf.skins import parse_animations, parse_skins
from renderer.scene.gltf.variants import VARIANTS, parse_variant_mappings, parse_variant_names
from renderer.scene.meshops import (
    flat_normals,
    generate_tangents,
    normalize_rows,
    smooth_normals,
    trs_matrix,
)
from renderer.scene.model import LIGHT_TYPES, Camera, Light, Material, Mesh, Node, Primitive, Scene
from renderer.settings import Limits
from renderer.textures.refs import texcoord_of

SUPPORTED_EXTENSIONS = frozenset(
    {
        "KHR_lights_punctual",
        "KHR_texture_transform",
        "KHR_materials_unlit",
        "KHR_materials_emissive_strength",
        "KHR_materials_ior",
        "KHR_materials_specular",
        "KHR_mesh_quantization",
        "EXT_texture_webp",
        "KHR_texture_basisu",
        "EXT_meshopt_compression",
        "KHR_draco_mesh_compression",
        VARIANTS,
        *MATERIAL_EXTENSIONS,
    }
)
"""Extensions a file may list in ``extensionsRequired``."""

MAX_WARNINGS = 20
"""Warnings kept (they travel in response headers); the rest are counted in a last one."""

_INDEX_TYPES = (5121, 5123, 5125)
_ATTRIBUTE_TYPES = {"POSITION": ("VEC3",), "NORMAL": ("VEC3",), "TANGENT": ("VEC4",)}


def load_gltf(
    document: dict | bytes,
    assets: Mapping[str, bytes] | None = None,
    *,
    limits: Limits | None = None,
    cancel: Callable[[], bool] | None = None,
) -> Scene:
    """Loads a glTF 2.0 asset into the renderer's scene model.

    Args:
        document: a parsed ``.gltf`` JSON object, or the bytes of a ``.glb`` or ``.gltf`` file
            (GLB sniffed by its ``glTF`` magic).
        assets: files supplied with the request, by name; relative URIs resolve against these
            names exactly (percent-decoded), nothing else is ever read.
        limits: counts over these raise :class:`LimitError` (triangles, texture pixels).
        cancel: polled before each material and each mesh primitive and every
            :data:`NODES_PER_POLL` nodes; a True answer raises RenderCancelled.

    Returns:
        The scene: every mesh, material, node, camera and light of the file; ``roots`` are the
        default scene's (``scene``, else scene 0, else every parentless node).

    Raises:
        SceneError: malformed input, ``loc`` the glTF path at fault (``/accessors/3/count``).
        LimitError: a count over ``limits``.
        RenderCancelled: ``cancel()`` said so.
    """
    limits = limits or Limits()
    assets = assets or {}
    container = parse_container(document)
    check_assets(container.document, assets)
    return _Loader(container, assets, limits, cancel).load()


NODES_PER_POLL = 256
"""Nodes read between two polls of the loader's cancel flag."""


class _Loader:
    def __init__(
        self,
        container: Container,
        assets: Mapping[str, bytes],
        limits: Limits,
        cancel: Callable[[], bool] | None = None,
    ):
        self.doc = container.document
        self.cancel = cancel
        self.limits = limits
        self.warnings: list[str] = []
        self.buffers = BufferSource(get_objects(self.doc, "buffers", ""), container, assets)
        self.accessors = AccessorReader(
            self.doc, self.buffers, max_elements=3 * limits.max_triangles + 2
        )
        self.material_builder = MaterialBuilder(
            self.doc, self.accessors, assets, limits.max_texture_pixels, self.warnings
        )
        self.triangles_loaded = 0
        self.variants: list[str] = []  # KHR_materials_variants' names, read by load()

    def poll(self) -> None:
        """Raises RenderCancelled when the cancel flag says so."""
        if self.cancel is not None and self.cancel():
            raise RenderCancelled()

    def load(self) -> Scene:
        check_asset(self.doc)
        check_required_extensions(self.doc)
        used = self.doc.get("extensionsUsed", [])
        if isinstance(used, list):
            for name in used:
                if isinstance(name, str) and name not in SUPPORTED_EXTENSIONS:
                    self.warnings.append(f"extension {name} is not supported; ignored")
        self.poll()
        materials = self.material_builder.build_all(self.poll)
        cameras = [
            parse_camera(c, f"/cameras/{i}")
            for i, c in enumerate(get_objects(self.doc, "cameras", ""))
        ]
        lights = parse_lights(self.doc)
        self.variants = parse_variant_names(self.doc)
        meshes = [
            self.mesh(i, m, materials) for i, m in enumerate(get_objects(self.doc, "meshes", ""))
        ]
        nodes = self.nodes(len(meshes), len(cameras), len(lights))
        self.poll()
        scenes, default = self.scenes(nodes)
        scene = Scene(
            meshes=meshes,
            materials=materials,
            nodes=nodes,
            roots=list(default),
            lights=lights,
            cameras=cameras,
            warnings=self.warnings,
            scenes=scenes,
            skins=parse_skins(self.doc, self.accessors, nodes),
            animations=parse_animations(self.doc, self.accessors, nodes, meshes),
            variants=self.variants,
        )
        self.check_drawn_triangles(scene)
        self.check_skinned_meshes(scene)
        if len(self.warnings) > MAX_WARNINGS:
            extra = len(self.warnings) - MAX_WARNINGS
            del self.warnings[MAX_WARNINGS:]
            self.warnings.append(f"... and {extra} more warnings")
        return scene

    # -- meshes -----------------------------------------------------------------------------

    def mesh(self, index: int, obj: dict, materials: list[Material]) -> Mesh:
        loc = f"/meshes/{index}"
        primitives = get_objects(obj, "primitives", loc)
        if not primitives:
            raise SceneError(child(loc, "primitives"), "a mesh needs at least one primitive")
        weights = obj.get("weights", [])
        if not isinstance(weights, list):
            raise SceneError(child(loc, "weights"), "must be an array of numbers")
        weights = as_numbers(weights, child(loc, "weights"), len(weights))
        mesh = Mesh(name=get_str(obj, "name", loc, ""), weights=np.array(weights, np.float64))
        for p, prim in enumerate(primitives):
            self.poll()
            built = self.primitive(prim, f"{loc}/primitives/{p}", materials, weights)
            if built is not None:
                mesh.primitives.append(built)
        return mesh

    def attribute(self, attributes: dict, name: str, loc: str, kinds: tuple[str, ...]):
        """Attribute ``name`` as float32 (N, C), or None when absent; its type checked."""
        index = get_index(attributes, name, loc, len(self.accessors.accessors), "accessors")
        if index is None:
            return None
        kind = self.accessors.info(index)[0]
        if kind not in kinds:
            raise SceneError(
                child(loc, name), f"accessor {index} is {kind}; {name} must be {' or '.join(kinds)}"
            )
        values = self.accessors.read(index)
        if not np.all(np.isfinite(values)):
            raise SceneError(f"/accessors/{index}", f"{name} values must be finite")
        return values

    def primitive(
        self, obj: dict, loc: str, materials: list[Material], weights: Sequence[float] = ()
    ) -> Primitive | None:
        """One primitive, triangulated; points and lines (strips and loops as segments) keep
        their vertices with ``points`` / ``lines`` and no triangles.

        Morph targets are applied with the mesh's default ``weights`` (the rest pose).
        """
        mode = get_int(obj, "mode", loc, 4, minimum=0, maximum=6)
        aloc = child(loc, "attributes")
        attributes = get_object(obj, "attributes", loc, required=True)
        self.decode_draco(obj, loc, attributes)
        material_index = get_index(obj, "material", loc, len(materials), "materials")
        variant_materials = parse_variant_mappings(obj, loc, len(materials), len(self.variants))
        positions = self.attribute(attributes, "POSITION", aloc, ("VEC3",))
        if positions is None:
            self.warnings.append(f"{loc}: no POSITION attribute; skipped")
            return None
        vertex_count = positions.shape[0]
        normals = self.attribute(attributes, "NORMAL", aloc, ("VEC3",))
        tangents = self.attribute(attributes, "TANGENT", aloc, ("VEC4",))
        colors = self.attribute(attributes, "COLOR_0", aloc, ("VEC3", "VEC4"))
        if colors is not None:
            _, component, _, normalized = self.accessors.info(attributes["COLOR_0"])
            if component in (5121, 5123) and not normalized:
                # glTF requires normalized integer colours; an exporter that forgot the flag
                # still means 0..255 (0..65535) as 0..1.
                colors = colors / np.float32(255.0 if component == 5121 else 65535.0)
                self.warnings.append(f"{aloc}/COLOR_0: integer colours read as normalized")
        uvs: list[np.ndarray] = []
        while f"TEXCOORD_{len(uvs)}" in attributes:
            uvs.append(self.attribute(attributes, f"TEXCOORD_{len(uvs)}", aloc, ("VEC2",)))
        for name, values in [("NORMAL", normals), ("TANGENT", tangents), ("COLOR_0", colors)] + [
            (f"TEXCOORD_{i}", uv) for i, uv in enumerate(uvs)
        ]:
            if values is not None and values.shape[0] != vertex_count:
                raise SceneError(
                    child(aloc, name),
                    f"{values.shape[0]} values for {vertex_count} vertices (POSITION count)",
                )
        joints, skin_weights = self.skin_attributes(attributes, aloc, vertex_count)
        targets = self.morph_targets(obj, loc, weights, vertex_count)
        positions, normals, tangents = apply_morph_targets(
            targets, weights, positions, normals, tangents
        )
        index_accessor = get_index(obj, "indices", loc, len(self.accessors.accessors), "accessors")
        if index_accessor is None:
            order = np.arange(vertex_count, dtype=np.int64)
        else:
            kind, component, _, _ = self.accessors.info(index_accessor)
            if kind != "SCALAR" or component not in _INDEX_TYPES:
                raise SceneError(
                    child(loc, "indices"),
                    f"accessor {index_accessor} must be SCALAR unsigned byte, short or int",
                )
            order = self.accessors.read(index_accessor, as_float=False)[:, 0].astype(np.int64)
            if order.size and int(order.max()) >= vertex_count:
                bad = int(np.argmax(order >= vertex_count))
                raise SceneError(
                    child(loc, "indices"),
                    f"index {int(order[bad])} (item {bad} of accessor {index_accessor}) is out "
                    f"of range for {vertex_count} vertices",
                )
        if mode == 4 and order.size % 3:
            self.warnings.append(
                f"{loc}: {order.size} indices is not a multiple of 3; rest dropped"
            )
        lines = points = None
        if mode == 0:
            points, triangles = order, np.zeros((0, 3), np.int64)
        elif mode < 4:
            lines, triangles = line_segments(order, mode), np.zeros((0, 3), np.int64)
        else:
            triangles = triangulate(order, mode)
        # a segment or point is drawn as two triangles
        self.triangles_loaded += triangles.shape[0] + 2 * (
            (0 if lines is None else lines.shape[0]) + (0 if points is None else points.size)
        )
        if self.triangles_loaded > self.limits.max_triangles:
            raise LimitError(
                loc,
                f"the file has more than {self.limits.max_triangles} triangles "
                f"({self.triangles_loaded} so far)",
            )
        if colors is not None and colors.shape[1] == 3:
            colors = np.concatenate([colors, np.ones((vertex_count, 1), np.float32)], axis=1)
        computed_normals = normals is None and mode >= 4
        if normals is None and mode < 4:  # lines and points are unlit: any normal serves
            normals = np.tile(np.float32([0.0, 0.0, 1.0]), (vertex_count, 1))
        if normals is None:
            tangents = None  # glTF §3.7.2.1: supplied tangents are ignored without normals
            if index_accessor is None:
                # Flat normals: one vertex per triangle corner.
                corner = triangles.reshape(-1)
                positions = positions[corner]
                uvs = [uv[corner] for uv in uvs]
                colors = colors[corner] if colors is not None else None
                joints = [j[corner] for j in joints]
                skin_weights = [w[corner] for w in skin_weights]
                targets = [{k: d[corner] for k, d in t.items()} for t in targets]
                triangles = np.arange(corner.size, dtype=np.int64).reshape(-1, 3)
                normals = np.repeat(flat_normals(positions, triangles), 3, axis=0)
            else:
                normals = smooth_normals(positions, triangles)
        else:
            normals = normalize_rows(normals).astype(np.float32, copy=False)
        # the default material and every variant's: each must find its uv sets and tangents
        used = [material_index] if material_index is not None else []
        used += sorted(set(variant_materials.values()) - set(used))
        for index in used:
            for slot, ref in materials[index].textures.items():
                if texcoord_of(ref) >= len(uvs):
                    # The Khronos validator's MESH_PRIMITIVE_TOO_FEW_TEXCOORDS: an error.
                    raise SceneError(
                        f"{loc}/attributes",
                        f"material {index} samples its {slot} texture "
                        f"({ref.image.name}) with TEXCOORD_{texcoord_of(ref)}, which the "
                        "primitive lacks",
                    )
        normal_maps = [
            materials[i].textures[slot]
            for i in used
            for slot in ("normal", "clearcoat_normal")
            if slot in materials[i].textures
        ]
        if tangents is None and normal_maps:
            uv_set = texcoord_of(normal_maps[0])
            tangents = generate_tangents(positions, normals, uvs[uv_set], triangles)
        return Primitive(
            positions=np.ascontiguousarray(positions, np.float32),
            indices=triangles,
            normals=normals,
            uvs=[np.ascontiguousarray(uv, np.float32) for uv in uvs],
            colors=colors,
            tangents=tangents,
            material=material_index,
            joints=joints,
            weights=skin_weights,
            targets=targets,
            computed_normals=computed_normals,
            lines=lines,
            points=points,
            variant_materials=variant_materials,
        )

    def decode_draco(self, obj: dict, loc: str, attributes: dict) -> None:
        """A KHR_draco_mesh_compression primitive: its attributes and indices decoded into the
        accessor cache (the accessors keep their count, type and componentType)."""
        extensions = get_object(obj, "extensions", loc) or {}
        eloc = f"{loc}/extensions/{DRACO}"
        ext = get_object(extensions, DRACO, child(loc, "extensions"))
        if ext is None:
            return
        view = get_index(
            ext, "bufferView", eloc, len(self.accessors.buffer_views), "bufferViews", required=True
        )
        ids = get_object(ext, "attributes", eloc, required=True)
        attribute_ids = {
            name: get_int(ids, name, child(eloc, "attributes"), minimum=0) for name in ids
        }
        accessor_count = len(self.accessors.accessors)
        targets = {}
        for name in attribute_ids:
            index = get_index(
                attributes,
                name,
                child(loc, "attributes"),
                accessor_count,
                "accessors",
                required=True,
            )
            self.accessors.info(index)  # its count checked against the limit before decoding
            targets[name] = index
        decoded, faces = decode_draco(self.accessors.view_data(view), attribute_ids, eloc)
        for name, index in targets.items():
            self.accessors.provide(index, decoded[name])
        index_accessor = get_index(obj, "indices", loc, accessor_count, "accessors")
        if index_accessor is not None:
            self.accessors.provide(index_accessor, faces.reshape(-1, 1))

    def skin_attributes(
        self, attributes: dict, loc: str, vertex_count: int
    ) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """JOINTS_n as (V, 4) int64 and WEIGHTS_n as (V, 4) float32, every set present."""
        joints: list[np.ndarray] = []
        weights: list[np.ndarray] = []
        while f"JOINTS_{len(joints)}" in attributes:
            n = len(joints)
            jname, wname = f"JOINTS_{n}", f"WEIGHTS_{n}"
            index = get_index(attributes, jname, loc, len(self.accessors.accessors), "accessors")
            kind, component, count, _ = self.accessors.info(index)
            if kind != "VEC4" or component not in (5121, 5123):
                raise SceneError(
                    child(loc, jname), f"accessor {index} must be VEC4 unsigned byte or short"
                )
            values = self.attribute(attributes, wname, loc, ("VEC4",))
            if values is None:
                raise SceneError(child(loc, wname), f"{jname} needs {wname}")
            for name, got in ((jname, count), (wname, values.shape[0])):
                if got != vertex_count:
                    raise SceneError(child(loc, name), f"{got} values for {vertex_count} vertices")
            joints.append(self.accessors.read(index, as_float=False).astype(np.int64))
            weights.append(np.asarray(values, np.float32))
        return joints, weights

    def morph_targets(
        self, obj: dict, loc: str, weights: Sequence[float], vertex_count: int
    ) -> list[dict[str, np.ndarray]]:
        """The primitive's morph targets: {"POSITION" | "NORMAL" | "TANGENT": (V, 3) float32}."""
        target_objs = get_objects(obj, "targets", loc)
        if weights and len(target_objs) != len(weights):
            raise SceneError(
                child(loc, "targets"),
                f"{len(target_objs)} targets for {len(weights)} mesh weights",
            )
        targets = []
        for t, target in enumerate(target_objs):
            tloc = f"{loc}/targets/{t}"
            deltas = {}
            for name in ("POSITION", "NORMAL", "TANGENT"):
                delta = self.attribute(target, name, tloc, ("VEC3",))
                if delta is None:
                    continue
                if delta.shape[0] != vertex_count:
                    raise SceneError(child(tloc, name), "count differs from POSITION's")
                deltas[name] = delta
            targets.append(deltas)
        return targets

    # -- nodes and scenes ---------------------------------------------------------------------

    def nodes(self, mesh_count: int, camera_count: int, light_count: int) -> list[Node]:
        objs = get_objects(self.doc, "nodes", "")
        animated = bool(get_objects(self.doc, "animations", ""))
        skin_count = len(get_objects(self.doc, "skins", ""))
        nodes = []
        parent = [-1] * len(objs)
        for i, obj in enumerate(objs):
            if i % NODES_PER_POLL == NODES_PER_POLL - 1:
                self.poll()
            loc = f"/nodes/{i}"
            node = Node(
                name=get_str(obj, "name", loc, ""),
                matrix=node_matrix(obj, loc),
                mesh=get_index(obj, "mesh", loc, mesh_count, "meshes"),
                camera=get_index(obj, "camera", loc, camera_count, "cameras"),
            )
            ext = get_object(obj, "extensions", loc) or {}
            lights_ext = get_object(ext, "KHR_lights_punctual", child(loc, "extensions"))
            if lights_ext is not None:
                node.light = get_index(
                    lights_ext,
                    "light",
                    f"{loc}/extensions/KHR_lights_punctual",
                    light_count,
                    "lights",
                    required=True,
                )
            if animated and "matrix" not in obj:
                node.trs = node_trs(obj, loc)  # what the animation channels replace
            node.skin = get_index(obj, "skin", loc, skin_count, "skins")
            if "weights" in obj:
                weights = obj["weights"]
                if not isinstance(weights, list):
                    raise SceneError(child(loc, "weights"), "must be an array of numbers")
                node.weights = np.array(
                    as_numbers(weights, child(loc, "weights"), len(weights)), np.float64
                )
            children = obj.get("children", [])
            if not isinstance(children, list):
                raise SceneError(child(loc, "children"), "must be an array of node indices")
            by_position = dict(enumerate(children))
            for j in range(len(children)):
                c = get_index(by_position, j, child(loc, "children"), len(objs), "nodes")
                if c == i:
                    raise SceneError(f"{loc}/children/{j}", "a node cannot be its own child")
                if parent[c] != -1:
                    raise SceneError(
                        f"{loc}/children/{j}",
                        f"node {c} already has parent {parent[c]} (glTF nodes form trees)",
                    )
                parent[c] = i
                node.children.append(c)
            nodes.append(node)
        # Nodes on a cycle are unreachable from the parentless ones.
        reached = [False] * len(nodes)
        stack = [i for i, p in enumerate(parent) if p == -1]
        while stack:
            i = stack.pop()
            reached[i] = True
            stack.extend(nodes[i].children)
        if not all(reached):
            first = reached.index(False)
            raise SceneError(f"/nodes/{first}/children", "the node hierarchy has a cycle")
        self.parent = parent
        return nodes

    def scenes(self, nodes: list[Node]) -> tuple[list[list[int]], list[int]]:
        """(roots of every scene, roots of the default scene)."""
        scene_objs = get_objects(self.doc, "scenes", "")
        scenes = []
        for s, obj in enumerate(scene_objs):
            loc = f"/scenes/{s}"
            items = obj.get("nodes", [])
            if not isinstance(items, list):
                raise SceneError(child(loc, "nodes"), "must be an array of node indices")
            roots = []
            by_position = dict(enumerate(items))
            for j in range(len(items)):
                n = get_index(by_position, j, child(loc, "nodes"), len(nodes), "nodes")
                if self.parent[n] != -1:
                    raise SceneError(f"{loc}/nodes/{j}", f"node {n} is not a root node")
                roots.append(n)
            scenes.append(roots)
        default_index = get_index(self.doc, "scene", "", len(scene_objs), "scenes")
        if default_index is not None:
            default = scenes[default_index]
        elif scenes:
            default = scenes[0]
        else:
            default = [i for i, p in enumerate(self.parent) if p == -1]
        self.default_scene = default_index if default_index is not None else 0
        return scenes, default

    def check_skinned_meshes(self, scene: Scene) -> None:
        """Every JOINTS_n index of a skinned node's mesh names a joint of its skin."""
        for n, node in enumerate(scene.nodes):
            if node.skin is None:
                continue
            if node.mesh is None:
                raise SceneError(f"/nodes/{n}/skin", "a skinned node needs a mesh")
            joint_count = len(scene.skins[node.skin].joints)
            for p, prim in enumerate(scene.meshes[node.mesh].primitives):
                for s, joints in enumerate(prim.joints):
                    if joints.size and int(joints.max()) >= joint_count:
                        raise SceneError(
                            f"/meshes/{node.mesh}/primitives/{p}/attributes/JOINTS_{s}",
                            f"joint {int(joints.max())} is out of range: skin {node.skin} "
                            f"(of node {n}) has {joint_count} joints",
                        )

    def check_drawn_triangles(self, scene: Scene) -> None:
        """Instancing may draw far more triangles than are stored: check the default scene."""
        per_mesh = [sum(p.triangle_count for p in m.primitives) for m in scene.meshes]
        drawn = 0
        stack = list(scene.roots)
        while stack:
            node = scene.nodes[stack.pop()]
            if node.mesh is not None:
                drawn += per_mesh[node.mesh]
            stack.extend(node.children)
        if drawn > self.limits.max_triangles:
            loc = f"/scenes/{self.default_scene}" if scene.scenes else "/nodes"
            raise LimitError(
                loc, f"the scene draws {drawn} triangles > {self.limits.max_triangles}"
            )


def apply_morph_targets(
    targets: list[dict[str, np.ndarray]],
    weights: Sequence[float],
    positions: np.ndarray,
    normals: np.ndarray | None,
    tangents: np.ndarray | None,
) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """(positions, normals, tangents) + Σ weight_i × target_i (glTF §3.7.2.2), float32."""
    out = {"POSITION": positions, "NORMAL": normals, "TANGENT": tangents}
    for target, weight in zip(targets, weights, strict=False):
        for name, delta in target.items():
            if weight == 0 or out[name] is None:
                continue
            base = np.array(out[name], np.float32)
            base[:, :3] += np.float32(weight) * delta
            out[name] = base
    return out["POSITION"], out["NORMAL"], out["TANGENT"]


def check_asset(doc: dict) -> None:
    """``asset.version`` must be 2.x (``minVersion`` at most 2.0)."""
    asset = get_object(doc, "asset", "", required=True)
    version = get_str(asset, "version", "/asset")
    if not version.startswith("2."):
        raise SceneError("/asset/version", f"glTF version {version!r} is not supported (2.0)")
    min_version = get_str(asset, "minVersion", "/asset", "2.0")
    if min_version != "2.0":
        raise SceneError("/asset/minVersion", f"glTF minVersion {min_version!r} is not supported")


def check_required_extensions(doc: dict) -> None:
    """Every name in ``extensionsRequired`` must be one we implement."""
    required = doc.get("extensionsRequired", [])
    if not isinstance(required, list):
        raise SceneError("/extensionsRequired", "must be an array of extension names")
    for i, name in enumerate(required):
        if not isinstance(name, str):
            raise SceneError(f"/extensionsRequired/{i}", "must be an extension name")
        if name not in SUPPORTED_EXTENSIONS:
            supported = ", ".join(sorted(SUPPORTED_EXTENSIONS))
            raise SceneError(
                f"/extensionsRequired/{i}",
                f"required extension {name} is not supported (supported: {supported})",
            )


def node_trs(obj: dict, loc: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(translation (3,), unit quaternion xyzw (4,), scale (3,)) float64 of a TRS node."""
    q = np.array(get_numbers(obj, "rotation", loc, 4, [0.0, 0.0, 0.0, 1.0]), np.float64)
    return (
        np.array(get_numbers(obj, "translation", loc, 3, [0.0, 0.0, 0.0]), np.float64),
        q / max(math.sqrt(float(q @ q)), 1e-12),
        np.array(get_numbers(obj, "scale", loc, 3, [1.0, 1.0, 1.0]), np.float64),
    )


def node_matrix(obj: dict, loc: str) -> np.ndarray:
    """(4, 4) float64 local matrix: ``matrix`` (column-major) or T · R · S."""
    if "matrix" in obj:
        values = get_numbers(obj, "matrix", loc, 16)
        return np.array(values, np.float64).reshape(4, 4).T
    q = None
    if "rotation" in obj:
        q = get_numbers(obj, "rotation", loc, 4, minimum=-1.0, maximum=1.0)
        if math.sqrt(sum(c * c for c in q)) < 1e-6:
            raise SceneError(child(loc, "rotation"), "the rotation quaternion has zero length")
    return trs_matrix(
        get_numbers(obj, "translation", loc, 3) if "translation" in obj else None,
        q,
        get_numbers(obj, "scale", loc, 3) if "scale" in obj else None,
    )


def parse_camera(obj: dict, loc: str) -> Camera:
    """A glTF camera (perspective or orthographic)."""
    kind = get_enum(
        obj, "type", loc, {"perspective": "perspective", "orthographic": "orthographic"}
    )
    name = get_str(obj, "name", loc, "")
    if kind == "perspective":
        p = get_object(obj, "perspective", loc, required=True)
        ploc = child(loc, "perspective")
        znear = get_number(p, "znear", ploc, exclusive_minimum=0.0)
        zfar = get_number(p, "zfar", ploc, None, exclusive_minimum=znear)
        return Camera(
            projection="perspective",
            yfov=get_number(p, "yfov", ploc, exclusive_minimum=0.0, maximum=math.pi - 1e-6),
            aspect=get_number(p, "aspectRatio", ploc, None, exclusive_minimum=0.0),
            znear=znear,
            zfar=zfar,
            name=name,
        )
    o = get_object(obj, "orthographic", loc, required=True)
    oloc = child(loc, "orthographic")
    znear = get_number(o, "znear", oloc, minimum=0.0)
    xmag = get_number(o, "xmag", oloc)
    ymag = get_number(o, "ymag", oloc)
    if xmag == 0 or ymag == 0:
        raise SceneError(child(oloc, "xmag" if xmag == 0 else "ymag"), "must not be zero")
    return Camera(
        projection="orthographic",
        znear=znear,
        zfar=get_number(o, "zfar", oloc, exclusive_minimum=znear),
        xmag=abs(xmag),
        ymag=abs(ymag),
        name=name,
    )


def parse_lights(doc: dict) -> list[Light]:
    """The document's KHR_lights_punctual lights."""
    ext = get_object(doc, "extensions", "") or {}
    punctual = get_object(ext, "KHR_lights_punctual", "/extensions")
    if punctual is None:
        return []
    base = "/extensions/KHR_lights_punctual"
    lights = []
    for i, obj in enumerate(get_objects(punctual, "lights", base)):
        loc = f"{base}/lights/{i}"
        kind = get_enum(obj, "type", loc, {k: k for k in LIGHT_TYPES})
        light = Light(
            type=kind,
            color=np.array(
                get_numbers(obj, "color", loc, 3, [1.0, 1.0, 1.0], minimum=0.0), np.float32
            ),
            intensity=get_number(obj, "intensity", loc, 1.0, minimum=0.0),
            range=None
            if kind == "directional"
            else get_number(obj, "range", loc, None, exclusive_minimum=0.0),
            name=get_str(obj, "name", loc, ""),
        )
        if kind == "spot":
            spot = get_object(obj, "spot", loc, required=True)
            sloc = child(loc, "spot")
            outer = get_number(
                spot,
                "outerConeAngle",
                sloc,
                math.pi / 4,
                exclusive_minimum=0.0,
                maximum=math.pi / 2,
            )
            inner = get_number(spot, "innerConeAngle", sloc, 0.0, minimum=0.0)
            if inner >= outer:
                raise SceneError(
                    child(sloc, "innerConeAngle"), f"{inner} must be below outerConeAngle {outer}"
                )
            light.inner_cone, light.outer_cone = inner, outer
        lights.append(light)
    return lights

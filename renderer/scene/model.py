"""The renderer's scene model: meshes, materials, textures, lights, cameras and a node hierarchy.

Plain dataclasses holding numpy arrays; loaders (native JSON in ``renderer.scene.native``, glTF in
``renderer.scene.gltf``) build them, the pipeline only reads them. Units are scene units (metres for
glTF); all colours are linear RGB(A). Axes follow glTF: +Y up, cameras look down -Z.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field, replace
from operator import attrgetter
from typing import Literal, get_args

import numpy as np

from renderer.shading.phong import phong_terms

# The scene's lists of allowed values, each defined once (the native schema, the glTF loader,
# the texture sampler and the shading stage use these).
WrapMode = Literal["repeat", "mirrored_repeat", "clamp_to_edge"]
WRAP_MODES: tuple[str, ...] = get_args(WrapMode)
AlphaMode = Literal["opaque", "mask", "blend"]
ALPHA_MODES: tuple[str, ...] = get_args(AlphaMode)
SolidTextureType = Literal["checker3d", "perlin", "marble", "wood"]
SOLID_TEXTURES: tuple[str, ...] = get_args(SolidTextureType)
UvProjection = Literal["planar", "cylindrical", "spherical", "box"]
UV_PROJECTIONS: tuple[str, ...] = get_args(UvProjection)
LightType = Literal["directional", "point", "spot"]
LIGHT_TYPES: tuple[str, ...] = get_args(LightType)
TextureSlot = Literal[
    "base_color",
    "metallic_roughness",
    "normal",
    "occlusion",
    "emissive",
    "bump",
    "kd",
    "ks",
    "shininess",
    "alpha",
    "specular",
    "specular_color",
]
TEXTURE_SLOTS: tuple[str, ...] = get_args(TextureSlot)
LayerSlot = Literal[
    "transmission",
    "thickness",
    "clearcoat",
    "clearcoat_roughness",
    "clearcoat_normal",
    "sheen_color",
    "sheen_roughness",
]
LAYER_SLOTS: tuple[str, ...] = get_args(LayerSlot)
"""glTF-only texture slots of the KHR_materials_* layers: transmission (R), volume thickness
(G), clearcoat (R), clearcoat roughness (G), clearcoat normal map, sheen colour (sRGB RGB),
sheen roughness (A); read by :class:`Transmission`, :class:`Clearcoat`, :class:`Sheen`."""
COLOR_SLOTS = ("base_color", "emissive", "kd", "ks", "specular_color")
"""The texture slots holding sRGB-encoded colour; the others hold linear data."""


@dataclass
class TextureImage:
    """An encoded image (PNG, JPEG, EXR, HDR bytes) as it came in; decoding is lazy and cached.

    Attributes:
        data: the encoded bytes.
        name: where it came from (a glTF path like ``/images/0`` or a native field), for errors.
        mime: the declared MIME type, if any (the bytes are sniffed regardless).
    """

    data: bytes
    name: str
    mime: str | None = None


@dataclass
class Sampler:
    """Texture sampling state (glTF sampler). Filters are GL enum names or None (= settings)."""

    wrap_s: WrapMode = "repeat"
    wrap_t: WrapMode = "repeat"
    mag_filter: str | None = None
    min_filter: str | None = None


@dataclass
class TextureTransform:
    """KHR_texture_transform: uv' = T(offset) · R(rotation) · S(scale) · uv."""

    offset: tuple[float, float] = (0.0, 0.0)
    rotation: float = 0.0
    scale: tuple[float, float] = (1.0, 1.0)
    texcoord: int | None = None

    def matrix(self) -> np.ndarray:
        """The (3, 3) float64 matrix applied to homogeneous uv row vectors as ``M @ [u, v, 1]``."""
        c, s = np.cos(self.rotation), np.sin(self.rotation)
        t = np.array([[1, 0, self.offset[0]], [0, 1, self.offset[1]], [0, 0, 1]], np.float64)
        r = np.array([[c, s, 0], [-s, c, 0], [0, 0, 1]], np.float64)
        sc = np.array([[self.scale[0], 0, 0], [0, self.scale[1], 0], [0, 0, 1]], np.float64)
        return t @ r @ sc


@dataclass
class TextureRef:
    """A material's use of a texture.

    Attributes:
        image: the texture's image.
        sampler: wrap modes and filters.
        texcoord: which uv set of the primitive (0 or 1).
        scale: normal-map scale, occlusion strength or bump height scale (1 otherwise).
        transform: optional KHR_texture_transform.
        srgb: True for colour data (base colour, emissive), False for data textures.
    """

    image: TextureImage
    sampler: Sampler = field(default_factory=Sampler)
    texcoord: int = 0
    scale: float = 1.0
    transform: TextureTransform | None = None
    srgb: bool = True


@dataclass
class SolidTexture:
    """A procedural 3D texture of the object-space position (docs/gltf.md ``solid_texture``)."""

    type: SolidTextureType
    scale: float = 1.0
    colors: tuple[tuple[float, float, float], tuple[float, float, float]] = (
        (0.0, 0.0, 0.0),
        (1.0, 1.0, 1.0),
    )


@dataclass
class Transmission:
    """KHR_materials_transmission with KHR_materials_volume (docs/gltf.md): the fraction of
    the dielectric base that is transmitted instead of diffusely reflected, and the
    attenuation of what comes through.

    At a pixel with transmission τ = ``factor`` × the ``transmission`` texture's R, K_D (and
    K_A) are weighted by 1 − τ and K_T = τ (1 − metallic) base.rgb × A, A the Beer-Lambert
    attenuation ``attenuation_color`` ^ (thickness / ``attenuation_distance``), thickness =
    ``thickness`` × the ``thickness`` texture's G (scene units of the mesh; the node's scale is
    not applied). ``thickness`` 0 is thin-walled: the ray is not bent. Otherwise it refracts
    with the material's ``ior`` (KHR_materials_ior, 1.5).

    Attributes:
        factor: transmissionFactor in [0, 1].
        thickness: thicknessFactor ≥ 0.
        attenuation_distance: > 0, inf: no attenuation.
        attenuation_color: (3,) linear RGB in [0, 1].
    """

    factor: float = 0.0
    thickness: float = 0.0
    attenuation_distance: float = float("inf")
    attenuation_color: np.ndarray = field(default_factory=lambda: np.ones(3, np.float32))

    def attenuation(self, thickness: np.ndarray | float) -> np.ndarray:
        """(3, N) (or (3,)) Beer-Lambert transmittance through ``thickness`` (N,) units."""
        exponent = np.asarray(thickness, np.float64) / self.attenuation_distance
        colour = np.asarray(self.attenuation_color, np.float64)
        return np.power(colour.reshape((3,) + (1,) * exponent.ndim), exponent).astype(np.float32)


@dataclass
class Clearcoat:
    """KHR_materials_clearcoat: a GGX layer (F0 0.04, α = roughness²) over the base, which it
    attenuates by 1 − clearcoat × Fc. ``factor`` × the ``clearcoat`` texture's R is the
    layer's weight, ``roughness`` × the ``clearcoat_roughness`` texture's G its roughness;
    the ``clearcoat_normal`` texture (with its scale) perturbs the layer's normal only."""

    factor: float = 0.0
    roughness: float = 0.0


@dataclass
class Sheen:
    """KHR_materials_sheen: a Charlie (Estevez-Kulla) sheen lobe over the base. ``color``
    (3,) linear × the ``sheen_color`` texture's RGB, ``roughness`` × the ``sheen_roughness``
    texture's A; colour 0 disables the layer."""

    color: np.ndarray = field(default_factory=lambda: np.zeros(3, np.float32))
    roughness: float = 0.0


@dataclass
class Material:
    """A surface, described by glTF's metallic-roughness parameters plus Phong overrides.

    The Phong terms follow the README's mapping (:mod:`renderer.shading.phong`, its one
    definition); any key of ``phong`` (``ka``, ``kd``, ``ks``, ``shininess``, ``ke``) overrides
    its term.

    Attributes:
        base_color: (4,) linear RGBA factor.
        metallic, roughness: scalars in [0, 1].
        emissive: (3,) linear RGB (already multiplied by any emissive strength).
        phong: explicit Phong terms; colours as (3,) arrays, shininess as a float.
        textures: by slot: ``base_color``, ``metallic_roughness``, ``normal``, ``occlusion``,
            ``emissive``, ``bump``, ``kd``, ``ks``, ``shininess``, ``alpha``.
        alpha_mode: ``opaque``, ``mask`` (discard below ``alpha_cutoff``) or ``blend``.
        double_sided: back faces are drawn (with flipped normals) even when culling.
        unlit: KHR_materials_unlit: the colour is the base colour, no lighting.
        solid_texture: replaces the base colour with a procedural texture.
        uv_projection: for meshes without uvs: ``planar``, ``cylindrical``, ``spherical``, ``box``.
        transmission: (3,) K_T, the Phong model's transmission (0: opaque; see
            renderer.pipeline.transmission); ior: its index of refraction, also the PBR
            dielectric's F0 = ((ior − 1) / (ior + 1))² (KHR_materials_ior).
        specular, specular_color: KHR_materials_specular's factors (the dielectric's F90 and
            F0 scale; textures ``specular`` (A) and ``specular_color`` (RGB) multiply them).
        metallic_roughness: a glTF metallic-roughness material: ``reflectance: "auto"`` draws
            it with the PBR BRDF (unless it has explicit Phong terms); native ones with Phong.
        gltf_transmission: KHR_materials_transmission / _volume (:class:`Transmission`):
            K_T and the diffuse weight per pixel; ``transmission`` then holds K_T of the
            untextured factors.
        clearcoat, sheen: KHR_materials_clearcoat / _sheen layers (:class:`Clearcoat`,
            :class:`Sheen`), or None.
    """

    name: str = ""
    base_color: np.ndarray = field(default_factory=lambda: np.ones(4, np.float32))
    metallic: float = 1.0
    roughness: float = 1.0
    emissive: np.ndarray = field(default_factory=lambda: np.zeros(3, np.float32))
    phong: dict[str, np.ndarray | float] = field(default_factory=dict)
    textures: dict[str, TextureRef] = field(default_factory=dict)
    alpha_mode: AlphaMode = "opaque"
    alpha_cutoff: float = 0.5
    double_sided: bool = False
    unlit: bool = False
    solid_texture: SolidTexture | None = None
    uv_projection: UvProjection | None = None
    transmission: np.ndarray = field(default_factory=lambda: np.zeros(3, np.float32))
    ior: float = 1.5
    specular: float = 1.0
    specular_color: np.ndarray = field(default_factory=lambda: np.ones(3, np.float32))
    metallic_roughness: bool = False
    gltf_transmission: Transmission | None = None
    clearcoat: Clearcoat | None = None
    sheen: Sheen | None = None

    @property
    def transmissive(self) -> bool:
        """Drawn by the transmission pass (K_T > 0 somewhere)."""
        return bool(np.any(np.asarray(self.transmission) > 0)) or (
            self.gltf_transmission is not None and self.gltf_transmission.factor > 0
        )

    @property
    def refraction_ior(self) -> float:
        """The ior the transmission pass bends rays with: a thin-walled glTF transmission
        (no volume thickness) lets them through straight (1)."""
        if self.gltf_transmission is not None and self.gltf_transmission.thickness == 0.0:
            return 1.0
        return self.ior

    def phong_terms(self) -> dict[str, np.ndarray | float]:
        """Constant (untextured) Phong terms: ``ka, kd, ks`` (3,), ``ke`` (3,), ``shininess``
        (:func:`renderer.shading.phong.phong_terms`)."""
        return phong_terms(
            self.base_color[:3], self.metallic, self.roughness, self.emissive, self.phong
        )


DEFAULT_MATERIAL = Material(name="default", metallic=0.0, roughness=0.5)
"""glTF's default material is white, metallic 1, roughness 1; a metal that reflects nothing but
its specular lobe looks black under Phong, so unassigned primitives get a white dielectric."""


@dataclass
class Primitive:
    """Triangles sharing one material.

    Attributes:
        positions: (V, 3) float32 object-space positions.
        indices: (T, 3) int64 vertex indices, counter-clockwise front faces.
        normals: (V, 3) float32 unit normals, or None (computed from the faces).
        uvs: texture coordinate sets, each (V, 2) float32, glTF convention (v down).
        colors: (V, 4) float32 linear RGBA vertex colours, or None.
        tangents: (V, 4) float32 (xyz, handedness w), or None.
        material: index into ``Scene.materials``, or None for the default material.
        joints: skin joint sets (JOINTS_n), each (V, 4) int64 indices into the skin's joints.
        weights: their weights (WEIGHTS_n), each (V, 4) float32.
        targets: morph targets, each {"POSITION" | "NORMAL" | "TANGENT": (V, 3) float32 delta};
            ``positions``/``normals``/``tangents`` already hold the mesh's default weights.
        computed_normals: the normals were computed from the faces (recomputed when posed).
        lines: (S, 2) int64 vertex indices of line segments (glTF LINES, LINE_STRIP and
            LINE_LOOP, strips and loops split into segments), or None.
        points: (P,) int64 vertex indices of points (glTF POINTS), or None. Lines and points
            are drawn as screen-aligned quads of ``line_width`` / ``point_size`` pixels
            (:mod:`renderer.pipeline.lines`); such a primitive usually has no triangles
            (``indices`` (0, 3)).
        variant_materials: KHR_materials_variants: variant index (into ``Scene.variants``) →
            index into ``Scene.materials`` used instead of ``material`` when that variant is
            selected.
    """

    positions: np.ndarray
    indices: np.ndarray
    normals: np.ndarray | None = None
    uvs: list[np.ndarray] = field(default_factory=list)
    colors: np.ndarray | None = None
    tangents: np.ndarray | None = None
    material: int | None = None
    joints: list[np.ndarray] = field(default_factory=list)
    weights: list[np.ndarray] = field(default_factory=list)
    targets: list[dict[str, np.ndarray]] = field(default_factory=list)
    computed_normals: bool = False
    lines: np.ndarray | None = None
    points: np.ndarray | None = None
    variant_materials: dict[int, int] = field(default_factory=dict)

    @property
    def triangle_count(self) -> int:
        return int(self.indices.shape[0])


@dataclass
class Mesh:
    """Primitives drawn together; ``weights`` are the default morph target weights."""

    name: str = ""
    primitives: list[Primitive] = field(default_factory=list)
    weights: np.ndarray = field(default_factory=lambda: np.zeros(0, np.float64))


@dataclass
class Light:
    """A punctual light (KHR_lights_punctual) in its node's frame: at the origin, along -Z.

    Attributes:
        type: ``directional``, ``point`` or ``spot``.
        color: (3,) linear RGB; the radiance is color × intensity (÷ d² for point and spot).
        range: distance beyond which a point/spot light contributes nothing (None: infinite).
        inner_cone, outer_cone: spot cone half-angles in radians.
    """

    type: LightType = "directional"
    color: np.ndarray = field(default_factory=lambda: np.ones(3, np.float32))
    intensity: float = 1.0
    range: float | None = None
    inner_cone: float = 0.0
    outer_cone: float = np.pi / 4
    name: str = ""


@dataclass
class WorldLight:
    """A light placed in the world: ``position`` (3,), unit ``direction`` (3,) it shines along."""

    light: Light
    position: np.ndarray
    direction: np.ndarray


@dataclass
class Camera:
    """A camera definition in its node's frame (looking down -Z, +Y up).

    Attributes:
        projection: ``perspective``, ``orthographic`` or ``intrinsics`` (pinhole, in pixels).
        yfov: vertical field of view in radians (perspective).
        aspect: width / height, or None to take the output's.
        znear, zfar: clip distances along the viewing axis (zfar None: infinite perspective).
        xmag, ymag: half width and half height of the orthographic view volume.
        fx, fy, cx, cy: OpenCV-style intrinsics in output pixels (u = fx·X/Z + cx).
    """

    projection: Literal["perspective", "orthographic", "intrinsics"] = "perspective"
    yfov: float = np.pi / 4
    aspect: float | None = None
    znear: float = 0.01
    zfar: float | None = 1000.0
    xmag: float | None = None
    ymag: float = 1.0
    fx: float = 0.0
    fy: float = 0.0
    cx: float = 0.0
    cy: float = 0.0
    name: str = ""


@dataclass(slots=True)
class Node:
    """A node of the hierarchy. ``matrix`` (4, 4) float64 maps this node's frame to its parent's.

    ``skin`` indexes ``Scene.skins``; ``weights`` (W,) overrides its mesh's morph weights;
    ``trs`` is (translation (3,), rotation quaternion xyzw (4,), scale (3,)) when the node was
    given as TRS rather than a matrix in a file with animations (what the channels replace).
    """

    name: str = ""
    matrix: np.ndarray = field(default_factory=lambda: np.eye(4))
    mesh: int | None = None
    camera: int | None = None
    light: int | None = None
    children: list[int] = field(default_factory=list)
    skin: int | None = None
    weights: np.ndarray | None = None
    trs: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None


@dataclass
class Skin:
    """A glTF skin: joint nodes and their (J, 4, 4) float64 inverse bind matrices."""

    joints: list[int]
    inverse_bind: np.ndarray
    name: str = ""


@dataclass
class AnimationSampler:
    """Keyframes: ``times`` (K,) float64 seconds, increasing; ``values`` (K, C) float64, or
    (K, 3, C) in-tangent, value, out-tangent for ``CUBICSPLINE``."""

    times: np.ndarray
    values: np.ndarray
    interpolation: Literal["STEP", "LINEAR", "CUBICSPLINE"] = "LINEAR"


@dataclass
class AnimationChannel:
    """One animated property: node ``node``'s translation, rotation, scale or weights."""

    node: int
    path: Literal["translation", "rotation", "scale", "weights"]
    sampler: AnimationSampler


@dataclass
class Animation:
    name: str = ""
    channels: list[AnimationChannel] = field(default_factory=list)


@dataclass
class DrawItem:
    """One primitive placed in the world by a node: one instance of an :class:`InstancedDraw`.

    Attributes:
        primitive: the geometry.
        material: the resolved material.
        world: (4, 4) float64 object-to-world matrix.
        label: per-object id for ``label.png`` (node index + 1).
        node: the node's index.
    """

    primitive: Primitive
    material: Material
    world: np.ndarray
    label: int
    node: int


@dataclass
class InstancedDraw:
    """One primitive's arrays drawn at N places: what the pipeline's vertex stage transforms,
    all N instances in one pass.

    The primitives of every node using the same mesh (and of meshes sharing the same arrays,
    as the native format's objects of one shape do) are one draw, whatever nodes lie between
    them; ``order`` keeps each instance's place among all of the scene's drawn instances, so
    triangle ids follow the node walk (a node's primitives in mesh order) as if each instance
    were drawn alone.

    Attributes:
        primitive: the geometry (its ``material`` is that of the first instance; each
            instance has its own in ``materials``).
        worlds: (N, 4, 4) float64 object-to-world matrices.
        nodes: (N,) int64 node of each instance (its label is the node index + 1).
        materials: (N,) int64 index into ``Scene.materials``, -1 for the default material.
        order: (N,) int64 increasing position of each instance among the drawn instances.
    """

    primitive: Primitive
    worlds: np.ndarray
    nodes: np.ndarray
    materials: np.ndarray
    order: np.ndarray

    @property
    def count(self) -> int:
        return int(self.order.shape[0])


def _set_at(values: list) -> np.ndarray:
    """(n,) int64 positions of the values that are not None (one pass in C)."""
    if values.count(None) == len(values):
        return np.zeros(0, np.int64)
    return np.flatnonzero(np.not_equal(np.array(values, object), None))


def _array_key(prim: Primitive) -> tuple:
    """What primitives must share to be instances of one draw: the same arrays."""
    return (
        id(prim.positions),
        id(prim.indices),
        id(prim.normals),
        id(prim.colors),
        id(prim.tangents),
        id(prim.lines),
        id(prim.points),
        *map(id, prim.uvs),
    )


@dataclass
class Scene:
    """A whole scene: the node hierarchy and what its nodes refer to.

    ``roots`` lists the root nodes of the scene to draw; ``scenes`` the roots of every glTF
    scene. ``warnings`` collects things the loader skipped (unsupported primitive modes and the
    like), to be reported to the user. ``variants`` names the KHR_materials_variants of the
    file (what :meth:`select_variant` takes).
    """

    meshes: list[Mesh] = field(default_factory=list)
    materials: list[Material] = field(default_factory=list)
    nodes: list[Node] = field(default_factory=list)
    roots: list[int] = field(default_factory=list)
    lights: list[Light] = field(default_factory=list)
    cameras: list[Camera] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    scenes: list[list[int]] = field(default_factory=list)
    skins: list[Skin] = field(default_factory=list)
    animations: list[Animation] = field(default_factory=list)
    variants: list[str] = field(default_factory=list)

    def select_variant(self, name: str | None) -> Scene:
        """This scene with material variant ``name``'s materials on the primitives that map
        it (KHR_materials_variants; the others keep their own). None: the file's default
        materials. Primitives keep their arrays, so instancing is unchanged.

        Raises:
            SettingsError: the scene has no variant ``name`` (loc
                ``["settings", "material_variant"]``, naming the known ones).
        """
        if name is None:
            return self
        if name not in self.variants:
            from renderer.errors import SettingsError

            known = ", ".join(repr(v) for v in self.variants) or "none"
            raise SettingsError(
                ["settings", "material_variant"],
                f"the scene has no material variant {name!r} (KHR_materials_variants at "
                f"/extensions/KHR_materials_variants/variants; its variants: {known})",
            )
        variant = self.variants.index(name)  # the first of that name
        meshes = [
            Mesh(
                name=mesh.name,
                primitives=[
                    replace(prim, material=prim.variant_materials[variant])
                    if variant in prim.variant_materials
                    else prim
                    for prim in mesh.primitives
                ],
                weights=mesh.weights,
            )
            if any(variant in prim.variant_materials for prim in mesh.primitives)
            else mesh
            for mesh in self.meshes
        ]
        return replace(self, meshes=meshes)

    def select_scene(self, index: int | None) -> Scene:
        """This scene drawing glTF scene ``index``'s roots (None: keep the default roots).

        Raises:
            SettingsError: ``index`` names no scene (loc ``["settings", "scene"]``).
        """
        if index is None:
            return self
        if not 0 <= index < len(self.scenes):
            from renderer.errors import SettingsError

            raise SettingsError(["settings", "scene"], f"the file has no scene {index}")
        return replace(self, roots=list(self.scenes[index]))

    def walk(self) -> Iterator[tuple[int, np.ndarray]]:
        """Yields (node index, (4, 4) world matrix) depth-first; cycles are ignored."""
        stack: list[tuple[int, np.ndarray | None]] = [(r, None) for r in reversed(self.roots)]
        seen: set[int] = set()
        while stack:
            index, parent = stack.pop()
            if index in seen:
                continue
            seen.add(index)
            node = self.nodes[index]
            # a root's world is its matrix (I · M, without a product per object)
            world = np.asarray(node.matrix, np.float64) if parent is None else parent @ node.matrix
            yield index, world
            stack.extend((c, world) for c in reversed(node.children))

    def walk_order(self) -> tuple[np.ndarray, np.ndarray]:
        """The nodes :meth:`walk` visits, in its order: (K,) int64 node indices and (K,) int64
        position of each one's parent in that order (-1 for a root)."""
        nodes = self.nodes
        if not any(map(attrgetter("children"), nodes)):  # a flat scene: its roots, each once
            order = np.fromiter(dict.fromkeys(self.roots), np.int64)
            return order, np.full(order.shape[0], -1, np.int64)
        visited, parents = [], []
        stack: list[tuple[int, int]] = [(r, -1) for r in reversed(self.roots)]
        seen: set[int] = set()
        while stack:
            index, parent = stack.pop()
            if index in seen:
                continue
            seen.add(index)
            position = len(visited)
            visited.append(index)
            parents.append(parent)
            stack.extend((c, position) for c in reversed(nodes[index].children))
        return np.array(visited, np.int64), np.array(parents, np.int64)

    def world_matrices(self, order: np.ndarray, parent: np.ndarray) -> np.ndarray:
        """(K, 4, 4) float64 world matrices of the nodes of :meth:`walk_order`: a root's is
        its matrix, a child's its parent's times its own (the products of :meth:`walk`, one
        level of the hierarchy at a time)."""
        local = np.array([self.nodes[i].matrix for i in order.tolist()], np.float64).reshape(
            -1, 4, 4
        )
        world = local.copy()
        pending = parent >= 0
        done = ~pending
        while pending.any():
            ready = np.flatnonzero(pending & done[np.maximum(parent, 0)])
            world[ready] = world[parent[ready]] @ local[ready]
            done[ready] = True
            pending[ready] = False
        return world

    def _placed(self, attribute: str) -> list[tuple[int, np.ndarray]]:
        """(node index, world matrix) of the nodes whose ``attribute`` is set, in walk order."""
        marked = _set_at(list(map(attrgetter(attribute), self.nodes)))
        if not marked.size:
            return []
        order, parent = self.walk_order()
        position = np.full(len(self.nodes), -1, np.int64)
        position[order] = np.arange(order.shape[0])
        found = sorted(int(k) for k in position[marked] if k >= 0)
        worlds: dict[int, np.ndarray] = {}

        def world(k: int) -> np.ndarray:  # root to node, the products of walk()
            if k not in worlds:
                matrix = self.nodes[int(order[k])].matrix
                up = int(parent[k])
                worlds[k] = np.asarray(matrix, np.float64) if up < 0 else world(up) @ matrix
            return worlds[k]

        return [(int(order[k]), world(k)) for k in found]

    def instanced_draws(self) -> list[InstancedDraw]:
        """Every primitive of every drawn node, the instances of one primitive's arrays
        gathered into one draw (see :class:`InstancedDraw`)."""
        order, parent = self.walk_order()
        meshes = np.array(list(map(attrgetter("mesh"), self.nodes)), object)
        node_mesh = np.where(np.equal(meshes, None), -1, meshes).astype(np.int64)[order]
        drawn = np.flatnonzero(node_mesh >= 0)
        if drawn.size == 0:
            return []
        worlds = self.world_matrices(order[drawn], np.full(drawn.size, -1, np.int64))
        if (parent[drawn] >= 0).any():
            worlds = self.world_matrices(order, parent)[drawn]
        mesh_of = node_mesh[drawn]
        per_mesh = np.array([len(m.primitives) for m in self.meshes], np.int64)
        first = np.cumsum(per_mesh[mesh_of]) - per_mesh[mesh_of]  # first instance per node
        by_mesh = np.argsort(mesh_of, kind="stable")
        starts = np.flatnonzero(np.diff(mesh_of[by_mesh], prepend=-1))
        parts: dict[tuple, list[tuple]] = {}
        for sel in np.split(by_mesh, starts[1:]):
            mesh = self.meshes[int(mesh_of[sel[0]])]
            for p, prim in enumerate(mesh.primitives):
                material = -1 if prim.material is None else prim.material
                parts.setdefault(_array_key(prim), []).append((prim, sel, material, p))
        draws = []
        for group in parts.values():
            sel = np.concatenate([g[1] for g in group])
            materials = np.concatenate([np.full(g[1].size, g[2], np.int64) for g in group])
            instance = np.concatenate([first[g[1]] + g[3] for g in group])
            ranked = np.argsort(instance, kind="stable")
            sel, instance = sel[ranked], instance[ranked]
            draws.append(
                InstancedDraw(
                    primitive=group[0][0],
                    worlds=worlds[sel],
                    nodes=order[drawn[sel]],
                    materials=materials[ranked],
                    order=instance,
                )
            )
        return draws

    def draw_items(self) -> list[DrawItem]:
        """Every primitive instance in the world, in node order (the instances of
        :meth:`instanced_draws` one by one)."""
        items: list[tuple[int, DrawItem]] = []
        for draw in self.instanced_draws():
            for k in range(draw.count):
                m = int(draw.materials[k])
                material = self.materials[m] if m >= 0 else DEFAULT_MATERIAL
                node = int(draw.nodes[k])
                item = DrawItem(draw.primitive, material, draw.worlds[k], node + 1, node)
                items.append((int(draw.order[k]), item))
        return [item for _, item in sorted(items, key=lambda pair: pair[0])]

    def world_lights(self) -> list[WorldLight]:
        """The lights placed by their nodes, position and direction in world space."""
        out = []
        for index, world in self._placed("light"):
            position = world[:3, 3].copy()
            direction = world[:3, :3] @ np.array([0.0, 0.0, -1.0])
            norm = np.linalg.norm(direction)
            direction = direction / norm if norm > 0 else np.array([0.0, 0.0, -1.0])
            out.append(WorldLight(self.lights[self.nodes[index].light], position, direction))
        return out

    def world_cameras(self) -> list[tuple[Camera, np.ndarray]]:
        """(camera, (4, 4) camera-to-world matrix) for each camera node, in camera index order."""
        found: dict[int, tuple[Camera, np.ndarray]] = {}
        for index, world in self._placed("camera"):
            camera = self.nodes[index].camera
            if camera not in found:
                found[camera] = (self.cameras[camera], world)
        return [found[k] for k in sorted(found)]

    def camera_by_index(self, camera: int) -> tuple[Camera, np.ndarray] | None:
        """The camera definition ``camera`` with the world pose of the first node using it."""
        for index, world in self._placed("camera"):
            if self.nodes[index].camera == camera:
                return self.cameras[camera], world
        return None

    @property
    def triangle_count(self) -> int:
        return sum(d.primitive.triangle_count * d.count for d in self.instanced_draws())

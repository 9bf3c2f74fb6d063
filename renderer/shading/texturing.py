"""Texture mapping in the shading stage: every classic application of a texture.

Per material with maps, over its visible pixels (structure of arrays (C, N) in, the texture
library's (N, C) rows at its calls):

- modulation: base colour × texture × factor × vertex colour;
- illumination maps: ``metallic_roughness`` (B, G), ``kd``, ``ks``, ``shininess`` (R × n),
  ``emissive``, ``occlusion`` (R scales the ambient term by 1 + strength (occ − 1)),
  ``alpha`` (R) and the base texture's alpha;
- solid textures: the base colour from a procedural 3D texture of the object-space position;
- normal maps (tangent space, with scale) and bump maps (Blinn: a height map's screen-space
  gradient tilts the normal).

Environment reflections (K_S · I_S along R = 2 (N·V) N − V, blurrier for rougher surfaces)
come last, in :func:`add_environment`. :class:`MaterialMaps` is the frame's collaborator that
applies every mapped material's maps at its pixels of a chunk.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, fields

import numpy as np

from renderer.pipeline.geometry import WorldGeometry
from renderer.pipeline.interpolate import PixelInterpolator, take_visibility
from renderer.pipeline.rasterize import Visibility
from renderer.scene.model import Material, TextureRef
from renderer.settings import RenderSettings
from renderer.shading import phong
from renderer.shading.environment import EnvironmentMap, sample_environment
from renderer.shading.materials import MaterialTable, SurfaceTerms, material_terms
from renderer.shading.surface import bump_map_normal, height_gradient, perturb_normal_tangent_space
from renderer.textures import decode_texture, sample_ref, texcoord_of
from renderer.textures.procedural import solid_texture
from renderer.textures.sampling import apply_texture_transform


def needs_maps(material: Material) -> bool:
    """Whether the material has per-pixel work beyond its constant terms (glTF transmission
    weights K_D per pixel)."""
    return (
        bool(material.textures) or material.solid_texture is not None or gltf_transmissive(material)
    )


def gltf_transmissive(material: Material) -> bool:
    """A KHR_materials_transmission material that transmits."""
    return material.gltf_transmission is not None and material.gltf_transmission.factor > 0


def preload(material: Material, max_pixels: int) -> None:
    """Decodes (and caches) every texture of ``material`` now, so that a bad image fails the
    request before any pixel is drawn."""
    for ref in material.textures.values():
        decode_texture(ref.image, srgb=ref.srgb, max_pixels=max_pixels)


@dataclass
class PixelSurface:
    """What the maps need at N pixels of one material; SoA arrays (C, N).

    Attributes:
        uv: the two uv sets, each (2, N); duv_dx, duv_dy: their derivatives per pixel.
        object_position: (3, N) object-space position (solid textures).
        normal: (3, N) unit normal facing the viewer; front: (N,) facing flag.
        tangent: (4, N) interpolated tangent with handedness.
        dp_dx, dp_dy: (3, N) screen-space derivatives of the world position (bump maps).
    """

    uv: list[np.ndarray]
    duv_dx: list[np.ndarray] | None
    duv_dy: list[np.ndarray] | None
    object_position: np.ndarray
    normal: np.ndarray
    front: np.ndarray
    tangent: np.ndarray | None
    dp_dx: np.ndarray | None
    dp_dy: np.ndarray | None


def _sample(
    ref: TextureRef, s: PixelSurface, settings: RenderSettings, max_pixels: int
) -> np.ndarray:
    """(4, N) linear RGBA of one texture slot."""
    rows = [u.T for u in s.uv]
    dx = [d.T for d in s.duv_dx] if s.duv_dx is not None else None
    dy = [d.T for d in s.duv_dy] if s.duv_dy is not None else None
    return sample_ref(
        ref, rows, dx, dy, texture_filter=settings.texture_filter, max_pixels=max_pixels
    ).T


def apply_maps(
    material: Material,
    s: PixelSurface,
    base: np.ndarray,
    metallic: np.ndarray,
    roughness: np.ndarray,
    settings: RenderSettings,
    max_pixels: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, np.ndarray], np.ndarray]:
    """Evaluates a material's maps at N pixels.

    Args:
        material: the material.
        s: the pixels' surface attributes.
        base: (4, N) base colour so far (factor × vertex colour).
        metallic, roughness: (N,) factors.

    Returns:
        (base (4, N), metallic (N,), roughness (N,), term multipliers by name — ``kd``, ``ks``,
        ``ke`` (3, N), ``shininess``, ``ambient`` (N,) — and the perturbed normal (3, N)).
    """
    tex = material.textures
    scale: dict[str, np.ndarray] = {}
    if material.solid_texture is not None:
        st = material.solid_texture
        base = base.copy()
        base[:3] = solid_texture(st.type, s.object_position.T, st.scale, st.colors).T * base[:3]
    if "base_color" in tex:
        base = base * _sample(tex["base_color"], s, settings, max_pixels)
    if "alpha" in tex:
        base = base.copy()
        base[3] = base[3] * _sample(tex["alpha"], s, settings, max_pixels)[0]
    if "metallic_roughness" in tex:
        mr = _sample(tex["metallic_roughness"], s, settings, max_pixels)
        metallic, roughness = metallic * mr[2], roughness * mr[1]
    if "emissive" in tex:
        scale["ke"] = _sample(tex["emissive"], s, settings, max_pixels)[:3]
    if "kd" in tex:
        scale["kd"] = _sample(tex["kd"], s, settings, max_pixels)[:3]
    if "ks" in tex:
        scale["ks"] = _sample(tex["ks"], s, settings, max_pixels)[:3]
    if "shininess" in tex:
        scale["shininess"] = _sample(tex["shininess"], s, settings, max_pixels)[0]
    if "occlusion" in tex:
        occ = _sample(tex["occlusion"], s, settings, max_pixels)[0]
        scale["ambient"] = 1.0 + tex["occlusion"].scale * (occ - 1.0)
    if gltf_transmissive(material):  # K_D, K_A × (1 − τ): the rest is transmitted
        n = s.normal.shape[1]
        weight = 1.0 - transmission_fraction(material, s, settings, max_pixels)
        scale["kd"] = scale["kd"] * weight if "kd" in scale else np.broadcast_to(weight, (3, n))
        scale["ambient"] = scale["ambient"] * weight if "ambient" in scale else weight

    normal = s.normal
    if "normal" in tex and s.tangent is not None:
        ref = tex["normal"]
        texel = _sample(ref, s, settings, max_pixels)[:3]
        geometric = np.where(s.front, normal, -normal)  # the surface's own side
        mapped = perturb_normal_tangent_space(geometric.T, s.tangent.T, texel.T, ref.scale).T
        normal = np.where(s.front, mapped, -mapped)
    if "bump" in tex and s.dp_dx is not None and s.duv_dx is not None:
        ref = tex["bump"]
        height = decode_texture(ref.image, srgb=False, max_pixels=max_pixels)
        k = min(texcoord_of(ref), len(s.uv) - 1)
        uv, dx, dy = apply_texture_transform(s.uv[k].T, ref.transform, s.duv_dx[k].T, s.duv_dy[k].T)
        hx, hy = height_gradient(
            height, uv, dx, dy, wrap_s=ref.sampler.wrap_s, wrap_t=ref.sampler.wrap_t
        )
        normal = bump_map_normal(normal.T, s.dp_dx.T, s.dp_dy.T, hx, hy, ref.scale).T
    return base, metallic, roughness, scale, np.ascontiguousarray(normal, np.float32)


def transmission_fraction(
    material: Material, s: PixelSurface, settings: RenderSettings, max_pixels: int
) -> np.ndarray:
    """(N,) τ = transmissionFactor × the transmission texture's R (KHR_materials_transmission)."""
    factor = np.float32(material.gltf_transmission.factor)
    if "transmission" not in material.textures:
        return np.full(s.normal.shape[1], factor, np.float32)
    return factor * _sample(material.textures["transmission"], s, settings, max_pixels)[0]


def gltf_transmittance(
    material: Material,
    s: PixelSurface,
    base: np.ndarray,
    metallic: np.ndarray,
    settings: RenderSettings,
    max_pixels: int,
) -> np.ndarray:
    """(3, N) K_T = τ (1 − metallic) base.rgb × attenuation_color ^ (thickness / distance) of a
    glTF transmission material (:class:`renderer.scene.model.Transmission`) at N pixels, from
    their mapped base colour (4, N) and metallic (N,)."""
    t = material.gltf_transmission
    thickness = np.full(s.normal.shape[1], t.thickness, np.float32)
    if "thickness" in material.textures:
        thickness = thickness * _sample(material.textures["thickness"], s, settings, max_pixels)[1]
    tau = transmission_fraction(material, s, settings, max_pixels)
    kt = (tau * (1.0 - metallic)) * base[:3] * t.attenuation(thickness)
    return kt.astype(np.float32)


def add_environment(
    rgb: np.ndarray,
    ks: np.ndarray,
    shininess: np.ndarray,
    normals: np.ndarray,
    view_dirs: np.ndarray,
    env: EnvironmentMap,
    intensity: float,
) -> np.ndarray:
    """rgb + K_S · I_S(R), R = 2 (N·V) N − V, roughness from the Phong exponent; (3, N)."""
    n_dot_v = (normals * view_dirs).sum(axis=0)
    reflected = 2.0 * n_dot_v * normals - view_dirs
    radiance = sample_environment(
        env, reflected.T, phong.roughness_for_shininess(shininess), intensity
    ).T
    return rgb + ks * radiance


def materials_used(geometry: WorldGeometry) -> np.ndarray:
    """(M,) bool the material slots some triangle of the geometry uses."""
    used = np.zeros(len(geometry.materials), bool)
    used[geometry.face_material] = True
    return used


class MaterialMaps:
    """The texture maps of a frame's materials: which material slots have maps, and their
    evaluation at a chunk's pixels (a collaborator the shading modes are handed).

    Per material with maps, only the attributes its maps read are interpolated, only at its
    pixels, and its terms are recomputed from the mapped base colour, metallic and roughness.
    """

    def __init__(
        self,
        geometry: WorldGeometry,
        table: MaterialTable,
        positions: np.ndarray,
        settings: RenderSettings,
        max_texture_pixels: int,
        derivatives: bool,
        used: np.ndarray | None = None,
    ):
        """``used``: :func:`materials_used` of the geometry (computed here when None)."""
        used = materials_used(geometry) if used is None else used
        self.mapped = [
            (m, np.array([i]))
            for i, m in enumerate(geometry.materials)
            if used[i] and needs_maps(m)
        ]
        for m, _ in self.mapped:
            preload(m, max_texture_pixels)
        self.geometry = geometry
        self.table = table
        self.settings = settings
        self.max_texture_pixels = max_texture_pixels
        self.derivatives = derivatives and bool(self.mapped)
        """Whether the maps are sampled with screen-space derivatives (footprints, bumps)."""
        self.positions = positions
        if self.mapped:
            self.uvs = [np.ascontiguousarray(u.T, np.float32) for u in geometry.uvs]
            self.tangents = np.ascontiguousarray(geometry.tangents.T, np.float32)
            self.object_positions = np.ascontiguousarray(geometry.object_positions.T, np.float32)

    def __bool__(self) -> bool:
        return bool(self.mapped)

    def apply(
        self,
        vis: Visibility,
        lerp: PixelInterpolator,
        slot: np.ndarray,
        vertex_color: np.ndarray | None,
        plain_terms: Callable[[], SurfaceTerms],
        normals: np.ndarray,
    ) -> tuple[SurfaceTerms, np.ndarray, np.ndarray]:
        """The terms, normals and mask coverage of a chunk's K pixels with every mapped
        material's maps applied at its pixels (``plain_terms()`` gives the terms of the
        others; it is called only when the chunk has some)."""
        k = slot.shape[0]
        keep = np.ones(k, bool)
        materialized = False
        for material, slots in self.mapped:
            if slots.size == 1:
                mask = slot == slots[0]
            else:
                mask = np.isin(slot, slots)
            full = bool(mask.all())
            idx = slice(None) if full else np.flatnonzero(mask)
            if not full and idx.size == 0:
                continue
            sub_vis = vis if full else take_visibility(vis, idx)
            sl = lerp if full else PixelInterpolator(self.geometry.faces, sub_vis)
            it, _, maps = self._maps_at(material, sub_vis, sl, slot, idx, vertex_color, normals)
            base, metallic, roughness, scale, normal = maps
            sub = material_terms(self.table, it, base, metallic, roughness)
            for name in ("ke", "kd", "ks", "shininess"):
                if name in scale:
                    setattr(sub, name, (getattr(sub, name) * scale[name]).astype(np.float32))
            if "ambient" in scale:
                sub.ka = (sub.ka * scale["ambient"]).astype(np.float32)
            if material.alpha_mode == "mask":
                keep[idx] = base[3] >= material.alpha_cutoff
            if full:
                return sub, normal, keep
            if not materialized:
                terms = plain_terms()
                terms = SurfaceTerms(*(np.array(getattr(terms, f.name)) for f in fields(terms)))
                normals = normals.copy()
                materialized = True
            for f in fields(terms):
                getattr(terms, f.name)[..., idx] = getattr(sub, f.name)
            normals[:, idx] = normal
        return (terms if materialized else plain_terms()), normals, keep

    def transmittance(
        self,
        vis: Visibility,
        slot: np.ndarray,
        vertex_color: np.ndarray | None,
        normals: np.ndarray,
        n_dot_v: np.ndarray,
        kt: np.ndarray,
    ) -> np.ndarray:
        """(3, K) K_T at the K pixels of ``vis`` (material slots ``slot``, vertex colours
        (4, K) or None, unit normals (3, K) facing the viewer, N·V (K,)): ``kt`` (3, K), the
        slots' constants, with every glTF transmission material's per-pixel K_T in place.
        Where the slot is drawn with the PBR BRDF, what passes is also weighted by 1 − F(N·V)
        (Schlick, the dielectric's F0 and F90: glTF's fresnel_mix of the layers)."""
        out = kt
        for material, slots in self.mapped:
            if not gltf_transmissive(material):
                continue
            idx = np.flatnonzero(np.isin(slot, slots))
            if idx.size == 0:
                continue
            sub_vis = take_visibility(vis, idx)
            lerp = PixelInterpolator(self.geometry.faces, sub_vis)
            it, surface, maps = self._maps_at(
                material, sub_vis, lerp, slot, idx, vertex_color, normals
            )
            base, metallic, *_ = maps
            if out is kt:
                out = np.array(kt, np.float32)
            out[:, idx] = gltf_transmittance(
                material, surface, base, metallic, self.settings, self.max_texture_pixels
            )
            pbr = self.table.pbr[it]
            if pbr.any():
                t = self.table
                f0 = np.minimum(t.ior_f0[it] * t.specular_color[:, it], 1.0) * t.specular[it]
                f90 = t.specular[it]
                m = (1.0 - np.clip(n_dot_v[idx], 0.0, 1.0)) ** 5
                fresnel = f0 + (f90 - f0) * m
                out[:, idx] = np.where(pbr, out[:, idx] * (1.0 - fresnel), out[:, idx])
        return out

    def _maps_at(
        self,
        material: Material,
        vis: Visibility,
        lerp: PixelInterpolator,
        slot: np.ndarray,
        idx: np.ndarray | slice,
        vertex_color: np.ndarray | None,
        normals: np.ndarray,
    ) -> tuple[
        np.ndarray,
        PixelSurface,
        tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, np.ndarray], np.ndarray],
    ]:
        """``material``'s maps at the chunk's pixels ``idx`` (``vis`` and ``lerp`` already
        taken at them): their material slots (K',), their surface, and :func:`apply_maps`'s
        base colour (times the vertex colours (4, K) when given), metallic, roughness, scales
        and normals."""
        surface = self._pixel_surface(material, vis, lerp, normals[:, idx])
        it = slot[idx]
        base = self.table.base[:, it]
        if vertex_color is not None:
            base = base * vertex_color[:, idx]
        maps = apply_maps(
            material,
            surface,
            base,
            self.table.metallic[it],
            self.table.roughness[it],
            self.settings,
            self.max_texture_pixels,
        )
        return it, surface, maps

    def _pixel_surface(
        self, material: Material, vis: Visibility, lerp: PixelInterpolator, normals: np.ndarray
    ) -> PixelSurface:
        """The attributes ``material``'s maps need at the pixels of ``vis``."""
        refs = material.textures.values()
        sets = sorted({min(texcoord_of(r), len(self.uvs) - 1) for r in refs}) or [0]
        uv: list[np.ndarray] = [np.zeros((2, 0), np.float32)] * len(self.uvs)
        duv_dx = list(uv) if self.derivatives else None
        duv_dy = list(uv) if self.derivatives else None
        for k in sets:  # pixel first: the sampler reads (K, 2) rows
            uv[k] = lerp(self.uvs[k], pixel_major=True)
            if duv_dx is not None and duv_dy is not None:
                duv_dx[k], duv_dy[k] = lerp.derivatives(self.uvs[k], pixel_major=True)
        for k in range(len(uv)):  # unused sets alias a used one (sample_ref falls back to 0)
            if k not in sets:
                uv[k] = uv[sets[0]]
                if duv_dx is not None and duv_dy is not None:
                    duv_dx[k], duv_dy[k] = duv_dx[sets[0]], duv_dy[sets[0]]
        tangent = None
        if "normal" in material.textures or "clearcoat_normal" in material.textures:
            tangent = lerp(self.tangents)
            if not np.any(tangent[:3]):
                tangent = None
        dp_dx = dp_dy = None
        if "bump" in material.textures and self.derivatives:
            dp_dx, dp_dy = lerp.derivatives(self.positions)
        obj = (
            lerp(self.object_positions)
            if material.solid_texture is not None
            else np.zeros((3, vis.triangle.size), np.float32)
        )
        return PixelSurface(
            uv=uv,
            duv_dx=duv_dx,
            duv_dy=duv_dy,
            object_position=obj,
            normal=normals,
            front=vis.front,
            tangent=tangent,
            dp_dx=dp_dx,
            dp_dy=dp_dy,
        )

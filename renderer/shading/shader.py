"""Deferred shading of the visibility buffer: flat, Gouraud, Phong, wireframe, unlit, normals.

Each mode shades once per visible pixel (never per fragment) from the visibility buffer;
material terms are gathered per pixel from per-draw-item tables, so no loop runs over
materials. Per-pixel arrays are structure-of-arrays, (C, K), like ``renderer.shading.lighting``.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, fields

import numpy as np

from renderer.pipeline.camera import ViewCamera
from renderer.pipeline.geometry import WorldGeometry
from renderer.pipeline.interpolate import PixelInterpolator, normalize_soa
from renderer.pipeline.rasterize import Visibility
from renderer.scene.model import Material, WorldLight
from renderer.settings import RenderSettings
from renderer.shading import phong
from renderer.shading.environment import EnvironmentMap
from renderer.shading.lighting import LightSums, light_sums
from renderer.shading.shadows import build_shadow_maps, shadow_factor
from renderer.shading.texturing import (
    PixelSurface,
    add_environment,
    apply_maps,
    needs_maps,
    preload,
)
from renderer.textures import texcoord_of


@dataclass
class ShadedPixels:
    """Shading results for the K covered pixels of a visibility buffer.

    Attributes:
        rgba: (4, K) float32 linear colour, premultiplied by alpha.
        normals: (3, K) float32 world unit normals of the visible surface (facing the viewer).
        keep: (K,) bool: the pixel is drawn (False for wireframe interiors).
    """

    rgba: np.ndarray
    normals: np.ndarray
    keep: np.ndarray


@dataclass
class MaterialTable:
    """Constant material terms per draw item (I items), colours as (3, I); NaN in an override
    means "not overridden"."""

    base: np.ndarray  # (4, I) base colour factor
    metallic: np.ndarray  # (I,)
    roughness: np.ndarray  # (I,)
    emissive: np.ndarray  # (3, I)
    ka: np.ndarray  # (3, I) override or NaN
    kd: np.ndarray
    ks: np.ndarray
    ke: np.ndarray
    shininess: np.ndarray  # (I,) override or NaN
    unlit: np.ndarray  # (I,) bool
    double_sided: np.ndarray  # (I,) bool
    blend: np.ndarray  # (I,) bool: alpha_mode "blend" (others are opaque once drawn)
    mask_cutoff: np.ndarray  # (I,) alpha cutoff of "mask" materials, NaN for the others

    @functools.cached_property
    def item_terms(self) -> SurfaceTerms:
        """The Phong terms of each item without vertex colours or maps, (C, I): computed once
        per frame, gathered per pixel."""
        return _terms(self, np.arange(self.base.shape[1]), self.base, self.metallic, self.roughness)

    @classmethod
    def from_geometry(cls, geometry: WorldGeometry) -> MaterialTable:
        mats = [item.material for item in geometry.items]
        n = len(mats)

        def override(key: str, size: int) -> np.ndarray:
            out = np.full((size, n), np.nan, np.float32)
            for i, m in enumerate(mats):
                if key in m.phong:
                    out[:, i] = np.broadcast_to(np.asarray(m.phong[key], np.float32), (size,))
            return out

        return cls(
            base=np.array([np.asarray(m.base_color, np.float32) for m in mats], np.float32)
            .reshape(n, 4)
            .T.copy(),
            metallic=np.array([m.metallic for m in mats], np.float32),
            roughness=np.array([m.roughness for m in mats], np.float32),
            emissive=np.array([np.asarray(m.emissive, np.float32) for m in mats], np.float32)
            .reshape(n, 3)
            .T.copy(),
            ka=override("ka", 3),
            kd=override("kd", 3),
            ks=override("ks", 3),
            ke=override("ke", 3),
            shininess=override("shininess", 1)[0],
            unlit=np.array([m.unlit for m in mats], bool),
            double_sided=np.array([m.double_sided for m in mats], bool),
            blend=np.array([m.alpha_mode == "blend" for m in mats], bool),
            mask_cutoff=np.array(
                [m.alpha_cutoff if m.alpha_mode == "mask" else np.nan for m in mats], np.float32
            ),
        )


@dataclass
class SurfaceTerms:
    """Phong terms at N points: colours (3, N), ``alpha`` and ``shininess`` (N,)."""

    base: np.ndarray
    alpha: np.ndarray
    ka: np.ndarray
    kd: np.ndarray
    ks: np.ndarray
    ke: np.ndarray
    shininess: np.ndarray
    unlit: np.ndarray

    def take(self, index: np.ndarray) -> SurfaceTerms:
        """The terms at points ``index`` (N',); a broadcast view when all are the same."""
        if index.size and index.min() == index.max():
            i = int(index[0])
            return SurfaceTerms(
                *(
                    np.broadcast_to(
                        getattr(self, f.name)[..., i : i + 1],
                        getattr(self, f.name).shape[:-1] + index.shape,
                    )
                    for f in fields(self)
                )
            )
        return SurfaceTerms(*(getattr(self, f.name)[..., index] for f in fields(self)))


def surface_terms(
    table: MaterialTable, item: np.ndarray, vertex_color: np.ndarray | None
) -> SurfaceTerms:
    """API.md's material mapping evaluated per point (texture maps come on top, in
    ``Shader._apply_maps``).

    Args:
        table: per-item constants.
        item: (N,) draw item of each point.
        vertex_color: (4, N) interpolated vertex colour, or None (white).
    """
    if vertex_color is None:
        return table.item_terms.take(item)  # constant per item: gathered
    base = table.base[:, item] * vertex_color
    return _terms(table, item, base, table.metallic[item], table.roughness[item])


def _terms(
    table: MaterialTable,
    item: np.ndarray,
    base: np.ndarray,
    metallic: np.ndarray,
    roughness: np.ndarray,
) -> SurfaceTerms:
    n = item.shape[0]
    uniform = n > 0 and item.min() == item.max()

    def pick(ovr: np.ndarray, default) -> np.ndarray:  # noqa: ANN001 - array or a thunk
        if uniform:
            o = ovr[..., int(item[0])]
            if not np.isnan(o).any():
                return np.broadcast_to(np.asarray(o, np.float32)[..., None], o.shape + (n,))
            value = default() if callable(default) else default
            return np.asarray(value, np.float32)
        value = default() if callable(default) else default
        o = ovr[..., item]
        return np.where(np.isnan(o), value, o).astype(np.float32)

    rgb = base[:3]
    kd = phong.diffuse(rgb, metallic)
    kd_final = pick(table.kd, kd)
    ka = (
        pick(table.ka, kd_final if not np.isnan(table.kd[:, item[:1]]).any() else kd)
        if uniform
        else pick(table.ka, np.where(np.isnan(table.kd[:, item]), kd, kd_final))
    )
    alpha = np.where(table.blend[item], base[3], 1.0)
    return SurfaceTerms(
        base=rgb.astype(np.float32, copy=False),
        alpha=alpha.astype(np.float32),
        ka=ka,
        kd=kd_final,
        ks=pick(table.ks, lambda: phong.specular(rgb, metallic)),
        ke=pick(table.ke, lambda: table.emissive[:, item]),
        shininess=pick(table.shininess, lambda: phong.shininess(roughness)),
        unlit=table.unlit[item],
    )


def combine(terms: SurfaceTerms, sums: LightSums, ambient: np.ndarray) -> np.ndarray:
    """I = K_E + K_A I_AL + K_D ΣD + K_S ΣS, (3, N) float32; unlit points take the base colour."""
    lit = terms.ke + terms.ka * ambient[:, None] + terms.kd * sums.diffuse
    lit += terms.ks * sums.specular
    if terms.unlit.any():
        lit = np.where(terms.unlit, terms.base, lit)
    return lit.astype(np.float32, copy=False)


class Shader:
    """Shades visibility buffers of one frame; per-frame work (Gouraud's per-vertex lighting)
    is done once here."""

    PIXEL_CHUNK = 1 << 16
    """Pixels shaded at once: keeps the temporaries in cache."""

    def __init__(
        self,
        geometry: WorldGeometry,
        lights: list[WorldLight],
        camera: ViewCamera,
        settings: RenderSettings,
        max_texture_pixels: int = 4096 * 4096,
        environment: EnvironmentMap | None = None,
    ):
        self.geometry = geometry
        self.lights = lights
        self.camera = camera
        self.settings = settings
        self.table = MaterialTable.from_geometry(geometry)
        self.ambient = np.asarray(settings.ambient, np.float32)
        self.positions = np.ascontiguousarray(geometry.positions.T, np.float32)  # (3, V)
        self.normals = np.ascontiguousarray(geometry.normals.T, np.float32)
        self.has_colors = bool(np.any(geometry.colors != 1.0))
        self.colors = np.ascontiguousarray(geometry.colors.T, np.float32)
        self.has_mask = bool(np.isfinite(self.table.mask_cutoff).any())
        self.max_texture_pixels = max_texture_pixels
        self.environment = environment
        # Materials with maps, each with the draw items that use it.
        groups: dict[int, tuple[Material, list[int]]] = {}
        for i, it in enumerate(geometry.items):
            if needs_maps(it.material):
                groups.setdefault(id(it.material), (it.material, []))[1].append(i)
        self.mapped = [(m, np.asarray(items)) for m, items in groups.values()]
        for m, _ in self.mapped:
            preload(m, max_texture_pixels)
        self.needs_derivatives = bool(self.mapped) and settings.shading not in (
            "normals",
            "wireframe",
        )
        if self.mapped:
            self.uvs = [np.ascontiguousarray(u.T, np.float32) for u in geometry.uvs]
            self.tangents = np.ascontiguousarray(geometry.tangents.T, np.float32)
            self.object_positions = np.ascontiguousarray(geometry.object_positions.T, np.float32)
        self.shadow_maps = (
            build_shadow_maps(geometry, lights)
            if settings.shadows and lights and settings.shading in ("phong", "gouraud", "flat")
            else None
        )
        self._vertex_sums: LightSums | None = None
        if settings.shading == "gouraud":
            self._vertex_sums = self._gouraud_vertex_sums()

    def _view_dirs(self, points: np.ndarray) -> np.ndarray:
        """(3, N) unit vectors towards the eye (the reverse view direction if orthographic)."""
        if self.camera.kind == "orthographic":
            back = -self.camera.forward.astype(np.float32)
            return np.broadcast_to(back[:, None], points.shape)
        eye = self.camera.eye.astype(np.float32)[:, None]
        return normalize_soa(eye - points)

    def _gouraud_vertex_sums(self) -> LightSums:
        g = self.geometry
        vertex_item = np.zeros(g.positions.shape[0], np.int32)
        vertex_item[g.faces.ravel()] = np.repeat(g.face_item, 3)
        terms = surface_terms(self.table, vertex_item, self.colors if self.has_colors else None)
        return light_sums(
            self.positions,
            self.normals,
            self._view_dirs(self.positions),
            self.lights,
            terms.shininess,
            self.settings.reflectance,
            self._shadows(self.positions, self.normals),
        )

    def _shadows(self, points: np.ndarray, normals: np.ndarray) -> list[np.ndarray] | None:
        """S_i per light at (3, N) points, or None without shadows."""
        if self.shadow_maps is None:
            return None
        return [shadow_factor(maps, points, normals) for maps in self.shadow_maps]

    def shade(self, vis: Visibility) -> ShadedPixels:
        """Colours and normals of the K covered pixels of ``vis``."""
        k = vis.triangle.shape[0]
        rgba = np.empty((4, k), np.float32)
        normals = np.empty((3, k), np.float32)
        keep = np.ones(k, bool)
        for start in range(0, k, self.PIXEL_CHUNK):
            part = slice(start, min(k, start + self.PIXEL_CHUNK))
            rgba[:, part], normals[:, part], keep[part] = self._shade_part(vis, part)
        return ShadedPixels(rgba, normals, keep)

    def _shade_part(
        self, vis: Visibility, part: slice
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        g = self.geometry
        mode = self.settings.shading
        sub = _take_visibility(vis, part)
        lerp = PixelInterpolator(g.faces, sub)
        item = g.face_item[sub.triangle]
        k = sub.triangle.shape[0]
        vertex_color = lerp(self.colors) if self.has_colors else None
        normals = normalize_soa(lerp(self.normals))
        normals = np.where(sub.front, normals, -normals)
        terms = surface_terms(self.table, item, vertex_color)
        keep = np.ones(k, bool)
        if self.has_mask and mode != "wireframe":
            # Masked materials without maps: coverage = base alpha × vertex alpha.
            cutoff = self.table.mask_cutoff[item]
            alpha = self.table.base[3, item]
            if vertex_color is not None:
                alpha = alpha * vertex_color[3]
            keep = ~(alpha < cutoff)
        if self.mapped and mode not in ("normals", "wireframe"):
            terms, normals, mapped_keep = self._apply_maps(
                sub, lerp, item, vertex_color, terms, normals
            )
            keep &= mapped_keep

        if mode == "normals":
            rgb = normals * 0.5 + 0.5
            alpha = np.ones(k, np.float32)
        elif mode in ("unlit", "wireframe"):  # wireframe colours are drawn by render()
            rgb, alpha = terms.base, terms.alpha
        elif mode == "flat":
            rgb, normals = self._shade_flat(sub)
            alpha = terms.alpha
        elif mode == "gouraud":
            assert self._vertex_sums is not None
            sums = LightSums(lerp(self._vertex_sums.diffuse), lerp(self._vertex_sums.specular))
            rgb, alpha = combine(terms, sums, self.ambient), terms.alpha
        else:
            points = lerp(self.positions)
            view_dirs = self._view_dirs(points)
            sums = light_sums(
                points,
                normals,
                view_dirs,
                self.lights,
                terms.shininess,
                self.settings.reflectance,
                self._shadows(points, normals),
            )
            rgb, alpha = combine(terms, sums, self.ambient), terms.alpha
            if self.environment is not None:
                lit = ~terms.unlit
                rgb = np.where(
                    lit,
                    add_environment(
                        rgb,
                        terms.ks,
                        terms.shininess,
                        normals,
                        view_dirs,
                        self.environment,
                        self.settings.environment.intensity,
                    ),
                    rgb,
                )
        rgba = np.empty((4, k), np.float32)
        rgba[:3] = rgb * alpha
        rgba[3] = alpha
        return rgba, normals, keep

    def _apply_maps(
        self,
        vis: Visibility,
        lerp: PixelInterpolator,
        item: np.ndarray,
        vertex_color: np.ndarray | None,
        terms: SurfaceTerms,
        normals: np.ndarray,
    ) -> tuple[SurfaceTerms, np.ndarray, np.ndarray]:
        """Texture maps of every mapped material, at its pixels of this chunk. Only the
        attributes a material's maps read are interpolated, only at its pixels."""
        k = item.shape[0]
        keep = np.ones(k, bool)
        materialized = False
        for material, items in self.mapped:
            if items.size == 1:
                mask = item == items[0]
            else:
                mask = np.isin(item, items)
            full = bool(mask.all())
            idx = slice(None) if full else np.flatnonzero(mask)
            if not full and idx.size == 0:
                continue
            sub_vis = vis if full else _take_visibility(vis, idx)
            sl = lerp if full else PixelInterpolator(self.geometry.faces, sub_vis)
            surface = self._pixel_surface(material, sub_vis, sl, normals[:, idx])
            it = item[idx]
            base = self.table.base[:, it]
            if vertex_color is not None:
                base = base * vertex_color[:, idx]
            base, metallic, roughness, scale, normal = apply_maps(
                material,
                surface,
                base,
                self.table.metallic[it],
                self.table.roughness[it],
                self.settings,
                self.max_texture_pixels,
            )
            sub = _terms(self.table, it, base, metallic, roughness)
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
                terms = SurfaceTerms(*(np.array(getattr(terms, f.name)) for f in fields(terms)))
                normals = normals.copy()
                materialized = True
            for f in fields(terms):
                getattr(terms, f.name)[..., idx] = getattr(sub, f.name)
            normals[:, idx] = normal
        return terms, normals, keep

    def _pixel_surface(
        self, material: Material, vis: Visibility, lerp: PixelInterpolator, normals: np.ndarray
    ) -> PixelSurface:
        """The attributes ``material``'s maps need at the pixels of ``vis``."""
        refs = material.textures.values()
        sets = sorted({min(texcoord_of(r), len(self.uvs) - 1) for r in refs}) or [0]
        uv: list[np.ndarray] = [np.zeros((2, 0), np.float32)] * len(self.uvs)
        duv_dx = list(uv) if self.needs_derivatives else None
        duv_dy = list(uv) if self.needs_derivatives else None
        for k in sets:
            uv[k] = lerp(self.uvs[k])
            if duv_dx is not None and duv_dy is not None:
                duv_dx[k], duv_dy[k] = lerp.derivatives(self.uvs[k])
        for k in range(len(uv)):  # unused sets alias a used one (sample_ref falls back to 0)
            if k not in sets:
                uv[k] = uv[sets[0]]
                if duv_dx is not None and duv_dy is not None:
                    duv_dx[k], duv_dy[k] = duv_dx[sets[0]], duv_dy[sets[0]]
        tangent = None
        if "normal" in material.textures:
            tangent = lerp(self.tangents)
            if not np.any(tangent[:3]):
                tangent = None
        dp_dx = dp_dy = None
        if "bump" in material.textures and self.needs_derivatives:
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

    def _shade_flat(self, vis: Visibility) -> tuple[np.ndarray, np.ndarray]:
        """One lighting computation per visible triangle, at its centroid with its face normal."""
        g = self.geometry
        tris, first, inverse = np.unique(vis.triangle, return_index=True, return_inverse=True)
        corners = g.positions[g.faces[tris]]  # (U, 3, 3)
        centroid = np.ascontiguousarray(corners.mean(axis=1).T, np.float32)
        face_n = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
        face_n = normalize_soa(np.ascontiguousarray(face_n.T, np.float32))
        face_n = np.where(vis.front[first], face_n, -face_n)
        item = g.face_item[tris]
        # Material terms at the centroid: vertex colours averaged over the triangle.
        centroid_color = self.colors[:, g.faces[tris]].mean(axis=2) if self.has_colors else None
        tri_terms = surface_terms(self.table, item, centroid_color)
        sums = light_sums(
            centroid,
            face_n,
            self._view_dirs(centroid),
            self.lights,
            tri_terms.shininess,
            self.settings.reflectance,
            self._shadows(centroid, face_n),
        )
        per_tri = combine(tri_terms, sums, self.ambient)
        return per_tri[:, inverse], face_n[:, inverse]


def _take_visibility(vis: Visibility, idx: np.ndarray | slice) -> Visibility:
    """The visibility buffer restricted to pixels ``idx`` (indices or a slice)."""

    def cut(a: np.ndarray | None) -> np.ndarray | None:
        return None if a is None else a[idx]

    return Visibility(
        y0=vis.y0,
        width=vis.width,
        height=vis.height,
        pixel=vis.pixel[idx],
        raster=vis.raster[idx],
        triangle=vis.triangle[idx],
        bary=vis.bary[idx],
        depth=vis.depth[idx],
        front=vis.front[idx],
        dbary_dx=cut(vis.dbary_dx),
        dbary_dy=cut(vis.dbary_dy),
        key=cut(vis.key),
    )

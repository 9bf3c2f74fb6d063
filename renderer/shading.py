"""Deferred shading of the visibility buffer: flat, Gouraud, Phong, wireframe, unlit, normals.

Each mode shades once per visible pixel (never per fragment) from the visibility buffer;
material terms are gathered per pixel from per-draw-item tables, so no loop runs over
materials either, except for the textured ones (``renderer.texturing``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from renderer.camera import ViewCamera
from renderer.geometry import WorldGeometry
from renderer.interpolate import interpolate, normalize
from renderer.lighting import LightSums, light_sums
from renderer.rasterize import Visibility
from renderer.scene import WorldLight
from renderer.settings import RenderSettings


@dataclass
class ShadedPixels:
    """Shading results for the K covered pixels of a visibility buffer.

    Attributes:
        rgba: (K, 4) float32 linear colour, premultiplied by alpha.
        normals: (K, 3) float32 world unit normals of the visible surface (facing the viewer).
        keep: (K,) bool: the pixel is drawn (False for wireframe interiors).
    """

    rgba: np.ndarray
    normals: np.ndarray
    keep: np.ndarray


@dataclass
class MaterialTable:
    """Constant material terms per draw item (I items); NaN in an override = not overridden."""

    base: np.ndarray  # (I, 4) base colour factor
    metallic: np.ndarray  # (I,)
    roughness: np.ndarray  # (I,)
    emissive: np.ndarray  # (I, 3)
    ka: np.ndarray  # (I, 3) override or NaN
    kd: np.ndarray
    ks: np.ndarray
    ke: np.ndarray
    shininess: np.ndarray  # (I,) override or NaN
    unlit: np.ndarray  # (I,) bool
    double_sided: np.ndarray  # (I,) bool
    blend: np.ndarray  # (I,) bool: alpha_mode "blend" (others are opaque once drawn)

    @classmethod
    def from_geometry(cls, geometry: WorldGeometry) -> MaterialTable:
        mats = [item.material for item in geometry.items]
        n = len(mats)

        def override(key: str, size: int) -> np.ndarray:
            out = np.full((n, size), np.nan, np.float32)
            for i, m in enumerate(mats):
                if key in m.phong:
                    out[i] = np.broadcast_to(np.asarray(m.phong[key], np.float32), (size,))
            return out

        return cls(
            base=np.array([np.asarray(m.base_color, np.float32) for m in mats],
                          np.float32).reshape(n, 4),
            metallic=np.array([m.metallic for m in mats], np.float32),
            roughness=np.array([m.roughness for m in mats], np.float32),
            emissive=np.array([np.asarray(m.emissive, np.float32) for m in mats],
                              np.float32).reshape(n, 3),
            ka=override("ka", 3), kd=override("kd", 3), ks=override("ks", 3),
            ke=override("ke", 3), shininess=override("shininess", 1)[:, 0],
            unlit=np.array([m.unlit for m in mats], bool),
            double_sided=np.array([m.double_sided for m in mats], bool),
            blend=np.array([m.alpha_mode == "blend" for m in mats], bool),
        )


@dataclass
class SurfaceTerms:
    """Phong terms at N points. Shapes (N, 3) except ``alpha`` and ``shininess`` (N,)."""

    base: np.ndarray
    alpha: np.ndarray
    ka: np.ndarray
    kd: np.ndarray
    ks: np.ndarray
    ke: np.ndarray
    shininess: np.ndarray
    unlit: np.ndarray


def surface_terms(table: MaterialTable, item: np.ndarray, vertex_color: np.ndarray,
                  base_scale: np.ndarray | None = None,
                  metal_rough_scale: np.ndarray | None = None) -> SurfaceTerms:
    """API.md's material mapping evaluated per point.

    Args:
        table: per-item constants.
        item: (N,) draw item of each point.
        vertex_color: (N, 4) interpolated vertex colour.
        base_scale: (N, 4) texture factor for the base colour, or None.
        metal_rough_scale: (N, 2) texture factors (metallic, roughness), or None.
    """
    base = table.base[item] * vertex_color
    if base_scale is not None:
        base = base * base_scale
    metallic = table.metallic[item]
    roughness = table.roughness[item]
    if metal_rough_scale is not None:
        metallic = metallic * metal_rough_scale[:, 0]
        roughness = roughness * metal_rough_scale[:, 1]
    rgb = base[:, :3]
    kd = rgb * (1.0 - metallic)[:, None]
    ks = 0.04 * (1.0 - metallic)[:, None] + rgb * metallic[:, None]
    r = np.maximum(roughness, 0.05)
    shininess = 2.0 / r**4 - 2.0

    def pick(ovr: np.ndarray, default: np.ndarray) -> np.ndarray:
        o = ovr[item]
        return np.where(np.isnan(o), default, o).astype(np.float32)

    kd_final = pick(table.kd, kd)
    ka_default = np.where(np.isnan(table.kd[item]), kd, kd_final)
    alpha = np.where(table.blend[item], base[:, 3], 1.0)
    return SurfaceTerms(
        base=rgb.astype(np.float32), alpha=alpha.astype(np.float32),
        ka=pick(table.ka, ka_default), kd=kd_final, ks=pick(table.ks, ks),
        ke=pick(table.ke, table.emissive[item]),
        shininess=pick(table.shininess, shininess.astype(np.float32)),
        unlit=table.unlit[item],
    )


def combine(terms: SurfaceTerms, sums: LightSums, ambient: np.ndarray) -> np.ndarray:
    """I = K_E + K_A I_AL + K_D ΣD + K_S ΣS, (N, 3) float32; unlit points take the base colour."""
    lit = terms.ke + terms.ka * ambient + terms.kd * sums.diffuse + terms.ks * sums.specular
    return np.where(terms.unlit[:, None], terms.base, lit).astype(np.float32)


class Shader:
    """Shades visibility buffers of one frame; per-frame work (Gouraud's per-vertex lighting)
    is done once here."""

    def __init__(self, geometry: WorldGeometry, lights: list[WorldLight], camera: ViewCamera,
                 settings: RenderSettings):
        self.geometry = geometry
        self.lights = lights
        self.camera = camera
        self.settings = settings
        self.table = MaterialTable.from_geometry(geometry)
        self.ambient = np.asarray(settings.ambient, np.float32)
        self._vertex_sums: LightSums | None = None
        if settings.shading == "gouraud":
            self._vertex_sums = self._gouraud_vertex_sums()

    def _view_dirs(self, points: np.ndarray) -> np.ndarray:
        if self.camera.kind == "orthographic":
            return np.broadcast_to(-self.camera.forward.astype(np.float32), points.shape)
        return normalize((self.camera.eye[None, :] - points).astype(np.float32))

    def _gouraud_vertex_sums(self) -> LightSums:
        g = self.geometry
        vertex_item = np.zeros(g.positions.shape[0], np.int32)
        vertex_item[g.faces.ravel()] = np.repeat(g.face_item, 3)
        terms = surface_terms(self.table, vertex_item, g.colors)
        points = g.positions.astype(np.float32)
        return light_sums(points, g.normals, self._view_dirs(points), self.lights,
                          terms.shininess, self.settings.reflectance)

    def shade(self, vis: Visibility) -> ShadedPixels:
        """Colours and normals of the K covered pixels of ``vis``."""
        g = self.geometry
        mode = self.settings.shading
        faces = g.faces
        item = g.face_item[vis.triangle]
        k = vis.triangle.shape[0]
        vertex_color = interpolate(g.colors, faces, vis)
        normals = normalize(interpolate(g.normals, faces, vis))
        flip = ~vis.front
        normals = np.where(flip[:, None], -normals, normals)
        terms = surface_terms(self.table, item, vertex_color)
        keep = np.ones(k, bool)

        if mode == "normals":
            rgb = normals * 0.5 + 0.5
            alpha = np.ones(k, np.float32)
        elif mode in ("unlit", "wireframe"):
            rgb, alpha = terms.base, terms.alpha
            if mode == "wireframe":
                keep = vis.edge_distance < 0.5
                alpha = np.ones(k, np.float32)
        elif mode == "flat":
            rgb, face_n = self._shade_flat(vis, terms)
            normals = face_n
            alpha = terms.alpha
        elif mode == "gouraud":
            assert self._vertex_sums is not None
            sums = LightSums(interpolate(self._vertex_sums.diffuse, faces, vis),
                             interpolate(self._vertex_sums.specular, faces, vis))
            rgb, alpha = combine(terms, sums, self.ambient), terms.alpha
        else:
            points = interpolate(g.positions, faces, vis)
            sums = light_sums(points, normals, self._view_dirs(points), self.lights,
                              terms.shininess, self.settings.reflectance)
            rgb, alpha = combine(terms, sums, self.ambient), terms.alpha
        rgba = np.concatenate([rgb * alpha[:, None], alpha[:, None]], axis=1)
        return ShadedPixels(rgba.astype(np.float32), normals.astype(np.float32), keep)

    def _shade_flat(self, vis: Visibility, terms: SurfaceTerms
                    ) -> tuple[np.ndarray, np.ndarray]:
        """One lighting computation per visible triangle, at its centroid with its face normal."""
        g = self.geometry
        tris, inverse = np.unique(vis.triangle, return_inverse=True)
        corners = g.positions[g.faces[tris]]  # (U, 3, 3)
        centroid = corners.mean(axis=1).astype(np.float32)
        face_n = normalize(np.cross(corners[:, 1] - corners[:, 0],
                                    corners[:, 2] - corners[:, 0]).astype(np.float32))
        first = np.zeros(tris.size, np.int64)
        first[inverse] = np.arange(inverse.size)
        flip = ~vis.front[first]
        face_n = np.where(flip[:, None], -face_n, face_n)
        item = g.face_item[tris]
        # Material terms at the centroid: vertex colours averaged over the triangle.
        centroid_color = g.colors[g.faces[tris]].mean(axis=1)
        tri_terms = surface_terms(self.table, item, centroid_color)
        sums = light_sums(centroid, face_n, self._view_dirs(centroid), self.lights,
                          tri_terms.shininess, self.settings.reflectance)
        per_tri = combine(tri_terms, sums, self.ambient)
        return per_tri[inverse], face_n[inverse]

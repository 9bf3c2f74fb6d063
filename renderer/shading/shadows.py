"""Shadow maps (Williams 1978): S_i in the reflectance formula, for every light.

Each light renders the scene's depth from its point of view with the same rasterizer:
directional lights an orthographic map fitted to the scene's bounding sphere, spot lights a
perspective map over their outer cone, point lights six 90° cube faces. A point is lit by a
light when its depth from the light is no farther than the map's (after offsetting the point
along its normal by a texel-sized amount, which removes shadow acne); 2 × 2 percentage-closer
filtering softens the map's texels into a fractional S_i.

What casts follows the camera pass (:class:`ShadowCasters`): with ``cull_backfaces`` a
one-sided surface casts only when its front faces the light (light passes through its back, as
the camera sees through it); an alpha-masked surface casts only where its alpha (base factor ×
vertex alpha × base-colour and alpha textures) reaches its cutoff, a blended one where its alpha
reaches 0.5 (a threshold: shadow maps hold one depth per texel); texels a fragment does not cast
at peel to the layer behind, as the camera's bands do.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from renderer.pipeline.camera import look_at, orthographic_matrix, perspective_matrix
from renderer.pipeline.clip import clip_triangles, guard_band
from renderer.pipeline.geometry import WorldGeometry, to_clip
from renderer.pipeline.interpolate import PixelInterpolator
from renderer.pipeline.rasterize import (
    EMPTY,
    MAX_PEEL_LAYERS,
    Visibility,
    rasterize,
    setup_triangles,
)
from renderer.scene.model import WorldLight
from renderer.settings import RenderSettings
from renderer.shading.materials import MaterialTable
from renderer.textures import sample_ref

SHADOW_MAP_SIZE = 1024
"""Texels along a shadow map's side by default (``RenderSettings.shadow_map_size``)."""
NORMAL_OFFSET_TEXELS = 1.5
"""The default shadow bias (``RenderSettings.shadow_bias``): points move this many texels along
their normal before the map is read."""
BLEND_CAST_ALPHA = 0.5
"""A blended (alphaMode "blend") fragment casts a shadow where its alpha reaches this."""
ALPHA_TEXTURES = ("base_color", "alpha")
"""The texture slots whose alpha (base colour's A, the alpha map's R) a caster's alpha takes."""


@dataclass
class DepthMap:
    """One shadow map.

    Attributes:
        view, projection: (4, 4) world → light camera → clip matrices.
        perspective: whether w carries the depth.
        depth: (H, W) (S × S for lights) float32 view depth from the light, +inf where nothing is.
        texel: world size of one texel at unit distance (perspective) or anywhere (ortho).
    """

    view: np.ndarray
    projection: np.ndarray
    perspective: bool
    depth: np.ndarray
    texel: float
    bias: float = NORMAL_OFFSET_TEXELS
    """Texels a point moves along its normal before the lookup (against shadow acne)."""

    @property
    def normal_offset(self) -> float:
        """World distance a point moves along its normal, per unit distance (perspective) or
        anywhere (orthographic): bias × texel."""
        return self.bias * self.texel


@dataclass
class ShadowCasters:
    """Which fragments of the scene cast into a shadow map.

    Attributes:
        geometry: the frame's world geometry; table: its material table.
        cull: (T,) bool per source triangle: dropped where it faces away from the light
            (``cull_backfaces``, one-sided materials), or None.
        exclude: (T,) bool per source triangle that never casts (lines and points, quads
            facing the camera), or None.
        cast_alpha: (M,) float32 per material slot: the alpha a fragment needs to cast (a mask's
            cutoff, BLEND_CAST_ALPHA for blend), NaN for opaque materials.
        max_texture_pixels: ``Limits.max_texture_pixels`` (the textures are the shader's).
    """

    geometry: WorldGeometry
    table: MaterialTable
    cull: np.ndarray | None
    cast_alpha: np.ndarray
    max_texture_pixels: int
    exclude: np.ndarray | None = None

    @classmethod
    def for_frame(
        cls,
        geometry: WorldGeometry,
        table: MaterialTable,
        settings: RenderSettings,
        max_texture_pixels: int,
    ) -> ShadowCasters:
        cull = None
        if settings.cull_backfaces:
            cull = ~table.double_sided[geometry.face_material]
        cast_alpha = np.where(table.blend, np.float32(BLEND_CAST_ALPHA), table.mask_cutoff)
        return cls(
            geometry,
            table,
            cull,
            cast_alpha.astype(np.float32),
            max_texture_pixels,
            geometry.screen_aligned,
        )

    @property
    def tests_alpha(self) -> bool:
        """Some material casts by its alpha (masked or blended)."""
        return bool(np.isfinite(self.cast_alpha).any())

    def casts(self, vis: Visibility) -> np.ndarray:
        """(K,) bool: the fragments of ``vis`` that cast (alpha ≥ their material's cast alpha;
        opaque materials always)."""
        g, table = self.geometry, self.table
        slot = g.face_material[vis.triangle]
        need = self.cast_alpha[slot]
        tested = np.flatnonzero(np.isfinite(need))
        keep = np.ones(slot.shape[0], bool)
        if tested.size == 0:
            return keep
        sub = _take(vis, tested)
        lerp = PixelInterpolator(g.faces, sub)
        sub_slot = slot[tested]
        alpha = table.base[3, sub_slot].astype(np.float32)
        if bool(np.any(g.colors[:, 3] != 1.0)):
            alpha = alpha * lerp(np.ascontiguousarray(g.colors[:, 3:4].T, np.float32))[0]
        for m in np.unique(sub_slot):
            material = g.materials[int(m)]
            refs = [(n, material.textures[n]) for n in ALPHA_TEXTURES if n in material.textures]
            if not refs:
                continue
            at = np.flatnonzero(sub_slot == m)
            uv_lerp = PixelInterpolator(g.faces, _take(sub, at))
            uvs = [  # (K, 2) rows for the sampler
                uv_lerp(np.ascontiguousarray(u.T, np.float32), pixel_major=True).T for u in g.uvs
            ]
            for name, ref in refs:
                texel = sample_ref(
                    ref,
                    uvs,
                    None,
                    None,
                    texture_filter="bilinear",
                    max_pixels=self.max_texture_pixels,
                )
                alpha[at] *= texel[:, 3 if name == "base_color" else 0]
        keep[tested] = alpha >= need[tested]
        return keep


def _take(vis: Visibility, idx: np.ndarray) -> Visibility:
    """The fragments ``idx`` of ``vis`` (what the alpha test reads: triangle, barycentrics)."""
    return Visibility(
        vis.y0,
        vis.width,
        vis.height,
        vis.pixel[idx],
        vis.raster[idx],
        vis.triangle[idx],
        vis.bary[idx],
        vis.depth[idx],
        vis.front[idx],
    )


def depth_map(
    geometry: WorldGeometry,
    view: np.ndarray,
    projection: np.ndarray,
    perspective: bool,
    size: int,
    texel: float,
    height: int | None = None,
    casters: ShadowCasters | None = None,
    bias: float = NORMAL_OFFSET_TEXELS,
) -> DepthMap:
    """The scene's depth seen by a camera (view, projection): ``size`` × ``height`` (default
    square) texels, drawn by the rasterizer (shadow maps, projectors' visibility); with
    ``casters``, only what casts (culled back faces and cut-out fragments peel to the layer
    behind, up to MAX_PEEL_LAYERS)."""
    width, height = size, size if height is None else height
    clip = to_clip(geometry.positions, view, projection)
    tris = clip_triangles(clip, geometry.faces, guard_band(width, height))
    setup = setup_triangles(
        tris,
        width,
        height,
        perspective,
        casters.cull if casters is not None else None,
        ortho_z=(projection[2, 2], projection[2, 3]),
    )
    depth = np.full(width * height, np.inf, np.float32)
    band = max(1, (1 << 20) // width)
    alpha = casters is not None and casters.tests_alpha
    include = None
    if casters is not None and casters.exclude is not None:
        include = ~casters.exclude[setup.source]
    for y0 in range(0, height, band):
        y1 = min(height, y0 + band)
        after = None
        for _layer in range(MAX_PEEL_LAYERS if alpha else 1):
            vis = rasterize(setup, y0, y1, after=after, include=include)
            if not alpha:
                depth[vis.pixel + y0 * width] = vis.depth
                break
            keep = casters.casts(vis)
            depth[vis.pixel[keep] + y0 * width] = vis.depth[keep]
            if keep.all():
                break
            after = np.full((y1 - y0) * width, EMPTY, np.uint64)
            after[vis.pixel[~keep]] = vis.key[~keep]
    return DepthMap(view, projection, perspective, depth.reshape(height, width), texel, bias)


def build_shadow_maps(
    geometry: WorldGeometry,
    lights: list[WorldLight],
    size: int = SHADOW_MAP_SIZE,
    bias: float = NORMAL_OFFSET_TEXELS,
    casters: ShadowCasters | None = None,
) -> list[list[DepthMap]]:
    """The depth maps of each light (one, or six for a point light), ``size`` × ``size``
    texels, read with a normal offset of ``bias`` texels; ``casters`` says what casts (default:
    every triangle, both sides)."""
    lo, hi = geometry.positions.min(axis=0), geometry.positions.max(axis=0)
    centre = (lo + hi) / 2.0
    radius = max(float(np.linalg.norm(hi - lo)) / 2.0, 1e-6)
    maps: list[list[DepthMap]] = []
    for wl in lights:
        d = wl.direction / max(np.linalg.norm(wl.direction), 1e-12)
        if wl.light.type == "directional":
            eye = centre - d * 2.0 * radius
            view = np.linalg.inv(look_at(eye, centre, _up_for(d), ["lights"]))
            proj = orthographic_matrix(radius, radius, radius * 0.5, radius * 3.5)
            texel = 2 * radius / size
            maps.append([depth_map(geometry, view, proj, False, size, texel, None, casters, bias)])
            continue
        p = wl.position
        reach = float(np.linalg.norm(centre - p)) + radius
        znear = max(reach * 1e-4, 1e-4)
        if wl.light.type == "spot":
            fov = min(2.0 * wl.light.outer_cone + 0.1, np.radians(170.0))
            view = np.linalg.inv(look_at(p, p + d, _up_for(d), ["lights"]))
            proj = perspective_matrix(fov, 1.0, znear, reach)
            texel = 2 * np.tan(fov / 2) / size
            maps.append([depth_map(geometry, view, proj, True, size, texel, None, casters, bias)])
            continue
        faces = []
        for axis in np.vstack([np.eye(3), -np.eye(3)]):
            view = np.linalg.inv(look_at(p, p + axis, _up_for(axis), ["lights"]))
            proj = perspective_matrix(np.pi / 2 + 0.02, 1.0, znear, reach)
            texel = 2 * np.tan(np.pi / 4 + 0.01) / size
            faces.append(depth_map(geometry, view, proj, True, size, texel, None, casters, bias))
        maps.append(faces)
    return maps


def _up_for(d: np.ndarray) -> np.ndarray:
    return np.array([0.0, 1.0, 0.0]) if abs(d[1]) < 0.99 else np.array([1.0, 0.0, 0.0])


def shadow_factor(maps: list[DepthMap], points: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """S in [0, 1] at N points for one light.

    Args:
        maps: the light's depth maps (a point is looked up in the one it projects into).
        points: (3, N) world positions; normals: (3, N) unit normals facing the viewer.
    """
    n = points.shape[1]
    lit = np.ones(n, np.float32)
    done = np.zeros(n, bool)
    for m in maps:
        size = m.depth.shape[0]
        p = points.astype(np.float64)
        cam = m.view[:3, :3] @ p + m.view[:3, 3:4]
        dist = np.maximum(-cam[2], 1e-12) if m.perspective else np.ones(n)
        offset = m.normal_offset * dist
        p = p + normals * offset
        clip = m.projection[:, :3] @ (m.view[:3, :3] @ p + m.view[:3, 3:4]) + m.projection[:, 3:4]
        w = clip[3]
        valid = (w > 0) & ~done
        x = np.where(valid, clip[0] / np.where(valid, w, 1), 2.0)
        y = np.where(valid, clip[1] / np.where(valid, w, 1), 2.0)
        inside = valid & (np.abs(x) <= 1) & (np.abs(y) <= 1)
        if not inside.any():
            continue
        idx = np.flatnonzero(inside)
        depth = -(m.view[2, :3] @ p[:, idx] + m.view[2, 3])
        fx = (x[idx] + 1) * 0.5 * size - 0.5
        fy = (1 - y[idx]) * 0.5 * size - 0.5
        x0, y0 = np.floor(fx).astype(np.int64), np.floor(fy).astype(np.int64)
        tx, ty = fx - x0, fy - y0
        total = np.zeros(idx.size)
        for dy, wy in ((0, 1 - ty), (1, ty)):
            for dx, wx in ((0, 1 - tx), (1, tx)):
                xi = np.clip(x0 + dx, 0, size - 1)
                yi = np.clip(y0 + dy, 0, size - 1)
                total += wx * wy * (depth <= m.depth[yi, xi] * (1 + 1e-5))
        lit[idx] = total
        done[idx] = True
    return lit

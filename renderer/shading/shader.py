"""Deferred shading of the visibility buffer: the per-frame collaborators and the chunk loop.

:class:`Shader` builds, once per frame, what every shading mode may use — the material table
(:mod:`renderer.shading.materials`), the texture maps (:class:`MaterialMaps`), the lights with
their shadow maps, the environment — as a :class:`FrameShading`, hands it to the mode the
settings name (:data:`renderer.shading.modes.SHADING_MODES`), and shades visibility buffers in
cache-sized chunks: per chunk the work every mode shares (interpolated normals, vertex colours,
material terms, alpha masks, maps), then the mode's colour. Each mode shades once per visible
pixel (never per fragment). Per-pixel arrays are structure-of-arrays, (C, K), like
``renderer.shading.lighting``.
"""

from __future__ import annotations

from collections.abc import Callable, Hashable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from renderer.pipeline.camera import ViewCamera
from renderer.pipeline.geometry import WorldGeometry
from renderer.pipeline.interpolate import PixelInterpolator, normalize_soa, take_visibility
from renderer.pipeline.rasterize import RasterSetup, Visibility
from renderer.scene.model import WorldLight
from renderer.settings import RenderSettings
from renderer.shading.environment import EnvironmentMap
from renderer.shading.fused import FusedShading, Memo
from renderer.shading.ibl import ibl_light
from renderer.shading.layers import MaterialLayers
from renderer.shading.lighting import LightSums, light_sums, pbr_light_sums
from renderer.shading.materials import MaterialTable, SurfaceTerms, surface_terms
from renderer.shading.modes import SHADING_MODES, ChunkPixels
from renderer.shading.projectors import Projector, build_projectors, project
from renderer.shading.shadows import DepthMap, ShadowCasters, build_shadow_maps, shadow_factor
from renderer.shading.texturing import MaterialMaps, materials_used


@dataclass
class ShadedPixels:
    """Shading results for the K covered pixels of a visibility buffer.

    Attributes:
        rgba: (4, K) float32 linear colour, premultiplied by alpha.
        normals: (3, K) float32 world unit normals of the visible surface (facing the viewer).
        keep: (K,) bool: the pixel is drawn (False where an alpha mask discards it).
    """

    rgba: np.ndarray
    normals: np.ndarray
    keep: np.ndarray


def _no_memo(key: Hashable, build: Callable[[], Any]) -> Any:
    return build()


@dataclass
class FrameShading:
    """Everything a shading mode may use, built once per frame.

    Attributes:
        geometry: the frame's world geometry.
        table: per-material-slot constants.
        maps: the materials' texture maps (falsy when no material has any).
        lights: the lights in world space; shadow_maps: per light, or None without shadows.
        camera: the view; settings: the render settings; ambient: (3,) I_AL.
        environment: the environment map the settings give (Phong materials reflect it), or
            None.
        ibl_environment: the environment lighting the PBR materials (the settings' or the
            default neutral one; renderer.shading.ibl), or None (the ambient I_AL instead).
        positions, normals, colors: (3, V), (3, V), (4, V) float32 vertex attributes;
        has_colors: whether any vertex colour differs from white.
        projectors: photos projected onto the surfaces (renderer.shading.projectors).
        memo: ``memo(key, build)`` keeps what depends on the geometry alone across frames
            (the Shader's ``memo``); by default nothing is kept.
    """

    geometry: WorldGeometry
    table: MaterialTable
    maps: MaterialMaps
    lights: list[WorldLight]
    shadow_maps: list[list[DepthMap]] | None
    camera: ViewCamera
    settings: RenderSettings
    ambient: np.ndarray
    environment: EnvironmentMap | None
    positions: np.ndarray
    normals: np.ndarray
    colors: np.ndarray
    has_colors: bool
    projectors: list[Projector]
    ibl_environment: EnvironmentMap | None = None
    memo: Memo = _no_memo

    def view_dirs(self, points: np.ndarray) -> np.ndarray:
        """(3, N) unit vectors towards the eye (the reverse view direction if orthographic)."""
        if self.camera.kind == "orthographic":
            back = -self.camera.forward.astype(np.float32)
            return np.broadcast_to(back[:, None], points.shape)
        eye = self.camera.eye.astype(np.float32)[:, None]
        return normalize_soa(eye - points)

    def shadows(self, points: np.ndarray, normals: np.ndarray) -> list[np.ndarray] | None:
        """S_i per light at (3, N) points, or None without shadows."""
        if self.shadow_maps is None:
            return None
        return [shadow_factor(maps, points, normals) for maps in self.shadow_maps]

    def light(
        self,
        points: np.ndarray,
        normals: np.ndarray,
        shininess: np.ndarray,
        view_dirs: np.ndarray | None = None,
    ) -> LightSums:
        """The light sums at (3, N) points (shadowed where the frame has shadow maps)."""
        if view_dirs is None:
            view_dirs = self.view_dirs(points)
        return light_sums(
            points,
            normals,
            view_dirs,
            self.lights,
            shininess,
            self.settings.reflectance,
            self.shadows(points, normals),
        )

    def model_light(
        self,
        points: np.ndarray,
        normals: np.ndarray,
        slot: np.ndarray,
        terms: SurfaceTerms,
        view_dirs: np.ndarray | None = None,
    ) -> LightSums:
        """The light sums at (3, N) points of material slots ``slot`` by each slot's model:
        Phong's (:meth:`light`) where it is Phong, the PBR BRDF's
        (:func:`renderer.shading.lighting.pbr_light_sums`, from the terms' base colour,
        metallic and roughness and the slots' ior and specular factors) where it is PBR;
        combine them with :meth:`model_terms`."""
        t = self.table
        pbr = t.pbr[slot]
        if not pbr.any():
            return self.light(points, normals, terms.shininess, view_dirs)
        if view_dirs is None:
            view_dirs = self.view_dirs(points)
        metallic, weight = terms.metallic, t.specular[slot]
        dielectric = np.minimum(t.ior_f0[slot] * t.specular_color[:, slot], 1.0) * weight
        f0 = dielectric + (terms.base - dielectric) * metallic
        f90 = weight + (1.0 - weight) * metallic
        sums = pbr_light_sums(
            points,
            normals,
            view_dirs,
            self.lights,
            f0,
            f90,
            terms.roughness,
            self.shadows(points, normals),
        )
        if pbr.all():
            return sums
        phong_sums = self.light(points, normals, terms.shininess, view_dirs)
        return LightSums(
            np.where(pbr, sums.diffuse, phong_sums.diffuse),
            np.where(pbr, sums.specular, phong_sums.specular),
        )

    def model_terms(self, slot: np.ndarray, terms: SurfaceTerms) -> SurfaceTerms:
        """The terms that weigh :meth:`model_light`'s sums: K_S = 1 where the slot is PBR (its
        specular sum carries F; K_D = K_A = c_diff = base × (1 − metallic) already), and K_A = 0
        there when the environment lights it (:meth:`model_ibl` replaces the ambient)."""
        pbr = self.table.pbr[slot]
        if not pbr.any():
            return terms
        ks = np.where(pbr, np.float32(1.0), terms.ks).astype(np.float32)
        if self.ibl_environment is None:
            return replace(terms, ks=ks)
        ka = np.where(pbr, np.float32(0.0), terms.ka).astype(np.float32)
        return replace(terms, ks=ks, ka=ka)

    def model_ibl(
        self,
        points: np.ndarray,
        normals: np.ndarray,
        slot: np.ndarray,
        terms: SurfaceTerms,
        view_dirs: np.ndarray | None = None,
    ) -> np.ndarray | None:
        """(3, N) the environment's light at points of PBR slots (0 elsewhere and on unlit
        points; renderer.shading.ibl), to add to :func:`combine`'s colour; None when the
        frame has no image-based lighting or no PBR point.

        The occlusion map's factor is read back from the terms (K_A = c_diff × occlusion where
        c_diff > 0); a metal's occlusion map is not applied here (the fused kernel applies it).
        """
        env = self.ibl_environment
        if env is None:
            return None
        pbr = self.table.pbr[slot] & ~np.broadcast_to(terms.unlit, slot.shape)
        if not pbr.any():
            return None
        if view_dirs is None:
            view_dirs = self.view_dirs(points)
        t = self.table
        metallic, weight = terms.metallic, t.specular[slot]
        dielectric = np.minimum(t.ior_f0[slot] * t.specular_color[:, slot], 1.0) * weight
        base = np.broadcast_to(terms.base[:3], (3, slot.shape[0]))
        f0 = dielectric + (base - dielectric) * metallic
        f90 = weight + (1.0 - weight) * metallic
        kd = np.broadcast_to(terms.kd, (3, slot.shape[0]))
        ka = np.broadcast_to(terms.ka, (3, slot.shape[0]))
        occlusion = np.where(kd[0] > 0, ka[0] / np.where(kd[0] > 0, kd[0], 1.0), 1.0)
        light = ibl_light(env, normals, view_dirs, terms.roughness, f0, f90, kd, occlusion)
        return np.where(pbr, light, np.float32(0.0))

    def terms(self, slot: np.ndarray, vertex_color: np.ndarray | None) -> SurfaceTerms:
        """The constant material terms of material slots ``slot`` times vertex colours."""
        return surface_terms(self.table, slot, vertex_color)


@dataclass
class _VertexAttributes:
    """A geometry's vertex attributes as the shading stage reads them: (3, V) positions and
    normals, (4, V) colours, float32; whether any colour differs from white."""

    positions: np.ndarray
    normals: np.ndarray
    colors: np.ndarray
    has_colors: bool

    @classmethod
    def of(cls, geometry: WorldGeometry) -> _VertexAttributes:
        return cls(
            positions=np.ascontiguousarray(geometry.positions.T, np.float32),
            normals=np.ascontiguousarray(geometry.normals.T, np.float32),
            colors=np.ascontiguousarray(geometry.colors.T, np.float32),
            has_colors=bool(np.any(geometry.colors != 1.0)),
        )


class Shader:
    """Shades visibility buffers of one frame with the mode ``settings.shading`` names."""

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
        ibl_environment: EnvironmentMap | None = None,
        memo: Memo | None = None,
    ):
        """``memo(key, build)``: where what depends on ``geometry`` and a few settings alone
        (the material table, the vertex attributes as (C, V), the fused kernel's tables) is
        kept across frames of the same geometry (renderer.pipeline.prepared); None builds
        them for this frame."""
        mode_type = SHADING_MODES[settings.shading]
        memo = memo or _no_memo
        table = memo(
            ("material_table", settings.reflectance),
            lambda: MaterialTable.from_geometry(geometry, settings.reflectance),
        )
        vertices = memo(("vertex_attributes",), lambda: _VertexAttributes.of(geometry))
        positions = vertices.positions
        used = memo(("materials_used",), lambda: materials_used(geometry))
        maps = MaterialMaps(
            geometry, table, positions, settings, max_texture_pixels, mode_type.applies_maps, used
        )
        self.needs_derivatives = maps.derivatives or mode_type.needs_derivatives
        """Whether the rasterizer must give barycentric derivatives (texture footprints)."""
        self.frame = FrameShading(
            geometry=geometry,
            table=table,
            maps=maps,
            lights=lights,
            shadow_maps=(
                build_shadow_maps(
                    geometry,
                    lights,
                    settings.shadow_map_size,
                    settings.shadow_bias,
                    ShadowCasters.for_frame(geometry, table, settings, max_texture_pixels),
                )
                if settings.shadows and lights and mode_type.lit
                else None
            ),
            camera=camera,
            settings=settings,
            ambient=np.asarray(settings.ambient, np.float32),
            environment=environment,
            positions=positions,
            normals=vertices.normals,
            colors=vertices.colors,
            has_colors=vertices.has_colors,
            projectors=build_projectors(geometry, settings.projectors, max_texture_pixels),
            ibl_environment=ibl_environment if bool(table.pbr.any()) else None,
            memo=memo,
        )
        self.mode = mode_type(self.frame)
        self.layers = MaterialLayers(geometry.materials, table.pbr, maps) if mode_type.lit else None
        """KHR_materials_clearcoat / _sheen over the PBR base (None or falsy: no layers)."""
        self.has_mask = mode_type.masks and bool(np.isfinite(table.mask_cutoff).any())
        self.fused = FusedShading.for_frame(
            self.frame, settings.shading, self.has_mask, self.needs_derivatives, memo
        )
        """The one-kernel shading of the frame where the compiled kernels serve it, else None
        (the stage-by-stage chunk loop below)."""

    @property
    def geometry(self) -> WorldGeometry:
        return self.frame.geometry

    @property
    def table(self) -> MaterialTable:
        return self.frame.table

    def shade(self, vis: Visibility) -> ShadedPixels:
        """Colours and normals of the K covered pixels of ``vis``."""
        if self.fused is not None:
            return self.fused.shade(vis)
        k = vis.triangle.shape[0]
        rgba = np.empty((4, k), np.float32)
        normals = np.empty((3, k), np.float32)
        keep = np.ones(k, bool)
        for start in range(0, k, self.PIXEL_CHUNK):
            part = slice(start, min(k, start + self.PIXEL_CHUNK))
            rgba[:, part], normals[:, part], keep[part] = self._shade_part(vis, part)
        return ShadedPixels(rgba, normals, keep)

    def finish(
        self,
        setup: RasterSetup,
        depth: np.ndarray,
        color: np.ndarray,
        background: np.ndarray,
        row0: int = 0,
    ) -> None:
        """The mode's pass over the frame's buffers (rows from ``row0``) after every band is
        shaded (if it has one)."""
        self.mode.finish(setup, depth, color, background, row0)

    def _shade_part(
        self, vis: Visibility, part: slice
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        f = self.frame
        sub = take_visibility(vis, part)
        lerp = PixelInterpolator(f.geometry.faces, sub)
        slot = f.geometry.face_material[sub.triangle]
        k = sub.triangle.shape[0]
        vertex_color = lerp(f.colors) if f.has_colors else None
        normals = normalize_soa(lerp(f.normals), sub.front)  # facing the viewer
        geometric = normals
        keep = np.ones(k, bool)
        if self.has_mask:
            # Masked materials without maps: coverage = base alpha × vertex alpha.
            cutoff = f.table.mask_cutoff[slot]
            alpha = f.table.base[3, slot]
            if vertex_color is not None:
                alpha = alpha * vertex_color[3]
            keep = ~(alpha < cutoff)
        if f.maps and self.mode.applies_maps:
            # The plain terms only where no map replaces them (often nowhere in the chunk).
            terms, normals, mapped_keep = f.maps.apply(
                sub, lerp, slot, vertex_color, lambda: f.terms(slot, vertex_color), normals
            )
            keep &= mapped_keep
        else:
            terms = f.terms(slot, vertex_color)
        if f.projectors:
            terms = project(f.projectors, lerp(f.positions), normals, terms)
        rgb, alpha, normals = self.mode.shade(ChunkPixels(sub, lerp, slot, terms, normals))
        if self.layers:
            points = lerp(f.positions)
            shadows = f.shadows(points, normals)
            views = f.view_dirs(points)
            rgb = self.layers.apply(
                sub, slot, rgb, terms.ke, points, normals, geometric, views, f.lights, shadows
            )
        rgba = np.empty((4, k), np.float32)
        rgba[:3] = rgb * alpha
        rgba[3] = alpha
        return rgba, normals, keep

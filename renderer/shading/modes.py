"""The shading modes, one class each, keyed by the ``Shading`` literal of the settings.

A mode says what it needs from the frame (class attributes read once per frame), may prepare
per-frame work in its constructor (Gouraud's per-vertex lighting), and colours a chunk of the
visibility buffer: :meth:`ShadingMode.shade` gets the chunk's pixels with the work every mode
shares already done (interpolated normals facing the viewer, material terms, texture maps) and
returns their linear colour, alpha and output normals. :meth:`ShadingMode.finish` runs once
after every band (the wireframe's edge pass).

Lighting everywhere is the README's I = K_E + K_A I_AL + Σ_i (K_D (N·L_i) + K_S (V·R_i)^n) S_i I_i
(:mod:`renderer.shading.lighting`, :func:`renderer.shading.materials.combine`); unlit
materials take their base colour in every lit mode.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from renderer.kernels import SERIAL_ITEMS, serial_kernels
from renderer.pipeline.interpolate import PixelInterpolator, normalize_soa
from renderer.pipeline.rasterize import RasterSetup, Visibility
from renderer.pipeline.wireframe import wireframe_coverage
from renderer.settings import Shading
from renderer.shading.lighting import LightSums
from renderer.shading.materials import SurfaceTerms, combine
from renderer.shading.texturing import add_environment

if TYPE_CHECKING:
    from renderer.pipeline.geometry import WorldGeometry
    from renderer.shading.shader import FrameShading


@dataclass
class ChunkPixels:
    """A chunk of K visible pixels, ready for a mode's colour.

    Attributes:
        vis: the chunk's visibility buffer.
        lerp: interpolates vertex attributes (and their derivatives) at its pixels.
        slot: (K,) material slot of each pixel (index into the frame's MaterialTable).
        terms: material terms at each pixel (maps applied where the mode applies them).
        normals: (3, K) unit normals facing the viewer (normal/bump-mapped likewise).
    """

    vis: Visibility
    lerp: PixelInterpolator
    slot: np.ndarray
    terms: SurfaceTerms
    normals: np.ndarray


Shaded = tuple[np.ndarray, np.ndarray, np.ndarray]
"""(rgb (3, K), alpha (K,), normals (3, K)) of a chunk."""


class ShadingMode:
    """One way of colouring visible pixels."""

    name: ClassVar[Shading]
    applies_maps: ClassVar[bool] = True
    """Texture maps (and the derivatives their filtering needs) are evaluated."""
    masks: ClassVar[bool] = True
    """Alpha-masked materials discard pixels below their cutoff."""
    lit: ClassVar[bool] = False
    """Lights are evaluated: shadow maps are built when the settings ask for shadows."""
    needs_derivatives: ClassVar[bool] = False
    """The mode samples textures of its own with footprints (barycentric derivatives)."""

    def __init__(self, frame: FrameShading):
        self.frame = frame

    def shade(self, px: ChunkPixels) -> Shaded:
        raise NotImplementedError

    def finish(
        self,
        setup: RasterSetup,
        depth: np.ndarray,
        color: np.ndarray,
        background: np.ndarray,
        row0: int = 0,
    ) -> None:
        """A pass over the (4, H·W) colour of the frame's rows [row0, row0 + H) after every
        band; nothing by default."""


class PhongMode(ShadingMode):
    """Per-pixel lighting with the interpolated (and mapped) normal; environment reflections."""

    name = "phong"
    lit = True

    def shade(self, px: ChunkPixels) -> Shaded:
        f, terms, normals = self.frame, px.terms, px.normals
        points = px.lerp(f.positions)
        view_dirs = f.view_dirs(points)
        sums = f.model_light(points, normals, px.slot, terms, view_dirs)
        rgb = combine(f.model_terms(px.slot, terms), sums, f.ambient)
        ibl = f.model_ibl(points, normals, px.slot, terms, view_dirs)
        if f.environment is not None:
            reflected = add_environment(
                rgb,
                terms.ks,
                terms.shininess,
                normals,
                view_dirs,
                f.environment,
                f.environment.intensity,
            )
            phong = ~terms.unlit
            if f.ibl_environment is not None:  # PBR points: the image-based light instead
                phong = phong & ~f.table.pbr[px.slot]
            rgb = np.where(phong, reflected, rgb)
        if ibl is not None:
            rgb = rgb + ibl
        return rgb, terms.alpha, normals


def vertex_material(geometry: WorldGeometry) -> np.ndarray:
    """(V,) int32 the material slot of each vertex: that of the last triangle using it (0 for
    a vertex no triangle uses); Gouraud lights each vertex once, with that material."""
    slot = np.zeros(geometry.positions.shape[0], np.int32)
    slot[geometry.faces.ravel()] = np.repeat(geometry.face_material, 3)
    return slot


class GouraudMode(ShadingMode):
    """Lighting at the vertices (once per frame), its light sums interpolated per pixel."""

    name = "gouraud"
    lit = True

    def __init__(self, frame: FrameShading):
        super().__init__(frame)
        g = frame.geometry
        vertex_item = frame.memo(("vertex_material",), lambda: vertex_material(g))
        terms = frame.terms(vertex_item, frame.colors if frame.has_colors else None)
        # The light kernels' serial twins (one-thread renders) measured 1.6× slower than the
        # parallel kernels on one thread for many points (sphere_1m's 500k vertices, CPU ms:
        # 28 against 18): many vertices take the parallel kernels, on however many threads.
        many = None if vertex_item.shape[0] <= SERIAL_ITEMS else False
        with serial_kernels(many):
            self.vertex_sums = frame.model_light(frame.positions, frame.normals, vertex_item, terms)
            self.vertex_ibl = frame.model_ibl(frame.positions, frame.normals, vertex_item, terms)
            """The environment's light on PBR materials at the vertices, (3, V), or None."""

    def shade(self, px: ChunkPixels) -> Shaded:
        sums = LightSums(px.lerp(self.vertex_sums.diffuse), px.lerp(self.vertex_sums.specular))
        terms = self.frame.model_terms(px.slot, px.terms)
        rgb = combine(terms, sums, self.frame.ambient)
        if self.vertex_ibl is not None:
            rgb = np.where(px.terms.unlit, rgb, rgb + px.lerp(self.vertex_ibl))
        return rgb, px.terms.alpha, px.normals


class FlatMode(ShadingMode):
    """One lighting computation per visible triangle, at its centroid with its face normal
    (which is also the output normal); the surface terms (texture maps, vertex colours) are
    evaluated per pixel as Phong evaluates them, so a textured face keeps its texels."""

    name = "flat"
    lit = True

    def shade(self, px: ChunkPixels) -> Shaded:
        f = self.frame
        g = f.geometry
        vis = px.vis
        tris, first, inverse = np.unique(vis.triangle, return_index=True, return_inverse=True)
        corners = g.positions[g.faces[tris]]  # (U, 3, 3)
        centroid = np.ascontiguousarray(corners.mean(axis=1).T, np.float32)
        face_n = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
        face_n = normalize_soa(np.ascontiguousarray(face_n.T, np.float32))
        face_n = np.where(vis.front[first], face_n, -face_n)
        # The specular exponent of the face's material (a roughness map varies it per pixel;
        # the lighting is once per face); PBR faces by the BRDF from the material's factors,
        # and the environment's light on them (image-based lighting) once per face too.
        slot = g.face_material[tris]
        face_terms = f.terms(slot, None)
        sums = f.model_light(centroid, face_n, slot, face_terms)
        per_pixel = LightSums(sums.diffuse[:, inverse], sums.specular[:, inverse])
        terms = f.model_terms(px.slot, px.terms)
        rgb = combine(terms, per_pixel, f.ambient)
        ibl = f.model_ibl(centroid, face_n, slot, face_terms)
        if ibl is not None:
            rgb = np.where(px.terms.unlit, rgb, rgb + ibl[:, inverse])
        return rgb, px.terms.alpha, face_n[:, inverse]


class UnlitMode(ShadingMode):
    """The (mapped) base colour, no lighting."""

    name = "unlit"

    def shade(self, px: ChunkPixels) -> Shaded:
        return px.terms.base, px.terms.alpha, px.normals


class NormalsMode(ShadingMode):
    """The world normal as a colour, n · 0.5 + 0.5 (no maps, opaque)."""

    name = "normals"
    applies_maps = False

    def shade(self, px: ChunkPixels) -> Shaded:
        return px.normals * 0.5 + 0.5, np.ones(px.slot.shape[0], np.float32), px.normals


class WireframeMode(ShadingMode):
    """The triangle edges as anti-aliased lines over the background (``settings.wireframe``:
    width in output pixels, colour — each triangle's base colour by default — and whether
    hidden lines are removed).

    The bands fill depth and ids as any mode does (with unlit colours); :meth:`finish` then
    replaces the colour with the lines."""

    name = "wireframe"
    applies_maps = False
    masks = False

    def shade(self, px: ChunkPixels) -> Shaded:
        return px.terms.base, px.terms.alpha, px.normals

    def finish(
        self,
        setup: RasterSetup,
        depth: np.ndarray,
        color: np.ndarray,
        background: np.ndarray,
        row0: int = 0,
    ) -> None:
        settings = self.frame.settings
        lines = settings.wireframe
        pixel, coverage, raster = wireframe_coverage(
            setup,
            depth,
            width=lines.line_width * settings.samples_per_axis,
            hidden_removed=lines.hidden_line_removal,
            row0=row0,
        )
        if lines.line_color is not None:
            rgba = np.asarray(lines.line_color, np.float32)
            rgb, alpha = rgba[:3, None], coverage * rgba[3]
        else:
            slot = self.frame.geometry.face_material[setup.source[raster]]
            rgb, alpha = self.frame.table.base[:3, slot], coverage
        color[:] = background[:, None]
        under = 1.0 - alpha
        color[:3, pixel] = rgb * alpha + background[:3, None] * under
        color[3, pixel] = alpha + background[3] * under


SHADING_MODES: dict[Shading, type[ShadingMode]] = {
    mode.name: mode
    for mode in (PhongMode, GouraudMode, FlatMode, UnlitMode, NormalsMode, WireframeMode)
}
"""Every shading mode by its settings name; the non-photorealistic ones (toon, hatching) add
themselves from :mod:`renderer.shading.npr`, which also checks that every ``Shading`` value
has a mode."""
from renderer.shading import npr as _npr  # noqa: E402, F401 - registers its modes here

"""The frame drawn band by band: per band of rows, rasterize → shade → composite.

Bands bound the memory of a frame: the rasterizer's and the shader's temporaries scale with a
band's pixels, never with the whole frame. Within a band, opaque and masked surfaces come
first (pixels a mask discards peel to the layer behind, up to MAX_PEEL_LAYERS), then blended
surfaces in front of them, then the environment behind everything.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from renderer.errors import RenderCancelled
from renderer.pipeline.camera import ViewCamera
from renderer.pipeline.composite import Frame, draw_translucent
from renderer.pipeline.rasterize import EMPTY, MAX_PEEL_LAYERS, RasterSetup, rasterize
from renderer.shading.environment import EnvironmentMap
from renderer.shading.shader import Shader

BAND_PIXELS = 1 << 20
"""Pixels rasterized and shaded at once (at the supersampled resolution)."""


def band_ranges(
    width: int, height: int, first: int = 0, stop: int | None = None
) -> list[tuple[int, int]]:
    """The bands of rows [y0, y1) of rows [first, stop) (default: all ``height``): at most
    BAND_PIXELS pixels each. (Where bands begin changes no pixel: the rasterizer's depth
    keys step from each triangle's box, never from the band.)"""
    stop = height if stop is None else stop
    band_rows = max(1, BAND_PIXELS // width)
    return [(y0, min(stop, y0 + band_rows)) for y0 in range(first, stop, band_rows)]


@dataclass
class BandDrawer:
    """Draws bands of the frame; ``drawer(bands)`` → (rasterize ms, shade ms).

    Attributes:
        setup: the triangles set up for the rasterizer.
        shader: the frame's shader.
        frame: the buffers the bands are composited into.
        background: (4,) premultiplied background colour.
        painter: a visibility mode other than the z-buffer: the painter's algorithm, or a
            hidden-surface mode (``setup.visibility``); no peeling, no blend pass.
        perspective_correct: perspective-correct (else affine) barycentrics.
        kernels: ``numba`` or ``numpy`` (renderer.kernels).
        rasterizer: ``edge_function`` or ``sweep_line`` (renderer.settings.Rasterizer).
        environment: (camera, map, intensity) to draw behind the surfaces, or None.
        cancel: polled per band and inside the rasterizer; progress: the fraction of rows done.
        exclude: (R,) bool raster triangles a later pass draws (transmissive ones), or None.
    """

    setup: RasterSetup
    shader: Shader
    frame: Frame
    background: np.ndarray
    painter: bool
    perspective_correct: bool
    kernels: str
    rasterizer: str = "edge_function"
    environment: tuple[ViewCamera, EnvironmentMap, float] | None = None
    cancel: Callable[[], bool] | None = None
    progress: Callable[[float], None] | None = None
    exclude: np.ndarray | None = None

    def __post_init__(self) -> None:
        blend = None
        if not self.painter:
            slots = self.shader.table.blend
            blend = slots[self.shader.geometry.face_material[self.setup.source]]
        if blend is not None and self.exclude is not None:
            blend = blend & ~self.exclude
        self.blend = blend if blend is not None and bool(blend.any()) else None
        self.opaque = ~self.blend if self.blend is not None else None
        if self.exclude is not None:
            kept = ~self.exclude
            self.opaque = kept if self.opaque is None else self.opaque & kept

    def __call__(self, bands: list[tuple[int, int]]) -> tuple[float, float]:
        raster_ms = shade_ms = 0.0
        first = self.frame.row0
        rows = max(1, self.frame.depth.size // self.frame.width)
        for y0, y1 in bands:
            if self.cancel is not None and self.cancel():
                raise RenderCancelled()
            r, s = self.draw_band(y0, y1)
            raster_ms += r
            shade_ms += s
            if self.progress is not None:
                self.progress((y1 - first) / rows)
        return raster_ms, shade_ms

    def draw_band(self, y0: int, y1: int) -> tuple[float, float]:
        """Rows [y0, y1): opaque and masked layers, blended layers, environment."""
        width = self.setup.width
        raster_ms = shade_ms = 0.0
        t0 = time.perf_counter()
        # The opaque layer's keys bound the blended layers in front of it (draw_translucent):
        # kept only when there are any (a 1080p band's 8 MB fill and scatter otherwise).
        translucent = not self.painter and self.blend is not None
        opaque_key = np.full((y1 - y0) * width, EMPTY, np.uint64) if translucent else None
        after = None
        # Opaque and masked surfaces; pixels a mask discards peel to the layer behind.
        for _layer in range(MAX_PEEL_LAYERS):
            vis = rasterize(
                self.setup,
                y0,
                y1,
                painter=self.painter and self.setup.visibility == "painter",
                perspective_correct=self.perspective_correct,
                derivatives=self.shader.needs_derivatives,
                cancel=self.cancel,
                include=self.opaque,
                after=after,
                kernels=self.kernels,
                rasterizer=self.rasterizer,
            )
            t1 = time.perf_counter()
            shaded = self.shader.shade(vis)
            self.frame.write(vis, shaded, self.background)
            raster_ms += (t1 - t0) * 1000.0
            t0 = time.perf_counter()
            shade_ms += (t0 - t1) * 1000.0
            if self.painter:
                break
            if opaque_key is not None:
                opaque_key[vis.pixel[shaded.keep]] = vis.key[shaded.keep]
            if shaded.keep.all():
                break
            discarded = ~shaded.keep
            after = np.full((y1 - y0) * width, EMPTY, np.uint64)
            after[vis.pixel[discarded]] = vis.key[discarded]
        if self.blend is not None:
            t0 = time.perf_counter()
            draw_translucent(
                self.setup,
                self.shader,
                self.frame,
                y0,
                y1,
                self.blend,
                opaque_key,
                self.perspective_correct,
                self.cancel,
                self.kernels,
            )
            shade_ms += (time.perf_counter() - t0) * 1000.0
        if self.environment is not None:
            camera, env, intensity = self.environment
            self.frame.environment_background(y0, y1, camera, env, intensity)
        return raster_ms, shade_ms

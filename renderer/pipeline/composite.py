"""Compositing: the frame buffers, shaded pixels written over the background, blended layers
composited "under" the opaque surface, the environment behind everything.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from renderer.kernels import resolve_kernels
from renderer.pipeline import frame_kernels
from renderer.pipeline.camera import ViewCamera
from renderer.pipeline.rasterize import EMPTY, RasterSetup, Visibility, rasterize
from renderer.settings import RenderSettings
from renderer.shading.environment import EnvironmentMap, environment_background
from renderer.shading.shader import ShadedPixels, Shader

MAX_BLEND_LAYERS = 4
"""Blended layers composited in front of the opaque surface, at most."""


@dataclass
class Frame:
    """The frame buffers over H·W pixels (row-major): the whole frame, or rows [row0,
    row0 + H) of a frame ``frame_height`` rows high (a tile).

    ``color`` and ``normals`` are indexed channel first (structure of arrays, as the shading
    stage produces them) but stored pixel first: they are transposed views of (H·W, C) arrays,
    so that a frame drawn without supersampling *is* its (H, W, C) output images (no copy).

    Attributes:
        color: (4, H·W) float32 premultiplied linear RGBA, initialised to the background.
        depth: (H·W,) float32 view depth, +inf where empty.
        normals: (3, H·W) float32 world normals, 0 where empty.
        ids: (H·W,) int32 visible source triangle, -1 where empty.
        width: W; row0: the frame row of the buffers' first row; frame_height: the frame's
            rows (the environment's rays depend on it), H when the buffers are the frame.
    """

    color: np.ndarray
    depth: np.ndarray
    normals: np.ndarray
    ids: np.ndarray
    width: int
    row0: int = 0
    frame_height: int = 0

    @classmethod
    def allocate(
        cls,
        width: int,
        height: int,
        background: np.ndarray,
        row0: int = 0,
        frame_height: int | None = None,
    ) -> Frame:
        """Buffers of ``height`` rows from ``row0`` of a frame ``frame_height`` rows high
        (default: the frame is ``height`` rows)."""
        n = width * height
        color = np.zeros((n, 4), np.float32)  # lazily zeroed pages: untouched where empty
        if np.any(background):
            color[:] = background  # contiguous rows: one broadcast copy
        color = color.T
        depth = np.full(n, np.inf, np.float32)
        normals = np.zeros((n, 3), np.float32).T
        ids = np.full(n, -1, np.int32)
        full = height if frame_height is None else frame_height
        return cls(color, depth, normals, ids, width, row0, full)

    def rows(self, y0: int, y1: int) -> Frame:
        """Views of frame rows [y0, y1) (within these buffers)."""
        a, b = (y0 - self.row0) * self.width, (y1 - self.row0) * self.width
        return Frame(
            self.color[:, a:b],
            self.depth[a:b],
            self.normals[:, a:b],
            self.ids[a:b],
            self.width,
            y0,
            self.frame_height,
        )

    def write(self, vis: Visibility, shaded: ShadedPixels, background: np.ndarray) -> None:
        """Composites one band's shaded pixels over the background."""
        if resolve_kernels() == "numba":
            frame_kernels.frame_write_kernel(
                vis.pixel,
                (vis.y0 - self.row0) * self.width,
                shaded.keep,
                np.ascontiguousarray(shaded.rgba, np.float32),
                np.ascontiguousarray(shaded.normals, np.float32),
                vis.depth,
                vis.triangle,
                np.ascontiguousarray(background, np.float32),
                self.color,
                self.normals,
                self.depth,
                self.ids,
            )
            return
        keep = shaded.keep
        pixel = vis.pixel[keep] + (vis.y0 - self.row0) * self.width
        rgba = shaded.rgba[:, keep]
        if not np.all(rgba[3] == 1.0):
            rgba = rgba + (1.0 - rgba[3]) * background[:, None]
        for c in range(4):
            self.color[c, pixel] = rgba[c]
        for c in range(3):
            self.normals[c, pixel] = shaded.normals[c, keep]
        self.depth[pixel] = vis.depth[keep]
        self.ids[pixel] = vis.triangle[keep]

    def environment_background(
        self, y0: int, y1: int, camera: ViewCamera, env: EnvironmentMap, intensity: float
    ) -> None:
        """Fills the empty pixels of rows [y0, y1) with the environment seen along their rays
        (composited under any partly covered pixel)."""
        start, stop = (y0 - self.row0) * self.width, (y1 - self.row0) * self.width
        alpha = self.color[3, start:stop]
        empty = np.flatnonzero(alpha < 1.0)
        if empty.size == 0:
            return
        pixel = empty + start
        px = (pixel % self.width + 0.5) / self.width * 2.0 - 1.0
        py = 1.0 - (pixel // self.width + self.row0 + 0.5) / self.frame_height * 2.0
        inv = np.linalg.inv(camera.projection @ camera.view)
        if camera.kind == "orthographic":
            dirs = np.broadcast_to(camera.forward, (empty.size, 3))
        else:
            # The far plane's point of each pixel, inv · (px, py, 1, 1), term by term: a
            # matrix product's rounding may depend on where a row lies in its block, and a
            # pixel's colour must not depend on the tile it is drawn in.
            far = px[:, None] * inv[:, 0] + py[:, None] * inv[:, 1] + (inv[:, 2] + inv[:, 3])
            far = far[:, :3] / far[:, 3:4]
            dirs = far - camera.eye
        radiance = environment_background(env, dirs, intensity).T
        a = alpha[empty]
        self.color[:3, pixel] = self.color[:3, pixel] * (a > 0) + (1.0 - a) * radiance
        self.color[3, pixel] = 1.0


def draw_translucent(
    setup: RasterSetup,
    shader: Shader,
    frame: Frame,
    y0: int,
    y1: int,
    blend: np.ndarray,
    opaque_key: np.ndarray,
    perspective_correct: bool,
    cancel: Callable[[], bool] | None,
    kernels: str,
) -> None:
    """Blended (alphaMode "blend") surfaces in front of the opaque ones, peeled front to back
    (up to MAX_BLEND_LAYERS) and composited over the band's colour with the "under" operator.
    Depth, normals and ids stay those of the opaque surface."""
    width = setup.width
    n = (y1 - y0) * width
    acc = np.zeros((4, n), np.float32)
    after = None
    touched = np.zeros(n, bool)
    for _layer in range(MAX_BLEND_LAYERS):
        vis = rasterize(
            setup,
            y0,
            y1,
            perspective_correct=perspective_correct,
            derivatives=shader.needs_derivatives,
            cancel=cancel,
            include=blend,
            after=after,
            before=opaque_key,
            kernels=kernels,
        )
        if vis.pixel.size == 0:
            break
        shaded = shader.shade(vis)
        p = vis.pixel[shaded.keep]
        rgba = shaded.rgba[:, shaded.keep]
        acc[:, p] += (1.0 - acc[3, p]) * rgba
        touched[p] = True
        after = np.full(n, EMPTY, np.uint64)
        after[vis.pixel] = vis.key
    p = np.flatnonzero(touched)
    if p.size:
        q = p + (y0 - frame.row0) * width
        under = frame.color[:, q]
        frame.color[:, q] = acc[:, p] + (1.0 - acc[3, p]) * under


def background_color(settings: RenderSettings) -> np.ndarray:
    """(4,) premultiplied linear background colour."""
    if isinstance(settings.background, str):
        return np.zeros(4, np.float32)
    bg = np.asarray(settings.background, np.float32)
    return np.concatenate([bg[:3] * bg[3], bg[3:]])

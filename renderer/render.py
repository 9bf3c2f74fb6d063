"""The pipeline, end to end: scene + settings → colour, depth, normals, labels.

transform → clip → set up → (per band of rows: rasterize → shade) → resolve supersamples.
Bands bound the memory of a frame: the rasterizer's and the shader's temporaries scale with a
band's pixels, never with the whole frame.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from renderer.camera import resolve_camera
from renderer.clip import clip_triangles, guard_band
from renderer.errors import LimitError, RenderCancelled, SceneError
from renderer.geometry import gather_geometry, to_clip
from renderer.lighting import headlight
from renderer.rasterize import painter_order, rasterize, setup_triangles
from renderer.scene import Scene
from renderer.settings import Limits, RenderSettings, check_limits
from renderer.shading import Shader
from renderer.wireframe import wireframe_pixels

BAND_PIXELS = 1 << 20
"""Pixels rasterized and shaded at once (at the supersampled resolution)."""


@dataclass
class RenderResult:
    """A rendered frame (H × W, row 0 at the top).

    Attributes:
        color: (H, W, 4) float32 linear RGBA, premultiplied by alpha (alpha = coverage).
        depth: (H, W) float32 distance along the viewing axis, +inf where nothing was hit.
        normals: (H, W, 3) float32 world-space unit normals, 0 where nothing was hit.
        labels: (H, W) int32 draw-item label (glTF node index + 1), 0 where nothing was hit.
        triangle_ids: (H, W) int32 index of the visible triangle in the scene's triangle list
            (draw items in node order), -1 where nothing was hit.
        stats: ``triangles``, ``pixels``, ``timings_ms`` per stage, ``warnings``.
    """

    color: np.ndarray
    depth: np.ndarray
    normals: np.ndarray
    labels: np.ndarray
    triangle_ids: np.ndarray
    stats: dict = field(default_factory=dict)


def render(
    scene: Scene,
    settings: RenderSettings,
    limits: Limits | None = None,
    *,
    cancel: Callable[[], bool] | None = None,
    progress: Callable[[float], None] | None = None,
) -> RenderResult:
    """Renders ``scene`` with ``settings``.

    Args:
        scene: the scene.
        settings: validated render settings.
        limits: configured limits (checked before any work; defaults to ``Limits()``).
        cancel: polled between bands and chunks; a True answer raises RenderCancelled.
        progress: called with the fraction of rows done, in [0, 1].

    Raises:
        SettingsError, SceneError: bad camera settings, an empty scene, non-finite positions.
        LimitError: a setting or the triangle count over ``limits``.
        RenderCancelled: ``cancel()`` returned True.
    """
    timings: dict[str, float] = {}
    clock = time.perf_counter()

    def lap(name: str) -> None:
        nonlocal clock
        now = time.perf_counter()
        timings[name] = round((now - clock) * 1000.0, 3)
        clock = now

    limits = limits or Limits()
    check_limits(settings, limits)
    scene = scene.select_scene(settings.scene)
    geometry = gather_geometry(scene)
    if geometry.triangle_count > limits.max_triangles:
        raise LimitError(["scene"], f"{geometry.triangle_count} triangles > "
                                    f"{limits.max_triangles}")
    if geometry.triangle_count == 0:
        raise SceneError(["scene"], "the scene has no triangles to draw")
    camera = resolve_camera(scene, settings)
    lights = scene.world_lights()
    if not lights and settings.headlight:
        lights = [headlight(camera.forward)]
    lap("setup")

    s = settings.samples_per_axis
    width, height = settings.width * s, settings.height * s
    clip = to_clip(geometry.positions, camera.view, camera.projection)
    tris = clip_triangles(clip, geometry.faces, guard_band(width, height),
                          far=bool(np.isfinite(camera.zfar)))
    lap("transform_clip")
    cull = None
    if settings.cull_backfaces:
        double_sided = np.array([it.material.double_sided for it in geometry.items], bool)
        cull = ~double_sided[geometry.face_item]
    perspective = camera.kind == "perspective"
    setup = setup_triangles(tris, width, height, perspective, cull,
                            ortho_z=(camera.projection[2, 2], camera.projection[2, 3]))
    painter = settings.visibility == "painter"
    if painter:
        view_z = -(geometry.positions @ camera.view[2, :3] + camera.view[2, 3])
        setup.order = painter_order(setup, view_z[geometry.faces].max(axis=1))
    shader = Shader(geometry, lights, camera, settings)
    lap("triangle_setup")

    color = np.zeros((height * width, 4), np.float32)
    depth = np.full(height * width, np.inf, np.float32)
    normals = np.zeros((height * width, 3), np.float32)
    triangle_ids = np.full(height * width, -1, np.int32)
    band_rows = max(1, BAND_PIXELS // width)
    raster_ms = shade_ms = 0.0
    for y0 in range(0, height, band_rows):
        if cancel is not None and cancel():
            raise RenderCancelled()
        y1 = min(height, y0 + band_rows)
        t0 = time.perf_counter()
        vis = rasterize(
            setup, y0, y1, painter=painter,
            perspective_correct=settings.interpolation == "perspective",
            derivatives=False, cancel=cancel,
        )
        t1 = time.perf_counter()
        shaded = shader.shade(vis)
        keep = shaded.keep
        pixel = vis.pixel[keep] + y0 * width
        color[pixel] = shaded.rgba[:, keep].T
        depth[pixel] = vis.depth[keep]
        normals[pixel] = shaded.normals[:, keep].T
        triangle_ids[pixel] = vis.triangle[keep]
        raster_ms += (t1 - t0) * 1000.0
        shade_ms += (time.perf_counter() - t1) * 1000.0
        if progress is not None:
            progress(y1 / height)
    if settings.shading == "wireframe":
        _draw_wireframe(setup, shader, depth, color)
    timings["rasterize"] = round(raster_ms, 3)
    timings["shade"] = round(shade_ms, 3)
    clock = time.perf_counter()

    item_label = np.array([it.label for it in geometry.items], np.int32)
    covered = triangle_ids >= 0
    labels = np.zeros(height * width, np.int32)
    labels[covered] = item_label[geometry.face_item[triangle_ids[covered]]]

    background = _background(settings)
    color = color + (1.0 - color[:, 3:4]) * background
    color = color.reshape(height, width, 4)
    depth = depth.reshape(height, width)
    normals = normals.reshape(height, width, 3)
    labels = labels.reshape(height, width)
    triangle_ids = triangle_ids.reshape(height, width)
    if s > 1:
        color, depth, normals, labels, triangle_ids = _resolve_samples(
            s, color, depth, normals, labels, triangle_ids)
    lap("resolve")
    return RenderResult(
        color=np.ascontiguousarray(color, np.float32), depth=depth, normals=normals,
        labels=labels, triangle_ids=triangle_ids,
        stats={"triangles": geometry.triangle_count, "pixels": settings.width * settings.height,
               "timings_ms": timings, "warnings": list(scene.warnings)},
    )


def _draw_wireframe(setup, shader: Shader, depth: np.ndarray, color: np.ndarray) -> None:  # noqa: ANN001
    """Replaces the colour with the visible triangle edges, in each triangle's base colour."""
    pixel, raster = wireframe_pixels(setup, depth)
    item = shader.geometry.face_item[setup.source[raster]]
    color[:] = 0.0
    color[pixel, :3] = shader.table.base[:3, item].T
    color[pixel, 3] = 1.0


def _background(settings: RenderSettings) -> np.ndarray:
    """(4,) premultiplied linear background colour."""
    if isinstance(settings.background, str):
        return np.zeros(4, np.float32)
    bg = np.asarray(settings.background, np.float32)
    return np.concatenate([bg[:3] * bg[3], bg[3:]])


def _resolve_samples(s: int, color: np.ndarray, depth: np.ndarray, normals: np.ndarray,
                     labels: np.ndarray, triangle_ids: np.ndarray) -> tuple[np.ndarray, ...]:
    """Box-filter s × s supersamples per pixel; depth, normals, labels and triangle ids come from
    each pixel's nearest sample."""
    h, w = depth.shape[0] // s, depth.shape[1] // s

    def blocks(a: np.ndarray) -> np.ndarray:
        rest = a.shape[2:]
        return a.reshape(h, s, w, s, *rest).swapaxes(1, 2).reshape(h, w, s * s, *rest)

    out_color = blocks(color).mean(axis=2, dtype=np.float64).astype(np.float32)
    d = blocks(depth)
    nearest = np.argmin(d, axis=2)[..., None]
    out_depth = np.take_along_axis(d, nearest, axis=2)[..., 0]
    out_normals = np.take_along_axis(blocks(normals), nearest[..., None], axis=2)[:, :, 0]
    out_labels = np.take_along_axis(blocks(labels), nearest, axis=2)[..., 0]
    out_ids = np.take_along_axis(blocks(triangle_ids), nearest, axis=2)[..., 0]
    return out_color, out_depth, out_normals, out_labels, out_ids

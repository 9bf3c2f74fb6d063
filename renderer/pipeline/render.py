"""The pipeline, end to end: scene + settings → colour, depth, normals, labels.

transform → clip → set up → (per band of rows: rasterize → shade) → resolve supersamples.
Bands bound the memory of a frame: the rasterizer's and the shader's temporaries scale with a
band's pixels, never with the whole frame.
"""

from __future__ import annotations

import mmap
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from renderer.errors import LimitError, RenderCancelled, SceneError
from renderer.pipeline.camera import ViewCamera, resolve_camera
from renderer.pipeline.clip import clip_triangles, guard_band
from renderer.pipeline.geometry import gather_geometry, to_clip
from renderer.pipeline.rasterize import (
    EMPTY,
    RasterSetup,
    Visibility,
    painter_order,
    rasterize,
    setup_triangles,
)
from renderer.scene.model import Scene
from renderer.settings import Limits, RenderSettings, check_limits
from renderer.shading.environment import (
    EnvironmentMap,
    environment_background,
    environment_from_settings,
)
from renderer.shading.lighting import headlight
from renderer.shading.shader import ShadedPixels, Shader

BAND_PIXELS = 1 << 20
"""Pixels rasterized and shaded at once (at the supersampled resolution)."""
MAX_PEEL_LAYERS = 8
"""Layers peeled behind masked-out (alphaMode "mask") fragments, at most."""
MAX_BLEND_LAYERS = 4
"""Blended layers composited in front of the opaque surface, at most."""
PARALLEL_MIN_PIXELS = 1 << 18
"""Frames smaller than this are drawn by one process whatever ``threads`` says."""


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
    threads: int = 1,
) -> RenderResult:
    """Renders ``scene`` with ``settings``.

    Args:
        scene: the scene.
        settings: validated render settings.
        limits: configured limits (checked before any work; defaults to ``Limits()``).
        cancel: polled between bands and chunks; a True answer raises RenderCancelled.
        progress: called with the fraction of rows done, in [0, 1].
        threads: processes drawing bands of rows at once (forked, writing into shared
            memory; 1 draws in this process). Only where ``fork`` exists.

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
        raise LimitError(["scene"], f"{geometry.triangle_count} triangles > {limits.max_triangles}")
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
    tris = clip_triangles(
        clip, geometry.faces, guard_band(width, height), far=bool(np.isfinite(camera.zfar))
    )
    lap("transform_clip")
    cull = None
    if settings.cull_backfaces:
        double_sided = np.array([it.material.double_sided for it in geometry.items], bool)
        cull = ~double_sided[geometry.face_item]
    perspective = camera.kind == "perspective"
    setup = setup_triangles(
        tris,
        width,
        height,
        perspective,
        cull,
        ortho_z=(camera.projection[2, 2], camera.projection[2, 3]),
    )
    painter = settings.visibility == "painter"
    if painter:
        view_z = -(geometry.positions @ camera.view[2, :3] + camera.view[2, 3])
        setup.order = painter_order(setup, view_z[geometry.faces].max(axis=1))
    environment = None
    if settings.environment is not None:
        environment = environment_from_settings(
            settings.environment, max_pixels=limits.max_texture_pixels
        )
    shader = Shader(geometry, lights, camera, settings, limits.max_texture_pixels, environment)
    lap("triangle_setup")

    background = _background(settings)
    if width * height < PARALLEL_MIN_PIXELS:
        threads = 1  # forking costs more than it saves on small frames
    frame = Frame.allocate(width, height, background, shared=threads > 1)
    band_rows = max(1, BAND_PIXELS // width)
    if threads > 1:  # interleaved bands, several per process, balance the processes' work
        band_rows = max(1, min(band_rows, -(-height // (threads * 8))))
    bands = [(y0, min(height, y0 + band_rows)) for y0 in range(0, height, band_rows)]

    blend_items = shader.table.blend
    blend = blend_items[geometry.face_item[setup.source]] if not painter else None
    has_blend = blend is not None and bool(blend.any())
    opaque = ~blend if has_blend else None
    perspective_correct = settings.interpolation == "perspective"

    def draw(my_bands: list[tuple[int, int]], report: bool) -> tuple[float, float]:
        raster_ms = shade_ms = 0.0
        for y0, y1 in my_bands:
            if cancel is not None and cancel():
                raise RenderCancelled()
            t0 = time.perf_counter()
            opaque_key = None if painter else np.full((y1 - y0) * width, EMPTY, np.uint64)
            after = None
            # Opaque and masked surfaces; pixels a mask discards peel to the layer behind.
            for _layer in range(MAX_PEEL_LAYERS):
                vis = rasterize(
                    setup,
                    y0,
                    y1,
                    painter=painter,
                    perspective_correct=perspective_correct,
                    derivatives=shader.needs_derivatives,
                    cancel=cancel,
                    include=opaque,
                    after=after,
                )
                t1 = time.perf_counter()
                shaded = shader.shade(vis)
                frame.write(vis, shaded, background)
                raster_ms += (t1 - t0) * 1000.0
                t0 = time.perf_counter()
                shade_ms += (t0 - t1) * 1000.0
                if painter:
                    break
                opaque_key[vis.pixel[shaded.keep]] = vis.key[shaded.keep]
                discarded = ~shaded.keep
                if not discarded.any():
                    break
                after = np.full((y1 - y0) * width, EMPTY, np.uint64)
                after[vis.pixel[discarded]] = vis.key[discarded]
            if has_blend:
                t0 = time.perf_counter()
                _draw_translucent(
                    setup, shader, frame, y0, y1, blend, opaque_key, perspective_correct, cancel
                )
                shade_ms += (time.perf_counter() - t0) * 1000.0
            if settings.background == "environment" and environment is not None:
                frame.environment_background(
                    y0, y1, camera, environment, settings.environment.intensity
                )
            if report and progress is not None:
                progress(y1 / height)
        return raster_ms, shade_ms

    if threads > 1 and len(bands) > 1:
        raster_ms, shade_ms = _draw_forked(draw, bands, threads)
    else:
        raster_ms, shade_ms = draw(bands, True)
    color, depth, normals, triangle_ids = frame.color, frame.depth, frame.normals, frame.ids
    shader.finish(setup, depth, color, background)  # the mode's pass over the frame
    timings["rasterize"] = round(raster_ms, 3)
    timings["shade"] = round(shade_ms, 3)
    clock = time.perf_counter()

    item_label = np.array([it.label for it in geometry.items], np.int32)
    covered = triangle_ids >= 0
    labels = np.zeros(height * width, np.int32)
    labels[covered] = item_label[geometry.face_item[triangle_ids[covered]]]

    color = np.ascontiguousarray(color.T).reshape(height, width, 4)
    depth, triangle_ids = depth.copy(), triangle_ids.copy()
    depth = depth.reshape(height, width)
    normals = np.ascontiguousarray(normals.T).reshape(height, width, 3)
    labels = labels.reshape(height, width)
    triangle_ids = triangle_ids.reshape(height, width)
    if s > 1:
        color, depth, normals, labels, triangle_ids = _resolve_samples(
            s, color, depth, normals, labels, triangle_ids
        )
    lap("resolve")
    return RenderResult(
        color=np.ascontiguousarray(color, np.float32),
        depth=depth,
        normals=normals,
        labels=labels,
        triangle_ids=triangle_ids,
        stats={
            "triangles": geometry.triangle_count,
            "pixels": settings.width * settings.height,
            "timings_ms": timings,
            "warnings": list(scene.warnings),
        },
    )


@dataclass
class Frame:
    """The frame buffers, structure of arrays over the H·W pixels (row-major).

    Attributes:
        color: (4, H·W) float32 premultiplied linear RGBA, initialised to the background.
        depth: (H·W,) float32 view depth, +inf where empty.
        normals: (3, H·W) float32 world normals, 0 where empty.
        ids: (H·W,) int32 visible source triangle, -1 where empty.
    """

    color: np.ndarray
    depth: np.ndarray
    normals: np.ndarray
    ids: np.ndarray
    width: int

    @classmethod
    def allocate(cls, width: int, height: int, background: np.ndarray, shared: bool) -> Frame:
        n = width * height
        sizes = [(4, n, np.float32), (1, n, np.float32), (3, n, np.float32), (1, n, np.int32)]
        arrays = []
        for rows, count, dtype in sizes:
            nbytes = rows * count * np.dtype(dtype).itemsize
            if shared:  # an anonymous shared mapping survives fork: children write into it
                buf = mmap.mmap(-1, max(nbytes, 1))
                arrays.append(np.frombuffer(buf, dtype, rows * count).reshape(rows, count))
            else:
                arrays.append(np.empty((rows, count), dtype))
        color, depth, normals, ids = arrays
        color[:] = background[:, None]
        depth[:] = np.inf
        normals[:] = 0.0
        ids[:] = -1
        return cls(color, depth[0], normals, ids[0], width)

    def write(self, vis: Visibility, shaded: ShadedPixels, background: np.ndarray) -> None:
        """Composites one band's shaded pixels over the background."""
        keep = shaded.keep
        pixel = vis.pixel[keep] + vis.y0 * self.width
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
        start, stop = y0 * self.width, y1 * self.width
        alpha = self.color[3, start:stop]
        empty = np.flatnonzero(alpha < 1.0)
        if empty.size == 0:
            return
        pixel = empty + start
        height = self.depth.size // self.width
        px = (pixel % self.width + 0.5) / self.width * 2.0 - 1.0
        py = 1.0 - (pixel // self.width + 0.5) / height * 2.0
        inv = np.linalg.inv(camera.projection @ camera.view)
        if camera.kind == "orthographic":
            dirs = np.broadcast_to(camera.forward, (empty.size, 3))
        else:
            ndc = np.stack([px, py, np.ones_like(px), np.ones_like(px)], axis=1)
            far = ndc @ inv.T
            far = far[:, :3] / far[:, 3:4]
            dirs = far - camera.eye
        radiance = environment_background(env, dirs, intensity).T
        a = alpha[empty]
        self.color[:3, pixel] = self.color[:3, pixel] * (a > 0) + (1.0 - a) * radiance
        self.color[3, pixel] = 1.0


def _draw_translucent(
    setup: RasterSetup,
    shader: Shader,
    frame: Frame,
    y0: int,
    y1: int,
    blend: np.ndarray,
    opaque_key: np.ndarray,
    perspective_correct: bool,
    cancel: Callable[[], bool] | None,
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
        q = p + y0 * width
        under = frame.color[:, q]
        frame.color[:, q] = acc[:, p] + (1.0 - acc[3, p]) * under


CHILD_CANCELLED = 3


def _draw_forked(
    draw: Callable[[list[tuple[int, int]], bool], tuple[float, float]],
    bands: list[tuple[int, int]],
    threads: int,
) -> tuple[float, float]:
    """Runs ``draw`` on interleaved subsets of the bands in ``threads`` processes (this one
    and forked children that write into the shared frame)."""
    children = []
    for worker in range(1, threads):
        pid = os.fork()
        if pid == 0:  # child: draw, then leave without running any of the parent's cleanup
            code = 1
            try:
                draw(bands[worker::threads], False)
                code = 0
            except RenderCancelled:
                code = CHILD_CANCELLED
            finally:
                os._exit(code)
        children.append(pid)
    try:
        result = draw(bands[0::threads], True)
    finally:
        codes = [os.waitstatus_to_exitcode(os.waitpid(pid, 0)[1]) for pid in children]
    if any(c == CHILD_CANCELLED for c in codes):
        raise RenderCancelled()
    if any(c != 0 for c in codes):
        raise RuntimeError(f"a band process failed (exit codes {codes})")
    return result


def _background(settings: RenderSettings) -> np.ndarray:
    """(4,) premultiplied linear background colour."""
    if isinstance(settings.background, str):
        return np.zeros(4, np.float32)
    bg = np.asarray(settings.background, np.float32)
    return np.concatenate([bg[:3] * bg[3], bg[3:]])


def _resolve_samples(
    s: int,
    color: np.ndarray,
    depth: np.ndarray,
    normals: np.ndarray,
    labels: np.ndarray,
    triangle_ids: np.ndarray,
) -> tuple[np.ndarray, ...]:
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

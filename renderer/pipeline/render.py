"""The pipeline, end to end: scene + settings → colour, depth, normals, labels.

:func:`render` is the orchestration only, one named call per stage: set up (scene, geometry,
camera, lights) → transform and clip → triangle setup (and the frame's shader) → draw the
bands (per band of rows: rasterize → shade → composite, :mod:`renderer.pipeline.bands`) → the
shading mode's frame pass → resolve supersamples (:mod:`renderer.pipeline.resolve`). The hot
stages run as numba kernels or the numpy reference (:mod:`renderer.kernels`).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from renderer.errors import LimitError, SceneError
from renderer.kernels import (
    KERNEL_LOCK,
    kernel_threads,
    prefers_serial,
    resolve_kernels,
    serial_kernels,
    using_kernels,
)
from renderer.pipeline.bands import BandDrawer, band_ranges
from renderer.pipeline.camera import ViewCamera, resolve_camera
from renderer.pipeline.clip import ClippedTriangles, clip_world_triangles, guard_band
from renderer.pipeline.composite import Frame, background_color
from renderer.pipeline.geometry import WorldGeometry
from renderer.pipeline.hidden_surface import bsp_paint_list, newell_paint_list
from renderer.pipeline.lines import expand_lines_and_points
from renderer.pipeline.outlines import draw_outlines
from renderer.pipeline.prepared import PREPARED_SCENES, PreparedScene
from renderer.pipeline.rasterize import RasterSetup, painter_order, setup_triangles
from renderer.pipeline.resolve import resolve_frame
from renderer.pipeline.transmission import draw_transmission, transmissive_raster
from renderer.pipeline.wireframe import wireframe_margin
from renderer.scene.model import Scene, WorldLight
from renderer.settings import Limits, RenderSettings, check_limits
from renderer.shading.environment import (
    EnvironmentMap,
    default_environment,
    environment_from_settings,
)
from renderer.shading.fused import Memo
from renderer.shading.lighting import headlight
from renderer.shading.pbr import (
    PBR_HEADLIGHT_LUX,
    draws_pbr,
    resolved_tone_mapping,
    wants_headlight,
)
from renderer.shading.shader import Shader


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
    threads: int | None = None,
    kernels: str | None = None,
    rows: tuple[int, int] | None = None,
) -> RenderResult:
    """Renders ``scene`` with ``settings`` (the whole frame, or the output rows ``rows``).

    Args:
        scene: the scene.
        settings: validated render settings.
        limits: configured limits (checked before any work; defaults to ``Limits()``).
        cancel: polled between bands and chunks; a True answer raises RenderCancelled.
        progress: called with the fraction of rows done, in [0, 1].
        threads: numba threads the kernels use for this render (None: the process's
            setting, every core unless renderer.kernels.set_kernel_threads said otherwise).
            With one thread, or a frame of at most renderer.kernels.SERIAL_FRAME_PIXELS
            (supersampled) pixels and no shadows, the kernels' serial twins run on the calling
            thread (the same values, none of the parallel launches); otherwise the vertex and
            setup kernels run theirs when given few vertices or triangles.
        kernels: ``numba`` (compiled kernels) or ``numpy`` (the reference); None reads
            ``$RENDER_KERNELS`` (see renderer.kernels).
        rows: output rows [y0, y1) to render: a tile of the frame (sort-first). The result
            holds those rows only ((y1 − y0, W) images) and is bit for bit those rows of the
            whole frame's render: camera, shadow maps, environment, supersampling grid, guard
            band and wireframe lines are the whole frame's, and only the triangles whose screen
            box overlaps the rows are set up and rasterized. renderer.tiles splits a frame
            into such tiles and stitches them.

    Raises:
        SettingsError, SceneError: bad camera settings, an empty scene, non-finite positions.
        LimitError: a setting or the triangle count over ``limits``.
        RenderCancelled: ``cancel()`` returned True.
        ValueError: ``rows`` not within the frame's height, or empty.
    """
    limits = limits or Limits()
    if rows is not None and not 0 <= rows[0] < rows[1] <= settings.height:
        raise ValueError(f"rows {rows} are not rows of a frame {settings.height} rows high")
    with KERNEL_LOCK, using_kernels(kernels) as chosen:
        serial = None
        if chosen == "numba":
            pixels = settings.width * settings.height * settings.samples
            serial = prefers_serial(pixels, threads, shadows=settings.shadows) or None
        with serial_kernels(serial):
            if rows is not None and reads_across_rows(scene, settings):
                whole = _render(scene, settings, limits, cancel, progress, threads, chosen)
                return crop_rows(whole, rows)
            return _render(scene, settings, limits, cancel, progress, threads, chosen, rows)


FRAME_WIDE_VISIBILITY = ("newell", "warnock", "watkins", "bsp")
"""Visibility modes whose decisions in a tile's rows may depend on triangles outside them (the
depth sort's splits, the area subdivision's windows): a tile of them is cut from the frame."""


def reads_across_rows(scene: Scene, settings: RenderSettings) -> bool:
    """Whether a tile of rows cannot be drawn on its own bit for bit: the outlines (read
    neighbouring rows), the transmission pass (reads wherever the refracted ray lands) and the
    frame-wide visibility modes. Such a tile is rendered whole and cut (correct, no faster)."""
    if settings.outlines is not None or settings.visibility in FRAME_WIDE_VISIBILITY:
        return True
    return any(bool(np.any(np.asarray(m.transmission) > 0)) for m in scene.materials)


def crop_rows(result: RenderResult, rows: tuple[int, int]) -> RenderResult:
    """The output rows [y0, y1) of a whole frame's ``result``."""
    y0, y1 = rows
    return RenderResult(
        color=np.ascontiguousarray(result.color[y0:y1]),
        depth=np.ascontiguousarray(result.depth[y0:y1]),
        normals=np.ascontiguousarray(result.normals[y0:y1]),
        labels=np.ascontiguousarray(result.labels[y0:y1]),
        triangle_ids=np.ascontiguousarray(result.triangle_ids[y0:y1]),
        stats={**result.stats, "pixels": result.color.shape[1] * (y1 - y0)},
    )


def _render(
    scene: Scene,
    settings: RenderSettings,
    limits: Limits,
    cancel: Callable[[], bool] | None,
    progress: Callable[[float], None] | None,
    threads: int | None,
    kernels: str,
    rows: tuple[int, int] | None = None,
) -> RenderResult:
    """:func:`render` with the kernels chosen: the stages in order."""
    laps = _Laps()
    prepared, geometry, camera, lights = prepare_frame(scene, settings, limits, kernels)
    scene = prepared.scene
    laps.lap("setup")

    s = settings.samples_per_axis
    width, height = settings.width * s, settings.height * s
    tris = transform_and_clip(geometry, camera, width, height, kernels)
    laps.lap("transform_clip")

    # The tile's rows at the supersampled resolution, and the rows drawn for it: a margin
    # more where the shading mode's frame pass reads around a pixel (the wireframe's lines).
    out_y0, out_y1 = rows if rows is not None else (0, settings.height)
    tile = (out_y0 * s, out_y1 * s)
    margin = wireframe_margin(settings) if settings.shading == "wireframe" else 0
    drawn = (max(0, tile[0] - margin), min(height, tile[1] + margin))
    # the tables of the prepared geometry are kept (lines and points expanded for this
    # camera are another geometry)
    memo = prepared.memo if geometry is prepared.geometry else None
    setup = set_up_triangles(
        tris, geometry, camera, settings, width, height, kernels, drawn, limits, memo
    )
    environment = environment_from_settings(
        settings.environment, max_pixels=limits.max_texture_pixels
    )
    ibl_environment = None
    if draws_pbr(geometry.materials, settings):  # PBR materials: the default is "neutral"
        ibl_environment = environment
        if environment is None and settings.environment is None:
            ibl_environment = default_environment()
    shader = Shader(
        geometry,
        lights,
        camera,
        settings,
        limits.max_texture_pixels,
        environment,
        ibl_environment,
        memo=memo,
    )
    laps.lap("triangle_setup")

    with kernel_threads(threads):
        frame, raster_ms, shade_ms = draw_bands(
            setup, shader, settings, camera, environment, kernels, cancel, progress, drawn
        )
    laps.record("rasterize", raster_ms)
    laps.record("shade", shade_ms)
    laps.restart()

    frame = frame.rows(*tile)
    color, depth, normals, labels, triangle_ids = resolve_frame(
        frame, geometry, s, width, tile[1] - tile[0], kernels
    )
    laps.lap("resolve")
    if settings.outlines is not None:
        with kernel_threads(threads):
            color = draw_outlines(color, depth, normals, labels, settings.outlines)
        laps.lap("outlines")
    return RenderResult(
        color=np.ascontiguousarray(color, np.float32),
        depth=depth,
        normals=normals,
        labels=labels,
        triangle_ids=triangle_ids,
        stats={
            "triangles": geometry.triangle_count,
            "pixels": settings.width * (out_y1 - out_y0),
            "timings_ms": laps.timings,
            "warnings": list(scene.warnings),
            "tone_mapping": resolved_tone_mapping(geometry.materials, settings),
            **({"visibility": setup.paint.stats} if setup.paint is not None else {}),
        },
    )


def set_up(
    scene: Scene, settings: RenderSettings, limits: Limits, kernels: str | None = None
) -> tuple[Scene, WorldGeometry, ViewCamera, list[WorldLight]]:
    """The scene to draw, its world geometry, the camera and the lights (with the headlight
    where the scene has none), the settings and the triangle count checked against ``limits``.
    """
    prepared, geometry, camera, lights = prepare_frame(scene, settings, limits, kernels)
    return prepared.scene, geometry, camera, lights


def prepare_frame(
    scene: Scene, settings: RenderSettings, limits: Limits, kernels: str | None = None
) -> tuple[PreparedScene, WorldGeometry, ViewCamera, list[WorldLight]]:
    """:func:`set_up` with the prepared scene (renderer.pipeline.prepared: kept across
    frames) in place of the scene drawn."""
    check_limits(settings, limits)
    prepared = PREPARED_SCENES.prepare(scene, settings, resolve_kernels(kernels))
    geometry = prepared.geometry
    # a segment or point is drawn as two triangles
    drawn = geometry.triangle_count + 2 * (geometry.segments.shape[0] + geometry.points.size)
    if drawn > limits.max_triangles:
        raise LimitError(["scene"], f"{drawn} triangles > {limits.max_triangles}")
    if drawn == 0:
        raise SceneError(["scene"], "the scene has no triangles, lines or points to draw")
    cam = settings.camera
    camera = prepared.memo(
        ("camera", settings.width, settings.height, None if cam is None else cam.model_dump_json()),
        lambda: resolve_camera(prepared.scene, settings),
    )
    geometry = expand_lines_and_points(
        geometry, camera, settings.width, settings.height, settings.line_width, settings.point_size
    )
    if geometry.triangle_count == 0:
        raise SceneError(["scene"], "the scene's lines and points are all behind the camera")
    lights = list(prepared.lights)
    if not lights and wants_headlight(geometry.materials, settings):
        pbr = draws_pbr(geometry.materials, settings)
        lights = [headlight(camera.forward, PBR_HEADLIGHT_LUX if pbr else 1.0)]
    return prepared, geometry, camera, lights


def transform_and_clip(
    geometry: WorldGeometry, camera: ViewCamera, width: int, height: int, kernels: str
) -> ClippedTriangles:
    """The triangles in clip space, clipped to near, far and the guard band."""
    return clip_world_triangles(
        geometry.positions,
        geometry.faces,
        camera.view,
        camera.projection,
        guard_band(width, height),
        far=bool(np.isfinite(camera.zfar)),
        kernels=kernels,
    )


def set_up_triangles(
    tris: ClippedTriangles,
    geometry: WorldGeometry,
    camera: ViewCamera,
    settings: RenderSettings,
    width: int,
    height: int,
    kernels: str,
    rows: tuple[int, int] | None = None,
    limits: Limits | None = None,
    memo: Memo | None = None,
) -> RasterSetup:
    """The rasterizer's triangle setup: back faces culled where asked (not of double-sided
    materials), drawing order for the painter's algorithm, the paint list of the ``newell``
    and ``bsp`` modes; only the triangles overlapping ``rows`` (supersampled rows [y0, y1))
    when given. ``memo``: where the per-face culling flags of the geometry are kept across
    frames (renderer.pipeline.prepared), or None.

    Raises:
        LimitError: newell or bsp split the scene into more than
            ``limits.max_visibility_fragments`` fragments.
    """
    cull = None
    if settings.cull_backfaces:
        if memo is None:
            cull = single_sided_faces(geometry)
        else:
            cull = memo(("single_sided_faces",), lambda: single_sided_faces(geometry))
    setup = setup_triangles(
        tris,
        width,
        height,
        camera.kind == "perspective",
        cull,
        ortho_z=(camera.projection[2, 2], camera.projection[2, 3]),
        kernels=kernels,
        rows=rows,
    )
    if settings.visibility == "painter":
        view_z = -(geometry.positions @ camera.view[2, :3] + camera.view[2, 3])
        setup.order = painter_order(setup, view_z[geometry.faces].max(axis=1))
    setup.visibility = settings.visibility
    max_fragments = (limits or Limits()).max_visibility_fragments
    if settings.visibility == "newell":
        setup.paint = newell_paint_list(setup, max_fragments)
    elif settings.visibility == "bsp":
        if camera.kind == "perspective":
            eye = np.append(camera.eye, 1.0)
        else:  # the viewer is at infinity, against the viewing direction
            eye = np.append(-np.asarray(camera.forward, np.float64), 0.0)
        setup.paint = bsp_paint_list(setup, geometry.positions, geometry.faces, eye, max_fragments)
    return setup


def single_sided_faces(geometry: WorldGeometry) -> np.ndarray:
    """(T,) bool the triangles whose material is single-sided: culled when facing away."""
    double_sided = np.array([m.double_sided for m in geometry.materials], bool)
    return ~double_sided[geometry.face_material]


def draw_bands(
    setup: RasterSetup,
    shader: Shader,
    settings: RenderSettings,
    camera: ViewCamera,
    environment: EnvironmentMap | None,
    kernels: str,
    cancel: Callable[[], bool] | None,
    progress: Callable[[float], None] | None,
    rows: tuple[int, int] | None = None,
) -> tuple[Frame, float, float]:
    """The frame's rows [y0, y1) (supersampled; default all), band by band (rasterize → shade
    → composite), then the shading mode's pass over them; with the milliseconds spent
    rasterizing and shading."""
    width, height = setup.width, setup.height
    y0, y1 = rows if rows is not None else (0, height)
    background = background_color(settings)
    frame = Frame.allocate(width, y1 - y0, background, row0=y0, frame_height=height)
    behind = None
    if settings.background == "environment":
        if environment is None and settings.environment is None:
            environment = default_environment()  # unset: the neutral one, also behind
        if environment is not None:
            behind = (camera, environment, environment.intensity)
    transmissive = transmissive_raster(setup, shader.geometry, shader.table.transmissive)
    drawer = BandDrawer(
        setup,
        shader,
        frame,
        background,
        painter=settings.visibility != "zbuffer",
        rasterizer=settings.rasterizer,
        perspective_correct=settings.interpolation == "perspective",
        kernels=kernels,
        environment=behind,
        cancel=cancel,
        progress=progress,
        exclude=transmissive,
    )
    raster_ms, shade_ms = drawer(band_ranges(width, height, y0, y1))
    if transmissive is not None:  # over the finished frame behind
        t0 = time.perf_counter()
        lookup = None if environment is None else (environment, environment.intensity)
        draw_transmission(
            setup,
            shader,
            frame,
            transmissive,
            camera,
            lookup,
            background,
            settings.interpolation == "perspective",
            cancel,
            kernels,
        )
        shade_ms += (time.perf_counter() - t0) * 1000.0
    # the mode's pass over the frame's rows
    shader.finish(setup, frame.depth, frame.color, background, frame.row0)
    return frame, raster_ms, shade_ms


class _Laps:
    """Milliseconds per stage, for ``stats["timings_ms"]``."""

    def __init__(self) -> None:
        self.timings: dict[str, float] = {}
        self.clock = time.perf_counter()

    def lap(self, name: str) -> None:
        now = time.perf_counter()
        self.timings[name] = round((now - self.clock) * 1000.0, 3)
        self.clock = now

    def record(self, name: str, ms: float) -> None:
        self.timings[name] = round(ms, 3)

    def restart(self) -> None:
        self.clock = time.perf_counter()

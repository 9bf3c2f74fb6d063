"""One frame split into tiles of rows, rendered apart (sort-first) and stitched.

``render(scene, settings, rows=(y0, y1))`` renders the output rows [y0, y1) of the frame: each
tile sets up and rasterizes only the triangles whose screen box overlaps its rows, while
everything that depends on the whole frame (camera and automatic framing, shadow maps,
environment, supersampling grid, guard band, wireframe lines) is computed as for the whole
frame, so the stitched tiles are bit for bit the one-task render: colour, depth, normals,
labels, triangle ids, and so every encoded output.

Tiles are bands of whole rows: the rasterizer's parallel bins, its bands and the frame buffers
are rows, so a tile is the same code on fewer rows (no column clipping anywhere), and a tile's
images are contiguous rows of the frame's. The service splits big frames with these functions
(``RENDER_TILE_SPLIT_PIXELS``) and runs each tile as a task of its own.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from concurrent.futures import Executor

import numpy as np

from renderer.pipeline.render import RenderResult, render
from renderer.scene.model import Scene
from renderer.settings import Limits, RenderSettings, check_limits

TILES_PER_WORKER = 2
"""Tiles a split frame is cut into per worker by default (the service's ``RENDER_TILES`` 0):
rows differ in cost (a ground plane under an empty sky: the top tiles are nearly free), so with
one tile per worker the frame waits on the worker with the costly rows; with more, each worker
takes the next tile when it is free and the costs even out. Each tile repeats the frame-wide
work, though: the vertex transform and screen-box test of every triangle (sphere_1m at 4096²:
~315 ms of one core per tile, against ~3 ms for the 2k-triangle plane), shadow maps. Two per
worker balance the plane's frame without doubling the sphere's fixed work twice over."""

TILE_ROW_ALIGN = 16
"""Tiles start on multiples of these output rows where the frame is tall enough (the
rasterizer's parallel bins are 16 rows: a tile edge splits none of them)."""


def split_rows(height: int, tiles: int) -> list[tuple[int, int]]:
    """``tiles`` bands of output rows [y0, y1) covering ``height`` rows, as equal as the
    alignment allows (fewer when the frame has fewer rows than tiles); in order, no gaps."""
    tiles = max(1, min(tiles, height))
    align = TILE_ROW_ALIGN if height >= tiles * TILE_ROW_ALIGN else 1
    cuts = [0]
    for k in range(1, tiles):
        cut = round(height * k / tiles / align) * align
        if cuts[-1] < cut < height:
            cuts.append(cut)
    cuts.append(height)
    return list(zip(cuts[:-1], cuts[1:], strict=True))


def stitch_results(tiles: Sequence[RenderResult]) -> RenderResult:
    """The frame of its tiles (RenderResults of consecutive rows, top first): every image
    concatenated along the rows; stats: the triangles and warnings of the first tile, the
    pixels summed, ``timings_ms`` per stage the largest tile's (the tiles ran side by side)
    and ``tiles`` the number of tiles."""
    if not tiles:
        raise ValueError("no tiles to stitch")
    first = tiles[0]
    timings: dict[str, float] = {}
    for tile in tiles:
        for stage, ms in tile.stats.get("timings_ms", {}).items():
            timings[stage] = max(timings.get(stage, 0.0), ms)
    return RenderResult(
        color=np.concatenate([t.color for t in tiles]),
        depth=np.concatenate([t.depth for t in tiles]),
        normals=np.concatenate([t.normals for t in tiles]),
        labels=np.concatenate([t.labels for t in tiles]),
        triangle_ids=np.concatenate([t.triangle_ids for t in tiles]),
        stats={
            "triangles": first.stats.get("triangles", 0),
            "pixels": sum(int(t.stats.get("pixels", t.depth.size)) for t in tiles),
            "timings_ms": timings,
            "warnings": list(first.stats.get("warnings", [])),
            "tone_mapping": first.stats.get("tone_mapping", "none"),
            "tiles": len(tiles),
        },
    )


def render_tiled(
    scene: Scene,
    settings: RenderSettings,
    tiles: int,
    limits: Limits | None = None,
    *,
    executor: Executor | None = None,
    threads: int | None = None,
    cancel: Callable[[], bool] | None = None,
) -> RenderResult:
    """The frame rendered as ``tiles`` tiles of rows (split_rows) and stitched: the same
    result as ``render(scene, settings)``.

    Args:
        executor: runs the tiles side by side (e.g. a ProcessPoolExecutor: the scene is sent
            to each worker); None renders them one after the other in this process.
        threads: kernel threads of each tile's render.
        cancel: polled by each tile's render (in this process only).

    Raises:
        what render raises; the limits are checked once, for the whole frame, before any tile.
    """
    limits = limits or Limits()
    check_limits(settings, limits)
    bands = split_rows(settings.height, tiles)
    if executor is None:
        parts = [
            render(scene, settings, limits, rows=rows, threads=threads, cancel=cancel)
            for rows in bands
        ]
    else:
        futures = [
            executor.submit(render, scene, settings, limits, rows=rows, threads=threads)
            for rows in bands
        ]
        parts = [f.result() for f in futures]
    return stitch_results(parts)

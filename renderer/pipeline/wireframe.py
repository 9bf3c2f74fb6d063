"""Wireframe: every triangle edge drawn as a 1-pixel line (DDA: one sample per pixel centre
along the major axis), hidden-line removed against the frame's z-buffer.

Pieces of clipped triangles draw only the parts of the source triangle's edges, never the cut.
"""

from __future__ import annotations

import numpy as np

from renderer.pipeline.rasterize import RasterSetup

EDGE_SAMPLES_PER_CHUNK = 1 << 18
DEPTH_TOLERANCE = 1e-3
"""Relative depth slack: a line on the visible surface must pass the depth test."""


def wireframe_pixels(
    setup: RasterSetup, depth: np.ndarray, y0: int = 0, y1: int | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """The pixels of rows [y0, y1) on a visible edge.

    Args:
        setup: the frame's triangle setup.
        depth: (H × W,) float32 z-buffer of the frame (view depth, +inf where empty).

    Returns:
        (pixel (M,) int64 flat indices into the frame, raster triangle (M,) int64), one entry
        per pixel (the nearest edge sample wins).
    """
    width, height = setup.width, setup.height
    y1 = height if y1 is None else y1
    a_idx, b_idx = np.array([0, 1, 2]), np.array([1, 2, 0])
    # An edge u-v lies on a source edge when both ends have a zero barycentric in common
    # (always so for unclipped triangles).
    on_source = np.ones((len(setup), 3), bool)
    pieces = np.flatnonzero(setup.piece >= 0)
    if pieces.size:
        bary = setup.bary[setup.piece[pieces]]
        on_source[pieces] = (
            (np.abs(bary[:, a_idx, :]) < 1e-6) & (np.abs(bary[:, b_idx, :]) < 1e-6)
        ).any(-1)
    tri, edge = np.nonzero(on_source)
    ia, ib = a_idx[edge], b_idx[edge]
    a = np.stack([setup.sx[ia, tri], setup.sy[ia, tri]], axis=1)
    b = np.stack([setup.sx[ib, tri], setup.sy[ib, tri]], axis=1)
    per_vertex = setup.inv_w if setup.perspective else setup.view_depth
    ka, kb = per_vertex[ia, tri], per_vertex[ib, tri]
    # DDA through pixel centres along each edge's major axis.
    major_x = np.abs(b[:, 0] - a[:, 0]) >= np.abs(b[:, 1] - a[:, 1])
    axis = np.where(major_x, 0, 1)
    rows = np.arange(tri.size)
    lo = np.minimum(a[rows, axis], b[rows, axis])
    hi = np.maximum(a[rows, axis], b[rows, axis])
    first_px = np.ceil(lo - 0.5).astype(np.int64)
    steps = np.maximum(np.floor(hi - 0.5).astype(np.int64) - first_px + 1, 0)
    best = np.full(width * (y1 - y0), np.inf, np.float32)
    owner = np.full(width * (y1 - y0), -1, np.int64)
    total = np.cumsum(steps)
    start = 0
    while start < steps.size:
        base = total[start - 1] if start else 0
        stop = max(start + 1, int(np.searchsorted(total, base + EDGE_SAMPLES_PER_CHUNK, "right")))
        n = steps[start:stop]
        e = np.repeat(np.arange(start, stop), n)
        local = np.arange(int(n.sum())) - np.repeat(np.cumsum(n) - n, n)
        centre = (first_px[e] + local).astype(np.float64) + 0.5
        ax_e = axis[e]
        span = b[e, ax_e] - a[e, ax_e]
        t = np.clip((centre - a[e, ax_e]) / np.where(span == 0, 1.0, span), 0.0, 1.0)
        other = a[e, 1 - ax_e] + t * (b[e, 1 - ax_e] - a[e, 1 - ax_e])
        # A line exactly on a pixel boundary goes to the pixel right of / below it.
        minor_px = np.floor(other + 1e-7).astype(np.int64)
        major_px = first_px[e] + local
        px = np.where(ax_e == 0, major_px, minor_px)
        py = np.where(ax_e == 0, minor_px, major_px)
        k = ka[e] + t * (kb[e] - ka[e])
        d = 1.0 / k if setup.perspective else k
        ok = (px >= 0) & (px < width) & (py >= y0) & (py < y1)
        px, py, d, e = px[ok], py[ok], d[ok], e[ok]
        pixel = (py - y0) * width + px
        frame = depth[py * width + px]
        visible = ~(d > frame * (1 + DEPTH_TOLERANCE) + 1e-6)
        pixel, d, e = pixel[visible], d[visible].astype(np.float32), e[visible]
        # Nearest sample per pixel, ties to the lowest edge: sort by (pixel, depth, edge).
        order = np.lexsort((e, d, pixel))
        pixel, d, e = pixel[order], d[order], e[order]
        keep = np.r_[True, pixel[1:] != pixel[:-1]]
        pixel, d, e = pixel[keep], d[keep], e[keep]
        better = d < best[pixel]
        best[pixel[better]] = d[better]
        owner[pixel[better]] = tri[e[better]]
        start = stop
    drawn = np.flatnonzero(owner >= 0)
    return drawn + y0 * width, owner[drawn]

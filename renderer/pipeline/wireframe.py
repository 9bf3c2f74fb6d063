"""Wireframe: every triangle edge drawn as an anti-aliased line of a width given in output
pixels, hidden lines removed against the frame's z-buffer (or shown, as an option).

Coverage is the area of each pixel a line of width ``w`` covers (a box filter): for a pixel
whose centre lies at distance ``d`` from the edge, the part of the pixel's square within
``w/2`` of the line's axis — the difference of two values of the CDF of the square projected
across the line (a trapezoid for a slanted line, ``clamp(w/2 + 1/2 − d, 0, min(1, w))`` for an
axis-aligned one). Summed across a row, a line at angle θ to it covers ``w / sin θ``,
whatever its sub-pixel position; near the ends the distance is to the segment (round caps).
Supersampled frames draw ``w × samples_per_axis`` sub-pixels wide, so that the resolved line
is ``w`` output pixels wide at any ``samples``. Where lines meet or cross, a pixel takes its
largest coverage.

A line is hidden where the z-buffer around its centre (the nearest point of the edge to the
pixel: the farthest of the four pixel centres about it) is nearer than the line: the surface
it lies on decides, never the surfaces a thick line spills onto.
Pieces of clipped triangles draw only the parts of the source triangle's edges, never the cut.
"""

from __future__ import annotations

import math

import numpy as np

from renderer.pipeline.rasterize import RasterSetup
from renderer.settings import RenderSettings

EDGE_SAMPLES_PER_CHUNK = 1 << 18
DEPTH_TOLERANCE = 1e-3
"""Relative depth slack: a line on the visible surface must pass the depth test."""


def _square_cdf(x: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """P(X ≤ x) for X the projection of a uniform point of a unit pixel onto a unit direction
    (c, s): the sum of uniforms of widths a = max(|c|, |s|) and b = min(|c|, |s|)."""
    b_safe = np.maximum(b, 1e-9)
    rising = (x + (a + b) / 2) ** 2 / (2 * a * b_safe)
    middle = (x + a / 2) / a
    falling = 1.0 - ((a + b) / 2 - x) ** 2 / (2 * a * b_safe)
    out = np.where(x <= -(a - b) / 2, rising, np.where(x < (a - b) / 2, middle, falling))
    out = np.where(x <= -(a + b) / 2, 0.0, np.where(x >= (a + b) / 2, 1.0, out))
    return np.clip(out, 0.0, 1.0)


def line_coverage(
    distance: np.ndarray, width: float, cos: np.ndarray | float = 1.0, sin: np.ndarray | float = 0.0
) -> np.ndarray:
    """The area of a pixel that a straight line of ``width`` covers, the pixel's centre at
    ``distance`` from the line's axis, the line along the unit direction (``cos``, ``sin``)."""
    c, s_ = np.abs(np.asarray(cos, np.float64)), np.abs(np.asarray(sin, np.float64))
    a, b = np.maximum(c, s_), np.minimum(c, s_)
    d = np.asarray(distance, np.float64)
    return _square_cdf(d + width / 2, a, b) - _square_cdf(d - width / 2, a, b)


def wireframe_margin(settings: RenderSettings) -> int:
    """Rows (supersampled) beyond a tile whose triangles and depth its lines depend on: a line
    reaches ``width / 2 + √½`` from its edge, an edge lies up to a pixel outside its
    triangle's box of pixel centres, and hidden-line removal reads the depth a pixel beyond."""
    width = settings.wireframe.line_width * settings.samples_per_axis
    return math.ceil(width / 2.0 + math.sqrt(0.5)) + 3


def wireframe_coverage(
    setup: RasterSetup,
    depth: np.ndarray,
    width: float = 1.0,
    hidden_removed: bool = True,
    row0: int = 0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The pixels the frame's edges cover, in rows [row0, row0 + H) of the frame.

    Args:
        setup: the frame's triangle setup (or a tile's: the triangles overlapping its rows).
        depth: (H × W,) float32 z-buffer of those rows (view depth, +inf where empty); the
            lines of rows within wireframe_margin of a tile's edge need the rows beyond it.
        width: line width in this frame's pixels.
        hidden_removed: drop lines behind the visible surfaces.
        row0: the frame row of the buffer's first row.

    Returns:
        (pixel (M,) int64 flat indices into the H × W rows, coverage (M,) float32 in (0, 1],
        raster triangle (M,) int64), one entry per pixel: its largest coverage (the nearest
        line on ties).
    """
    frame_w, frame_h = setup.width, setup.height
    row1 = row0 + depth.size // frame_w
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
    a = np.stack([setup.sx[ia, tri], setup.sy[ia, tri]], axis=1).astype(np.float64)
    b = np.stack([setup.sx[ib, tri], setup.sy[ib, tri]], axis=1).astype(np.float64)
    per_vertex = setup.inv_w if setup.perspective else setup.view_depth
    ka, kb = per_vertex[ia, tri].astype(np.float64), per_vertex[ib, tri].astype(np.float64)
    reach = width / 2.0 + math.sqrt(0.5)  # beyond this from the segment nothing is covered
    # Walk each edge's major axis one pixel centre at a time (reach beyond both ends, for
    # the caps), covering the minor pixels within reach of the line there.
    major_x = np.abs(b[:, 0] - a[:, 0]) >= np.abs(b[:, 1] - a[:, 1])
    axis = np.where(major_x, 0, 1)
    rows = np.arange(tri.size)
    lo = np.minimum(a[rows, axis], b[rows, axis]) - reach
    hi = np.maximum(a[rows, axis], b[rows, axis]) + reach
    first_px = np.ceil(lo - 0.5).astype(np.int64)
    steps = np.maximum(np.floor(hi - 0.5).astype(np.int64) - first_px + 1, 0)
    across = 2 * math.ceil(reach * math.sqrt(2.0)) + 1  # minor pixels per step, slope ≤ 1
    best = np.zeros(depth.size, np.float32)
    best_d = np.full(depth.size, np.inf, np.float32)
    owner = np.full(depth.size, -1, np.int64)
    total = np.cumsum(steps) * across
    start = 0
    while start < steps.size:
        base = total[start - 1] if start else 0
        stop = max(start + 1, int(np.searchsorted(total, base + EDGE_SAMPLES_PER_CHUNK, "right")))
        n = steps[start:stop]
        e = np.repeat(np.arange(start, stop), n)
        local = np.arange(int(n.sum())) - np.repeat(np.cumsum(n) - n, n)
        major_px = first_px[e] + local
        ax_e = axis[e]
        a_major, a_minor = a[e, ax_e], a[e, 1 - ax_e]
        span = b[e, ax_e] - a_major
        slope = np.where(span == 0, 0.0, (b[e, 1 - ax_e] - a_minor) / np.where(span == 0, 1, span))
        minor_at = a_minor + (major_px + 0.5 - a_major) * slope  # the line's minor coordinate
        first_minor = np.floor(minor_at - reach * math.sqrt(2.0)).astype(np.int64)
        e = np.repeat(e, across)
        major_px = np.repeat(major_px, across)
        minor_px = np.repeat(first_minor, across) + np.tile(np.arange(across), n.sum())
        ax_e = axis[e]
        px = np.where(ax_e == 0, major_px, minor_px)
        py = np.where(ax_e == 0, minor_px, major_px)
        ok = (px >= 0) & (px < frame_w) & (py >= row0) & (py < row1)
        px, py, e = px[ok], py[ok], e[ok]
        # Distance from the pixel centre to the segment, and the segment's nearest point.
        ab = b[e] - a[e]
        length2 = np.einsum("ij,ij->i", ab, ab)
        centre = np.stack([px + 0.5, py + 0.5], axis=1)
        t = np.einsum("ij,ij->i", centre - a[e], ab) / np.where(length2 == 0, 1.0, length2)
        t = np.clip(t, 0.0, 1.0)
        nearest = a[e] + t[:, None] * ab
        length = np.sqrt(np.where(length2 == 0, 1.0, length2))
        coverage = line_coverage(
            np.linalg.norm(centre - nearest, axis=1), width, ab[:, 0] / length, ab[:, 1] / length
        )
        k = ka[e] + t * (kb[e] - ka[e])
        d = 1.0 / k if setup.perspective else k
        keep = coverage > 0
        if hidden_removed:
            # the farthest of the four pixel centres around the line's centre: a line on a
            # crease or a silhouette is seen if the surface behind it is, on either side
            x0 = np.floor(nearest[:, 0] - 0.5).astype(np.int64)
            y0 = np.floor(nearest[:, 1] - 0.5).astype(np.int64)
            surface = np.full(x0.shape, -np.inf, np.float32)
            for dx, dy in ((0, 0), (1, 0), (0, 1), (1, 1)):
                cx = np.clip(x0 + dx, 0, frame_w - 1)
                # (clipped to the buffer's rows: only in a tile's margin, never inside it)
                cy = np.clip(y0 + dy, max(0, row0), min(frame_h, row1) - 1) - row0
                surface = np.maximum(surface, depth[cy * frame_w + cx])
            keep &= ~(d > surface * (1 + DEPTH_TOLERANCE) + 1e-6)
        pixel = ((py - row0) * frame_w + px)[keep]
        coverage, d, e = coverage[keep].astype(np.float32), d[keep].astype(np.float32), e[keep]
        # Largest coverage per pixel, then the nearest line, then the lowest edge.
        order = np.lexsort((e, d, -coverage, pixel))
        pixel, coverage, d, e = pixel[order], coverage[order], d[order], e[order]
        first = np.ones(pixel.size, bool)  # (0,) when no line pixel is kept in this batch
        first[1:] = pixel[1:] != pixel[:-1]
        pixel, coverage, d, e = pixel[first], coverage[first], d[first], e[first]
        better = (coverage > best[pixel]) | ((coverage == best[pixel]) & (d < best_d[pixel]))
        best[pixel[better]] = coverage[better]
        best_d[pixel[better]] = d[better]
        owner[pixel[better]] = tri[e[better]]
        start = stop
    drawn = np.flatnonzero(owner >= 0)
    return drawn, best[drawn], owner[drawn]

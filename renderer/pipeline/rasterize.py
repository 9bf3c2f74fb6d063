"""Scan conversion and visibility: clipped triangles → a visibility buffer.

Setup follows llvmpipe: vertices are snapped to fixed point (8 sub-pixel bits), edge functions
are exact int64 expressions, and the top-left fill rule decides pixels on shared edges, so a
closed mesh covers every pixel centre inside it exactly once. Triangles are cut into *spans*
(their bounding box, or tiles of it for big triangles; tiles missed by an edge are rejected
before any pixel is tested), and spans are expanded into candidate pixels in bounded chunks:
whole-array operations over (candidates,) and no loop over pixels.

Visibility is resolved with one ``np.minimum.at`` per chunk on packed uint64 keys
``(depth key << 32) | triangle``: the bit patterns of non-negative float32 values order like the
values, so one pass gives the nearest depth and a deterministic tie break (lowest triangle).
The painter's algorithm uses ``np.maximum.at`` on ``(draw order << 32) | triangle``: the last
triangle drawn at a pixel wins, whatever its depth.

Pixel centres are at half-integers; row 0 is the top of the image.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from renderer.errors import RenderCancelled
from renderer.kernels import kernel_input, resolve_kernels
from renderer.pipeline import rasterize_kernels as rk
from renderer.pipeline.clip import ClippedTriangles

if TYPE_CHECKING:
    from renderer.pipeline.hidden_surface import PaintList

SUBPIXEL_BITS = 8
SUBPIXEL = 1 << SUBPIXEL_BITS
TILE = 32
"""Spans of big triangles are TILE × TILE pixels."""
CHUNK_CANDIDATES = 1 << 15
"""Candidate pixels expanded at once: small enough that the temporaries stay in cache."""
EMPTY = np.uint64(0xFFFFFFFFFFFFFFFF)
MAX_PEEL_LAYERS = 8
"""Layers peeled behind masked-out (alphaMode "mask") fragments, at most (the camera's bands
and the shadow maps)."""


@dataclass
class RasterSetup:
    """Per-triangle setup for a frame of ``width`` × ``height`` pixels (R raster triangles).

    Attributes:
        edge: (R, 9) int64: edge functions at the bounding box's first pixel centre (3),
            their per-pixel steps in x (3) and in y (3); top-left bias folded in.
        box: (R, 4) int64 inclusive pixel bounds x0, y0, x1, y1, clipped to the frame.
        depth_plane: (R, 3) float64 a, b, c of the screen-linear depth value
            ``a·dx + b·dy + c`` (dx, dy from the box's first pixel): 1/w for perspective
            (larger is nearer), NDC z for orthographic (smaller is nearer).
        sx, sy: (3, R) float64 unsnapped screen positions of the vertices, in pixels.
        inv_w: (3, R) float64 1/w per vertex (1 for orthographic).
        view_depth: (3, R) float64 distance along the viewing axis per vertex.
        source: (R,) int64 source triangle of each raster triangle.
        bary: (P, 3, 3) float32 vertex barycentrics in the source triangle of the P pieces of
            clipped triangles (rows in the raster vertex order); ``piece`` (R,) indexes it
            (-1 for unclipped triangles, whose vertices are the source's, 1 and 2 swapped for
            front faces).
        front: (R,) bool: counter-clockwise on screen in NDC (front-facing).
        lam_plane: (6, R) float64: screen-space barycentrics λ1 = a1·x + b1·y + c1 and
            λ2 = a2·x + b2·y + c2 at pixel coordinates (x, y), from the unsnapped vertices.
        order: (R,) int64 painter's draw order (0 is drawn first), or None.
        visibility: the visibility mode (renderer.settings.Visibility) the frame uses.
        paint: the paint list of the ``newell`` and ``bsp`` modes, or None.
        derived: arrays derived from the setup on first use (the sweep-line rasterizer's
            fixed-point vertex rows, the hidden-surface modes' nearness planes).
    """

    width: int
    height: int
    perspective: bool
    edge: np.ndarray
    box: np.ndarray
    depth_plane: np.ndarray
    sx: np.ndarray
    sy: np.ndarray
    inv_w: np.ndarray
    view_depth: np.ndarray
    source: np.ndarray
    bary: np.ndarray
    piece: np.ndarray
    front: np.ndarray
    lam_plane: np.ndarray
    order: np.ndarray | None = None
    visibility: str = "zbuffer"
    paint: PaintList | None = None
    derived: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.source.shape[0])

    @property
    def clipped(self) -> np.ndarray:
        """(R,) bool: the triangle is a piece of a clipped one."""
        return self.piece >= 0


@dataclass
class Visibility:
    """The visibility buffer of one band of rows, stored for covered pixels only (K of them).

    Attributes:
        y0, width, height: the band's first row and size in pixels.
        pixel: (K,) int64 flat pixel index within the band (row-major, ascending).
        raster: (K,) int64 raster triangle index (into the RasterSetup).
        triangle: (K,) int64 source triangle index (into the scene's triangle list).
        bary: (K, 3) float32 barycentrics in the source triangle: perspective-correct, or
            screen-space (affine) on request.
        depth: (K,) float32 distance along the viewing axis (always perspective-correct).
        dbary_dx, dbary_dy: (K, 3) float32 screen-space derivatives of ``bary`` per pixel,
            when asked for.
        front: (K,) bool whether the visible triangle faces the camera.
        key: (K,) uint64 the packed (depth, triangle) key that won each pixel (depth mode):
            the handle for peeling the next layer behind it.
    """

    y0: int
    width: int
    height: int
    pixel: np.ndarray
    raster: np.ndarray
    triangle: np.ndarray
    bary: np.ndarray
    depth: np.ndarray
    front: np.ndarray
    dbary_dx: np.ndarray | None = None
    dbary_dy: np.ndarray | None = None
    key: np.ndarray | None = None


def setup_triangles(
    tris: ClippedTriangles,
    width: int,
    height: int,
    perspective: bool,
    cull_back: np.ndarray | None = None,
    ortho_z: tuple[float, float] = (1.0, 0.0),
    kernels: str | None = None,
    rows: tuple[int, int] | None = None,
) -> RasterSetup:
    """Viewport transform, snapping, culling and edge setup.

    Per-vertex quantities are computed once per clip-space vertex, then gathered per corner
    into structure-of-arrays columns: no (triangles, 3, 4) copies.

    Args:
        tris: clipped triangles.
        width, height: the frame in pixels.
        perspective: True when w carries the view depth (perspective and pinhole cameras).
        cull_back: (T,) bool per source triangle: drop it when it faces away.
        ortho_z: (p22, p23) of an orthographic projection (z_ndc = p22·z + p23), to recover
            the view depth; unused for perspective.
        kernels: ``numba`` or ``numpy`` (see renderer.kernels); both give identical arrays.
        rows: [y0, y1) of the frame to set up for (sort-first tiles): only the triangles whose
            box overlaps these rows are kept, in the frame's order, and every kept triangle's
            arrays are those of the whole frame's setup (the frame's coordinates and box).

    Returns:
        The setup of the triangles that can cover a pixel centre (of ``rows``); zero-area
        (degenerate) triangles and back faces to cull are gone.
    """
    row0, row1 = (0, height) if rows is None else rows
    if resolve_kernels(kernels) == "numba":
        return _setup_triangles_numba(
            tris, width, height, perspective, cull_back, ortho_z, row0, row1
        )

    def viewport(clip: np.ndarray) -> tuple[np.ndarray, ...]:
        w = clip[..., 3]
        # a vertex on the eye's plane (w = 0) lies outside the near or far plane, so every
        # triangle using it was cut into pieces or dropped: its infinite position is unused
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / w
        sx = (clip[..., 0] * inv + 1.0) * (0.5 * width)
        sy = (1.0 - clip[..., 1] * inv) * (0.5 * height)
        return sx, sy, clip[..., 2] * inv, w

    # Fixed-point coordinates are integers held in float64: below 2²³ in magnitude (guard
    # band), so every product and sum of the setup stays below 2⁵³ and is exact, and float64
    # arithmetic vectorizes where int64 multiplication does not.
    vsx, vsy, vz, vw = viewport(tris.vertices)
    vfx = np.rint(vsx * SUBPIXEL)
    vfy = np.rint(vsy * SUBPIXEL)
    psx, psy, pz, pw = viewport(tris.pieces)
    pfx = np.rint(psx * SUBPIXEL)
    pfy = np.rint(psy * SUBPIXEL)
    corner = [np.ascontiguousarray(tris.faces[:, k]) for k in range(3)]

    def column(
        per_vertex: np.ndarray, per_piece: np.ndarray, k: int, rows: np.ndarray | None = None
    ) -> np.ndarray:
        a = per_vertex[corner[k]]
        b = per_piece[:, k] if per_piece.size else per_piece.reshape(-1)
        out = np.concatenate([a, b]) if b.size else a
        return out if rows is None else out[rows]

    fx = [column(vfx, pfx, k) for k in range(3)]
    fy = [column(vfy, pfy, k) for k in range(3)]
    area = (fx[1] - fx[0]) * (fy[2] - fy[0]) - (fx[2] - fx[0]) * (fy[1] - fy[0])
    # y points down on screen: a counter-clockwise (front) triangle has negative area here.
    front = area < 0
    keep = area != 0
    source = tris.source
    if cull_back is not None:
        keep &= front | ~cull_back[source]
    half = SUBPIXEL // 2
    # First and last pixel centres inside the box: ceil((min − ½) / 256), floor((max − ½) / 256)
    # (exact: division by a power of two).
    inv = 1.0 / SUBPIXEL
    lo_x = np.maximum(np.ceil((np.minimum(np.minimum(fx[0], fx[1]), fx[2]) - half) * inv), 0)
    hi_x = np.minimum(
        np.floor((np.maximum(np.maximum(fx[0], fx[1]), fx[2]) - half) * inv), width - 1
    )
    lo_y = np.maximum(np.ceil((np.minimum(np.minimum(fy[0], fy[1]), fy[2]) - half) * inv), 0)
    hi_y = np.minimum(
        np.floor((np.maximum(np.maximum(fy[0], fy[1]), fy[2]) - half) * inv), height - 1
    )
    keep &= (lo_x <= hi_x) & (np.maximum(lo_y, row0) <= np.minimum(hi_y, row1 - 1))
    idx = np.flatnonzero(keep)
    front = front[idx]

    # Make every triangle positively oriented: swap vertices 1 and 2 of front faces.
    def oriented(cols: list[np.ndarray]) -> list[np.ndarray]:
        c = [col[idx] for col in cols]
        return [c[0], np.where(front, c[2], c[1]), np.where(front, c[1], c[2])]

    fx, fy = oriented(fx), oriented(fy)
    sx = oriented([column(vsx, psx, k) for k in range(3)])
    sy = oriented([column(vsy, psy, k) for k in range(3)])
    nz = oriented([column(vz, pz, k) for k in range(3)])
    if perspective:
        w = oriented([column(vw, pw, k) for k in range(3)])
        inv_w = np.stack([1.0 / c for c in w])
        view_depth = np.stack(w)
    else:
        inv_w = np.ones((3, idx.size))
        view_depth = -(np.stack(nz) - ortho_z[1]) / ortho_z[0]

    source = source[idx]
    box = np.stack([lo_x[idx], lo_y[idx], hi_x[idx], hi_y[idx]], axis=1).astype(np.int64)
    edge = _edge_setup(fx, fy, box)
    sx_a, sy_a = np.stack(sx, axis=1), np.stack(sy, axis=1)
    depth_value = inv_w.T if perspective else np.stack(nz, axis=1)
    depth_plane = _screen_plane(sx_a, sy_a, depth_value, box)
    x0, y0 = sx[0], sy[0]
    e1x, e1y, e2x, e2y = sx[1] - x0, sy[1] - y0, sx[2] - x0, sy[2] - y0
    det = e1x * e2y - e2x * e1y
    inv = 1.0 / np.where(det == 0, 1e-300, det)
    lam_plane = np.stack(
        [
            e2y * inv,
            -e2x * inv,
            (e2x * y0 - x0 * e2y) * inv,
            -e1y * inv,
            e1x * inv,
            (x0 * e1y - e1x * y0) * inv,
        ]
    )
    bary, piece_index = _oriented_pieces(tris, idx, front)
    return RasterSetup(
        width=width,
        height=height,
        perspective=perspective,
        edge=edge,
        box=box,
        depth_plane=depth_plane,
        sx=np.stack(sx),
        sy=np.stack(sy),
        inv_w=inv_w,
        view_depth=view_depth,
        source=source,
        bary=bary,
        piece=piece_index,
        front=front,
        lam_plane=lam_plane,
    )


def _oriented_pieces(
    tris: ClippedTriangles, idx: np.ndarray, front: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The kept pieces' barycentrics and each raster triangle's row among them.

    Args:
        idx: (R,) kept candidates (unclipped faces first, then pieces).
        front: (R,) their facing (front faces had vertices 1 and 2 swapped).

    Returns:
        (P, 3, 3) float32 barycentrics of the kept pieces, rows in the oriented vertex order;
        (R,) int64 each raster triangle's piece row, -1 for unclipped ones.
    """
    clipped = idx >= tris.unclipped
    bary = tris.piece_bary[idx[clipped] - tris.unclipped]
    if bary.size:
        f = front[clipped]
        rows = np.stack([np.zeros(f.size, np.int64), np.where(f, 2, 1), np.where(f, 1, 2)], 1)
        bary = np.take_along_axis(bary, rows[:, :, None], axis=1)
    piece_index = np.full(idx.size, -1, np.int64)
    piece_index[np.flatnonzero(clipped)] = np.arange(int(clipped.sum()))
    return bary, piece_index


def _edge_setup(fx: list[np.ndarray], fy: list[np.ndarray], box: np.ndarray) -> np.ndarray:
    """(R, 9) int64 edge functions at the first pixel centre of the box and their steps.

    Args:
        fx, fy: per vertex, (R,) fixed-point coordinates (integers held in float64).
    """
    out = np.empty((box.shape[0], 9), np.int64)
    px = box[:, 0] * float(SUBPIXEL) + SUBPIXEL // 2
    py = box[:, 1] * float(SUBPIXEL) + SUBPIXEL // 2
    for k, (a, b) in enumerate(((1, 2), (2, 0), (0, 1))):  # edge k runs from k+1 to k+2
        xa, ya, xb, yb = fx[a], fy[a], fx[b], fy[b]
        A = ya - yb
        B = xb - xa
        C = xa * yb - xb * ya
        top_left = (A > 0) | ((A == 0) & (B > 0))
        out[:, k] = A * px + B * py + C - np.where(top_left, 0.0, 1.0)
        out[:, 3 + k] = A * SUBPIXEL
        out[:, 6 + k] = B * SUBPIXEL
    return out


def _screen_plane(sx: np.ndarray, sy: np.ndarray, value: np.ndarray, box: np.ndarray) -> np.ndarray:
    """(R, 3) a, b, c with value ≈ a·dx + b·dy + c at pixel (x0 + dx, y0 + dy)'s centre."""
    x0, y0 = sx[:, 0], sy[:, 0]
    e1x, e1y, e2x, e2y = sx[:, 1] - x0, sy[:, 1] - y0, sx[:, 2] - x0, sy[:, 2] - y0
    det = e1x * e2y - e2x * e1y
    det = np.where(det == 0, 1e-300, det)
    d1, d2 = value[:, 1] - value[:, 0], value[:, 2] - value[:, 0]
    a = (d1 * e2y - d2 * e1y) / det
    b = (e1x * d2 - e2x * d1) / det
    cx, cy = box[:, 0] + 0.5, box[:, 1] + 0.5
    c = value[:, 0] + a * (cx - x0) + b * (cy - y0)
    return np.stack([a, b, c], axis=1)


def painter_order(setup: RasterSetup, source_max_depth: np.ndarray) -> np.ndarray:
    """(R,) draw order: source triangles sorted by decreasing maximum view depth, ties by index.

    Args:
        source_max_depth: (T,) maximum view depth of each source triangle's vertices.
    """
    ranks = np.empty(source_max_depth.shape[0], np.int64)
    ranks[np.argsort(-source_max_depth, kind="stable")] = np.arange(source_max_depth.shape[0])
    return ranks[setup.source]


@dataclass
class Spans:
    """Rectangles of candidate pixels (S of them), each belonging to one raster triangle.

    Edge functions are re-based on each span's first pixel centre; an edge that is
    non-negative over the whole span is zeroed (it cannot fail there), so a span's values stay
    within the int32 range whenever its crossing edges vary by less than 2³¹ over it.

    Attributes:
        tri: (S,) raster triangle.
        x0, y0, w, h: (S,) first pixel and size.
        edge0, step_x, step_y: (3, S) int64 edge values and per-pixel steps.
        depth: (3, S) float64 depth value at the span's depth origin (its first column, and
            the first row of its triangle's box or of the box's tile, whatever the band) and
            its steps in x and y.
        depth_row: (S,) int64 the span's first row minus its depth origin's row.
        full: (S,) bool: every edge is non-negative over the span (no test needed).
        small: (S,) bool: int32 arithmetic is exact over the span.
        alive: (S,) bool: no edge misses the span entirely (the others are skipped).
    """

    tri: np.ndarray
    x0: np.ndarray
    y0: np.ndarray
    w: np.ndarray
    h: np.ndarray
    edge0: np.ndarray
    step_x: np.ndarray
    step_y: np.ndarray
    depth: np.ndarray
    depth_row: np.ndarray
    full: np.ndarray
    small: np.ndarray
    alive: np.ndarray

    def select(self, mask: np.ndarray) -> Spans:
        return Spans(
            *(
                getattr(self, f)[..., mask]
                for f in (
                    "tri",
                    "x0",
                    "y0",
                    "w",
                    "h",
                    "edge0",
                    "step_x",
                    "step_y",
                    "depth",
                    "depth_row",
                    "full",
                    "small",
                    "alive",
                )
            )
        )


INT32_SAFE = (1 << 31) - 1


def _spans(setup: RasterSetup, y0: int, y1: int, include: np.ndarray | None = None) -> Spans:
    """Spans covering the triangles' boxes in rows [y0, y1) (only triangles in ``include``, if
    given); boxes wider or taller than TILE are cut into TILE-aligned tiles. Spans that one edge
    misses entirely are dropped."""
    box = setup.box
    in_band = (box[:, 1] < y1) & (box[:, 3] >= y0)
    if include is not None:
        in_band &= include
    r = np.flatnonzero(in_band)
    bx0, bx1 = box[r, 0], box[r, 2]
    by0, by1 = np.maximum(box[r, 1], y0), np.minimum(box[r, 3], y1 - 1)
    # Tiled or not by the whole box, never the band: depth keys do not depend on the bands.
    big = ((bx1 - bx0) >= TILE) | ((box[r, 3] - box[r, 1]) >= TILE)
    small = ~big
    tri, sx0, sy0 = r[small], bx0[small], by0[small]
    sx1, sy1 = bx1[small], by1[small]
    depth_y0 = box[tri, 1]  # the row the depth keys step from: the box's, or its tile's
    if big.any():
        rb = r[big]
        gx0, gx1, gy0, gy1 = bx0[big], bx1[big], by0[big], by1[big]
        tx0, ty0 = gx0 // TILE, gy0 // TILE
        nx, ny = gx1 // TILE - tx0 + 1, gy1 // TILE - ty0 + 1
        counts = nx * ny
        owner = np.repeat(np.arange(rb.size), counts)
        local = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
        tx = (tx0[owner] + local % nx[owner]) * TILE
        ty = (ty0[owner] + local // nx[owner]) * TILE
        tri = np.concatenate([tri, rb[owner]])
        sx0 = np.concatenate([sx0, np.maximum(tx, gx0[owner])])
        sy0 = np.concatenate([sy0, np.maximum(ty, gy0[owner])])
        sx1 = np.concatenate([sx1, np.minimum(tx + TILE - 1, gx1[owner])])
        sy1 = np.concatenate([sy1, np.minimum(ty + TILE - 1, gy1[owner])])
        depth_y0 = np.concatenate([depth_y0, np.maximum(ty, box[rb[owner], 1])])

    e = setup.edge[tri].T  # (9, S)
    ox, oy = sx0 - box[tri, 0], sy0 - box[tri, 1]
    wx, wy = sx1 - sx0, sy1 - sy0
    step_x, step_y = e[3:6], e[6:9]
    edge0 = e[0:3] + step_x * ox + step_y * oy
    spread_x, spread_y = step_x * wx, step_y * wy
    e_max = edge0 + np.maximum(spread_x, 0) + np.maximum(spread_y, 0)
    e_min = edge0 + np.minimum(spread_x, 0) + np.minimum(spread_y, 0)
    alive = (e_max >= 0).all(axis=0)
    inside = e_min >= 0
    edge0 = np.where(inside, 0, edge0)
    step_x = np.where(inside, 0, step_x)
    step_y = np.where(inside, 0, step_y)
    exact32 = (inside | ((e_max - e_min) < INT32_SAFE)).all(axis=0)
    plane = setup.depth_plane[tri].T  # (3, S): a, b, c at the box origin
    depth_oy = depth_y0 - box[tri, 1]
    depth = np.stack([plane[2] + plane[0] * ox + plane[1] * depth_oy, plane[0], plane[1]])
    return Spans(
        tri,
        sx0,
        sy0,
        wx + 1,
        wy + 1,
        edge0,
        step_x,
        step_y,
        depth,
        sy0 - depth_y0,
        inside.all(axis=0),
        exact32,
        alive,
    )


def _chunks(counts: np.ndarray) -> Iterator[slice]:
    """Slices of spans whose candidate counts add up to at most CHUNK_CANDIDATES (or one span)."""
    total = np.cumsum(counts)
    start = 0
    n = counts.size
    while start < n:
        base = total[start - 1] if start else 0
        stop = int(np.searchsorted(total, base + CHUNK_CANDIDATES, side="right"))
        stop = max(stop, start + 1)
        yield slice(start, stop)
        start = stop


def _span_groups(spans: Spans) -> list[Spans]:
    """The live spans split by the arithmetic they need: none (full), int32, int64."""
    a, full, small = spans.alive, spans.full, spans.small
    return [spans.select(m) for m in (a & full, a & ~full & small, a & ~full & ~small) if m.any()]


def rasterize(
    setup: RasterSetup,
    y0: int,
    y1: int,
    *,
    painter: bool = False,
    perspective_correct: bool = True,
    derivatives: bool = False,
    cancel: Callable[[], bool] | None = None,
    include: np.ndarray | None = None,
    after: np.ndarray | None = None,
    before: np.ndarray | None = None,
    kernels: str | None = None,
    rasterizer: str = "edge_function",
) -> Visibility:
    """Rasterizes rows [y0, y1) of the frame into a visibility buffer.

    The visibility mode is ``setup.visibility``: ``zbuffer`` and ``painter`` here (``painter``
    must agree with it), the hidden-surface modes in :mod:`renderer.pipeline.hidden_surface`
    (their own kernels whatever ``kernels`` says; ``after``, ``before`` and ``include`` do not
    apply to them).

    Args:
        setup: the frame's triangle setup.
        y0, y1: the band of rows.
        painter: resolve by draw order (``setup.order``) instead of depth.
        perspective_correct: barycentrics interpolated perspective-correctly (else affine).
        derivatives: also compute screen-space derivatives of the barycentrics.
        cancel: polled between chunks; raises RenderCancelled when it returns True.
        include: (R,) bool: rasterize only these triangles.
        after, before: ((y1 − y0)·W,) uint64 per-pixel key bounds (depth mode): a fragment
            counts only if after < key < before — depth peeling of the layers behind a
            discarded or translucent one, and translucent layers in front of the opaque one.
        kernels: ``numba`` or ``numpy`` (see renderer.kernels); both give the same buffer.
        rasterizer: ``edge_function`` or ``sweep_line`` (renderer.settings.Rasterizer): the
            same pixels, the same keys (``sweep_line`` has only its compiled kernel).
    """
    from renderer.pipeline.hidden_surface import HIDDEN_SURFACE_MODES, hidden_surface_band

    if painter and setup.order is None:
        raise ValueError("painter visibility needs setup.order")
    implementation = resolve_kernels(kernels)
    if setup.visibility in HIDDEN_SURFACE_MODES:
        if cancel is not None and cancel():
            raise RenderCancelled()
        band = hidden_surface_band(setup, setup.visibility, setup.paint, y0, y1)
        if implementation == "numba":
            return _resolve_numba(setup, band, y0, y1, True, perspective_correct, derivatives)
        return _resolve(setup, band, y0, y1, True, perspective_correct, derivatives)
    band = np.full((y1 - y0) * setup.width, 0 if painter else EMPTY, np.uint64)
    if implementation == "numba" or rasterizer == "sweep_line":
        if cancel is not None and cancel():
            raise RenderCancelled()
        mode = rk.MODE_PAINTER if painter else rk.MODE_DEPTH
        _rasterize_numba(setup, band, y0, y1, mode, include, after, before, rasterizer)
        if implementation == "numba":
            return _resolve_numba(setup, band, y0, y1, painter, perspective_correct, derivatives)
        return _resolve(setup, band, y0, y1, painter, perspective_correct, derivatives)
    mode = "painter" if painter else "depth"
    for group in _span_groups(_spans(setup, y0, y1, include)):
        counts = group.w * group.h
        for part in _chunks(counts):
            if cancel is not None and cancel():
                raise RenderCancelled()
            _rasterize_chunk(setup, band, y0, group, part, counts[part], mode, after, before)
    return _resolve(setup, band, y0, y1, painter, perspective_correct, derivatives)


def _rasterize_chunk(
    setup: RasterSetup,
    band: np.ndarray,
    y0: int,
    spans: Spans,
    part: slice,
    counts: np.ndarray,
    mode: str,
    after: np.ndarray | None = None,
    before: np.ndarray | None = None,
) -> None:
    """Expands spans[part] into candidate pixels, tests them and merges them into ``band``."""
    n = int(counts.sum())
    if n == 0:
        return
    full = bool(spans.full[part.start])
    small = bool(spans.small[part.start])
    itype = np.int32 if small or full else np.int64
    starts = np.cumsum(counts) - counts
    span = np.repeat(np.arange(counts.size, dtype=itype), counts)
    local = np.arange(n, dtype=itype) - starts.astype(itype)[span]
    width = spans.w[part].astype(itype)[span]
    dy = local // width
    dx = local - dy * width
    if not full:
        e0 = spans.edge0[:, part].astype(itype)
        sx = spans.step_x[:, part].astype(itype)
        sy = spans.step_y[:, part].astype(itype)
        inside = (e0[0][span] + sx[0][span] * dx + sy[0][span] * dy) >= 0
        inside &= (e0[1][span] + sx[1][span] * dx + sy[1][span] * dy) >= 0
        inside &= (e0[2][span] + sx[2][span] * dx + sy[2][span] * dy) >= 0
        hit = np.flatnonzero(inside)
        if hit.size == 0:
            return
        span, dx, dy = span[hit], dx[hit], dy[hit]
    pixel = (
        ((spans.y0[part] - y0) * setup.width + spans.x0[part])[span]
        + dy.astype(np.int64) * setup.width
        + dx
    )
    tri = spans.tri[part][span]
    if mode == "count":
        np.add.at(band, pixel, np.uint64(1))
        return
    if mode == "painter":
        key = (setup.order[tri].astype(np.uint64) + np.uint64(1)) << np.uint64(32)
        np.maximum.at(band, pixel, key | tri.astype(np.uint64))
        return
    d = spans.depth[:, part].astype(np.float32)
    depth_dy = (dy.astype(np.int64) + spans.depth_row[part][span]).astype(np.float32)
    value = d[0][span] + d[1][span] * dx.astype(np.float32) + d[2][span] * depth_dy
    if setup.perspective:
        # 1/w: larger is nearer; invert the bit pattern so that smaller keys are nearer.
        bits = np.uint32(0xFFFFFFFF) - np.maximum(value, np.float32(0)).view(np.uint32)
    else:
        bits = (value + np.float32(2.0)).view(np.uint32)
    key = (bits.astype(np.uint64) << np.uint64(32)) | tri.astype(np.uint64)
    if after is not None or before is not None:
        ok = np.ones(key.size, bool)
        if after is not None:
            ok &= key > after[pixel]
        if before is not None:
            ok &= key < before[pixel]
        pixel, key = pixel[ok], key[ok]
    np.minimum.at(band, pixel, key)


def coverage_count(
    setup: RasterSetup,
    y0: int = 0,
    y1: int | None = None,
    kernels: str | None = None,
    rasterizer: str = "edge_function",
) -> np.ndarray:
    """How many triangles cover each pixel centre of rows [y0, y1): (rows, width) int64.

    The watertightness check: inside a closed mesh seen from outside, front faces cover every
    pixel centre exactly once (and back faces once more).
    """
    y1 = setup.height if y1 is None else y1
    band = np.zeros((y1 - y0) * setup.width, np.uint64)
    if resolve_kernels(kernels) == "numba" or rasterizer == "sweep_line":
        _rasterize_numba(setup, band, y0, y1, rk.MODE_COUNT, None, None, None, rasterizer)
        return band.astype(np.int64).reshape(y1 - y0, setup.width)
    for group in _span_groups(_spans(setup, y0, y1)):
        counts = group.w * group.h
        for part in _chunks(counts):
            _rasterize_chunk(setup, band, y0, group, part, counts[part], "count")
    return band.astype(np.int64).reshape(y1 - y0, setup.width)


RESOLVE_CHUNK = 1 << 16
"""Pixels resolved at once (cache-sized temporaries)."""


def _resolve(
    setup: RasterSetup,
    band: np.ndarray,
    y0: int,
    y1: int,
    painter: bool,
    perspective_correct: bool,
    derivatives: bool,
) -> Visibility:
    """Barycentrics, depth and derivatives at the centre of every covered pixel of the band."""
    covered = np.flatnonzero(band != 0) if painter else np.flatnonzero(band != EMPTY)
    r = (band[covered] & np.uint64(0xFFFFFFFF)).astype(np.int64)
    k = covered.size
    vis = Visibility(
        y0=y0,
        width=setup.width,
        height=y1 - y0,
        pixel=covered,
        raster=r,
        triangle=setup.source[r],
        bary=np.empty((k, 3), np.float32),
        depth=np.empty(k, np.float32),
        front=setup.front[r],
        dbary_dx=np.empty((k, 3), np.float32) if derivatives else None,
        dbary_dy=np.empty((k, 3), np.float32) if derivatives else None,
        key=band[covered],
    )
    for start in range(0, k, RESOLVE_CHUNK):
        _resolve_chunk(
            setup, vis, slice(start, min(k, start + RESOLVE_CHUNK)), y0, perspective_correct
        )
    return vis


def _resolve_chunk(
    setup: RasterSetup, vis: Visibility, part: slice, y0: int, perspective_correct: bool
) -> None:
    covered, r = vis.pixel[part], vis.raster[part]
    width = setup.width
    row = covered // width
    px = (covered - row * width).astype(np.float64) + 0.5
    py = (row + y0).astype(np.float64) + 0.5
    lp = setup.lam_plane
    a1, b1, a2, b2 = lp[0][r], lp[1][r], lp[3][r], lp[4][r]
    l1 = a1 * px + b1 * py + lp[2][r]
    l2 = a2 * px + b2 * py + lp[5][r]
    l0 = 1.0 - l1 - l2
    iw = setup.inv_w
    iw0, iw1, iw2 = iw[0][r], iw[1][r], iw[2][r]
    q0, q1, q2 = l0 * iw0, l1 * iw1, l2 * iw2
    q_sum = q0 + q1 + q2
    if setup.perspective:
        vis.depth[part] = 1.0 / q_sum
    else:
        vd = setup.view_depth
        vis.depth[part] = l0 * vd[0][r] + l1 * vd[1][r] + l2 * vd[2][r]
    correct = perspective_correct and setup.perspective
    if correct:
        inv_sum = 1.0 / q_sum
        b = (q0 * inv_sum, q1 * inv_sum, q2 * inv_sum)
    else:
        b = (l0, l1, l2)
    clipped = setup.clipped[r]
    any_clipped = bool(clipped.any())
    swapped = vis.front[part] & ~clipped

    def to_source(values: tuple[np.ndarray, ...], out: np.ndarray) -> None:
        # Setup swapped vertices 1 and 2 of front faces; pieces of clipped triangles carry
        # their vertices' barycentrics in the source triangle (swap included).
        out[:, 0] = values[0]
        out[:, 1] = np.where(swapped, values[2], values[1])
        out[:, 2] = np.where(swapped, values[1], values[2])
        if any_clipped:
            idx = np.flatnonzero(clipped)
            m = setup.bary[setup.piece[r[idx]]].astype(np.float64)
            v = np.stack([values[0][idx], values[1][idx], values[2][idx]], axis=1)
            out[idx] = np.einsum("kv,kvj->kj", v, m)

    to_source(b, vis.bary[part])
    if vis.dbary_dx is not None:
        dl_dx = (-(a1 + a2), a1, a2)
        dl_dy = (-(b1 + b2), b1, b2)
        if correct:
            dq_dx = (dl_dx[0] * iw0, dl_dx[1] * iw1, dl_dx[2] * iw2)
            dq_dy = (dl_dy[0] * iw0, dl_dy[1] * iw1, dl_dy[2] * iw2)
            sx, sy = dq_dx[0] + dq_dx[1] + dq_dx[2], dq_dy[0] + dq_dy[1] + dq_dy[2]
            db_dx = tuple((dq_dx[i] - b[i] * sx) * inv_sum for i in range(3))
            db_dy = tuple((dq_dy[i] - b[i] * sy) * inv_sum for i in range(3))
        else:
            db_dx = tuple(np.broadcast_to(v, l0.shape) for v in dl_dx)
            db_dy = tuple(np.broadcast_to(v, l0.shape) for v in dl_dy)
        to_source(db_dx, vis.dbary_dx[part])
        to_source(db_dy, vis.dbary_dy[part])


# --- the numba path (renderer.rasterize_kernels): same arrays, compiled loops ----------------

_NONE_BOOL = np.zeros(0, bool)
_NONE_KEYS = np.zeros(0, np.uint64)
_NONE_INT = np.zeros(0, np.int64)


def _setup_triangles_numba(
    tris: ClippedTriangles,
    width: int,
    height: int,
    perspective: bool,
    cull_back: np.ndarray | None,
    ortho_z: tuple[float, float],
    row0: int,
    row1: int,
) -> RasterSetup:
    vertices = np.ascontiguousarray(tris.vertices, np.float64)
    faces = np.ascontiguousarray(tris.faces, np.int64).reshape(-1, 3)
    pieces = np.ascontiguousarray(tris.pieces, np.float64).reshape(-1, 3, 4)
    source = np.ascontiguousarray(tris.source, np.int64)
    cull = _NONE_BOOL if cull_back is None else np.ascontiguousarray(cull_back, bool)
    unclipped = tris.unclipped
    screen, fixed = np.empty((vertices.shape[0], 4)), np.empty((vertices.shape[0], 2))
    rk.viewport_kernel(vertices, width, height, screen, fixed)
    keep = np.empty(source.shape[0], bool)
    rk.setup_keep_kernel(
        screen, fixed, faces, pieces, unclipped, source, cull, width, height, row0, row1, keep
    )
    idx = np.flatnonzero(keep)
    r = idx.size
    edge = np.empty((r, 9), np.int64)
    box = np.empty((r, 4), np.int64)
    depth_plane = np.empty((r, 3))
    sx, sy, inv_w, view_depth = (np.empty((3, r)) for _ in range(4))
    front = np.empty(r, bool)
    lam_plane = np.empty((6, r))
    rk.setup_kernel(
        screen,
        fixed,
        faces,
        pieces,
        unclipped,
        idx,
        width,
        height,
        perspective,
        float(ortho_z[0]),
        float(ortho_z[1]),
        edge,
        box,
        depth_plane,
        sx,
        sy,
        inv_w,
        view_depth,
        front,
        lam_plane,
    )
    bary, piece_index = _oriented_pieces(tris, idx, front)
    return RasterSetup(
        width=width,
        height=height,
        perspective=perspective,
        edge=edge,
        box=box,
        depth_plane=depth_plane,
        sx=sx,
        sy=sy,
        inv_w=inv_w,
        view_depth=view_depth,
        source=source[idx],
        bary=bary,
        piece=piece_index,
        front=front,
        lam_plane=lam_plane,
    )


def _rasterize_numba(
    setup: RasterSetup,
    band: np.ndarray,
    y0: int,
    y1: int,
    mode: int,
    include: np.ndarray | None,
    after: np.ndarray | None,
    before: np.ndarray | None,
    rasterizer: str = "edge_function",
) -> None:
    order = _NONE_INT if setup.order is None else np.ascontiguousarray(setup.order, np.int64)
    include = _NONE_BOOL if include is None else np.ascontiguousarray(include, bool)
    after = _NONE_KEYS if after is None else after
    before = _NONE_KEYS if before is None else before
    plane, perspective, width = setup.depth_plane, setup.perspective, setup.width
    if rasterizer == "sweep_line":
        fixed_y = setup.derived.get("fixed_y")
        if fixed_y is None:  # the snapped vertex rows: setup's own np.rint(sy · SUBPIXEL)
            fixed_y = setup.derived["fixed_y"] = kernel_input(
                np.rint(setup.sy * SUBPIXEL), np.float64
            )
        rk.sweep_kernel(
            setup.edge, setup.box, fixed_y, plane, order, perspective, width, y0, y1,
            include, after, before, mode, band,
        )  # fmt: skip
        return
    counts, members, scratch = rk.raster_bins(setup.box, include, y0, y1)
    rk.rasterize_kernel(
        setup.edge, setup.box, counts, members, scratch, plane, order, perspective, width,
        y0, y1, after, before, mode, band,
    )  # fmt: skip


def _resolve_numba(
    setup: RasterSetup,
    band: np.ndarray,
    y0: int,
    y1: int,
    painter: bool,
    perspective_correct: bool,
    derivatives: bool,
) -> Visibility:
    empty = np.uint64(0) if painter else EMPTY
    counts = np.empty(y1 - y0, np.int64)
    rk.count_rows_kernel(band, empty, setup.width, counts)
    starts = np.cumsum(counts) - counts
    k = int(counts.sum())
    vis = Visibility(
        y0=y0,
        width=setup.width,
        height=y1 - y0,
        pixel=np.empty(k, np.int64),
        raster=np.empty(k, np.int64),
        triangle=np.empty(k, np.int64),
        bary=np.empty((k, 3), np.float32),
        depth=np.empty(k, np.float32),
        front=np.empty(k, bool),
        dbary_dx=np.empty((k, 3), np.float32) if derivatives else None,
        dbary_dy=np.empty((k, 3), np.float32) if derivatives else None,
        key=np.empty(k, np.uint64),
    )
    swapped = setup.front & (setup.piece < 0)
    bary = setup.bary if setup.bary.size else np.zeros((1, 3, 3), np.float32)
    none = np.empty((0, 3), np.float32)
    rk.covered_resolve_kernel(
        band,
        empty,
        starts,
        y0,
        setup.width,
        setup.source,
        setup.front,
        setup.lam_plane,
        setup.inv_w,
        setup.view_depth,
        setup.perspective,
        perspective_correct,
        swapped,
        setup.piece,
        np.ascontiguousarray(bary, np.float32),
        derivatives,
        vis.pixel,
        vis.key,
        vis.raster,
        vis.triangle,
        vis.front,
        vis.bary,
        vis.depth,
        none if vis.dbary_dx is None else vis.dbary_dx,
        none if vis.dbary_dy is None else vis.dbary_dy,
    )
    return vis

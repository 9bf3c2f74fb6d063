"""The classic hidden-surface algorithms as visibility modes beside the z-buffer and the painter.

Sutherland, Sproull and Schumacker's survey (1974) sorts hidden-surface algorithms by where
they sort (object space, image space) and how they use coherence; four of its algorithms are
here, each deciding per pixel centre (per supersample) which raster triangle is visible, then
handing the same key buffer to the same visibility resolve as the z-buffer (so ids, depth,
labels and shading are computed identically wherever the same triangle wins):

- ``newell``: Newell-Newell-Sancha depth sort (list priority in screen space, split on cycles
  and penetration), painted back to front (:data:`PAINT_LIST_MODES`, once per frame);
- ``bsp``: a Fuchs-Kedem-Naylor BSP tree over the world-space triangles, traversed back to
  front from the eye, painted (once per frame);
- ``warnock``: area subdivision (per band, image space);
- ``watkins``: the scan-line algorithm (per band, image space).

Split pieces are never rasterized from new vertices: a piece is its source raster triangle
(the exact fixed-point edge functions) restricted to one side of each split line, the same
float64 expression deciding both sides, so the pieces of a triangle cover its pixels exactly.
The kernels are in :mod:`renderer.pipeline.hidden_surface_kernels`; they are the only
implementation (there is no numpy reference of these modes).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from renderer.errors import LimitError
from renderer.kernels import kernel_input
from renderer.pipeline import hidden_surface_kernels as hk
from renderer.pipeline.rasterize import SUBPIXEL, RasterSetup

PAINT_LIST_MODES = ("newell", "bsp")
"""Modes that order (and split) the triangles once per frame, then paint each band."""
IMAGE_SPACE_MODES = ("warnock", "watkins")
"""Modes that resolve visibility band by band in image space."""
HIDDEN_SURFACE_MODES = PAINT_LIST_MODES + IMAGE_SPACE_MODES


@dataclass
class PaintList:
    """Fragments in paint order (I of them), each a raster triangle restricted by split lines.

    Attributes:
        item_raster: (I,) int64 raster triangle of each fragment.
        item_box: (I, 4) int64 its pixel box (x0, y0, x1, y1).
        cons_start: (I + 1,) int64 CSR offsets of each fragment's split lines.
        cons: (C, 3) float64 split lines a·x + b·y + c at pixel centres.
        cons_side: (C,) int64 +1: keep pixels where the line's value is > 0; -1: where ≤ 0.
        stats: ``fragments`` (triangles and pieces), ``splits``, ``unresolved`` (Newell:
            cycles it could not split; painted in list order).
    """

    item_raster: np.ndarray
    item_box: np.ndarray
    cons_start: np.ndarray
    cons: np.ndarray
    cons_side: np.ndarray
    stats: dict = field(default_factory=dict)


def nearness(setup: RasterSetup) -> np.ndarray:
    """(3, R) float64 per raster vertex: 1/w (perspective) or −view depth (orthographic), a
    screen-linear quantity on each triangle that is larger nearer the viewer."""
    return setup.inv_w if setup.perspective else -setup.view_depth


def nearness_planes(setup: RasterSetup) -> np.ndarray:
    """(R, 3) float64 a, b, c of each raster triangle's nearness q = a·x + b·y + c (x, y in
    pixels, from its snapped vertices, so it matches the covered pixels)."""
    x = np.rint(setup.sx * SUBPIXEL) / SUBPIXEL
    y = np.rint(setup.sy * SUBPIXEL) / SUBPIXEL
    q = nearness(setup)
    e1x, e1y, e2x, e2y = x[1] - x[0], y[1] - y[0], x[2] - x[0], y[2] - y[0]
    det = e1x * e2y - e2x * e1y
    det = np.where(det == 0, 1e-300, det)
    d1, d2 = q[1] - q[0], q[2] - q[0]
    a = (d1 * e2y - d2 * e1y) / det
    b = (e1x * d2 - e2x * d1) / det
    return np.ascontiguousarray(np.stack([a, b, q[0] - a * x[0] - b * y[0]], axis=1))


def _fragment_limit(mode: str, max_fragments: int) -> LimitError:
    return LimitError(
        ["settings", "visibility"],
        f"{mode} split the scene into more than {max_fragments} fragments"
        " (limit max_visibility_fragments)",
    )


def newell_paint_list(setup: RasterSetup, max_fragments: int) -> PaintList:
    """Newell-Newell-Sancha's order of the frame's raster triangles (splitting where needed).

    Raises:
        LimitError: more than ``max_fragments`` triangles and pieces.
    """
    r = len(setup)
    x = np.rint(setup.sx * SUBPIXEL) / SUBPIXEL
    y = np.rint(setup.sy * SUBPIXEL) / SUBPIXEL
    poly = np.ascontiguousarray(np.stack([x.T, y.T, nearness(setup).T], axis=2))  # (R, 3, 3)
    q = nearness(setup)
    eps = 1e-7 * float(np.abs(q).max()) if r else 0.0
    status, order, f_raster, f_chain, line, side, prev, splits, unresolved = hk.newell_kernel(
        kernel_input(poly, np.float64),
        kernel_input(nearness_planes(setup), np.float64),
        int(max_fragments),
        eps,
    )
    if status == hk.STATUS_FRAGMENTS:
        raise _fragment_limit("newell", max_fragments)
    cons_start = hk.chain_offsets_kernel(order, f_chain, prev)
    cons = np.empty((int(cons_start[-1]), 3))
    cons_side = np.empty(int(cons_start[-1]), np.int64)
    hk.chain_lines_kernel(order, f_chain, prev, line, side, cons_start, cons, cons_side)
    item_raster = f_raster[order]
    return PaintList(
        item_raster=item_raster,
        item_box=np.ascontiguousarray(setup.box[item_raster]),
        cons_start=cons_start,
        cons=cons,
        cons_side=cons_side,
        stats={
            "fragments": int(f_raster.size),
            "splits": int(splits),
            "unresolved": int(unresolved),
        },
    )


def raster_world_positions(
    setup: RasterSetup, positions: np.ndarray, faces: np.ndarray
) -> np.ndarray:
    """(R, 3, 3) float64 world positions of each raster triangle's vertices in the setup's
    (oriented) order: its source triangle's vertices (1 and 2 swapped for front faces), or,
    for pieces of clipped triangles, their barycentric combinations."""
    src = positions[faces[setup.source]].astype(np.float64)  # (R, 3, 3)
    out = src.copy()
    swap = setup.front & (setup.piece < 0)
    out[swap, 1], out[swap, 2] = src[swap, 2], src[swap, 1]
    clipped = np.flatnonzero(setup.piece >= 0)
    if clipped.size:
        weights = setup.bary[setup.piece[clipped]].astype(np.float64)  # (P, 3 raster, 3 src)
        out[clipped] = np.einsum("pvj,pjc->pvc", weights, src[clipped])
    return out


def bsp_paint_list(
    setup: RasterSetup,
    positions: np.ndarray,
    faces: np.ndarray,
    eye: np.ndarray,
    max_fragments: int,
) -> PaintList:
    """The paint list of a BSP tree over the frame's visible source triangles (world space),
    traversed back to front from ``eye``.

    Args:
        positions: (V, 3) world positions; faces: (T, 3) source triangles.
        eye: (4,) homogeneous eye: the camera position with w = 1 (perspective), or the
            direction towards the viewer with w = 0 (orthographic).

    Raises:
        LimitError: more than ``max_fragments`` triangles and pieces.
    """
    sources, raster_src = np.unique(setup.source, return_inverse=True)
    tri_world = np.ascontiguousarray(positions[faces[sources]], np.float64)  # (S, 3, 3)
    extent = float(np.ptp(tri_world.reshape(-1, 3), axis=0).max()) if sources.size else 0.0
    built = hk.bsp_build_kernel(
        kernel_input(tri_world, np.float64), int(max_fragments), 1e-6 * max(extent, 1e-30)
    )
    (
        status,
        f_src,
        n_plane,
        n_list,
        f_next,
        n_front,
        n_back,
        f_chain,
        c_plane,
        c_side,
        c_prev,
        splits,
    ) = built
    if status == hk.STATUS_FRAGMENTS:
        raise _fragment_limit("bsp", max_fragments)
    order = hk.bsp_order_kernel(
        n_plane, n_list, f_next, n_front, n_back, np.ascontiguousarray(eye, np.float64)
    )
    # Each fragment paints every raster triangle (clipped piece) of its source triangle.
    by_source = np.argsort(raster_src, kind="stable")
    raster_count = np.bincount(raster_src, minlength=sources.size)
    raster_start = np.concatenate([[0], np.cumsum(raster_count)])
    per_fragment = raster_count[f_src[order]]
    item_start = np.concatenate([[0], np.cumsum(per_fragment)])
    frag_of_item = np.repeat(order, per_fragment)
    cons_start = hk.chain_offsets_kernel(frag_of_item, f_chain, c_prev)
    n_items = int(item_start[-1])
    item_raster = np.empty(n_items, np.int64)
    cons = np.empty((int(cons_start[-1]), 3))
    cons_side = np.empty(int(cons_start[-1]), np.int64)
    hk.bsp_items_kernel(
        order,
        f_src,
        f_chain,
        c_plane,
        c_side,
        c_prev,
        raster_start,
        kernel_input(by_source, np.int64),
        kernel_input(raster_world_positions(setup, positions, faces), np.float64),
        kernel_input(setup.lam_plane, np.float64),
        kernel_input(setup.inv_w, np.float64),
        item_start,
        item_raster,
        cons_start,
        cons,
        cons_side,
    )
    return PaintList(
        item_raster=item_raster,
        item_box=np.ascontiguousarray(setup.box[item_raster]),
        cons_start=cons_start,
        cons=cons,
        cons_side=cons_side,
        stats={"fragments": int(f_src.size), "splits": int(splits), "nodes": int(n_plane.shape[0])},
    )


def hidden_surface_band(
    setup: RasterSetup, visibility: str, paint: PaintList | None, y0: int, y1: int
) -> np.ndarray:
    """((y1 − y0)·W,) uint64 keys of rows [y0, y1): ``(1 << 32) | raster triangle`` where a
    triangle is visible, 0 where none is (the painter's empty value)."""
    band = np.zeros((y1 - y0) * setup.width, np.uint64)
    if len(setup) == 0:
        return band
    edge, box = kernel_input(setup.edge, np.int64), kernel_input(setup.box, np.int64)
    depth_plane = kernel_input(setup.depth_plane, np.float64)
    if visibility in PAINT_LIST_MODES:
        assert paint is not None
        hk.paint_kernel(
            edge,
            box,
            kernel_input(paint.item_raster, np.int64),
            kernel_input(paint.item_box, np.int64),
            kernel_input(paint.cons_start, np.int64),
            kernel_input(paint.cons, np.float64),
            kernel_input(paint.cons_side, np.int64),
            setup.width,
            y0,
            y1,
            band,
        )
    elif visibility == "warnock":
        planes = setup.derived.get("nearness_planes")
        if planes is None:
            planes = setup.derived["nearness_planes"] = nearness_planes(setup)
        eps = 1e-7 * float(np.abs(nearness(setup)).max())
        hk.warnock_kernel(
            edge,
            box,
            depth_plane,
            kernel_input(planes, np.float64),
            setup.perspective,
            setup.width,
            y0,
            y1,
            eps,
            band,
        )
    elif visibility == "watkins":
        hk.watkins_kernel(edge, box, depth_plane, setup.perspective, setup.width, y0, y1, band)
    else:
        raise ValueError(f"not a hidden-surface mode: {visibility!r}")
    return band

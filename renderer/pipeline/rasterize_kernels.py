"""Compiled kernels of triangle setup, scan conversion and visibility resolve (numba).

They compute exactly what the numpy reference in ``renderer.pipeline.rasterize`` computes: the same
float64 operations in the same order for the setup (so every RasterSetup array is
bit-identical), exact int64 edge functions with the top-left bias, and the same float32 depth
keys, which the reference steps from the origin of each span (the triangle's band-clipped box,
or a TILE × TILE tile of it for big triangles). Identical keys give identical triangle ids,
coverage and depth.

Where the reference expands candidate pixels and tests them, the kernel solves each scan line
for the run of x where all three edge functions are non-negative (integer floor division,
exact), so no pixel outside the triangle is visited. Bands of BIN_ROWS rows run in parallel
(``prange``); each owns its rows of the key buffer, so no two threads write the same pixel.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from renderer.kernels import with_serial_twins

SUBPIXEL = 256
HALF = 128
TILE = 32
BIN_ROWS = 16
"""Rows of one parallel bin of the key buffer."""
EMPTY_KEY = np.uint64(0xFFFFFFFFFFFFFFFF)
LOW32 = np.uint64(0xFFFFFFFF)

MODE_DEPTH, MODE_PAINTER, MODE_COUNT = 0, 1, 2


@njit(cache=True, inline="always")
def _viewport(x, y, z, w, half_w, half_h):  # noqa: ANN001, ANN202 - numba scalars
    inv = 1.0 / w
    return (x * inv + 1.0) * half_w, (1.0 - y * inv) * half_h, z * inv, w


@njit(cache=True, parallel=True)
def viewport_kernel(vertices, width, height, screen, fixed):  # noqa: ANN001
    """The viewport transform of every clip-space vertex, once (the setup kernels read it for
    the corners of unclipped faces, three to six corners a vertex): screen (V, 4) float64
    x, y (pixels), NDC z and w; fixed (V, 2) float64 x, y snapped to fixed point. Vertices
    with w = 0 (the eye plane: no unclipped face has one) get zeros."""
    half_w, half_h = 0.5 * width, 0.5 * height
    for v in prange(vertices.shape[0]):
        x, y, z, w = vertices[v, 0], vertices[v, 1], vertices[v, 2], vertices[v, 3]
        if w == 0:
            screen[v, 0], screen[v, 1], screen[v, 2], screen[v, 3] = 0.0, 0.0, 0.0, 0.0
            fixed[v, 0], fixed[v, 1] = 0.0, 0.0
            continue
        sx, sy, nz, w = _viewport(x, y, z, w, half_w, half_h)
        screen[v, 0], screen[v, 1], screen[v, 2], screen[v, 3] = sx, sy, nz, w
        fixed[v, 0], fixed[v, 1] = np.rint(sx * SUBPIXEL), np.rint(sy * SUBPIXEL)


@njit(cache=True, inline="always")
def _snapped(screen, fixed, faces, pieces, unclipped, j, k, half_w, half_h):  # noqa: ANN001, ANN202
    """Corner k of raster candidate j (an unclipped face, whose vertex
    :func:`viewport_kernel` transformed, or a piece): screen x, y (pixels), NDC z, w, and
    fixed-point x, y."""
    if j < unclipped:
        v = faces[j, k]
        return screen[v, 0], screen[v, 1], screen[v, 2], screen[v, 3], fixed[v, 0], fixed[v, 1]
    p = j - unclipped
    x, y, z, w = pieces[p, k, 0], pieces[p, k, 1], pieces[p, k, 2], pieces[p, k, 3]
    sx, sy, nz, w = _viewport(x, y, z, w, half_w, half_h)
    return sx, sy, nz, w, np.rint(sx * SUBPIXEL), np.rint(sy * SUBPIXEL)


@njit(cache=True, inline="always")
def _box(fx0, fx1, fx2, fy0, fy1, fy2, width, height):  # noqa: ANN001, ANN202
    """First and last pixel centres inside the fixed-point triangle, clipped to the frame."""
    inv = 1.0 / SUBPIXEL
    lo_x = max(np.ceil((min(min(fx0, fx1), fx2) - HALF) * inv), 0.0)
    hi_x = min(np.floor((max(max(fx0, fx1), fx2) - HALF) * inv), width - 1.0)
    lo_y = max(np.ceil((min(min(fy0, fy1), fy2) - HALF) * inv), 0.0)
    hi_y = min(np.floor((max(max(fy0, fy1), fy2) - HALF) * inv), height - 1.0)
    return lo_x, lo_y, hi_x, hi_y


@njit(cache=True, parallel=True)
def setup_keep_kernel(
    screen, fixed, faces, pieces, unclipped, source, cull_back, width, height, row0, row1, out_keep
):  # noqa: ANN001
    """Pass 1 of setup: which of the U + C candidates can cover a pixel centre of rows
    [row0, row1) (the whole frame, or one tile of it: sort-first).

    Args:
        screen, fixed: the vertices' viewport transform (:func:`viewport_kernel`); faces:
            (U, 3) int64; pieces: (C, 3, 4) float64 clip-space corners.
        source: (U + C,) int64 source triangle; cull_back: (T,) bool, or a (0,) array.
        out_keep: (U + C,) bool, written.
    """
    half_w, half_h = 0.5 * width, 0.5 * height
    cull = cull_back.shape[0] > 0
    for j in prange(out_keep.shape[0]):
        _, _, _, _, fx0, fy0 = _snapped(
            screen, fixed, faces, pieces, unclipped, j, 0, half_w, half_h
        )
        _, _, _, _, fx1, fy1 = _snapped(
            screen, fixed, faces, pieces, unclipped, j, 1, half_w, half_h
        )
        _, _, _, _, fx2, fy2 = _snapped(
            screen, fixed, faces, pieces, unclipped, j, 2, half_w, half_h
        )
        area = (fx1 - fx0) * (fy2 - fy0) - (fx2 - fx0) * (fy1 - fy0)
        keep = area != 0
        if cull and not area < 0 and cull_back[source[j]]:
            keep = False
        lo_x, lo_y, hi_x, hi_y = _box(fx0, fx1, fx2, fy0, fy1, fy2, width, height)
        out_keep[j] = keep and lo_x <= hi_x and max(lo_y, row0) <= min(hi_y, row1 - 1)


@njit(cache=True, inline="always")
def _edge(xa, ya, xb, yb, px, py):  # noqa: ANN001, ANN202
    """Edge function from a to b at (px, py) with the top-left bias, and its pixel steps."""
    A = ya - yb
    B = xb - xa
    C = xa * yb - xb * ya
    top_left = A > 0 or (A == 0 and B > 0)
    value = A * px + B * py + C - (0.0 if top_left else 1.0)
    return np.int64(value), np.int64(A * SUBPIXEL), np.int64(B * SUBPIXEL)


@njit(cache=True, parallel=True)
def setup_kernel(
    screen,
    fixed,
    faces,
    pieces,
    unclipped,
    idx,
    width,
    height,
    perspective,
    ortho_p22,
    ortho_p23,
    edge,
    box,
    depth_plane,
    sx_out,
    sy_out,
    inv_w,
    view_depth,
    front_out,
    lam_plane,
):  # noqa: ANN001
    """Pass 2 of setup: the RasterSetup columns of the kept candidates ``idx`` (R,), written
    into the (pre-allocated) output arrays with the shapes RasterSetup documents."""
    half_w, half_h = 0.5 * width, 0.5 * height
    for r in prange(idx.shape[0]):
        j = idx[r]
        sx0, sy0, nz0, w0, fx0, fy0 = _snapped(
            screen, fixed, faces, pieces, unclipped, j, 0, half_w, half_h
        )
        sx1, sy1, nz1, w1, fx1, fy1 = _snapped(
            screen, fixed, faces, pieces, unclipped, j, 1, half_w, half_h
        )
        sx2, sy2, nz2, w2, fx2, fy2 = _snapped(
            screen, fixed, faces, pieces, unclipped, j, 2, half_w, half_h
        )
        area = (fx1 - fx0) * (fy2 - fy0) - (fx2 - fx0) * (fy1 - fy0)
        front = area < 0
        lo_x, lo_y, hi_x, hi_y = _box(fx0, fx1, fx2, fy0, fy1, fy2, width, height)
        if front:  # positively oriented: swap vertices 1 and 2 of front faces
            sx1, sx2, sy1, sy2, nz1, nz2 = sx2, sx1, sy2, sy1, nz2, nz1
            w1, w2, fx1, fx2, fy1, fy2 = w2, w1, fx2, fx1, fy2, fy1
        bx0, by0 = np.int64(lo_x), np.int64(lo_y)
        box[r, 0], box[r, 1], box[r, 2], box[r, 3] = bx0, by0, np.int64(hi_x), np.int64(hi_y)
        front_out[r] = front
        px = bx0 * float(SUBPIXEL) + HALF
        py = by0 * float(SUBPIXEL) + HALF
        edge[r, 0], edge[r, 3], edge[r, 6] = _edge(fx1, fy1, fx2, fy2, px, py)
        edge[r, 1], edge[r, 4], edge[r, 7] = _edge(fx2, fy2, fx0, fy0, px, py)
        edge[r, 2], edge[r, 5], edge[r, 8] = _edge(fx0, fy0, fx1, fy1, px, py)
        sx_out[0, r], sx_out[1, r], sx_out[2, r] = sx0, sx1, sx2
        sy_out[0, r], sy_out[1, r], sy_out[2, r] = sy0, sy1, sy2
        if perspective:
            v0, v1, v2 = 1.0 / w0, 1.0 / w1, 1.0 / w2
            inv_w[0, r], inv_w[1, r], inv_w[2, r] = v0, v1, v2
            view_depth[0, r], view_depth[1, r], view_depth[2, r] = w0, w1, w2
        else:
            v0, v1, v2 = nz0, nz1, nz2
            inv_w[0, r], inv_w[1, r], inv_w[2, r] = 1.0, 1.0, 1.0
            view_depth[0, r] = -(nz0 - ortho_p23) / ortho_p22
            view_depth[1, r] = -(nz1 - ortho_p23) / ortho_p22
            view_depth[2, r] = -(nz2 - ortho_p23) / ortho_p22
        e1x, e1y, e2x, e2y = sx1 - sx0, sy1 - sy0, sx2 - sx0, sy2 - sy0
        det = e1x * e2y - e2x * e1y
        det_p = 1e-300 if det == 0 else det
        d1, d2 = v1 - v0, v2 - v0
        pa = (d1 * e2y - d2 * e1y) / det_p
        pb = (e1x * d2 - e2x * d1) / det_p
        depth_plane[r, 0] = pa
        depth_plane[r, 1] = pb
        depth_plane[r, 2] = v0 + pa * (bx0 + 0.5 - sx0) + pb * (by0 + 0.5 - sy0)
        inv_det = 1.0 / det_p
        lam_plane[0, r] = e2y * inv_det
        lam_plane[1, r] = -e2x * inv_det
        lam_plane[2, r] = (e2x * sy0 - sx0 * e2y) * inv_det
        lam_plane[3, r] = -e1y * inv_det
        lam_plane[4, r] = e1x * inv_det
        lam_plane[5, r] = (sx0 * e1y - e1x * sy0) * inv_det


@njit(cache=True, inline="always")
def _bins_of(box, include, r, y0, y1, rows):  # noqa: ANN001, ANN202
    """The range [first, last + 1) of the ``rows``-row bins of rows [y0, y1) that triangle r
    overlaps (empty when ``include`` leaves it out or its box misses the rows)."""
    if include.shape[0] > 0 and not include[r]:
        return 0, 0
    ty0, ty1 = max(box[r, 1], y0), min(box[r, 3], y1 - 1)
    if ty0 > ty1:
        return 0, 0
    return (ty0 - y0) // rows, (ty1 - y0) // rows + 1


@njit(cache=True)
def _bin_triangles(box, include, y0, y1, rows):  # noqa: ANN001, ANN202
    """Triangles overlapping each ``rows``-row bin of rows [y0, y1), as CSR: (offsets
    (bins + 1,), members in ascending order)."""
    nbins = (y1 - y0 + rows - 1) // rows
    counts = np.zeros(nbins + 1, np.int64)
    n = box.shape[0]
    for r in range(n):
        first, stop = _bins_of(box, include, r, y0, y1, rows)
        for b in range(first, stop):
            counts[b + 1] += 1
    for b in range(nbins):
        counts[b + 1] += counts[b]
    members = np.empty(counts[nbins], np.int64)
    fill = counts[:nbins].copy()
    for r in range(n):
        first, stop = _bins_of(box, include, r, y0, y1, rows)
        for b in range(first, stop):
            members[fill[b]] = r
            fill[b] += 1
    return counts, members


@njit(cache=True, inline="always")
def _row_span(edge, r, oy, x_lo, x_hi):  # noqa: ANN001, ANN202
    """The x range [lo, hi] of row oy (relative to the box origin) where all three edge
    functions of triangle r are non-negative, within [x_lo, x_hi] (relative)."""
    lo, hi = x_lo, x_hi
    for k in range(3):
        e = edge[r, k] + edge[r, 6 + k] * oy
        s = edge[r, 3 + k]
        if s > 0:  # e + s·x ≥ 0  ⇔  x ≥ ceil(−e / s)
            lo = max(lo, -((e) // s))
        elif s < 0:  # x ≤ floor(e / −s)
            hi = min(hi, e // (-s))
        elif e < 0:
            return 1, 0
    return lo, hi


@njit(cache=True, inline="always")
def _write_row(
    band,
    mode,
    r,
    y,
    lo,
    hi,
    box,
    depth_plane,
    order,
    perspective,
    width,
    y0,
    y1,
    after,
    before,
    vals,
    ubits,
):  # noqa: ANN001, ANN202
    """Merges the run [lo, hi] (relative to the box's first column) of row y of triangle r into
    ``band`` by the mode's rule; ``vals``/``ubits``: a TILE-long float32 scratch and its bits."""
    bx0, bx1 = box[r, 0], box[r, 2]
    base = (y - y0) * width + bx0
    tri_bits = np.uint64(r)
    if mode == MODE_COUNT:
        for x in range(lo, hi + 1):
            band[base + x] += np.uint64(1)
        return
    if mode == MODE_PAINTER:
        painter_key = ((np.uint64(order[r]) + np.uint64(1)) << np.uint64(32)) | tri_bits
        for x in range(lo, hi + 1):
            if painter_key > band[base + x]:
                band[base + x] = painter_key
        return
    by0 = box[r, 1]
    # Tiled or not by the whole box (never the band), so that a pixel's depth key does not
    # depend on where bands or tiles of the frame begin.
    big = (bx1 - bx0) >= TILE or (box[r, 3] - by0) >= TILE
    pa, pb, pc = depth_plane[r, 0], depth_plane[r, 1], depth_plane[r, 2]
    fa, fb = np.float32(pa), np.float32(pb)
    use_after = after.shape[0] > 0
    use_before = before.shape[0] > 0
    # Depth keys stepped in float32 from the depth origin, as the reference does: the box's
    # corner, or the corner of the TILE × TILE tile of it (big boxes).
    sy0 = max((y // TILE) * TILE, by0) if big else by0
    dyf = np.float32(y - sy0)
    x = lo
    while x <= hi:
        ax = bx0 + x
        if big:
            sx0 = max((ax // TILE) * TILE, bx0)
            seg_end = min(hi, (ax // TILE) * TILE + TILE - 1 - bx0)
        else:
            sx0 = bx0
            seg_end = hi
        d0 = np.float32(pc + pa * (sx0 - bx0) + pb * (sy0 - by0))
        count = seg_end + 1 - x
        for t in range(count):  # segments lie in one tile: at most TILE pixels
            vals[t] = d0 + fa * np.float32(bx0 + x + t - sx0) + fb * dyf
            if perspective:
                vals[t] = max(vals[t], np.float32(0.0))
            else:
                vals[t] = vals[t] + np.float32(2.0)
        for t in range(count):
            if perspective:  # 1/w: larger is nearer; smaller keys must be nearer
                bits = np.uint64(0xFFFFFFFF) - np.uint64(ubits[t])
            else:
                bits = np.uint64(ubits[t])
            key = (bits << np.uint64(32)) | tri_bits
            p = base + x + t
            if use_after and not key > after[p]:
                continue
            if use_before and not key < before[p]:
                continue
            if key < band[p]:
                band[p] = key
        x = seg_end + 1


@njit(cache=True)
def raster_bins(box, include, y0, y1):  # noqa: ANN001, ANN201
    """:func:`rasterize_kernel`'s bins of rows [y0, y1): the triangles of each BIN_ROWS-row
    bin as CSR (offsets (bins + 1,) int64, members int64; ``include`` (R,) bool or (0,) for
    all) and a (bins, TILE) float32 scratch row per bin."""
    counts, members = _bin_triangles(box, include, y0, y1, BIN_ROWS)
    return counts, members, np.empty((counts.shape[0] - 1, TILE), np.float32)


@njit(cache=True, parallel=True)
def rasterize_kernel(
    edge,
    box,
    counts,
    members,
    scratch,
    depth_plane,
    order,
    perspective,
    width,
    y0,
    y1,
    after,
    before,
    mode,
    band,
):  # noqa: ANN001
    """Scan-converts rows [y0, y1) into ``band`` ((y1 − y0)·W uint64, pre-filled with the
    mode's empty value): the minimum (depth, triangle) key per pixel (MODE_DEPTH), the maximum
    (draw order, triangle) key (MODE_PAINTER), or the number of covering triangles
    (MODE_COUNT). ``counts``, ``members``, ``scratch``: :func:`raster_bins` of the rows (it
    allocates, this kernel does not: its serial twin runs without numba's runtime).
    ``after``/``before`` (pixels,) uint64 key bounds and ``order`` (R,) may be (0,) arrays for
    "none"."""
    nbins = counts.shape[0] - 1
    for b in prange(nbins):
        row0 = y0 + b * BIN_ROWS
        row1 = min(y1, row0 + BIN_ROWS)
        vals = scratch[b]
        ubits = vals.view(np.uint32)  # the bit patterns order like the non-negative values
        for m in range(counts[b], counts[b + 1]):
            r = members[m]
            bx0, bx1 = box[r, 0], box[r, 2]
            gy0, gy1 = max(box[r, 1], y0), min(box[r, 3], y1 - 1)
            for y in range(max(row0, gy0), min(row1 - 1, gy1) + 1):
                lo, hi = _row_span(edge, r, y - box[r, 1], 0, bx1 - bx0)
                if lo > hi:
                    continue
                _write_row(
                    band,
                    mode,
                    r,
                    y,
                    lo,
                    hi,
                    box,
                    depth_plane,
                    order,
                    perspective,
                    width,
                    y0,
                    y1,
                    after,
                    before,
                    vals,
                    ubits,
                )


@njit(cache=True, parallel=True)
def sweep_kernel(
    edge,
    box,
    fy,
    depth_plane,
    order,
    perspective,
    width,
    y0,
    y1,
    include,
    after,
    before,
    mode,
    band,
):  # noqa: ANN001
    """Sweep-line scan conversion of rows [y0, y1) into ``band``, merged exactly as
    :func:`rasterize_kernel` merges (same arguments, same result bit for bit).

    Per bin of BIN_ROWS rows (in parallel), the rows are swept top to bottom: an edge table of
    the bin's triangles sorted by the row they enter at (a counting sort), an active triangle
    list, and per active triangle its three edges, each active over the pixel-centre rows of
    its own y range (horizontal edges only on the row they lie on). Each active edge bounds
    the span: its crossing x = ⌈−e/s⌉ (left edges) or ⌊e/−s⌋ (right edges), kept as an exact
    integer quotient and remainder and stepped incrementally from row to row (no division per
    row), with the top-left bias already folded into e; the span between the bounds is filled.
    An inactive edge cannot exclude a pixel centre between the active ones (its line meets
    the row outside them), so the spans are the edge functions' pixels exactly.

    Args:
        fy: (3, R) float64 the fixed-point y of the oriented vertices (the rows' edge table).
    """
    counts, members = _bin_triangles(box, include, y0, y1, BIN_ROWS)
    nbins = counts.shape[0] - 1
    for b in prange(nbins):
        n = counts[b + 1] - counts[b]
        _sweep_bin(
            np.int64(b), counts, members, edge, box, fy, depth_plane, order, perspective,
            width, y0, y1, after, before, mode, band,
            np.empty(TILE, np.float32),
            np.empty(SWEEP_SCRATCH_ROWS + SWEEP_SCRATCH_PER_TRIANGLE * n, np.int64),
        )  # fmt: skip


SWEEP_SCRATCH_ROWS = 2 * (BIN_ROWS + 1)
"""int64 scratch of :func:`_sweep_bin` for its edge table (start and fill per row)."""
SWEEP_SCRATCH_PER_TRIANGLE = 2 + 8 * 3
"""int64 scratch of :func:`_sweep_bin` per triangle of the bin: its table and active-list
slots, and 8 values for each of its 3 edges."""


@njit(cache=True, _nrt=False)
def _sweep_bin(
    b, counts, members, edge, box, fy, depth_plane, order, perspective, width, y0, y1, after,
    before, mode, band, vals, scratch,
):  # fmt: skip  # noqa: ANN001, ANN202
    """Bin ``b`` of :func:`sweep_kernel`: a plain function that the kernel's ``prange`` loop
    and its serial twin both call, so that numba's parfor passes do not run over it and it
    compiles once (7.9 -> 4.6 s). Its arrays come from the caller (``vals``: (TILE,) float32;
    ``scratch``: (SWEEP_SCRATCH_ROWS + SWEEP_SCRATCH_PER_TRIANGLE n,) int64 for the bin's n
    triangles) and it is compiled without numba's runtime: reference counts on the arrays
    passed to the inlined row writer cost 15 % of the kernel (renderer.kernels.KernelTwins)."""
    row0 = y0 + b * BIN_ROWS
    row1 = min(y1, row0 + BIN_ROWS)
    ubits = vals.view(np.uint32)
    n = counts[b + 1] - counts[b]
    # The edge table: the bin's triangles bucketed by their first row in the bin.
    start = scratch[: BIN_ROWS + 1]
    fill = scratch[BIN_ROWS + 1 : SWEEP_SCRATCH_ROWS]
    start[:] = 0
    for m in range(counts[b], counts[b + 1]):
        start[max(box[members[m], 1], row0) - row0 + 1] += 1
    for i in range(BIN_ROWS):
        start[i + 1] += start[i]
    o = SWEEP_SCRATCH_ROWS
    table = scratch[o : o + n]
    for i in range(BIN_ROWS + 1):  # (a slice assignment may copy: an allocation)
        fill[i] = start[i]
    for m in range(counts[b], counts[b + 1]):
        r = members[m]
        e = max(box[r, 1], row0) - row0
        table[fill[e]] = r
        fill[e] += 1
    # The active list: triangle, and per edge the quotient, remainder, their steps per
    # row, divisor, kind (1 left bound, -1 right bound, 0 horizontal) and active rows.
    active = scratch[o + n : o + 2 * n]
    per_edge = scratch[o + 2 * n : o + SWEEP_SCRATCH_PER_TRIANGLE * n].reshape((8, n, 3))
    quot, rem, dquot, drem = per_edge[0], per_edge[1], per_edge[2], per_edge[3]
    div, kind, first, last = per_edge[4], per_edge[5], per_edge[6], per_edge[7]
    n_active = 0
    for y in range(row0, row1):
        for t in range(start[y - row0], start[y - row0 + 1]):  # edges entering at row y
            r = table[t]
            a = n_active
            active[a] = r
            oy = y - box[r, 1]
            for k in range(3):
                ya, yb = fy[(k + 1) % 3, r], fy[(k + 2) % 3, r]
                first[a, k] = np.int64(np.ceil((min(ya, yb) - HALF) / SUBPIXEL))
                last[a, k] = np.int64(np.floor((max(ya, yb) - HALF) / SUBPIXEL))
                e = edge[r, k] + edge[r, 6 + k] * oy
                s = edge[r, 3 + k]
                step = edge[r, 6 + k]
                if s == 0:
                    kind[a, k] = 0
                    quot[a, k] = e
                    dquot[a, k] = step
                    continue
                d = s if s > 0 else -s
                kind[a, k] = 1 if s > 0 else -1
                div[a, k] = d
                quot[a, k] = e // d
                rem[a, k] = e - quot[a, k] * d
                dquot[a, k] = step // d
                drem[a, k] = step - dquot[a, k] * d
            n_active += 1
        a = 0
        while a < n_active:
            r = active[a]
            lo, hi = 0, box[r, 2] - box[r, 0]
            for k in range(3):
                if y < first[a, k] or y > last[a, k]:
                    continue
                if kind[a, k] == 0:
                    if quot[a, k] < 0:
                        lo, hi = 1, 0
                elif kind[a, k] > 0:
                    lo = max(lo, -quot[a, k])
                else:
                    hi = min(hi, quot[a, k])
            if lo <= hi:
                _write_row(
                    band,
                    mode,
                    r,
                    y,
                    lo,
                    hi,
                    box,
                    depth_plane,
                    order,
                    perspective,
                    width,
                    y0,
                    y1,
                    after,
                    before,
                    vals,
                    ubits,
                )
            if y >= min(box[r, 3], row1 - 1):  # leaves the active list
                n_active -= 1
                active[a] = active[n_active]
                for k in range(3):
                    quot[a, k], rem[a, k] = quot[n_active, k], rem[n_active, k]
                    dquot[a, k], drem[a, k] = dquot[n_active, k], drem[n_active, k]
                    div[a, k], kind[a, k] = div[n_active, k], kind[n_active, k]
                    first[a, k], last[a, k] = first[n_active, k], last[n_active, k]
                continue
            for k in range(3):  # step every edge to the next row
                quot[a, k] += dquot[a, k]
                if kind[a, k] != 0:
                    rem[a, k] += drem[a, k]
                    if rem[a, k] >= div[a, k]:
                        rem[a, k] -= div[a, k]
                        quot[a, k] += 1
            a += 1


@njit(cache=True, inline="always")
def _to_source(v0, v1, v2, swapped, piece, piece_bary, out, i):  # noqa: ANN001, ANN202
    """Raster-vertex weights → weights of the source triangle's vertices (undoing the swap
    of front faces; through the piece's barycentrics for clipped triangles)."""
    if piece >= 0:
        for j in range(3):
            out[i, j] = (
                v0 * np.float64(piece_bary[piece, 0, j])
                + v1 * np.float64(piece_bary[piece, 1, j])
                + v2 * np.float64(piece_bary[piece, 2, j])
            )
    elif swapped:
        out[i, 0], out[i, 1], out[i, 2] = v0, v2, v1
    else:
        out[i, 0], out[i, 1], out[i, 2] = v0, v1, v2


@njit(cache=True, parallel=True)
def count_rows_kernel(band, empty, width, counts):  # noqa: ANN001
    """counts[y] = pixels of the band's row y (``width`` pixels) whose key is not ``empty``."""
    for y in prange(counts.shape[0]):
        total = 0
        for p in range(y * width, (y + 1) * width):
            if band[p] != empty:
                total += 1
        counts[y] = total


@njit(cache=True, parallel=True)
def covered_resolve_kernel(
    band,
    empty,
    starts,
    y0,
    width,
    source,
    front,
    lam_plane,
    inv_w,
    view_depth,
    perspective,
    perspective_correct,
    swapped,
    piece,
    piece_bary,
    derivatives,
    pixel,
    key,
    raster,
    triangle,
    faces,
    bary_out,
    depth_out,
    dx_out,
    dy_out,
):  # noqa: ANN001
    """Compaction and resolve in one pass over the band's rows: the K covered pixels in
    ascending order with their key, raster and source triangle and facing (the visibility
    buffer's index columns), and the barycentrics (in the source triangle), depth and their
    screen derivatives at their centres, in the reference's float64 arithmetic.

    Args:
        band: (rows · width,) uint64 keys; empty: the key of an uncovered pixel.
        starts: (rows,) int64 offset of each row's first covered pixel (the exclusive prefix
            sum of count_rows_kernel's counts).
        source, front: (R,) each raster triangle's source triangle and facing.
        swapped: (R,) bool: vertices 1 and 2 were swapped (an unclipped front face).
        piece: (R,) int64 piece row of ``piece_bary`` ((P, 3, 3) float32), -1 if unclipped.
        pixel, key, raster, triangle, faces: (K,) written.
        bary_out, dx_out, dy_out: (K, 3) float32; depth_out: (K,) float32: written.
    """
    correct = perspective_correct and perspective
    low = np.uint64(0xFFFFFFFF)
    for y in prange(starts.shape[0]):
        i = starts[y]
        py = np.float64(y + y0) + 0.5
        for x in range(width):
            k = band[y * width + x]
            if k == empty:
                continue
            r = np.int64(k & low)
            pixel[i] = y * width + x
            key[i] = k
            raster[i] = r
            triangle[i] = source[r]
            faces[i] = front[r]
            px = np.float64(x) + 0.5
            a1, b1, a2, b2 = lam_plane[0, r], lam_plane[1, r], lam_plane[3, r], lam_plane[4, r]
            l1 = a1 * px + b1 * py + lam_plane[2, r]
            l2 = a2 * px + b2 * py + lam_plane[5, r]
            l0 = 1.0 - l1 - l2
            iw0, iw1, iw2 = inv_w[0, r], inv_w[1, r], inv_w[2, r]
            q0, q1, q2 = l0 * iw0, l1 * iw1, l2 * iw2
            q_sum = q0 + q1 + q2
            if perspective:
                depth_out[i] = 1.0 / q_sum
            else:
                depth_out[i] = l0 * view_depth[0, r] + l1 * view_depth[1, r] + l2 * view_depth[2, r]
            inv_sum = 1.0
            if correct:
                inv_sum = 1.0 / q_sum
                v0, v1, v2 = q0 * inv_sum, q1 * inv_sum, q2 * inv_sum
            else:
                v0, v1, v2 = l0, l1, l2
            _to_source(v0, v1, v2, swapped[r], piece[r], piece_bary, bary_out, i)
            if derivatives:
                dlx0, dlx1, dlx2 = -(a1 + a2), a1, a2
                dly0, dly1, dly2 = -(b1 + b2), b1, b2
                if correct:
                    dqx0, dqx1, dqx2 = dlx0 * iw0, dlx1 * iw1, dlx2 * iw2
                    dqy0, dqy1, dqy2 = dly0 * iw0, dly1 * iw1, dly2 * iw2
                    sx = dqx0 + dqx1 + dqx2
                    sy = dqy0 + dqy1 + dqy2
                    dlx0, dlx1, dlx2 = (
                        (dqx0 - v0 * sx) * inv_sum,
                        (dqx1 - v1 * sx) * inv_sum,
                        (dqx2 - v2 * sx) * inv_sum,
                    )
                    dly0, dly1, dly2 = (
                        (dqy0 - v0 * sy) * inv_sum,
                        (dqy1 - v1 * sy) * inv_sum,
                        (dqy2 - v2 * sy) * inv_sum,
                    )
                _to_source(dlx0, dlx1, dlx2, swapped[r], piece[r], piece_bary, dx_out, i)
                _to_source(dly0, dly1, dly2, swapped[r], piece[r], piece_bary, dy_out, i)
            i += 1


# serial twins (renderer.kernels); the setup kernels' own for few triangles (their ``source``,
# ``idx``: the candidates). On many triangles these three kernels' serial twins measured 3-11×
# slower than the parallel kernels on one thread (sphere_1m at 1024², CPU ms: setup_keep 174
# against 16, rasterize 86 against 28, setup 63 against 18), so they run parallel there. That
# was the twins' reference counting: compiled without numba's runtime they take what the
# parallel kernels take (bench/bench_twins.py, sphere_1m, one thread: setup_keep 21.6 against
# 21.7 ms, setup 17.0 against 16.2, rasterize 18.0 against 16.1), and 8-10× less than before
# on small_scene's 364 triangles.
with_serial_twins(
    globals(),
    {"setup_keep_kernel": 5, "setup_kernel": 5, "viewport_kernel": 0},
    large_arg={"setup_keep_kernel": 5, "setup_kernel": 5, "rasterize_kernel": 0},
    allocating={"sweep_kernel"},
)

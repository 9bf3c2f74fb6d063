"""Compiled kernels of the classic hidden-surface algorithms (Sutherland, Sproull and
Schumacker, "A characterization of ten hidden-surface algorithms", 1974), numba.

Every algorithm decides, per pixel centre (per supersample), which raster triangle is visible,
and writes ``(1 << 32) | raster triangle`` into the band's key buffer (0: nothing); the
visibility resolve then computes barycentrics and depth from that triangle exactly as it does
for the z-buffer. Coverage always comes from the rasterizer's exact fixed-point edge functions
(:func:`renderer.pipeline.rasterize_kernels._row_span`), so an algorithm that picks the same
triangle as the z-buffer gives the same ids, depth, labels and colour.

- :func:`newell_kernel`: Newell, Newell and Sancha's depth sort in screen space (x, y and the
  nearness q = 1/w, which is linear in x and y on a triangle, so screen-space planes are the
  projective images of the 3-D ones): the list sorted by farthest point, the five overlap
  tests, reordering with marks, splitting along the other polygon's plane on cycles and
  penetration. Output: a paint list.
- :func:`bsp_build_kernel` / :func:`bsp_order_kernel`: a Fuchs-Kedem-Naylor BSP tree of the
  world-space triangles (autopartition: each node's plane is the first triangle of its list,
  straddling triangles split), then an in-order traversal back to front from the eye. Output:
  a paint list.
- :func:`paint_kernel`: paints a paint list: fragments in order, each a raster triangle
  restricted to the pixels on given sides of its split lines (screen-linear functions, the
  same float64 expression for both pieces, so the pieces of a triangle partition its pixels).
- :func:`warnock_kernel`: area subdivision from 32 × 32 windows down to the pixel.
- :func:`watkins_kernel`: the scan-line algorithm: per row, the active polygons' spans, cut
  at every span end into segments, each resolved by depth at its ends and subdivided where
  the nearest polygon differs.

Warnock's and Watkins's per-pixel decisions compare the z-buffer's own float32 depth keys
(:func:`_depth_key`), so where they decide per pixel they decide as the z-buffer does.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from renderer.pipeline.rasterize_kernels import BIN_ROWS, TILE, _bin_triangles, _row_span

VISIBLE_TAG = np.uint64(1) << np.uint64(32)
"""High word of a visible pixel's key (0 is an empty pixel)."""
WINDOW = 32
"""Warnock's root windows are WINDOW × WINDOW pixels (one per parallel task)."""
MAX_POLY = 16
"""Vertices a split polygon may have; a polygon that would have more is not split again."""

STATUS_OK, STATUS_FRAGMENTS = 0, 1


# --- shared helpers ---------------------------------------------------------------------------


@njit(cache=True, inline="always")
def _depth_key(depth_plane, box, r, x, y, y0, y1, perspective, scratch, scratch_bits):  # noqa: ANN001, ANN202
    """The z-buffer's packed (depth, triangle) key of raster triangle r at pixel (x, y) of the
    band [y0, y1): the same float32 steps from the same span origin as
    ``rasterize_kernels._write_row``, so comparisons give the z-buffer's decision."""
    bx0, bx1 = box[r, 0], box[r, 2]
    gy0, gy1 = max(box[r, 1], y0), min(box[r, 3], y1 - 1)
    big = (bx1 - bx0) >= TILE or (gy1 - gy0) >= TILE
    pa, pb, pc = depth_plane[r, 0], depth_plane[r, 1], depth_plane[r, 2]
    sy0 = max((y // TILE) * TILE, gy0) if big else gy0
    sx0 = max((x // TILE) * TILE, bx0) if big else bx0
    d0 = np.float32(pc + pa * (sx0 - bx0) + pb * (sy0 - box[r, 1]))
    v = d0 + np.float32(pa) * np.float32(x - sx0) + np.float32(pb) * np.float32(y - sy0)
    if perspective:
        scratch[0] = max(v, np.float32(0.0))
        bits = np.uint64(0xFFFFFFFF) - np.uint64(scratch_bits[0])
    else:
        scratch[0] = v + np.float32(2.0)
        bits = np.uint64(scratch_bits[0])
    return (bits << np.uint64(32)) | np.uint64(r)


@njit(cache=True, inline="always")
def _edge_at(edge, box, r, k, x, y):  # noqa: ANN001, ANN202
    """Edge function k of raster triangle r at pixel (x, y) (exact int64, bias included)."""
    return edge[r, k] + edge[r, 3 + k] * (x - box[r, 0]) + edge[r, 6 + k] * (y - box[r, 1])


@njit(cache=True, inline="always")
def _covers(edge, box, r, x, y):  # noqa: ANN001, ANN202
    """Whether raster triangle r covers pixel (x, y)'s centre (the rasterizer's exact test)."""
    for k in range(3):  # noqa: SIM110 - numba compiles no generator expressions
        if _edge_at(edge, box, r, k, x, y) < 0:
            return False
    return True


@njit(cache=True, inline="always")
def _split_polygon(poly, n, f, front, back):  # noqa: ANN001, ANN202
    """Sutherland-Hodgman split of the convex polygon ``poly[:n]`` ((n, D)) by the values
    ``f[:n]`` of a linear function at its vertices: the part where f > 0 into ``front``, the
    rest into ``back``. Returns the vertex counts (n_front, n_back)."""
    nf = 0
    nb = 0
    dims = poly.shape[1]
    for i in range(n):
        j = (i + 1) % n
        fi, fj = f[i], f[j]
        if fi > 0:
            front[nf, :dims] = poly[i]
            nf += 1
        else:
            back[nb, :dims] = poly[i]
            nb += 1
        if (fi > 0) != (fj > 0):
            t = fi / (fi - fj)
            for d in range(dims):
                v = poly[i, d] + t * (poly[j, d] - poly[i, d])
                front[nf, d] = v
                back[nb, d] = v
            nf += 1
            nb += 1
    return nf, nb


# --- painting a paint list ---------------------------------------------------------------------


@njit(cache=True, parallel=True)
def paint_kernel(
    edge, box, item_raster, item_box, cons_start, cons, cons_side, width, y0, y1, band
):  # noqa: ANN001
    """Paints the paint list's items in order into rows [y0, y1) of ``band`` (later ones
    overwrite earlier ones: the painter's rule).

    Args:
        item_raster: (I,) int64 raster triangle of each item, in paint order.
        item_box: (I, 4) int64 its raster triangle's box (for the bins).
        cons_start: (I + 1,) int64 CSR offsets into ``cons``.
        cons: (C, 3) float64 split lines a·x + b·y + c at pixel centres (x + ½, y + ½).
        cons_side: (C,) int64 +1: the item keeps the pixels where the value is > 0; -1: ≤ 0.
        band: ((y1 − y0)·W,) uint64, written.
    """
    empty = np.zeros(0, np.bool_)
    counts, members = _bin_triangles(item_box, empty, y0, y1, BIN_ROWS)
    nbins = counts.shape[0] - 1
    for b in prange(nbins):
        row0 = y0 + b * BIN_ROWS
        row1 = min(y1, row0 + BIN_ROWS)
        for m in range(counts[b], counts[b + 1]):
            i = members[m]
            r = item_raster[i]
            bx0, bx1 = box[r, 0], box[r, 2]
            key = VISIBLE_TAG | np.uint64(r)
            c0, c1 = cons_start[i], cons_start[i + 1]
            for y in range(max(row0, box[r, 1]), min(row1 - 1, box[r, 3]) + 1):
                lo, hi = _row_span(edge, r, y - box[r, 1], 0, bx1 - bx0)
                base = (y - y0) * width + bx0
                cy = y + 0.5
                for x in range(lo, hi + 1):
                    cx = bx0 + x + 0.5
                    keep = True
                    for c in range(c0, c1):
                        v = cons[c, 0] * cx + cons[c, 1] * cy + cons[c, 2]
                        if (v > 0) != (cons_side[c] > 0):
                            keep = False
                            break
                    if keep:
                        band[base + x] = key


@njit(cache=True)
def chain_offsets_kernel(frag_of_item, chain_head, chain_prev):  # noqa: ANN001, ANN202
    """(I + 1,) CSR offsets of each item's constraint chain (walked from its fragment's head
    through ``chain_prev``)."""
    n_items = frag_of_item.shape[0]
    start = np.zeros(n_items + 1, np.int64)
    for i in range(n_items):
        c = chain_head[frag_of_item[i]]
        k = 0
        while c >= 0:
            k += 1
            c = chain_prev[c]
        start[i + 1] = start[i] + k
    return start


@njit(cache=True)
def chain_lines_kernel(
    frag_of_item, chain_head, chain_prev, line, side, cons_start, cons, cons_side
):  # noqa: ANN001
    """Copies each item's chain of screen lines (C, 3) and sides into its CSR rows."""
    for i in range(frag_of_item.shape[0]):
        c = chain_head[frag_of_item[i]]
        k = cons_start[i]
        while c >= 0:
            cons[k, 0], cons[k, 1], cons[k, 2] = line[c, 0], line[c, 1], line[c, 2]
            cons_side[k] = side[c]
            k += 1
            c = chain_prev[c]


# --- Newell, Newell and Sancha ---------------------------------------------------------------


@njit(cache=True, inline="always")
def _plane_at(plane, r, x, y):  # noqa: ANN001, ANN202
    return plane[r, 0] * x + plane[r, 1] * y + plane[r, 2]


@njit(cache=True, inline="always")
def _newell_side(poly_v, ps, pn, plane, r, eps):  # noqa: ANN001, ANN202
    """(min, max) over a polygon's vertices of q − plane_r(x, y): its position against the
    plane of raster triangle r (> 0: nearer the viewer)."""
    lo, hi = np.inf, -np.inf
    for i in range(ps, ps + pn):
        f = poly_v[i, 2] - _plane_at(plane, r, poly_v[i, 0], poly_v[i, 1])
        lo = min(lo, f)
        hi = max(hi, f)
    return lo, hi


@njit(cache=True, inline="always")
def _projections_disjoint(poly_v, ps, pn, qs, qn):  # noqa: ANN001, ANN202
    """Test 5: the screen projections of two convex polygons do not overlap (a separating
    edge of either; touching counts as overlapping)."""
    for which in range(2):
        s, n, os, on = (ps, pn, qs, qn) if which == 0 else (qs, qn, ps, pn)
        area = 0.0
        for i in range(n):
            j = s + (i + 1) % n
            area += poly_v[s + i, 0] * poly_v[j, 1] - poly_v[j, 0] * poly_v[s + i, 1]
        sign = 1.0 if area > 0 else -1.0
        for i in range(n):
            ax, ay = poly_v[s + i, 0], poly_v[s + i, 1]
            j = s + (i + 1) % n
            ex, ey = poly_v[j, 0] - ax, poly_v[j, 1] - ay
            separated = True
            for t in range(os, os + on):  # all of the other polygon strictly outside
                cross = ex * (poly_v[t, 1] - ay) - ey * (poly_v[t, 0] - ax)
                if cross * sign >= 0:
                    separated = False
                    break
            if separated:
                return True
    return False


@njit(cache=True)
def _newell_scan(
    lst, head, tail, disorder_end, f_ext, f_raster, f_start, f_n, f_mark, verts, plane, eps
):  # noqa: ANN001, ANN202
    """One pass of Newell's tests of the list's head P against every Q that overlaps it in
    depth. Returns (action, victim, by, victim position, cycles left unsplit): action 0 paints
    P, 1 moves the Q at the victim position to the head, 2 splits the victim along the plane of
    raster triangle ``by``."""
    p = lst[head]
    cycles = 0
    action = 0  # 0 paint p, 1 moved q to the head, 2 split (victim, by)
    victim = -1
    by = -1
    victim_pos = -1
    j = head + 1
    while j < tail:
        q = lst[j]
        j += 1
        if f_ext[q, 4] >= f_ext[p, 5] - eps:  # Q's farthest point is nearer than P's nearest
            if j - 1 > disorder_end:
                break  # the rest is sorted: no later Q overlaps P in depth
            continue
        pe, qe = f_ext[p], f_ext[q]
        if pe[1] < qe[0] or qe[1] < pe[0]:  # test 1: x extents disjoint
            continue
        if pe[3] < qe[2] or qe[3] < pe[2]:  # test 2: y extents disjoint
            continue
        rp, rq = f_raster[p], f_raster[q]
        p_lo, p_hi = _newell_side(verts, f_start[p], f_n[p], plane, rq, eps)
        if p_hi <= eps:  # test 3: P wholly behind Q's plane
            continue
        q_lo, q_hi = _newell_side(verts, f_start[q], f_n[q], plane, rp, eps)
        if q_lo >= -eps:  # test 4: Q wholly in front of P's plane
            continue
        if _projections_disjoint(verts, f_start[p], f_n[p], f_start[q], f_n[q]):  # test 5
            continue
        # P may obscure Q. Can Q go first instead (tests 3' and 4')?
        if q_hi <= eps or p_lo >= -eps:
            if not f_mark[q]:
                action = 1
                victim_pos = j - 1
                break
            # Q was moved ahead once already: a cycle. Split one along the other's plane.
            if q_lo < -eps and q_hi > eps:
                action, victim, by, victim_pos = 2, q, rp, j - 1
            elif p_lo < -eps and p_hi > eps:
                action, victim, by, victim_pos = 2, p, rq, head
            else:
                cycles += 1
                continue
            break
        # Neither order works: they penetrate; P straddles Q's plane (tests 3 and 4' failed).
        if p_lo < -eps and p_hi > eps:
            action, victim, by, victim_pos = 2, p, rq, head
        else:
            action, victim, by, victim_pos = 2, q, rp, j - 1
        break
    return action, victim, by, victim_pos, cycles


@njit(cache=True)
def newell_kernel(poly_xyq, plane, max_fragments, eps):  # noqa: ANN001, ANN202
    """Newell-Newell-Sancha depth sort of R raster triangles.

    Args:
        poly_xyq: (R, 3, 3) float64 screen x, y (snapped, pixels) and nearness q (larger is
            nearer) of each raster triangle's vertices.
        plane: (R, 3) float64 each triangle's plane q = a·x + b·y + c.
        max_fragments: the most fragments (triangles and split pieces) allowed.
        eps: tolerance of the plane tests, in q units.

    Returns:
        (status, paint order (I,) of fragment ids, fragment raster triangle (F,), fragment
        constraint chain head (F,), constraint lines (C, 3), sides (C,), previous constraint
        (C,), splits, unresolved cycles).
    """
    n0 = poly_xyq.shape[0]
    cap = max(max_fragments, n0) + 1
    grow = n0 * 2 + 16
    # Fragments: raster triangle, polygon (vertex pool), extents, constraint chain.
    f_raster = np.empty(grow, np.int64)
    f_start = np.empty(grow, np.int64)
    f_n = np.empty(grow, np.int64)
    f_ext = np.empty((grow, 6), np.float64)  # xmin, xmax, ymin, ymax, qmin, qmax
    f_chain = np.empty(grow, np.int64)
    f_mark = np.zeros(grow, np.bool_)
    verts = np.empty((n0 * 3 + 64, 3), np.float64)
    c_line = np.empty((64, 3), np.float64)
    c_side = np.empty(64, np.int64)
    c_prev = np.empty(64, np.int64)
    n_frag = 0
    n_vert = 0
    n_cons = 0
    for r in range(n0):
        f_raster[r] = r
        f_start[r] = 3 * r
        f_n[r] = 3
        f_chain[r] = -1
        for k in range(3):
            verts[3 * r + k] = poly_xyq[r, k]
    n_frag = n0
    n_vert = 3 * n0
    for f in range(n0):
        s = f_start[f]
        f_ext[f, 0] = min(verts[s, 0], min(verts[s + 1, 0], verts[s + 2, 0]))
        f_ext[f, 1] = max(verts[s, 0], max(verts[s + 1, 0], verts[s + 2, 0]))
        f_ext[f, 2] = min(verts[s, 1], min(verts[s + 1, 1], verts[s + 2, 1]))
        f_ext[f, 3] = max(verts[s, 1], max(verts[s + 1, 1], verts[s + 2, 1]))
        f_ext[f, 4] = min(verts[s, 2], min(verts[s + 1, 2], verts[s + 2, 2]))
        f_ext[f, 5] = max(verts[s, 2], max(verts[s + 1, 2], verts[s + 2, 2]))
    # The list, farthest point first; its free slots in front of ``head`` take split pieces.
    order = np.argsort(f_ext[:n0, 4], kind="mergesort")
    lst = np.empty(cap, np.int64)
    head = cap - n0
    tail = cap
    lst[head:] = order
    out = np.empty(cap, np.int64)
    n_out = 0
    marked = np.empty(cap, np.int64)
    n_marked = 0
    splits = 0
    unresolved = 0
    fbuf = np.empty(MAX_POLY, np.float64)
    front = np.empty((2 * MAX_POLY + 2, 3), np.float64)
    back = np.empty((2 * MAX_POLY + 2, 3), np.float64)
    disorder_end = head - 1  # lst[head : disorder_end + 1] may be out of order (moves)
    while head < tail:
        p = lst[head]
        action, victim, by, victim_pos, cycles = _newell_scan(
            lst, head, tail, disorder_end, f_ext, f_raster, f_start, f_n, f_mark, verts, plane, eps
        )
        unresolved += cycles
        if action == 0:
            out[n_out] = p
            n_out += 1
            head += 1
            for i in range(n_marked):
                f_mark[marked[i]] = False
            n_marked = 0
            continue
        if action == 1:
            disorder_end = max(disorder_end, victim_pos)
            q = lst[victim_pos]
            for i in range(victim_pos, head, -1):
                lst[i] = lst[i - 1]
            lst[head] = q
            f_mark[q] = True
            marked[n_marked] = q
            n_marked += 1
            continue
        # Split ``victim`` by the plane of raster triangle ``by``.
        s, n = f_start[victim], f_n[victim]
        rv = f_raster[victim]
        for i in range(n):
            fbuf[i] = verts[s + i, 2] - _plane_at(plane, by, verts[s + i, 0], verts[s + i, 1])
        nf, nb = _split_polygon(verts[s : s + n], n, fbuf, front, back)
        if nf < 3 or nb < 3 or nf > MAX_POLY or nb > MAX_POLY:
            # No useful split (a sliver, or too many vertices): paint P where it stands.
            unresolved += 1
            out[n_out] = p
            n_out += 1
            head += 1
            for i in range(n_marked):
                f_mark[marked[i]] = False
            n_marked = 0
            continue
        if n_frag + 2 > max_fragments:
            return (
                STATUS_FRAGMENTS,
                out[:n_out],
                f_raster[:n_frag],
                f_chain[:n_frag],
                c_line[:n_cons],
                c_side[:n_cons],
                c_prev[:n_cons],
                splits,
                unresolved,
            )
        splits += 1
        # Grow the pools.
        if n_frag + 2 > f_raster.shape[0]:
            size = 2 * f_raster.shape[0]
            f_raster = _grow1(f_raster, size)
            f_start = _grow1(f_start, size)
            f_n = _grow1(f_n, size)
            f_chain = _grow1(f_chain, size)
            f_ext = _grow2(f_ext, size)
            f_mark = _grow1b(f_mark, size)
        if n_vert + nf + nb > verts.shape[0]:
            verts = _grow2(verts, 2 * (n_vert + nf + nb))
        if n_cons + 2 > c_line.shape[0]:
            c_line = _grow2(c_line, 2 * c_line.shape[0])
            c_side = _grow1(c_side, 2 * c_side.shape[0])
            c_prev = _grow1(c_prev, 2 * c_prev.shape[0])
        # The split line on the victim's pixels: plane_v(x, y) − plane_by(x, y).
        la = plane[rv, 0] - plane[by, 0]
        lb = plane[rv, 1] - plane[by, 1]
        lc = plane[rv, 2] - plane[by, 2]
        pieces = (n_frag, n_frag + 1)
        for t in range(2):
            g = pieces[t]
            m = nf if t == 0 else nb
            src = front if t == 0 else back
            f_raster[g] = rv
            f_start[g] = n_vert
            f_n[g] = m
            f_mark[g] = False
            for i in range(m):
                verts[n_vert + i] = src[i]
            n_vert += m
            c_line[n_cons, 0], c_line[n_cons, 1], c_line[n_cons, 2] = la, lb, lc
            c_side[n_cons] = 1 if t == 0 else -1
            c_prev[n_cons] = f_chain[victim]
            f_chain[g] = n_cons
            n_cons += 1
            st = f_start[g]
            f_ext[g, 0] = f_ext[g, 2] = f_ext[g, 4] = np.inf
            f_ext[g, 1] = f_ext[g, 3] = f_ext[g, 5] = -np.inf
            for i in range(st, st + m):
                for d in range(3):
                    f_ext[g, 2 * d] = min(f_ext[g, 2 * d], verts[i, d])
                    f_ext[g, 2 * d + 1] = max(f_ext[g, 2 * d + 1], verts[i, d])
        n_frag += 2
        # Take the victim out of the list, then insert both pieces by their farthest point.
        keep_head = victim_pos != head
        for i in range(victim_pos, head, -1):
            lst[i] = lst[i - 1]
        head += 1
        for t in range(2):
            head = _insert_sorted(lst, head, tail, pieces[t], f_ext[:, 4], keep_head)
    return (
        STATUS_OK,
        out[:n_out],
        f_raster[:n_frag],
        f_chain[:n_frag],
        c_line[:n_cons],
        c_side[:n_cons],
        c_prev[:n_cons],
        splits,
        unresolved,
    )


@njit(cache=True, inline="always")
def _insert_sorted(lst, head, tail, x, key, keep_head):  # noqa: ANN001, ANN202
    """Inserts x into lst[head:tail] by ``key`` using the free slot at head − 1, leaving the
    current head element first when ``keep_head``. Returns the new head."""
    head -= 1
    pos = head
    if keep_head:
        lst[head] = lst[head + 1]
        pos = head + 1
    while pos + 1 < tail and key[lst[pos + 1]] < key[x]:
        lst[pos] = lst[pos + 1]
        pos += 1
    lst[pos] = x
    return head


@njit(cache=True)
def _grow1(a, size):  # noqa: ANN001, ANN202
    b = np.empty(size, a.dtype)
    b[: a.shape[0]] = a
    return b


@njit(cache=True)
def _grow1b(a, size):  # noqa: ANN001, ANN202
    b = np.zeros(size, np.bool_)
    b[: a.shape[0]] = a
    return b


@njit(cache=True)
def _grow2(a, size):  # noqa: ANN001, ANN202
    b = np.empty((size, a.shape[1]), a.dtype)
    b[: a.shape[0]] = a
    return b


# --- Fuchs, Kedem and Naylor's BSP tree -------------------------------------------------------


@njit(cache=True)
def bsp_build_kernel(tri_world, max_fragments, eps):  # noqa: ANN001, ANN202
    """Builds a BSP tree over T world-space triangles (autopartition).

    Each node takes the plane of the first fragment of its list; the others go to its back
    list, its front list or (coplanar) its own list; a fragment that straddles the plane is
    split (Sutherland-Hodgman) into a front piece (plane value > 0) and a back piece (≤ 0),
    which remember the split plane and side. Lists are linked lists relinked in place, so
    memory is O(fragments), whatever the tree's depth.

    Args:
        tri_world: (T, 3, 3) float64 world positions of each triangle's vertices.
        max_fragments: the most fragments (triangles and pieces) allowed.
        eps: distance below which a vertex counts as on a plane (world units).

    Returns:
        (status, fragment source triangle (F,), node plane (N, 4) (n, d), node first
        coplanar fragment (N,), fragment next in its node's list (F,), node front child (N,),
        node back child (N,), fragment constraint chain head (F,), constraint planes (C, 4),
        sides (C,), previous (C,), splits).
    """
    t0 = tri_world.shape[0]
    size = 2 * t0 + 16
    f_src = np.empty(size, np.int64)
    f_start = np.empty(size, np.int64)
    f_n = np.empty(size, np.int64)
    f_next = np.empty(size, np.int64)
    f_chain = np.empty(size, np.int64)
    verts = np.empty((3 * t0 + 64, 3), np.float64)
    c_plane = np.empty((64, 4), np.float64)
    c_side = np.empty(64, np.int64)
    c_prev = np.empty(64, np.int64)
    for t in range(t0):
        f_src[t] = t
        f_start[t] = 3 * t
        f_n[t] = 3
        f_next[t] = t + 1 if t + 1 < t0 else -1
        f_chain[t] = -1
        for k in range(3):
            verts[3 * t + k] = tri_world[t, k]
    n_frag, n_vert, n_cons = t0, 3 * t0, 0
    n_plane = np.empty((size, 4), np.float64)
    n_list = np.empty(size, np.int64)
    n_front = np.full(size, -1, np.int64)
    n_back = np.full(size, -1, np.int64)
    n_nodes = 0
    # Work stack: (list head, parent node, 0 front / 1 back child; -1 parent for the root).
    stack = np.empty((size, 3), np.int64)
    sp = 0
    if t0 > 0:
        stack[0, 0], stack[0, 1], stack[0, 2] = 0, -1, 0
        sp = 1
    splits = 0
    fbuf = np.empty(MAX_POLY, np.float64)
    front = np.empty((2 * MAX_POLY + 2, 3), np.float64)
    back = np.empty((2 * MAX_POLY + 2, 3), np.float64)
    while sp > 0:
        sp -= 1
        head, parent, side = stack[sp, 0], stack[sp, 1], stack[sp, 2]
        if n_nodes >= n_plane.shape[0]:
            n_plane = _grow2(n_plane, 2 * n_plane.shape[0])
            n_list = _grow1(n_list, 2 * n_list.shape[0])
            n_front = _grow_fill(n_front, 2 * n_front.shape[0])
            n_back = _grow_fill(n_back, 2 * n_back.shape[0])
        node = n_nodes
        n_nodes += 1
        if parent >= 0:
            if side == 0:
                n_front[parent] = node
            else:
                n_back[parent] = node
        # The splitting plane: the first fragment's (a triangle's plane: pieces keep it).
        s = f_start[head]
        e1 = verts[s + 1] - verts[s]
        e2 = verts[s + 2] - verts[s]
        nx = e1[1] * e2[2] - e1[2] * e2[1]
        ny = e1[2] * e2[0] - e1[0] * e2[2]
        nz = e1[0] * e2[1] - e1[1] * e2[0]
        norm = np.sqrt(nx * nx + ny * ny + nz * nz)
        if norm == 0:
            norm = 1.0
        nx, ny, nz = nx / norm, ny / norm, nz / norm
        nd = -(nx * verts[s, 0] + ny * verts[s, 1] + nz * verts[s, 2])
        n_plane[node, 0], n_plane[node, 1], n_plane[node, 2], n_plane[node, 3] = nx, ny, nz, nd
        coplanar, front_head, back_head, straddle = -1, -1, -1, -1
        f = head
        while f >= 0:  # the hot loop: classification only (no calls, no reallocation)
            nxt = f_next[f]
            s, n = f_start[f], f_n[f]
            lo, hi = np.inf, -np.inf
            for i in range(n):
                v = nx * verts[s + i, 0] + ny * verts[s + i, 1] + nz * verts[s + i, 2] + nd
                lo = min(lo, v)
                hi = max(hi, v)
            if f == head or (lo >= -eps and hi <= eps):
                f_next[f] = coplanar
                coplanar = f
            elif lo >= -eps:
                f_next[f] = front_head
                front_head = f
            elif hi <= eps:
                f_next[f] = back_head
                back_head = f
            else:
                f_next[f] = straddle
                straddle = f
            f = nxt
        f = straddle
        while f >= 0:  # split the straddling fragments into a front and a back piece
            nxt = f_next[f]
            s, n = f_start[f], f_n[f]
            for i in range(n):
                fbuf[i] = nx * verts[s + i, 0] + ny * verts[s + i, 1] + nz * verts[s + i, 2] + nd
            nf, nb = _split_polygon(verts[s : s + n], n, fbuf, front, back)
            if nf > MAX_POLY or nb > MAX_POLY:  # too many splits: keep it whole, by centre
                if fbuf[:n].sum() > 0:
                    f_next[f] = front_head
                    front_head = f
                else:
                    f_next[f] = back_head
                    back_head = f
                f = nxt
                continue
            if n_frag + 2 > max_fragments:
                return (STATUS_FRAGMENTS, f_src[:n_frag], n_plane[:n_nodes], n_list[:n_nodes],
                        f_next[:n_frag], n_front[:n_nodes], n_back[:n_nodes], f_chain[:n_frag],
                        c_plane[:n_cons], c_side[:n_cons], c_prev[:n_cons], splits)  # fmt: skip
            splits += 1
            if n_frag + 2 > f_src.shape[0]:
                grown = 2 * f_src.shape[0]
                f_src = _grow1(f_src, grown)
                f_start = _grow1(f_start, grown)
                f_n = _grow1(f_n, grown)
                f_next = _grow1(f_next, grown)
                f_chain = _grow1(f_chain, grown)
            if n_vert + nf + nb > verts.shape[0]:
                verts = _grow2(verts, 2 * (n_vert + nf + nb))
            if n_cons + 2 > c_plane.shape[0]:
                c_plane = _grow2(c_plane, 2 * c_plane.shape[0])
                c_side = _grow1(c_side, 2 * c_side.shape[0])
                c_prev = _grow1(c_prev, 2 * c_prev.shape[0])
            for t in range(2):
                g = n_frag + t
                m = nf if t == 0 else nb
                src = front if t == 0 else back
                f_src[g] = f_src[f]
                f_start[g] = n_vert
                f_n[g] = m
                for i in range(m):
                    verts[n_vert + i] = src[i]
                n_vert += m
                c_plane[n_cons, 0], c_plane[n_cons, 1] = nx, ny
                c_plane[n_cons, 2], c_plane[n_cons, 3] = nz, nd
                c_side[n_cons] = 1 if t == 0 else -1
                c_prev[n_cons] = f_chain[f]
                f_chain[g] = n_cons
                n_cons += 1
                if t == 0:
                    f_next[g] = front_head
                    front_head = g
                else:
                    f_next[g] = back_head
                    back_head = g
            n_frag += 2
            f = nxt
        n_list[node] = coplanar
        if sp + 2 > stack.shape[0]:
            stack = _grow2(stack, 2 * stack.shape[0])
        if back_head >= 0:
            stack[sp, 0], stack[sp, 1], stack[sp, 2] = back_head, node, 1
            sp += 1
        if front_head >= 0:
            stack[sp, 0], stack[sp, 1], stack[sp, 2] = front_head, node, 0
            sp += 1
    return (
        STATUS_OK,
        f_src[:n_frag],
        n_plane[:n_nodes],
        n_list[:n_nodes],
        f_next[:n_frag],
        n_front[:n_nodes],
        n_back[:n_nodes],
        f_chain[:n_frag],
        c_plane[:n_cons],
        c_side[:n_cons],
        c_prev[:n_cons],
        splits,
    )


@njit(cache=True)
def _grow_fill(a, size):  # noqa: ANN001, ANN202
    b = np.full(size, -1, np.int64)
    b[: a.shape[0]] = a
    return b


@njit(cache=True)
def bsp_order_kernel(n_plane, n_list, f_next, n_front, n_back, eye):  # noqa: ANN001, ANN202
    """The fragments back to front from ``eye`` ((4,): a point with w = 1, or a direction
    towards the viewer with w = 0 for orthographic views): at each node, the subtree on the
    far side of its plane, then the node's own fragments, then the near subtree.

    Returns:
        (F_drawn,) int64 fragment ids in paint order.
    """
    nodes = n_plane.shape[0]
    out = np.empty(f_next.shape[0], np.int64)
    n_out = 0
    if nodes == 0:
        return out[:0]
    # Explicit stack of (node, state): state 0 = descend far side, 1 = emit and go near.
    stack = np.empty((nodes + 1, 2), np.int64)
    sp = 1
    stack[0, 0], stack[0, 1] = 0, 0
    while sp > 0:
        node, state = stack[sp - 1, 0], stack[sp - 1, 1]
        pl = n_plane[node]
        side = pl[0] * eye[0] + pl[1] * eye[1] + pl[2] * eye[2] + pl[3] * eye[3]
        near, far = (n_front[node], n_back[node]) if side > 0 else (n_back[node], n_front[node])
        if state == 0:
            stack[sp - 1, 1] = 1
            if far >= 0:
                stack[sp, 0], stack[sp, 1] = far, 0
                sp += 1
            continue
        sp -= 1
        f = n_list[node]
        while f >= 0:
            out[n_out] = f
            n_out += 1
            f = f_next[f]
        if near >= 0:
            stack[sp, 0], stack[sp, 1] = near, 0
            sp += 1
    return out[:n_out]


@njit(cache=True, parallel=True)
def bsp_items_kernel(
    order,
    f_src,
    f_chain,
    c_plane,
    c_side,
    c_prev,
    raster_start,
    raster_of_source,
    raster_world,
    lam_plane,
    inv_w,
    item_start,
    item_raster,
    cons_start,
    cons,
    cons_side,
):  # noqa: ANN001
    """The paint list of a BSP order: one item per (fragment, raster triangle of its source),
    each split plane n·P + d turned into a screen-linear line on that raster triangle:
    Σ_k λ_k(x, y) s_k / w_k with s_k the plane's value at raster vertex k, whose sign is the
    plane's side of the surface point seen through pixel (x, y).

    Args:
        order: (D,) fragments in paint order; item_start: (D + 1,) offsets of their items.
        raster_start, raster_of_source: CSR of each source triangle's raster triangles.
        raster_world: (R, 3, 3) world positions of each raster triangle's (oriented) vertices.
        lam_plane: (6, R), inv_w: (3, R) the setup's screen barycentric planes and 1/w.
        item_raster, cons_start, cons, cons_side: written (cons_start[0] = 0 is preset and
            cons_start holds the chain lengths' running sums).
    """
    for d in prange(order.shape[0]):
        f = order[d]
        src = f_src[f]
        i = item_start[d]
        for ri in range(raster_start[src], raster_start[src + 1]):
            r = raster_of_source[ri]
            item_raster[i] = r
            c_out = cons_start[i]
            c = f_chain[f]
            while c >= 0:
                s0 = s1 = s2 = 0.0
                for k in range(3):
                    v = (
                        c_plane[c, 0] * raster_world[r, k, 0]
                        + c_plane[c, 1] * raster_world[r, k, 1]
                        + c_plane[c, 2] * raster_world[r, k, 2]
                        + c_plane[c, 3]
                    ) * inv_w[k, r]
                    if k == 0:
                        s0 = v
                    elif k == 1:
                        s1 = v
                    else:
                        s2 = v
                d1, d2 = s1 - s0, s2 - s0
                cons[c_out, 0] = lam_plane[0, r] * d1 + lam_plane[3, r] * d2
                cons[c_out, 1] = lam_plane[1, r] * d1 + lam_plane[4, r] * d2
                cons[c_out, 2] = s0 + lam_plane[2, r] * d1 + lam_plane[5, r] * d2
                cons_side[c_out] = c_side[c]
                c_out += 1
                c = c_prev[c]
            i += 1


# --- Warnock's area subdivision ----------------------------------------------------------------


@njit(cache=True, parallel=True)
def warnock_kernel(edge, box, depth_plane, plane, perspective, width, y0, y1, eps, band):  # noqa: ANN001
    """Warnock's algorithm over rows [y0, y1): each WINDOW × WINDOW window (in parallel) is
    subdivided recursively (an explicit stack) until it is simple:

    - no polygon meets its pixel centres: left empty;
    - one polygon: drawn (its exact spans inside the window);
    - a surrounding polygon (it covers every centre: all four corner centres inside) is
      nearer than every other polygon's plane at the four corners: the window is filled
      with it (the planes are linear, so nearer at the corners is nearer everywhere);
    - a single pixel: the nearest of the polygons covering its centre, by the z-buffer's key.

    A polygon is disjoint from a window when its box misses the window or one edge is negative
    at all four corner centres. ``plane``: (R, 3) nearness planes q = a·x + b·y + c at pixel
    centres (larger is nearer).
    """
    nbx = (width + WINDOW - 1) // WINDOW
    counts, members = _bin_triangles(box, np.zeros(0, np.bool_), y0, y1, WINDOW)
    nby = counts.shape[0] - 1
    for task in prange(nbx * nby):
        _warnock_window(
            np.int64(task), nbx, counts, members, edge, box, depth_plane, plane, perspective,
            width, y0, y1, eps, band,
        )  # fmt: skip


@njit(cache=True)
def _warnock_window(
    task, nbx, counts, members, edge, box, depth_plane, plane, perspective, width, y0, y1, eps,
    band,
):  # fmt: skip  # noqa: ANN001, ANN202
    """One window of :func:`warnock_kernel` (a plain function that the ``prange`` loop calls,
    so that numba's parfor passes do not run over it: half the kernel's compile time)."""
    by, bx = task // nbx, task % nbx
    wx0, wy0 = bx * WINDOW, y0 + by * WINDOW
    wx1, wy1 = min(width, wx0 + WINDOW) - 1, min(y1, wy0 + WINDOW) - 1
    m0, m1 = counts[by], counts[by + 1]
    n0 = 0
    for m in range(m0, m1):
        r = members[m]
        if box[r, 0] <= wx1 and box[r, 2] >= wx0:
            n0 += 1
    if n0 == 0:
        return
    levels = 2
    size = 1
    while size < WINDOW:
        size *= 2
        levels += 1
    buf = np.empty(n0 * (3 * levels + 2), np.int64)
    n = 0
    for m in range(m0, m1):
        r = members[m]
        if box[r, 0] <= wx1 and box[r, 2] >= wx0:
            buf[n] = r
            n += 1
    stack = np.empty((4 * levels + 4, 6), np.int64)  # x0, y0, x1, y1, list start, count
    stack[0, 0], stack[0, 1], stack[0, 2], stack[0, 3] = wx0, wy0, wx1, wy1
    stack[0, 4], stack[0, 5] = 0, n0
    sp = 1
    top = n0  # first free slot of buf
    scratch = np.empty(1, np.float32)
    scratch_bits = scratch.view(np.uint32)
    while sp > 0:
        sp -= 1
        x0, ya, x1, yb = stack[sp, 0], stack[sp, 1], stack[sp, 2], stack[sp, 3]
        ls, ln = stack[sp, 4], stack[sp, 5]
        top = ls + ln  # the stack discipline frees every list above this one
        # Classify: keep the polygons that may meet the window's centres.
        start = top
        n_surround = 0
        for i in range(ls, ls + ln):
            r = buf[i]
            if box[r, 0] > x1 or box[r, 2] < x0 or box[r, 1] > yb or box[r, 3] < ya:
                continue
            disjoint = False
            inside = True
            for k in range(3):
                e00 = _edge_at(edge, box, r, k, x0, ya)
                e10 = _edge_at(edge, box, r, k, x1, ya)
                e01 = _edge_at(edge, box, r, k, x0, yb)
                e11 = _edge_at(edge, box, r, k, x1, yb)
                if e00 < 0 and e10 < 0 and e01 < 0 and e11 < 0:
                    disjoint = True
                    break
                if e00 < 0 or e10 < 0 or e01 < 0 or e11 < 0:
                    inside = False
            if disjoint:
                continue
            buf[top] = r
            top += 1
            if inside:
                n_surround += 1
        count = top - start
        if count == 0:
            continue
        if x0 == x1 and ya == yb:  # a pixel: the nearest polygon covering its centre
            best = np.uint64(0xFFFFFFFFFFFFFFFF)
            winner = -1
            for i in range(start, top):
                r = buf[i]
                if _covers(edge, box, r, x0, ya):
                    key = _depth_key(
                        depth_plane, box, r, x0, ya, y0, y1, perspective, scratch, scratch_bits
                    )
                    if key < best:
                        best = key
                        winner = r
            if winner >= 0:
                band[(ya - y0) * width + x0] = VISIBLE_TAG | np.uint64(winner)
            continue
        if count == 1:
            r = buf[start]
            key = VISIBLE_TAG | np.uint64(r)
            bx0, bx1 = box[r, 0], box[r, 2]
            for y in range(max(ya, box[r, 1]), min(yb, box[r, 3]) + 1):
                lo, hi = _row_span(edge, r, y - box[r, 1], max(x0, bx0) - bx0, min(x1, bx1) - bx0)
                for x in range(lo, hi + 1):
                    band[(y - y0) * width + bx0 + x] = key
            continue
        if n_surround > 0:
            # The surrounding polygon nearest at the corners, if it is nearer than all.
            front = -1
            for i in range(start, top):
                r = buf[i]
                if not (
                    _covers(edge, box, r, x0, ya)
                    and _covers(edge, box, r, x1, ya)
                    and _covers(edge, box, r, x0, yb)
                    and _covers(edge, box, r, x1, yb)
                ):
                    continue
                nearest = True
                for j in range(start, top):
                    o = buf[j]
                    if o == r:
                        continue
                    for cx, cy in ((x0, ya), (x1, ya), (x0, yb), (x1, yb)):
                        px, py = cx + 0.5, cy + 0.5
                        if _plane_at(plane, r, px, py) <= _plane_at(plane, o, px, py) + eps:
                            nearest = False
                            break
                    if not nearest:
                        break
                if nearest:
                    front = r
                    break
            if front >= 0:
                key = VISIBLE_TAG | np.uint64(front)
                for y in range(ya, yb + 1):
                    for x in range(x0, x1 + 1):
                        band[(y - y0) * width + x] = key
                continue
        # Subdivide into (up to) four windows, each inheriting this list.
        mx = (x0 + x1) // 2
        my = (ya + yb) // 2
        for qy in range(2):
            for qx in range(2):
                cx0 = x0 if qx == 0 else mx + 1
                cx1 = mx if qx == 0 else x1
                cy0 = ya if qy == 0 else my + 1
                cy1 = my if qy == 0 else yb
                if cx0 > cx1 or cy0 > cy1:
                    continue
                stack[sp, 0], stack[sp, 1], stack[sp, 2], stack[sp, 3] = cx0, cy0, cx1, cy1
                stack[sp, 4], stack[sp, 5] = start, count
                sp += 1


# --- Watkins's scan-line algorithm -------------------------------------------------------------


@njit(cache=True, parallel=True)
def watkins_kernel(edge, box, depth_plane, perspective, width, y0, y1, band):  # noqa: ANN001
    """Watkins's scan-line algorithm over rows [y0, y1) (rows in parallel).

    Per scan line: the active polygon list (the row's bin members whose box spans the row),
    each polygon's exact span on the row; the span ends cut the row into segments over which
    the set of covering polygons is constant; a segment is resolved by the nearest polygon at
    its two end pixels (the z-buffer's keys): the same polygon at both ends is the nearest
    over the whole segment (depths are linear along the row), else the segment is split at
    its middle and both halves resolved again, down to single pixels.
    """
    counts, members = _bin_triangles(box, np.zeros(0, np.bool_), y0, y1, BIN_ROWS)
    for y in prange(y0, y1):
        _watkins_row(
            np.int64(y), counts, members, edge, box, depth_plane, perspective, width, y0, y1, band
        )


@njit(cache=True)
def _watkins_row(y, counts, members, edge, box, depth_plane, perspective, width, y0, y1, band):  # noqa: ANN001, ANN202
    """One scan line of :func:`watkins_kernel` (a plain function that the ``prange`` loop
    calls, so that numba's parfor passes do not run over it)."""
    b = (y - y0) // BIN_ROWS
    m0, m1 = counts[b], counts[b + 1]
    cap = m1 - m0
    if cap == 0:
        return
    poly = np.empty(cap, np.int64)
    span_lo = np.empty(cap, np.int64)
    span_hi = np.empty(cap, np.int64)
    n = 0
    for m in range(m0, m1):
        r = members[m]
        if box[r, 1] > y or box[r, 3] < y:
            continue
        lo, hi = _row_span(edge, r, y - box[r, 1], 0, box[r, 2] - box[r, 0])
        if lo > hi:
            continue
        poly[n] = r
        span_lo[n] = box[r, 0] + lo
        span_hi[n] = box[r, 0] + hi
        n += 1
    if n == 0:
        return
    cuts = np.empty(2 * n, np.int64)
    for i in range(n):
        cuts[2 * i] = span_lo[i]
        cuts[2 * i + 1] = span_hi[i] + 1
    cuts = np.unique(cuts)
    by_lo = np.argsort(span_lo[:n], kind="mergesort")
    active = np.empty(n, np.int64)
    n_active = 0
    nxt = 0
    stack = np.empty((64, 2), np.int64)
    scratch = np.empty(1, np.float32)
    scratch_bits = scratch.view(np.uint32)
    base = (y - y0) * width
    for c in range(cuts.shape[0] - 1):
        a, z = cuts[c], cuts[c + 1] - 1
        while nxt < n and span_lo[by_lo[nxt]] <= a:  # spans starting here join
            active[n_active] = by_lo[nxt]
            n_active += 1
            nxt += 1
        i = 0
        while i < n_active:  # spans that ended leave
            if span_hi[active[i]] < a:
                n_active -= 1
                active[i] = active[n_active]
            else:
                i += 1
        if n_active == 0:
            continue
        if n_active == 1:
            key = VISIBLE_TAG | np.uint64(poly[active[0]])
            for x in range(a, z + 1):
                band[base + x] = key
            continue
        sp = 1
        stack[0, 0], stack[0, 1] = a, z
        while sp > 0:
            sp -= 1
            sa, sz = stack[sp, 0], stack[sp, 1]
            wa = _nearest_at(
                poly,
                active,
                n_active,
                sa,
                y,
                depth_plane,
                box,
                y0,
                y1,
                perspective,
                scratch,
                scratch_bits,
            )
            wz = _nearest_at(
                poly,
                active,
                n_active,
                sz,
                y,
                depth_plane,
                box,
                y0,
                y1,
                perspective,
                scratch,
                scratch_bits,
            )
            if wa == wz or sz - sa <= 1:
                if wa == wz:
                    key = VISIBLE_TAG | np.uint64(wa)
                    for x in range(sa, sz + 1):
                        band[base + x] = key
                else:
                    band[base + sa] = VISIBLE_TAG | np.uint64(wa)
                    band[base + sz] = VISIBLE_TAG | np.uint64(wz)
                continue
            mid = (sa + sz) // 2
            stack[sp, 0], stack[sp, 1] = sa, mid
            stack[sp + 1, 0], stack[sp + 1, 1] = mid + 1, sz
            sp += 2


@njit(cache=True, inline="always")
def _nearest_at(
    poly, active, n_active, x, y, depth_plane, box, y0, y1, perspective, scratch, scratch_bits
):  # noqa: ANN001, ANN202
    """The active polygon with the smallest z-buffer key at pixel (x, y)."""
    best = np.uint64(0xFFFFFFFFFFFFFFFF)
    winner = -1
    for i in range(n_active):
        r = poly[active[i]]
        key = _depth_key(depth_plane, box, r, x, y, y0, y1, perspective, scratch, scratch_bits)
        if key < best:
            best = key
            winner = r
    return winner

"""Compiled kernels of the vertex stage: object → world (instance by instance) and world →
clip transforms, clip-plane outcodes and the clip classification.

They evaluate the same float64 expressions, in the same order, as the numpy reference in
``renderer.geometry.to_clip`` and ``renderer.clip``, so both give bit-identical results.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from renderer.kernels import with_serial_twins

__all__ = [
    "to_clip_kernel",
    "clip_codes_kernel",
    "outcode_kernel",
    "classify_kernel",
    "split_kinds_kernel",
    "instances_kernel",
]


@njit(cache=True, parallel=True)
def to_clip_kernel(positions, m, out):  # noqa: ANN001
    """out (V, 4) = m (4, 4) applied to positions (V, 3) (w = 1)."""
    for v in prange(positions.shape[0]):
        x, y, z = positions[v, 0], positions[v, 1], positions[v, 2]
        for i in range(4):
            out[v, i] = x * m[i, 0] + y * m[i, 1] + z * m[i, 2] + m[i, 3]


@njit(cache=True, inline="always")
def _outcode(planes, x, y, z, w):  # noqa: ANN001, ANN202 - numba scalars
    """Bit p set where (x, y, z, w) is outside plane p (dot(plane, v) < 0)."""
    code = 0
    for p in range(planes.shape[0]):
        d = planes[p, 0] * x + planes[p, 1] * y + planes[p, 2] * z + planes[p, 3] * w
        if d < 0:
            code |= 1 << p
    return code


@njit(cache=True, parallel=True)
def outcode_kernel(vertices, planes, out):  # noqa: ANN001
    """out (V,) uint8: bit p set where vertex v is outside plane p (dot(plane, v) < 0)."""
    for v in prange(vertices.shape[0]):
        x, y, z, w = vertices[v, 0], vertices[v, 1], vertices[v, 2], vertices[v, 3]
        out[v] = _outcode(planes, x, y, z, w)


@njit(cache=True, inline="always")
def _frustum_code(x, y, z, w, gw, far):  # noqa: ANN001, ANN202 - numba scalars
    """:func:`_outcode` of ``renderer.pipeline.clip.clip_planes(g, far)`` for finite
    coordinates, ``gw`` = g·w: each plane's dot product is the one sum of two terms that is
    not a product with 0 (x·1 + y·0 + z·0 + g·w rounds as x + g·w), so the bits are the same
    without the multiplications by the planes' zeros and ones."""
    code = np.int64(z + w < 0)
    s = 1
    if far:
        code |= np.int64(w - z < 0) << 1
        s = 2
    code |= np.int64(x + gw < 0) << s
    code |= np.int64(gw - x < 0) << (s + 1)
    code |= np.int64(y + gw < 0) << (s + 2)
    code |= np.int64(gw - y < 0) << (s + 3)
    return code


@njit(cache=True, parallel=True)
def clip_codes_kernel(
    positions, m, view_planes, guard_planes, guard, far, out, view_code, guard_code
):  # noqa: ANN001
    """:func:`to_clip_kernel`, then :func:`outcode_kernel` against the viewport's planes and
    the guard band's (``clip_planes(1, far)``, ``clip_planes(guard, far)``), in one pass: out
    (V, 4) clip positions, view_code and guard_code (V,) uint8 (the same values as the three
    kernels one after another; coordinates that are not all finite take the planes' dot
    products)."""
    for v in prange(positions.shape[0]):
        x, y, z = positions[v, 0], positions[v, 1], positions[v, 2]
        c0 = x * m[0, 0] + y * m[0, 1] + z * m[0, 2] + m[0, 3]
        c1 = x * m[1, 0] + y * m[1, 1] + z * m[1, 2] + m[1, 3]
        c2 = x * m[2, 0] + y * m[2, 1] + z * m[2, 2] + m[2, 3]
        c3 = x * m[3, 0] + y * m[3, 1] + z * m[3, 2] + m[3, 3]
        out[v, 0], out[v, 1], out[v, 2], out[v, 3] = c0, c1, c2, c3
        if np.isfinite(c0 + c1 + c2 + c3):
            view_code[v] = _frustum_code(c0, c1, c2, c3, c3, far)
            guard_code[v] = _frustum_code(c0, c1, c2, c3, guard * c3, far)
        else:
            view_code[v] = _outcode(view_planes, c0, c1, c2, c3)
            guard_code[v] = _outcode(guard_planes, c0, c1, c2, c3)


@njit(cache=True, parallel=True)
def classify_kernel(view_code, guard_code, faces, out):  # noqa: ANN001
    """out (T,) int8 per triangle: 0 rejected (all corners outside one view plane), 1 kept
    (inside every guard plane), 2 to be cut. Returns (kept, cut): how many of each."""
    kept = 0
    cut = 0
    for t in prange(faces.shape[0]):
        a, b, c = faces[t, 0], faces[t, 1], faces[t, 2]
        if (view_code[a] & view_code[b] & view_code[c]) != 0:
            out[t] = 0
        elif (guard_code[a] | guard_code[b] | guard_code[c]) != 0:
            out[t] = 2
            cut += 1
        else:
            out[t] = 1
            kept += 1
    return kept, cut


@njit(cache=True)
def split_kinds_kernel(kind, faces, kept, kept_faces, cut):  # noqa: ANN001
    """The triangles :func:`classify_kernel` kept, (U,) indices ``kept`` and (U, 3) their
    ``kept_faces``, and those to be cut, (C,) ``cut``, ascending (np.flatnonzero's order);
    written. One pass, serial (a few ms for a million triangles, where numpy's
    ``faces[flatnonzero(kind == 1)]`` took 25)."""
    u = 0
    c = 0
    for t in range(kind.shape[0]):
        if kind[t] == 1:
            kept[u] = t
            for k in range(3):
                kept_faces[u, k] = faces[t, k]
            u += 1
        elif kind[t] == 2:
            cut[c] = t
            c += 1


@njit(cache=True, inline="always")
def _place(points, linear, offset, n, v, normalize, out, row):  # noqa: ANN001
    x, y, z = points[v, 0], points[v, 1], points[v, 2]
    a = x * linear[n, 0, 0] + y * linear[n, 0, 1] + z * linear[n, 0, 2] + offset[n, 0]
    b = x * linear[n, 1, 0] + y * linear[n, 1, 1] + z * linear[n, 1, 2] + offset[n, 1]
    c = x * linear[n, 2, 0] + y * linear[n, 2, 1] + z * linear[n, 2, 2] + offset[n, 2]
    if normalize:
        length = np.sqrt(a * a + b * b + c * c)
        scale = 1.0 / length if length > 0 else 0.0
        a, b, c = a * scale, b * scale, c * scale
    out[row, 0], out[row, 1], out[row, 2] = a, b, c


@njit(cache=True, parallel=True)
def instances_kernel(points, linear, offset, first_row, normalize, out):  # noqa: ANN001
    """out[first_row[n] + v] (3,) = linear[n] (3, 3) · points[v] (3,) + offset[n] (3,) for
    every instance n of the (N, 3, 3) ``linear`` and every vertex v of the (V, 3) ``points``,
    then scaled to unit length when ``normalize`` (zero vectors stay zero); float64
    arithmetic summed left to right (as the numpy reference in
    ``renderer.pipeline.geometry.transform_instances``), stored as out's dtype; threads share
    the instances, or one instance's vertices."""
    count = points.shape[0]
    if linear.shape[0] == 1:
        for v in prange(count):
            _place(points, linear, offset, 0, v, normalize, out, first_row[0] + v)
        return
    for n in prange(linear.shape[0]):
        base = first_row[n]
        for v in range(count):
            _place(points, linear, offset, n, v, normalize, out, base + v)


# serial twins (renderer.kernels), used by any call on few vertices or triangles (the
# instances kernel's work is instances × vertices: it is not counted by one argument)
with_serial_twins(globals(), {name: 0 for name in __all__ if name != "instances_kernel"})

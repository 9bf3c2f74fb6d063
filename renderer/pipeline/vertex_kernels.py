"""Compiled kernels of the vertex stage: object → world (instance by instance) and world →
clip transforms, clip-plane outcodes and the clip classification.

They evaluate the same float64 expressions, in the same order, as the numpy reference in
``renderer.geometry.to_clip`` and ``renderer.clip``, so both give bit-identical results.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from renderer.kernels import with_serial_twins

__all__ = ["to_clip_kernel", "outcode_kernel", "classify_kernel", "instances_kernel"]


@njit(cache=True, parallel=True)
def to_clip_kernel(positions, m, out):  # noqa: ANN001
    """out (V, 4) = m (4, 4) applied to positions (V, 3) (w = 1)."""
    for v in prange(positions.shape[0]):
        x, y, z = positions[v, 0], positions[v, 1], positions[v, 2]
        for i in range(4):
            out[v, i] = x * m[i, 0] + y * m[i, 1] + z * m[i, 2] + m[i, 3]


@njit(cache=True, parallel=True)
def outcode_kernel(vertices, planes, out):  # noqa: ANN001
    """out (V,) uint8: bit p set where vertex v is outside plane p (dot(plane, v) < 0)."""
    for v in prange(vertices.shape[0]):
        x, y, z, w = vertices[v, 0], vertices[v, 1], vertices[v, 2], vertices[v, 3]
        code = 0
        for p in range(planes.shape[0]):
            d = planes[p, 0] * x + planes[p, 1] * y + planes[p, 2] * z + planes[p, 3] * w
            if d < 0:
                code |= 1 << p
        out[v] = code


@njit(cache=True, parallel=True)
def classify_kernel(view_code, guard_code, faces, out):  # noqa: ANN001
    """out (T,) int8 per triangle: 0 rejected (all corners outside one view plane), 1 kept
    (inside every guard plane), 2 to be cut."""
    for t in prange(faces.shape[0]):
        a, b, c = faces[t, 0], faces[t, 1], faces[t, 2]
        if (view_code[a] & view_code[b] & view_code[c]) != 0:
            out[t] = 0
        elif (guard_code[a] | guard_code[b] | guard_code[c]) != 0:
            out[t] = 2
        else:
            out[t] = 1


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

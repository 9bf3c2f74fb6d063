"""Compiled kernel of attribute interpolation over the visibility buffer (numba): the float32
expressions of renderer.pipeline.interpolate, per pixel, in parallel over pixels."""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from renderer.kernels import with_serial_twins


@njit(cache=True, parallel=True)
def interpolate_kernel(attribute, faces, triangle, weight, exact_constant, out):  # noqa: ANN001
    """out[c, k] = Σ_j weight[k, j] · attribute[c, faces[triangle[k], j]].

    Args:
        attribute: (C, V) float32 per-vertex values.
        faces: (T, 3) int64; triangle: (K,) int64 visible source triangle per pixel.
        weight: (K, 3) float32 barycentrics (or their derivatives).
        exact_constant: evaluate a0 + w1 (a1 − a0) + w2 (a2 − a0), exact for constant
            attributes (barycentrics); False for derivatives (plain weighted sum).
        out: (C, K) float32, written.
    """
    for k in prange(triangle.shape[0]):
        t = triangle[k]
        i0, i1, i2 = faces[t, 0], faces[t, 1], faces[t, 2]
        w0, w1, w2 = weight[k, 0], weight[k, 1], weight[k, 2]
        for c in range(attribute.shape[0]):
            a0, a1, a2 = attribute[c, i0], attribute[c, i1], attribute[c, i2]
            if exact_constant:
                out[c, k] = a0 + w1 * (a1 - a0) + w2 * (a2 - a0)
            else:
                out[c, k] = a0 * w0 + a1 * w1 + a2 * w2


@njit(cache=True, parallel=True)
def normalize_kernel(v, keep_sign, out):  # noqa: ANN001
    """out (3, N) = v / |v| (zero vectors stay zero), in float32 as the reference; negated
    where ``keep_sign`` (N,) is False, when it is given (a (0,) array: never)."""
    flip = keep_sign.shape[0] > 0
    one = np.float32(1.0)
    for k in prange(v.shape[1]):
        x, y, z = v[0, k], v[1, k], v[2, k]
        length = np.sqrt(x * x + y * y + z * z)
        scale = one / (length if length > 0 else one)
        if flip and not keep_sign[k]:
            scale = -scale
        out[0, k], out[1, k], out[2, k] = x * scale, y * scale, z * scale


with_serial_twins(globals())  # serial twins for one-thread renders (renderer.kernels)

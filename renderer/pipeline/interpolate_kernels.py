"""Compiled kernel of attribute interpolation over the visibility buffer (numba): the float32
expressions of renderer.pipeline.interpolate, per pixel, in parallel over pixels."""

from __future__ import annotations

from numba import njit, prange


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

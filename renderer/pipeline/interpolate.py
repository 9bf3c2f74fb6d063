"""Interpolation of vertex attributes over the visibility buffer (nvdiffrast's ``interpolate``).

The barycentrics in the visibility buffer are already perspective-correct (or affine, on
request), so interpolating any attribute is one gather and one weighted sum per pixel; the
screen-space derivatives follow from the barycentrics' derivatives by the same linear map.
:class:`PixelInterpolator` does both for the shading stage (structure of arrays, (C, K));
:func:`interpolate` and :func:`interpolate_derivatives` are the same on (V, C) rows.
"""

from __future__ import annotations

import numpy as np

from renderer.kernels import resolve_kernels
from renderer.pipeline import interpolate_kernels
from renderer.pipeline.rasterize import Visibility


def normalize_soa(v: np.ndarray, keep_sign: np.ndarray | None = None) -> np.ndarray:
    """Unit vectors of (3, N) ``v``; zero vectors stay zero; negated where ``keep_sign`` (N,)
    bool is False, when given (normals turned to face the viewer)."""
    if resolve_kernels() == "numba" and v.dtype == np.float32:
        out = np.empty(v.shape, np.float32)
        sign = _KEEP_EVERY_SIGN if keep_sign is None else np.ascontiguousarray(keep_sign, bool)
        interpolate_kernels.normalize_kernel(np.ascontiguousarray(v), sign, out)
        return out
    length = np.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    unit = v * (1.0 / np.where(length > 0, length, 1.0))
    return unit if keep_sign is None else np.where(keep_sign, unit, -unit)


_KEEP_EVERY_SIGN = np.zeros(0, bool)


class PixelInterpolator:
    """Interpolates per-vertex attributes at the covered pixels of one visibility buffer,
    gathering the visible triangles' vertex indices once for all attributes."""

    def __init__(self, faces: np.ndarray, vis: Visibility, kernels: str | None = None):
        self.faces = faces
        self.vis = vis
        self.compiled = resolve_kernels(kernels) == "numba"
        if not self.compiled:
            corner = faces[vis.triangle].T  # (3, K)
            self.corner = [np.ascontiguousarray(c) for c in corner]
            self.weight = [np.ascontiguousarray(b) for b in vis.bary.T]

    def __call__(
        self, attribute: np.ndarray, weight: np.ndarray | None = None, *, pixel_major: bool = False
    ) -> np.ndarray:
        """(C, V) per-vertex values (structure of arrays) → (C, K) float32 at the pixels.

        ``weight`` (K, 3) replaces the barycentrics (their derivatives, for
        :meth:`derivatives`). ``pixel_major`` stores the result pixel first (a transposed view
        of a (K, C) array) for consumers that read (K, C) rows, such as the texture sampler;
        the values are the same."""
        if self.compiled:
            c, k = attribute.shape[0], self.vis.triangle.shape[0]
            out = np.empty((k, c), np.float32).T if pixel_major else np.empty((c, k), np.float32)
            interpolate_kernels.interpolate_kernel(
                np.ascontiguousarray(attribute, np.float32),
                np.ascontiguousarray(self.faces, np.int64),
                np.ascontiguousarray(self.vis.triangle, np.int64),
                np.ascontiguousarray(self.vis.bary if weight is None else weight, np.float32),
                weight is None,
                out,
            )
            return out
        c = self.corner
        w = self.weight if weight is None else [np.ascontiguousarray(b) for b in weight.T]
        out = np.empty((attribute.shape[0], c[0].shape[0]), np.float32)
        derivative = weight is not None
        for ch in range(attribute.shape[0]):
            a = attribute[ch]
            a0 = a[c[0]]
            if derivative:
                out[ch] = a0 * w[0] + a[c[1]] * w[1] + a[c[2]] * w[2]
            else:
                # a0 + b1 (a1 − a0) + b2 (a2 − a0): exact for constant attributes, whatever
                # the rounding of b0 + b1 + b2.
                out[ch] = a0 + w[1] * (a[c[1]] - a0) + w[2] * (a[c[2]] - a0)
        return out

    def derivatives(
        self, attribute: np.ndarray, *, pixel_major: bool = False
    ) -> tuple[np.ndarray, np.ndarray]:
        """Screen-space (d/dx, d/dy) of an attribute, each (C, K), from the visibility buffer's
        analytic barycentric derivatives (rasterize with ``derivatives=True``)."""
        if self.vis.dbary_dx is None or self.vis.dbary_dy is None:
            raise ValueError("rasterize with derivatives=True")
        return (
            self(attribute, self.vis.dbary_dx, pixel_major=pixel_major),
            self(attribute, self.vis.dbary_dy, pixel_major=pixel_major),
        )


def interpolate(attribute: np.ndarray, faces: np.ndarray, vis: Visibility) -> np.ndarray:
    """An attribute at every covered pixel.

    Args:
        attribute: (V, C) per-vertex values.
        faces: (T, 3) vertex indices of the source triangles.
        vis: visibility buffer of K covered pixels.

    Returns:
        (K, C) float32 interpolated values.
    """
    return PixelInterpolator(faces, vis)(np.ascontiguousarray(attribute.T)).T


def interpolate_derivatives(
    attribute: np.ndarray, faces: np.ndarray, vis: Visibility
) -> tuple[np.ndarray, np.ndarray]:
    """Analytic screen-space derivatives of an interpolated attribute.

    Args:
        attribute: (V, C) per-vertex values.
        faces: (T, 3) vertex indices.
        vis: a visibility buffer rasterized with ``derivatives=True``.

    Returns:
        (d/dx, d/dy), each (K, C) float32, in attribute units per pixel.
    """
    dx, dy = PixelInterpolator(faces, vis).derivatives(np.ascontiguousarray(attribute.T))
    return dx.T, dy.T


def take_visibility(vis: Visibility, idx: np.ndarray | slice) -> Visibility:
    """The visibility buffer restricted to pixels ``idx`` (indices or a slice)."""

    def cut(a: np.ndarray | None) -> np.ndarray | None:
        return None if a is None else a[idx]

    return Visibility(
        y0=vis.y0,
        width=vis.width,
        height=vis.height,
        pixel=vis.pixel[idx],
        raster=vis.raster[idx],
        triangle=vis.triangle[idx],
        bary=vis.bary[idx],
        depth=vis.depth[idx],
        front=vis.front[idx],
        dbary_dx=cut(vis.dbary_dx),
        dbary_dy=cut(vis.dbary_dy),
        key=cut(vis.key),
    )

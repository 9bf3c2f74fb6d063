"""Interpolation of vertex attributes over the visibility buffer (nvdiffrast's ``interpolate``).

The barycentrics in the visibility buffer are already perspective-correct (or affine, on
request), so interpolating any attribute is one gather and one weighted sum per pixel; the
screen-space derivatives follow from the barycentrics' derivatives by the same linear map.
"""

from __future__ import annotations

import numpy as np

from renderer.rasterize import Visibility


def interpolate(attribute: np.ndarray, faces: np.ndarray, vis: Visibility) -> np.ndarray:
    """An attribute at every covered pixel.

    Args:
        attribute: (V, C) per-vertex values.
        faces: (T, 3) vertex indices of the source triangles.
        vis: visibility buffer of K covered pixels.

    Returns:
        (K, C) float32 interpolated values.
    """
    corners = attribute[faces[vis.triangle]]  # (K, 3, C)
    return np.einsum("kv,kvc->kc", vis.bary, corners.astype(np.float32, copy=False))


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
    if vis.dbary_dx is None or vis.dbary_dy is None:
        raise ValueError("rasterize with derivatives=True to interpolate derivatives")
    corners = attribute[faces[vis.triangle]].astype(np.float32, copy=False)
    return (
        np.einsum("kv,kvc->kc", vis.dbary_dx, corners),
        np.einsum("kv,kvc->kc", vis.dbary_dy, corners),
    )


def normalize(v: np.ndarray, fallback: tuple[float, ...] = (0.0, 0.0, 1.0)) -> np.ndarray:
    """Unit vectors along the rows of (N, 3) ``v``; zero rows become ``fallback``."""
    length = np.sqrt(np.einsum("nc,nc->n", v, v))[:, None]
    safe = np.where(length > 0, length, 1.0)
    return np.where(length > 0, v / safe, np.asarray(fallback, v.dtype))

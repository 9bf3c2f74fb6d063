"""numba kernels of the outlines (:mod:`renderer.pipeline.outlines`); one implementation."""

from __future__ import annotations

import numpy as np
from numba import njit, prange


@njit(cache=True, inline="always")
def _is_edge(depth, normals, labels, p, q, silhouette, crease_cos, depth_ratio):
    """Whether the step from covered pixel p to pixel q crosses an outline, seen from p."""
    zp, zq = depth[p], depth[q]
    if not np.isfinite(zq):
        return silhouette  # the surface ends
    if silhouette:
        if labels[p] != labels[q] and zp < zq:
            return True  # p's object in front of another one
        if zq - zp > depth_ratio * zp:
            return True  # a jump back in depth: p is in front
    if crease_cos <= 1.0:
        dot = normals[p, 0] * normals[q, 0] + normals[p, 1] * normals[q, 1]
        dot += normals[p, 2] * normals[q, 2]
        if dot < crease_cos:
            return True
    return False


@njit(cache=True, parallel=True)
def outline_edges_kernel(depth, normals, labels, silhouette, crease_cos, depth_ratio, edges):
    """Edge pixels: covered pixels with a 4-neighbour across a silhouette or a crease.

    Args:
        depth: (H·W,) float32 view depth, +inf where empty; normals: (H·W, 3) float32 unit
            world normals; labels: (H·W,) int32 object labels.
        silhouette: mark where the surface ends, meets another object behind it, or jumps back
            in depth by more than ``depth_ratio`` × its own depth.
        crease_cos: mark where neighbouring normals' dot product is below this (> 1: never).
        edges: (H, W) uint8, written 1 at edge pixels, else 0.
    """
    h, w = edges.shape
    for y in prange(h):
        for x in range(w):
            p = y * w + x
            hit = False
            if np.isfinite(depth[p]):
                if x > 0:
                    hit = _is_edge(
                        depth, normals, labels, p, p - 1, silhouette, crease_cos, depth_ratio
                    )
                if not hit and x + 1 < w:
                    hit = _is_edge(
                        depth, normals, labels, p, p + 1, silhouette, crease_cos, depth_ratio
                    )
                if not hit and y > 0:
                    hit = _is_edge(
                        depth, normals, labels, p, p - w, silhouette, crease_cos, depth_ratio
                    )
                if not hit and y + 1 < h:
                    hit = _is_edge(
                        depth, normals, labels, p, p + w, silhouette, crease_cos, depth_ratio
                    )
            edges[y, x] = 1 if hit else 0


@njit(cache=True, parallel=True)
def edge_distance_kernel(edges, across):
    """Each pixel's distance to the nearest edge pixel of its own row, in pixels (two sweeps;
    W + H + 1 where the row has none).

    Args:
        edges: (H, W) uint8; across: (H, W) int64, written.
    """
    h, w = edges.shape
    far = np.int64(w + h + 1)
    for y in prange(h):
        last = -far
        for x in range(w):
            if edges[y, x]:
                last = x
            across[y, x] = min(x - last, far)
        last = 2 * far
        for x in range(w - 1, -1, -1):
            if edges[y, x]:
                last = x
            across[y, x] = min(across[y, x], last - x)


@njit(cache=True, parallel=True)
def draw_outlines_kernel(across, radius, rgba, color):
    """Composites ``rgba`` (premultiplied) over ``color`` at every pixel whose centre is within
    ``radius`` pixels of an edge pixel's centre (a disc: strokes 2·radius + 1 pixels wide),
    from the rows' edge distances: O(H·W·(2·radius + 1)).

    (A separate kernel from :func:`edge_distance_kernel`: numba would fuse the two row loops
    of one function, and this one reads the rows around its own.)

    Args:
        across: (H, W) int64 from :func:`edge_distance_kernel`.
        radius: float64 ≥ 0, in pixels.
        rgba: (4,) float32 premultiplied outline colour.
        color: (H, W, 4) float32 premultiplied, updated in place.
    """
    h, w = across.shape
    reach = np.int64(np.floor(radius))
    r2 = radius * radius
    alpha = rgba[3]
    for row in prange(h):
        y = np.int64(row)  # signed: the loop below runs from −y
        for x in range(w):
            near = False
            for dy in range(max(-reach, -y), min(reach, h - 1 - y) + 1):
                dx = across[y + dy, x]
                if dx <= reach and dx * dx + dy * dy <= r2:
                    near = True
                    break
            if near:
                for c in range(4):
                    color[y, x, c] = rgba[c] + color[y, x, c] * (1.0 - alpha)

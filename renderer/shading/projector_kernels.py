"""numba kernel of projective texture mapping (:mod:`renderer.shading.projectors`)."""

from __future__ import annotations

import numpy as np
from numba import njit, prange


@njit(cache=True, parallel=True)
def projector_lookup_kernel(
    points, normals, view, projection, perspective, depth, offset_texel, uv, seen
):
    """Where a projector sees each point, and its photo coordinates there.

    A point is seen when it faces the projector, projects inside its image and is no farther
    from it than the projector's depth map at the nearest texel (the point moved towards its
    normal by ``offset_texel`` depth-map texels first, against self-occlusion acne; the photo
    coordinates come from the point itself).

    Args:
        points: (3, K) float32 world positions; normals: (3, K) float32 unit normals.
        view, projection: (4, 4) float64 world → projector camera → clip.
        perspective: whether the projector is a perspective camera.
        depth: (H, W) float32 the projector's depth map (+inf where empty).
        offset_texel: world size of one depth texel at unit distance (perspective) or anywhere.
        uv: (K, 2) float32, written: photo coordinates (u right, v down, texel centres at
            (i + 0.5) / W) where seen.
        seen: (K,) bool, written.
    """
    h, w = depth.shape
    k = points.shape[1]
    for i in prange(k):
        px, py, pz = np.float64(points[0, i]), np.float64(points[1, i]), np.float64(points[2, i])
        nx, ny, nz = np.float64(normals[0, i]), np.float64(normals[1, i]), np.float64(normals[2, i])
        cz = view[2, 0] * px + view[2, 1] * py + view[2, 2] * pz + view[2, 3]
        # facing: the normal against the direction from the projector to the point
        if perspective:
            cx = view[0, 0] * px + view[0, 1] * py + view[0, 2] * pz + view[0, 3]
            cy = view[1, 0] * px + view[1, 1] * py + view[1, 2] * pz + view[1, 3]
            mx = view[0, 0] * nx + view[0, 1] * ny + view[0, 2] * nz
            my = view[1, 0] * nx + view[1, 1] * ny + view[1, 2] * nz
            mz = view[2, 0] * nx + view[2, 1] * ny + view[2, 2] * nz
            facing = -(cx * mx + cy * my + cz * mz) > 0.0
            dist = max(-cz, 1e-12)
        else:
            facing = (view[2, 0] * nx + view[2, 1] * ny + view[2, 2] * nz) > 0.0
            dist = 1.0
        seen[i] = False
        if not facing:
            continue
        vx = view[0, 0] * px + view[0, 1] * py + view[0, 2] * pz + view[0, 3]
        vy = view[1, 0] * px + view[1, 1] * py + view[1, 2] * pz + view[1, 3]
        clip_x = projection[0, 0] * vx + projection[0, 1] * vy + projection[0, 2] * cz
        clip_x += projection[0, 3]
        clip_y = projection[1, 0] * vx + projection[1, 1] * vy + projection[1, 2] * cz
        clip_y += projection[1, 3]
        clip_w = projection[3, 0] * vx + projection[3, 1] * vy + projection[3, 2] * cz
        clip_w += projection[3, 3]
        if clip_w <= 0.0:
            continue
        x, y = clip_x / clip_w, clip_y / clip_w
        if not (-1.0 <= x <= 1.0 and -1.0 <= y <= 1.0):
            continue
        u, v = (x + 1.0) * 0.5, (1.0 - y) * 0.5
        xi = min(max(np.int64(u * w), 0), w - 1)
        yi = min(max(np.int64(v * h), 0), h - 1)
        off = 1.5 * offset_texel * dist
        qx, qy, qz = px + nx * off, py + ny * off, pz + nz * off
        qdepth = -(view[2, 0] * qx + view[2, 1] * qy + view[2, 2] * qz + view[2, 3])
        if qdepth <= depth[yi, xi] * (1.0 + 1e-5):
            uv[i, 0] = u
            uv[i, 1] = v
            seen[i] = True

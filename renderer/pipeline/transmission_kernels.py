"""numba kernel of screen-space transmission (:mod:`renderer.pipeline.transmission`)."""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from renderer.textures.sampling_kernels import CLAMP, _bilinear_at


@njit(cache=True, parallel=True)
def refract_behind_kernel(
    points, normals, depth, behind_depth, ior, eye, forward, perspective, view_proj,
    behind, width, height, radiance, found, directions,
):  # fmt: skip
    """Follows each transmissive pixel's refracted ray to the opaque depth behind it and reads
    the opaque image there.

    T = η V + (η cos θ_i − √(1 − η² sin² θ_i)) N with η = 1 / ior, V the view ray, N the
    normal facing the viewer (the reflected ray on total internal reflection). The ray is
    followed from the surface point P to the depth of the opaque surface behind the pixel:
    Q = P + T (z_behind − z_P) / (T · forward), projected and sampled (bilinear, clamped).

    Args:
        points: (3, K) float32 world positions; normals: (3, K) float32 unit, facing the eye.
        depth: (K,) float32 view depth of the points; behind_depth: (K,) float32 the opaque
            depth at their pixels (+inf: nothing behind).
        ior: (K,) float32.
        eye, forward: (3,) float64 the camera's position and unit viewing direction.
        perspective: the camera's kind; view_proj: (4, 4) float64 world → clip.
        behind: (H·W, 4) float32 the opaque image (premultiplied), width × height pixels.
        radiance: (4, K) float32, written where found.
        found: (K,) bool, written: the ray met the opaque image.
        directions: (3, K) float32, written: T (for the environment where nothing is behind).
    """
    k = points.shape[1]
    wf, hf = np.float32(width), np.float32(height)
    for i in prange(k):
        px, py, pz = np.float64(points[0, i]), np.float64(points[1, i]), np.float64(points[2, i])
        if perspective:
            vx, vy, vz = px - eye[0], py - eye[1], pz - eye[2]
            norm = np.sqrt(vx * vx + vy * vy + vz * vz)
            vx, vy, vz = vx / norm, vy / norm, vz / norm
        else:
            vx, vy, vz = forward[0], forward[1], forward[2]
        nx, ny, nz = np.float64(normals[0, i]), np.float64(normals[1, i]), np.float64(normals[2, i])
        cos_i = -(nx * vx + ny * vy + nz * vz)
        eta = 1.0 / np.float64(ior[i])
        disc = 1.0 - eta * eta * (1.0 - cos_i * cos_i)
        if disc < 0.0:  # total internal reflection
            tx, ty, tz = vx + 2.0 * cos_i * nx, vy + 2.0 * cos_i * ny, vz + 2.0 * cos_i * nz
        else:
            a = eta * cos_i - np.sqrt(disc)
            tx, ty, tz = eta * vx + a * nx, eta * vy + a * ny, eta * vz + a * nz
        directions[0, i], directions[1, i], directions[2, i] = tx, ty, tz
        found[i] = False
        zb = np.float64(behind_depth[i])
        along = tx * forward[0] + ty * forward[1] + tz * forward[2]
        if not np.isfinite(zb) or along <= 1e-9:
            continue
        s = (zb - np.float64(depth[i])) / along
        qx, qy, qz = px + tx * s, py + ty * s, pz + tz * s
        cw = view_proj[3, 0] * qx + view_proj[3, 1] * qy + view_proj[3, 2] * qz + view_proj[3, 3]
        if cw <= 0.0:
            continue
        cx = view_proj[0, 0] * qx + view_proj[0, 1] * qy + view_proj[0, 2] * qz + view_proj[0, 3]
        cy = view_proj[1, 0] * qx + view_proj[1, 1] * qy + view_proj[1, 2] * qz + view_proj[1, 3]
        u, v = (cx / cw + 1.0) * 0.5, (1.0 - cy / cw) * 0.5
        if not (0.0 <= u <= 1.0 and 0.0 <= v <= 1.0):
            continue
        c0, c1, c2, c3 = _bilinear_at(behind, width, 0, wf, hf, u, v, CLAMP, CLAMP, False)
        radiance[0, i], radiance[1, i], radiance[2, i], radiance[3, i] = c0, c1, c2, c3
        found[i] = True

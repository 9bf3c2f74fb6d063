"""Compiled kernels of the shading stage: attribute interpolation over the visibility buffer,
the Phong / Blinn–Phong light sums, and compositing shaded pixels into the frame (numba).

Each evaluates the float32 expressions of its numpy reference (renderer.interpolate,
renderer.lighting, renderer.render.Frame.write) per pixel, in parallel over pixels; the
results agree with the reference within float32 rounding (1e-5 on colours).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

DIRECTIONAL, POINT, SPOT = 0, 1, 2
LIGHT_FIELDS = 13
"""Columns of a packed light: kind, radiance (3), position (3), direction (3), range (0 for
none), cos_outer, cone scale."""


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
def light_sums_kernel(
    points, normals, view_dirs, lights, shininess, blinn, shadow, diffuse, specular
):  # noqa: ANN001
    """Σ over lights of the diffuse and specular terms at N points (see renderer.lighting).

    Args:
        points, normals, view_dirs: (3, N) float32 (view_dirs may have N = 1: one direction
            for every point, the orthographic case).
        lights: (L, LIGHT_FIELDS) float64 packed lights.
        shininess: (N,) float32 Phong exponents (or (1,) for all).
        blinn: Blinn–Phong (N·H) instead of Phong (V·R).
        shadow: (L, N) float32 visibility per light, or (0, 0) for none.
        diffuse, specular: (3, N) float32, written.
    """
    n = points.shape[1]
    view_step = 0 if view_dirs.shape[1] == 1 else 1
    exponent_step = 0 if shininess.shape[0] == 1 else 1
    has_shadow = shadow.shape[0] > 0
    zero = np.float32(0.0)
    one = np.float32(1.0)
    for k in prange(n):
        nx, ny, nz = normals[0, k], normals[1, k], normals[2, k]
        v = k * view_step
        vx, vy, vz = view_dirs[0, v], view_dirs[1, v], view_dirs[2, v]
        exponent = shininess[k * exponent_step]
        d0 = d1 = d2 = s0 = s1 = s2 = zero
        for i in range(lights.shape[0]):
            kind = int(lights[i, 0])
            weight = one
            if kind == DIRECTIONAL:
                lx = np.float32(-lights[i, 7])
                ly = np.float32(-lights[i, 8])
                lz = np.float32(-lights[i, 9])
            else:
                lx = np.float32(lights[i, 4]) - points[0, k]
                ly = np.float32(lights[i, 5]) - points[1, k]
                lz = np.float32(lights[i, 6]) - points[2, k]
                dist2 = max(lx * lx + ly * ly + lz * lz, np.float32(1e-12))
                inv_dist = one / np.sqrt(dist2)
                lx, ly, lz = lx * inv_dist, ly * inv_dist, lz * inv_dist
                weight = inv_dist * inv_dist
                if lights[i, 10] > 0:
                    ratio = dist2 * inv_dist / np.float32(lights[i, 10])
                    window = min(max(one - ratio**4, zero), one)
                    weight = weight * window * window
                if kind == SPOT:
                    cd = -(
                        lx * np.float32(lights[i, 7])
                        + ly * np.float32(lights[i, 8])
                        + lz * np.float32(lights[i, 9])
                    )
                    cone = (cd - np.float32(lights[i, 11])) * np.float32(lights[i, 12])
                    cone = min(max(cone, zero), one)
                    weight = weight * cone * cone
            n_dot_l = nx * lx + ny * ly + nz * lz
            if blinn:
                hx, hy, hz = vx + lx, vy + ly, vz + lz
                inv_h = one / np.sqrt(max(hx * hx + hy * hy + hz * hz, np.float32(1e-20)))
                spec_dot = (nx * hx + ny * hy + nz * hz) * inv_h
            else:
                two = np.float32(2.0) * n_dot_l
                spec_dot = vx * (two * nx - lx) + vy * (two * ny - ly) + vz * (two * nz - lz)
            lit = max(n_dot_l, zero)
            spec = max(spec_dot, zero) ** exponent if n_dot_l > 0 else zero
            if has_shadow:
                weight = weight * shadow[i, k]
            lit, spec = lit * weight, spec * weight
            r0 = np.float32(lights[i, 1])
            r1 = np.float32(lights[i, 2])
            r2 = np.float32(lights[i, 3])
            d0 += lit * r0
            d1 += lit * r1
            d2 += lit * r2
            s0 += spec * r0
            s1 += spec * r1
            s2 += spec * r2
        diffuse[0, k], diffuse[1, k], diffuse[2, k] = d0, d1, d2
        specular[0, k], specular[1, k], specular[2, k] = s0, s1, s2


@njit(cache=True, parallel=True)
def frame_write_kernel(
    pixel,
    offset,
    keep,
    rgba,
    normals,
    depth,
    triangle,
    background,
    f_color,
    f_normals,
    f_depth,
    f_ids,
):  # noqa: ANN001
    """Composites the kept shaded pixels over the background into the frame buffers.

    Args:
        pixel: (K,) int64 pixel in the band; offset: the band's first pixel in the frame.
        keep: (K,) bool; rgba: (4, K) premultiplied; normals: (3, K); depth: (K,);
        triangle: (K,) int64 source triangle; background: (4,) premultiplied.
        f_color (4, P), f_normals (3, P), f_depth (P,), f_ids (P,): the frame, written.
    """
    for k in prange(pixel.shape[0]):
        if not keep[k]:
            continue
        p = pixel[k] + offset
        a = rgba[3, k]
        under = np.float32(1.0) - a
        for c in range(4):
            if a == 1.0:
                f_color[c, p] = rgba[c, k]
            else:
                f_color[c, p] = rgba[c, k] + under * background[c]
        for c in range(3):
            f_normals[c, p] = normals[c, k]
        f_depth[p] = depth[k]
        f_ids[p] = triangle[k]


@njit(cache=True, parallel=True)
def resolve_frame_kernel(
    color,
    depth,
    normals,
    ids,
    face_label,
    s,
    out_color,
    out_depth,
    out_normals,
    out_labels,
    out_ids,
):  # noqa: ANN001
    """The frame's structure-of-arrays buffers (H·s × W·s pixels) → (H, W, C) outputs.

    Colour is the box mean of each pixel's s × s samples (accumulated in float64); depth,
    normals, triangle ids and labels come from its nearest sample (the first in row-major
    order on ties).

    Args:
        color (4, P), depth (P,), normals (3, P), ids (P,) int32: the frame, P = H·s · W·s.
        face_label: (T,) int32 label of each source triangle.
        out_color (H, W, 4), out_depth (H, W), out_normals (H, W, 3), out_labels (H, W),
        out_ids (H, W): written.
    """
    h, w = out_depth.shape
    frame_w = w * s
    inv = 1.0 / (s * s)
    for y in prange(h):
        for x in range(w):
            best = -1
            best_depth = np.inf
            a0 = a1 = a2 = a3 = 0.0
            for i in range(s):
                row = (y * s + i) * frame_w + x * s
                for j in range(s):
                    p = row + j
                    a0 += color[0, p]
                    a1 += color[1, p]
                    a2 += color[2, p]
                    a3 += color[3, p]
                    if best < 0 or depth[p] < best_depth:
                        best, best_depth = p, depth[p]
            out_color[y, x, 0] = a0 * inv
            out_color[y, x, 1] = a1 * inv
            out_color[y, x, 2] = a2 * inv
            out_color[y, x, 3] = a3 * inv
            out_depth[y, x] = depth[best]
            for c in range(3):
                out_normals[y, x, c] = normals[c, best]
            t = ids[best]
            out_ids[y, x] = t
            out_labels[y, x] = face_label[t] if t >= 0 else 0

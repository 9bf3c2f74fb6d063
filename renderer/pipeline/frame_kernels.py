"""Compiled kernels of the frame buffers (numba): compositing shaded pixels into the frame
(renderer.pipeline.composite.Frame.write) and resolving it into the outputs (box-filtered
supersamples, nearest-sample depth, normals, ids and labels)."""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from renderer.kernels import with_serial_twins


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


@njit(cache=True, parallel=True)
def labels_kernel(ids, face_label, out):  # noqa: ANN001
    """out (P,) int32 = the label of each pixel's triangle (0 where ids is -1)."""
    for p in prange(ids.shape[0]):
        t = ids[p]
        out[p] = face_label[t] if t >= 0 else 0


with_serial_twins(globals())  # serial twins for one-thread renders (renderer.kernels)

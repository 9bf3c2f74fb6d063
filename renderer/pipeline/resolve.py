"""Resolve: the frame's structure-of-arrays buffers to (H, W) output images, supersamples
box-filtered (depth, normals, labels and ids from each pixel's nearest sample)."""

from __future__ import annotations

import numpy as np

from renderer.pipeline import frame_kernels
from renderer.pipeline.composite import Frame
from renderer.pipeline.geometry import WorldGeometry


def resolve_frame(
    frame: Frame, geometry: WorldGeometry, s: int, width: int, height: int, kernels: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(color (h, w, 4), depth (h, w), normals (h, w, 3), labels (h, w), triangle ids (h, w))
    of a frame drawn at the supersampled ``width`` × ``height`` (``s`` samples per axis)."""
    color, depth, normals, triangle_ids = frame.color, frame.depth, frame.normals, frame.ids
    item_label = geometry.item_label
    if kernels != "numba":
        return _resolve_frame_numpy(
            s, width, height, color, depth, normals, triangle_ids, item_label, geometry.face_item
        )
    h, w = height // s, width // s
    if s == 1:  # the frame's buffers are the images: only the labels are new
        labels = np.empty((h, w), np.int32)
        frame_kernels.labels_kernel(triangle_ids, item_label[geometry.face_item], labels.ravel())
        return (
            color.T.reshape(h, w, 4),
            depth.reshape(h, w),
            normals.T.reshape(h, w, 3),
            labels,
            triangle_ids.reshape(h, w),
        )
    color_out = np.empty((h, w, 4), np.float32)
    depth_out = np.empty((h, w), np.float32)
    normals_out = np.empty((h, w, 3), np.float32)
    labels_out = np.empty((h, w), np.int32)
    ids_out = np.empty((h, w), np.int32)
    frame_kernels.resolve_frame_kernel(
        color,
        depth,
        normals,
        triangle_ids,
        item_label[geometry.face_item],
        s,
        color_out,
        depth_out,
        normals_out,
        labels_out,
        ids_out,
    )
    return color_out, depth_out, normals_out, labels_out, ids_out


def _resolve_frame_numpy(
    s: int,
    width: int,
    height: int,
    color: np.ndarray,
    depth: np.ndarray,
    normals: np.ndarray,
    triangle_ids: np.ndarray,
    item_label: np.ndarray,
    face_item: np.ndarray,
) -> tuple[np.ndarray, ...]:
    """The frame's structure-of-arrays buffers ((C, H·W) at the supersampled size) → colour
    (h, w, 4), depth (h, w), normals (h, w, 3), labels and triangle ids (h, w) per output
    pixel."""
    covered = triangle_ids >= 0
    labels = np.zeros(height * width, np.int32)
    labels[covered] = item_label[face_item[triangle_ids[covered]]]
    color = np.ascontiguousarray(color.T).reshape(height, width, 4)  # a view of the frame
    depth = depth.reshape(height, width)
    normals = np.ascontiguousarray(normals.T).reshape(height, width, 3)
    labels = labels.reshape(height, width)
    triangle_ids = triangle_ids.reshape(height, width)
    if s > 1:
        return resolve_samples(s, color, depth, normals, labels, triangle_ids)
    return color, depth, normals, labels, triangle_ids


def resolve_samples(
    s: int,
    color: np.ndarray,
    depth: np.ndarray,
    normals: np.ndarray,
    labels: np.ndarray,
    triangle_ids: np.ndarray,
) -> tuple[np.ndarray, ...]:
    """Box-filter s × s supersamples per pixel; depth, normals, labels and triangle ids come from
    each pixel's nearest sample."""
    h, w = depth.shape[0] // s, depth.shape[1] // s

    def blocks(a: np.ndarray) -> np.ndarray:
        rest = a.shape[2:]
        return a.reshape(h, s, w, s, *rest).swapaxes(1, 2).reshape(h, w, s * s, *rest)

    out_color = blocks(color).mean(axis=2, dtype=np.float64).astype(np.float32)
    d = blocks(depth)
    nearest = np.argmin(d, axis=2)[..., None]
    out_depth = np.take_along_axis(d, nearest, axis=2)[..., 0]
    out_normals = np.take_along_axis(blocks(normals), nearest[..., None], axis=2)[:, :, 0]
    out_labels = np.take_along_axis(blocks(labels), nearest, axis=2)[..., 0]
    out_ids = np.take_along_axis(blocks(triangle_ids), nearest, axis=2)[..., 0]
    return out_color, out_depth, out_normals, out_labels, out_ids

"""Resolve: the frame buffers as (H, W) images, supersamples box-filtered to output pixels."""

from __future__ import annotations

import numpy as np

from renderer.pipeline.composite import Frame
from renderer.pipeline.geometry import WorldGeometry


def frame_images(
    frame: Frame, geometry: WorldGeometry, width: int, height: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(color (H, W, 4), depth (H, W), normals (H, W, 3), labels (H, W), triangle ids (H, W))
    of the (supersampled) frame; labels from the visible triangles' draw items."""
    color, depth, normals, triangle_ids = frame.color, frame.depth, frame.normals, frame.ids
    item_label = np.array([it.label for it in geometry.items], np.int32)
    covered = triangle_ids >= 0
    labels = np.zeros(height * width, np.int32)
    labels[covered] = item_label[geometry.face_item[triangle_ids[covered]]]

    color = np.ascontiguousarray(color.T).reshape(height, width, 4)
    depth, triangle_ids = depth.copy(), triangle_ids.copy()
    depth = depth.reshape(height, width)
    normals = np.ascontiguousarray(normals.T).reshape(height, width, 3)
    labels = labels.reshape(height, width)
    triangle_ids = triangle_ids.reshape(height, width)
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

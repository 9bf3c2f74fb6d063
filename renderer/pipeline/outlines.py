"""Outlines (issue 11, non-photorealistic rendering): silhouettes and creases found in the
depth and normal buffers after shading and after the supersample resolve, so that their width
is in output pixels whatever ``samples`` is.

An edge pixel is a covered pixel with a 4-neighbour across an outline: the neighbour is empty
(the surface ends), belongs to another object behind it, lies more than ``depth_ratio`` × its
depth behind it (silhouettes, the front pixel marked), or has a normal more than
``crease_deg`` away (creases, both sides marked). Every pixel whose centre is within
(width_px − 1) / 2 pixels of an edge pixel's centre gets the outline colour, composited over.
"""

from __future__ import annotations

import math

import numpy as np

from renderer.kernels import kernel_input
from renderer.pipeline import outline_kernels
from renderer.settings import OutlineSettings


def outline_edges(
    depth: np.ndarray, normals: np.ndarray, labels: np.ndarray, outlines: OutlineSettings
) -> np.ndarray:
    """(H, W) bool edge pixels of a resolved frame.

    Args:
        depth: (H, W) float32 view depth, +inf where empty.
        normals: (H, W, 3) float32 world unit normals.
        labels: (H, W) int32 object labels.
        outlines: which outlines (silhouette, crease angle, depth ratio).
    """
    h, w = depth.shape
    crease_cos = 2.0 if outlines.crease_deg is None else math.cos(math.radians(outlines.crease_deg))
    edges = np.empty((h, w), np.uint8)
    outline_kernels.outline_edges_kernel(
        kernel_input(depth.reshape(-1), np.float32),
        kernel_input(normals.reshape(-1, 3), np.float32),
        kernel_input(labels.reshape(-1), np.int32),
        bool(outlines.silhouette),
        float(crease_cos),
        float(outlines.depth_ratio),
        edges,
    )
    return edges.view(bool)


def draw_outlines(
    color: np.ndarray,
    depth: np.ndarray,
    normals: np.ndarray,
    labels: np.ndarray,
    outlines: OutlineSettings,
) -> np.ndarray:
    """``color`` (H, W, 4) premultiplied linear RGBA with the outlines composited over it
    (in place when it is a contiguous float32 array, as the resolved frame is)."""
    edges = outline_edges(depth, normals, labels, outlines)
    out = np.ascontiguousarray(color, np.float32)
    if not out.flags.writeable:
        out = out.copy()
    rgba = np.asarray(outlines.color, np.float32)
    premultiplied = np.concatenate([rgba[:3] * rgba[3], rgba[3:]]).astype(np.float32)
    across = np.empty(edges.shape, np.int64)
    outline_kernels.edge_distance_kernel(edges.view(np.uint8), across)
    outline_kernels.draw_outlines_kernel(
        across, (outlines.width_px - 1.0) / 2.0, kernel_input(premultiplied, np.float32), out
    )
    return out

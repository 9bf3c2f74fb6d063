"""glTF primitive modes: triangle lists from strips and fans (normals and tangents are
:mod:`renderer.scene.meshops`').

Pure functions on arrays, vectorized over triangles (no per-vertex Python loops).
"""

from __future__ import annotations

import numpy as np

MODE_NAMES = {
    0: "POINTS",
    1: "LINES",
    2: "LINE_LOOP",
    3: "LINE_STRIP",
    4: "TRIANGLES",
    5: "TRIANGLE_STRIP",
    6: "TRIANGLE_FAN",
}


def triangulate(order: np.ndarray, mode: int) -> np.ndarray:
    """(T, 3) int64 triangles, counter-clockwise as the file winds them, for a vertex order.

    Args:
        order: (N,) int64 vertex indices in drawing order (the index accessor, or arange).
        mode: 4 TRIANGLES (N // 3 triangles; a trailing partial one is dropped), 5
            TRIANGLE_STRIP (triangle i = v_i, v_{i+1+i%2}, v_{i+2-i%2}), 6 TRIANGLE_FAN
            (triangle i = v_{i+1}, v_{i+2}, v_0), as glTF 2.0 §3.7.2.1 defines them.
            Strip and fan triangles that repeat a vertex (stitching degenerates) are dropped.
    """
    n = order.shape[0]
    if mode == 4:
        return order[: n - n % 3].reshape(-1, 3).astype(np.int64, copy=False)
    count = max(n - 2, 0)
    i = np.arange(count)
    if mode == 5:
        odd = i % 2
        tris = np.stack([order[i], order[i + 1 + odd], order[i + 2 - odd]], axis=1)
    elif mode == 6:
        tris = np.stack([order[i + 1], order[i + 2], np.full(count, order[0] if n else 0)], 1)
    else:
        raise ValueError(f"mode {mode} is not a triangle mode")
    tris = tris.astype(np.int64, copy=False)
    keep = (tris[:, 0] != tris[:, 1]) & (tris[:, 1] != tris[:, 2]) & (tris[:, 0] != tris[:, 2])
    return tris[keep]


def line_segments(order: np.ndarray, mode: int) -> np.ndarray:
    """(S, 2) int64 segments for a vertex order in a line mode (glTF 2.0 §3.7.2.1).

    Args:
        order: (N,) int64 vertex indices in drawing order.
        mode: 1 LINES (segment i = v_2i, v_2i+1; a trailing odd vertex is dropped),
            2 LINE_LOOP (v_i, v_i+1, and v_N-1, v_0 closing it), 3 LINE_STRIP (v_i, v_i+1).
    """
    n = order.shape[0]
    order = order.astype(np.int64, copy=False)
    if mode == 1:
        return order[: n - n % 2].reshape(-1, 2)
    if mode not in (2, 3):
        raise ValueError(f"mode {mode} is not a line mode")
    if n < 2:
        return np.zeros((0, 2), np.int64)
    segments = np.stack([order[:-1], order[1:]], axis=1)
    if mode == 2 and n > 2:
        segments = np.concatenate([segments, [[order[-1], order[0]]]])
    return segments

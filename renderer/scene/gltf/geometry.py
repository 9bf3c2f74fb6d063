"""Mesh geometry: triangle lists from strips and fans, computed normals, generated tangents.

Pure functions on arrays; every one vectorized over triangles (no per-vertex Python loops).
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


def face_normals(positions: np.ndarray, indices: np.ndarray) -> np.ndarray:
    """(T, 3) float64 cross products (p1 − p0) × (p2 − p0): length = twice the area."""
    p = positions.astype(np.float64, copy=False)
    p0, p1, p2 = p[indices[:, 0]], p[indices[:, 1]], p[indices[:, 2]]
    return np.cross(p1 - p0, p2 - p0)


def normalize_rows(v: np.ndarray, fallback: tuple[float, float, float] = (0.0, 0.0, 1.0)):
    """Rows of ``v`` (N, 3) scaled to unit length; zero rows become ``fallback``."""
    length = np.linalg.norm(v, axis=1, keepdims=True)
    good = length[:, 0] > 1e-30
    out = np.empty_like(v)
    out[good] = v[good] / length[good]
    out[~good] = fallback
    return out


def smooth_normals(positions: np.ndarray, indices: np.ndarray) -> np.ndarray:
    """(V, 3) float32 area-weighted vertex normals: Σ of adjacent face cross products, unit."""
    faces = face_normals(positions, indices)
    vertex_count = positions.shape[0]
    flat_index = indices.reshape(-1)
    repeated = np.repeat(faces, 3, axis=0)
    summed = np.stack(
        [np.bincount(flat_index, repeated[:, k], minlength=vertex_count) for k in range(3)],
        axis=1,
    )
    return normalize_rows(summed).astype(np.float32)


def flat_normals(positions: np.ndarray, indices: np.ndarray) -> np.ndarray:
    """(T, 3) float32 unit face normals (for de-indexed vertices: repeat each three times)."""
    return normalize_rows(face_normals(positions, indices)).astype(np.float32)


def generate_tangents(
    positions: np.ndarray, normals: np.ndarray, uvs: np.ndarray, indices: np.ndarray
) -> np.ndarray:
    """(V, 4) float32 tangents from uv derivatives, glTF convention.

    Per triangle, T = ∂P/∂u and B = ∂P/∂v solve [dP1 dP2] = [T B] [[du1 du2], [dv1 dv2]]; they
    are summed per vertex weighted by the triangle's area (unit directions × area), then T is
    made orthogonal to the vertex normal (Gram-Schmidt). glTF's bitangent is
    cross(N, T.xyz) × w and points up the image, i.e. along −∂P/∂v (v runs down the image), so
    w = sign(cross(N, T) · −B). Vertices without a usable uv triangle get an arbitrary unit
    tangent orthogonal to their normal.

    Args:
        positions: (V, 3) object-space positions.
        normals: (V, 3) unit normals.
        uvs: (V, 2) the normal map's texture coordinates (glTF convention).
        indices: (T, 3) int64 triangles.
    """
    p = positions.astype(np.float64, copy=False)
    t = uvs.astype(np.float64, copy=False)
    i0, i1, i2 = indices[:, 0], indices[:, 1], indices[:, 2]
    dp1, dp2 = p[i1] - p[i0], p[i2] - p[i0]
    duv1, duv2 = t[i1] - t[i0], t[i2] - t[i0]
    det = duv1[:, 0] * duv2[:, 1] - duv2[:, 0] * duv1[:, 1]
    usable = np.abs(det) > 1e-20
    inv = np.where(usable, 1.0 / np.where(usable, det, 1.0), 0.0)[:, None]
    face_t = (dp1 * duv2[:, 1:2] - dp2 * duv1[:, 1:2]) * inv
    face_b = (dp2 * duv1[:, 0:1] - dp1 * duv2[:, 0:1]) * inv
    area = 0.5 * np.linalg.norm(np.cross(dp1, dp2), axis=1, keepdims=True)
    face_t = normalize_rows(face_t, (0.0, 0.0, 0.0)) * area
    face_b = normalize_rows(face_b, (0.0, 0.0, 0.0)) * area
    vertex_count = p.shape[0]
    flat_index = indices.reshape(-1)

    def accumulate(values: np.ndarray) -> np.ndarray:
        repeated = np.repeat(values, 3, axis=0)
        return np.stack(
            [np.bincount(flat_index, repeated[:, k], minlength=vertex_count) for k in range(3)],
            axis=1,
        )

    tangent, bitangent = accumulate(face_t), accumulate(face_b)
    n = normals.astype(np.float64, copy=False)
    tangent = tangent - n * np.sum(n * tangent, axis=1, keepdims=True)
    length = np.linalg.norm(tangent, axis=1)
    missing = length < 1e-12
    if np.any(missing):
        # Any unit vector orthogonal to N: N × (the axis least aligned with N).
        nm = n[missing]
        axis = np.zeros_like(nm)
        axis[np.arange(nm.shape[0]), np.argmin(np.abs(nm), axis=1)] = 1.0
        tangent[missing] = np.cross(nm, axis)
    tangent = normalize_rows(tangent, (1.0, 0.0, 0.0))
    handedness = np.where(np.sum(np.cross(n, tangent) * -bitangent, axis=1) < 0.0, -1.0, 1.0)
    return np.concatenate([tangent, handedness[:, None]], axis=1).astype(np.float32)

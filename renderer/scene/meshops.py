"""Mesh operations every scene source shares: the one implementation of each.

Smooth and flat vertex normals, tangent generation, quaternion → rotation matrix and the
T · R · S node matrix. glTF (:mod:`renderer.scene.gltf`) and native scenes
(:mod:`renderer.scene.native`, and :mod:`renderer.pipeline.geometry` for meshes without
normals or tangents) call these, so the same mesh gets the same normals and tangents whichever
format it came in.

Tangent frames follow glTF: a tangent is (x, y, z, w) with handedness w = ±1 and the bitangent
B = w · cross(N, T). glTF's uv v axis points down the image while the normal-map green channel
points up the image, so B is the direction of *decreasing* v: for a plane facing +Z with
uv = (x, −y), T = +X, B = +Y and w = +1 (MikkTSpace's result on the same mesh with GL-style
uvs, v' = 1 − v).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

_EPS = 1e-12


def unit_rows(v: np.ndarray) -> np.ndarray:
    """Rows (last axis) of ``v`` scaled to unit length; rows shorter than 1e-12 are left as
    they are (see :func:`normalize_rows` for a fallback direction instead)."""
    norm = np.sqrt((v * v).sum(axis=-1, keepdims=True))
    return v / np.where(norm > _EPS, norm, 1.0)


def any_perpendicular(n: np.ndarray) -> np.ndarray:
    """(N, 3) unit vectors perpendicular to the unit normals n (N × the least aligned axis)."""
    axis = np.zeros_like(n)
    smallest = np.argmin(np.abs(n), axis=1)
    axis[np.arange(n.shape[0]), smallest] = 1.0
    return unit_rows(np.cross(n, axis))


def face_normals(positions: np.ndarray, indices: np.ndarray) -> np.ndarray:
    """(T, 3) float64 cross products (p1 − p0) × (p2 − p0): length = twice the area."""
    p = positions.astype(np.float64, copy=False)
    p0, p1, p2 = p[indices[:, 0]], p[indices[:, 1]], p[indices[:, 2]]
    return np.cross(p1 - p0, p2 - p0)


def normalize_rows(v: np.ndarray, fallback: tuple[float, float, float] = (0.0, 0.0, 1.0)):
    """Rows of ``v`` (N, 3) scaled to unit length; zero rows become ``fallback``."""
    length = np.linalg.norm(v, axis=1, keepdims=True)
    good = length > 1e-30
    # one division over every row (a masked gather and scatter cost 3× as much); the rare
    # zero rows are fixed afterwards
    out = v / np.where(good, length, np.ones((), length.dtype))
    if not good.all():
        out[~good[:, 0]] = fallback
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
    """Per-vertex tangents (V, 4) for a triangle mesh, glTF convention.

    Per triangle, dP/du and dP/dv solve e1 = du1·dP/du + dv1·dP/dv, e2 likewise. At each corner
    the triangle's dP/du is projected onto the vertex normal's plane, normalized and
    accumulated weighted by the corner angle (as MikkTSpace does); the sum is normalized
    (Gram–Schmidt against the normal). w = +1 when cross(N, T) points along −dP/dv (the
    image's up direction, see the module docstring), else −1. Unlike MikkTSpace no vertices are
    split: a vertex shared by mirrored uv islands gets one averaged frame. Triangles with
    degenerate uvs contribute nothing; vertices left without a tangent get an arbitrary unit
    tangent perpendicular to the normal and w = +1.

    Args:
        positions: (V, 3); normals: (V, 3); uvs: (V, 2); indices: (T, 3) int.
    Returns:
        (V, 4) float32 (unit xyz orthogonal to the normal, w = ±1).
    """
    P = np.asarray(positions, np.float64)
    Nv = unit_rows(np.asarray(normals, np.float64))
    UV = np.asarray(uvs, np.float64)
    tri = np.asarray(indices, np.int64).reshape(-1, 3)
    V = P.shape[0]
    p0, p1, p2 = P[tri[:, 0]], P[tri[:, 1]], P[tri[:, 2]]
    t0, t1, t2 = UV[tri[:, 0]], UV[tri[:, 1]], UV[tri[:, 2]]
    e1, e2 = p1 - p0, p2 - p0
    d1, d2 = t1 - t0, t2 - t0
    det = d1[:, 0] * d2[:, 1] - d2[:, 0] * d1[:, 1]
    valid = np.abs(det) > _EPS
    inv = np.where(valid, 1.0 / np.where(valid, det, 1.0), 0.0)[:, None]
    dpdu = (e1 * d2[:, 1:2] - e2 * d1[:, 1:2]) * inv
    dpdv = (e2 * d1[:, 0:1] - e1 * d2[:, 0:1]) * inv

    tang = np.zeros((V, 3))
    bitang = np.zeros((V, 3))
    corners = [(tri[:, 0], p1 - p0, p2 - p0), (tri[:, 1], p2 - p1, p0 - p1),
               (tri[:, 2], p0 - p2, p1 - p2)]  # fmt: skip
    for vertex, a, b in corners:
        cos_angle = (unit_rows(a) * unit_rows(b)).sum(axis=1)
        angle = np.arccos(np.clip(cos_angle, -1.0, 1.0)) * valid
        n = Nv[vertex]
        t_proj = unit_rows(dpdu - n * (dpdu * n).sum(axis=1, keepdims=True))
        b_proj = unit_rows(dpdv - n * (dpdv * n).sum(axis=1, keepdims=True))
        for k in range(3):
            tang[:, k] += np.bincount(vertex, weights=t_proj[:, k] * angle, minlength=V)
            bitang[:, k] += np.bincount(vertex, weights=b_proj[:, k] * angle, minlength=V)
    T = tang - Nv * (tang * Nv).sum(axis=1, keepdims=True)
    length = np.sqrt((T * T).sum(axis=1))
    has = length > 1e-10
    T = np.where(has[:, None], T / np.where(has, length, 1.0)[:, None], any_perpendicular(Nv))
    w = np.where((np.cross(Nv, T) * -bitang).sum(axis=1) < 0.0, -1.0, 1.0)
    out = np.empty((V, 4), np.float32)
    out[:, :3] = T
    out[:, 3] = w
    return out


def quaternion_matrix(q: Sequence[float] | np.ndarray) -> np.ndarray:
    """(3, 3) float64 rotation of the quaternion (x, y, z, w), normalized first.

    The caller rejects a zero quaternion (its error names the field).
    """
    q = np.asarray(q, np.float64)
    x, y, z, w = q / np.sqrt(np.sum(q * q))
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def trs_matrix(
    translation: Sequence[float] | np.ndarray | None = None,
    rotation: Sequence[float] | np.ndarray | None = None,
    scale: Sequence[float] | np.ndarray | None = None,
) -> np.ndarray:
    """(4, 4) float64 T · R · S from a translation (3,), a quaternion (x, y, z, w) (normalized
    here) and a scale (3,); a part left out is the identity."""
    m = np.eye(4)
    if rotation is not None:
        m[:3, :3] = quaternion_matrix(rotation)
    if scale is not None:
        m[:3, :3] *= np.asarray(scale, np.float64)[None, :]
    if translation is not None:
        m[:3, 3] = translation
    return m

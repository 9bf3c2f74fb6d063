"""Clipping in homogeneous space: the near and far planes, and a guard band for x and y.

Triangles entirely outside any viewport plane are dropped; triangles crossing the near or far
plane or the guard band are cut (Sutherland–Hodgman, one plane at a time, vectorized over the
crossing triangles: one inside vertex gives one triangle, two give two). Each output vertex
carries its barycentric coordinates in the source triangle, so later stages interpolate the
source triangle's attributes and never need clipped attributes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from renderer.kernels import resolve_kernels
from renderer.pipeline import vertex_kernels
from renderer.pipeline.geometry import clip_matrix, to_clip


@dataclass
class ClippedTriangles:
    """Triangles ready for the viewport transform: the unclipped ones by reference to the
    clip-space vertices (no per-corner copies), the pieces of clipped ones explicitly.

    Attributes:
        vertices: (V, 4) float64 clip-space vertex positions.
        faces: (U, 3) int64 vertex indices of the unclipped triangles.
        kept: (U,) int64 their source triangles.
        pieces: (C, 3, 4) float64 clip-space vertices of the pieces of clipped triangles.
        piece_source: (C,) int64 the source triangle of each piece.
        piece_bary: (C, 3, 3) float32; row k = barycentric coordinates of piece vertex k in
            the source triangle.
    """

    vertices: np.ndarray
    faces: np.ndarray
    kept: np.ndarray
    pieces: np.ndarray
    piece_source: np.ndarray
    piece_bary: np.ndarray

    @property
    def unclipped(self) -> int:
        return int(self.kept.shape[0])

    @property
    def source(self) -> np.ndarray:
        """(U + C,) source triangle of every triangle: unclipped ones first, then pieces (not
        to be written: ``kept`` itself when nothing was cut)."""
        if self.piece_source.size == 0:
            return self.kept
        return np.concatenate([self.kept, self.piece_source])

    def __len__(self) -> int:
        return self.unclipped + int(self.piece_source.shape[0])


def guard_band(width: int, height: int) -> float:
    """Guard-band half-extent in NDC units: keeps screen coordinates within ±2¹⁴ pixels, so that
    fixed-point edge functions (8 sub-pixel bits) fit easily in int64."""
    return max(1.0, 16384.0 / max(width, height))


def clip_planes(guard: float, far: bool) -> np.ndarray:
    """(P, 4) clip planes as ``dot(plane, v) ≥ 0`` inside: near, [far], ±x, ±y (guard band)."""
    planes = [[0, 0, 1, 1]] + ([[0, 0, -1, 1]] if far else [])
    planes += [[1, 0, 0, guard], [-1, 0, 0, guard], [0, 1, 0, guard], [0, -1, 0, guard]]
    return np.asarray(planes, np.float64)


def outcodes(vertices: np.ndarray, planes: np.ndarray, kernels: str | None = None) -> np.ndarray:
    """(V,) uint8: bit p set where vertex v lies outside plane p (``dot(plane, v) < 0``).

    Args:
        vertices: (V, 4) float64 clip-space positions.
        planes: (P ≤ 8, 4) float64 planes from :func:`clip_planes`.
    """
    if resolve_kernels(kernels) == "numba":
        out = np.empty(vertices.shape[0], np.uint8)
        vertex_kernels.outcode_kernel(np.ascontiguousarray(vertices), planes, out)
        return out
    code = np.zeros(vertices.shape[0], np.uint8)
    x, y, z, w = (vertices[:, k] for k in range(4))
    for p, (a, b, c, d) in enumerate(planes):
        code |= ((a * x + b * y + c * z + d * w) < 0).astype(np.uint8) << np.uint8(p)
    return code


def clip_triangles(
    clip_vertices: np.ndarray,
    faces: np.ndarray,
    guard: float,
    far: bool = True,
    kernels: str | None = None,
) -> ClippedTriangles:
    """Clips triangles against the view volume.

    Args:
        clip_vertices: (V, 4) float64 clip-space vertex positions.
        faces: (T, 3) int64 vertex indices.
        guard: guard-band half-extent (NDC units, see :func:`guard_band`).
        far: whether to clip against the far plane (False for an infinite projection).
        kernels: ``numba`` or ``numpy`` for the outcodes and the classification (the few
            triangles that are cut are cut by numpy either way).

    Returns:
        The triangles to rasterize: unclipped ones first, then the pieces of clipped ones.
    """
    planes = clip_planes(guard, far)
    viewport = clip_planes(1.0, far)
    # Outcodes: one bit per plane a vertex is outside of.
    view_code = outcodes(clip_vertices, viewport, kernels)
    guard_code = outcodes(clip_vertices, planes, kernels)
    return _clip_classified(clip_vertices, faces, view_code, guard_code, planes, kernels)


def clip_world_triangles(
    positions: np.ndarray,
    faces: np.ndarray,
    view: np.ndarray,
    projection: np.ndarray,
    guard: float,
    far: bool = True,
    kernels: str | None = None,
) -> ClippedTriangles:
    """World-space triangles to clip space (:func:`renderer.pipeline.geometry.to_clip`),
    clipped (:func:`clip_triangles`): the same arrays, where the compiled kernels transform
    every vertex and take both its outcodes in one pass.

    Args:
        positions: (V, 3) float64 world positions; faces: (T, 3) int64 vertex indices.
        view, projection: (4, 4) float64 camera matrices.
        guard, far, kernels: as :func:`clip_triangles`.
    """
    if resolve_kernels(kernels) != "numba":
        clip = to_clip(positions, view, projection, kernels)
        return clip_triangles(clip, faces, guard, far, kernels)
    planes = clip_planes(guard, far)
    n = positions.shape[0]
    clip = np.empty((n, 4))
    view_code, guard_code = np.empty(n, np.uint8), np.empty(n, np.uint8)
    vertex_kernels.clip_codes_kernel(
        np.ascontiguousarray(positions, np.float64),
        clip_matrix(view, projection),
        clip_planes(1.0, far),
        planes,
        float(guard),
        bool(far),
        clip,
        view_code,
        guard_code,
    )
    return _clip_classified(clip, faces, view_code, guard_code, planes, "numba")


def _clip_classified(
    clip_vertices: np.ndarray,
    faces: np.ndarray,
    view_code: np.ndarray,
    guard_code: np.ndarray,
    planes: np.ndarray,
    kernels: str | None,
) -> ClippedTriangles:
    """:func:`clip_triangles` from the vertices' (V,) outcodes against the viewport and the
    guard ``planes``."""
    if resolve_kernels(kernels) == "numba":
        faces = np.ascontiguousarray(faces, np.int64)
        kind = np.empty(faces.shape[0], np.int8)
        n_kept, n_cut = vertex_kernels.classify_kernel(view_code, guard_code, faces, kind)
        if n_kept == faces.shape[0]:  # all inside the guard band (often): no copy
            kept, kept_faces, cut = np.arange(n_kept), faces, np.zeros(0, np.int64)
        else:
            kept, kept_faces = np.empty(n_kept, np.int64), np.empty((n_kept, 3), np.int64)
            cut = np.empty(n_cut, np.int64)
            vertex_kernels.split_kinds_kernel(kind, faces, kept, kept_faces, cut)
    else:
        vc, gc = view_code[faces], guard_code[faces]
        rejected = (vc[:, 0] & vc[:, 1] & vc[:, 2]) != 0
        crossing = (gc[:, 0] | gc[:, 1] | gc[:, 2]) != 0
        cut = np.flatnonzero(~rejected & crossing)
        kept = np.flatnonzero(~rejected & ~crossing)
        kept_faces = faces[kept]

    empty = ClippedTriangles(
        clip_vertices,
        kept_faces,
        kept,
        np.zeros((0, 3, 4)),
        np.zeros(0, np.int64),
        np.zeros((0, 3, 3), np.float32),
    )
    if cut.size == 0:
        return empty
    pos = clip_vertices[faces[cut]]  # (C, 3, 4)
    bary = np.broadcast_to(np.eye(3), (cut.size, 3, 3)).copy()
    src = cut
    for plane in planes:
        pos, bary, src = _clip_against_plane(pos, bary, src, plane)
        if src.size == 0:
            break
    empty.pieces, empty.piece_source, empty.piece_bary = pos, src, bary.astype(np.float32)
    return empty


def _clip_against_plane(
    pos: np.ndarray, bary: np.ndarray, src: np.ndarray, plane: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One Sutherland–Hodgman step for (N, 3, 4) triangles against one plane, winding kept."""
    d = pos @ plane  # (N, 3)
    inside = d >= 0
    count = inside.sum(axis=1)
    all_in = count == 3
    one = np.flatnonzero(count == 1)
    two = np.flatnonzero(count == 2)

    def rotate(idx: np.ndarray, odd: np.ndarray) -> tuple[np.ndarray, ...]:
        # Rotate each triangle so that its odd vertex (the lone inside or outside one) is first.
        k = np.argmax(odd[idx], axis=1)
        order = (k[:, None] + np.arange(3)) % 3
        rows = idx[:, None]
        return pos[rows, order], bary[rows, order], d[rows, order]

    out_pos, out_bary, out_src = [pos[all_in]], [bary[all_in]], [src[all_in]]
    if one.size:
        p, b, dd = rotate(one, inside)  # vertex 0 inside, 1 and 2 outside
        t1 = (dd[:, 0] / (dd[:, 0] - dd[:, 1]))[:, None]
        t2 = (dd[:, 0] / (dd[:, 0] - dd[:, 2]))[:, None]
        p01, b01 = p[:, 0] + t1 * (p[:, 1] - p[:, 0]), b[:, 0] + t1 * (b[:, 1] - b[:, 0])
        p02, b02 = p[:, 0] + t2 * (p[:, 2] - p[:, 0]), b[:, 0] + t2 * (b[:, 2] - b[:, 0])
        out_pos.append(np.stack([p[:, 0], p01, p02], axis=1))
        out_bary.append(np.stack([b[:, 0], b01, b02], axis=1))
        out_src.append(src[one])
    if two.size:
        p, b, dd = rotate(two, ~inside)  # vertex 0 outside, 1 and 2 inside
        t1 = (dd[:, 1] / (dd[:, 1] - dd[:, 0]))[:, None]
        t2 = (dd[:, 2] / (dd[:, 2] - dd[:, 0]))[:, None]
        p10, b10 = p[:, 1] + t1 * (p[:, 0] - p[:, 1]), b[:, 1] + t1 * (b[:, 0] - b[:, 1])
        p20, b20 = p[:, 2] + t2 * (p[:, 0] - p[:, 2]), b[:, 2] + t2 * (b[:, 0] - b[:, 2])
        # Quad p10, p1, p2, p20 (winding of 0, 1, 2 kept) as two triangles.
        out_pos.append(np.stack([p10, p[:, 1], p[:, 2]], axis=1))
        out_bary.append(np.stack([b10, b[:, 1], b[:, 2]], axis=1))
        out_pos.append(np.stack([p10, p[:, 2], p20], axis=1))
        out_bary.append(np.stack([b10, b[:, 2], b20], axis=1))
        out_src.extend([src[two], src[two]])
    return np.concatenate(out_pos), np.concatenate(out_bary), np.concatenate(out_src)

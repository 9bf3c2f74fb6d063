"""Procedural meshes: cube, UV sphere, icosphere, plane, cylinder, cone, torus.

Each returns a :class:`renderer.scene.model.Primitive` (positions, normals, uvs, CCW indices)
centred on the origin, +Y up. UV spheres are indexed quad by quad (rows of quads, two triangles
each).
"""

from __future__ import annotations

import numpy as np

from renderer.scene.model import Primitive


def _primitive(p: np.ndarray, n: np.ndarray, uv: np.ndarray, f: np.ndarray) -> Primitive:
    return Primitive(
        positions=p.astype(np.float32),
        indices=f.astype(np.int64).reshape(-1, 3),
        normals=n.astype(np.float32),
        uvs=[uv.astype(np.float32)],
    )


def _grid_faces(rows: int, cols: int) -> np.ndarray:
    """Two CCW triangles per quad of a (rows + 1) × (cols + 1) vertex grid, quad by quad, for a
    grid whose rows go along -v (top to bottom) and columns along +u seen from the front."""
    r, c = np.meshgrid(np.arange(rows), np.arange(cols), indexing="ij")
    a = (r * (cols + 1) + c).ravel()
    b, d = a + 1, a + cols + 1
    e = d + 1
    return np.stack([np.stack([a, d, b], 1), np.stack([b, d, e], 1)], 1).reshape(-1, 3)


def uv_sphere(radius: float = 1.0, segments: int = 32, rings: int = 16) -> Primitive:
    """A UV sphere: ``segments`` around the Y axis, ``rings`` from pole to pole; 2·s·r triangles
    (the pole quads included, as degenerate-edged triangles)."""
    theta = np.linspace(0.0, np.pi, rings + 1)  # from +Y down
    phi = np.linspace(0.0, 2.0 * np.pi, segments + 1)
    t, p = np.meshgrid(theta, phi, indexing="ij")
    n = np.stack([np.sin(t) * np.sin(p), np.cos(t), np.sin(t) * np.cos(p)], -1).reshape(-1, 3)
    uv = np.stack([p / (2 * np.pi), t / np.pi], -1).reshape(-1, 2)
    return _primitive(n * radius, n, uv, _grid_faces(rings, segments))


def icosphere(radius: float = 1.0, subdivisions: int = 2) -> Primitive:
    """An icosahedron subdivided ``subdivisions`` times (20·4^s triangles), projected on the
    sphere; uvs are the spherical projection."""
    g = (1.0 + 5**0.5) / 2.0
    v = np.array(
        [
            [-1, g, 0],
            [1, g, 0],
            [-1, -g, 0],
            [1, -g, 0],
            [0, -1, g],
            [0, 1, g],
            [0, -1, -g],
            [0, 1, -g],
            [g, 0, -1],
            [g, 0, 1],
            [-g, 0, -1],
            [-g, 0, 1],
        ],
        np.float64,
    )
    f = np.array(
        [
            [0, 11, 5],
            [0, 5, 1],
            [0, 1, 7],
            [0, 7, 10],
            [0, 10, 11],
            [1, 5, 9],
            [5, 11, 4],
            [11, 10, 2],
            [10, 7, 6],
            [7, 1, 8],
            [3, 9, 4],
            [3, 4, 2],
            [3, 2, 6],
            [3, 6, 8],
            [3, 8, 9],
            [4, 9, 5],
            [2, 4, 11],
            [6, 2, 10],
            [8, 6, 7],
            [9, 8, 1],
        ],
        np.int64,
    )
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    for _ in range(subdivisions):
        edges = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
        unique, inverse = np.unique(edges, axis=0, return_inverse=True)
        mid = v[unique[:, 0]] + v[unique[:, 1]]
        mid /= np.linalg.norm(mid, axis=1, keepdims=True)
        m = inverse.reshape(3, -1).T + v.shape[0]  # midpoints of edges 01, 12, 20
        v = np.concatenate([v, mid])
        a, b, c = f[:, 0], f[:, 1], f[:, 2]
        f = np.concatenate(
            [
                np.stack([a, m[:, 0], m[:, 2]], 1),
                np.stack([b, m[:, 1], m[:, 0]], 1),
                np.stack([c, m[:, 2], m[:, 1]], 1),
                m,
            ]
        ).reshape(-1, 3)
    uv = np.stack(
        [
            0.5 + np.arctan2(v[:, 0], v[:, 2]) / (2 * np.pi),
            np.arccos(np.clip(v[:, 1], -1, 1)) / np.pi,
        ],
        -1,
    )
    return _primitive(v * radius, v, uv, f)


def plane(size: float = 2.0, subdivisions: int = 1) -> Primitive:
    """A square in the XZ plane facing +Y, ``size`` wide, ``subdivisions`` quads per side."""
    s = np.linspace(-size / 2, size / 2, subdivisions + 1)
    z, x = np.meshgrid(s, s, indexing="ij")  # rows run along +z (toward the viewer)
    p = np.stack([x, np.zeros_like(x), z], -1).reshape(-1, 3)
    n = np.tile([0.0, 1.0, 0.0], (p.shape[0], 1))
    uv = np.stack([(x + size / 2) / size, (z + size / 2) / size], -1).reshape(-1, 2)
    # Rows along +z seen from +Y: the grid's "down" is +z, so _grid_faces' winding is CCW from +Y.
    return _primitive(p, n, uv, _grid_faces(subdivisions, subdivisions))


def cube(size: float = 1.0) -> Primitive:
    """An axis-aligned cube with 24 vertices (flat normals) and 12 triangles."""
    h = size / 2
    faces = []
    for axis in range(3):
        for sign in (1.0, -1.0):
            n = np.zeros(3)
            n[axis] = sign
            u = np.zeros(3)
            u[(axis + 1) % 3] = 1.0
            v = np.cross(n, u)
            corners = [
                n * h + (cu * u + cv * v) * h for cu, cv in ((-1, -1), (1, -1), (1, 1), (-1, 1))
            ]
            faces.append((np.array(corners), n))
    p = np.concatenate([c for c, _ in faces])
    n = np.repeat(np.array([nn for _, nn in faces]), 4, axis=0)
    uv = np.tile([[0, 1], [1, 1], [1, 0], [0, 0]], (6, 1)).astype(np.float64)
    base = np.arange(6)[:, None] * 4
    f = np.concatenate([base + [0, 1, 2], base + [0, 2, 3]], axis=1).reshape(-1, 3)
    return _primitive(p, n, uv, f)


def cylinder(
    radius: float = 0.5,
    height: float = 1.0,
    segments: int = 32,
    caps: bool = True,
    top_radius: float | None = None,
) -> Primitive:
    """A cylinder (or a cone frustum with ``top_radius``) along Y, centred on the origin."""
    top = radius if top_radius is None else top_radius
    phi = np.linspace(0.0, 2 * np.pi, segments + 1)
    slope = (radius - top) / height
    ring_n = np.stack([np.sin(phi), np.full_like(phi, slope), np.cos(phi)], -1)
    ring_n /= np.linalg.norm(ring_n, axis=1, keepdims=True)
    top_p = np.stack([top * np.sin(phi), np.full_like(phi, height / 2), top * np.cos(phi)], -1)
    bot_p = np.stack(
        [radius * np.sin(phi), np.full_like(phi, -height / 2), radius * np.cos(phi)], -1
    )
    p = [np.concatenate([top_p, bot_p])]
    n = [np.concatenate([ring_n, ring_n])]
    uv = [
        np.concatenate(
            [
                np.stack([phi / (2 * np.pi), np.zeros_like(phi)], -1),
                np.stack([phi / (2 * np.pi), np.ones_like(phi)], -1),
            ]
        )
    ]
    f = [_grid_faces(1, segments)]
    count = 2 * (segments + 1)
    if caps:
        for y, sign, r in ((height / 2, 1.0, top), (-height / 2, -1.0, radius)):
            if r <= 0:
                continue
            centre = np.array([[0.0, y, 0.0]])
            rim = np.stack([r * np.sin(phi[:-1]), np.full(segments, y), r * np.cos(phi[:-1])], -1)
            p.append(np.concatenate([centre, rim]))
            n.append(np.tile([0.0, sign, 0.0], (segments + 1, 1)))
            uv.append(
                np.concatenate(
                    [[[0.5, 0.5]], 0.5 + 0.5 * np.stack([np.sin(phi[:-1]), np.cos(phi[:-1])], -1)]
                )
            )
            i = np.arange(segments)
            j = (i + 1) % segments
            tri = (
                np.stack([np.zeros(segments, np.int64), i + 1, j + 1], 1)
                if sign > 0
                else np.stack([np.zeros(segments, np.int64), j + 1, i + 1], 1)
            )
            f.append(tri + count)
            count += segments + 1
    return _primitive(np.concatenate(p), np.concatenate(n), np.concatenate(uv), np.concatenate(f))


def cone(radius: float = 0.5, height: float = 1.0, segments: int = 32) -> Primitive:
    """A cone along Y with its apex at +height/2."""
    return cylinder(radius, height, segments, caps=True, top_radius=0.0)


def torus(
    major_radius: float = 1.0, minor_radius: float = 0.25, segments: int = 48, rings: int = 24
) -> Primitive:
    """A torus around the Y axis."""
    u = np.linspace(0, 2 * np.pi, segments + 1)
    v = np.linspace(0, 2 * np.pi, rings + 1)
    vv, uu = np.meshgrid(v, u, indexing="ij")
    centre = np.stack([np.sin(uu), np.zeros_like(uu), np.cos(uu)], -1)
    n = np.cos(vv)[..., None] * centre + np.sin(vv)[..., None] * np.array([0.0, 1.0, 0.0])
    p = centre * major_radius + n * minor_radius
    uv = np.stack([uu / (2 * np.pi), vv / (2 * np.pi)], -1)
    return _primitive(
        p.reshape(-1, 3),
        n.reshape(-1, 3),
        uv.reshape(-1, 2),
        _grid_faces(rings, segments)[:, [0, 2, 1]],
    )

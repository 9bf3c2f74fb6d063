"""Surface detail: tangent-space normal mapping, tangent generation, bump mapping and uv
projections for meshes without texture coordinates. Pure functions over flat arrays.

Tangent frames follow glTF: a tangent is (x, y, z, w) with handedness w = ±1 and the bitangent
B = w · cross(N, T). glTF's uv v axis points down the image while the normal-map green channel
points up the image, so B is the direction of *decreasing* v: for a plane facing +Z with
uv = (x, −y), T = +X, B = +Y and w = +1 (MikkTSpace's result on the same mesh with GL-style
uvs, v' = 1 − v).
"""

from __future__ import annotations

import numpy as np

from renderer.textures.sampling import sample_texture
from renderer.textures.texture import Texture

PROJECTIONS = ("planar", "cylindrical", "spherical", "box")
_EPS = 1e-12


def _normalize(v: np.ndarray) -> np.ndarray:
    norm = np.sqrt((v * v).sum(axis=-1, keepdims=True))
    return v / np.where(norm > _EPS, norm, 1.0)


def _any_perpendicular(n: np.ndarray) -> np.ndarray:
    """(N, 3) unit vectors perpendicular to the unit normals n."""
    axis = np.zeros_like(n)
    smallest = np.argmin(np.abs(n), axis=1)
    axis[np.arange(n.shape[0]), smallest] = 1.0
    return _normalize(np.cross(n, axis))


def perturb_normal_tangent_space(
    n: np.ndarray, t: np.ndarray, normal_sample: np.ndarray, scale: float | np.ndarray = 1.0
) -> np.ndarray:
    """The glTF normal-mapped normal.

    n_ts = (2 · rgb − 1) · (scale, scale, 1), result = normalize(T·x + B·y + N·z), where N is the
    normalized interpolated normal, T the interpolated tangent made orthogonal to N
    (Gram–Schmidt) and normalized, B = w · cross(N, T) (w < 0 → −1, else +1).

    Args:
        n: (N, 3) interpolated normals. t: (N, 4) interpolated tangents with handedness in w.
        normal_sample: (N, 3) (or (N, 4)) normal-map texels, linear [0, 1] (a data texture:
            decode it with srgb=False).
        scale: the normalTexture scale (scalar or (N,)).
    Returns:
        (N, 3) float32 unit normals. Where the tangent is degenerate (parallel to N or zero) the
        unperturbed normal is returned.
    """
    N = _normalize(np.asarray(n, np.float64))
    t = np.asarray(t, np.float64)
    T = t[:, :3] - N * (t[:, :3] * N).sum(axis=1, keepdims=True)
    t_len = np.sqrt((T * T).sum(axis=1))
    ok = t_len > 1e-8
    T = T / np.where(ok, t_len, 1.0)[:, None]
    w = np.where(t[:, 3] < 0, -1.0, 1.0)[:, None] if t.shape[1] > 3 else 1.0
    B = w * np.cross(N, T)
    rgb = np.asarray(normal_sample, np.float64)[:, :3]
    s = np.asarray(scale, np.float64).reshape(-1, 1) if np.ndim(scale) else float(scale)
    x = (2.0 * rgb[:, 0:1] - 1.0) * s
    y = (2.0 * rgb[:, 1:2] - 1.0) * s
    z = 2.0 * rgb[:, 2:3] - 1.0
    out = _normalize(T * x + B * y + N * z)
    return np.where(ok[:, None], out, N).astype(np.float32)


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
    Nv = _normalize(np.asarray(normals, np.float64))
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
        cos_angle = (_normalize(a) * _normalize(b)).sum(axis=1)
        angle = np.arccos(np.clip(cos_angle, -1.0, 1.0)) * valid
        n = Nv[vertex]
        t_proj = _normalize(dpdu - n * (dpdu * n).sum(axis=1, keepdims=True))
        b_proj = _normalize(dpdv - n * (dpdv * n).sum(axis=1, keepdims=True))
        for k in range(3):
            tang[:, k] += np.bincount(vertex, weights=t_proj[:, k] * angle, minlength=V)
            bitang[:, k] += np.bincount(vertex, weights=b_proj[:, k] * angle, minlength=V)
    T = tang - Nv * (tang * Nv).sum(axis=1, keepdims=True)
    length = np.sqrt((T * T).sum(axis=1))
    has = length > 1e-10
    T = np.where(has[:, None], T / np.where(has, length, 1.0)[:, None], _any_perpendicular(Nv))
    w = np.where((np.cross(Nv, T) * -bitang).sum(axis=1) < 0.0, -1.0, 1.0)
    out = np.empty((V, 4), np.float32)
    out[:, :3] = T
    out[:, 3] = w
    return out


def bump_map_normal(
    n: np.ndarray,
    dpdx: np.ndarray,
    dpdy: np.ndarray,
    height_dx: np.ndarray,
    height_dy: np.ndarray,
    scale: float = 1.0,
) -> np.ndarray:
    """Blinn (1978) bump mapping from screen-space derivatives (Mikkelsen 2010's formulation).

    The surface is displaced by ``scale · h`` along its normal. With σx = dP/dx, σy = dP/dy,
    R1 = σy × N, R2 = N × σx, det = σx · R1 and the height's screen derivatives
    (∂h/∂x, ∂h/∂y), the perturbed normal is normalize(|det| N − sign(det) (s ∂h/∂x R1 +
    s ∂h/∂y R2)) = normalize(N − s ∇_surface h).

    Args:
        n: (N, 3) unit normals. dpdx, dpdy: (N, 3) world position derivatives per pixel.
        height_dx, height_dy: (N,) height change per pixel step in x and y.
        scale: height units → world units.
    Returns:
        (N, 3) float32 unit normals (n itself where the derivatives are degenerate).
    """
    N = _normalize(np.asarray(n, np.float64))
    sx = np.asarray(dpdx, np.float64)
    sy = np.asarray(dpdy, np.float64)
    r1 = np.cross(sy, N)
    r2 = np.cross(N, sx)
    det = (sx * r1).sum(axis=1, keepdims=True)
    hx = np.asarray(height_dx, np.float64).reshape(-1, 1) * scale
    hy = np.asarray(height_dy, np.float64).reshape(-1, 1) * scale
    grad = np.sign(det) * (hx * r1 + hy * r2)
    bumped = np.abs(det) * N - grad
    ok = (np.abs(det[:, 0]) > 1e-30) & np.isfinite(bumped).all(axis=1)
    return np.where(ok[:, None], _normalize(np.where(ok[:, None], bumped, N)), N).astype(np.float32)


def height_gradient(
    tex: Texture,
    uv: np.ndarray,
    duv_dx: np.ndarray,
    duv_dy: np.ndarray,
    *,
    wrap_s: str = "repeat",
    wrap_t: str = "repeat",
    filter: str = "bilinear",  # noqa: A002
    channel: int = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """Screen-space derivatives of a height map by central differences over one pixel.

    ∂h/∂x ≈ h(uv + ½ duv_dx) − h(uv − ½ duv_dx), likewise for y; h is ``channel`` (red) of
    the (data, srgb=False) texture, sampled with ``filter`` (the derivatives are passed on, so a
    mip-mapped filter reads the level matching the pixel footprint).

    Returns:
        (∂h/∂x, ∂h/∂y), each (N,) float32.
    """
    uv = np.asarray(uv, np.float32)
    hx = 0.5 * np.asarray(duv_dx, np.float32)
    hy = 0.5 * np.asarray(duv_dy, np.float32)
    n = uv.shape[0]
    stacked = np.concatenate([uv + hx, uv - hx, uv + hy, uv - hy])
    dx4 = np.concatenate([duv_dx] * 4) if filter != "bilinear" else None
    dy4 = np.concatenate([duv_dy] * 4) if filter != "bilinear" else None
    h = sample_texture(tex, stacked, dx4, dy4, filter=filter, wrap_s=wrap_s, wrap_t=wrap_t)[
        :, channel
    ]
    return h[:n] - h[n : 2 * n], h[2 * n : 3 * n] - h[3 * n :]


def project_uvs(positions: np.ndarray, normals: np.ndarray | None, kind: str) -> np.ndarray:
    """Texture coordinates for a mesh without any, from its object-space geometry.

    Axes (object space, glTF: +Y up; "image up" is −v):
        * ``planar``: along the bounding box's thinnest axis; the image's right/up are
          +X/+Y (thin Z), +X/−Z (thin Y: seen from above), −Z/+Y (thin X: seen from +X).
          Scaled by the larger of the two extents (aspect kept), from the box's corner.
        * ``cylindrical``: about the +Y axis through the box centre, u = 0.5 +
          atan2(x − cx, −(z − cz)) / 2π (as the environment map), v = (y_max − y)/(y_max − y_min).
        * ``spherical``: about the box centre, u as cylindrical, v = acos(ŷ) / π.
        * ``box``: per vertex, planar along the normal's dominant axis, unmirrored as seen from
          outside (+Z: (x, −y), −Z: (−x, −y), +X: (−z, −y), −X: (z, −y), +Y: (x, z),
          −Y: (x, −z)), scaled by the box's largest extent.
    No vertices are split, so cylindrical/spherical uvs smear across the u seam's triangles.

    Args:
        positions: (V, 3). normals: (V, 3) (needed for ``box``; computed as 0 → +Z if None).
    Returns:
        (V, 2) float32.
    """
    if kind not in PROJECTIONS:
        raise ValueError(f"unknown uv projection {kind!r}")
    P = np.asarray(positions, np.float64)
    if P.shape[0] == 0:
        return np.zeros((0, 2), np.float32)
    lo, hi = P.min(axis=0), P.max(axis=0)
    extent = hi - lo
    centre = (lo + hi) / 2.0
    d = P - centre
    if kind == "planar":
        thin = int(np.argmin(extent))
        if thin == 2:
            a, b = P[:, 0] - lo[0], hi[1] - P[:, 1]
            ea, eb = extent[0], extent[1]
        elif thin == 1:
            a, b = P[:, 0] - lo[0], P[:, 2] - lo[2]
            ea, eb = extent[0], extent[2]
        else:
            a, b = hi[2] - P[:, 2], hi[1] - P[:, 1]
            ea, eb = extent[2], extent[1]
        size = max(ea, eb) or 1.0
        return np.stack([a / size, b / size], axis=1).astype(np.float32)
    if kind in ("cylindrical", "spherical"):
        u = 0.5 + np.arctan2(d[:, 0], -d[:, 2]) / (2.0 * np.pi)
        if kind == "cylindrical":
            v = (hi[1] - P[:, 1]) / (extent[1] or 1.0)
        else:
            r = np.sqrt((d * d).sum(axis=1))
            v = np.arccos(np.clip(d[:, 1] / np.where(r > 0, r, 1.0), -1.0, 1.0)) / np.pi
        return np.stack([u, v], axis=1).astype(np.float32)
    n = np.zeros_like(P) if normals is None else np.asarray(normals, np.float64)
    axis = np.argmax(np.abs(n), axis=1)
    sign = np.sign(n[np.arange(P.shape[0]), axis])
    sign = np.where(sign == 0, 1.0, sign)
    size = float(extent.max()) or 1.0
    x, y, z = P[:, 0] - lo[0], P[:, 1] - lo[1], P[:, 2] - lo[2]
    X, Y, Z = extent
    u = np.select(
        [(axis == 2) & (sign > 0), axis == 2, (axis == 0) & (sign > 0), axis == 0],
        [x, X - x, Z - z, z],
        x,
    )
    v = np.select([axis != 1, sign > 0], [Y - y, z], Z - z)
    return np.stack([u / size, v / size], axis=1).astype(np.float32)

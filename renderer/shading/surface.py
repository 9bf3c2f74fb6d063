"""Surface detail: tangent-space normal mapping, bump mapping and uv projections for meshes
without texture coordinates. Pure functions over flat arrays.

Tangent frames follow glTF (see :mod:`renderer.scene.meshops`, which generates them): a tangent
is (x, y, z, w) with handedness w = ±1 and the bitangent B = w · cross(N, T), the direction of
decreasing v (up the image).
"""

from __future__ import annotations

import numpy as np

from renderer.scene.meshops import unit_rows
from renderer.scene.model import UV_PROJECTIONS
from renderer.textures.sampling import sample_texture
from renderer.textures.texture import Texture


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
    N = unit_rows(np.asarray(n, np.float64))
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
    out = unit_rows(T * x + B * y + N * z)
    return np.where(ok[:, None], out, N).astype(np.float32)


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
    N = unit_rows(np.asarray(n, np.float64))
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
    return np.where(ok[:, None], unit_rows(np.where(ok[:, None], bumped, N)), N).astype(np.float32)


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
    if kind not in UV_PROJECTIONS:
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

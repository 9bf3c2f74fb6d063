"""Shadow maps (Williams 1978): S_i in the reflectance formula, for every light.

Each light renders the scene's depth from its point of view with the same rasterizer:
directional lights an orthographic map fitted to the scene's bounding sphere, spot lights a
perspective map over their outer cone, point lights six 90° cube faces. A point is lit by a
light when its depth from the light is no farther than the map's (after offsetting the point
along its normal by a texel-sized amount, which removes shadow acne); 2 × 2 percentage-closer
filtering softens the map's texels into a fractional S_i.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from renderer.pipeline.camera import look_at, orthographic_matrix, perspective_matrix
from renderer.pipeline.clip import clip_triangles, guard_band
from renderer.pipeline.geometry import WorldGeometry, to_clip
from renderer.pipeline.rasterize import rasterize, setup_triangles
from renderer.scene.model import WorldLight

SHADOW_MAP_SIZE = 1024
NORMAL_OFFSET_TEXELS = 1.5


@dataclass
class DepthMap:
    """One shadow map.

    Attributes:
        view, projection: (4, 4) world → light camera → clip matrices.
        perspective: whether w carries the depth.
        depth: (H, W) (S × S for lights) float32 view depth from the light, +inf where nothing is.
        texel: world size of one texel at unit distance (perspective) or anywhere (ortho).
    """

    view: np.ndarray
    projection: np.ndarray
    perspective: bool
    depth: np.ndarray
    texel: float


def depth_map(
    geometry: WorldGeometry,
    view: np.ndarray,
    projection: np.ndarray,
    perspective: bool,
    size: int,
    texel: float,
    height: int | None = None,
) -> DepthMap:
    """The scene's depth seen by a camera (view, projection): ``size`` × ``height`` (default
    square) texels, drawn by the rasterizer (shadow maps, projectors' visibility)."""
    width, height = size, size if height is None else height
    clip = to_clip(geometry.positions, view, projection)
    tris = clip_triangles(clip, geometry.faces, guard_band(width, height))
    setup = setup_triangles(
        tris, width, height, perspective, ortho_z=(projection[2, 2], projection[2, 3])
    )
    depth = np.full(width * height, np.inf, np.float32)
    band = max(1, (1 << 20) // width)
    for y0 in range(0, height, band):
        vis = rasterize(setup, y0, min(height, y0 + band))
        depth[vis.pixel + y0 * width] = vis.depth
    return DepthMap(view, projection, perspective, depth.reshape(height, width), texel)


def build_shadow_maps(
    geometry: WorldGeometry, lights: list[WorldLight], size: int = SHADOW_MAP_SIZE
) -> list[list[DepthMap]]:
    """The depth maps of each light (one, or six for a point light)."""
    lo, hi = geometry.positions.min(axis=0), geometry.positions.max(axis=0)
    centre = (lo + hi) / 2.0
    radius = max(float(np.linalg.norm(hi - lo)) / 2.0, 1e-6)
    maps: list[list[DepthMap]] = []
    for wl in lights:
        d = wl.direction / max(np.linalg.norm(wl.direction), 1e-12)
        if wl.light.type == "directional":
            eye = centre - d * 2.0 * radius
            view = np.linalg.inv(look_at(eye, centre, _up_for(d), ["lights"]))
            proj = orthographic_matrix(radius, radius, radius * 0.5, radius * 3.5)
            maps.append([depth_map(geometry, view, proj, False, size, 2 * radius / size)])
            continue
        p = wl.position
        reach = float(np.linalg.norm(centre - p)) + radius
        znear = max(reach * 1e-4, 1e-4)
        if wl.light.type == "spot":
            fov = min(2.0 * wl.light.outer_cone + 0.1, np.radians(170.0))
            view = np.linalg.inv(look_at(p, p + d, _up_for(d), ["lights"]))
            proj = perspective_matrix(fov, 1.0, znear, reach)
            maps.append([depth_map(geometry, view, proj, True, size, 2 * np.tan(fov / 2) / size)])
            continue
        faces = []
        for axis in np.vstack([np.eye(3), -np.eye(3)]):
            view = np.linalg.inv(look_at(p, p + axis, _up_for(axis), ["lights"]))
            proj = perspective_matrix(np.pi / 2 + 0.02, 1.0, znear, reach)
            faces.append(
                depth_map(geometry, view, proj, True, size, 2 * np.tan(np.pi / 4 + 0.01) / size)
            )
        maps.append(faces)
    return maps


def _up_for(d: np.ndarray) -> np.ndarray:
    return np.array([0.0, 1.0, 0.0]) if abs(d[1]) < 0.99 else np.array([1.0, 0.0, 0.0])


def shadow_factor(maps: list[DepthMap], points: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """S in [0, 1] at N points for one light.

    Args:
        maps: the light's depth maps (a point is looked up in the one it projects into).
        points: (3, N) world positions; normals: (3, N) unit normals facing the viewer.
    """
    n = points.shape[1]
    lit = np.ones(n, np.float32)
    done = np.zeros(n, bool)
    for m in maps:
        size = m.depth.shape[0]
        p = points.astype(np.float64)
        cam = m.view[:3, :3] @ p + m.view[:3, 3:4]
        dist = np.maximum(-cam[2], 1e-12) if m.perspective else np.ones(n)
        offset = NORMAL_OFFSET_TEXELS * m.texel * dist
        p = p + normals * offset
        clip = m.projection[:, :3] @ (m.view[:3, :3] @ p + m.view[:3, 3:4]) + m.projection[:, 3:4]
        w = clip[3]
        valid = (w > 0) & ~done
        x = np.where(valid, clip[0] / np.where(valid, w, 1), 2.0)
        y = np.where(valid, clip[1] / np.where(valid, w, 1), 2.0)
        inside = valid & (np.abs(x) <= 1) & (np.abs(y) <= 1)
        if not inside.any():
            continue
        idx = np.flatnonzero(inside)
        depth = -(m.view[2, :3] @ p[:, idx] + m.view[2, 3])
        fx = (x[idx] + 1) * 0.5 * size - 0.5
        fy = (1 - y[idx]) * 0.5 * size - 0.5
        x0, y0 = np.floor(fx).astype(np.int64), np.floor(fy).astype(np.int64)
        tx, ty = fx - x0, fy - y0
        total = np.zeros(idx.size)
        for dy, wy in ((0, 1 - ty), (1, ty)):
            for dx, wx in ((0, 1 - tx), (1, tx)):
                xi = np.clip(x0 + dx, 0, size - 1)
                yi = np.clip(y0 + dy, 0, size - 1)
                total += wx * wy * (depth <= m.depth[yi, xi] * (1 + 1e-5))
        lit[idx] = total
        done[idx] = True
    return lit

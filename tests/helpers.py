"""Small scene builders for the tests (native-format documents and Scene objects)."""

from __future__ import annotations

import base64
import io

import numpy as np
from PIL import Image

from renderer.scene.model import Material, Mesh, Node, Primitive, Scene


def mesh_scene(
    positions: np.ndarray,
    indices: np.ndarray,
    *,
    normals: np.ndarray | None = None,
    material: Material | None = None,
    colors: np.ndarray | None = None,
) -> Scene:
    """A one-node scene of one primitive."""
    prim = Primitive(
        positions=np.asarray(positions, np.float32),
        indices=np.asarray(indices, np.int64).reshape(-1, 3),
        normals=None if normals is None else np.asarray(normals, np.float32),
        colors=colors,
        material=0 if material is not None else None,
    )
    return Scene(
        meshes=[Mesh(primitives=[prim])],
        materials=[material] if material else [],
        nodes=[Node(mesh=0)],
        roots=[0],
        scenes=[[0]],
    )


def unlit(rgb: tuple[float, float, float] = (1.0, 1.0, 1.0)) -> Material:
    return Material(base_color=np.array([*rgb, 1.0], np.float32), metallic=0.0, unlit=True)


def camera_at_origin(yfov_deg: float = 60.0, **extra) -> dict:
    return {"eye": [0, 0, 0], "target": [0, 0, -1], "up": [0, 1, 0], "yfov_deg": yfov_deg, **extra}


def pixel_rays(width: int, height: int, yfov_deg: float) -> np.ndarray:
    """(H, W, 3) camera-space ray directions through pixel centres, z = -1."""
    t = np.tan(np.radians(yfov_deg) / 2)
    aspect = width / height
    x = ((np.arange(width) + 0.5) / width * 2 - 1) * t * aspect
    y = (1 - (np.arange(height) + 0.5) / height * 2) * t
    xx, yy = np.meshgrid(x, y)
    return np.stack([xx, yy, -np.ones_like(xx)], axis=-1)


def unit_sphere_hits(
    width: int, height: int, yfov_deg: float, centre: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Analytic hits of the pixel-centre rays of a camera at the origin on a unit sphere.

    Returns:
        (unit ray directions (H·W, 3), first-hit distance along each ray (H·W,), discriminant
        (H·W,): > 0 where the ray hits, larger away from the silhouette).
    """
    rays = pixel_rays(width, height, yfov_deg).reshape(-1, 3)
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    b = rays @ centre
    disc = b**2 - (centre @ centre - 1.0)
    return rays, b - np.sqrt(np.maximum(disc, 0.0)), disc


def png_base64(pixels: np.ndarray) -> str:
    """Base64 PNG of a (H, W) grey, (H, W, 3) RGB or (H, W, 4) RGBA uint8 array."""
    buf = io.BytesIO()
    Image.fromarray(pixels).save(buf, format="PNG")
    return base64.b64encode(buf.getvalue()).decode()


def quad_mesh(z: float, material: int, half: float = 1.0) -> dict:
    """A native-format square of side 2·half at depth z facing +Z, uvs (0, 0) top left."""
    return {
        "type": "mesh",
        "positions": [[-half, -half, z], [half, -half, z], [half, half, z], [-half, half, z]],
        "indices": [[0, 1, 2], [0, 2, 3]],
        "uvs": [[0, 1], [1, 1], [1, 0], [0, 0]],
        "material": material,
    }


def jittered_grid(seed: int, n: int = 23) -> Scene:
    """A grid of n × n vertices over [−2.5, 2.5] × [−1.5, 1.5] at z = −1, inner vertices
    jittered, each cell split along a random diagonal (so edges of every slope occur): a
    watertight mesh of 2 (n − 1)² triangles."""
    rng = np.random.default_rng(seed)
    xs, ys = np.meshgrid(np.linspace(-2.5, 2.5, n), np.linspace(-1.5, 1.5, n))
    jitter = rng.uniform(-0.4, 0.4, (n, n, 2)) * ([5.0, 3.0] / np.float64(n - 1))
    inner = np.zeros((n, n, 1), bool)
    inner[1:-1, 1:-1] = True
    pts = np.stack([xs, ys], -1) + np.where(inner, jitter, 0)
    positions = np.concatenate([pts.reshape(-1, 2), np.full((n * n, 1), -1.0)], axis=1)
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = idx[:-1, :-1], idx[:-1, 1:], idx[1:, 1:], idx[1:, :-1]
    flip = rng.random(a.shape) < 0.5
    t1 = np.where(flip[..., None], np.stack([a, b, c], -1), np.stack([a, b, d], -1))
    t2 = np.where(flip[..., None], np.stack([a, c, d], -1), np.stack([b, c, d], -1))
    faces = np.concatenate([t1.reshape(-1, 3), t2.reshape(-1, 3)])
    return mesh_scene(positions, faces, material=unlit())

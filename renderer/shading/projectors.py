"""Projective texture mapping (issue 11, image-based rendering): photographs projected onto
the scene's geometry from camera poses, like a slide projector (Segal et al. 1992).

Each projector is a photo and a look-at camera of the photo's size (the main camera's model:
:func:`renderer.pipeline.camera.look_at_camera`). Its depth map, drawn by the rasterizer like a
shadow map (:func:`renderer.shading.shadows.depth_map`), says which surfaces it sees: a pixel
whose surface faces the projector, projects inside the photo and is not behind the depth map
takes the photo's colour (bilinear, clamped at the border) as its base colour and K_D, K_A;
surfaces a projector cannot see keep their own material. Where several see a point, the
last one wins.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from renderer.kernels import kernel_input
from renderer.pipeline.camera import ViewCamera, look_at_camera
from renderer.pipeline.geometry import WorldGeometry
from renderer.settings import ProjectorSettings
from renderer.shading import projector_kernels
from renderer.shading.materials import SurfaceTerms
from renderer.shading.shadows import DepthMap, depth_map
from renderer.textures.sampling import sample_texture
from renderer.textures.texture import Texture, decode_settings_image


@dataclass
class Projector:
    """One projector: its photo (linear RGBA), camera and depth map of the photo's size."""

    photo: Texture
    camera: ViewCamera
    depth: DepthMap


def build_projectors(
    geometry: WorldGeometry, settings: list[ProjectorSettings], max_pixels: int
) -> list[Projector]:
    """The projectors of ``settings.projectors``, their photos decoded and depth maps drawn.

    Raises:
        SettingsError / SceneError / LimitError naming ``settings.projectors.i.image`` or
        ``...camera``: bad base64, not an image, too many pixels, a degenerate camera.
    """
    out = []
    for i, p in enumerate(settings):
        name = f"settings.projectors.{i}"
        photo = decode_settings_image(p.image, f"{name}.image", srgb=True, max_pixels=max_pixels)
        w, h = photo.width, photo.height
        camera = look_at_camera(p.camera, w, h, ["settings", "projectors", i, "camera"])
        perspective = camera.kind == "perspective"
        texel = 2.0 / (float(camera.projection[1, 1]) * h)
        depth = depth_map(geometry, camera.view, camera.projection, perspective, w, texel, h)
        out.append(Projector(photo, camera, depth))
    return out


def project(
    projectors: list[Projector], points: np.ndarray, normals: np.ndarray, terms: SurfaceTerms
) -> SurfaceTerms:
    """``terms`` with the base colour, K_D and K_A replaced by the photo where a projector sees
    the point.

    Args:
        points: (3, K) float32 world positions; normals: (3, K) float32 unit normals.
        terms: the material terms at the K points.
    """
    k = points.shape[1]
    base = ka = kd = None
    for p in projectors:
        uv = np.empty((k, 2), np.float32)
        seen = np.empty(k, bool)
        projector_kernels.projector_lookup_kernel(
            kernel_input(points, np.float32),
            kernel_input(normals, np.float32),
            kernel_input(p.camera.view, np.float64),
            kernel_input(p.camera.projection, np.float64),
            p.camera.kind == "perspective",
            kernel_input(p.depth.depth, np.float32),
            float(p.depth.texel),
            uv,
            seen,
        )
        hit = np.flatnonzero(seen)
        if hit.size == 0:
            continue
        if base is None:
            base, ka, kd = (np.array(a, np.float32) for a in (terms.base, terms.ka, terms.kd))
        rgb = sample_texture(
            p.photo, uv[hit], filter="bilinear", wrap_s="clamp_to_edge", wrap_t="clamp_to_edge"
        )[:, :3].T
        base[:3, hit] = rgb
        ka[:, hit] = rgb
        kd[:, hit] = rgb
    if base is None:
        return terms
    return replace(terms, base=base, ka=ka, kd=kd)

"""Transmission, K_T I_T, the Phong model's transmission term (issue 11), in screen space.

Materials with ``kt`` > 0 are left out of the opaque and blended passes. Once the frame behind
them is complete (opaque surfaces, blended layers over them, the environment or background),
their front-most fragments in front of the opaque depth are rasterized and shaded, and each
pixel becomes I = α I_local + K_T I_T: I_T is the opaque image where the refracted ray
(:func:`renderer.pipeline.transmission_kernels.refract_behind_kernel`, Snell's law with the
material's ``ior``) reaches the depth of the opaque surface behind the pixel; the environment
along the refracted ray where nothing is behind (or the ray leaves the frame); the background
colour without an environment. At normal incidence the ray is not bent: the pixel shows the
surface behind it, unshifted, times K_T. Alpha is α + (1 − α) × the alpha behind. Only the
front-most transmissive layer refracts (one interface, a thin slab); blended surfaces in front
of a transmissive one are composited before it, so they appear behind it.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from renderer.kernels import kernel_input
from renderer.pipeline import transmission_kernels
from renderer.pipeline.bands import band_ranges
from renderer.pipeline.camera import ViewCamera
from renderer.pipeline.composite import Frame
from renderer.pipeline.geometry import WorldGeometry
from renderer.pipeline.interpolate import PixelInterpolator, take_visibility
from renderer.pipeline.rasterize import RasterSetup, rasterize
from renderer.shading.environment import EnvironmentMap, environment_background
from renderer.shading.shader import Shader


def transmissive_materials(geometry: WorldGeometry) -> tuple[np.ndarray, np.ndarray]:
    """(K_T (3, M) float32, ior (M,) float32) of the geometry's M material slots (glTF
    transmission: K_T of the untextured factors, refined per pixel by the maps)."""
    kt = np.array([m.transmission for m in geometry.materials], np.float32).reshape(-1, 3)
    ior = np.array([m.refraction_ior for m in geometry.materials], np.float32)
    return np.ascontiguousarray(kt.T), ior


def transmissive_raster(
    setup: RasterSetup, geometry: WorldGeometry, slots: np.ndarray | None = None
) -> np.ndarray | None:
    """(R,) bool: the raster triangles of transmissive materials; None when there are none.
    ``slots``: (M,) bool the transmissive material slots when known (the frame's
    MaterialTable.transmissive, kept across frames), else read from the materials."""
    slot = slots if slots is not None else [m.transmissive for m in geometry.materials]
    if not any(slot):
        return None
    return np.asarray(slot, bool)[geometry.face_material[setup.source]]


def draw_transmission(
    setup: RasterSetup,
    shader: Shader,
    frame: Frame,
    include: np.ndarray,
    camera: ViewCamera,
    environment: tuple[EnvironmentMap, float] | None,
    background: np.ndarray,
    perspective_correct: bool,
    cancel: Callable[[], bool] | None,
    kernels: str,
) -> None:
    """Draws the transmissive triangles ``include`` (R,) over the finished ``frame`` (in
    place: colour, and depth, normals and ids of the transmissive surface)."""
    width, height = setup.width, setup.height
    behind_depth = frame.depth.copy()
    # (H·W, 4) the image behind: the frame's own colour, read-only; what this pass draws is
    # written after every band is done, so that no refracted ray reads another's result
    behind = kernel_input(frame.color.T, np.float32)
    drawn: list[tuple[np.ndarray, ...]] = []
    kt_slots, ior_slots = transmissive_materials(shader.geometry)
    positions = shader.frame.positions
    view_proj = camera.projection @ camera.view
    for y0, y1 in band_ranges(width, height):
        vis = rasterize(
            setup,
            y0,
            y1,
            perspective_correct=perspective_correct,
            derivatives=shader.needs_derivatives,
            cancel=cancel,
            include=include,
            kernels=kernels,
        )
        pixel = vis.pixel + y0 * width
        front = vis.depth < behind_depth[pixel]
        if not front.any():
            continue
        shaded = shader.shade(vis)
        keep = front & shaded.keep
        if not keep.any():
            continue
        sel = np.flatnonzero(keep)
        pixel = pixel[sel]
        slot = shader.geometry.face_material[vis.triangle[sel]]
        points = PixelInterpolator(shader.geometry.faces, vis)(positions)[:, sel]
        normals = np.ascontiguousarray(shaded.normals[:, sel])
        k = sel.size
        radiance = np.empty((4, k), np.float32)
        found = np.empty(k, bool)
        directions = np.empty((3, k), np.float32)
        transmission_kernels.refract_behind_kernel(
            kernel_input(points, np.float32),
            kernel_input(normals, np.float32),
            kernel_input(vis.depth[sel], np.float32),
            kernel_input(behind_depth[pixel], np.float32),
            kernel_input(ior_slots[slot], np.float32),
            kernel_input(camera.eye, np.float64),
            kernel_input(camera.forward, np.float64),
            camera.kind == "perspective",
            kernel_input(view_proj, np.float64),
            behind,
            width,
            height,
            radiance,
            found,
            directions,
        )
        lost = np.flatnonzero(~found)
        if lost.size:
            if environment is not None:
                env, intensity = environment
                radiance[:3, lost] = environment_background(env, directions[:, lost].T, intensity).T
                radiance[3, lost] = 1.0
            else:
                radiance[:, lost] = background[:, None]
        kt = kt_slots[:, slot]
        if shader.frame.maps:  # glTF transmission: K_T per pixel (textures, vertex colours)
            sub = take_visibility(vis, sel)
            colors = shader.frame.colors
            vertex_color = (
                PixelInterpolator(shader.geometry.faces, sub)(colors)
                if shader.frame.has_colors
                else None
            )
            n_dot_v = (normals * shader.frame.view_dirs(points)).sum(axis=0)
            kt = shader.frame.maps.transmittance(sub, slot, vertex_color, normals, n_dot_v, kt)
        local = shaded.rgba[:, sel]
        rgba = np.empty((4, k), np.float32)
        rgba[:3] = local[:3] + kt * radiance[:3]
        rgba[3] = local[3] + (1.0 - local[3]) * radiance[3]
        drawn.append((pixel, rgba, vis.depth[sel], normals, vis.triangle[sel]))
    for pixel, rgba, depth, normals, triangle in drawn:
        frame.color[:, pixel] = rgba
        frame.depth[pixel] = depth
        frame.normals[:, pixel] = normals
        frame.ids[pixel] = triangle

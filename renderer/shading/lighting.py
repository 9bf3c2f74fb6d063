"""The Phong reflectance model (and Blinn–Phong), in linear light, for any number of lights.

I = I_E + K_A I_AL + Σ_i (K_D max(N·L_i, 0) + K_S max(V·R_i, 0)^n) S_i I_i, with the specular
term 0 where N·L_i ≤ 0 and R_i = 2 (N·L_i) N − L_i. Blinn–Phong replaces V·R by N·H,
H = normalize(L + V). Light radiance I_i = colour × intensity, ÷ d² for point and spot lights
(KHR_lights_punctual), with its smooth range window and spot cone falloff.

Arrays are structure-of-arrays, (3, N): each component contiguous, which numpy evaluates
about three times faster than (N, 3) rows.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from renderer.kernels import kernel_input, resolve_kernels
from renderer.scene.model import Light, WorldLight
from renderer.settings import Reflectance
from renderer.shading import lighting_kernels


@dataclass
class LightSums:
    """Per-point light sums, to be weighted by the material.

    Attributes:
        diffuse: (3, N) Σ max(N·L, 0) S I.
        specular: (3, N) Σ max(V·R, 0)^n S I (0 where N·L ≤ 0).
    """

    diffuse: np.ndarray
    specular: np.ndarray


def headlight(forward: np.ndarray, intensity: float = 1.0) -> WorldLight:
    """The headlight (README "Settings"): a white directional light of ``intensity`` (1; π lux
    where PBR materials are drawn, renderer.shading.pbr) along the view direction."""
    light = Light(type="directional", name="headlight", intensity=intensity)
    return WorldLight(light, np.zeros(3), forward.copy())


def light_sums(
    points: np.ndarray,
    normals: np.ndarray,
    view_dirs: np.ndarray,
    lights: list[WorldLight],
    shininess: np.ndarray | float,
    reflectance: Reflectance = "phong",
    shadow: list[np.ndarray | None] | None = None,
) -> LightSums:
    """Evaluates every light at N points.

    Args:
        points: (3, N) float32 world positions.
        normals: (3, N) float32 unit normals.
        view_dirs: (3, N) float32 unit vectors from the point towards the eye.
        lights: lights in world space.
        shininess: (N,) or scalar Phong exponent n.
        reflectance: ``phong`` (V·R) or ``blinn_phong`` (N·H).
        shadow: per light, (N,) visibility S_i in [0, 1] or None (fully lit).

    Returns:
        The diffuse and specular sums, (3, N) float32 each.
    """
    if resolve_kernels() == "numba":
        return _light_sums_numba(points, normals, view_dirs, lights, shininess, reflectance, shadow)
    n_points = points.shape[1]
    diffuse = np.zeros((3, n_points), np.float32)
    specular = np.zeros((3, n_points), np.float32)
    exponent = np.asarray(shininess, np.float32)
    nx, ny, nz = normals
    vx, vy, vz = view_dirs
    for i, wl in enumerate(lights):
        light = wl.light
        radiance = np.asarray(light.color, np.float32) * np.float32(light.intensity)
        weight: np.ndarray | None = None
        if light.type == "directional":
            lx, ly, lz = (-wl.direction).astype(np.float32)
        else:
            p = wl.position.astype(np.float32)
            lx, ly, lz = p[0] - points[0], p[1] - points[1], p[2] - points[2]
            dist2 = np.maximum(lx * lx + ly * ly + lz * lz, np.float32(1e-12))
            inv_dist = 1.0 / np.sqrt(dist2)
            lx, ly, lz = lx * inv_dist, ly * inv_dist, lz * inv_dist
            weight = inv_dist * inv_dist
            if light.range is not None and light.range > 0:
                ratio = dist2 * inv_dist / np.float32(light.range)
                weight = weight * np.clip(1.0 - ratio**4, 0.0, 1.0) ** 2
            if light.type == "spot":
                cos_outer, cos_inner = np.cos(light.outer_cone), np.cos(light.inner_cone)
                scale = np.float32(1.0 / max(1e-3, cos_inner - cos_outer))
                d = wl.direction.astype(np.float32)
                cd = -(lx * d[0] + ly * d[1] + lz * d[2])
                weight = weight * np.clip((cd - np.float32(cos_outer)) * scale, 0.0, 1.0) ** 2
        n_dot_l = nx * lx + ny * ly + nz * lz
        if reflectance == "blinn_phong":
            hx, hy, hz = vx + lx, vy + ly, vz + lz
            inv_h = 1.0 / np.sqrt(np.maximum(hx * hx + hy * hy + hz * hz, np.float32(1e-20)))
            spec_dot = (nx * hx + ny * hy + nz * hz) * inv_h
        else:
            two = 2.0 * n_dot_l
            spec_dot = vx * (two * nx - lx) + vy * (two * ny - ly) + vz * (two * nz - lz)
        lit = np.maximum(n_dot_l, np.float32(0))
        spec = np.maximum(spec_dot, np.float32(0)) ** exponent
        spec[n_dot_l <= 0] = 0.0
        if shadow is not None and shadow[i] is not None:
            weight = shadow[i] if weight is None else weight * shadow[i]
        if weight is not None:
            lit, spec = lit * weight, spec * weight
        for c in range(3):
            diffuse[c] += lit * radiance[c]
            specular[c] += spec * radiance[c]
    return LightSums(diffuse, specular)


def pack_lights(lights: list[WorldLight]) -> np.ndarray:
    """(L, LIGHT_FIELDS) float64 rows for renderer.shading.lighting_kernels."""
    kinds = {"directional": lighting_kernels.DIRECTIONAL, "point": lighting_kernels.POINT}
    out = np.zeros((len(lights), lighting_kernels.LIGHT_FIELDS))
    for i, wl in enumerate(lights):
        light = wl.light
        out[i, 0] = kinds.get(light.type, lighting_kernels.SPOT)
        out[i, 1:4] = np.asarray(light.color, np.float32) * np.float32(light.intensity)
        out[i, 4:7] = wl.position
        out[i, 7:10] = wl.direction
        out[i, 10] = light.range if light.range is not None and light.range > 0 else 0.0
        if light.type == "spot":
            cos_outer, cos_inner = np.cos(light.outer_cone), np.cos(light.inner_cone)
            out[i, 11] = cos_outer
            out[i, 12] = np.float32(1.0 / max(1e-3, cos_inner - cos_outer))
    return out


def pbr_light_sums(
    points: np.ndarray,
    normals: np.ndarray,
    view_dirs: np.ndarray,
    lights: list[WorldLight],
    f0: np.ndarray,
    f90: np.ndarray,
    roughness: np.ndarray,
    shadow: list[np.ndarray | None] | None = None,
) -> LightSums:
    """The PBR light sums at N points (renderer.shading.pbr_kernels; the compiled kernel is
    the one implementation): diffuse Σ (1 − F) N·L / π S_i E_i and specular
    Σ F D Vis N·L S_i E_i, (3, N) each, for combine() with K_D = c_diff and K_S = 1.

    Args:
        points, normals, view_dirs: (3, N) float32 as :func:`light_sums`.
        f0: (3, N) F0; f90: (N,) F90; roughness: (N,) perceptual roughness.
        shadow: per light, (N,) visibility or None.
    """
    n = points.shape[1]
    diffuse = np.empty((3, n), np.float32)
    specular = np.empty((3, n), np.float32)
    r = np.clip(np.asarray(roughness, np.float32), 0.05, 1.0)
    lighting_kernels.pbr_light_sums_kernel(
        kernel_input(points, np.float32),
        kernel_input(normals, np.float32),
        kernel_input(view_dirs, np.float32, shared=True),
        pack_lights(lights),
        kernel_input(np.broadcast_to(f0, (3, n)), np.float32),
        kernel_input(np.broadcast_to(f90, (n,)), np.float32),
        kernel_input((r * r) ** 2, np.float32),
        _packed_shadows(shadow, len(lights), n),
        diffuse,
        specular,
    )
    return LightSums(diffuse, specular)


def _packed_shadows(shadow: list[np.ndarray | None] | None, lights: int, n: int) -> np.ndarray:
    """(L, N) float32 visibility per light, or (0, 0) without shadows."""
    if shadow is None or all(s is None for s in shadow):
        return np.zeros((0, 0), np.float32)
    out = np.ones((lights, n), np.float32)
    for i, s in enumerate(shadow):
        if s is not None:
            out[i] = s
    return out


def _light_sums_numba(
    points: np.ndarray,
    normals: np.ndarray,
    view_dirs: np.ndarray,
    lights: list[WorldLight],
    shininess: np.ndarray | float,
    reflectance: str,
    shadow: list[np.ndarray | None] | None,
) -> LightSums:
    n = points.shape[1]
    diffuse = np.empty((3, n), np.float32)
    specular = np.empty((3, n), np.float32)
    shadows = _packed_shadows(shadow, len(lights), n)
    lighting_kernels.light_sums_kernel(
        kernel_input(points, np.float32),
        kernel_input(normals, np.float32),
        kernel_input(view_dirs, np.float32, shared=True),  # orthographic: one direction
        pack_lights(lights),
        kernel_input(np.asarray(shininess).reshape(-1), np.float32, shared=True),
        reflectance == "blinn_phong",
        shadows,
        diffuse,
        specular,
    )
    return LightSums(diffuse, specular)

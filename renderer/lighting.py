"""The Phong reflectance model (and Blinn–Phong), in linear light, for any number of lights.

I = I_E + K_A I_AL + Σ_i (K_D max(N·L_i, 0) + K_S max(V·R_i, 0)^n) S_i I_i, with the specular
term 0 where N·L_i ≤ 0 and R_i = 2 (N·L_i) N − L_i. Blinn–Phong replaces V·R by N·H,
H = normalize(L + V). Light radiance I_i = colour × intensity, ÷ d² for point and spot lights
(KHR_lights_punctual), with its smooth range window and spot cone falloff.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from renderer.scene import Light, WorldLight


@dataclass
class LightSums:
    """Per-point light sums, to be weighted by the material.

    Attributes:
        diffuse: (N, 3) Σ max(N·L, 0) S I.
        specular: (N, 3) Σ max(V·R, 0)^n S I (0 where N·L ≤ 0).
    """

    diffuse: np.ndarray
    specular: np.ndarray


def headlight(forward: np.ndarray) -> WorldLight:
    """API.md's headlight: a white directional light of intensity 1 along the view direction."""
    return WorldLight(Light(type="directional", name="headlight"), np.zeros(3), forward.copy())


def light_sums(
    points: np.ndarray,
    normals: np.ndarray,
    view_dirs: np.ndarray,
    lights: list[WorldLight],
    shininess: np.ndarray | float,
    reflectance: Literal["phong", "blinn_phong"] = "phong",
    shadow: list[np.ndarray | None] | None = None,
) -> LightSums:
    """Evaluates every light at N points.

    Args:
        points: (N, 3) world positions.
        normals: (N, 3) unit normals.
        view_dirs: (N, 3) unit vectors from the point towards the eye.
        lights: lights in world space.
        shininess: (N,) or scalar Phong exponent n.
        reflectance: ``phong`` (V·R) or ``blinn_phong`` (N·H).
        shadow: per light, (N,) visibility S_i in [0, 1] or None (fully lit).

    Returns:
        The diffuse and specular sums, float32.
    """
    n_points = points.shape[0]
    diffuse = np.zeros((n_points, 3), np.float32)
    specular = np.zeros((n_points, 3), np.float32)
    exponent = np.asarray(shininess, np.float32)
    for i, wl in enumerate(lights):
        light = wl.light
        radiance = np.asarray(light.color, np.float32) * np.float32(light.intensity)
        if light.type == "directional":
            to_light = np.broadcast_to(-wl.direction.astype(np.float32), points.shape)
            attenuation = None
        else:
            offset = (wl.position[None, :] - points).astype(np.float32)
            dist2 = np.maximum(np.einsum("nc,nc->n", offset, offset), np.float32(1e-12))
            dist = np.sqrt(dist2)
            to_light = offset / dist[:, None]
            attenuation = 1.0 / dist2
            if light.range is not None and light.range > 0:
                window = np.clip(1.0 - (dist / np.float32(light.range)) ** 4, 0.0, 1.0) ** 2
                attenuation = attenuation * window
            if light.type == "spot":
                cos_outer, cos_inner = np.cos(light.outer_cone), np.cos(light.inner_cone)
                scale = 1.0 / max(1e-3, cos_inner - cos_outer)
                cd = -(to_light @ wl.direction.astype(np.float32))
                attenuation = attenuation * np.clip((cd - cos_outer) * scale, 0.0, 1.0) ** 2
        n_dot_l = np.einsum("nc,nc->n", normals, to_light)
        lit = np.maximum(n_dot_l, 0.0)
        if reflectance == "blinn_phong":
            half = view_dirs + to_light
            half /= np.maximum(np.linalg.norm(half, axis=1, keepdims=True), 1e-20)
            spec_dot = np.einsum("nc,nc->n", normals, half)
        else:
            reflected = 2.0 * n_dot_l[:, None] * normals - to_light
            spec_dot = np.einsum("nc,nc->n", view_dirs, reflected)
        spec = np.where(n_dot_l > 0, np.maximum(spec_dot, 0.0) ** exponent, 0.0)
        weight = np.ones(n_points, np.float32) if attenuation is None else attenuation
        if shadow is not None and shadow[i] is not None:
            weight = weight * shadow[i]
        diffuse += (lit * weight)[:, None] * radiance
        specular += (spec * weight)[:, None].astype(np.float32) * radiance
    return LightSums(diffuse, specular)

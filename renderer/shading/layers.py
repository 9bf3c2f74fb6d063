"""KHR_materials_clearcoat and KHR_materials_sheen: layers over the PBR base of the materials
that have them (the formulas: :mod:`renderer.shading.layer_kernels`).

:class:`MaterialLayers` is the frame's collaborator: per material slot drawn with the PBR BRDF
(:func:`renderer.shading.pbr.uses_pbr`) its layer constants, per chunk of pixels their
textures (clearcoat R, clearcoat roughness G, the clear coat's own normal map, sheen colour
RGB, sheen roughness A) and the layering kernel over the base colour the shading mode gave.
Frames with layered materials take the stage-by-stage shading path (renderer.shading.fused
declines them).
"""

from __future__ import annotations

import functools

import numpy as np

from renderer.kernels import kernel_input
from renderer.pipeline.interpolate import PixelInterpolator, take_visibility
from renderer.pipeline.rasterize import Visibility
from renderer.scene.model import LAYER_SLOTS, Material
from renderer.shading import layer_kernels
from renderer.shading.lighting import _packed_shadows, pack_lights
from renderer.shading.pbr_kernels import MIN_ROUGHNESS
from renderer.shading.surface import perturb_normal_tangent_space
from renderer.shading.texturing import MaterialMaps, _sample

SHEEN_TABLE_SIZE = 32
"""Samples of the sheen albedo table along N·V and along the sheen roughness."""


def layered(material: Material) -> bool:
    """The material has a clear coat or a sheen."""
    return material.clearcoat is not None or material.sheen is not None


@functools.cache
def sheen_albedo_table(size: int = SHEEN_TABLE_SIZE, steps: int = 128) -> np.ndarray:
    """(size, size) float32 E_s(μ, r): the directional albedo ∫ D_s V_s (N·L) dω_L of the sheen
    lobe (colour 1) seen at N·V = μ (columns, μ = 0 … 1) for sheen roughness r (rows, 0 … 1,
    clamped as the kernel clamps it), by the midpoint rule over the hemisphere of L (θ in
    ``steps``, φ in ``steps`` / 2 over one half, doubled by symmetry)."""
    mu = np.linspace(0.0, 1.0, size)
    r = np.maximum(np.linspace(0.0, 1.0, size), float(MIN_ROUGHNESS))
    alpha = r * r
    theta = (np.arange(steps) + 0.5) * (np.pi / 2 / steps)
    phi = (np.arange(steps // 2) + 0.5) * (np.pi / (steps // 2))
    t, p = np.meshgrid(theta, phi, indexing="ij")
    lx, ly, lz = np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)
    d_omega = np.sin(t) * (np.pi / 2 / steps) * (np.pi / (steps // 2)) * 2.0
    table = np.empty((size, size), np.float64)
    for j, m in enumerate(mu):
        vx, vz = np.sqrt(max(1.0 - m * m, 0.0)), max(m, float(layer_kernels.MIN_N_DOT_V))
        hx, hy, hz = vx + lx, ly, vz + lz
        n_dot_h = hz / np.sqrt(hx * hx + hy * hy + hz * hz)
        sin2h = np.maximum(1.0 - n_dot_h * n_dot_h, 0.0)
        visibility = 1.0 / (4.0 * (lz + vz - lz * vz))
        for i, a in enumerate(alpha):
            d = (2.0 + 1.0 / a) * sin2h ** (0.5 / a) / (2.0 * np.pi)
            table[i, j] = np.sum(d * visibility * lz * d_omega)
    return table.astype(np.float32)


class MaterialLayers:
    """The layers of a frame's PBR materials (falsy when none has any)."""

    def __init__(self, materials: list[Material], pbr: np.ndarray, maps: MaterialMaps):
        n = len(materials)
        self.slots = np.array([bool(pbr[i]) and layered(m) for i, m in enumerate(materials)])
        self.coat = np.zeros(n, np.float32)
        self.coat_roughness = np.zeros(n, np.float32)
        self.sheen_color = np.zeros((3, n), np.float32)
        self.sheen_roughness = np.zeros(n, np.float32)
        self.textured: list[tuple[Material, int]] = []
        for i, m in enumerate(materials):
            if not self.slots[i]:
                continue
            if m.clearcoat is not None:
                self.coat[i] = m.clearcoat.factor
                self.coat_roughness[i] = m.clearcoat.roughness
            if m.sheen is not None:
                self.sheen_color[:, i] = m.sheen.color
                self.sheen_roughness[i] = m.sheen.roughness
            if any(s in m.textures for s in _LAYER_TEXTURES):
                self.textured.append((m, i))
        self.maps = maps

    def __bool__(self) -> bool:
        return bool(self.slots.any())

    def apply(
        self,
        vis: Visibility,
        slot: np.ndarray,
        rgb: np.ndarray,
        emissive: np.ndarray,
        points: np.ndarray,
        normals: np.ndarray,
        geometric: np.ndarray,
        view_dirs: np.ndarray,
        lights: list,
        shadows: list[np.ndarray] | None,
    ) -> np.ndarray:
        """(3, K) the colour of K pixels of material slots ``slot`` with the layers over
        ``rgb`` (3, K), the base's colour including its emission ``emissive`` (3, K), at
        ``points`` with shading ``normals`` and interpolated ``geometric`` normals (3, K; the
        clear coat's unless its own normal map perturbs them), facing the viewer."""
        idx = np.flatnonzero(self.slots[slot])
        if idx.size == 0:
            return rgb
        it = slot[idx]
        coat = self.coat[it]
        coat_roughness = self.coat_roughness[it]
        sheen_color = self.sheen_color[:, it]
        sheen_roughness = self.sheen_roughness[it]
        coat_normals = geometric[:, idx]
        for material, s in self.textured:
            sel = np.flatnonzero(it == s)
            if sel.size == 0:
                continue
            sub = take_visibility(vis, idx[sel])
            lerp = PixelInterpolator(self.maps.geometry.faces, sub)
            surface = self.maps._pixel_surface(material, sub, lerp, geometric[:, idx[sel]])
            settings, limit = self.maps.settings, self.maps.max_texture_pixels
            tex = material.textures
            if "clearcoat" in tex:
                coat[sel] = coat[sel] * _sample(tex["clearcoat"], surface, settings, limit)[0]
            if "clearcoat_roughness" in tex:
                texel = _sample(tex["clearcoat_roughness"], surface, settings, limit)
                coat_roughness[sel] = coat_roughness[sel] * texel[1]
            if "clearcoat_normal" in tex and surface.tangent is not None:
                ref = tex["clearcoat_normal"]
                texel = _sample(ref, surface, settings, limit)[:3]
                own = np.where(surface.front, surface.normal, -surface.normal)
                mapped = perturb_normal_tangent_space(own.T, surface.tangent.T, texel.T, ref.scale)
                coat_normals[:, sel] = np.where(surface.front, mapped.T, -mapped.T)
            if "sheen_color" in tex:
                texel = _sample(tex["sheen_color"], surface, settings, limit)
                sheen_color[:, sel] = sheen_color[:, sel] * texel[:3]
            if "sheen_roughness" in tex:
                texel = _sample(tex["sheen_roughness"], surface, settings, limit)
                sheen_roughness[sel] = sheen_roughness[sel] * texel[3]
        out = np.array(rgb, np.float32)
        layered_rgb = np.empty((3, idx.size), np.float32)
        views = view_dirs if view_dirs.shape[1] == 1 else view_dirs[:, idx]
        shadow = None if shadows is None else [s[idx] if s is not None else None for s in shadows]
        layer_kernels.layer_kernel(
            kernel_input(rgb[:, idx], np.float32),
            kernel_input(np.broadcast_to(emissive, rgb.shape)[:, idx], np.float32),
            kernel_input(points[:, idx], np.float32),
            kernel_input(normals[:, idx], np.float32),
            kernel_input(coat_normals, np.float32),
            kernel_input(views, np.float32),
            pack_lights(lights),
            _packed_shadows(shadow, len(lights), idx.size),
            kernel_input(coat, np.float32),
            kernel_input(coat_roughness, np.float32),
            kernel_input(sheen_color, np.float32),
            kernel_input(sheen_roughness, np.float32),
            kernel_input(sheen_albedo_table(), np.float32),
            layered_rgb,
        )
        out[:, idx] = layered_rgb
        return out


_LAYER_TEXTURES = tuple(s for s in LAYER_SLOTS if s.startswith(("clearcoat", "sheen")))
"""The texture slots this module samples (LAYER_SLOTS' clearcoat and sheen ones)."""

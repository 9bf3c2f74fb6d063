"""Texture mapping in the shading stage: every classic application of a texture.

Per material with maps, over its visible pixels (structure of arrays (C, N) in, the texture
library's (N, C) rows at its calls):

- modulation: base colour × texture × factor × vertex colour;
- illumination maps: ``metallic_roughness`` (B, G), ``kd``, ``ks``, ``shininess`` (R × n),
  ``emissive``, ``occlusion`` (R scales the ambient term by 1 + strength (occ − 1)),
  ``alpha`` (R) and the base texture's alpha;
- solid textures: the base colour from a procedural 3D texture of the object-space position;
- normal maps (tangent space, with scale) and bump maps (Blinn: a height map's screen-space
  gradient tilts the normal).

Environment reflections (K_S · I_S along R = 2 (N·V) N − V, blurrier for rougher surfaces)
come last, in :func:`add_environment`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from renderer.scene.model import Material, TextureRef
from renderer.settings import RenderSettings
from renderer.shading import phong
from renderer.shading.environment import EnvironmentMap, sample_environment
from renderer.shading.surface import bump_map_normal, height_gradient, perturb_normal_tangent_space
from renderer.textures import decode_texture, sample_ref, texcoord_of
from renderer.textures.procedural import solid_texture
from renderer.textures.sampling import apply_texture_transform


def needs_maps(material: Material) -> bool:
    """Whether the material has per-pixel work beyond its constant terms."""
    return bool(material.textures) or material.solid_texture is not None


def preload(material: Material, max_pixels: int) -> None:
    """Decodes (and caches) every texture of ``material`` now, so that a bad image fails the
    request before any pixel is drawn."""
    for ref in material.textures.values():
        decode_texture(ref.image, srgb=ref.srgb, max_pixels=max_pixels)


@dataclass
class PixelSurface:
    """What the maps need at N pixels of one material; SoA arrays (C, N).

    Attributes:
        uv: the two uv sets, each (2, N); duv_dx, duv_dy: their derivatives per pixel.
        object_position: (3, N) object-space position (solid textures).
        normal: (3, N) unit normal facing the viewer; front: (N,) facing flag.
        tangent: (4, N) interpolated tangent with handedness.
        dp_dx, dp_dy: (3, N) screen-space derivatives of the world position (bump maps).
    """

    uv: list[np.ndarray]
    duv_dx: list[np.ndarray] | None
    duv_dy: list[np.ndarray] | None
    object_position: np.ndarray
    normal: np.ndarray
    front: np.ndarray
    tangent: np.ndarray | None
    dp_dx: np.ndarray | None
    dp_dy: np.ndarray | None


def _sample(
    ref: TextureRef, s: PixelSurface, settings: RenderSettings, max_pixels: int
) -> np.ndarray:
    """(4, N) linear RGBA of one texture slot."""
    rows = [u.T for u in s.uv]
    dx = [d.T for d in s.duv_dx] if s.duv_dx is not None else None
    dy = [d.T for d in s.duv_dy] if s.duv_dy is not None else None
    return sample_ref(
        ref, rows, dx, dy, texture_filter=settings.texture_filter, max_pixels=max_pixels
    ).T


def apply_maps(
    material: Material,
    s: PixelSurface,
    base: np.ndarray,
    metallic: np.ndarray,
    roughness: np.ndarray,
    settings: RenderSettings,
    max_pixels: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, np.ndarray], np.ndarray]:
    """Evaluates a material's maps at N pixels.

    Args:
        material: the material.
        s: the pixels' surface attributes.
        base: (4, N) base colour so far (factor × vertex colour).
        metallic, roughness: (N,) factors.

    Returns:
        (base (4, N), metallic (N,), roughness (N,), term multipliers by name — ``kd``, ``ks``,
        ``ke`` (3, N), ``shininess``, ``ambient`` (N,) — and the perturbed normal (3, N)).
    """
    tex = material.textures
    scale: dict[str, np.ndarray] = {}
    if material.solid_texture is not None:
        st = material.solid_texture
        base = base.copy()
        base[:3] = solid_texture(st.type, s.object_position.T, st.scale, st.colors).T * base[:3]
    if "base_color" in tex:
        base = base * _sample(tex["base_color"], s, settings, max_pixels)
    if "alpha" in tex:
        base = base.copy()
        base[3] = base[3] * _sample(tex["alpha"], s, settings, max_pixels)[0]
    if "metallic_roughness" in tex:
        mr = _sample(tex["metallic_roughness"], s, settings, max_pixels)
        metallic, roughness = metallic * mr[2], roughness * mr[1]
    if "emissive" in tex:
        scale["ke"] = _sample(tex["emissive"], s, settings, max_pixels)[:3]
    if "kd" in tex:
        scale["kd"] = _sample(tex["kd"], s, settings, max_pixels)[:3]
    if "ks" in tex:
        scale["ks"] = _sample(tex["ks"], s, settings, max_pixels)[:3]
    if "shininess" in tex:
        scale["shininess"] = _sample(tex["shininess"], s, settings, max_pixels)[0]
    if "occlusion" in tex:
        occ = _sample(tex["occlusion"], s, settings, max_pixels)[0]
        scale["ambient"] = 1.0 + tex["occlusion"].scale * (occ - 1.0)

    normal = s.normal
    if "normal" in tex and s.tangent is not None:
        ref = tex["normal"]
        texel = _sample(ref, s, settings, max_pixels)[:3]
        geometric = np.where(s.front, normal, -normal)  # the surface's own side
        mapped = perturb_normal_tangent_space(geometric.T, s.tangent.T, texel.T, ref.scale).T
        normal = np.where(s.front, mapped, -mapped)
    if "bump" in tex and s.dp_dx is not None and s.duv_dx is not None:
        ref = tex["bump"]
        height = decode_texture(ref.image, srgb=False, max_pixels=max_pixels)
        k = min(texcoord_of(ref), len(s.uv) - 1)
        uv, dx, dy = apply_texture_transform(s.uv[k].T, ref.transform, s.duv_dx[k].T, s.duv_dy[k].T)
        hx, hy = height_gradient(
            height, uv, dx, dy, wrap_s=ref.sampler.wrap_s, wrap_t=ref.sampler.wrap_t
        )
        normal = bump_map_normal(normal.T, s.dp_dx.T, s.dp_dy.T, hx, hy, ref.scale).T
    return base, metallic, roughness, scale, np.ascontiguousarray(normal, np.float32)


def add_environment(
    rgb: np.ndarray,
    ks: np.ndarray,
    shininess: np.ndarray,
    normals: np.ndarray,
    view_dirs: np.ndarray,
    env: EnvironmentMap,
    intensity: float,
) -> np.ndarray:
    """rgb + K_S · I_S(R), R = 2 (N·V) N − V, roughness from the Phong exponent; (3, N)."""
    n_dot_v = (normals * view_dirs).sum(axis=0)
    reflected = 2.0 * n_dot_v * normals - view_dirs
    radiance = sample_environment(
        env, reflected.T, phong.roughness_for_shininess(shininess), intensity
    ).T
    return rgb + ks * radiance

"""The glTF 2.0 metallic-roughness BRDF (the specification's Appendix B), as small numba
functions inlined into the shading kernels (renderer.shading.fused_kernels,
renderer.shading.lighting_kernels). Float32 scalars in and out.

Conventions (README "Reflectance"; the ``ibl`` split-sum shares them):

- perceptual roughness r is clamped to [MIN_ROUGHNESS, 1]; α = r², the GGX width;
- F0 = lerp(F0_dielectric, base, metallic), F90 = lerp(F90_dielectric, 1, metallic), with
  F0_dielectric = min(((ior − 1) / (ior + 1))² × specularColor, 1) × specular and
  F90_dielectric = specular (KHR_materials_ior, KHR_materials_specular; 0.04 and 1 without
  them); c_diff = base × (1 − metallic);
- F = F0 + (F90 − F0) (1 − V·H)⁵ (Schlick), per channel;
- D = α² / (π ((N·H)² (α² − 1) + 1)²) (Trowbridge-Reitz / GGX);
- Vis = 0.5 / (N·L √((N·V)² (1 − α²) + α²) + N·V √((N·L)² (1 − α²) + α²)) (Smith,
  height-correlated; G / (4 N·L N·V));
- f = (1 − F) c_diff / π + F D Vis, and a light of radiance E adds f E (N·L).

The diffuse and specular parts are returned apart, without c_diff: the shading kernels weigh
the diffuse sum with c_diff where the material is known (per pixel under Gouraud shading,
after the sums were interpolated from the vertices).
"""

from __future__ import annotations

import numpy as np
from numba import njit

MIN_ROUGHNESS = np.float32(0.05)
"""Perceptual roughness is clamped here (α ≥ 0.0025): a mirror's D is a delta a point light
would hit in no pixel."""
MIN_N_DOT_V = np.float32(1e-4)
"""N·V is clamped here: interpolated normals may face slightly away from the eye."""
DIELECTRIC_F0 = np.float32(0.04)
"""F0 of a dielectric of ior 1.5, glTF's default."""
_INV_PI = np.float32(1.0 / np.pi)
_ONE = np.float32(1.0)
_ZERO = np.float32(0.0)


@njit(cache=True, inline="always")
def ior_f0(ior):
    """F0 of a dielectric of index of refraction ``ior`` in air: ((ior − 1) / (ior + 1))²."""
    r = (ior - _ONE) / (ior + _ONE)
    return np.float32(r * r)


@njit(cache=True, inline="always")
def alpha_squared(roughness):
    """α² = r⁴ with the perceptual roughness r clamped to [MIN_ROUGHNESS, 1]."""
    r = min(max(np.float32(roughness), MIN_ROUGHNESS), _ONE)
    a = r * r
    return a * a


@njit(cache=True, inline="always")
def fresnel_schlick(f0, f90, v_dot_h):
    """F = F0 + (F90 − F0) (1 − V·H)⁵ of one channel."""
    m = min(max(_ONE - v_dot_h, _ZERO), _ONE)
    m2 = m * m
    return f0 + (f90 - f0) * (m2 * m2 * m)


@njit(cache=True, inline="always")
def ggx_distribution(alpha2, n_dot_h):
    """D = α² / (π ((N·H)² (α² − 1) + 1)²)."""
    d = n_dot_h * n_dot_h * (alpha2 - _ONE) + _ONE
    return alpha2 * _INV_PI / (d * d)


@njit(cache=True, inline="always")
def smith_visibility(alpha2, n_dot_l, n_dot_v):
    """Vis = G / (4 N·L N·V), the height-correlated Smith term of Appendix B."""
    gv = n_dot_l * np.sqrt(n_dot_v * n_dot_v * (_ONE - alpha2) + alpha2)
    gl = n_dot_v * np.sqrt(n_dot_l * n_dot_l * (_ONE - alpha2) + alpha2)
    s = gv + gl
    return np.float32(0.5) / s if s > 0 else _ZERO


@njit(cache=True, inline="always")
def surface_f0(base, metallic, dielectric_f0):
    """F0 of one channel: lerp(F0_dielectric, base, metallic)."""
    return dielectric_f0 + (base - dielectric_f0) * metallic


@njit(cache=True, inline="always")
def pbr_direct(nx, ny, nz, vx, vy, vz, lx, ly, lz, f00, f01, f02, f90, alpha2):
    """One light's BRDF × N·L at a point, per unit radiance, in two parts: the diffuse
    (1 − F) N·L / π per channel (to be multiplied by c_diff) and the specular F D Vis N·L per
    channel. N, V, L unit vectors (N facing the viewer); 0 where N·L ≤ 0.

    Returns:
        (d0, d1, d2, s0, s1, s2) float32.
    """
    n_dot_l = nx * lx + ny * ly + nz * lz
    if not n_dot_l > 0:
        return _ZERO, _ZERO, _ZERO, _ZERO, _ZERO, _ZERO
    n_dot_v = max(nx * vx + ny * vy + nz * vz, MIN_N_DOT_V)
    hx, hy, hz = vx + lx, vy + ly, vz + lz
    h_len = np.sqrt(hx * hx + hy * hy + hz * hz)
    inv_h = _ONE / h_len if h_len > 0 else _ZERO
    hx, hy, hz = hx * inv_h, hy * inv_h, hz * inv_h
    n_dot_h = max(nx * hx + ny * hy + nz * hz, _ZERO)
    v_dot_h = max(vx * hx + vy * hy + vz * hz, _ZERO)
    lobe = ggx_distribution(alpha2, n_dot_h) * smith_visibility(alpha2, n_dot_l, n_dot_v)
    lobe = lobe * n_dot_l
    diffuse = n_dot_l * _INV_PI
    f0 = fresnel_schlick(f00, f90, v_dot_h)
    f1 = fresnel_schlick(f01, f90, v_dot_h)
    f2 = fresnel_schlick(f02, f90, v_dot_h)
    return (
        (_ONE - f0) * diffuse,
        (_ONE - f1) * diffuse,
        (_ONE - f2) * diffuse,
        f0 * lobe,
        f1 * lobe,
        f2 * lobe,
    )

"""Compiled kernel of the KHR_materials_clearcoat and KHR_materials_sheen layers over the PBR
base (renderer.shading.layers): per pixel, the base colour the frame's model gave is layered
under a sheen lobe and a clear coat, in parallel over pixels.

Per pixel, with V the view direction, N the shading normal, N_c the coat's normal, and per
light i its direction L, weight w_i (distance and cone falloff), shadow S_i and radiance E_i:

- sheen (Estevez and Kulla's "Charlie" distribution, α_s = sheenRoughness², and Ashikhmin's
  visibility, the extension's simpler one):
  D_s = (2 + 1/α_s) sin(θ_h)^(1/α_s) / 2π, V_s = 1 / (4 (N·L + N·V − N·L N·V)),
  S = sheenColor Σ_i D_s V_s N·L w_i S_i E_i; the base is scaled by
  s = 1 − max(sheenColor) E_s(N·V, sheenRoughness), E_s the lobe's directional albedo
  (:func:`renderer.shading.layers.sheen_albedo_table`), the extension's simplified scaling;
- clearcoat (glTF Appendix B's specular lobe with F = 1, α_c = clearcoatRoughness², on N_c):
  C = Σ_i D(α_c) Vis(α_c) N_c·L w_i S_i E_i, weighted by clearcoat × Fc with
  Fc = 0.04 + 0.96 (1 − |V·N_c|)⁵;
- I = (1 − clearcoat Fc) (K_E + s (I_base − K_E) + S) + clearcoat Fc C: the coat darkens what
  lies under it, emission included (the extension's coated_emission).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from renderer.kernels import with_serial_twins
from renderer.shading.lighting_kernels import light_incidence
from renderer.shading.pbr_kernels import (
    MIN_N_DOT_V,
    MIN_ROUGHNESS,
    alpha_squared,
    ggx_distribution,
    smith_visibility,
)

COAT_F0 = np.float32(0.04)
"""F0 of the clear coat (ior 1.5, the extension's fixed value)."""
_ONE = np.float32(1.0)
_ZERO = np.float32(0.0)
_INV_TWO_PI = np.float32(0.5 / np.pi)


@njit(cache=True, inline="always")
def coat_fresnel(n_dot_v):
    """Fc = 0.04 + 0.96 (1 − |V·N_c|)⁵."""
    m = _ONE - min(abs(n_dot_v), _ONE)
    m2 = m * m
    return COAT_F0 + (_ONE - COAT_F0) * (m2 * m2 * m)


@njit(cache=True, inline="always")
def sheen_alpha(roughness):
    """α_s = r² of the sheen's perceptual roughness r, clamped to [MIN_ROUGHNESS, 1]."""
    r = min(max(np.float32(roughness), MIN_ROUGHNESS), _ONE)
    return r * r


@njit(cache=True, inline="always")
def charlie_distribution(alpha_s, n_dot_h):
    """D_s = (2 + 1/α_s) sin(θ_h)^(1/α_s) / 2π (sin² θ_h = 1 − (N·H)²)."""
    inv_r = _ONE / alpha_s
    sin2h = max(_ONE - n_dot_h * n_dot_h, _ZERO)
    return (np.float32(2.0) + inv_r) * sin2h ** (inv_r * np.float32(0.5)) * _INV_TWO_PI


@njit(cache=True, inline="always")
def ashikhmin_visibility(n_dot_l, n_dot_v):
    """V_s = 1 / (4 (N·L + N·V − N·L N·V))."""
    return _ONE / (np.float32(4.0) * (n_dot_l + n_dot_v - n_dot_l * n_dot_v))


@njit(cache=True, inline="always")
def table_lookup(table, x, y):
    """Bilinear sample of a (Y, X) table over [0, 1]² at (x, y), clamped at the edges."""
    rows, cols = table.shape
    fx = min(max(x, _ZERO), _ONE) * np.float32(cols - 1)
    fy = min(max(y, _ZERO), _ONE) * np.float32(rows - 1)
    x0, y0 = min(int(fx), cols - 2), min(int(fy), rows - 2)
    tx, ty = fx - np.float32(x0), fy - np.float32(y0)
    top = table[y0, x0] + (table[y0, x0 + 1] - table[y0, x0]) * tx
    bottom = table[y0 + 1, x0] + (table[y0 + 1, x0 + 1] - table[y0 + 1, x0]) * tx
    return top + (bottom - top) * ty


@njit(cache=True, parallel=True)
def layer_kernel(
    rgb, emissive, points, normals, coat_normals, view_dirs, lights, shadow,
    coat, coat_roughness, sheen_color, sheen_roughness, sheen_albedo, out,
):  # fmt: skip  # noqa: ANN001
    """Layers sheen and clear coat over the base colour of N pixels (the module's formulas).

    Args:
        rgb: (3, N) float32 the base's colour (K_E included); emissive: (3, N) float32 K_E.
        points, normals, coat_normals: (3, N) float32 world positions, unit shading normals and
            unit coat normals, facing the viewer.
        view_dirs: (3, N) or (3, 1) float32 unit vectors towards the eye.
        lights: (L, LIGHT_FIELDS) float64 packed lights; shadow: (L, N) float32 or (0, 0).
        coat, coat_roughness: (N,) float32 clearcoat weight and perceptual roughness.
        sheen_color: (3, N) float32 linear; sheen_roughness: (N,) float32.
        sheen_albedo: (R, M) float32 E_s over (N·V along M, sheen roughness along R).
        out: (3, N) float32, written.
    """
    n = rgb.shape[1]
    view_step = 0 if view_dirs.shape[1] == 1 else 1
    has_shadow = shadow.shape[0] > 0
    for k in prange(n):
        v = k * view_step
        vx, vy, vz = view_dirs[0, v], view_dirs[1, v], view_dirs[2, v]
        px, py, pz = points[0, k], points[1, k], points[2, k]
        nx, ny, nz = normals[0, k], normals[1, k], normals[2, k]
        cx, cy, cz = coat_normals[0, k], coat_normals[1, k], coat_normals[2, k]
        n_dot_v = max(nx * vx + ny * vy + nz * vz, MIN_N_DOT_V)
        c_dot_v = max(cx * vx + cy * vy + cz * vz, MIN_N_DOT_V)
        weight = coat[k]
        has_coat = weight > 0
        s0, s1, s2 = sheen_color[0, k], sheen_color[1, k], sheen_color[2, k]
        sheen_max = max(s0, max(s1, s2))
        has_sheen = sheen_max > 0
        alpha_s = sheen_alpha(sheen_roughness[k])
        alpha_c = alpha_squared(coat_roughness[k])
        sh0 = sh1 = sh2 = co0 = co1 = co2 = _ZERO
        for i in range(lights.shape[0]):
            lx, ly, lz, w = light_incidence(lights, i, px, py, pz)
            if has_shadow:
                w = w * shadow[i, k]
            r0 = np.float32(lights[i, 1]) * w
            r1 = np.float32(lights[i, 2]) * w
            r2 = np.float32(lights[i, 3]) * w
            hx, hy, hz = vx + lx, vy + ly, vz + lz
            h_len = np.sqrt(hx * hx + hy * hy + hz * hz)
            inv_h = _ONE / h_len if h_len > 0 else _ZERO
            hx, hy, hz = hx * inv_h, hy * inv_h, hz * inv_h
            if has_sheen:
                n_dot_l = nx * lx + ny * ly + nz * lz
                if n_dot_l > 0:
                    n_dot_h = max(nx * hx + ny * hy + nz * hz, _ZERO)
                    lobe = charlie_distribution(alpha_s, n_dot_h)
                    lobe = lobe * ashikhmin_visibility(n_dot_l, n_dot_v) * n_dot_l
                    sh0 += lobe * r0
                    sh1 += lobe * r1
                    sh2 += lobe * r2
            if has_coat:
                c_dot_l = cx * lx + cy * ly + cz * lz
                if c_dot_l > 0:
                    c_dot_h = max(cx * hx + cy * hy + cz * hz, _ZERO)
                    lobe = ggx_distribution(alpha_c, c_dot_h)
                    lobe = lobe * smith_visibility(alpha_c, c_dot_l, c_dot_v) * c_dot_l
                    co0 += lobe * r0
                    co1 += lobe * r1
                    co2 += lobe * r2
        scale = _ONE
        if has_sheen:
            albedo = table_lookup(sheen_albedo, n_dot_v, sheen_roughness[k])
            scale = min(max(_ONE - sheen_max * albedo, _ZERO), _ONE)
        base = _ONE - weight * coat_fresnel(c_dot_v) if has_coat else _ONE
        top = weight * coat_fresnel(c_dot_v) if has_coat else _ZERO
        e0, e1, e2 = emissive[0, k], emissive[1, k], emissive[2, k]
        out[0, k] = base * (e0 + scale * (rgb[0, k] - e0) + s0 * sh0) + top * co0
        out[1, k] = base * (e1 + scale * (rgb[1, k] - e1) + s1 * sh1) + top * co1
        out[2, k] = base * (e2 + scale * (rgb[2, k] - e2) + s2 * sh2) + top * co2


with_serial_twins(globals())  # serial twins for one-thread renders (renderer.kernels)

"""Compiled kernels of the per-pixel material terms and their combination with the light
sums (numba). The glTF → Phong mapping is not written again here: the functions of
renderer.shading.phong are compiled as they are (they are plain arithmetic on scalars or
arrays), so the kernel and the numpy reference share one definition."""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from renderer.kernels import with_serial_twins
from renderer.shading import phong

_diffuse = njit(cache=True, inline="always")(phong.diffuse)
_specular = njit(cache=True, inline="always")(phong.specular)
_shininess = njit(cache=True, inline="always")(phong.shininess)


@njit(cache=True, parallel=True)
def material_terms_kernel(
    base,
    metallic,
    roughness,
    slot,
    kd_o,
    ka_o,
    ks_o,
    ke_o,
    shininess_o,
    emissive,
    blend,
    unlit,
    out_ka,
    out_kd,
    out_ks,
    out_ke,
    out_shininess,
    out_alpha,
    out_unlit,
):  # noqa: ANN001
    """The Phong terms at N points from their base colour (4, N), metallic and roughness (N,)
    and their slots' overrides (NaN: not overridden; (3, I) colours, (I,) shininess).

    Outputs: ka, kd, ks, ke (3, N) float32; shininess, alpha (N,) float32; unlit (N,) bool.
    """
    for k in prange(slot.shape[0]):
        i = slot[k]
        m = metallic[k]
        for c in range(3):
            rgb = base[c, k]
            kd = kd_o[c, i] if not np.isnan(kd_o[c, i]) else _diffuse(rgb, m)
            out_kd[c, k] = kd
            out_ka[c, k] = ka_o[c, i] if not np.isnan(ka_o[c, i]) else kd
            out_ks[c, k] = ks_o[c, i] if not np.isnan(ks_o[c, i]) else _specular(rgb, m)
            out_ke[c, k] = ke_o[c, i] if not np.isnan(ke_o[c, i]) else emissive[c, i]
        s = shininess_o[i]
        out_shininess[k] = s if not np.isnan(s) else _shininess(roughness[k])
        out_alpha[k] = base[3, k] if blend[i] else np.float32(1.0)
        out_unlit[k] = unlit[i]


@njit(cache=True, parallel=True)
def combine_kernel(base, ka, kd, ks, ke, unlit, diffuse, specular, ambient, out):  # noqa: ANN001
    """out (3, N) = K_E + K_A I_AL + K_D ΣD + K_S ΣS; unlit points take their base colour.
    Any term may be a (3, 1) column shared by every point (``unlit`` likewise (1,))."""
    n = out.shape[1]
    one_term = 0 if ka.shape[1] == 1 else 1
    one_unlit = 0 if unlit.shape[0] == 1 else 1
    for k in prange(n):
        t = k * one_term
        flat = unlit[k * one_unlit]
        for c in range(3):
            if flat:
                out[c, k] = base[c, t]
            else:
                lit = ke[c, t] + ka[c, t] * ambient[c] + kd[c, t] * diffuse[c, k]
                out[c, k] = lit + ks[c, t] * specular[c, k]


with_serial_twins(globals())  # serial twins for one-thread renders (renderer.kernels)

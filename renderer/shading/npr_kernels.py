"""numba kernels of the non-photorealistic shading modes (:mod:`renderer.shading.npr`).

One implementation (the compiled one): the modes are new, tested against analytic values.
Per-pixel arrays are structure-of-arrays, (C, K), as in the other shading kernels.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange


@njit(cache=True, inline="always")
def _intensity(diffuse, i):
    """The light's intensity at pixel i: the largest channel of Σ max(N·L, 0) S I, in [0, 1]."""
    t = max(diffuse[0, i], diffuse[1, i], diffuse[2, i])
    return min(max(t, np.float32(0.0)), np.float32(1.0))


@njit(cache=True, parallel=True)
def toon_kernel(diffuse, specular, ke, ka, kd, ks, base, unlit, ambient, ramp, use_specular, out):
    """out = K_E + K_A I_AL + K_D ramp[b] (+ K_S where the specular sum ≥ 0.5), b the ramp texel
    of the intensity t: b = min(⌊t R⌋, R − 1); unlit pixels take their base colour.

    Args:
        diffuse, specular: (3, K) float32 light sums.
        ke, ka, kd, ks, base: (3, K) float32 material terms.
        unlit: (K,) bool.
        ambient: (3,) float32 I_AL.
        ramp: (R, 3) float32 linear ramp colours, dark to light.
        use_specular: add the hard highlight.
        out: (3, K) float32, written.
    """
    k = out.shape[1]
    r = ramp.shape[0]
    for i in prange(k):
        if unlit[i]:
            for c in range(3):
                out[c, i] = base[c, i]
            continue
        b = min(np.int64(_intensity(diffuse, i) * r), r - 1)
        spec = use_specular and max(specular[0, i], specular[1, i], specular[2, i]) >= 0.5
        for c in range(3):
            v = ke[c, i] + ka[c, i] * ambient[c] + kd[c, i] * ramp[b, c]
            if spec:
                v += ks[c, i]
            out[c, i] = v


@njit(cache=True, parallel=True)
def hatching_tones_kernel(diffuse, tones, lower, weight):
    """The two tonal-art-map tones around each pixel's intensity t, lightest tone first:
    p = (1 − t)(T − 1), lower = min(⌊p⌋, T − 2), weight = p − lower (of tone lower + 1).

    Args:
        diffuse: (3, K) float32 light sums.
        tones: T ≥ 2, the number of tones.
        lower: (K,) int32, written; weight: (K,) float32, written.
    """
    k = lower.shape[0]
    for i in prange(k):
        p = (np.float32(1.0) - _intensity(diffuse, i)) * np.float32(tones - 1)
        j = min(np.int64(p), tones - 2)
        lower[i] = j
        weight[i] = p - np.float32(j)


@njit(cache=True, parallel=True)
def accumulate_tone_kernel(pixels, samples, weights, out):
    """out[:, pixels[j]] += weights[j] · samples[j, :3], for the pixels one tone covers.

    Args:
        pixels: (M,) int64 pixel indices (distinct); samples: (M, 4) float32 the tone's texels
        there; weights: (M,) float32; out: (3, K) float32, accumulated into.
    """
    for j in prange(pixels.shape[0]):
        i = pixels[j]
        for c in range(3):
            out[c, i] += weights[j] * samples[j, c]

"""Procedural solid textures of the object-space position (docs/gltf.md ``solid_texture``).

All functions are pure and deterministic, vectorized over N points, and chunked so the
temporaries stay bounded. Noise is Ken Perlin's *improved noise* (SIGGRAPH 2002, reference
Java implementation): the quintic fade 6t⁵ − 15t⁴ + 10t³, the reference permutation table
(repeated to 512 entries) and the 12 edge gradients selected by ``hash & 15`` (16 cases, four
of them repeated) exactly as the reference ``grad``. It is 0 at every integer lattice point.

Colour mapping: each texture computes a scalar t ∈ [0, 1] per point and returns
``(1 − t) · colors[0] + t · colors[1]`` (checker3d picks one of the two colours).

* ``checker3d``: t = (⌊s·x⌋ + ⌊s·y⌋ + ⌊s·z⌋) mod 2.
* ``perlin``: t = (noise(s·p) + 1) / 2.
* ``marble``: t = (1 + sin(s·x + MARBLE_TURBULENCE · turbulence(s·p))) / 2, veins across x.
* ``wood``: rings around the object's +Y axis: r = s·√(x² + z²) + WOOD_NOISE · noise(s·p),
  t = r − ⌊r⌋ (a sawtooth of ring distance, each ring a light-to-dark ramp).
"""

from __future__ import annotations

import numpy as np

from renderer.scene.model import SOLID_TEXTURES

PERMUTATION = np.array(
    [151, 160, 137, 91, 90, 15, 131, 13, 201, 95, 96, 53, 194, 233, 7, 225, 140, 36, 103, 30,
     69, 142, 8, 99, 37, 240, 21, 10, 23, 190, 6, 148, 247, 120, 234, 75, 0, 26, 197, 62, 94,
     252, 219, 203, 117, 35, 11, 32, 57, 177, 33, 88, 237, 149, 56, 87, 174, 20, 125, 136, 171,
     168, 68, 175, 74, 165, 71, 134, 139, 48, 27, 166, 77, 146, 158, 231, 83, 111, 229, 122, 60,
     211, 133, 230, 220, 105, 92, 41, 55, 46, 245, 40, 244, 102, 143, 54, 65, 25, 63, 161, 1,
     216, 80, 73, 209, 76, 132, 187, 208, 89, 18, 169, 200, 196, 135, 130, 116, 188, 159, 86,
     164, 100, 109, 198, 173, 186, 3, 64, 52, 217, 226, 250, 124, 123, 5, 202, 38, 147, 118,
     126, 255, 82, 85, 212, 207, 206, 59, 227, 47, 16, 58, 17, 182, 189, 28, 42, 223, 183, 170,
     213, 119, 248, 152, 2, 44, 154, 163, 70, 221, 153, 101, 155, 167, 43, 172, 9, 129, 22, 39,
     253, 19, 98, 108, 110, 79, 113, 224, 232, 178, 185, 112, 104, 218, 246, 97, 228, 251, 34,
     242, 193, 238, 210, 144, 12, 191, 179, 162, 241, 81, 51, 145, 235, 249, 14, 239, 107, 49,
     192, 214, 31, 181, 199, 106, 157, 184, 84, 204, 176, 115, 121, 50, 45, 127, 4, 150, 254,
     138, 236, 205, 93, 222, 114, 67, 29, 24, 72, 243, 141, 128, 195, 78, 66, 215, 61, 156,
     180],
    np.int32,
)  # fmt: skip
"""Ken Perlin's reference permutation of 0..255."""

_P = np.concatenate([PERMUTATION, PERMUTATION])  # p[i] for i in [0, 512)

# The reference grad(hash, x, y, z): h = hash & 15; u = h < 8 ? x : y;
# v = h < 4 ? y : (h == 12 || h == 14 ? x : z); ((h & 1) ? −u : u) + ((h & 2) ? −v : v).
# As a table of gradient vectors g[h] with grad = g · (x, y, z):
_GRADIENTS = np.zeros((16, 3), np.float64)
for _h in range(16):
    _u_axis = 0 if _h < 8 else 1
    _v_axis = 1 if _h < 4 else (0 if _h in (12, 14) else 2)
    _GRADIENTS[_h, _u_axis] += -1.0 if _h & 1 else 1.0
    _GRADIENTS[_h, _v_axis] += -1.0 if _h & 2 else 1.0

_GX, _GY, _GZ = (np.ascontiguousarray(_GRADIENTS[:, k], np.float32) for k in range(3))

CHUNK = 1 << 17
TURBULENCE_OCTAVES = 4
MARBLE_TURBULENCE = 5.0
WOOD_NOISE = 0.25
NOISE_PERIOD = 256.0
"""The reference noise repeats every 256 units; inputs are reduced modulo 256 (in float64)
so that the lattice hashing is exact for any finite input."""


def fade(t: np.ndarray) -> np.ndarray:
    """Perlin's quintic 6t⁵ − 15t⁴ + 10t³."""
    return t * t * t * (t * (t * np.float32(6.0) - np.float32(15.0)) + np.float32(10.0))


def perlin_noise(p: np.ndarray) -> np.ndarray:
    """Improved Perlin noise at N points.

    Args:
        p: (N, 3) points (any float dtype; computed in float64).
    Returns:
        (N,) float32 in [−1, 1] (clipped; the reference's range is within it), 0 on the
        integer lattice. Non-finite points give 0.
    """
    p = np.asarray(p, np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"points must be (N, 3), got {p.shape}")
    out = np.empty(p.shape[0], np.float32)
    for start in range(0, p.shape[0], CHUNK):
        out[start : start + CHUNK] = _noise_chunk(p[start : start + CHUNK])
    return out


def _noise_chunk(p: np.ndarray) -> np.ndarray:
    p = np.where(np.isfinite(p), p, 0.0)
    p = p - NOISE_PERIOD * np.floor(p / NOISE_PERIOD)  # same lattice cell & fraction mod 256
    cell = np.floor(p)
    f = (p - cell).astype(np.float32)  # (m, 3) in [0, 1)
    c = cell.astype(np.int32) & 255
    take = np.take
    X, Y, Z = c[:, 0], c[:, 1], c[:, 2]
    A = take(_P, X) + Y
    AA = take(_P, A) + Z
    AB = take(_P, A + 1) + Z
    B = take(_P, X + 1) + Y
    BA = take(_P, B) + Z
    BB = take(_P, B + 1) + Z
    x, y, z = (np.ascontiguousarray(f[:, k]) for k in range(3))
    u, v, w = fade(x), fade(y), fade(z)
    one = np.float32(1.0)
    x1, y1, z1 = x - one, y - one, z - one

    def grad(hash_index: np.ndarray, gx, gy, gz) -> np.ndarray:
        h = take(_P, hash_index) & 15
        return take(_GX, h) * gx + take(_GY, h) * gy + take(_GZ, h) * gz

    n000 = grad(AA, x, y, z)
    n100 = grad(BA, x1, y, z)
    n010 = grad(AB, x, y1, z)
    n110 = grad(BB, x1, y1, z)
    n001 = grad(AA + 1, x, y, z1)
    n101 = grad(BA + 1, x1, y, z1)
    n011 = grad(AB + 1, x, y1, z1)
    n111 = grad(BB + 1, x1, y1, z1)
    lerp = _lerp
    result = lerp(
        w,
        lerp(v, lerp(u, n000, n100), lerp(u, n010, n110)),
        lerp(v, lerp(u, n001, n101), lerp(u, n011, n111)),
    )
    return np.clip(result, np.float32(-1.0), np.float32(1.0))


def _lerp(t, a, b):
    return a + t * (b - a)


def turbulence(p: np.ndarray, octaves: int = TURBULENCE_OCTAVES) -> np.ndarray:
    """Σ_{k<octaves} |noise(2^k p)| / 2^k, (N,) float32 ≥ 0 (Perlin 1985)."""
    p = np.asarray(p, np.float64)
    total = np.zeros(p.shape[0], np.float32)
    for k in range(octaves):
        total += np.abs(perlin_noise(p * (2.0**k))) / np.float32(2.0**k)
    return total


def solid_texture_scalar(kind: str, p: np.ndarray, scale: float = 1.0) -> np.ndarray:
    """The scalar t ∈ [0, 1] of a solid texture at (N, 3) object-space points, (N,) float32."""
    if kind not in SOLID_TEXTURES:
        raise ValueError(f"unknown solid texture {kind!r}")
    p = np.asarray(p, np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"points must be (N, 3), got {p.shape}")
    p = np.where(np.isfinite(p), p, 0.0)
    sp = p * float(scale)
    if kind == "checker3d":
        parity = np.floor(sp).astype(np.int64).sum(axis=1) & 1
        return parity.astype(np.float32)
    if kind == "perlin":
        return ((perlin_noise(sp) + 1.0) * 0.5).astype(np.float32)
    if kind == "marble":
        phase = sp[:, 0] + MARBLE_TURBULENCE * turbulence(sp)
        return ((1.0 + np.sin(phase)) * 0.5).astype(np.float32)
    radius = np.sqrt(sp[:, 0] ** 2 + sp[:, 2] ** 2) + WOOD_NOISE * perlin_noise(sp)
    return (radius - np.floor(radius)).astype(np.float32)


def solid_texture(
    kind: str,
    p: np.ndarray,
    scale: float = 1.0,
    colors: tuple[tuple[float, float, float], tuple[float, float, float]] | np.ndarray = (
        (0.0, 0.0, 0.0),
        (1.0, 1.0, 1.0),
    ),
) -> np.ndarray:
    """A solid texture's linear RGB colour at object-space points.

    Args:
        kind: ``checker3d``, ``perlin``, ``marble`` or ``wood`` (see the module docstring).
        p: (N, 3) object-space positions.
        scale: s, lattice cells per object unit.
        colors: the two linear RGB colours (2, 3).
    Returns:
        (N, 3) float32 ``(1 − t) · colors[0] + t · colors[1]``.
    """
    t = solid_texture_scalar(kind, p, scale)[:, None]
    c = np.asarray(colors, np.float32).reshape(2, 3)
    return (c[0] + t * (c[1] - c[0])).astype(np.float32)

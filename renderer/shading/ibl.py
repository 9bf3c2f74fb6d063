"""Image-based lighting tables (the lookups are :mod:`renderer.shading.ibl_kernels`).

Per environment (its decoded texture), built once on first use and kept with the texture
(``Texture.derived``), so an uploaded map is prefiltered once per worker process for as long
as the texture cache (keyed by the image bytes' SHA-256, bounded) keeps it, and a built-in one
once per process (at kernel warm-up):

- ``sh``: (9, 3) float32, the irradiance's spherical-harmonic coefficients over π (E/π, the
  radiance a white Lambertian surface reflects), projected from a pyramid level at most
  :data:`SH_MAX_WIDTH` wide;
- ``prefiltered``: a :class:`~renderer.textures.texture.MipPyramid` of LEVELS − 1
  equirectangular levels, level k − 1 the map GGX-convolved for roughness k / (LEVELS − 1),
  level 1 (roughness 0.2) at most :data:`PREFILTER_MAX_WIDTH` wide and each next one half as
  wide (at least :data:`PREFILTER_MIN_WIDTH`).

Once per process: the split-sum table :func:`split_sum_table` ((32, 32, 2) float32).
Costs are measured in docs/textures.md.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np

from renderer.kernels import kernel_input
from renderer.shading import ibl_kernels as ik
from renderer.shading.environment import EnvironmentMap
from renderer.textures.texture import MipPyramid, Texture

SH_MAX_WIDTH = 512
"""The SH projection reads the largest pyramid level at most this wide (bands 0-2 vary
slowly: a box-filtered level keeps their integrals)."""
PREFILTER_MAX_WIDTH = 256
"""The first prefiltered level (roughness 0.2, α = 0.04) is at most this wide."""
PREFILTER_MIN_WIDTH = 32
_BAND_SCALE = np.array([1.0, 2.0 / 3.0, 0.25])
"""Â_l / π for bands 0, 1, 2: the clamped cosine's SH convolution (Ramamoorthi, Hanrahan)."""


@dataclass(frozen=True)
class IBLTables:
    """One environment's prefiltered lighting (see the module docstring)."""

    sh: np.ndarray
    prefiltered: MipPyramid

    @property
    def nbytes(self) -> int:
        return int(self.sh.nbytes + self.prefiltered.nbytes)


def project_sh(level: np.ndarray) -> np.ndarray:
    """(9, 3) float64 radiance coefficients L_lm = ∫ L(ω) Y_lm(ω) dω of an (h, w, 4)
    equirectangular image (row 0 straight up, rotation 0)."""
    h, w = level.shape[:2]
    texels = kernel_input(level.reshape(-1, 4), np.float32)
    rows = np.empty((h, ik.SH_COUNT, 3), np.float64)
    ik.sh9_project_kernel(texels, w, h, rows)
    return rows.sum(axis=0)


def irradiance_sh(pyramid: MipPyramid) -> np.ndarray:
    """(9, 3) float32 coefficients of E(N)/π (``ibl_kernels.ibl_diffuse`` reads them)."""
    k = 0
    while k + 1 < pyramid.count and int(pyramid.widths[k]) > SH_MAX_WIDTH:
        k += 1
    coefficients = project_sh(pyramid.level(k))
    scale = _BAND_SCALE[np.asarray(ik.SH_BAND)][:, None]
    return (coefficients * scale).astype(np.float32)


def prefiltered_sizes(width: int, height: int) -> list[tuple[int, int]]:
    """(w, h) of the LEVELS − 1 prefiltered levels of a ``width`` × ``height`` map."""
    first = max(PREFILTER_MIN_WIDTH, min(width // 2, PREFILTER_MAX_WIDTH))
    sizes = []
    for k in range(ik.LEVELS - 1):
        w = max(PREFILTER_MIN_WIDTH, first >> k)
        sizes.append((w, max(1, round(w * height / width))))
    return sizes


def prefilter(pyramid: MipPyramid, samples: int = ik.PREFILTER_SAMPLES) -> MipPyramid:
    """The GGX-prefiltered levels of an environment's pyramid (module docstring): level k
    (0-based) with ``samples`` × 2^k half vectors per texel (at most PREFILTER_MAX_SAMPLES);
    each level has a quarter of the previous one's texels."""
    texels = kernel_input(pyramid.texels, np.float32)
    offsets = kernel_input(pyramid.offsets, np.int64)
    widths = kernel_input(pyramid.widths, np.int32)
    heights = kernel_input(pyramid.heights, np.int32)
    sizes = prefiltered_sizes(int(pyramid.widths[0]), int(pyramid.heights[0]))
    counts = np.array([w * h for w, h in sizes], np.int64)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
    out = np.empty((int(counts.sum()), 4), np.float32)
    for k, ((w, h), start, count) in enumerate(zip(sizes, starts, counts, strict=True)):
        roughness = (k + 1) / (ik.LEVELS - 1)
        level = out[start : start + count]
        level_samples = min(samples << k, ik.PREFILTER_MAX_SAMPLES)  # rougher: fewer texels
        ik.prefilter_kernel(texels, offsets, widths, heights, roughness, level_samples, w, h, level)
    return MipPyramid(
        texels=out,
        offsets=starts,
        widths=np.array([w for w, _ in sizes], np.int32),
        heights=np.array([h for _, h in sizes], np.int32),
    )


def _build(texture: Texture) -> IBLTables:
    pyramid = texture.pyramid
    return IBLTables(sh=irradiance_sh(pyramid), prefiltered=prefilter(pyramid))


def ibl_tables(env: EnvironmentMap) -> IBLTables:
    """The environment's tables, built on first use and kept with its texture."""
    return env.texture.derived("ibl", _build)


_LUT: list[np.ndarray] = []
_LUT_LOCK = threading.Lock()


def split_sum_table() -> np.ndarray:
    """The split-sum table ((LUT_SIZE, LUT_SIZE, 2) float32, read-only: [roughness cell,
    N·V cell] = (A, B)), computed once per process."""
    if not _LUT:
        with _LUT_LOCK:
            if not _LUT:
                table = np.empty((ik.LUT_SIZE, ik.LUT_SIZE, 2), np.float32)
                ik.split_sum_kernel(ik.LUT_SIZE, ik.LUT_SAMPLES, table)
                _LUT.append(kernel_input(table, np.float32))
    return _LUT[0]


def ibl_kernel_args(env: EnvironmentMap | None) -> list:
    """The shading kernels' image-based-lighting arguments for ``env`` (None: none, an empty
    ``ibl_sh``): ibl_sh (9, 3), ibl_rot (cos θ, sin θ), the map's pyramid (texels, offsets,
    widths, heights), turn θ/360, intensity, the prefiltered levels' pyramid, the split-sum
    table; every array read-only with one dtype (one kernel specialization)."""
    if env is None:
        return list(_NO_IBL)
    tables = ibl_tables(env)
    pyr, pre = env.texture.pyramid, tables.prefiltered
    theta = np.radians(env.rotation_deg)
    return [
        kernel_input(tables.sh, np.float32),
        kernel_input(np.array([np.cos(theta), np.sin(theta)]), np.float32),
        kernel_input(pyr.texels, np.float32),
        kernel_input(pyr.offsets, np.int64),
        kernel_input(pyr.widths, np.int32),
        kernel_input(pyr.heights, np.int32),
        np.float32(env.rotation_deg / 360.0),
        np.float32(env.intensity),
        kernel_input(pre.texels, np.float32),
        kernel_input(pre.offsets, np.int64),
        kernel_input(pre.widths, np.int32),
        kernel_input(pre.heights, np.int32),
        split_sum_table(),
    ]


_NO_IBL = (
    kernel_input(np.zeros((0, 3), np.float32), np.float32),
    kernel_input(np.array([1.0, 0.0]), np.float32),
    kernel_input(np.zeros((1, 4), np.float32), np.float32),
    kernel_input(np.zeros(1, np.int64), np.int64),
    kernel_input(np.ones(1, np.int32), np.int32),
    kernel_input(np.ones(1, np.int32), np.int32),
    np.float32(0.0),
    np.float32(0.0),
    kernel_input(np.zeros((1, 4), np.float32), np.float32),
    kernel_input(np.zeros(1, np.int64), np.int64),
    kernel_input(np.ones(1, np.int32), np.int32),
    kernel_input(np.ones(1, np.int32), np.int32),
    kernel_input(np.zeros((2, 2, 2), np.float32), np.float32),
)


def ibl_light(
    env: EnvironmentMap,
    normals: np.ndarray,
    view_dirs: np.ndarray,
    roughness: np.ndarray,
    f0: np.ndarray,
    f90: np.ndarray,
    c_diff: np.ndarray,
    scale: np.ndarray,
) -> np.ndarray:
    """The environment's light on N PBR surface points (``ibl_kernels.ibl_light`` × scale ×
    the map's intensity; the compiled kernel is the one implementation), (3, N) float32.

    Args:
        normals, view_dirs: (3, N) float32 unit vectors (view_dirs may be a broadcast column).
        roughness, f90, scale (occlusion): (N,); f0, c_diff: (3, N).
    """
    n = normals.shape[1]
    out = np.empty((3, n), np.float32)
    if n == 0:
        return out
    ik.ibl_light_kernel(
        kernel_input(normals, np.float32),
        kernel_input(view_dirs, np.float32, shared=True),
        kernel_input(np.broadcast_to(roughness, (n,)), np.float32),
        kernel_input(np.broadcast_to(f0, (3, n)), np.float32),
        kernel_input(np.broadcast_to(f90, (n,)), np.float32),
        kernel_input(np.broadcast_to(c_diff, (3, n)), np.float32),
        kernel_input(np.broadcast_to(scale, (n,)), np.float32),
        *ibl_kernel_args(env),
        out,
    )
    return out

"""Image-based lighting (numba): the environment's light on glTF metallic-roughness surfaces.

Karis 2013 ("Real Shading in Unreal Engine 4"), with the BRDF of
:mod:`renderer.shading.pbr_kernels` (GGX D, height-correlated Smith Vis, Schlick F):

- **diffuse**: the irradiance E(N) from the environment's 9 spherical-harmonic coefficients
  per channel (Ramamoorthi and Hanrahan 2001: bands 0-2 of the radiance, convolved with the
  clamped cosine, Â = π, 2π/3, π/4). :func:`ibl_diffuse` returns E(N)/π: the radiance a white
  Lambertian surface reflects; a surface adds c_diff × that × (1 − the specular albedo).
- **specular**: the split sum. The radiance along R = 2 (N·V) N − V, prefiltered with the
  GGX lobe of roughness r (N = V = R assumed), is read from a chain of equirectangular levels
  (level 0: the map itself, a mirror; level k: roughness k / (LEVELS − 1)), blended linearly
  in r; it is multiplied by F0·A + F90·B, A and B from the split-sum table
  (:func:`split_sum_kernel`: ∫ of the BRDF × N·L over the hemisphere, F replaced by its
  (1 − F_c) and F_c parts, for white light) at (N·V, r).

Directions follow :mod:`renderer.shading.environment` (+Y up, u = 0.5 + atan2(x, −z)/2π,
v = acos(y)/π; a lookup along d reads the map's direction R_y(−θ)·d for rotation θ).
Everything here is deterministic: the integrals use Hammersley points, not random numbers.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from renderer.kernels import with_serial_twins
from renderer.shading.pbr_kernels import smith_visibility
from renderer.textures.sampling_kernels import (
    CLAMP,
    REPEAT,
    _bilinear_at,
    _finite,
    _lerp,
    _level,
    _normalize_coord,
    _trilinear,
)

SH_COUNT = 9
"""Spherical-harmonic coefficients per channel (bands 0, 1, 2)."""
LEVELS = 6
"""Prefiltered roughness levels, level 0 the map itself: roughness 0, 0.2, 0.4, …, 1."""
LUT_SIZE = 32
"""The split-sum table's points per axis: [j, i] holds roughness j/31, N·V max(i/31, 10⁻³)."""
_LUT_MIN_N_DOT_V = 1e-3
LUT_SAMPLES = 1024
"""Hammersley samples per split-sum cell."""
PREFILTER_SAMPLES = 48
"""GGX samples per texel of the first prefiltered level (each a mip-filtered lookup: Colbert
and Křivánek 2007); twice as many at each next level, at most PREFILTER_MAX_SAMPLES."""
PREFILTER_MAX_SAMPLES = 512

_F0 = np.float32(0.0)
_F1 = np.float32(1.0)
_PI = np.pi
_INV_2PI = np.float32(1.0 / (2.0 * np.pi))
_INV_PI = np.float32(1.0 / np.pi)
# the real, orthonormal SH basis: Y00, Y1(−1, 0, 1), Y2(−2, −1, 0, 1, 2)
_Y0 = 0.28209479177387814
_Y1 = 0.4886025119029199
_Y2 = 1.0925484305920792
_Y20 = 0.31539156525252005
_Y22 = 0.5462742152960396
SH_BAND = (0, 1, 1, 1, 2, 2, 2, 2, 2)
"""The band l of each coefficient."""


@njit(cache=True, inline="always")
def _sh_basis(x, y, z):
    """The 9 basis functions at the unit direction (x, y, z)."""
    return (
        _Y0,
        _Y1 * y,
        _Y1 * z,
        _Y1 * x,
        _Y2 * x * y,
        _Y2 * y * z,
        _Y20 * (3.0 * z * z - 1.0),
        _Y2 * x * z,
        _Y22 * (x * x - y * y),
    )


@njit(cache=True, inline="always")
def _equirect_direction(u, v):
    """environment.equirect_to_direction of one (u, v): a unit (x, y, z) float64."""
    phi = (u - 0.5) * 2.0 * _PI
    theta = v * _PI
    s = np.sin(theta)
    return s * np.sin(phi), np.cos(theta), -s * np.cos(phi)


_ATAN_SERIES = tuple(
    np.float32(c)
    for c in (
        -0.3333314528, 0.1999355085, -0.1420889944, 0.1065626393,
        -0.0752896400, 0.0429096138, -0.0161657367, 0.0028662257,
    )
)  # fmt: skip
"""Abramowitz & Stegun 4.4.47: atan t = t (1 + Σ a_2k t^2k) on |t| ≤ 1, |error| ≤ 2e-8 rad."""
_HALF_PI = np.float32(np.pi / 2)
_PI32 = np.float32(np.pi)


@njit(cache=True, inline="always")
def _atan2(y, x):
    """atan2(y, x) in float32 by the A&S 4.4.47 polynomial (error ≤ 2e-8 rad, below float32's
    own): a lookup per pixel needs two, and libm's atan2/acos were half the image-based
    light's cost. atan2(0, 0) = 0."""
    ax, ay = abs(x), abs(y)
    big = max(ax, ay)
    if not big > _F0:
        return _F0
    t = min(ax, ay) / big
    t2 = t * t
    a = _ATAN_SERIES
    p = a[7]
    p = p * t2 + a[6]
    p = p * t2 + a[5]
    p = p * t2 + a[4]
    p = p * t2 + a[3]
    p = p * t2 + a[2]
    p = p * t2 + a[1]
    p = p * t2 + a[0]
    r = t + t * t2 * p
    if ay > ax:
        r = _HALF_PI - r
    if x < _F0:
        r = _PI32 - r
    return -r if y < _F0 else r


@njit(cache=True, inline="always")
def _equirect_uv(x, y, z, turn):
    """environment.direction_to_equirect of one direction (any length; float32), turned by
    ``turn`` = rotation ÷ 360, as (u, v) normalized for a lookup (u wraps, v clamps)."""
    x = x if np.isfinite(x) else _F0
    y = y if np.isfinite(y) else _F0
    z = z if np.isfinite(z) else _F0
    # acos(y / |d|) = atan2(√(x² + z²), y): no normalization needed
    u = _atan2(x, -z) * _INV_2PI + (np.float32(0.5) + turn)
    v = _atan2(np.sqrt(x * x + z * z), y) * _INV_PI
    return _normalize_coord(_finite(u), REPEAT), _normalize_coord(_finite(v), CLAMP)


@njit(cache=True, inline="always")
def _hammersley(i, n):
    """Point i of n of the Hammersley set: (i / n, the base-2 radical inverse of i)."""
    bits = np.uint32(i)
    bits = (bits << np.uint32(16)) | (bits >> np.uint32(16))
    bits = ((bits & np.uint32(0x55555555)) << np.uint32(1)) | (
        (bits & np.uint32(0xAAAAAAAA)) >> np.uint32(1)
    )
    bits = ((bits & np.uint32(0x33333333)) << np.uint32(2)) | (
        (bits & np.uint32(0xCCCCCCCC)) >> np.uint32(2)
    )
    bits = ((bits & np.uint32(0x0F0F0F0F)) << np.uint32(4)) | (
        (bits & np.uint32(0xF0F0F0F0)) >> np.uint32(4)
    )
    bits = ((bits & np.uint32(0x00FF00FF)) << np.uint32(8)) | (
        (bits & np.uint32(0xFF00FF00)) >> np.uint32(8)
    )
    return (i + 0.5) / n, float(bits) * 2.3283064365386963e-10


@njit(cache=True, inline="always")
def _ggx_half_vector(xi1, xi2, alpha2):
    """A GGX-distributed half vector in the tangent frame (z = N): pdf D(H) (N·H)."""
    phi = 2.0 * _PI * xi1
    cos_t = np.sqrt((1.0 - xi2) / (1.0 + (alpha2 - 1.0) * xi2))
    sin_t = np.sqrt(max(1.0 - cos_t * cos_t, 0.0))
    return sin_t * np.cos(phi), sin_t * np.sin(phi), cos_t


@njit(cache=True, parallel=True)
def sh9_project_kernel(texels, width, height, out):
    """Projects an equirectangular map on the 9 SH basis functions, row by row.

    Args:
        texels: (height × width, 4) float32 linear RGBA, row-major, row 0 the top.
        width, height: its size.
        out: (height, 9, 3) float64, written: row j's share Σ_i Y_k(d_ij) L_ij ΔΩ_j, with
            ΔΩ_j = (2π / width)(cos θ_j − cos θ_j+1) the exact solid angle of a row-j texel.
    """
    for j in prange(height):
        cos0 = np.cos(_PI * j / height)
        cos1 = np.cos(_PI * (j + 1) / height)
        d_omega = 2.0 * _PI / width * (cos0 - cos1)
        v = (j + 0.5) / height
        for k in range(SH_COUNT):
            for c in range(3):
                out[j, k, c] = 0.0
        for i in range(width):
            x, y, z = _equirect_direction((i + 0.5) / width, v)
            basis = _sh_basis(x, y, z)
            t = j * width + i
            for c in range(3):
                radiance = texels[t, c] * d_omega
                for k in range(SH_COUNT):
                    out[j, k, c] += basis[k] * radiance


@njit(cache=True, inline="always")
def ibl_diffuse(sh, cos_turn, sin_turn, nx, ny, nz):
    """E(N)/π at a unit normal N: the radiance a white Lambertian surface reflects.

    Args:
        sh: (9, 3) float32 irradiance coefficients (already × Â_l/π: ``ibl.IBLTables.sh``).
        cos_turn, sin_turn: cos θ, sin θ of the map's rotation θ.
        nx, ny, nz: the normal (world, unit).
    Returns:
        (r, g, b) float32, ≥ 0.
    """
    # the map's own direction: R_y(−θ) N
    x = nx * cos_turn - nz * sin_turn
    z = nx * sin_turn + nz * cos_turn
    y = ny
    basis = _sh_basis(x, y, z)
    r = g = b = _F0
    for k in range(SH_COUNT):
        w = np.float32(basis[k])
        r += sh[k, 0] * w
        g += sh[k, 1] * w
        b += sh[k, 2] * w
    return max(r, _F0), max(g, _F0), max(b, _F0)


@njit(cache=True, inline="always")
def prefiltered_radiance(
    env_texels, env_offsets, env_widths, env_heights,
    pre_texels, pre_offsets, pre_widths, pre_heights, turn, rx, ry, rz, roughness,
):  # fmt: skip  # noqa: ANN001
    """The environment along R prefiltered for roughness r ∈ [0, 1] (float32 RGB).

    r · (LEVELS − 1) is the level: below 1 the map's level 0 (bilinear, a mirror) blended
    with the first prefiltered level, above it the prefiltered levels (trilinear)."""
    u, v = _equirect_uv(rx, ry, rz, turn)
    r = min(max(roughness, _F0), _F1) if np.isfinite(roughness) else _F1
    lod = r * np.float32(LEVELS - 1)
    if lod >= _F1:
        c = _trilinear(
            pre_texels, pre_offsets, pre_widths, pre_heights, lod - _F1, u, v, REPEAT, CLAMP
        )
        return c[0], c[1], c[2]
    w, base, wf, hf = _level(env_offsets, env_widths, env_heights, 0)
    lo = _bilinear_at(env_texels, w, base, wf, hf, u, v, REPEAT, CLAMP, False)
    if not lod > 0:
        return lo[0], lo[1], lo[2]
    w, base, wf, hf = _level(pre_offsets, pre_widths, pre_heights, 0)
    hi = _bilinear_at(pre_texels, w, base, wf, hf, u, v, REPEAT, CLAMP, False)
    return _lerp(lo[0], hi[0], lod), _lerp(lo[1], hi[1], lod), _lerp(lo[2], hi[2], lod)


@njit(cache=True, inline="always")
def split_sum(lut, n_dot_v, roughness):
    """(A, B) of the split-sum table at (N·V, roughness), bilinear, clamped (float32)."""
    size = lut.shape[0]
    last = np.float32(size - 1)
    x = min(max(n_dot_v * last, _F0), last)
    y = min(max(roughness * last, _F0), last)
    x = x if np.isfinite(x) else _F0
    y = y if np.isfinite(y) else last
    x0 = min(np.int64(x), size - 2)
    y0 = min(np.int64(y), size - 2)
    fx = x - np.float32(x0)
    fy = y - np.float32(y0)
    a = _lerp(
        _lerp(lut[y0, x0, 0], lut[y0, x0 + 1, 0], fx),
        _lerp(lut[y0 + 1, x0, 0], lut[y0 + 1, x0 + 1, 0], fx),
        fy,
    )
    b = _lerp(
        _lerp(lut[y0, x0, 1], lut[y0, x0 + 1, 1], fx),
        _lerp(lut[y0 + 1, x0, 1], lut[y0 + 1, x0 + 1, 1], fx),
        fy,
    )
    return a, b


@njit(cache=True, inline="always")
def ibl_specular(
    env_texels, env_offsets, env_widths, env_heights,
    pre_texels, pre_offsets, pre_widths, pre_heights, turn,
    nx, ny, nz, vx, vy, vz, roughness, a, b, f00, f01, f02, f90,
):  # fmt: skip  # noqa: ANN001
    """The specular image-based light at one point: prefiltered L(R, r) × (F0 A + F90 B).

    Args:
        env_*: the map's pyramid (level 0 read); pre_*: the prefiltered levels
            (``ibl.IBLTables.prefiltered``); turn: rotation ÷ 360.
        nx … vz: the unit normal (facing the viewer) and the unit direction to the eye.
        roughness: perceptual roughness in [0, 1] (not clamped to pbr_kernels.MIN_ROUGHNESS:
            the prefiltered chain has a mirror level).
        a, b: :func:`split_sum` at (N·V, roughness).
        f00, f01, f02, f90: F0 per channel and F90 (pbr_kernels' conventions).
    Returns:
        (r, g, b) float32 radiance.
    """
    two = np.float32(2.0) * (nx * vx + ny * vy + nz * vz)
    l0, l1, l2 = prefiltered_radiance(
        env_texels, env_offsets, env_widths, env_heights,
        pre_texels, pre_offsets, pre_widths, pre_heights, turn,
        two * nx - vx, two * ny - vy, two * nz - vz, roughness,
    )  # fmt: skip
    fb = f90 * b
    return l0 * (f00 * a + fb), l1 * (f01 * a + fb), l2 * (f02 * a + fb)


@njit(cache=True, parallel=True)
def prefilter_kernel(
    env_texels, env_offsets, env_widths, env_heights, roughness, samples, width, height, out
):  # noqa: ANN001
    """One prefiltered level: the map convolved with the GGX lobe of ``roughness`` about each
    texel's direction (N = V = R), weighted by N·L (Karis 2013), by ``samples`` Hammersley
    half vectors, each read from the map's box pyramid at the level whose texels cover the
    sample's share of the lobe's solid angle (λ = ½ log2(Ω_s / Ω_p), Colbert and Křivánek
    2007, without their +1 bias: it blurred a smooth map's level by 1-4 % more than the GGX
    integral; few samples, little noise).

    Args:
        env_texels, env_offsets, env_widths, env_heights: the map's mip pyramid.
        roughness: perceptual roughness (α = r²), > 0.
        samples: half vectors per texel.
        width, height: the level's size.
        out: (height × width, 4) float32, written (alpha 1).
    """
    alpha = roughness * roughness
    alpha2 = alpha * alpha
    w0 = float(env_widths[0])
    h0 = float(env_heights[0])
    texel_omega = (2.0 * _PI / w0) * (_PI / h0)
    min_sin = np.sin(_PI / (2.0 * h0))
    # the half vectors (tangent frame), their N·L and ½ log2(Ω_s), once for all texels
    table = np.empty((samples, 5))
    kept = 0
    for s in range(samples):
        xi1, xi2 = _hammersley(s, samples)
        hx, hy, hz = _ggx_half_vector(xi1, xi2, alpha2)
        n_dot_l = 2.0 * hz * hz - 1.0
        if not n_dot_l > 0:
            continue
        d = hz * hz * (alpha2 - 1.0) + 1.0
        pdf = alpha2 / (_PI * d * d) * 0.25  # D (N·H) / (4 V·H), V·H = N·H
        table[kept, 0] = hx
        table[kept, 1] = hy
        table[kept, 2] = hz
        table[kept, 3] = n_dot_l
        table[kept, 4] = 0.5 * np.log2(1.0 / (samples * pdf))
        kept += 1
    for j in prange(height):
        for i in range(width):
            nx, ny, nz = _equirect_direction((i + 0.5) / width, (j + 0.5) / height)
            # a tangent frame about N
            if abs(ny) < 0.999:
                tx, ty, tz = nz, 0.0, -nx  # (0, 1, 0) × N
            else:
                tx, ty, tz = 0.0, -nz, ny  # (1, 0, 0) × N
            t_len = np.sqrt(tx * tx + ty * ty + tz * tz)
            tx, ty, tz = tx / t_len, ty / t_len, tz / t_len
            bx = ny * tz - nz * ty
            by = nz * tx - nx * tz
            bz = nx * ty - ny * tx
            r = g = b = 0.0
            weight = 0.0
            for s in range(kept):
                hx, hy, hz = table[s, 0], table[s, 1], table[s, 2]
                two_h = 2.0 * hz
                lx = two_h * (tx * hx + bx * hy + nx * hz) - nx
                ly = two_h * (ty * hx + by * hy + ny * hz) - ny
                lz = two_h * (tz * hx + bz * hy + nz * hz) - nz
                omega_p = texel_omega * max(np.sqrt(max(1.0 - ly * ly, 0.0)), min_sin)
                lod = np.float32(max(table[s, 4] - 0.5 * np.log2(omega_p), 0.0))
                u, v = _equirect_uv(np.float32(lx), np.float32(ly), np.float32(lz), _F0)
                c = _trilinear(env_texels, env_offsets, env_widths, env_heights, lod, u, v,
                               REPEAT, CLAMP)  # fmt: skip
                n_dot_l = table[s, 3]
                r += c[0] * n_dot_l
                g += c[1] * n_dot_l
                b += c[2] * n_dot_l
                weight += n_dot_l
            t = j * width + i
            out[t, 0] = r / weight
            out[t, 1] = g / weight
            out[t, 2] = b / weight
            out[t, 3] = 1.0


@njit(cache=True, parallel=True)
def split_sum_kernel(size, samples, out):
    """The split-sum table (Karis 2013): for roughness r_j = j/(size − 1) and N·V = μ_i =
    max(i/(size − 1), 10⁻³), A = ∫ (1 − F_c) D Vis (N·L) dω and B = ∫ F_c D Vis (N·L) dω over the
    hemisphere, F_c = (1 − V·H)⁵, by ``samples`` GGX-importance-sampled half vectors, so that
    a white light's specular albedo is F0·A + F90·B.

    Args:
        out: (size, size, 2) float32, written: [j, i] = (A, B).
    """
    for j in prange(size):
        rough = j / (size - 1)
        alpha = rough * rough
        alpha2 = alpha * alpha
        for i in range(size):
            mu = max(i / (size - 1), _LUT_MIN_N_DOT_V)
            vx, vz = np.sqrt(1.0 - mu * mu), mu  # V in the plane y = 0, N = +z
            a = 0.0
            b = 0.0
            for s in range(samples):
                xi1, xi2 = _hammersley(s, samples)
                hx, hy, hz = _ggx_half_vector(xi1, xi2, alpha2)
                v_dot_h = vx * hx + vz * hz
                lz = 2.0 * v_dot_h * hz - vz
                if not (lz > 0 and v_dot_h > 0):
                    continue
                vis = smith_visibility(np.float32(alpha2), np.float32(lz), np.float32(mu))
                g_vis = vis * 4.0 * lz * v_dot_h / hz
                fc = (1.0 - v_dot_h) ** 5
                a += (1.0 - fc) * g_vis
                b += fc * g_vis
            out[j, i, 0] = a / samples
            out[j, i, 1] = b / samples


@njit(cache=True, inline="always")
def ibl_light(
    ibl_sh, ibl_rot, ibl_texels, ibl_offsets, ibl_widths, ibl_heights, ibl_turn,
    pre_texels, pre_offsets, pre_widths, pre_heights, lut,
    nx, ny, nz, vx, vy, vz, roughness, f00, f01, f02, f90, cd0, cd1, cd2,
):  # fmt: skip  # noqa: ANN001
    """The environment's light on a PBR surface point (before occlusion and intensity):
    c_diff E(N)/π (1 − F0 A − F90 B) + L_r(R) (F0 A + F90 B), per channel (float32).

    Args:
        ibl_*, pre_*, lut: ``ibl.ibl_kernel_args`` (less the intensity).
        nx … vz: unit normal (facing the viewer) and direction to the eye.
        roughness: perceptual, clamped here to [0, 1] (no MIN_ROUGHNESS: a mirror level).
        f00, f01, f02, f90: F0 per channel and F90; cd0, cd1, cd2: c_diff.
    """
    r = min(max(roughness, _F0), _F1) if np.isfinite(roughness) else _F1
    a, b = split_sum(lut, max(nx * vx + ny * vy + nz * vz, _F0), r)
    s0, s1, s2 = ibl_specular(
        ibl_texels, ibl_offsets, ibl_widths, ibl_heights,
        pre_texels, pre_offsets, pre_widths, pre_heights, ibl_turn,
        nx, ny, nz, vx, vy, vz, r, a, b, f00, f01, f02, f90,
    )  # fmt: skip
    i0, i1, i2 = ibl_diffuse(ibl_sh, ibl_rot[0], ibl_rot[1], nx, ny, nz)
    fb = f90 * b
    return (
        cd0 * i0 * (_F1 - (f00 * a + fb)) + s0,
        cd1 * i1 * (_F1 - (f01 * a + fb)) + s1,
        cd2 * i2 * (_F1 - (f02 * a + fb)) + s2,
    )


IBL_POINTS_CHUNK = 1024
"""Points one call of :func:`_ibl_light_points` lights (the parallel kernel's unit of work)."""


@njit(cache=True, parallel=True)
def ibl_light_kernel(
    normals, view_dirs, roughness, f0, f90, c_diff, scale,
    ibl_sh, ibl_rot, ibl_texels, ibl_offsets, ibl_widths, ibl_heights, ibl_turn,
    ibl_intensity, pre_texels, pre_offsets, pre_widths, pre_heights, lut, out,
):  # fmt: skip  # noqa: ANN001
    """:func:`ibl_light` × ``scale`` × intensity at N points (the stage-by-stage modes).

    Args:
        normals: (3, N) float32 unit normals; view_dirs: (3, N) or (3, 1) (orthographic: one
            for all) unit directions to the eye; roughness, f90, scale (occlusion): (N,);
            f0, c_diff: (3, N) float32.
        ibl_* … lut: ``ibl.ibl_kernel_args``.
        out: (3, N) float32, written.
    """
    n = normals.shape[1]
    for c in prange((n + IBL_POINTS_CHUNK - 1) // IBL_POINTS_CHUNK):
        start = np.int64(c) * IBL_POINTS_CHUNK
        _ibl_light_points(
            start, min(n, start + IBL_POINTS_CHUNK),
            normals, view_dirs, roughness, f0, f90, c_diff, scale,
            ibl_sh, ibl_rot, ibl_texels, ibl_offsets, ibl_widths, ibl_heights, ibl_turn,
            ibl_intensity, pre_texels, pre_offsets, pre_widths, pre_heights, lut, out,
        )  # fmt: skip


@njit(cache=True, _nrt=False)
def _ibl_light_points(
    start, stop, normals, view_dirs, roughness, f0, f90, c_diff, scale,
    ibl_sh, ibl_rot, ibl_texels, ibl_offsets, ibl_widths, ibl_heights, ibl_turn,
    ibl_intensity, pre_texels, pre_offsets, pre_widths, pre_heights, lut, out,
):  # fmt: skip  # noqa: ANN001, ANN202
    """Points [start, stop) of :func:`ibl_light_kernel`. A plain function that the kernel's
    ``prange`` loop and its serial twin both call: numba's parfor passes do not run over the
    inlined helpers, and the body compiles once, not once per twin (13 -> 8 s). Compiled
    without numba's runtime: it makes no array, and reference counts on the arrays passed to
    the inlined helpers would cost (renderer.kernels.KernelTwins)."""
    step = 0 if view_dirs.shape[1] == 1 else 1
    for k in range(start, stop):
        j = k * step
        c0, c1, c2 = ibl_light(
            ibl_sh, ibl_rot, ibl_texels, ibl_offsets, ibl_widths, ibl_heights, ibl_turn,
            pre_texels, pre_offsets, pre_widths, pre_heights, lut,
            normals[0, k], normals[1, k], normals[2, k],
            view_dirs[0, j], view_dirs[1, j], view_dirs[2, j],
            roughness[k], f0[0, k], f0[1, k], f0[2, k], f90[k],
            c_diff[0, k], c_diff[1, k], c_diff[2, k],
        )  # fmt: skip
        s = scale[k] * ibl_intensity
        out[0, k] = c0 * s
        out[1, k] = c1 * s
        out[2, k] = c2 * s


# a serial twin for one-thread renders (renderer.kernels) of the per-point kernel only: the
# table kernels run once per environment, in parallel on whatever threads the process has
_TWINS = {"ibl_light_kernel": ibl_light_kernel}
with_serial_twins(_TWINS)
ibl_light_kernel = _TWINS["ibl_light_kernel"]

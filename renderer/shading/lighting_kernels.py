"""Compiled kernel of the Phong / Blinn–Phong light sums (numba): the float32 expressions of
renderer.shading.lighting per point, in parallel over points; the sums agree with the
reference within float32 rounding. :func:`light_weights` (one light at one point) is shared
with the fused shading kernel (renderer.shading.fused_kernels)."""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from renderer.kernel_math import power
from renderer.kernels import with_serial_twins
from renderer.shading.pbr_kernels import pbr_direct

DIRECTIONAL, POINT, SPOT = 0, 1, 2
FLT_MIN = np.float32(np.finfo(np.float32).tiny)
"""The smallest normal float32 (2^-126)."""
LIGHT_FIELDS = 13
"""Columns of a packed light: kind, radiance (3), position (3), direction (3), range (0 for
none), cos_outer, cone scale."""


@njit(cache=True, inline="always")
def light_row(lights, i):
    """Light i's packed row as the scalars :func:`incidence_at` takes: kind (int), position
    (3) and direction (3) float32, has a range (bool), range, cos_outer, cone scale float32."""
    return (
        int(lights[i, 0]),
        np.float32(lights[i, 4]),
        np.float32(lights[i, 5]),
        np.float32(lights[i, 6]),
        np.float32(lights[i, 7]),
        np.float32(lights[i, 8]),
        np.float32(lights[i, 9]),
        lights[i, 10] > 0,
        np.float32(lights[i, 10]),
        np.float32(lights[i, 11]),
        np.float32(lights[i, 12]),
    )


@njit(cache=True, inline="always")
def incidence_at(kind, qx, qy, qz, dx, dy, dz, has_range, rng, cos_outer, cone_scale, px, py, pz):
    """:func:`light_incidence` of a light given as :func:`light_row`'s scalars (a block pass
    reads the row once, outside its loop over pixels; inside, the kind is a branch on a
    loop-invariant value, the range window and the cone selects of exact factors of 1)."""
    one = np.float32(1.0)
    zero = np.float32(0.0)
    weight = one
    if kind == DIRECTIONAL:
        lx, ly, lz = -dx, -dy, -dz
    else:
        lx = qx - px
        ly = qy - py
        lz = qz - pz
        dist2 = max(lx * lx + ly * ly + lz * lz, np.float32(1e-12))
        inv_dist = one / np.sqrt(dist2)
        lx, ly, lz = lx * inv_dist, ly * inv_dist, lz * inv_dist
        weight = inv_dist * inv_dist
        if has_range:
            ratio = dist2 * inv_dist / rng
            window = min(max(one - ratio**4, zero), one)
            weight = weight * window * window
        if kind == SPOT:
            cd = -(lx * dx + ly * dy + lz * dz)
            cone = (cd - cos_outer) * cone_scale
            cone = min(max(cone, zero), one)
            weight = weight * cone * cone
    return lx, ly, lz, weight


@njit(cache=True, inline="always")
def light_incidence(lights, i, px, py, pz):
    """Light i at one point: the unit vector L towards it and its weight w (1 / d² and the
    range window for point and spot lights, the cone falloff for spots; 1 for directional
    lights). Float32 as renderer.shading.lighting.

    Returns:
        (lx, ly, lz, w) float32.
    """
    kind, qx, qy, qz, dx, dy, dz, has_range, rng, cos_outer, cone_scale = light_row(lights, i)
    return incidence_at(
        kind, qx, qy, qz, dx, dy, dz, has_range, rng, cos_outer, cone_scale, px, py, pz
    )


@njit(cache=True, inline="always")
def lobe_cosine(blinn, nx, ny, nz, vx, vy, vz, lx, ly, lz, n_dot_l):
    """The specular lobe's cosine: V·R, R = 2 (N·L) N − L (Phong), or N·H, H = (V + L) / |V + L|
    (Blinn–Phong); float32 as renderer.shading.lighting."""
    if blinn:
        hx, hy, hz = vx + lx, vy + ly, vz + lz
        inv_h = np.float32(1.0) / np.sqrt(max(hx * hx + hy * hy + hz * hz, np.float32(1e-20)))
        return (nx * hx + ny * hy + nz * hz) * inv_h
    two = np.float32(2.0) * n_dot_l
    return vx * (two * nx - lx) + vy * (two * ny - ly) + vz * (two * nz - lz)


@njit(cache=True, inline="always")
def light_weights(lights, i, px, py, pz, nx, ny, nz, vx, vy, vz, exponent, blinn, shade):
    """Light i's (diffuse, specular) weights at one point: max(N·L, 0) S_i w and
    max(V·R, 0)^n S_i w (0 where N·L ≤ 0; Blinn–Phong: N·H), w the distance and cone falloff,
    ``shade`` the shadow factor S_i. Float32 as renderer.shading.lighting."""
    zero = np.float32(0.0)
    lx, ly, lz, weight = light_incidence(lights, i, px, py, pz)
    n_dot_l = nx * lx + ny * ly + nz * lz
    spec_dot = lobe_cosine(blinn, nx, ny, nz, vx, vy, vz, lx, ly, lz, n_dot_l)
    lit = max(n_dot_l, zero)
    base = max(spec_dot, zero)
    # 0^n = 0 for n > 0 exactly: the call to powf (and the spill of every live register
    # around it) only where the lobe is lit; NaN n and n ≤ 0 still take powf's answer.
    spec = zero
    if n_dot_l > 0 and (base > zero or not exponent > zero):
        spec = base**exponent
        # A subnormal lobe (< 2^-126, the fringe of every highlight) is flushed to 0: each
        # multiply that reads a subnormal takes a microcode assist (~150 cycles), for a
        # term 1e-38 of the colour.
        if spec < FLT_MIN:
            spec = zero
    weight = weight * shade
    return lit * weight, spec * weight


@njit(cache=True, inline="always")
def _light_block_pass(
    kind, blinn, row, r0, r1, r2, m, f, px, py, pz, nx, ny, nz, vx, vy, vz, exponent, shade,
    dif0, dif1, dif2, spe0, spe1, spe2,
):  # fmt: skip  # noqa: ANN001
    """:func:`light_block`'s loop for one kind of light (the caller's branch on it dominates
    the loop, so the loop body has none of its own; ``blinn`` is a loop-invariant select: a
    copy of the loop per (kind, blinn) pair measured no faster and took 60 s more CPU to
    compile). ``row``: :func:`light_row`'s tuple. (At most 30 arguments: CPython passes a
    longer call as ``*args``, which numba does not inline.)"""
    zero = np.float32(0.0)
    _, qx, qy, qz, dx, dy, dz, has_range, rng, cos_outer, cone_scale = row
    for p in range(m):
        lx, ly, lz, weight = incidence_at(
            kind, qx, qy, qz, dx, dy, dz, has_range, rng, cos_outer, cone_scale,
            f[px + p], f[py + p], f[pz + p],
        )  # fmt: skip
        x, y, z = f[nx + p], f[ny + p], f[nz + p]
        n_dot_l = x * lx + y * ly + z * lz
        spec_dot = lobe_cosine(blinn, x, y, z, f[vx + p], f[vy + p], f[vz + p], lx, ly, lz, n_dot_l)
        lit = max(n_dot_l, zero)
        lobe = power(max(spec_dot, zero), f[exponent + p])
        # flushed below 2^-126 as light_weights does, in float64 (a subnormal float32 result
        # of the conversion would take the microcode assist the flush avoids)
        lobe = 0.0 if lobe < FLT_MIN else lobe
        spec = np.float32(lobe) if n_dot_l > 0 else zero
        weight = weight * f[shade + p]
        lit = lit * weight
        spec = spec * weight
        f[dif0 + p] += lit * r0
        f[dif1 + p] += lit * r1
        f[dif2 + p] += lit * r2
        f[spe0 + p] += spec * r0
        f[spe1 + p] += spec * r1
        f[spe2 + p] += spec * r2


@njit(cache=True, inline="always")
def light_block(
    lights, i, blinn, m, f, px, py, pz, nx, ny, nz, vx, vy, vz, exponent, shade,
    dif0, dif1, dif2, spe0, spe1, spe2,
):  # fmt: skip  # noqa: ANN001
    """Adds light i's diffuse and specular terms (:func:`light_weights` times its radiance, per
    channel) at the first m points of a block to its sums: ``f`` a flat float32 scratch array,
    the other arguments the offsets in it of the (≥ m,) rows of the points P, unit normals N
    facing the viewer, unit view directions V, exponents n and shadow factors (read) and of
    the sums dif0..2 and spe0..2 (added to). One branch-free loop that LLVM vectorizes (the
    lobe by kernel_math.power instead of powf: the same results within a few float32 ulps);
    one array at constant offsets (the caller's constants, inlined), so that the vectorizer
    proves the rows apart without run-time alias checks (and no views: a view costs two
    atomic reference count updates)."""
    row = light_row(lights, i)
    kind = row[0]
    r0 = np.float32(lights[i, 1])
    r1 = np.float32(lights[i, 2])
    r2 = np.float32(lights[i, 3])
    if kind == DIRECTIONAL:
        _light_block_pass(
            DIRECTIONAL, blinn, row, r0, r1, r2, m, f, px, py, pz, nx, ny, nz, vx, vy, vz,
            exponent, shade, dif0, dif1, dif2, spe0, spe1, spe2,
        )  # fmt: skip
    else:
        _light_block_pass(
            kind, blinn, row, r0, r1, r2, m, f, px, py, pz, nx, ny, nz, vx, vy, vz,
            exponent, shade, dif0, dif1, dif2, spe0, spe1, spe2,
        )  # fmt: skip


@njit(cache=True, parallel=True)
def light_sums_kernel(
    points, normals, view_dirs, lights, shininess, blinn, shadow, diffuse, specular
):  # noqa: ANN001
    """Σ over lights of the diffuse and specular terms at N points (see renderer.lighting).

    Args:
        points, normals, view_dirs: (3, N) float32 (view_dirs may have N = 1: one direction
            for every point, the orthographic case).
        lights: (L, LIGHT_FIELDS) float64 packed lights.
        shininess: (N,) float32 Phong exponents (or (1,) for all).
        blinn: Blinn–Phong (N·H) instead of Phong (V·R).
        shadow: (L, N) float32 visibility per light, or (0, 0) for none.
        diffuse, specular: (3, N) float32, written.
    """
    n = points.shape[1]
    view_step = 0 if view_dirs.shape[1] == 1 else 1
    exponent_step = 0 if shininess.shape[0] == 1 else 1
    has_shadow = shadow.shape[0] > 0
    zero = np.float32(0.0)
    for k in prange(n):
        nx, ny, nz = normals[0, k], normals[1, k], normals[2, k]
        px, py, pz = points[0, k], points[1, k], points[2, k]
        v = k * view_step
        vx, vy, vz = view_dirs[0, v], view_dirs[1, v], view_dirs[2, v]
        exponent = shininess[k * exponent_step]
        d0 = d1 = d2 = s0 = s1 = s2 = zero
        for i in range(lights.shape[0]):
            shade = shadow[i, k] if has_shadow else np.float32(1.0)
            lit, spec = light_weights(
                lights, i, px, py, pz, nx, ny, nz, vx, vy, vz, exponent, blinn, shade
            )
            r0 = np.float32(lights[i, 1])
            r1 = np.float32(lights[i, 2])
            r2 = np.float32(lights[i, 3])
            d0 += lit * r0
            d1 += lit * r1
            d2 += lit * r2
            s0 += spec * r0
            s1 += spec * r1
            s2 += spec * r2
        diffuse[0, k], diffuse[1, k], diffuse[2, k] = d0, d1, d2
        specular[0, k], specular[1, k], specular[2, k] = s0, s1, s2


@njit(cache=True, inline="always")
def pbr_light(lights, i, px, py, pz, nx, ny, nz, vx, vy, vz, f00, f01, f02, f90, alpha2, shade):
    """Light i's PBR terms at one point (pbr_kernels.pbr_direct: the diffuse (1 − F) N·L / π
    and the specular F D Vis N·L per channel), times its weight w and the shadow factor S_i;
    the caller multiplies by the radiance (and the diffuse by c_diff)."""
    lx, ly, lz, weight = light_incidence(lights, i, px, py, pz)
    d0, d1, d2, s0, s1, s2 = pbr_direct(
        nx, ny, nz, vx, vy, vz, lx, ly, lz, f00, f01, f02, f90, alpha2
    )
    w = weight * shade
    return d0 * w, d1 * w, d2 * w, s0 * w, s1 * w, s2 * w


@njit(cache=True, parallel=True)
def pbr_light_sums_kernel(
    points, normals, view_dirs, lights, f0, f90, alpha2, shadow, diffuse, specular
):  # noqa: ANN001
    """The PBR light sums at N points: diffuse Σ (1 − F) N·L / π S E and specular
    Σ F D Vis N·L S E per channel (E the radiance), for combine() with K_D = c_diff, K_S = 1.

    Args:
        points, normals, view_dirs: (3, N) float32 (view_dirs may have N = 1).
        lights: (L, LIGHT_FIELDS) float64 packed lights.
        f0: (3, N) float32 F0; f90: (N,) float32; alpha2: (N,) float32 α².
        shadow: (L, N) float32 visibility per light, or (0, 0) for none.
        diffuse, specular: (3, N) float32, written.
    """
    n = points.shape[1]
    view_step = 0 if view_dirs.shape[1] == 1 else 1
    has_shadow = shadow.shape[0] > 0
    zero = np.float32(0.0)
    for k in prange(n):
        nx, ny, nz = normals[0, k], normals[1, k], normals[2, k]
        px, py, pz = points[0, k], points[1, k], points[2, k]
        v = k * view_step
        vx, vy, vz = view_dirs[0, v], view_dirs[1, v], view_dirs[2, v]
        d0 = d1 = d2 = s0 = s1 = s2 = zero
        for i in range(lights.shape[0]):
            shade = shadow[i, k] if has_shadow else np.float32(1.0)
            a0, a1, a2, b0, b1, b2 = pbr_light(
                lights, i, px, py, pz, nx, ny, nz, vx, vy, vz,
                f0[0, k], f0[1, k], f0[2, k], f90[k], alpha2[k], shade,
            )  # fmt: skip
            r0 = np.float32(lights[i, 1])
            r1 = np.float32(lights[i, 2])
            r2 = np.float32(lights[i, 3])
            d0 += a0 * r0
            d1 += a1 * r1
            d2 += a2 * r2
            s0 += b0 * r0
            s1 += b1 * r1
            s2 += b2 * r2
        diffuse[0, k], diffuse[1, k], diffuse[2, k] = d0, d1, d2
        specular[0, k], specular[1, k], specular[2, k] = s0, s1, s2


with_serial_twins(globals())  # serial twins for one-thread renders (renderer.kernels)

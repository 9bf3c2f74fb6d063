"""The fused shading kernel (numba): one pass per visible pixel from the visibility buffer to
its final colour, in place of the stage kernels and the (C, K) arrays between them.

Per block of :data:`BLOCK` pixels (blocks in ``prange``, scrambled as the texture kernel's so
that the threads' shares each cover the whole frame):

1. every texture slot's uv (and screen-space derivatives) is interpolated from the triangle's
   vertices and transformed (KHR_texture_transform) into small per-block scratch arrays, per
   :data:`UV_SUB` pixels in passes: a scalar one gathers the corners' uvs and the weights into
   scratch rows (one float32 array at constant offsets), a vectorized one interpolates;
2. each slot is sampled for the block by the texture kernel's own filter loops
   (:mod:`renderer.textures.sampling_kernels` ``_block_*``: the same code, the same results),
   the block's pixels grouped by texture reference;
3. per sub-block of :data:`SUB` pixels, in passes over per-block scratch rows (one float32
   array, :data:`FIELDS` rows at constant offsets): (a) the normal and position interpolated
   (gathers); (b) the normal normalized and turned to the viewer, the view direction (a
   vectorized loop); (c) per pixel, the vertex colour, the base colour and every map applied
   to it, the normal map, the Phong terms (:mod:`renderer.shading.phong`, compiled as it is),
   the alpha mask and the output normal; the ``normals`` and ``unlit`` colours and the PBR
   ones (its lights per pixel) written here; (d) per light, the Phong or Blinn–Phong sums of
   the sub-block (directional, point and spot lights: one branch-free loop that LLVM
   vectorizes, :func:`renderer.shading.lighting_kernels.light_block`, the specular power by
   :func:`renderer.kernel_math.power` instead of a ``powf`` call), after a scalar pass of
   the shadow-map lookups (2 × 2 PCF) where the light has maps; (e) the colour: the terms and
   sums combined, the environment reflection, premultiplied alpha.

The per-pixel arithmetic repeats the numpy reference's float32 (and, where it promotes,
float64) operations in the same order, so the two agree to rounding (tests/test_kernels.py
compares them within 1e-5); the specular power differs from ``powf`` by a few float32 ulps.
``error_model="numpy"``: a division has no zero check (a branch that keeps a loop scalar).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from renderer.kernels import with_serial_twins
from renderer.shading import phong
from renderer.shading.ibl_kernels import ibl_light
from renderer.shading.lighting_kernels import light_block, pbr_light
from renderer.shading.pbr_kernels import alpha_squared, surface_f0
from renderer.textures.sampling_kernels import (
    ANISOTROPIC,
    BILINEAR,
    BLOCK,
    CLAMP,
    NEAREST,
    REPEAT,
    TRILINEAR,
    _block_anisotropic,
    _block_bilinear,
    _block_nearest,
    _block_summed_area,
    _block_trilinear,
    _finite,
    _normalize_coord,
    _trilinear,
)

PHONG, UNLIT, NORMALS = 0, 1, 2
"""The shading modes the kernel runs (renderer.shading.modes)."""
SLOTS = (
    "base_color",
    "alpha",
    "metallic_roughness",
    "emissive",
    "kd",
    "ks",
    "shininess",
    "occlusion",
    "normal",
    "specular",
    "specular_color",
)
"""The material texture slots the kernel samples, in its column order."""
(
    BASE_COLOR,
    ALPHA,
    METALLIC_ROUGHNESS,
    EMISSIVE,
    KD,
    KS,
    SHININESS,
    OCCLUSION,
    NORMAL,
    SPECULAR,
    SPECULAR_COLOR,
) = range(len(SLOTS))
REF_FIELDS = 13
"""Columns of a packed texture reference (float64): texture, filter, wrap_s, wrap_t, uv set,
has transform, the transform (its 2 × 2 linear part as applied to (u, v) rows, row-major, then
the shift), scale (occlusion strength, normal scale)."""
SCALE = REF_FIELDS - 1
SHADOW_FIELDS = 34
"""Columns of a packed shadow map: view (4 × 4), projection (4 × 4), perspective, normal offset
(shadows.DepthMap.normal_offset: the bias in world units per unit distance)."""

SUB = 256
"""Pixels of one pass of step 3 (a sub-block of the block): its scratch fields stay in the
first-level cache."""
(
    _NX, _NY, _NZ, _PX, _PY, _PZ, _VX, _VY, _VZ, _SHIN, _SHADE,
    _DIF0, _DIF1, _DIF2, _SPE0, _SPE1, _SPE2,
    _KD0, _KD1, _KD2, _KS0, _KS1, _KS2, _BASE0, _BASE1, _BASE2, _ALPHA,
) = (j * SUB for j in range(27))  # fmt: skip
FIELDS = 27
"""Step 3's per-pixel scratch fields (float32 rows of SUB at the offsets above): normal,
position, view direction, exponent, shadow factor, the diffuse and specular sums per
channel, K_D, K_S, K_E + K_A I_AL and alpha."""

UV_SUB = 256
"""Pixels of one pass of step 1 (its scratch rows stay in the first-level cache)."""
(
    _U0, _U1, _U2, _V0, _V1, _V2, _W1, _W2, _D0, _D1, _D2, _E0, _E1, _E2,
    _OU, _OV, _OUX, _OVX, _OUY, _OVY,
) = (j * UV_SUB for j in range(20))  # fmt: skip
UV_FIELDS = 20
"""Step 1's scratch rows (float32, UV_SUB each): the triangle's corner u and v, the
barycentric weights w1, w2 and their x and y derivatives, then the interpolated u, v and
their derivatives."""

_diffuse = njit(cache=True, inline="always")(phong.diffuse)
_specular = njit(cache=True, inline="always")(phong.specular)
_shininess = njit(cache=True, inline="always")(phong.shininess)
_F0 = np.float32(0.0)
_F1 = np.float32(1.0)
_SHADOW_SLACK = np.float32(1 + 1e-5)
"""shadows.shadow_factor's depth tolerance, a float32 factor as numpy applies it there."""


@njit(cache=True)
def _sample_block(
    kind, uv, dx, dy, has_d, texels, offsets, widths, heights, sat, sat_w, sat_h, ws, wt, n, out
):  # noqa: ANN001
    """Samples ``out[:n]`` at ``uv[:n]`` with filter ``kind`` (bias 0, 16 taps at most: the
    reference's defaults for material textures)."""
    bias = _F0
    if kind == NEAREST:
        _block_nearest(uv, texels, widths, heights, ws, wt, 0, n, out)
    elif kind == BILINEAR:
        _block_bilinear(uv, texels, offsets, widths, heights, ws, wt, 0, n, out)
    elif kind == TRILINEAR:
        _block_trilinear(
            uv, dx, dy, has_d, texels, offsets, widths, heights, ws, wt, bias, 0, n, out
        )
    elif kind == ANISOTROPIC:
        _block_anisotropic(
            uv, dx, dy, has_d, texels, offsets, widths, heights, ws, wt, bias, 16, 0, n, out
        )
    else:
        _block_summed_area(uv, dx, dy, has_d, sat, sat_w, sat_h, ws, wt, 0, n, out)


@njit(cache=True)
def _sample_ref(
    r, refs, uv, dx, dy, has_d, n, texels, tex_texel, tex_level, offsets, widths, heights,
    sat, tex_sat, sat_size, out,
):  # fmt: skip  # noqa: ANN001
    """Samples texture reference ``r`` at the first n pixels of the block's scratch."""
    t = np.int64(refs[r, 0])
    texture = texels[tex_texel[t] : tex_texel[t + 1]]
    lo, hi = tex_level[t], tex_level[t + 1]
    table = sat[tex_sat[t] : tex_sat[t + 1]]
    _sample_block(
        np.int64(refs[r, 1]),
        uv,
        dx,
        dy,
        has_d,
        texture,
        offsets[lo:hi],
        widths[lo:hi],
        heights[lo:hi],
        table,
        sat_size[t, 0],
        sat_size[t, 1],
        np.int64(refs[r, 2]),
        np.int64(refs[r, 3]),
        n,
        out,
    )


@njit(cache=True, inline="always")
def _lerp3(a, c, i0, i1, i2, w1, w2):
    """a0 + w1 (a1 − a0) + w2 (a2 − a0) of channel c (the reference's exact-constant form)."""
    a0 = a[c, i0]
    return a0 + w1 * (a[c, i1] - a0) + w2 * (a[c, i2] - a0)


@njit(cache=True, inline="always")
def _unit(x, y, z):
    """normalize_soa of one float32 vector (zero stays zero)."""
    length = np.sqrt(x * x + y * y + z * z)
    scale = _F1 / (length if length > 0 else _F1)
    return x * scale, y * scale, z * scale


@njit(cache=True, inline="always")
def _pick(override, default):
    """An item's override where it has one (not NaN), else the computed term; float32."""
    return np.float32(override if not np.isnan(override) else default)


@njit(cache=True, inline="always")
def _normal_mapped(nx, ny, nz, facing, tx, ty, tz, tw, r, g, b, scale):
    """surface.perturb_normal_tangent_space at one pixel (float64 as the reference), from the
    normal facing the viewer (turned back to the surface's own side and again after)."""
    if not facing:
        nx, ny, nz = -nx, -ny, -nz
    x0, y0, z0 = np.float64(nx), np.float64(ny), np.float64(nz)
    norm = np.sqrt(x0 * x0 + y0 * y0 + z0 * z0)
    norm = norm if norm > 1e-12 else 1.0
    x0, y0, z0 = x0 / norm, y0 / norm, z0 / norm
    t_dot_n = np.float64(tx) * x0 + np.float64(ty) * y0 + np.float64(tz) * z0
    ax = np.float64(tx) - x0 * t_dot_n
    ay = np.float64(ty) - y0 * t_dot_n
    az = np.float64(tz) - z0 * t_dot_n
    t_len = np.sqrt(ax * ax + ay * ay + az * az)
    if t_len > 1e-8:
        ax, ay, az = ax / t_len, ay / t_len, az / t_len
        w = -1.0 if tw < 0 else 1.0
        bx = w * (y0 * az - z0 * ay)
        by = w * (z0 * ax - x0 * az)
        bz = w * (x0 * ay - y0 * ax)
        sx = (2.0 * np.float64(r) - 1.0) * scale
        sy = (2.0 * np.float64(g) - 1.0) * scale
        sz = 2.0 * np.float64(b) - 1.0
        ox = ax * sx + bx * sy + x0 * sz
        oy = ay * sx + by * sy + y0 * sz
        oz = az * sx + bz * sy + z0 * sz
        norm = np.sqrt(ox * ox + oy * oy + oz * oz)
        norm = norm if norm > 1e-12 else 1.0
        x0, y0, z0 = ox / norm, oy / norm, oz / norm
    mx, my, mz = np.float32(x0), np.float32(y0), np.float32(z0)
    if not facing:
        return -mx, -my, -mz
    return mx, my, mz


@njit(cache=True, inline="always")
def _environment(texels, offsets, widths, heights, turn, texel_scale, nx, ny, nz, vx, vy, vz, shin):
    """texturing.add_environment's radiance at one pixel (before the intensity): the
    equirectangular map along R = 2 (N·V) N − V at the Phong lobe's level (trilinear)."""
    n_dot_v = nx * vx + ny * vy + nz * vz
    two = np.float32(2.0) * n_dot_v
    x = two * nx - vx
    y = two * ny - vy
    z = two * nz - vz
    if not (np.isfinite(x) and np.isfinite(y) and np.isfinite(z)):
        x = x if np.isfinite(x) else _F0
        y = y if np.isfinite(y) else _F0
        z = z if np.isfinite(z) else _F0
    # environment.roughness_lod of phong.roughness_for_shininess
    rough = (np.float32(2.0) / (max(shin, _F0) + np.float32(2.0))) ** np.float32(0.25)
    rough = rough if np.isfinite(rough) else _F1
    rough = min(max(rough, _F0), _F1)
    lobe = np.float32(0.83) * rough * rough
    lod = np.log2(max(texel_scale * lobe, _F1))
    # environment.direction_to_equirect
    norm = np.sqrt(x * x + y * y + z * z)
    cos_polar = y / norm if norm > 0 else _F1
    u = np.arctan2(x, -z) * np.float32(1.0 / (2.0 * np.pi)) + (np.float32(0.5) + turn)
    v = np.arccos(min(max(cos_polar, -_F1), _F1)) * np.float32(1.0 / np.pi)
    un = _normalize_coord(_finite(u), REPEAT)
    vn = _normalize_coord(_finite(v), CLAMP)
    c = _trilinear(texels, offsets, widths, heights, lod, un, vn, REPEAT, CLAMP)
    return c[0], c[1], c[2]


@njit(cache=True, inline="always")
def _shadow(maps, depths, first, count, px, py, pz, nx, ny, nz):
    """shadows.shadow_factor at one point (float64 as the reference): the first of the
    light's ``count`` maps the point projects into, 2 × 2 PCF; 1 outside every map."""
    size = depths.shape[1]
    for j in range(first, first + count):
        m = maps[j]
        perspective = m[32] > 0
        if perspective:
            cz = m[8] * px + m[9] * py + m[10] * pz + m[11]
            dist = max(-cz, 1e-12)
        else:
            dist = 1.0
        offset = m[33] * dist
        qx = px + nx * offset
        qy = py + ny * offset
        qz = pz + nz * offset
        vx = m[0] * qx + m[1] * qy + m[2] * qz + m[3]
        vy = m[4] * qx + m[5] * qy + m[6] * qz + m[7]
        vz = m[8] * qx + m[9] * qy + m[10] * qz + m[11]
        cx = m[16] * vx + m[17] * vy + m[18] * vz + m[19]
        cy = m[20] * vx + m[21] * vy + m[22] * vz + m[23]
        w = m[28] * vx + m[29] * vy + m[30] * vz + m[31]
        if not w > 0:
            continue
        x = cx / w
        y = cy / w
        if not (abs(x) <= 1 and abs(y) <= 1):
            continue
        depth = -vz
        fx = (x + 1) * 0.5 * size - 0.5
        fy = (1 - y) * 0.5 * size - 0.5
        x0 = np.floor(fx)
        y0 = np.floor(fy)
        tx = fx - x0
        ty = fy - y0
        xi0 = min(max(np.int64(x0), 0), size - 1)
        xi1 = min(max(np.int64(x0) + 1, 0), size - 1)
        yi0 = min(max(np.int64(y0), 0), size - 1)
        yi1 = min(max(np.int64(y0) + 1, 0), size - 1)
        d = depths[j]
        total = 0.0
        if depth <= d[yi0, xi0] * _SHADOW_SLACK:
            total += (1 - tx) * (1 - ty)
        if depth <= d[yi0, xi1] * _SHADOW_SLACK:
            total += tx * (1 - ty)
        if depth <= d[yi1, xi0] * _SHADOW_SLACK:
            total += (1 - tx) * ty
        if depth <= d[yi1, xi1] * _SHADOW_SLACK:
            total += tx * ty
        return np.float32(total)
    return _F1


@njit(cache=True, error_model="numpy")
def _transform_uv(uvw, refs, r, q0, q1, has_d):  # noqa: ANN001
    """Texture reference r's transform applied to step 1's interpolated uv (and derivatives)
    of scratch pixels q0 … q1 − 1: (u, v) → (u l00 + v l10 + s0, u l01 + v l11 + s1)."""
    l00, l01 = np.float32(refs[r, 6]), np.float32(refs[r, 7])
    l10, l11 = np.float32(refs[r, 8]), np.float32(refs[r, 9])
    s0, s1 = np.float32(refs[r, 10]), np.float32(refs[r, 11])
    for q in range(q0, q1):
        u, v = uvw[_OU + q], uvw[_OV + q]
        uvw[_OU + q] = u * l00 + v * l10 + s0
        uvw[_OV + q] = u * l01 + v * l11 + s1
    if has_d:
        for q in range(q0, q1):
            ux, vx = uvw[_OUX + q], uvw[_OVX + q]
            uy, vy = uvw[_OUY + q], uvw[_OVY + q]
            uvw[_OUX + q], uvw[_OVX + q] = ux * l00 + vx * l10, ux * l01 + vx * l11
            uvw[_OUY + q], uvw[_OVY + q] = uy * l00 + vy * l10, uy * l01 + vy * l11


@njit(cache=True, error_model="numpy")
def _shade_block(
    q, mode, triangle, bary, dbary_dx, dbary_dy, front, faces, face_item,
    positions, normals, colors, has_colors, uvs, tangents,
    base, metallic, roughness, emissive, ka_o, kd_o, ks_o, ke_o, shininess_o, blend, unlit,
    mask_cutoff, item_terms, pbr, ior_f0, spec_w, spec_c, has_mask, mapped, item_ref, active,
    slot_col, refs,
    texels, tex_texel, tex_level, offsets, widths, heights, sat, tex_sat, sat_size,
    eye, back, orthographic, lights, blinn, ambient,
    shadow_maps, shadow_depths, light_maps,
    env_texels, env_offsets, env_widths, env_heights, env_turn, env_intensity, env_texel_scale,
    ibl_sh, ibl_rot, ibl_texels, ibl_offsets, ibl_widths, ibl_heights, ibl_turn, ibl_intensity,
    pre_texels, pre_offsets, pre_widths, pre_heights, lut,
    order_step, out_rgba, out_normals, out_keep,
):  # fmt: skip  # noqa: ANN001
    """Shades block ``q`` of :func:`shade_kernel`'s pixels (its arguments). A plain function
    compiled once, which the parallel kernel and its serial twin both call: as the body of the
    ``prange`` loop it went through numba's parfor passes, which took 3 of the kernel's 4
    minutes to compile (copy propagation over the inlined helpers)."""
    n = triangle.shape[0]
    n_slots = active.shape[0]
    has_d = dbary_dx.shape[0] > 0
    has_env = env_texels.shape[0] > 0
    has_ibl = ibl_sh.shape[0] > 0
    blocks = (n + BLOCK - 1) // BLOCK
    start = ((q * order_step) % blocks) * BLOCK
    stop = min(start + BLOCK, n)
    m = stop - start
    # the scratch of step 3's passes: FIELDS rows of SUB float32, at constant offsets
    # (one array: the vectorizer proves the rows apart without run-time alias checks)
    fields = np.empty(FIELDS * SUB, np.float32)
    phong_px = np.empty(SUB, np.bool_)
    for p in range(SUB):
        fields[_SHADE + p] = _F1
    shaded = False
    # 1. uv and derivatives of every slot in use, per pixel of the block, UV_SUB pixels a
    # pass: (a) a scalar pass gathers each pixel's reference and its triangle's corner uvs
    # and weights into scratch rows, (b) a vectorized pass interpolates them, (c) the
    # texture transform (vectorized where the pixels share one reference), (d) the values
    # stored for step 2
    slot_ref = np.full((n_slots, m), -1, np.int64)
    suv = np.empty((n_slots, m, 2), np.float32)
    sdx = np.empty((n_slots, m if has_d else 0, 2), np.float32)
    sdy = np.empty((n_slots, m if has_d else 0, 2), np.float32)
    used = np.zeros(n_slots, np.bool_)
    uvw = np.empty(UV_FIELDS * UV_SUB, np.float32)
    for s in range(n_slots):
        for c0 in range(0, m, UV_SUB):
            n_uv = min(UV_SUB, m - c0)
            first = -2  # the pixels' one reference; -1: several
            for q in range(n_uv):
                k = start + c0 + q
                t = triangle[k]
                item = face_item[t]
                r = item_ref[item, active[s]] if mapped[item] else -1
                slot_ref[s, c0 + q] = r
                if r < 0:  # zeros (no denormal garbage in the vectorized pass)
                    for f in range(_U0 + q, _E2 + q + 1, UV_SUB):
                        uvw[f] = _F0
                    continue
                first = r if first == -2 or first == r else -1
                # the uv set indexed in place (a view of it per pixel cost two atomic
                # reference count updates)
                uv_set = np.int64(refs[r, 4])
                i0, i1, i2 = faces[t, 0], faces[t, 1], faces[t, 2]
                uvw[_U0 + q] = uvs[uv_set, 0, i0]
                uvw[_U1 + q] = uvs[uv_set, 0, i1]
                uvw[_U2 + q] = uvs[uv_set, 0, i2]
                uvw[_V0 + q] = uvs[uv_set, 1, i0]
                uvw[_V1 + q] = uvs[uv_set, 1, i1]
                uvw[_V2 + q] = uvs[uv_set, 1, i2]
                uvw[_W1 + q], uvw[_W2 + q] = bary[k, 1], bary[k, 2]
                if has_d:
                    uvw[_D0 + q], uvw[_D1 + q] = dbary_dx[k, 0], dbary_dx[k, 1]
                    uvw[_D2 + q], uvw[_E0 + q] = dbary_dx[k, 2], dbary_dy[k, 0]
                    uvw[_E1 + q], uvw[_E2 + q] = dbary_dy[k, 1], dbary_dy[k, 2]
            if first == -2:
                continue
            used[s] = True
            # (b) a0 + w1 (a1 − a0) + w2 (a2 − a0) as _lerp3; derivatives a0 d0 + a1 d1 + a2 d2
            for q in range(n_uv):
                w1, w2 = uvw[_W1 + q], uvw[_W2 + q]
                a0, a1, a2 = uvw[_U0 + q], uvw[_U1 + q], uvw[_U2 + q]
                b0, b1, b2 = uvw[_V0 + q], uvw[_V1 + q], uvw[_V2 + q]
                uvw[_OU + q] = a0 + w1 * (a1 - a0) + w2 * (a2 - a0)
                uvw[_OV + q] = b0 + w1 * (b1 - b0) + w2 * (b2 - b0)
            if has_d:
                for q in range(n_uv):
                    a0, a1, a2 = uvw[_U0 + q], uvw[_U1 + q], uvw[_U2 + q]
                    b0, b1, b2 = uvw[_V0 + q], uvw[_V1 + q], uvw[_V2 + q]
                    d0, d1, d2 = uvw[_D0 + q], uvw[_D1 + q], uvw[_D2 + q]
                    e0, e1, e2 = uvw[_E0 + q], uvw[_E1 + q], uvw[_E2 + q]
                    uvw[_OUX + q] = a0 * d0 + a1 * d1 + a2 * d2
                    uvw[_OVX + q] = b0 * d0 + b1 * d1 + b2 * d2
                    uvw[_OUY + q] = a0 * e0 + a1 * e1 + a2 * e2
                    uvw[_OVY + q] = b0 * e0 + b1 * e1 + b2 * e2
            # (c) KHR_texture_transform: u l00 + v l10 + shift (derivatives: no shift)
            if first >= 0:
                if refs[first, 5] > 0:
                    _transform_uv(uvw, refs, first, 0, n_uv, has_d)
            else:
                for q in range(n_uv):
                    r = slot_ref[s, c0 + q]
                    if r >= 0 and refs[r, 5] > 0:
                        _transform_uv(uvw, refs, r, q, q + 1, has_d)
            # (d)
            for q in range(n_uv):
                suv[s, c0 + q, 0] = uvw[_OU + q]
                suv[s, c0 + q, 1] = uvw[_OV + q]
            if has_d:
                for q in range(n_uv):
                    sdx[s, c0 + q, 0] = uvw[_OUX + q]
                    sdx[s, c0 + q, 1] = uvw[_OVX + q]
                    sdy[s, c0 + q, 0] = uvw[_OUY + q]
                    sdy[s, c0 + q, 1] = uvw[_OVY + q]
    # 2. each slot sampled for the block, grouped by texture reference.
    texel = np.empty((n_slots, m, 4), np.float32)
    for s in range(n_slots):
        if not used[s]:
            continue
        first = -1
        uniform = True
        for p in range(m):
            r = slot_ref[s, p]
            if first < 0:
                first = r
            elif r != first:
                uniform = False
                break
        if uniform and first >= 0:
            _sample_ref(
                first, refs, suv[s], sdx[s], sdy[s], has_d, m, texels, tex_texel,
                tex_level, offsets, widths, heights, sat, tex_sat, sat_size, texel[s],
            )  # fmt: skip
            continue
        done = slot_ref[s] < 0
        cuv = np.empty((m, 2), np.float32)
        cdx = np.empty((m if has_d else 0, 2), np.float32)
        cdy = np.empty((m if has_d else 0, 2), np.float32)
        cidx = np.empty(m, np.int64)
        cout = np.empty((m, 4), np.float32)
        for p0 in range(m):
            if done[p0]:
                continue
            r = slot_ref[s, p0]
            c = 0
            for p in range(p0, m):
                if not done[p] and slot_ref[s, p] == r:
                    done[p] = True
                    cidx[c] = p
                    cuv[c, 0] = suv[s, p, 0]
                    cuv[c, 1] = suv[s, p, 1]
                    if has_d:
                        cdx[c, 0] = sdx[s, p, 0]
                        cdx[c, 1] = sdx[s, p, 1]
                        cdy[c, 0] = sdy[s, p, 0]
                        cdy[c, 1] = sdy[s, p, 1]
                    c += 1
            _sample_ref(
                r, refs, cuv, cdx, cdy, has_d, c, texels, tex_texel, tex_level, offsets,
                widths, heights, sat, tex_sat, sat_size, cout,
            )  # fmt: skip
            for j in range(c):
                for ch in range(4):
                    texel[s, cidx[j], ch] = cout[j, ch]
    # 3. per sub-block of SUB pixels, in passes over the scratch fields: (a) gather,
    # (b) normals and view directions, (c) material, maps and the pixels that need no
    # Phong light sum, (d) per light, the light sums (vectorized), (e) the colour.
    for sub in range(0, m, SUB):
        n_sub = min(SUB, m - sub)
        k0 = start + sub
        # (a) the normal and position interpolated (gathers from the triangles' vertices)
        for p in range(n_sub):
            k = k0 + p
            t = triangle[k]
            i0, i1, i2 = faces[t, 0], faces[t, 1], faces[t, 2]
            w1, w2 = bary[k, 1], bary[k, 2]
            fields[_NX + p] = _lerp3(normals, 0, i0, i1, i2, w1, w2)
            fields[_NY + p] = _lerp3(normals, 1, i0, i1, i2, w1, w2)
            fields[_NZ + p] = _lerp3(normals, 2, i0, i1, i2, w1, w2)
            fields[_PX + p] = _lerp3(positions, 0, i0, i1, i2, w1, w2)
            fields[_PY + p] = _lerp3(positions, 1, i0, i1, i2, w1, w2)
            fields[_PZ + p] = _lerp3(positions, 2, i0, i1, i2, w1, w2)
        # (b) N normalized and turned to the viewer, V = normalize(eye − P) or −forward
        for p in range(n_sub):
            x, y, z = _unit(fields[_NX + p], fields[_NY + p], fields[_NZ + p])
            facing = front[k0 + p]
            fields[_NX + p] = x if facing else -x
            fields[_NY + p] = y if facing else -y
            fields[_NZ + p] = z if facing else -z
        if orthographic:
            for p in range(n_sub):
                fields[_VX + p] = back[0]
                fields[_VY + p] = back[1]
                fields[_VZ + p] = back[2]
        else:
            ex, ey, ez = eye[0], eye[1], eye[2]
            for p in range(n_sub):
                x, y, z = _unit(ex - fields[_PX + p], ey - fields[_PY + p], ez - fields[_PZ + p])
                fields[_VX + p] = x
                fields[_VY + p] = y
                fields[_VZ + p] = z
        # (c) per pixel: material and maps; the NORMALS and UNLIT modes, unlit and PBR
        # items written here, Phong pixels' terms left in the fields for (d) and (e)
        any_phong = False
        for p in range(n_sub):
            k = k0 + p
            bp = sub + p  # the pixel's place in the block (texel)
            phong_px[p] = False
            fields[_SHIN + p] = _F0  # a defined lobe exponent for the pixels (d) skips
            t = triangle[k]
            item = face_item[t]
            i0, i1, i2 = faces[t, 0], faces[t, 1], faces[t, 2]
            w1, w2 = bary[k, 1], bary[k, 2]
            facing = front[k]
            nx, ny, nz = fields[_NX + p], fields[_NY + p], fields[_NZ + p]
            if mode == NORMALS:
                keep = True
                if has_mask:
                    a = base[3, item]
                    if has_colors:
                        a = a * _lerp3(colors, 3, i0, i1, i2, w1, w2)
                    keep = not (a < mask_cutoff[item])
                h = np.float32(0.5)
                out_rgba[0, k] = nx * h + h
                out_rgba[1, k] = ny * h + h
                out_rgba[2, k] = nz * h + h
                out_rgba[3, k] = _F1
                out_normals[0, k], out_normals[1, k], out_normals[2, k] = nx, ny, nz
                out_keep[k] = keep
                continue
            b0, b1, b2, b3 = base[0, item], base[1, item], base[2, item], base[3, item]
            if has_colors:
                b0 = b0 * _lerp3(colors, 0, i0, i1, i2, w1, w2)
                b1 = b1 * _lerp3(colors, 1, i0, i1, i2, w1, w2)
                b2 = b2 * _lerp3(colors, 2, i0, i1, i2, w1, w2)
                b3 = b3 * _lerp3(colors, 3, i0, i1, i2, w1, w2)
            keep = True
            cutoff = mask_cutoff[item]
            if has_mask:
                keep = not (b3 < cutoff)
            mtl = metallic[item]
            rough = roughness[item]
            ke_s0 = ke_s1 = ke_s2 = kd_s0 = kd_s1 = kd_s2 = ks_s0 = ks_s1 = ks_s2 = _F1
            shin_s = ambient_s = sw_s = sc_s0 = sc_s1 = sc_s2 = _F1
            is_mapped = mapped[item]
            if is_mapped:
                if item_ref[item, BASE_COLOR] >= 0:
                    b0 = b0 * texel[slot_col[BASE_COLOR], bp, 0]
                    b1 = b1 * texel[slot_col[BASE_COLOR], bp, 1]
                    b2 = b2 * texel[slot_col[BASE_COLOR], bp, 2]
                    b3 = b3 * texel[slot_col[BASE_COLOR], bp, 3]
                if item_ref[item, ALPHA] >= 0:
                    b3 = b3 * texel[slot_col[ALPHA], bp, 0]
                if item_ref[item, METALLIC_ROUGHNESS] >= 0:
                    mtl = mtl * texel[slot_col[METALLIC_ROUGHNESS], bp, 2]
                    rough = rough * texel[slot_col[METALLIC_ROUGHNESS], bp, 1]
                if item_ref[item, EMISSIVE] >= 0:
                    ke_s0, ke_s1, ke_s2 = (
                        texel[slot_col[EMISSIVE], bp, 0],
                        texel[slot_col[EMISSIVE], bp, 1],
                        texel[slot_col[EMISSIVE], bp, 2],
                    )
                if item_ref[item, KD] >= 0:
                    kd_s0, kd_s1, kd_s2 = (
                        texel[slot_col[KD], bp, 0],
                        texel[slot_col[KD], bp, 1],
                        texel[slot_col[KD], bp, 2],
                    )
                if item_ref[item, KS] >= 0:
                    ks_s0, ks_s1, ks_s2 = (
                        texel[slot_col[KS], bp, 0],
                        texel[slot_col[KS], bp, 1],
                        texel[slot_col[KS], bp, 2],
                    )
                if item_ref[item, SHININESS] >= 0:
                    shin_s = texel[slot_col[SHININESS], bp, 0]
                if item_ref[item, SPECULAR] >= 0:
                    sw_s = texel[slot_col[SPECULAR], bp, 3]
                if item_ref[item, SPECULAR_COLOR] >= 0:
                    sc_s0, sc_s1, sc_s2 = (
                        texel[slot_col[SPECULAR_COLOR], bp, 0],
                        texel[slot_col[SPECULAR_COLOR], bp, 1],
                        texel[slot_col[SPECULAR_COLOR], bp, 2],
                    )
                r = item_ref[item, OCCLUSION]
                if r >= 0:
                    ambient_s = _F1 + np.float32(refs[r, SCALE]) * (
                        texel[slot_col[OCCLUSION], bp, 0] - _F1
                    )
                r = item_ref[item, NORMAL]
                if r >= 0:
                    tx = _lerp3(tangents, 0, i0, i1, i2, w1, w2)
                    ty = _lerp3(tangents, 1, i0, i1, i2, w1, w2)
                    tz = _lerp3(tangents, 2, i0, i1, i2, w1, w2)
                    tw = _lerp3(tangents, 3, i0, i1, i2, w1, w2)
                    if tx != 0 or ty != 0 or tz != 0:
                        c = slot_col[NORMAL]
                        nx, ny, nz = _normal_mapped(
                            nx, ny, nz, facing, tx, ty, tz, tw, texel[c, bp, 0],
                            texel[c, bp, 1], texel[c, bp, 2], refs[r, SCALE],
                        )  # fmt: skip
                        fields[_NX + p], fields[_NY + p], fields[_NZ + p] = nx, ny, nz
                if not np.isnan(cutoff):
                    keep = keep and b3 >= cutoff
            out_normals[0, k], out_normals[1, k], out_normals[2, k] = nx, ny, nz
            out_keep[k] = keep
            alpha = b3 if blend[item] else _F1
            if mode == UNLIT or unlit[item]:
                out_rgba[0, k] = b0 * alpha
                out_rgba[1, k] = b1 * alpha
                out_rgba[2, k] = b2 * alpha
                out_rgba[3, k] = alpha
                continue
            px, py, pz = fields[_PX + p], fields[_PY + p], fields[_PZ + p]
            vx, vy, vz = fields[_VX + p], fields[_VY + p], fields[_VZ + p]
            if pbr[item]:
                # README "Reflectance" (renderer.shading.pbr_kernels): K_E + Σ_i (c_diff
                # (1 − F) N·L / π + F D Vis N·L) S_i E_i + the environment's light (README
                # "Image-based lighting"; without one c_diff I_AL O), written out here (a
                # call per pixel, or an inlined helper with this many arguments, cost
                # more)
                cd0, cd1, cd2 = _diffuse(b0, mtl), _diffuse(b1, mtl), _diffuse(b2, mtl)
                weight = spec_w[item] * sw_s
                f0i = ior_f0[item]
                f00 = surface_f0(b0, mtl, min(f0i * (spec_c[0, item] * sc_s0), _F1) * weight)
                f01 = surface_f0(b1, mtl, min(f0i * (spec_c[1, item] * sc_s1), _F1) * weight)
                f02 = surface_f0(b2, mtl, min(f0i * (spec_c[2, item] * sc_s2), _F1) * weight)
                f90 = weight + (_F1 - weight) * mtl
                alpha2 = alpha_squared(rough)
                dif0 = dif1 = dif2 = spe0 = spe1 = spe2 = _F0
                for i in range(lights.shape[0]):
                    shade = _F1
                    count = light_maps[i, 1]
                    if count > 0:
                        shade = _shadow(
                            shadow_maps, shadow_depths, light_maps[i, 0], count,
                            np.float64(px), np.float64(py), np.float64(pz),
                            np.float64(nx), np.float64(ny), np.float64(nz),
                        )  # fmt: skip
                    d0, d1, d2, s0, s1, s2 = pbr_light(
                        lights, i, px, py, pz, nx, ny, nz, vx, vy, vz, f00, f01, f02, f90,
                        alpha2, shade,
                    )  # fmt: skip
                    r0 = np.float32(lights[i, 1])
                    r1 = np.float32(lights[i, 2])
                    r2 = np.float32(lights[i, 3])
                    dif0 += d0 * r0
                    dif1 += d1 * r1
                    dif2 += d2 * r2
                    spe0 += s0 * r0
                    spe1 += s1 * r1
                    spe2 += s2 * r2
                c0 = emissive[0, item] * ke_s0 + cd0 * dif0 + spe0
                c1 = emissive[1, item] * ke_s1 + cd1 * dif1 + spe1
                c2 = emissive[2, item] * ke_s2 + cd2 * dif2 + spe2
                if has_ibl:  # the environment's light (renderer.shading.ibl), × occlusion
                    l0, l1, l2 = ibl_light(
                        ibl_sh, ibl_rot, ibl_texels, ibl_offsets, ibl_widths, ibl_heights,
                        ibl_turn, pre_texels, pre_offsets, pre_widths, pre_heights, lut,
                        nx, ny, nz, vx, vy, vz, rough, f00, f01, f02, f90, cd0, cd1, cd2,
                    )  # fmt: skip
                    scale = ambient_s * ibl_intensity
                    c0 += scale * l0
                    c1 += scale * l1
                    c2 += scale * l2
                else:  # no environment: the ambient I_AL
                    c0 += cd0 * ambient_s * ambient[0]
                    c1 += cd1 * ambient_s * ambient[1]
                    c2 += cd2 * ambient_s * ambient[2]
                out_rgba[0, k] = c0 * alpha
                out_rgba[1, k] = c1 * alpha
                out_rgba[2, k] = c2 * alpha
                out_rgba[3, k] = alpha
                continue
            if is_mapped or has_colors:
                # materials.material_terms at the pixel (overrides win), then the maps'
                # scales
                kd0 = _pick(kd_o[0, item], _diffuse(b0, mtl))
                kd1 = _pick(kd_o[1, item], _diffuse(b1, mtl))
                kd2 = _pick(kd_o[2, item], _diffuse(b2, mtl))
                ka0 = _pick(ka_o[0, item], kd0)
                ka1 = _pick(ka_o[1, item], kd1)
                ka2 = _pick(ka_o[2, item], kd2)
                ks0 = _pick(ks_o[0, item], _specular(b0, mtl))
                ks1 = _pick(ks_o[1, item], _specular(b1, mtl))
                ks2 = _pick(ks_o[2, item], _specular(b2, mtl))
                ke0 = _pick(ke_o[0, item], emissive[0, item])
                ke1 = _pick(ke_o[1, item], emissive[1, item])
                ke2 = _pick(ke_o[2, item], emissive[2, item])
                shin = shininess_o[item]
                if np.isnan(shin):
                    shin = np.float32(_shininess(rough))
            else:  # constant per item: MaterialTable.item_terms, as the reference has them
                ka0, ka1, ka2 = item_terms[0, item], item_terms[1, item], item_terms[2, item]
                kd0, kd1, kd2 = item_terms[3, item], item_terms[4, item], item_terms[5, item]
                ks0, ks1, ks2 = item_terms[6, item], item_terms[7, item], item_terms[8, item]
                ke0, ke1 = item_terms[9, item], item_terms[10, item]
                ke2 = item_terms[11, item]
                shin = item_terms[12, item]
            if is_mapped:
                ke0, ke1, ke2 = ke0 * ke_s0, ke1 * ke_s1, ke2 * ke_s2
                kd0, kd1, kd2 = kd0 * kd_s0, kd1 * kd_s1, kd2 * kd_s2
                ks0, ks1, ks2 = ks0 * ks_s0, ks1 * ks_s1, ks2 * ks_s2
                shin = shin * shin_s
                ka0, ka1, ka2 = ka0 * ambient_s, ka1 * ambient_s, ka2 * ambient_s
            # K_E + K_A I_AL first: the reference's order of the colour sum
            fields[_BASE0 + p] = ke0 + ka0 * ambient[0]
            fields[_BASE1 + p] = ke1 + ka1 * ambient[1]
            fields[_BASE2 + p] = ke2 + ka2 * ambient[2]
            fields[_KD0 + p], fields[_KD1 + p], fields[_KD2 + p] = kd0, kd1, kd2
            fields[_KS0 + p], fields[_KS1 + p], fields[_KS2 + p] = ks0, ks1, ks2
            fields[_SHIN + p] = shin
            fields[_ALPHA + p] = alpha
            phong_px[p] = True
            any_phong = True
        if not any_phong:
            continue
        # (d) the light sums of every pixel of the sub-block, a vectorized pass per light
        # (the pixels (c) wrote are computed too and ignored: cheaper than a branch);
        # shadow factors by a scalar pass where the light has maps
        for f in range(_DIF0, _SPE2 + SUB):
            fields[f] = _F0
        for i in range(lights.shape[0]):
            count = light_maps[i, 1]
            if count > 0:
                for p in range(n_sub):
                    shade = _F1
                    if phong_px[p]:
                        shade = _shadow(
                            shadow_maps, shadow_depths, light_maps[i, 0], count,
                            np.float64(fields[_PX + p]), np.float64(fields[_PY + p]),
                            np.float64(fields[_PZ + p]), np.float64(fields[_NX + p]),
                            np.float64(fields[_NY + p]), np.float64(fields[_NZ + p]),
                        )  # fmt: skip
                    fields[_SHADE + p] = shade
                shaded = True
            elif shaded:
                for p in range(SUB):
                    fields[_SHADE + p] = _F1
                shaded = False
            light_block(
                lights, i, blinn, n_sub, fields, _PX, _PY, _PZ, _NX, _NY, _NZ, _VX, _VY,
                _VZ, _SHIN, _SHADE, _DIF0, _DIF1, _DIF2, _SPE0, _SPE1, _SPE2,
            )  # fmt: skip
        # (e) K_E + K_A I_AL + K_D Σ diffuse + K_S Σ specular (+ the environment), × alpha
        for p in range(n_sub):
            if not phong_px[p]:
                continue
            k = k0 + p
            c0 = fields[_BASE0 + p] + fields[_KD0 + p] * fields[_DIF0 + p]
            c1 = fields[_BASE1 + p] + fields[_KD1 + p] * fields[_DIF1 + p]
            c2 = fields[_BASE2 + p] + fields[_KD2 + p] * fields[_DIF2 + p]
            ks0, ks1, ks2 = fields[_KS0 + p], fields[_KS1 + p], fields[_KS2 + p]
            c0 = c0 + ks0 * fields[_SPE0 + p]
            c1 = c1 + ks1 * fields[_SPE1 + p]
            c2 = c2 + ks2 * fields[_SPE2 + p]
            if has_env:
                e0, e1, e2 = _environment(
                    env_texels, env_offsets, env_widths, env_heights, env_turn,
                    env_texel_scale, fields[_NX + p], fields[_NY + p], fields[_NZ + p],
                    fields[_VX + p], fields[_VY + p], fields[_VZ + p], fields[_SHIN + p],
                )  # fmt: skip
                c0 += ks0 * (e0 * env_intensity)
                c1 += ks1 * (e1 * env_intensity)
                c2 += ks2 * (e2 * env_intensity)
            alpha = fields[_ALPHA + p]
            out_rgba[0, k] = c0 * alpha
            out_rgba[1, k] = c1 * alpha
            out_rgba[2, k] = c2 * alpha
            out_rgba[3, k] = alpha


@njit(cache=True, parallel=True, error_model="numpy")
def shade_kernel(
    mode, triangle, bary, dbary_dx, dbary_dy, front, faces, face_item,
    positions, normals, colors, has_colors, uvs, tangents,
    base, metallic, roughness, emissive, ka_o, kd_o, ks_o, ke_o, shininess_o, blend, unlit,
    mask_cutoff, item_terms, pbr, ior_f0, spec_w, spec_c, has_mask, mapped, item_ref, active,
    slot_col, refs,
    texels, tex_texel, tex_level, offsets, widths, heights, sat, tex_sat, sat_size,
    eye, back, orthographic, lights, blinn, ambient,
    shadow_maps, shadow_depths, light_maps,
    env_texels, env_offsets, env_widths, env_heights, env_turn, env_intensity, env_texel_scale,
    ibl_sh, ibl_rot, ibl_texels, ibl_offsets, ibl_widths, ibl_heights, ibl_turn, ibl_intensity,
    pre_texels, pre_offsets, pre_widths, pre_heights, lut,
    order_step, out_rgba, out_normals, out_keep,
):  # fmt: skip  # noqa: ANN001
    """Shades K visible pixels.

    Args:
        mode: PHONG, UNLIT or NORMALS.
        triangle: (K,) int64 source triangle; bary: (K, 3) float32 barycentrics;
            dbary_dx, dbary_dy: (K, 3) float32 their derivatives ((0, 3) without);
            front: (K,) bool.
        faces: (T, 3) int64; face_item: (T,) int64 draw item per triangle.
        positions, normals: (3, V) float32; colors: (4, V) float32 (read when has_colors);
        uvs: (S, 2, V) float32 uv sets; tangents: (4, V) float32.
        base (4, I), metallic, roughness (I,), emissive (3, I), ka_o, kd_o, ks_o, ke_o (3, I)
            and shininess_o (I,) (NaN: not overridden), blend, unlit (I,) bool, mask_cutoff
            (I,) float32 (NaN: no mask): the material table; item_terms: (13, I) float32 its
            items' constant terms (MaterialTable.item_terms: ka, kd, ks, ke, shininess), read
            where neither maps nor vertex colours vary them; pbr (I,) bool the item is drawn
            with the PBR BRDF, ior_f0 (I,), spec_w (I,) and spec_c (3, I) float32 its dielectric
            F0 from the ior, specular factor and specular colour; has_mask: any mask is finite.
        mapped: (I,) bool the item's material has maps; item_ref: (I, len(SLOTS)) int64 packed
            reference per slot or -1; active: (A,) int64 the slots some item uses, slot_col:
            (len(SLOTS),) int64 each slot's place among them (the per-block scratch holds the
            active slots only); refs: (R, REF_FIELDS) float64.
        texels (X, 4) float32, tex_texel (NT + 1,), tex_level (NT + 1,) int64: the textures'
            pyramids one after another (level offsets local to each, widths, heights int32);
            sat (Y, 4) float64, tex_sat (NT + 1,), sat_size (NT, 2) int64: their summed-area
            tables (summed_area filter only).
        eye (3,) float32, back (3,) float32 (−forward), orthographic: the view.
        lights: (L, LIGHT_FIELDS) float64 (lighting.pack_lights); blinn; ambient (3,) float32.
        shadow_maps: (M, SHADOW_FIELDS) float64, shadow_depths (M, S, S) float32, light_maps
            (L, 2) int64 first map and count per light (count 0: no shadows).
        env_texels, env_offsets, env_widths, env_heights: the environment's pyramid ((0, 4)
            texels: none); env_turn: rotation ÷ 360 (float32); env_intensity (float32);
            env_texel_scale: the map's width ÷ π (float32). The Phong materials' reflection.
        ibl_sh … lut: the PBR materials' environment (renderer.shading.ibl.ibl_kernel_args;
            (0, 3) ibl_sh: none, the ambient I_AL instead).
        order_step: block order (sampling_kernels.block_order_step).
        out_rgba (4, K), out_normals (3, K) float32, out_keep (K,) bool: written.
    """
    blocks = (triangle.shape[0] + BLOCK - 1) // BLOCK
    for q in prange(blocks):
        _shade_block(
            np.int64(q),  # prange's index is unsigned in the parallel loop
            mode, triangle, bary, dbary_dx, dbary_dy, front, faces, face_item, positions, normals,
            colors, has_colors, uvs, tangents, base, metallic, roughness, emissive, ka_o, kd_o,
            ks_o, ke_o, shininess_o, blend, unlit, mask_cutoff, item_terms, pbr, ior_f0, spec_w,
            spec_c, has_mask, mapped, item_ref, active, slot_col, refs, texels, tex_texel,
            tex_level, offsets, widths, heights, sat, tex_sat, sat_size, eye, back, orthographic,
            lights, blinn, ambient, shadow_maps, shadow_depths, light_maps, env_texels, env_offsets,
            env_widths, env_heights, env_turn, env_intensity, env_texel_scale, ibl_sh, ibl_rot,
            ibl_texels, ibl_offsets, ibl_widths, ibl_heights, ibl_turn, ibl_intensity, pre_texels,
            pre_offsets, pre_widths, pre_heights, lut, order_step, out_rgba, out_normals, out_keep,
        )  # fmt: skip


# the serial twin for one-thread and small renders (renderer.kernels); _shade_block allocates
with_serial_twins(globals(), allocating={"shade_kernel"})

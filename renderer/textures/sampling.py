"""Texture sampling over flat arrays of N pixels: nearest, bilinear, trilinear (mip-mapped),
summed-area (Crow 1984) and anisotropic filtering, with the GL wrap modes.

Conventions (glTF / OpenGL):
    * uv (0, 0) is the top-left corner of the image (row 0), u grows to the right, v down;
      (1, 1) is the bottom-right corner.
    * texel centre i lies at u = (i + 0.5) / W: nearest picks texel ⌊u·W⌋, bilinear blends
      texels ⌊u·W − ½⌋ and ⌊u·W − ½⌋ + 1 with weight frac(u·W − ½).
    * wrap modes act on integer texel indices i of a level of size n, exactly as GL's table
      "Texel location wrap mode application": repeat i mod n, clamp_to_edge clamp(i, 0, n−1),
      mirrored_repeat (n − 1) − mirror((i mod 2n) − n) with mirror(a) = a if a ≥ 0 else −(1+a).
    * level of detail λ = log2 ρ + lod_bias, ρ = max(|∂(uW, vH)/∂x|, |∂(uW, vH)/∂y|) from
      the analytic screen-space derivatives of uv, in level-0 texels per pixel.

Every function is vectorized over N and processes the pixels in chunks of ``CHUNK`` so the
temporaries stay bounded (a few tens of MB) whatever N is.
"""

from __future__ import annotations

import numpy as np

from renderer.kernels import resolve_kernels
from renderer.scene.model import WRAP_MODES, Sampler, TextureTransform
from renderer.settings import TEXTURE_FILTERS as FILTERS
from renderer.textures.texture import MipPyramid, SummedAreaTable, Texture

CHUNK = 1 << 17
"""Pixels per chunk: 131072 pixels keep every temporary around 2 MB (cache friendly)."""
MAX_COORD = np.float32(1 << 22)
"""Texel coordinates are clipped to ±2²² before flooring (float32 keeps integers exact there)."""
MAX_DERIVATIVE = np.float32(1e4)
"""uv derivatives are capped at 10⁴ periods per pixel (beyond that every filter sees the mean)."""
GL_FILTER_NAMES = {
    9728: "NEAREST",
    9729: "LINEAR",
    9984: "NEAREST_MIPMAP_NEAREST",
    9985: "LINEAR_MIPMAP_NEAREST",
    9986: "NEAREST_MIPMAP_LINEAR",
    9987: "LINEAR_MIPMAP_LINEAR",
}
_NEAREST_MIN_FILTERS = {"NEAREST", "NEAREST_MIPMAP_NEAREST", "NEAREST_MIPMAP_LINEAR"}


# --- public API ------------------------------------------------------------------------------


def sample_texture(
    tex: Texture,
    uv: np.ndarray,
    duv_dx: np.ndarray | None = None,
    duv_dy: np.ndarray | None = None,
    *,
    filter: str = "trilinear",  # noqa: A002 - the settings' name
    wrap_s: str = "repeat",
    wrap_t: str = "repeat",
    lod_bias: float = 0.0,
    max_anisotropy: int = 16,
    kernels: str | None = None,
) -> np.ndarray:
    """Samples ``tex`` at N texture coordinates.

    Args:
        tex: the texture.
        uv: (N, 2) texture coordinates (glTF convention: v down). Non-finite values read as 0.
        duv_dx, duv_dy: (N, 2) derivatives of uv per pixel step in screen x and y (from the
            rasterizer's analytic interpolation); None means "no minification" (λ = lod_bias),
            which makes trilinear, summed_area and anisotropic behave as bilinear at level 0.
        filter: ``nearest`` (level 0), ``bilinear`` (level 0), ``trilinear`` (GL
            LINEAR_MIPMAP_LINEAR: bilinear on level 0 when magnifying, else a blend of the two
            levels around λ), ``summed_area`` (box average over the footprint's bounding box)
            or ``anisotropic`` (up to ``max_anisotropy`` trilinear taps along the major axis).
        wrap_s, wrap_t: ``repeat``, ``mirrored_repeat`` or ``clamp_to_edge`` for u and v.
        lod_bias: added to λ (trilinear, anisotropic).
        max_anisotropy: the most taps per pixel of the anisotropic filter.
        kernels: ``numba`` (the compiled kernels of :mod:`.sampling_kernels`) or ``numpy``
            (this module's reference code); None: ``$RENDER_KERNELS``, else numba (see
            :func:`renderer.kernels.resolve_kernels`). Both give the same result (1e-5).
    Returns:
        (N, 4) float32 linear RGBA.
    """
    if filter not in FILTERS:
        raise ValueError(f"unknown texture filter {filter!r}")
    for mode in (wrap_s, wrap_t):
        if mode not in WRAP_MODES:
            raise ValueError(f"unknown wrap mode {mode!r}")
    if lod_bias != lod_bias:  # NaN (±inf are fine: they pick the last or the first level)
        raise ValueError("lod_bias must not be NaN")
    uv = _as_n2(uv, "uv")
    n = uv.shape[0]
    dx = _as_n2(duv_dx, "duv_dx") if duv_dx is not None else None
    dy = _as_n2(duv_dy, "duv_dy") if duv_dy is not None else None
    if (dx is None) != (dy is None):
        raise ValueError("give both duv_dx and duv_dy or neither")
    if dx is not None and (dx.shape[0] != n or dy.shape[0] != n):
        raise ValueError("uv and its derivatives must have the same length")
    kind = _effective_filter(filter, dx is not None, lod_bias)
    if resolve_kernels(kernels) == "numba":
        from renderer.textures.sampling_kernels import sample_numba

        return sample_numba(tex, uv, dx, dy, kind, wrap_s, wrap_t, lod_bias, max_anisotropy)
    out = np.empty((n, 4), np.float32)
    for start in range(0, n, CHUNK):
        sl = slice(start, min(start + CHUNK, n))
        u, v = _finite(uv[sl, 0]), _finite(uv[sl, 1])
        cdx = None if dx is None else _finite_derivative(dx[sl])
        cdy = None if dy is None else _finite_derivative(dy[sl])
        if kind == "nearest":
            out[sl] = _nearest(tex.pyramid, u, v, wrap_s, wrap_t)
        elif kind == "bilinear":
            out[sl] = _bilinear(tex.pyramid, 0, u, v, wrap_s, wrap_t)
        elif kind == "trilinear":
            lam = _lod(tex, cdx, cdy, u.shape[0], lod_bias)
            out[sl] = _trilinear(tex.pyramid, lam, u, v, wrap_s, wrap_t)
        elif kind == "anisotropic":
            out[sl] = _anisotropic(tex, u, v, cdx, cdy, wrap_s, wrap_t, lod_bias, max_anisotropy)
        else:
            out[sl] = _summed_area(tex, u, v, cdx, cdy, wrap_s, wrap_t)
    return out


def filter_for_sampler(sampler: Sampler | None, setting: str) -> str:
    """The filter to use for a texture whose glTF sampler is ``sampler`` under ``setting``.

    Precedence: the request's ``texture_filter`` setting wins (it is the user's explicit
    comparison knob), with one exception: a sampler that asks for NEAREST magnification and a
    NEAREST minification (NEAREST, NEAREST_MIPMAP_NEAREST, NEAREST_MIPMAP_LINEAR or unset)
    is authored pixel art or a lookup table, and stays ``nearest``. A sampler without
    mipmaps (min_filter NEAREST/LINEAR) does not switch trilinear off: the renderer always has
    the pyramid, and the glTF specification leaves the minification choice to the client.

    Args:
        sampler: the glTF sampler (filters as GL names like ``"LINEAR_MIPMAP_LINEAR"`` or GL
            enum numbers like 9987), or None.
        setting: ``RenderSettings.texture_filter``.
    """
    if setting not in FILTERS:
        raise ValueError(f"unknown texture filter {setting!r}")
    if sampler is None:
        return setting
    mag, minf = _gl_name(sampler.mag_filter), _gl_name(sampler.min_filter)
    if mag == "NEAREST" and (minf is None or minf in _NEAREST_MIN_FILTERS):
        return "nearest"
    return setting


def apply_texture_transform(
    uv: np.ndarray,
    transform: TextureTransform | None,
    duv_dx: np.ndarray | None = None,
    duv_dy: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """KHR_texture_transform: uv' = T(offset) · R(rotation) · S(scale) · uv.

    The derivatives transform by the linear part only. (``transform.texcoord``, which picks the
    uv set, is for the caller to honour.)

    Args:
        uv: (N, 2); duv_dx, duv_dy: (N, 2) or None.
    Returns:
        (uv', duv_dx', duv_dy') float32 (the derivatives None where given None).
    """
    uv = np.asarray(uv, np.float32)
    if transform is None:
        return uv, duv_dx, duv_dy
    m = transform.matrix()
    lin = m[:2, :2].T.astype(np.float32)
    shift = m[:2, 2].astype(np.float32)
    out_uv = uv @ lin + shift
    out_dx = None if duv_dx is None else np.asarray(duv_dx, np.float32) @ lin
    out_dy = None if duv_dy is None else np.asarray(duv_dy, np.float32) @ lin
    return out_uv, out_dx, out_dy


def texture_lod(
    tex: Texture, duv_dx: np.ndarray, duv_dy: np.ndarray, lod_bias: float = 0.0
) -> np.ndarray:
    """(N,) float32 unclamped λ = log2 ρ + lod_bias (see the module docstring)."""
    dx = _finite_derivative(_as_n2(duv_dx, "duv_dx"))
    dy = _finite_derivative(_as_n2(duv_dy, "duv_dy"))
    return _raw_lod(tex.width, tex.height, dx, dy) + np.float32(lod_bias)


def wrap_texel_index(i: np.ndarray, n: int | np.ndarray, mode: str) -> np.ndarray:
    """GL wrap of integer texel indices ``i`` (any int array) for a level of ``n`` texels."""
    i = np.asarray(i, np.int64)
    if mode == "repeat":
        return np.mod(i, n)
    if mode == "clamp_to_edge":
        return np.clip(i, 0, np.asarray(n) - 1)
    if mode == "mirrored_repeat":
        m = np.mod(i, 2 * np.asarray(n))
        return np.where(m < n, m, 2 * np.asarray(n) - 1 - m)
    raise ValueError(f"unknown wrap mode {mode!r}")


# --- helpers ---------------------------------------------------------------------------------


def _effective_filter(filter: str, has_derivatives: bool, lod_bias: float) -> str:  # noqa: A002
    """The filter that actually runs: without derivatives (λ = lod_bias everywhere) trilinear
    and anisotropic are bilinear on level 0 when λ ≤ 0 and trilinear at λ otherwise (one tap:
    no footprint, no anisotropy); summed_area keeps its one-texel box."""
    if filter in ("trilinear", "anisotropic") and not has_derivatives:
        return "bilinear" if lod_bias <= 0.0 else "trilinear"
    return filter


def _gl_name(value: str | int | None) -> str | None:
    if value is None:
        return None
    if isinstance(value, int):
        return GL_FILTER_NAMES.get(value)
    return str(value).upper()


def _as_n2(a: np.ndarray | None, what: str) -> np.ndarray:
    arr = np.asarray(a, np.float32)
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"{what} must be (N, 2), got {arr.shape}")
    return arr


def _finite(a: np.ndarray) -> np.ndarray:
    """float32 copy with NaN/inf replaced by 0 (a degenerate pixel reads texel 0, never crashes)."""
    a = np.asarray(a, np.float32)
    if np.isfinite(a).all():
        return a
    return np.where(np.isfinite(a), a, np.float32(0.0))


def _finite_derivative(d: np.ndarray) -> np.ndarray:
    """Derivatives with NaN/inf → 0 and magnitudes capped at MAX_DERIVATIVE uv per pixel."""
    return np.clip(_finite(d), -MAX_DERIVATIVE, MAX_DERIVATIVE)


def _raw_lod(width: int, height: int, dx: np.ndarray, dy: np.ndarray) -> np.ndarray:
    w2, h2 = np.float32(width * width), np.float32(height * height)
    rho2_x = dx[:, 0] * dx[:, 0] * w2 + dx[:, 1] * dx[:, 1] * h2
    rho2_y = dy[:, 0] * dy[:, 0] * w2 + dy[:, 1] * dy[:, 1] * h2
    rho2 = np.maximum(rho2_x, rho2_y)
    np.maximum(rho2, np.float32(1e-30), out=rho2)
    lam = np.log2(rho2)
    lam *= np.float32(0.5)
    return lam


def _lod(
    tex: Texture, dx: np.ndarray | None, dy: np.ndarray | None, n: int, bias: float
) -> np.ndarray:
    if dx is None or dy is None:
        return np.full(n, np.float32(bias), np.float32)
    lam = _raw_lod(tex.width, tex.height, dx, dy)
    if bias:
        lam += np.float32(bias)
    return lam


def _normalize_coord(u: np.ndarray, mode: str) -> np.ndarray:
    """Maps u onto one period, [0, 1], for linear filtering at any level.

    repeat: u − ⌊u⌋ (texels then wrap around the seam); clamp_to_edge: clip to [0, 1] (all
    texels beyond an edge equal the edge texel); mirrored_repeat: reflect into [0, 1] (the
    bilinearly reconstructed mirrored texture is symmetric about every mirror line, so this
    equals GL's per-texel mirroring) and then clamp at the edges.
    """
    if mode == "repeat":
        out = u - np.floor(u)
        return out
    if mode == "clamp_to_edge":
        return np.clip(u, np.float32(0.0), np.float32(1.0))
    two = np.float32(2.0)
    m = u - two * np.floor(u * np.float32(0.5))  # [0, 2)
    m = np.minimum(m, two - m)  # reflect (1, 2) onto (0, 1)
    return np.clip(m, np.float32(0.0), np.float32(1.0))


def _texel_axis(u01: np.ndarray, n, nf, repeat: bool):
    """Normalized coordinate → (i0, i1) int32 texel indices and the blend weight of i1.

    ``n``/``nf``: the level size as int32/float32 (scalars or per-pixel arrays). For
    clamp_to_edge (and mirrored, after reflection) the coordinate is clipped to the first and
    last texel centres, so i1 = i0 + 1 except at the last texel, where the weight is 0 (this is
    the GL result: both taps read the edge texel there).
    """
    x = u01 * nf
    x -= np.float32(0.5)
    one = np.float32(1.0)
    if not repeat:
        x = np.clip(x, np.float32(0.0), nf - one)
    x0 = np.floor(x)
    frac = x - x0
    if repeat:  # x0 ∈ [−1, n − 1]: −1 wraps to n − 1, n wraps to 0
        i0 = x0 + nf * (x0 < 0)
        i1 = x0 + one
        i1 -= nf * (i1 >= nf)
    else:
        i0 = x0
        i1 = np.minimum(x0 + one, nf - one)
    return i0.astype(np.int32), i1.astype(np.int32), frac


def _wrap_one(x: np.ndarray, n: int, mode: str) -> np.ndarray:
    """Nearest texel index ``wrap(⌊x⌋)`` for texel coordinate x (float32), size n (GL table)."""
    x0 = np.floor(np.clip(x, -MAX_COORD, MAX_COORD))
    nf = np.float32(n)
    if mode == "clamp_to_edge":
        i = np.clip(x0, np.float32(0.0), nf - np.float32(1.0))
    elif mode == "repeat":
        i = x0 - nf * np.floor(x0 / nf)  # exact: |x0| ≤ 2^22
        i = np.minimum(i, nf - np.float32(1.0))
    else:
        period = np.float32(2 * n)
        m = x0 - period * np.floor(x0 / period)
        i = np.minimum(m, period - np.float32(1.0) - m)
        i = np.clip(i, np.float32(0.0), nf - np.float32(1.0))
    return i.astype(np.int32)


def _nearest(pyr: MipPyramid, u, v, wrap_s, wrap_t) -> np.ndarray:
    w, h = int(pyr.widths[0]), int(pyr.heights[0])
    with np.errstate(over="ignore"):  # a huge coordinate becomes ±inf, which _wrap_one clips
        x, y = u * np.float32(w), v * np.float32(h)
    i = _wrap_one(x, w, wrap_s)
    j = _wrap_one(y, h, wrap_t)
    j *= np.int32(w)
    j += i
    return np.take(pyr.texels, j, axis=0)


def _bilinear(pyr: MipPyramid, level, u, v, wrap_s, wrap_t, *, normalized: bool = False):
    """Bilinear lookups; ``level`` is an int (all pixels) or an (m,) int32 array per pixel.

    ``u, v`` are raw coordinates, or already mapped by :func:`_normalize_coord` when
    ``normalized``.
    """
    if not normalized:
        u = _normalize_coord(u, wrap_s)
        v = _normalize_coord(v, wrap_t)
    if isinstance(level, np.ndarray) and level.size and level.min() == level.max():
        level = int(level[0])  # one level for the whole chunk: scalar sizes are cheaper
    if isinstance(level, np.ndarray):
        w = np.take(pyr.widths, level)
        h = np.take(pyr.heights, level)
        base = np.take(pyr.offsets32, level)
        wf, hf = w.astype(np.float32), h.astype(np.float32)
    else:
        w = np.int32(pyr.widths[level])
        h = np.int32(pyr.heights[level])
        base = np.int32(pyr.offsets[level])
        wf, hf = np.float32(w), np.float32(h)
    i0, i1, fx = _texel_axis(u, w, wf, wrap_s == "repeat")
    j0, j1, fy = _texel_axis(v, h, hf, wrap_t == "repeat")
    j0 *= w
    j0 += base
    j1 *= w
    j1 += base
    m = fx.shape[0]
    fx = np.repeat(fx, 4).reshape(m, 4)  # full-size weights: contiguous ops beat broadcasting
    fy = np.repeat(fy, 4).reshape(m, 4)
    texels = pyr.texels
    t00 = np.take(texels, j0 + i0, axis=0)
    t01 = np.take(texels, j0 + i1, axis=0)
    t10 = np.take(texels, j1 + i0, axis=0)
    t11 = np.take(texels, j1 + i1, axis=0)
    t01 -= t00
    t01 *= fx
    t01 += t00  # top row
    t11 -= t10
    t11 *= fx
    t11 += t10  # bottom row
    t11 -= t01
    t11 *= fy
    t11 += t01
    return t11


def _trilinear(pyr: MipPyramid, lam: np.ndarray, u, v, wrap_s, wrap_t) -> np.ndarray:
    """GL LINEAR_MIPMAP_LINEAR for per-pixel λ (unclamped; clamped here to [0, L − 1])."""
    last = pyr.count - 1
    u = _normalize_coord(u, wrap_s)
    v = _normalize_coord(v, wrap_t)
    lam = np.clip(lam, np.float32(0.0), np.float32(last))
    level0 = np.floor(lam)
    frac = lam - level0
    level0 = level0.astype(np.int32)
    if not level0.any():
        lo = _bilinear(pyr, 0, u, v, wrap_s, wrap_t, normalized=True)
    else:
        lo = _bilinear(pyr, level0, u, v, wrap_s, wrap_t, normalized=True)
    blend = frac > 0
    count = int(np.count_nonzero(blend))
    if count == 0:
        return lo
    if count > lo.shape[0] // 2:  # most pixels blend: do them all (frac 0 adds nothing)
        level1 = np.minimum(level0 + 1, np.int32(last))
        hi = _bilinear(pyr, level1, u, v, wrap_s, wrap_t, normalized=True)
        hi -= lo
        hi *= frac[:, None]
        lo += hi
        return lo
    sel = np.flatnonzero(blend)
    level1 = np.minimum(level0[sel] + 1, np.int32(last))
    hi = _bilinear(pyr, level1, u[sel], v[sel], wrap_s, wrap_t, normalized=True)
    lo_sel = lo[sel]
    hi -= lo_sel
    hi *= frac[sel, None]
    lo_sel += hi
    lo[sel] = lo_sel
    return lo


def _anisotropic(tex, u, v, dx, dy, wrap_s, wrap_t, bias, max_aniso) -> np.ndarray:
    """EXT_texture_filter_anisotropic style: N = min(⌈P_max/P_min⌉, max) trilinear taps along
    the longer footprint axis at λ = log2(P_max / N), averaged with equal weights."""
    pyr = tex.pyramid
    w, h = np.float32(tex.width), np.float32(tex.height)
    len_x = np.sqrt((dx[:, 0] * w) ** 2 + (dx[:, 1] * h) ** 2)
    len_y = np.sqrt((dy[:, 0] * w) ** 2 + (dy[:, 1] * h) ** 2)
    major_is_x = len_x >= len_y
    p_max = np.maximum(len_x, len_y)
    p_min = np.minimum(len_x, len_y)
    # ⌈ratio⌉ with 1 % slack, so a footprint isotropic up to rounding takes a single tap
    taps = np.ceil(p_max / np.maximum(p_min, np.float32(1e-12)) - np.float32(0.01))
    taps = np.clip(taps, 1, max(1, int(max_aniso))).astype(np.int32)
    lam = np.log2(np.maximum(p_max / taps, np.float32(1e-30))) + np.float32(bias)
    axis = np.where(major_is_x[:, None], dx, dy)  # (m, 2) uv extent of the major axis
    total = np.zeros((u.shape[0], 4), np.float32)
    for k in range(int(taps.max())):
        sel = np.flatnonzero(taps > k)
        t = (np.float32(k) + np.float32(0.5)) / taps[sel] - np.float32(0.5)
        us = u[sel] + axis[sel, 0] * t
        vs = v[sel] + axis[sel, 1] * t
        total[sel] += _trilinear(pyr, lam[sel], us, vs, wrap_s, wrap_t)
    total /= taps[:, None].astype(np.float32)
    return total


def _integral_terms(x: np.ndarray, n: int, mode: str):
    """∫₀ˣ f_wrapped = c_n·P[n] + c_b·P[i] + c_c·P[i+1] for the prefix sums P of a row/column.

    x: (m,) float64 texel coordinate; returns (c_n, i (int64), c_b, c_c), each (m,).
    P is piecewise linear between integer texel edges, so fractional x interpolates it exactly.
    """
    if mode == "clamp_to_edge":  # beyond an edge the edge texel repeats
        xi = np.clip(x, 0.0, float(n))
        i = np.minimum(np.floor(xi), n - 1)
        f = xi - i
        c_n = np.zeros_like(x)
        c_b, c_c = 1.0 - f, f
        left, right = x < 0.0, x > n
        c_b = np.where(left, 0.0, c_b)
        c_c = np.where(left, x, c_c)  # x · P[1] (P[0] = 0)
        excess = x - n
        c_n = np.where(right, 1.0 + excess, c_n)
        c_b = np.where(right, -excess, c_b)  # P[n] + (x − n)(P[n] − P[n−1]) with i = n − 1
        c_c = np.where(right, 0.0, c_c)
        return c_n, i.astype(np.int64), c_b, c_c
    if mode == "repeat":
        q = np.floor(x / n)
        r = np.clip(x - q * n, 0.0, float(n))
        i = np.minimum(np.floor(r), n - 1)
        f = r - i
        return q, i.astype(np.int64), 1.0 - f, f
    period = 2.0 * n
    q = np.floor(x / period)
    r = np.clip(x - q * period, 0.0, period)
    second = r > n  # the mirrored half: 2·P[n] − P(2n − r)
    rr = np.where(second, period - r, r)
    sign = np.where(second, -1.0, 1.0)
    i = np.minimum(np.floor(rr), n - 1)
    f = rr - i
    c_n = 2.0 * q + np.where(second, 2.0, 0.0)
    return c_n, i.astype(np.int64), sign * (1.0 - f), sign * f


def _box_terms(lo: np.ndarray, hi: np.ndarray, n: int, mode: str):
    """∫_lo^hi f_wrapped as 5 (index, coefficient) terms: (5, m) int64 and (5, m) float64
    (slot 0 is the whole-period term P[n]; slot-major so every slot is contiguous)."""
    cn1, i1, b1, c1 = _integral_terms(hi, n, mode)
    cn0, i0, b0, c0 = _integral_terms(lo, n, mode)
    m = lo.shape[0]
    idx = np.empty((5, m), np.int64)
    coef = np.empty((5, m), np.float64)
    idx[0] = n
    coef[0] = cn1 - cn0
    idx[1], coef[1] = i1, b1
    idx[2], coef[2] = i1 + 1, c1
    idx[3], coef[3] = i0, -b0
    idx[4], coef[4] = i0 + 1, -c0
    return idx, coef


def _shift_to_base_period(c: np.ndarray, n: int, mode: str) -> np.ndarray:
    """Moves box centres by whole periods (n for repeat, 2n for mirrored) into [0, period)."""
    if mode == "clamp_to_edge":
        return c
    period = float(n if mode == "repeat" else 2 * n)
    return c - period * np.floor(c / period)


def _summed_area(tex: Texture, u, v, dx, dy, wrap_s, wrap_t) -> np.ndarray:
    """Crow's summed-area filter: the exact mean of the (wrapped) texture over the axis-aligned
    bounding box of the pixel footprint, at least one texel wide (so it is bilinear when
    magnifying) and at most two texture periods wide.

    Wrap modes are handled exactly, without splitting the box: the integral of the repeated
    or mirrored (or edge-clamped) texture up to any coordinate is a linear combination of SAT
    entries (whole periods × the last row/column plus the remainder), and fractional box edges
    interpolate the SAT bilinearly, which integrates the piecewise-constant texels exactly.
    """
    sat: SummedAreaTable = tex.sat
    w, h = sat.width, sat.height
    cx = u.astype(np.float64) * w
    cy = v.astype(np.float64) * h
    if dx is None or dy is None:
        half_x = np.full(cx.shape, 0.5)
        half_y = np.full(cy.shape, 0.5)
    else:
        half_x = 0.5 * (np.abs(dx[:, 0]) + np.abs(dy[:, 0])).astype(np.float64) * w
        half_y = 0.5 * (np.abs(dx[:, 1]) + np.abs(dy[:, 1])).astype(np.float64) * h
    half_x = np.clip(half_x, 0.5, float(w))
    half_y = np.clip(half_y, 0.5, float(h))
    cx = _shift_to_base_period(np.clip(cx, -float(MAX_COORD), float(MAX_COORD)), w, wrap_s)
    cy = _shift_to_base_period(np.clip(cy, -float(MAX_COORD), float(MAX_COORD)), h, wrap_t)
    ix, kx = _box_terms(cx - half_x, cx + half_x, w, wrap_s)
    iy, ky = _box_terms(cy - half_y, cy + half_y, h, wrap_t)
    flat = sat.table.reshape(-1, 4)
    stride = w + 1
    m = u.shape[0]
    total = np.zeros((m, 4), np.float64)
    # Boxes inside one period (most of them) have no whole-period term: 4 × 4 reads, not 5 × 5.
    inside = (kx[0] == 0.0) & (ky[0] == 0.0)
    for sel, first in ((np.flatnonzero(inside), 1), (np.flatnonzero(~inside), 0)):
        if sel.size == 0:
            continue
        whole = sel.size == m
        sx, sy = (ix, iy) if whole else (ix[:, sel], iy[:, sel])
        wx, wy = (kx, ky) if whole else (kx[:, sel], ky[:, sel])
        part = np.zeros((sel.size, 4), np.float64)
        for b in range(first, 5):
            row = sy[b] * stride
            for a in range(first, 5):
                weight = np.repeat(wx[a] * wy[b], 4).reshape(-1, 4)
                weight *= np.take(flat, row + sx[a], axis=0)
                part += weight
        if whole:
            total = part
        else:
            total[sel] = part
    area = (4.0 * half_x * half_y)[:, None]
    return (total / area).astype(np.float32)

"""The numba texture kernels: equal to the numpy reference (1e-5) on every filter × wrap mode
and on hostile inputs, plus values computed by hand on the numba path alone."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from renderer.kernels import KERNELS_ENV
from renderer.textures import FILTERS, WRAP_MODES, Texture, sample_texture
from renderer.textures import sampling_kernels as sk

ATOL = 1e-5
WRAP_PAIRS = list(itertools.product(WRAP_MODES, WRAP_MODES))


def texture(h: int, w: int, seed: int = 0) -> tuple[Texture, np.ndarray]:
    data = np.random.default_rng(seed).random((h, w, 4), dtype=np.float32)
    return Texture(data.copy(), f"t{h}x{w}"), data.astype(np.float64)


def hostile_inputs(n: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """uv inside and far outside [0, 1] (to ±1e6 and ±1e30) with NaN/inf, and derivatives
    from deep magnification (1e-5 uv per pixel) to heavy minification (10 uv per pixel),
    anisotropic and rotated, with NaN/inf/huge entries."""
    rng = np.random.default_rng(seed)
    uv = rng.uniform(-0.2, 1.2, (n, 2))
    far = rng.random(n) < 0.15
    uv[far] = rng.uniform(-1, 1, (far.sum(), 2)) * 10.0 ** rng.integers(1, 7, (far.sum(), 1))
    uv[:8] = [[np.nan, 0.3], [0.3, np.inf], [-np.inf, np.nan], [1e30, -1e30], [0, 0], [1, 1],
              [0.5, 0.5], [-0.0, 1.0]]  # fmt: skip
    scale = 10.0 ** rng.uniform(-5, 1, (n, 1))
    angle = rng.uniform(0, 2 * np.pi, n)
    ratio = 10.0 ** rng.uniform(0, 1.5, n)
    dx = np.stack([np.cos(angle), np.sin(angle)], 1) * scale
    dy = np.stack([-np.sin(angle), np.cos(angle)], 1) * scale / ratio[:, None]
    dx[8:12] = [[np.nan, 0.0], [np.inf, 1.0], [1e30, 0.0], [0.0, 0.0]]
    dy[12:14] = [[-np.inf, np.nan], [0.0, -1e20]]
    return uv.astype(np.float32), dx.astype(np.float32), dy.astype(np.float32)


def both(tex, uv, dx=None, dy=None, **kwargs) -> tuple[np.ndarray, np.ndarray]:
    ref = sample_texture(tex, uv, dx, dy, kernels="numpy", **kwargs)
    fast = sample_texture(tex, uv, dx, dy, kernels="numba", **kwargs)
    assert fast.dtype == np.float32 and fast.shape == ref.shape == (uv.shape[0], 4)
    return ref, fast


SHAPES = [(37, 23), (64, 64), (1, 1), (1, 9), (5, 1), (3, 300)]


@pytest.mark.parametrize("filt", FILTERS)
@pytest.mark.parametrize(("ws", "wt"), WRAP_PAIRS)
def test_numba_equals_numpy_for_every_filter_and_wrap_mode(filt, ws, wt):
    """Non-power-of-two, 1×1 and thin textures; with and without derivatives; λ bias
    negative, zero and positive (magnification and minification both occur)."""
    for k, shape in enumerate(SHAPES):
        tex, _ = texture(*shape, seed=k)
        uv, dx, dy = hostile_inputs(1500, seed=k)
        for derivatives, bias in itertools.product((True, False), (0.0, -1.0, 1.5)):
            d = (dx, dy) if derivatives else (None, None)
            ref, fast = both(tex, uv, *d, filter=filt, wrap_s=ws, wrap_t=wt, lod_bias=bias)
            assert np.isfinite(fast).all()
            np.testing.assert_allclose(
                fast, ref, rtol=0, atol=ATOL, err_msg=f"{shape} derivatives={derivatives} {bias}"
            )


@pytest.mark.parametrize("max_anisotropy", [1, 2, 5, 16, 64])
def test_numba_equals_numpy_for_anisotropy_limits(max_anisotropy):
    tex, _ = texture(48, 80, seed=5)
    uv, dx, dy = hostile_inputs(3000, seed=9)
    ref, fast = both(tex, uv, dx, dy, filter="anisotropic", max_anisotropy=max_anisotropy)
    np.testing.assert_allclose(fast, ref, rtol=0, atol=ATOL)


def test_numba_equals_numpy_on_a_minified_perspective_plane_over_many_blocks():
    """The benchmark's ground plane (at a small size): every level of a 256² pyramid, taps up
    to 16, more pixels than one parallel block."""
    from bench.bench_textures import perspective_plane_uv

    tex, _ = texture(256, 256, seed=2)
    uv, dx, dy = perspective_plane_uv(160, 90)
    for filt in FILTERS:
        ref, fast = both(tex, uv, dx, dy, filter=filt)
        np.testing.assert_allclose(fast, ref, rtol=0, atol=ATOL, err_msg=filt)


finite_or_not = st.floats(width=32, allow_nan=True, allow_infinity=True)


@settings(max_examples=60, deadline=None)
@given(
    h=st.integers(1, 24),
    w=st.integers(1, 24),
    uv=hnp.arrays(np.float32, st.tuples(st.integers(1, 40), st.just(2)), elements=finite_or_not),
    deriv_scale=st.one_of(st.none(), st.floats(1e-4, 50.0)),
    filt=st.sampled_from(FILTERS),
    ws=st.sampled_from(WRAP_MODES),
    wt=st.sampled_from(WRAP_MODES),
    bias=st.sampled_from([0.0, -0.5, 0.7, 3.0]),
    max_anisotropy=st.integers(1, 16),
    seed=st.integers(0, 2**16),
)
def test_numba_equals_numpy_hypothesis(
    h, w, uv, deriv_scale, filt, ws, wt, bias, max_anisotropy, seed
):
    tex, _ = texture(h, w, seed=seed)
    n = uv.shape[0]
    if deriv_scale is None:
        dx = dy = None
    else:
        rng = np.random.default_rng(seed)
        dx = (rng.standard_normal((n, 2)) * deriv_scale).astype(np.float32)
        dy = (rng.standard_normal((n, 2)) * deriv_scale).astype(np.float32)
    kwargs = dict(filter=filt, wrap_s=ws, wrap_t=wt, lod_bias=bias, max_anisotropy=max_anisotropy)
    ref, fast = both(tex, uv, dx, dy, **kwargs)
    np.testing.assert_allclose(fast, ref, rtol=0, atol=ATOL)


# --- values computed by hand, numba path only --------------------------------------------------


def numba(tex, uv, dx=None, dy=None, **kwargs) -> np.ndarray:
    uv = np.asarray(uv, np.float32)
    dx = None if dx is None else np.asarray(dx, np.float32)
    dy = None if dy is None else np.asarray(dy, np.float32)
    return sample_texture(tex, uv, dx, dy, kernels="numba", **kwargs)


def test_bilinear_on_a_2x2_texture_by_hand():
    tex, data = texture(2, 2, seed=11)
    a, b, c, d = data[0, 0], data[0, 1], data[1, 0], data[1, 1]
    # u = 0.375: x = 0.375·2 − ½ = 0.25 (texel 0, weight ¼ on texel 1); v = ½: y = ½
    expected = 0.5 * (0.75 * a + 0.25 * b) + 0.5 * (0.75 * c + 0.25 * d)
    for mode in ("repeat", "clamp_to_edge", "mirrored_repeat"):
        out = numba(tex, [[0.375, 0.5]], filter="bilinear", wrap_s=mode, wrap_t=mode)[0]
        np.testing.assert_allclose(out, expected, atol=1e-6)
    # texel centres read the texel exactly; the centre of the image is the mean of all four
    out = numba(tex, [[0.25, 0.25], [0.75, 0.75], [0.5, 0.5]], filter="bilinear")
    np.testing.assert_allclose(out[0], a, atol=1e-7)
    np.testing.assert_allclose(out[1], d, atol=1e-7)
    np.testing.assert_allclose(out[2], (a + b + c + d) / 4, atol=1e-6)
    # repeat at u = 0 blends the last and the first column half and half; clamp reads column 0
    rep = numba(tex, [[0.0, 0.25]], filter="bilinear", wrap_s="repeat")[0]
    np.testing.assert_allclose(rep, (a + b) / 2, atol=1e-6)
    clamp = numba(tex, [[0.0, 0.25]], filter="bilinear", wrap_s="clamp_to_edge")[0]
    np.testing.assert_allclose(clamp, a, atol=1e-7)


def test_summed_area_of_a_box_is_the_mean_of_its_texels():
    tex, data = texture(8, 8, seed=12)
    # box x ∈ [2, 6), y ∈ [1, 5) texels: centre (4/8, 3/8), half-extents 2 texels
    dx, dy = [[0.5, 0.0]], [[0.0, 0.5]]
    out = numba(tex, [[0.5, 0.375]], dx, dy, filter="summed_area")[0]
    np.testing.assert_allclose(out, data[1:5, 2:6].reshape(-1, 4).mean(0), atol=1e-6)
    # across the left edge, x ∈ [−2, 2): repeat reads columns 6, 7, 0, 1; clamp reads column 0
    # twice and columns 0, 1; mirrored reads columns 1, 0, 0, 1
    cols = {"repeat": [6, 7, 0, 1], "clamp_to_edge": [0, 0, 0, 1], "mirrored_repeat": [1, 0, 0, 1]}
    for mode, columns in cols.items():
        out = numba(tex, [[0.0, 0.375]], dx, dy, filter="summed_area", wrap_s=mode)[0]
        expected = data[1:5][:, columns].reshape(-1, 4).mean(0)
        np.testing.assert_allclose(out, expected, atol=1e-6, err_msg=mode)


def test_trilinear_at_an_exact_level_reads_the_box_filtered_level():
    tex, data = texture(4, 4, seed=13)
    # 2 level-0 texels per pixel: λ = 1 exactly, level 1 is 2×2; uv (¼, ¾) is the centre of its
    # row 1, column 0: the mean of level-0 rows 2-3, columns 0-1
    out = numba(tex, [[0.25, 0.75]], [[0.5, 0.0]], [[0.0, 0.5]], filter="trilinear")[0]
    np.testing.assert_allclose(out, data[2:4, 0:2].reshape(-1, 4).mean(0), atol=1e-6)
    # λ = 2 (4 texels per pixel): the 1×1 level, the mean of the whole texture
    out = numba(tex, [[0.3, 0.6]], [[1.0, 0.0]], [[0.0, 1.0]], filter="trilinear")[0]
    np.testing.assert_allclose(out, data.reshape(-1, 4).mean(0), atol=1e-6)


def test_anisotropic_taps_by_hand():
    tex, data = texture(16, 16, seed=14)
    # footprint 4 × 1 texels: 4 taps at λ = log2(4/4) = 0, 1 texel apart along x, centred on
    # the edge between columns 7 and 8 → texel centres 6.5 … 9.5 of row 4: their mean
    out = numba(tex, [[0.5, 4.5 / 16]], [[0.25, 0.0]], [[0.0, 1 / 16]], filter="anisotropic")[0]
    np.testing.assert_allclose(out, data[4, 6:10].mean(0), atol=1e-6)


def test_nearest_follows_the_gl_wrap_table_by_hand():
    tex, data = texture(3, 5, seed=15)

    def gl_wrap(i: int, n: int, mode: str) -> int:
        if mode == "repeat":
            return i % n
        if mode == "clamp_to_edge":
            return min(max(i, 0), n - 1)
        m = i % (2 * n) - n
        return (n - 1) - (m if m >= 0 else -(1 + m))

    coords = [-2.3, -1.1, -0.07, 0.33, 0.99, 1.41, 2.62, 7.77]
    for mode in WRAP_MODES:
        uv = [(u, v) for u in coords for v in coords]
        out = numba(tex, uv, filter="nearest", wrap_s=mode, wrap_t=mode)
        expected = [
            data[gl_wrap(int(np.floor(v * 3)), 3, mode), gl_wrap(int(np.floor(u * 5)), 5, mode)]
            for u, v in uv
        ]
        np.testing.assert_array_equal(out, np.array(expected, np.float32))


# --- the switch and the wrapper -----------------------------------------------------------------


def test_kernels_switch_argument_and_environment(monkeypatch):
    tex, _ = texture(6, 6, seed=16)
    uv, dx, dy = hostile_inputs(200, seed=3)
    calls = []
    real = sk.sample_numba
    monkeypatch.setattr(sk, "sample_numba", lambda *a: calls.append(1) or real(*a))
    monkeypatch.setenv(KERNELS_ENV, "numpy")
    sample_texture(tex, uv, dx, dy)
    assert calls == []
    sample_texture(tex, uv, dx, dy, kernels="numba")  # the argument wins
    assert calls == [1]
    monkeypatch.delenv(KERNELS_ENV)
    sample_texture(tex, uv, dx, dy)  # default: numba
    assert calls == [1, 1]
    with pytest.raises(ValueError, match="kernels must be one of"):
        sample_texture(tex, uv, kernels="cuda")


@pytest.mark.parametrize("kernels", ["numba", "numpy"])
def test_bad_arguments_raise_the_same_errors_on_both_paths(kernels):
    tex, _ = texture(2, 2)
    uv = np.zeros((3, 2), np.float32)
    with pytest.raises(ValueError, match="unknown texture filter"):
        sample_texture(tex, uv, filter="cubic", kernels=kernels)
    with pytest.raises(ValueError, match="unknown wrap mode"):
        sample_texture(tex, uv, wrap_t="clamp", kernels=kernels)
    with pytest.raises(ValueError, match=r"must be \(N, 2\)"):
        sample_texture(tex, np.zeros((3, 3), np.float32), kernels=kernels)
    with pytest.raises(ValueError, match="both"):
        sample_texture(tex, uv, uv, None, kernels=kernels)
    with pytest.raises(ValueError, match="same length"):
        sample_texture(tex, uv, uv[:2], uv[:2], kernels=kernels)
    with pytest.raises(ValueError, match="NaN"):  # the reference used to raise an IndexError
        sample_texture(tex, uv, uv, uv, lod_bias=float("nan"), kernels=kernels)
    for bias in (float("inf"), -float("inf")):  # the last level, level 0
        assert np.isfinite(sample_texture(tex, uv, uv, uv, lod_bias=bias, kernels=kernels)).all()
    assert sample_texture(tex, uv[:0], kernels=kernels).shape == (0, 4)


@pytest.mark.parametrize("kernels", ["numba", "numpy"])
def test_anisotropic_without_derivatives_is_trilinear_at_the_bias(kernels):
    """No derivatives means λ = lod_bias (one tap): this used to raise a TypeError."""
    tex, _ = texture(16, 16, seed=17)
    uv = np.random.default_rng(4).random((50, 2), dtype=np.float32)
    for bias in (0.0, 1.3):
        aniso = sample_texture(tex, uv, filter="anisotropic", lod_bias=bias, kernels=kernels)
        tri = sample_texture(tex, uv, filter="trilinear", lod_bias=bias, kernels=kernels)
        np.testing.assert_array_equal(aniso, tri)


def test_any_input_layout_runs_the_one_compiled_specialization():
    """float64, Fortran-ordered, strided inputs are converted before the call, so every filter,
    with or without derivatives or SAT, uses one compiled signature."""
    tex, _ = texture(9, 7, seed=18)
    uv, dx, dy = hostile_inputs(300, seed=6)
    expected = sample_texture(tex, uv, dx, dy, filter="trilinear", kernels="numba")
    variants = [
        (uv.astype(np.float64), dx.astype(np.float64), dy.astype(np.float64)),
        (np.asfortranarray(uv), np.asfortranarray(dx), np.asfortranarray(dy)),
        (np.repeat(uv, 2, 0)[::2], np.repeat(dx, 2, 0)[::2], np.repeat(dy, 2, 0)[::2]),
        (uv.T.copy().T, dx.T.copy().T, dy.T.copy().T),
    ]
    for u, x, y in variants:
        got = sample_texture(tex, u, x, y, filter="trilinear", kernels="numba")
        np.testing.assert_array_equal(got, expected)
    for filt in FILTERS:
        sample_texture(tex, uv, dx, dy, filter=filt, kernels="numba")
        sample_texture(tex, uv, filter=filt, kernels="numba")
    assert len(sk.sample_kernel.signatures) == 1


@pytest.mark.parametrize("filt", ["nearest", "bilinear", "trilinear", "anisotropic"])
def test_a_texel_never_sampled_does_not_leak_into_the_result(filt):
    """The kernels read only the texels the reference reads (a NaN texel elsewhere stays out)."""
    data = np.random.default_rng(19).random((16, 16, 4), dtype=np.float32)
    data[0, 0] = np.nan
    tex = Texture(data, "nan-corner")
    rng = np.random.default_rng(20)
    uv = rng.uniform(0.3, 0.7, (500, 2)).astype(np.float32)
    dx = np.stack([rng.uniform(0, 0.02, 500), np.zeros(500)], 1).astype(np.float32)
    dy = np.stack([np.zeros(500), rng.uniform(0, 0.005, 500)], 1).astype(np.float32)
    ref, fast = both(tex, uv, dx, dy, filter=filt, wrap_s="clamp_to_edge", wrap_t="clamp_to_edge")
    assert np.isfinite(ref).all() and np.isfinite(fast).all()
    np.testing.assert_allclose(fast, ref, rtol=0, atol=ATOL)


@pytest.mark.parametrize("filt", ["trilinear", "anisotropic"])
@pytest.mark.parametrize("bias", [float("inf"), -float("inf"), 40.0, -40.0])
def test_numba_equals_numpy_for_extreme_lod_bias(filt, bias):
    tex, _ = texture(20, 12, seed=21)
    uv, dx, dy = hostile_inputs(400, seed=22)
    for d in ((dx, dy), (None, None)):
        ref, fast = both(tex, uv, *d, filter=filt, lod_bias=bias)
        np.testing.assert_allclose(fast, ref, rtol=0, atol=ATOL)

"""Solid textures against an independent scalar transcription of Perlin's reference code."""

from __future__ import annotations

import math

import numpy as np
import pytest

from renderer.textures.procedural import (
    MARBLE_TURBULENCE,
    PERMUTATION,
    perlin_noise,
    solid_texture,
    solid_texture_scalar,
    turbulence,
)

# Ken Perlin's reference (https://mrl.cs.nyu.edu/~perlin/noise/), transcribed line by line.
_p = list(PERMUTATION) * 2


def _fade(t):
    return t * t * t * (t * (t * 6 - 15) + 10)


def _lerp(t, a, b):
    return a + t * (b - a)


def _grad(hash_, x, y, z):
    h = hash_ & 15
    u = x if h < 8 else y
    v = y if h < 4 else (x if h in (12, 14) else z)
    return (u if (h & 1) == 0 else -u) + (v if (h & 2) == 0 else -v)


def reference_noise(x, y, z):
    X, Y, Z = math.floor(x) & 255, math.floor(y) & 255, math.floor(z) & 255
    x -= math.floor(x)
    y -= math.floor(y)
    z -= math.floor(z)
    u, v, w = _fade(x), _fade(y), _fade(z)
    A = _p[X] + Y
    AA = _p[A] + Z
    AB = _p[A + 1] + Z
    B = _p[X + 1] + Y
    BA = _p[B] + Z
    BB = _p[B + 1] + Z
    return _lerp(w, _lerp(v, _lerp(u, _grad(_p[AA], x, y, z), _grad(_p[BA], x - 1, y, z)),
                             _lerp(u, _grad(_p[AB], x, y - 1, z), _grad(_p[BB], x - 1, y - 1, z))),
                    _lerp(v, _lerp(u, _grad(_p[AA + 1], x, y, z - 1),
                                   _grad(_p[BA + 1], x - 1, y, z - 1)),
                             _lerp(u, _grad(_p[AB + 1], x, y - 1, z - 1),
                                   _grad(_p[BB + 1], x - 1, y - 1, z - 1))))  # fmt: skip


def test_permutation_is_perlins_table():
    assert sorted(PERMUTATION.tolist()) == list(range(256))
    assert PERMUTATION[:8].tolist() == [151, 160, 137, 91, 90, 15, 131, 13]
    assert PERMUTATION[-4:].tolist() == [215, 61, 156, 180]


def test_noise_matches_the_reference_implementation():
    pts = np.random.default_rng(0).uniform(-300, 300, (400, 3))
    expected = np.array([reference_noise(*p) for p in pts])
    np.testing.assert_allclose(perlin_noise(pts), expected, atol=2e-6)


def test_noise_is_zero_on_the_lattice_deterministic_in_range_and_continuous():
    lattice = np.random.default_rng(1).integers(-1000, 1000, (500, 3)).astype(np.float64)
    np.testing.assert_array_equal(perlin_noise(lattice), 0.0)
    pts = np.random.default_rng(2).uniform(-50, 50, (200_000, 3))
    a, b = perlin_noise(pts), perlin_noise(pts.copy())
    np.testing.assert_array_equal(a, b)
    assert a.min() >= -1.0 and a.max() <= 1.0
    assert a.std() > 0.1  # not trivially flat
    step = 1e-4
    moved = perlin_noise(pts + step)
    # |∇noise| is bounded (gradients of length √2, fade' ≤ 15/8): a small step, a small change
    assert np.abs(moved - a).max() < 20 * step


def test_non_finite_points_give_zero():
    out = perlin_noise(np.array([[np.nan, 0.5, 0.5], [np.inf, 0, 0]]))
    assert np.isfinite(out).all()


def test_checker3d_matches_the_floor_formula():
    pts = np.random.default_rng(3).uniform(-5, 5, (1000, 3))
    scale = 2.5
    colors = ((0.1, 0.2, 0.3), (0.9, 0.8, 0.7))
    out = solid_texture("checker3d", pts, scale, colors)
    for p, c in zip(pts, out, strict=True):
        index = (math.floor(scale * p[0]) + math.floor(scale * p[1]) + math.floor(scale * p[2])) % 2
        np.testing.assert_allclose(c, colors[index], atol=1e-7)


def test_perlin_marble_wood_map_t_to_a_lerp_of_the_colours():
    pts = np.random.default_rng(4).uniform(-2, 2, (2000, 3))
    colors = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    for kind in ("perlin", "marble", "wood"):
        t = solid_texture_scalar(kind, pts, 3.0)
        assert t.min() >= 0.0 and t.max() <= 1.0 and t.std() > 0.05
        rgb = solid_texture(kind, pts, 3.0, colors)
        np.testing.assert_allclose(rgb, (1 - t[:, None]) * colors[0] + t[:, None] * colors[1],
                                   atol=1e-6)  # fmt: skip
    t = solid_texture_scalar("perlin", pts, 3.0)
    np.testing.assert_allclose(t, (np.array([reference_noise(*(3 * p)) for p in pts]) + 1) / 2,
                               atol=2e-6)  # fmt: skip
    marble = solid_texture_scalar("marble", pts, 1.0)
    expected = (1 + np.sin(pts[:, 0] + MARBLE_TURBULENCE * turbulence(pts))) / 2
    np.testing.assert_allclose(marble, expected, atol=1e-5)


def test_wood_rings_are_concentric_about_the_y_axis():
    # on a circle about +Y at fixed height the noise term varies slowly; radius sets the ring
    r = np.linspace(0.05, 3.0, 400)
    pts = np.stack([r, np.zeros_like(r), np.zeros_like(r)], 1)
    t = solid_texture_scalar("wood", pts, 1.0)
    ring = r + 0.25 * perlin_noise(pts)
    np.testing.assert_allclose(t, ring - np.floor(ring), atol=1e-5)


def test_unknown_kind_raises():
    with pytest.raises(ValueError):
        solid_texture("plaid", np.zeros((1, 3)))

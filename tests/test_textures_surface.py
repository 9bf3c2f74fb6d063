"""Normal mapping, bump mapping, tangent generation and uv projections (expected by hand)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from renderer.scene.meshops import generate_tangents
from renderer.shading.surface import (
    bump_map_normal,
    height_gradient,
    perturb_normal_tangent_space,
    project_uvs,
)
from renderer.textures import Texture


def unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


def test_constant_tilted_normal_map_gives_that_normal_in_world_space():
    # a known, rotated TBN: T = +Z, N = +X, w = −1 → B = −cross(N, T) = −(X × Z) = +Y
    n_ts = unit([0.3, -0.2, 0.9])
    rgb = (n_ts + 1) / 2
    m = 50
    N = np.tile([1.0, 0, 0], (m, 1))
    T = np.tile([0, 0, 1.0, -1.0], (m, 1))
    out = perturb_normal_tangent_space(N, T, np.tile(rgb, (m, 1)), 1.0)
    expected = unit(n_ts[0] * np.array([0, 0, 1]) + n_ts[1] * np.array([0, 1, 0])
                    + n_ts[2] * np.array([1, 0, 0]))  # fmt: skip
    np.testing.assert_allclose(out, np.tile(expected, (m, 1)), atol=1e-6)
    # scale multiplies x and y before normalizing
    out2 = perturb_normal_tangent_space(N[:1], T[:1], rgb[None], 0.5)
    e2 = unit(0.5 * n_ts[0] * np.array([0, 0, 1]) + 0.5 * n_ts[1] * np.array([0, 1, 0])
              + n_ts[2] * np.array([1, 0, 0]))  # fmt: skip
    np.testing.assert_allclose(out2[0], e2, atol=1e-6)
    # the flat normal-map colour (0.5, 0.5, 1) leaves the normal alone
    flat = perturb_normal_tangent_space(N, T, np.tile([0.5, 0.5, 1.0], (m, 1)))
    np.testing.assert_allclose(flat, N, atol=1e-7)


def test_linear_height_ramp_bump_maps_to_the_expected_constant_tilt():
    # plane z = 0, n = +Z; world x = L·u; height h = u; displacement s·h along n
    L, s = 2.0, 0.3
    ramp = np.tile(((np.arange(64) + 0.5) / 64)[None, :, None], (4, 1, 4)).astype(np.float32)
    tex = Texture(ramp, "ramp")
    m = 40
    uv = np.stack([np.linspace(0.2, 0.8, m), np.full(m, 0.5)], 1).astype(np.float32)
    a, b = 0.01, 0.02  # uv per pixel
    duv_dx = np.tile([a, 0.0], (m, 1)).astype(np.float32)
    duv_dy = np.tile([0.0, b], (m, 1)).astype(np.float32)
    hx, hy = height_gradient(tex, uv, duv_dx, duv_dy, wrap_s="clamp_to_edge")
    np.testing.assert_allclose(hx, a, atol=1e-6)
    np.testing.assert_allclose(hy, 0.0, atol=1e-7)
    dpdx = np.tile([L * a, 0.0, 0.0], (m, 1))
    dpdy = np.tile([0.0, -L * b, 0.0], (m, 1))  # screen y down, v down the image → world −y
    out = bump_map_normal(np.tile([0, 0, 1.0], (m, 1)), dpdx, dpdy, hx, hy, s)
    # surface z = s·x/L → normal ∝ (−s/L, 0, 1)
    np.testing.assert_allclose(out, np.tile(unit([-s / L, 0, 1]), (m, 1)), atol=1e-5)
    # screen orientation does not matter: flipping screen y flips det and gives the same normal
    out_flip = bump_map_normal(np.tile([0, 0, 1.0], (m, 1)), dpdx, -dpdy, hx, -hy, s)
    np.testing.assert_allclose(out_flip, out, atol=1e-6)


def grid(n: int = 5):
    ys, xs = np.mgrid[0:n, 0:n].astype(float)
    positions = np.stack([xs.ravel(), ys.ravel(), np.zeros(n * n)], 1)
    normals = np.tile([0, 0, 1.0], (n * n, 1))
    quads = [(j * n + i, j * n + i + 1, (j + 1) * n + i + 1, (j + 1) * n + i)
             for j in range(n - 1) for i in range(n - 1)]  # fmt: skip
    tris = np.array([t for a, b, c, d in quads for t in ((a, b, c), (a, c, d))])
    return positions, normals, tris


def test_generated_tangents_on_a_planar_grid():
    positions, normals, tris = grid()
    uvs = np.stack([positions[:, 0], -positions[:, 1]], 1) / 4
    tangents = generate_tangents(positions, normals, uvs, tris)
    np.testing.assert_allclose(tangents[:, :3], np.tile([1, 0, 0], (25, 1)), atol=1e-6)
    np.testing.assert_array_equal(tangents[:, 3], 1.0)  # B = cross(N, T) = +Y: image up
    # mirrored in u: T = −X and the frame flips handedness
    mirrored = generate_tangents(positions, normals, uvs * [-1, 1], tris)
    np.testing.assert_allclose(mirrored[:, :3], np.tile([-1, 0, 0], (25, 1)), atol=1e-6)
    np.testing.assert_array_equal(mirrored[:, 3], -1.0)
    # v up the image (uv = (x, y)): T = +X, B must point to −Y → w = −1
    flipped = generate_tangents(positions, normals, positions[:, :2] / 4, tris)
    np.testing.assert_array_equal(flipped[:, 3], -1.0)


def test_generated_tangents_are_orthogonal_to_curved_normals_and_survive_degenerate_uvs():
    positions, normals, tris = grid()
    bent = normals + np.stack([positions[:, 0] * 0.1, np.zeros(25), np.zeros(25)], 1)
    bent /= np.linalg.norm(bent, axis=1, keepdims=True)
    uvs = np.stack([positions[:, 0], -positions[:, 1]], 1)
    t = generate_tangents(positions, bent, uvs, tris)
    np.testing.assert_allclose((t[:, :3] * bent).sum(1), 0.0, atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(t[:, :3], axis=1), 1.0, atol=1e-6)
    zero = generate_tangents(positions, normals, np.zeros((25, 2)), tris)
    assert np.isfinite(zero).all()
    np.testing.assert_allclose((zero[:, :3] * normals).sum(1), 0.0, atol=1e-6)


def test_project_uvs():
    pts = np.array([[0, 0, 0], [2, 0, 0], [2, 1, 0], [0, 1, 0]], float)  # in the XY plane
    np.testing.assert_allclose(project_uvs(pts, None, "planar"),
                               [[0, 0.5], [1, 0.5], [1, 0], [0, 0]])  # fmt: skip
    ground = np.array([[-1, 0, -1], [1, 0, -1], [1, 0, 1]], float)  # XZ plane: seen from above
    np.testing.assert_allclose(project_uvs(ground, None, "planar"), [[0, 0], [1, 0], [1, 1]])
    ring = np.array([[0, 0, -1], [1, 0, 0], [-1, 0, 0], [0, 2, 1]], float)  # centre (0, 1, 0)
    cyl = project_uvs(ring, None, "cylindrical")
    np.testing.assert_allclose(cyl[:, 0], [0.5, 0.75, 0.25, 1.0], atol=1e-7)
    np.testing.assert_allclose(cyl[:, 1], [1, 1, 1, 0], atol=1e-7)
    sphere = np.array([[0, 1, 0], [0, -1, 0], [0, 0, -1], [1, 0, 0], [-1, 0, 0], [0, 0, 1]], float)
    sph = project_uvs(sphere, None, "spherical")
    np.testing.assert_allclose(sph[:, 1], [0, 1, 0.5, 0.5, 0.5, 0.5], atol=1e-7)
    np.testing.assert_allclose(sph[2:, 0], [0.5, 0.75, 0.25, 1.0], atol=1e-7)  # poles: any u
    # box: a unit cube's +Z face is (x, −y), its +X face (−z, −y)
    cube = np.array([[0, 0, 1], [1, 1, 1], [1, 0, 0], [1, 1, 1]], float)
    normals = np.array([[0, 0, 1], [0, 0, 1], [1, 0, 0], [1, 0, 0]], float)
    box = project_uvs(cube, normals, "box")
    np.testing.assert_allclose(box, [[0, 1], [1, 0], [1, 1], [0, 0]], atol=1e-7)
    with pytest.raises(ValueError):
        project_uvs(cube, normals, "conical")
    assert math.isfinite(float(project_uvs(np.zeros((3, 3)), None, "spherical").sum()))


def test_normal_map_texture_through_generated_tangents_on_a_grid():
    # a normal map whose texels all hold n_ts = (0.6, 0, 0.8): tilted towards +u (image right)
    texel = (np.array([0.6, 0.0, 0.8]) + 1) / 2
    data = np.ones((4, 4, 4), np.float32)
    data[..., :3] = texel
    tex = Texture(data, "normal")
    positions, normals, tris = grid()
    uvs = np.stack([positions[:, 0], -positions[:, 1]], 1) / 4
    tangents = generate_tangents(positions, normals, uvs, tris)
    from renderer.textures import sample_texture

    sampled = sample_texture(tex, uvs.astype(np.float32), filter="bilinear")[:, :3]
    out = perturb_normal_tangent_space(normals, tangents, sampled, 1.0)
    # T = +X, so the world normal tilts towards +X: (0.6, 0, 0.8)
    np.testing.assert_allclose(out, np.tile([0.6, 0.0, 0.8], (25, 1)), atol=1e-6)
    # green up the image (+Y world): n_ts = (0, 0.6, 0.8) → world (0, 0.6, 0.8)
    data[..., :3] = (np.array([0.0, 0.6, 0.8]) + 1) / 2
    sampled = sample_texture(Texture(data, "n2"), uvs.astype(np.float32), filter="nearest")
    out = perturb_normal_tangent_space(normals, tangents, sampled[:, :3], 1.0)
    np.testing.assert_allclose(out, np.tile([0.0, 0.6, 0.8], (25, 1)), atol=1e-6)

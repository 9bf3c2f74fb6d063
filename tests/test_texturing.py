"""Texture mapping through the whole pipeline, against the analytic texel, formula or pattern."""

from __future__ import annotations

import base64

import numpy as np

from renderer.outputs import linear_to_srgb
from renderer.render import render
from renderer.scene.native import load_native
from renderer.settings import RenderSettings
from tests.helpers import pixel_rays, png_base64, unit_sphere_hits


def _checker(n: int, texels_per_check: int = 1) -> np.ndarray:
    i, j = np.mgrid[0:n, 0:n] // texels_per_check
    return np.repeat((((i + j) % 2) * 255).astype(np.uint8)[..., None], 3, axis=2)


def _plane(texture: dict, uvs, positions, **material) -> dict:
    return {
        "meshes": [
            {
                "type": "mesh",
                "positions": positions,
                "indices": [[0, 1, 2], [0, 2, 3]],
                "uvs": uvs,
                "material": 0,
            }
        ],
        "materials": [
            {"unlit": True, "color": [1, 1, 1], "textures": {"base_color": texture}, **material}
        ],
    }


def test_nearest_checkerboard_at_a_grazing_angle_matches_the_analytic_texel():
    n, tiles = 8, 4.0
    # Ground plane y = -1, x in [-20, 20], z in [-1, -41]; u along x, v along -z.
    pos = [[-20, -1, -1], [20, -1, -1], [20, -1, -41], [-20, -1, -41]]
    uvs = [[0, 0], [tiles, 0], [tiles, tiles], [0, tiles]]
    doc = _plane({"image": png_base64(_checker(n))}, uvs, pos)
    w, h, fov = 160, 120, 60.0
    cam = {"eye": [0, 0, 0], "target": [0, -0.35, -1], "yfov_deg": fov, "zfar": 100}
    settings = RenderSettings(
        width=w, height=h, camera=cam, shading="unlit", texture_filter="nearest"
    )
    result = render(load_native(doc), settings)
    affine = render(load_native(doc), settings.model_copy(update={"interpolation": "affine"}))
    # Analytic: hit the plane along each pixel's ray, find the texel the uv falls in.
    from renderer.pipeline.camera import resolve_camera

    view = resolve_camera(load_native(doc), settings).view
    rays = pixel_rays(w, h, fov) @ view[:3, :3]
    t = -1.0 / rays[..., 1]
    x, z = t * rays[..., 0], t * rays[..., 2]
    inside = (rays[..., 1] < 0) & (np.abs(x) < 20) & (z < -1) & (z > -41)
    u, v = (x + 20) / 40 * tiles, (-1 - z) / 40 * tiles
    texel = (np.floor(u * n).astype(int) + np.floor(v * n).astype(int)) % 2
    got = result.color[..., 0]
    assert inside.sum() > 5000
    assert (np.abs(got[inside] - texel[inside]) < 1e-6).mean() >= 0.99
    wrong_affine = (np.abs(affine.color[..., 0][inside] - texel[inside]) > 0.5).mean()
    assert wrong_affine > 0.2


def _facing_square(texture: dict, pixels: int, **settings) -> np.ndarray:
    """A square filling an orthographic view of ``pixels``², uv 0..1 across it."""
    pos = [[-1, -1, -2], [1, -1, -2], [1, 1, -2], [-1, 1, -2]]
    uvs = [[0, 1], [1, 1], [1, 0], [0, 0]]
    doc = _plane(texture, uvs, pos)
    cam = {"eye": [0, 0, 0], "target": [0, 0, -1], "projection": "orthographic", "ymag": 1.0}
    s = RenderSettings(width=pixels, height=pixels, camera=cam, shading="unlit", **settings)
    return render(load_native(doc), s).color


def test_minified_one_texel_checkerboard_is_grey_under_trilinear_and_aliases_under_nearest():
    texture = {"image": png_base64(_checker(256))}
    tri = _facing_square(texture, 32, texture_filter="trilinear")[..., 0]
    near = _facing_square(texture, 32, texture_filter="nearest")[..., 0]
    assert abs(tri.mean() - 0.5) < 0.02 and tri.std() < 0.03
    assert near.std() > 0.3 or abs(near.mean() - 0.5) > 0.3


def test_summed_area_at_exact_4x_minification_equals_the_block_means():
    rng = np.random.default_rng(3)
    img = rng.integers(0, 256, (64, 64, 3), dtype=np.uint8)
    got = _facing_square({"image": png_base64(img)}, 16, texture_filter="summed_area")[..., :3]
    c = img.astype(np.float64) / 255.0
    linear = np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)
    means = linear.reshape(16, 4, 16, 4, 3).mean(axis=(1, 3))
    assert np.abs(got - means).max() < 1e-4


def test_constant_normal_map_shades_like_the_tilted_normal():
    # Tangent-space normal (0.3, 0, 1) normalized, encoded as an 8-bit texel.
    n_ts = np.array([0.3, 0.0, 1.0]) / np.linalg.norm([0.3, 0.0, 1.0])
    texel = np.rint((n_ts * 0.5 + 0.5) * 255).astype(np.uint8)
    decoded = texel / 255.0 * 2 - 1
    decoded /= np.linalg.norm(decoded)
    img = np.tile(texel, (4, 4, 1))
    pos = [[-1, -1, -2], [1, -1, -2], [1, 1, -2], [-1, 1, -2]]
    uvs = [[0, 1], [1, 1], [1, 0], [0, 0]]
    light = [{"type": "directional", "direction": [-0.6, -0.2, -1.0], "intensity": 1.0}]
    base = {
        "meshes": [
            {
                "type": "mesh",
                "positions": pos,
                "indices": [[0, 1, 2], [0, 2, 3]],
                "uvs": uvs,
                "material": 0,
            }
        ],
        "lights": light,
        "camera": {"eye": [0, 0, 0], "target": [0, 0, -1], "yfov_deg": 40},
    }
    phong = {"kd": [0.8, 0.8, 0.8], "ks": [0.5, 0.5, 0.5], "shininess": 16}
    mapped = {**base, "materials": [{**phong, "textures": {"normal": {"image": png_base64(img)}}}]}
    # The tangent is +X (u grows with x) and the bitangent +Y (v grows downwards): the
    # world normal is (x, y, z) of the tangent-space normal.
    tilted_mesh = {**base["meshes"][0], "normals": [decoded.tolist()] * 4, "material": 0}
    tilted = {**base, "meshes": [tilted_mesh], "materials": [phong]}
    s = RenderSettings(width=24, height=24)
    a = render(load_native(mapped), s).color
    b = render(load_native(tilted), s).color
    assert np.abs(a - b).max() < 1e-5
    flat = render(load_native({**base, "materials": [phong]}), s).color
    assert np.abs(a - flat).max() > 0.05


def test_mirror_sphere_reflects_the_environment_analytically():
    # Environment whose linear colour at direction d is 0.5 + 0.5 d (smooth, so bilinear
    # filtering is nearly exact); docs/textures.md's equirectangular mapping.
    H, W = 128, 256
    v, u = (np.mgrid[0:H, 0:W] + 0.5) / np.array([H, W])[:, None, None]
    phi, theta = (u - 0.5) * 2 * np.pi, v * np.pi
    d = np.stack([np.sin(theta) * np.sin(phi), np.cos(theta), -np.sin(theta) * np.cos(phi)], -1)
    srgb = np.rint(linear_to_srgb(0.5 + 0.5 * d) * 255).astype(np.uint8)
    env = {"image": png_base64(srgb), "intensity": 1.0}
    doc = {
        "meshes": [
            {
                "type": "sphere",
                "segments": 256,
                "rings": 128,
                "translation": [0, 0, -4],
                "material": 0,
            }
        ],
        "materials": [{"kd": [0, 0, 0], "ka": [0, 0, 0], "ks": [1, 1, 1], "shininess": 1e9}],
        "camera": {"eye": [0, 0, 0], "target": [0, 0, -1], "yfov_deg": 40},
    }
    w = 96
    s = RenderSettings(width=w, height=w, environment=env, headlight=False)
    result = render(load_native(doc), s)
    c = np.array([0, 0, -4.0])
    rays, t, disc = unit_sphere_hits(w, w, 40, c)
    ok = disc > 0.05
    normal = rays * t[:, None] - c
    reflected = rays - 2 * (rays * normal).sum(1, keepdims=True) * normal
    expected = 0.5 + 0.5 * reflected
    got = result.color.reshape(-1, 4)[:, :3]
    assert ok.sum() > 1500
    assert np.median(np.abs(got[ok] - expected[ok])) < 0.01
    assert np.percentile(np.abs(got[ok] - expected[ok]), 95) < 0.05


def test_environment_background_fills_empty_pixels():
    img = np.zeros((8, 16, 3), np.uint8)
    img[:4] = (255, 0, 0)  # sky red (upper hemisphere), ground black
    env = {"image": png_base64(img)}
    doc = {
        "meshes": [{"type": "cube", "size": 0.2, "translation": [0, 0, -5]}],
        "camera": {"eye": [0, 0, 0], "target": [0, 0.4, -1], "yfov_deg": 30},
    }
    s = RenderSettings(width=32, height=32, environment=env, background="environment")
    result = render(load_native(doc), s)
    assert np.allclose(result.color[0, 16], [1, 0, 0, 1], atol=1e-3)
    assert np.all(result.color[..., 3] == 1.0)


def test_checker3d_solid_texture_on_a_sphere_matches_the_pattern():
    colors = [[0, 0, 0], [1, 1, 1]]
    doc = {
        "meshes": [
            {
                "type": "sphere",
                "segments": 256,
                "rings": 128,
                "translation": [0, 0, -4],
                "material": 0,
            }
        ],
        "materials": [
            {
                "unlit": True,
                "color": [1, 1, 1],
                "solid_texture": {"type": "checker3d", "scale": 2.0, "colors": colors},
            }
        ],
        "camera": {"eye": [0, 0, 0], "target": [0, 0, -1], "yfov_deg": 40},
    }
    w = 128
    result = render(load_native(doc), RenderSettings(width=w, height=w, shading="unlit"))
    c = np.array([0, 0, -4.0])
    rays, t, disc = unit_sphere_hits(w, w, 40, c)
    ok = disc > 0.05
    p = rays * t[:, None] - c  # object space
    expected = np.floor(2 * p).astype(int).sum(axis=1) % 2
    got = result.color.reshape(-1, 4)[:, 0]
    assert (np.abs(got[ok] - expected[ok]) < 1e-6).mean() > 0.97


def test_texture_errors_name_the_texture():
    import pytest

    from renderer.errors import SceneError

    doc = _plane(
        {"image": base64.b64encode(b"not an image at all").decode()},
        [[0, 0], [1, 0], [1, 1], [0, 1]],
        [[-1, -1, -2], [1, -1, -2], [1, 1, -2], [-1, 1, -2]],
    )
    with pytest.raises(SceneError) as exc:
        render(load_native(doc), RenderSettings(width=8, height=8))
    assert "/materials/0/textures/base_color" in str(exc.value.errors[0]["loc"])


def test_a_texture_reading_a_missing_uv_set_is_an_error_naming_it():
    import pytest

    from renderer.errors import SceneError

    tex = {"image": png_base64(_checker(4)), "texcoord": 1}
    doc = _plane(
        tex, [[0, 0], [1, 0], [1, 1], [0, 1]], [[-1, -1, -2], [1, -1, -2], [1, 1, -2], [-1, 1, -2]]
    )
    with pytest.raises(SceneError) as exc:
        load_native(doc)
    assert exc.value.errors[0]["loc"] == ["scene", "meshes", 0, "uvs1"]
    assert "/materials/0/textures/base_color" in exc.value.errors[0]["msg"]
    doc["meshes"][0].pop("uvs")
    doc["materials"][0]["textures"]["base_color"]["texcoord"] = 0
    with pytest.raises(SceneError):
        load_native(doc)
    doc["materials"][0]["uv_projection"] = "planar"
    load_native(doc)  # a projection provides the uvs

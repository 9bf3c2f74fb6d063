"""Non-photorealistic rendering (issue 11): toon shading, hatching and outlines, each against
values computed independently — the analytic N·L of a sphere, the analytic silhouette and
crease of a cube."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydantic import ValidationError

from renderer.errors import SettingsError
from renderer.pipeline.render import render
from renderer.scene.native import load_native
from renderer.settings import RenderSettings
from renderer.shading.npr import TAM_TONES, builtin_tonal_art_map
from renderer.textures.images import srgb_to_linear
from tests.helpers import camera_at_origin, png_base64, unit_sphere_hits

SIZE = 64
YFOV = 50.0
CENTRE = np.array([0.0, 0.0, -3.0])
TOWARDS_LIGHT = np.array([1.0, 0.0, 1.0]) / math.sqrt(2.0)


def lit_sphere(material: dict) -> dict:
    """A fine unit sphere 3 m in front of a camera at the origin, one white directional light
    from the upper right front (L = (1, 0, 1)/√2)."""
    return {
        "meshes": [
            {
                "type": "sphere",
                "radius": 1.0,
                "segments": 192,
                "rings": 96,
                "translation": CENTRE.tolist(),
                "material": 0,
            }
        ],
        "materials": [material],
        "lights": [{"type": "directional", "direction": (-TOWARDS_LIGHT).tolist()}],
        "camera": camera_at_origin(YFOV),
    }


def analytic_intensity(margin: float) -> tuple[np.ndarray, np.ndarray]:
    """(t = clamp(N·L, 0, 1) per pixel (H·W,), pixels safely inside the silhouette)."""
    rays, dist, disc = unit_sphere_hits(SIZE, SIZE, YFOV, CENTRE)
    normals = rays * dist[:, None] - CENTRE
    t = np.clip(normals @ TOWARDS_LIGHT, 0.0, 1.0)
    return t, disc > margin


def render_flat(doc: dict, **settings) -> np.ndarray:
    base = {"width": SIZE, "height": SIZE, "ambient": [0, 0, 0]}
    result = render(load_native(doc), RenderSettings(**{**base, **settings}))
    return result.color.reshape(-1, 4)


KD = 0.8
PLAIN = {"kd": [KD, KD, KD], "ka": [0, 0, 0], "ks": [0, 0, 0]}


@pytest.mark.parametrize("bands", [3, 5])
def test_toon_sphere_has_exactly_bands_colours_each_from_the_analytic_n_dot_l(bands: int) -> None:
    color = render_flat(lit_sphere(PLAIN), shading="toon", toon={"bands": bands})
    covered = color[:, 3] == 1.0
    assert len(np.unique(color[covered, :3], axis=0)) == bands
    t, inside = analytic_intensity(0.05)
    scaled = t * bands
    band = np.minimum(np.floor(scaled), bands - 1)
    # away from the band boundaries (the mesh's normals differ from the sphere's by < 1e-3)
    clear = inside & (np.abs(scaled - np.round(scaled)) > 0.02)
    assert clear.sum() > 0.5 * inside.sum()
    expected = np.float32(KD) * ((band + 0.5) / bands).astype(np.float32)
    np.testing.assert_allclose(color[clear, 0], expected[clear], rtol=1e-6)
    np.testing.assert_array_equal(color[clear, 0], color[clear, 2])


def test_toon_uploaded_ramp_replaces_the_bands() -> None:
    ramp = np.array([[[20, 0, 0], [90, 40, 0], [160, 120, 30], [250, 230, 200]]], np.uint8)
    color = render_flat(
        lit_sphere({**PLAIN, "kd": [1, 1, 1]}), shading="toon", toon={"ramp": png_base64(ramp)}
    )
    t, inside = analytic_intensity(0.05)
    scaled = t * 4
    clear = inside & (np.abs(scaled - np.round(scaled)) > 0.02)
    band = np.minimum(np.floor(scaled), 3).astype(int)
    linear = srgb_to_linear(ramp[0] / 255.0)
    np.testing.assert_allclose(color[clear, :3], linear[band[clear]], rtol=1e-5)


def test_toon_specular_adds_ks_where_the_highlight_is() -> None:
    material = {**PLAIN, "ks": [0.5, 0.5, 0.5], "shininess": 10}
    plain = render_flat(lit_sphere(material), shading="toon")
    lit = render_flat(lit_sphere(material), shading="toon", toon={"specular": True})
    extra = lit[:, 0] - plain[:, 0]
    assert set(np.round(np.unique(extra), 6)) == {0.0, 0.5}
    assert 0 < (extra > 0).sum() < 0.2 * (plain[:, 3] == 1).sum()


def test_hatching_blends_the_two_tones_around_the_analytic_intensity() -> None:
    greys = np.array([255, 150, 60, 0], np.uint8)  # constant tones, lightest first
    tones = [png_base64(np.full((8, 8), g, np.uint8)) for g in greys]
    color = render_flat(
        lit_sphere({"color": [1, 1, 1, 1]}), shading="hatching", hatching={"tones": tones}
    )
    t, inside = analytic_intensity(0.05)
    p = (1.0 - t) * 3
    lower = np.minimum(np.floor(p), 2).astype(int)
    w = p - lower
    linear = srgb_to_linear(greys / 255.0)
    expected = linear[lower] * (1 - w) + linear[lower + 1] * w
    np.testing.assert_allclose(color[inside, 1], expected[inside], atol=4e-3)
    assert np.abs(color[inside, 1] - expected[inside]).mean() < 1e-3


def test_builtin_tonal_art_map_is_nested_and_darkens() -> None:
    tones = builtin_tonal_art_map()
    assert len(tones) == TAM_TONES
    ink = [tex.levels[0][..., 0] < 0.5 for tex in tones]
    assert not ink[0].any()
    for lighter, darker in zip(ink, ink[1:], strict=False):
        assert (darker >= lighter).all() and darker.sum() > lighter.sum()


def test_hatching_builtin_map_follows_the_light() -> None:
    color = render_flat(lit_sphere({"color": [1, 1, 1, 1]}), shading="hatching")
    t, inside = analytic_intensity(0.05)
    bright, dark = inside & (t > 0.95), inside & (t < 0.05)
    assert bright.sum() > 20 and dark.sum() > 20
    assert color[bright, 0].mean() > 0.9  # nearly blank paper
    assert color[dark, 0].mean() < 0.5  # cross-hatched


# --- outlines ------------------------------------------------------------------------------

CUBE_PX = 32.0
"""Pixels per metre of the orthographic view below (ymag 1 over 64 rows)."""


def cube_outline_pixels(samples: int = 1, **outlines) -> np.ndarray:
    """A unit cube turned 45° about +Y, seen orthographically from +Z (unlit white), with red
    outlines: the (H, W) mask of red pixels."""
    doc = {
        "meshes": [{"type": "cube", "size": 1.0, "rotation": [0, 0.38268343, 0, 0.92387953]}],
        "materials": [{"color": [1, 1, 1, 1], "unlit": True}],
        "camera": {
            "eye": [0, 0, 5],
            "target": [0, 0, 0],
            "projection": "orthographic",
            "ymag": 1.0,
        },
    }
    settings = {
        "shading": "unlit",
        "samples": samples,
        "outlines": {"color": [1, 0, 0, 1], **outlines},
    }
    color = render_flat(doc, **settings).reshape(SIZE, SIZE, 4)
    return (color[..., 0] == 1.0) & (color[..., 1] == 0.0)


def analytic_cube_cover() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(x, y) of every pixel centre in metres, and the cube's analytic cover: the silhouette
    rectangle |x| < √2/2, |y| < 1/2."""
    centres = (np.arange(SIZE) + 0.5 - SIZE / 2) / CUBE_PX
    x, y = np.meshgrid(centres, -centres)
    return x, y, (np.abs(x) < math.sqrt(0.5)) & (np.abs(y) < 0.5)


def analytic_cube_edges() -> np.ndarray:
    """Edge pixels from the analytic outline: the silhouette's ring of covered pixels next to
    uncovered ones, and the vertical crease x = 0 (the columns on both sides of it)."""
    x, _, covered = analytic_cube_cover()
    padded = np.pad(covered, 1)
    all_neighbours = padded[:-2, 1:-1] & padded[2:, 1:-1] & padded[1:-1, :-2] & padded[1:-1, 2:]
    crease = np.abs(x) < 1.0 / CUBE_PX
    return covered & (~all_neighbours | crease)


def dilate(mask: np.ndarray, radius: float) -> np.ndarray:
    out = np.zeros_like(mask)
    reach = int(radius)
    for dy in range(-reach, reach + 1):
        for dx in range(-reach, reach + 1):
            if dx * dx + dy * dy <= radius * radius:
                out |= np.roll(np.roll(mask, dy, axis=0), dx, axis=1)
    return out


def test_outlines_are_exactly_the_analytic_silhouette_and_crease() -> None:
    expected = analytic_cube_edges()
    np.testing.assert_array_equal(cube_outline_pixels(), expected)


def test_outline_width_is_in_output_pixels_at_any_samples() -> None:
    expected = dilate(analytic_cube_edges(), 1.0)
    np.testing.assert_array_equal(cube_outline_pixels(width_px=3), expected)
    np.testing.assert_array_equal(cube_outline_pixels(width_px=3, samples=4), expected)


def test_outlines_without_creases_or_silhouettes() -> None:
    x, y, covered = analytic_cube_cover()
    crease = covered & (np.abs(x) < 1.0 / CUBE_PX)
    np.testing.assert_array_equal(cube_outline_pixels(silhouette=False), crease)
    padded = np.pad(covered, 1)
    inner = padded[:-2, 1:-1] & padded[2:, 1:-1] & padded[1:-1, :-2] & padded[1:-1, 2:]
    np.testing.assert_array_equal(cube_outline_pixels(crease_deg=None), covered & ~inner)


def test_bad_npr_settings_name_the_field() -> None:
    for bad, loc in [
        ({"toon": {"bands": 0}}, ("toon", "bands")),
        ({"outlines": {"width_px": 0.5}}, ("outlines", "width_px")),
        ({"hatching": {"tones": ["x"]}}, ("hatching", "tones")),
        ({"outlines": {"color": [1, 0, 0]}}, ("outlines", "color")),
    ]:
        with pytest.raises(ValidationError) as err:
            RenderSettings(**bad)
        assert err.value.errors()[0]["loc"][:2] == loc
    with pytest.raises(SettingsError) as bad_ramp:
        render_flat(lit_sphere(PLAIN), shading="toon", toon={"ramp": "not base64!"})
    assert bad_ramp.value.errors[0]["loc"] == ["settings", "toon", "ramp"]

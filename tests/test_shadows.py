"""Shadow maps: S_i in the reflectance formula, against the analytic shadow of an occluder."""

from __future__ import annotations

import numpy as np
import pytest

from renderer.render import render
from renderer.scene.native import load_native
from renderer.settings import RenderSettings
from tests.helpers import png_base64

GROUND = {
    "type": "mesh",
    "positions": [[-4, 0, 4], [4, 0, 4], [4, 0, -4], [-4, 0, -4]],
    "indices": [[0, 1, 2], [0, 2, 3]],
    "material": 0,
}
# A 1 × 1 occluder at height 1, centred at (0.5, 1, 0.5), facing up.
BLOCK = {
    "type": "mesh",
    "positions": [[0, 1, 1], [1, 1, 1], [1, 1, 0], [0, 1, 0]],
    "indices": [[0, 1, 2], [0, 2, 3]],
    "material": 1,
}
MATERIALS = [
    {"kd": [1, 1, 1], "ka": [0, 0, 0], "ks": [0, 0, 0]},
    {"kd": [0, 0, 0], "ka": [0, 0, 0], "ks": [0, 0, 0]},
]
# Looking straight down from above, orthographic: pixel = (x, z) on the ground.
CAM = {
    "eye": [0, 10, 0],
    "target": [0, 0, 0],
    "up": [0, 0, -1],
    "projection": "orthographic",
    "ymag": 4.0,
}


def _ground_xz(n: int) -> tuple[np.ndarray, np.ndarray]:
    c = (np.arange(n) + 0.5) / n * 8 - 4
    return np.meshgrid(c, c)  # x along columns, z along rows (row 0 is z = -4)


@pytest.mark.parametrize(
    "light",
    [
        {"type": "directional", "direction": [0, -1, 0]},
        {"type": "directional", "direction": [1, -2, 0]},
        {"type": "point", "position": [0.5, 3, 0.5], "intensity": 9.0},
        {
            "type": "spot",
            "position": [0.5, 3, 0.5],
            "direction": [0, -1, 0],
            "intensity": 9.0,
            "outer_cone_deg": 80,
            "inner_cone_deg": 79,
        },
    ],
)
def test_shadow_of_a_square_occluder_matches_its_analytic_footprint(light):
    doc = {"meshes": [GROUND, BLOCK], "materials": MATERIALS, "lights": [light], "camera": CAM}
    n = 128
    s = RenderSettings(width=n, height=n, shadows=True, cull_backfaces=True)
    shaded = render(load_native(doc), s).color[..., 0]
    unshadowed = render(load_native(doc), s.model_copy(update={"shadows": False})).color[..., 0]
    x, z = _ground_xz(n)
    if light["type"] == "directional":
        d = np.array(light["direction"], float)
        # Project the ground point up along -d to height 1: inside the block's square?
        t = 1.0 / -d[1]
        bx, bz = x - d[0] * t, z - d[2] * t
    else:
        p = np.array(light["position"], float)
        # Ground point g, light p: the segment crosses y = 1 at g + (p - g) / p_y.
        f = 1.0 / p[1]
        bx, bz = x + (p[0] - x) * f, z + (p[2] - z) * f
    in_shadow = (bx > 0) & (bx < 1) & (bz > 0) & (bz < 1)
    margin = 0.08  # keep away from the penumbra of the map's texels
    core = (bx > margin) & (bx < 1 - margin) & (bz > margin) & (bz < 1 - margin)
    clear = ~((bx > -margin) & (bx < 1 + margin) & (bz > -margin) & (bz < 1 + margin))
    visible_ground = unshadowed > 1e-3
    assert in_shadow.sum() > 100
    assert np.all(shaded[core & visible_ground] < 1e-6)
    lit = clear & visible_ground
    assert np.allclose(shaded[lit], unshadowed[lit], rtol=1e-5, atol=1e-6)


def test_no_shadow_acne_on_a_lit_curved_surface():
    doc = {
        "meshes": [{"type": "sphere", "segments": 96, "rings": 48, "material": 0}],
        "materials": [{"kd": [1, 1, 1], "ka": [0, 0, 0], "ks": [0, 0, 0]}],
        "lights": [{"type": "directional", "direction": [0, 0, -1]}],
        "camera": {"eye": [0, 0, 4], "target": [0, 0, 0]},
    }
    s = RenderSettings(width=96, height=96, shadows=True)
    a = render(load_native(doc), s).color[..., 0]
    b = render(load_native(doc), s.model_copy(update={"shadows": False})).color[..., 0]
    facing = b > 0.2  # lit well away from the terminator
    assert np.allclose(a[facing], b[facing], rtol=1e-5, atol=1e-6)


# The occluder of the tests below, 1 × 1 at height 1 over x, z in [0, 1]; u runs along x, v
# along z (v is the texture's row). The light comes down at 2:1, so the shadow falls beside it,
# on visible ground: x in [2, 3], z in [0, 1].
SLANTED = [{"type": "directional", "direction": [2, -1, 0]}]
CHECKS = 4  # 4 × 4 checks of 8 × 8 texels


def _occluder(material: dict, winding=((0, 1, 2), (0, 2, 3))) -> dict:
    return {
        "meshes": [
            GROUND,
            {
                **BLOCK,
                "indices": [list(t) for t in winding],
                "uvs": [[0, 1], [1, 1], [1, 0], [0, 0]],
            },
        ],
        "materials": [MATERIALS[0], {**MATERIALS[1], **material}],
        "lights": SLANTED,
        "camera": CAM,
    }


def _shadow_cells(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per pixel: inside the slanted shadow's footprint, the occluder point it comes from."""
    x, z = _ground_xz(n)
    bx, bz = x - 2.0, z  # up along the light to height 1
    inside = (bx > 0) & (bx < 1) & (bz > 0) & (bz < 1)
    return inside, bx, bz


def test_a_masked_checker_occluder_shadows_only_where_its_texture_is_opaque():
    i, j = np.mgrid[0:32, 0:32] // 8
    rgba = np.full((32, 32, 4), 255, np.uint8)
    rgba[..., 3] = np.where((i + j) % 2 == 0, 255, 0)
    texture = {"image": png_base64(rgba), "wrap_s": "clamp_to_edge", "wrap_t": "clamp_to_edge"}
    doc = _occluder(
        {"alpha_mode": "mask", "alpha_cutoff": 0.5, "textures": {"base_color": texture}}
    )
    n = 256  # 32 pixels per unit: 8 per check
    s = RenderSettings(width=n, height=n, shadows=True)
    shaded = render(load_native(doc), s).color[..., 0]
    inside, bx, bz = _shadow_cells(n)
    ci, cj = np.floor(bz * CHECKS), np.floor(bx * CHECKS)
    opaque = inside & ((ci + cj) % 2 == 0)
    # Away from the check edges by 1/16 unit (2 pixels): the shadow's edge moves by the normal
    # offset (1.5 texels of 0.011 units up, 0.033 units along x under the 2:1 light) and PCF.
    fx, fz = bx * CHECKS % 1, bz * CHECKS % 1
    core = (fx > 0.25) & (fx < 0.75) & (fz > 0.25) & (fz < 0.75)
    lit_value = 1 / np.sqrt(5)  # N·L of the ground under the 2:1 light
    assert np.all(shaded[opaque & core] < 1e-6)
    assert np.allclose(shaded[inside & ~opaque & core], lit_value, atol=1e-5)
    # By hand: 8 opaque and 8 cut-out checks of 8 × 8 pixels each; the core of each is 4 × 4
    # (pixel centres at fractions (k + 0.5) / 8 of a check: 0.3125 … 0.6875).
    assert (opaque & core).sum() == 8 * 16
    assert (inside & ~opaque & core).sum() == 8 * 16
    dark = (shaded < 0.5 * lit_value) & inside
    assert dark.sum() == pytest.approx(8 * 64, abs=8 * 4 * 4)  # a pixel's row along each edge


@pytest.mark.parametrize(("alpha", "casts"), [(0.3, False), (0.7, True)])
def test_a_blended_occluder_casts_where_its_alpha_reaches_one_half(alpha, casts):
    doc = _occluder({"alpha_mode": "blend", "color": [0, 0, 0, alpha]})
    n = 128
    shaded = render(load_native(doc), RenderSettings(width=n, height=n, shadows=True)).color
    inside, bx, bz = _shadow_cells(n)
    core = inside & (bx > 0.1) & (bx < 0.9) & (bz > 0.1) & (bz < 0.9)
    expected = 0.0 if casts else 1 / np.sqrt(5)
    assert core.sum() > 100
    assert np.allclose(shaded[..., 0][core], expected, atol=1e-5)


@pytest.mark.parametrize(
    ("cull", "double_sided", "casts"),
    [(True, False, False), (False, False, True), (True, True, True)],
)
def test_a_culled_plane_casts_no_shadow(cull, double_sided, casts):
    # The occluder faces down: its back faces the camera and the light, so with
    # cull_backfaces the camera sees through it, and so does the light.
    doc = _occluder({"double_sided": double_sided}, winding=((0, 2, 1), (0, 3, 2)))
    n = 128
    settings = RenderSettings(width=n, height=n, shadows=True, cull_backfaces=cull)
    shaded = render(load_native(doc), settings).color[..., 0]
    inside, bx, bz = _shadow_cells(n)
    core = inside & (bx > 0.1) & (bx < 0.9) & (bz > 0.1) & (bz < 0.9)
    expected = 0.0 if casts else 1 / np.sqrt(5)
    assert np.allclose(shaded[core], expected, atol=1e-5)


def test_the_shadow_map_size_sets_the_width_of_the_shadows_soft_edge():
    doc = _occluder({})
    n, lit_value = 256, 1 / np.sqrt(5)
    soft = {}
    for size in (64, 1024):
        settings = RenderSettings(width=n, height=n, shadows=True, shadow_map_size=size)
        shaded = render(load_native(doc), settings).color[..., 0]
        soft[size] = int(((shaded > 1e-4) & (shaded < lit_value - 1e-4)).sum())
    # 2 × 2 PCF blurs over about one texel: 11.3 / 64 = 0.18 units (5.6 pixels) at 64 texels,
    # 0.011 units (a third of a pixel) at 1024, along the footprint's 4 units (128 pixels) of
    # edge.
    assert soft[64] > 128 * 3
    assert soft[1024] < 128 * 1.5
    assert soft[64] > 4 * soft[1024]


def test_shadow_map_size_over_its_limit_names_the_field():
    from renderer.errors import LimitError
    from renderer.settings import Limits, check_limits

    settings = RenderSettings(shadows=True, shadow_map_size=8192)
    with pytest.raises(LimitError) as err:
        check_limits(settings, Limits())
    assert err.value.errors[0]["loc"] == ["settings", "shadow_map_size"]
    check_limits(settings.model_copy(update={"shadows": False}), Limits())  # unused: no limit

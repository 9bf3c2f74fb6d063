"""Shadow maps: S_i in the reflectance formula, against the analytic shadow of an occluder."""

from __future__ import annotations

import numpy as np
import pytest

from renderer.render import render
from renderer.scene.native import load_native
from renderer.settings import RenderSettings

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

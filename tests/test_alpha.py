"""Alpha modes: masked fragments let the surface behind show; blended layers composite in
depth order whatever the draw order."""

from __future__ import annotations

import numpy as np

from renderer.render import render
from renderer.scene.native import load_native
from renderer.settings import RenderSettings
from tests.helpers import png_base64, quad_mesh

CAM = {"eye": [0, 0, 0], "target": [0, 0, -1], "projection": "orthographic", "ymag": 1.0}
S = RenderSettings(width=16, height=16, camera=CAM, shading="unlit")


def test_mask_discards_below_the_cutoff_and_shows_what_is_behind():
    for alpha, expected in ((0.3, [1, 0, 0]), (0.7, [0, 0, 1])):
        doc = {
            "meshes": [quad_mesh(-2, 0), quad_mesh(-3, 1)],
            "materials": [
                {"unlit": True, "color": [0, 0, 1, alpha], "alpha_mode": "mask"},
                {"unlit": True, "color": [1, 0, 0]},
            ],
        }
        result = render(load_native(doc), S)
        assert np.allclose(result.color[8, 8], [*expected, 1.0])
        assert result.depth[8, 8] == np.float32(2.0 if alpha > 0.5 else 3.0)


def test_textured_mask_peels_per_pixel():
    alpha = np.zeros((4, 4), np.uint8)
    alpha[:, :2] = 255  # left half opaque, right half cut out
    rgba = np.dstack([np.zeros((4, 4, 2), np.uint8), np.full((4, 4), 255, np.uint8), alpha])
    tex = {"image": png_base64(rgba)}
    doc = {
        "meshes": [quad_mesh(-2, 0), quad_mesh(-3, 1)],
        "materials": [
            {
                "unlit": True,
                "color": [1, 1, 1],
                "alpha_mode": "mask",
                "textures": {"base_color": tex},
            },
            {"unlit": True, "color": [1, 0, 0]},
        ],
    }
    result = render(load_native(doc), S.model_copy(update={"texture_filter": "nearest"}))
    assert np.allclose(result.color[8, 2, :3], [0, 0, 1])
    assert np.allclose(result.color[8, 13, :3], [1, 0, 0])


def test_blended_layers_composite_in_depth_order_whatever_the_draw_order():
    materials = [
        {"unlit": True, "color": [1, 0, 0]},
        {"unlit": True, "color": [0, 0, 1, 0.5], "alpha_mode": "blend"},
        {"unlit": True, "color": [0, 1, 0, 0.5], "alpha_mode": "blend"},
    ]
    quads = [quad_mesh(-4, 0), quad_mesh(-3, 1), quad_mesh(-2, 2)]
    expected = [0.25, 0.5, 0.25, 1.0]  # green over blue over red
    for order in ([0, 1, 2], [2, 1, 0], [1, 2, 0]):
        doc = {"meshes": [quads[i] for i in order], "materials": materials}
        result = render(load_native(doc), S)
        assert np.allclose(result.color[8, 8], expected, atol=1e-6)
        assert result.depth[8, 8] == np.float32(4.0)


def test_blended_surface_over_the_background_keeps_partial_alpha():
    doc = {
        "meshes": [quad_mesh(-2, 0, half=0.5)],
        "materials": [{"unlit": True, "color": [0, 0, 1, 0.25], "alpha_mode": "blend"}],
    }
    result = render(load_native(doc), S)
    assert np.allclose(result.color[8, 8], [0, 0, 0.25, 0.25])
    assert result.color[0, 0, 3] == 0.0


def test_blended_surface_behind_an_opaque_one_is_hidden():
    doc = {
        "meshes": [quad_mesh(-2, 0), quad_mesh(-3, 1)],
        "materials": [
            {"unlit": True, "color": [1, 0, 0]},
            {"unlit": True, "color": [0, 0, 1, 0.5], "alpha_mode": "blend"},
        ],
    }
    assert np.allclose(render(load_native(doc), S).color[8, 8], [1, 0, 0, 1])

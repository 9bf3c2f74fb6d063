"""Transmission, K_T I_T (issue 11): screen-space refraction of the opaque image behind a
thin slab, checked against Snell's law by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydantic import ValidationError

from renderer.pipeline.render import render
from renderer.scene.native import load_native
from renderer.settings import RenderSettings
from renderer.textures.images import srgb_to_linear
from tests.helpers import png_base64, quad_mesh

SIZE = 64
PX_PER_M = SIZE / 2.0  # orthographic ymag 1
CAMERA = {"eye": [0, 0, 5], "target": [0, 0, 0], "projection": "orthographic", "ymag": 1.0}
GLASS = {"kd": [0, 0, 0], "ka": [0, 0, 0], "ks": [0, 0, 0], "kt": 0.5, "ior": 1.5}
WALL = {
    "type": "mesh",
    "positions": [[-2, -2, -1], [2, -2, -1], [2, 2, -1], [-2, 2, -1]],
    "indices": [[0, 1, 2], [0, 2, 3]],
    "colors": [[0, 0.5, 0], [1, 0.5, 0], [1, 0.5, 0], [0, 0.5, 0]],  # red = (x + 2) / 4
    "material": 0,
}


def slab(angle_deg: float) -> dict:
    """A 1.5 m square through the origin, its normal +Z turned by angle_deg about +Y."""
    half = math.radians(angle_deg) / 2
    return {**quad_mesh(0.0, 1, half=0.75), "rotation": [0, math.sin(half), 0, math.cos(half)]}


def draw(meshes: list[dict], **settings) -> np.ndarray:
    doc = {
        "meshes": meshes,
        "materials": [{"color": [1, 1, 1, 1], "unlit": True}, GLASS],
        "camera": CAMERA,
    }
    base = {"width": SIZE, "height": SIZE}
    return render(load_native(doc), RenderSettings(**{**base, **settings})).color


def pixel_x() -> np.ndarray:
    return (np.arange(SIZE) + 0.5 - SIZE / 2) / PX_PER_M


def test_a_slab_at_normal_incidence_shows_the_pixel_behind_unshifted_times_kt() -> None:
    wall = draw([WALL])
    glass = draw([WALL, slab(0.0)])
    inside = np.abs(pixel_x()) < 0.7
    under = np.ix_(inside, inside)
    np.testing.assert_allclose(glass[under][..., :3], 0.5 * wall[under][..., :3], atol=1e-6)
    outside = np.abs(pixel_x()) > 0.76  # beyond the slab's edge at 0.75
    np.testing.assert_array_equal(glass[:, outside], wall[:, outside])


def test_a_tilted_slab_shifts_the_image_behind_along_the_refracted_ray() -> None:
    angle = math.radians(30.0)
    n = np.array([math.sin(angle), 0.0, math.cos(angle)])
    v = np.array([0.0, 0.0, -1.0])
    eta = 1 / 1.5
    cos_i = -(n @ v)
    t = eta * v + (eta * cos_i - math.sqrt(1 - eta**2 * (1 - cos_i**2))) * n
    x = pixel_x()
    p_z = -x * math.tan(angle)  # on the slab's plane n · p = 0
    q_x = x + t[0] * (-1.0 - p_z) / t[2]  # where the refracted ray meets the wall z = −1
    expected_red = 0.5 * (q_x + 2) / 4
    glass = draw([WALL, slab(30.0)])
    rows = np.abs(pixel_x()) < 0.6
    cols = np.abs(x) < 0.55  # inside the slab's projection |x| < 0.75 cos 30°
    assert np.abs(q_x - x)[cols].min() * PX_PER_M > 3  # a shift of several pixels
    np.testing.assert_allclose(
        glass[np.ix_(rows, cols)][..., 0],
        np.broadcast_to(expected_red[cols], (rows.sum(), cols.sum())),
        atol=1e-5,
    )


@pytest.mark.parametrize("angle", [0.0, 30.0])
def test_nothing_behind_shows_the_environment_times_kt(angle: float) -> None:
    sky = np.array([128, 64, 32], np.uint8)
    env = {"image": png_base64(np.broadcast_to(sky, (4, 8, 3)).copy())}
    glass = draw([slab(angle)], environment=env)
    inside = np.abs(pixel_x()) < 0.5
    expected = 0.5 * srgb_to_linear(sky / 255.0)
    np.testing.assert_allclose(
        glass[np.ix_(inside, inside)][..., :3],
        np.broadcast_to(expected, (inside.sum(), inside.sum(), 3)),
        atol=1e-6,
    )
    assert (glass[np.ix_(inside, inside)][..., 3] == 1.0).all()


def test_kt_and_ior_are_validated() -> None:
    for bad in ({"kt": 1.5}, {"kt": [0.5, 0.5]}, {"ior": 0.5}):
        doc = {"meshes": [{"type": "cube"}], "materials": [bad]}
        with pytest.raises((ValidationError, Exception)) as err:
            load_native(doc)
        assert "materials" in str(err.value)


def test_each_issue_11_kernel_has_one_compiled_specialization() -> None:
    """Toon, hatching, outlines, projectors and transmission, on two scenes and at two sample
    counts: every kernel keeps the one signature the warm-up compiles."""
    from renderer.pipeline import outline_kernels, transmission_kernels
    from renderer.shading import npr_kernels, projector_kernels

    photo = png_base64(np.full((8, 8, 3), 90, np.uint8))
    projector = {"image": photo, "camera": {"eye": [0, 0, 4], "target": [0, 0, 0]}}
    for samples in (1, 4):
        for shading in ("toon", "hatching"):
            draw([WALL, slab(20.0)], shading=shading, samples=samples, projectors=[projector])
        draw([slab(0.0)], outlines={"width_px": 2}, samples=samples)
    kernels = [
        npr_kernels.toon_kernel,
        npr_kernels.hatching_tones_kernel,
        npr_kernels.accumulate_tone_kernel,
        outline_kernels.outline_edges_kernel,
        outline_kernels.edge_distance_kernel,
        outline_kernels.draw_outlines_kernel,
        projector_kernels.projector_lookup_kernel,
        transmission_kernels.refract_behind_kernel,
    ]
    for kernel in kernels:
        assert len(kernel.signatures) == 1, kernel


def test_bands_do_not_change_transmission(monkeypatch: pytest.MonkeyPatch) -> None:
    """Refracted rays read the frame as it was before the transmissive pass, whichever band
    they start in: the frame drawn in 16 bands equals the frame drawn in one."""
    import renderer.pipeline.bands as bands

    doc = {
        "meshes": [
            {"type": "plane", "size": 6, "translation": [0, -1, 0], "material": 0},
            {"type": "sphere", "material": 1},
            {"type": "cube", "size": 0.8, "translation": [0.9, 0, 0.8], "material": 1},
        ],
        "materials": [{"color": [0.5, 0.6, 0.7, 1]}, {"kt": 0.7, "ior": 1.4}],
        "camera": {"eye": [0, 1, 4], "target": [0, 0, 0]},
    }
    settings = RenderSettings(width=128, height=128)
    one = render(load_native(doc), settings).color
    monkeypatch.setattr(bands, "BAND_PIXELS", 128 * 8)
    np.testing.assert_array_equal(render(load_native(doc), settings).color, one)

"""Projective texture mapping (issue 11): a photo projected from a camera pose, occlusion
tested with the projector's depth map."""

from __future__ import annotations

import io

import numpy as np
import pytest
from PIL import Image

from renderer.errors import RenderInputError
from renderer.outputs import encode_output
from renderer.pipeline.render import render
from renderer.scene.native import load_native
from renderer.settings import RenderSettings
from tests.helpers import png_base64, quad_mesh

PROJECTOR_CAMERA = {"eye": [1.3, 0.9, 2.4], "target": [0, 0, 0], "yfov_deg": 40.0}


def photo(width: int, height: int) -> np.ndarray:
    """A deterministic noise photo, (H, W, 3) uint8."""
    return np.random.default_rng(11).integers(0, 256, (height, width, 3), dtype=np.uint8)


def decode_png(data: bytes) -> np.ndarray:
    return np.asarray(Image.open(io.BytesIO(data)).convert("RGBA"))


def test_a_box_seen_from_the_projectors_pose_reproduces_the_photo_exactly() -> None:
    w, h = 64, 48
    pixels = photo(w, h)
    doc = {
        "meshes": [{"type": "cube", "size": 1.0, "material": 0}],
        "materials": [{"color": [0.2, 0.9, 0.2, 1], "unlit": True}],
    }
    settings = RenderSettings(
        width=w,
        height=h,
        shading="unlit",
        camera=PROJECTOR_CAMERA,
        projectors=[{"image": png_base64(pixels), "camera": PROJECTOR_CAMERA}],
    )
    result = render(load_native(doc), settings)
    out = decode_png(encode_output(result, "color.png", settings))
    covered = out[..., 3] == 255
    assert covered.sum() > 0.2 * w * h  # three faces of the box, most of the frame
    np.testing.assert_array_equal(out[covered][:, :3], pixels[covered])


def test_surfaces_the_projector_cannot_see_keep_their_material() -> None:
    """An orthographic projector looking along (−1, 0, −1)/√2 at a wall z = 0, with a small
    square z = 0.5, |x|, |y| < 1/4 in front of it: the square's shadow on the wall is
    x ∈ (−3/4, −1/4), |y| < 1/4, seen by an orthographic camera from +Z (32 px per metre)."""
    orange = np.array([200, 100, 50], np.uint8)
    doc = {
        "meshes": [quad_mesh(0.0, 0, half=1.0), quad_mesh(0.5, 1, half=0.25)],
        "materials": [
            {"color": [0, 1, 0, 1], "unlit": True},
            {"color": [0, 0, 1, 1], "unlit": True},
        ],
    }
    projector = {
        "image": png_base64(np.broadcast_to(orange, (32, 32, 3)).copy()),
        "camera": {
            "eye": [2, 0, 2],
            "target": [0, 0, 0],
            "projection": "orthographic",
            "ymag": 2.0,
        },
    }
    camera = {"eye": [0, 0, 5], "target": [0, 0, 0], "projection": "orthographic", "ymag": 1}
    settings = RenderSettings(
        width=64, height=64, shading="unlit", camera=camera, projectors=[projector]
    )
    result = render(load_native(doc), settings)
    out = decode_png(encode_output(result, "color.png", settings))[..., :3]
    centres = (np.arange(64) + 0.5 - 32) / 32.0
    x, y = np.meshgrid(centres, -centres)
    on_wall = result.labels == 1
    margin = 2.0 / 32.0
    shadowed = (x > -0.75 + margin) & (x < -0.25 - margin) & (np.abs(y) < 0.25 - margin)
    lit = ~((x > -0.75 - margin) & (x < -0.25 + margin) & (np.abs(y) < 0.25 + margin))
    assert (on_wall & shadowed).sum() > 100
    assert (out[on_wall & shadowed] == [0, 255, 0]).all()  # the wall's own green
    assert (out[on_wall & lit] == orange).all()
    assert (out[result.labels == 2] == orange).all()  # the square itself is lit


@pytest.mark.parametrize(
    ("projector", "loc"),
    [
        ({"image": "%%%", "camera": PROJECTOR_CAMERA}, ["settings", "projectors", 0, "image"]),
        (
            {
                "image": png_base64(photo(4, 4)),
                "camera": {**PROJECTOR_CAMERA, "target": [1.3, 0.9, 2.4]},
            },
            ["settings", "projectors", 0, "camera"],
        ),
    ],
)
def test_bad_projectors_name_the_field(projector: dict, loc: list) -> None:
    doc = {"meshes": [{"type": "cube"}]}
    with pytest.raises(RenderInputError) as err:
        render(load_native(doc), RenderSettings(width=8, height=8, projectors=[projector]))
    assert err.value.errors[0]["loc"][: len(loc)] == loc


def test_a_projector_needs_a_look_at_camera() -> None:
    with pytest.raises(ValueError, match="look-at"):
        RenderSettings(projectors=[{"image": "AAAA", "camera": {"gltf_camera": 0}}])

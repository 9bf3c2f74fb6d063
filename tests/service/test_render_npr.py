"""Issue 11 through the API: non-photorealistic settings as JSON, their images uploaded as
multipart ``assets`` parts named in the settings, and bad images named in the problem."""

from __future__ import annotations

import base64
import io
import json
import math

import numpy as np
from PIL import Image

from tests.service.images import png

W = H = 96
HALF = 0.5 / 2.5 / math.tan(math.radians(22.5)) * (W / 2)  # the cube's front face, in pixels


def cube(material: dict) -> dict:
    """A unit cube seen face-on from (0, 0, 3), 45° field of view, a light along the view."""
    return {
        "meshes": [{"type": "cube", "material": 0}],
        "materials": [material],
        "lights": [{"type": "directional", "direction": [0, 0, -1]}],
        "camera": {"eye": [0, 0, 3], "target": [0, 0, 0]},
    }


def extent() -> np.ndarray:
    """(H, W) the larger of |x|, |y| of each pixel centre from the image centre, in pixels."""
    c = np.abs(np.arange(W) + 0.5 - W / 2)
    dx, dy = np.meshgrid(c, c)
    return np.maximum(dx, dy)


def png_bytes(pixels: np.ndarray) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(pixels).save(buf, format="PNG")
    return buf.getvalue()


def test_json_outlines_ring_the_face(client):
    scene = cube({"color": [1, 0, 0, 1], "unlit": True})
    settings = {"width": W, "height": H, "outlines": {"color": [0, 1, 0, 1], "width_px": 1}}
    r = client.post("/v1/render", json={"scene": scene, "settings": settings})
    assert r.status_code == 200, r.text
    rgba = png(r.content)
    green = (rgba == [0, 255, 0, 255]).all(axis=-1)
    e = extent()
    assert green.sum() >= 4 * 2 * (HALF - 1)  # the whole ring
    assert (e[green] > HALF - 1.5).all() and (e[green] < HALF + 0.5).all()
    assert (rgba[e < HALF - 1.5] == [255, 0, 0, 255]).all()


def test_multipart_toon_ramp_uploaded_as_an_asset(client):
    scene = cube({"color": [1, 1, 1, 1], "metallic": 0})
    ramp = np.array([[[255, 128, 0]]], np.uint8)  # one band: the whole face takes its colour
    settings = {"width": W, "height": H, "shading": "toon", "ambient": [0, 0, 0]}
    settings["toon"] = {"ramp": "ramp.png"}
    files = [
        ("scene", ("cube.json", json.dumps(scene).encode(), "application/json")),
        ("assets", ("ramp.png", png_bytes(ramp), "image/png")),
    ]
    r = client.post("/v1/render", files=files, data={"settings": json.dumps(settings)})
    assert r.status_code == 200, r.text
    rgba = png(r.content)
    assert (rgba[extent() < HALF - 1] == [255, 128, 0, 255]).all()


def test_json_projector_photo_and_a_bad_one(client):
    scene = cube({"color": [0, 0, 1, 1], "unlit": True})
    photo = np.full((H, W, 3), [10, 200, 30], np.uint8)
    camera = {"eye": [0, 0, 3], "target": [0, 0, 0]}
    projector = {"image": base64.b64encode(png_bytes(photo)).decode(), "camera": camera}
    settings = {"width": W, "height": H, "shading": "unlit", "projectors": [projector]}
    r = client.post("/v1/render", json={"scene": scene, "settings": settings})
    assert r.status_code == 200, r.text
    assert (png(r.content)[extent() < HALF - 1] == [10, 200, 30, 255]).all()
    settings["projectors"][0]["image"] = "bm90IGFuIGltYWdl"  # "not an image"
    r = client.post("/v1/render", json={"scene": scene, "settings": settings})
    assert r.status_code == 422, r.text
    assert r.headers["content-type"].startswith("application/problem+json")
    assert r.json()["errors"][0]["loc"] == ["settings", "projectors", 0, "image"]

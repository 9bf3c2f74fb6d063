"""KHR_materials_variants and _transmission over the real service (uvicorn on loopback): the
``material_variant`` setting, its 422, and a transmissive glTF plane's pixels."""

from __future__ import annotations

import io
import json

import numpy as np
from PIL import Image

from tests.test_gltf_transmission import BASE, WALL_RGB, glass_scene, lit_glass, material
from tests.test_gltf_transmission import CAMERA as ORTHOGRAPHIC
from tests.test_gltf_variants import CAMERA, LEFT, RIGHT, SCENE


def _rgba(png: bytes) -> np.ndarray:
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGBA")).astype(np.int64)


def _post(client, glb: bytes, settings: dict):
    return client.post(
        "/v1/render",
        files={"scene": ("s.glb", glb)},
        data={"settings": json.dumps({"outputs": ["color.png"], **settings})},
    )


def test_material_variant_selects_the_colours(client) -> None:
    settings = {"width": 64, "height": 64, "camera": CAMERA, "headlight": False}
    response = _post(client, SCENE.glb(), {**settings, "material_variant": "green"})
    assert response.status_code == 200, response.text
    rgba = _rgba(response.content)
    assert (rgba[LEFT] == [0, 255, 0, 255]).all()  # mapped by "green"
    assert (rgba[RIGHT] == [255, 0, 0, 255]).all()  # not mapped: the default red


def test_an_unknown_variant_is_a_problem_naming_the_setting(client) -> None:
    response = _post(client, SCENE.glb(), {"width": 16, "height": 16, "material_variant": "x"})
    assert response.status_code == 422
    assert response.headers["content-type"].startswith("application/problem+json")
    error = response.json()["errors"][0]
    assert error["loc"] == ["settings", "material_variant"]
    assert "'green', 'blue'" in error["msg"]


def test_a_transmissive_plane_over_http(client) -> None:
    glb = glass_scene(material({"KHR_materials_transmission": {"transmissionFactor": 0.75}})).glb()
    settings = {
        "width": 64,
        "height": 64,
        "camera": ORTHOGRAPHIC,
        "ambient": [0.2, 0.2, 0.2],
        "color_space": "linear",
        "reflectance": "phong",  # the README's Phong mapping: no tone mapping either
    }
    response = _post(client, glb, settings)
    assert response.status_code == 200, response.text
    expected = lit_glass(0.75, 0.75 * BASE) * 255  # test_gltf_transmission's formula
    got = _rgba(response.content)
    assert np.abs(got[20:44, 20:44, :3] - expected).max() <= 1
    assert np.abs(got[2, 2, :3] - WALL_RGB * 255).max() <= 1

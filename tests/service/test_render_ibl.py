"""Issue 9's environments through the API: the neutral default of PBR materials, named in
the query string of a raw glTF body or in JSON settings, ``none``, and bad names."""

from __future__ import annotations

import numpy as np

from tests.service.images import png
from tests.test_pbr import PLAIN, quad_gltf

HEADERS = {"Content-Type": "model/gltf+json"}


def test_pbr_defaults_to_the_neutral_environment_and_none_turns_it_off(client):
    body = quad_gltf(PLAIN)
    query = "width=4&height=4&color_space=linear&tone_mapping=none"
    default = client.post(f"/v1/render?{query}", content=body, headers=HEADERS)
    named = client.post(f"/v1/render?{query}&environment=neutral", content=body, headers=HEADERS)
    off = client.post(f"/v1/render?{query}&environment=none", content=body, headers=HEADERS)
    assert default.status_code == named.status_code == off.status_code == 200, default.text
    assert default.content == named.content
    # the quad faces +Z, the neutral studio's brighter side: more light than the ambient alone
    assert int(png(default.content)[1, 1, 0]) > int(png(off.content)[1, 1, 0]) + 10


def test_environment_by_name_in_json_settings_and_as_the_background(client):
    scene = {"meshes": [{"type": "plane", "size": 0.1, "translation": [0, 0, 5]}],
             "camera": {"eye": [0, 0, 0], "target": [0, 0, -1]}}  # fmt: skip
    settings = {"width": 8, "height": 8, "background": "environment", "tone_mapping": "none",
                "environment": {"name": "neutral", "intensity": 2.0}}  # fmt: skip
    r = client.post("/v1/render", json={"scene": scene, "settings": settings})
    assert r.status_code == 200, r.text
    settings["environment"] = "neutral"
    once = client.post("/v1/render", json={"scene": scene, "settings": settings})
    a, b = png(r.content).astype(int), png(once.content).astype(int)
    assert (a[..., :3] >= b[..., :3]).all() and (a[2, 3:5, 0] > b[2, 3:5, 0]).all()
    assert np.all(a[..., 3] == 255)


def test_bad_environments_are_named(client):
    body = quad_gltf(PLAIN)
    r = client.post("/v1/render?environment=studio", content=body, headers=HEADERS)
    assert r.status_code == 422 and r.headers["content-type"] == "application/problem+json"
    assert "environment" in r.text
    scene = {"meshes": [{"type": "cube"}]}
    for bad in ({"name": "neutral", "image": "AAAA"}, {"intensity": 1}, "none"):
        settings = {"environment": bad, "background": "environment"}
        r = client.post("/v1/render", json={"scene": scene, "settings": settings})
        assert r.status_code == 422 and r.headers["content-type"] == "application/problem+json"
        assert "environment" in r.text, (bad, r.text)

"""Issue 9's reflectance settings through the API: a raw glTF body under the default
``reflectance: "auto"`` (PBR, tone mapped by Khronos PBR Neutral), the same with Phong and
exposure named in the query string, and bad values named in the problem."""

from __future__ import annotations

import numpy as np

from tests.service.images import png
from tests.test_pbr import BASE, PLAIN, head_on, khr_pbr_neutral, quad_gltf


def srgb_code(linear: np.ndarray) -> np.ndarray:
    c = np.clip(linear, 0, 1)
    s = np.where(c <= 0.0031308, 12.92 * c, 1.055 * c ** (1 / 2.4) - 0.055)
    return np.rint(s * 255)


def test_auto_is_pbr_with_neutral_tone_mapping_and_phong_is_named_in_the_query(client):
    body = quad_gltf(PLAIN)
    headers = {"Content-Type": "model/gltf+json"}
    r = client.post("/v1/render?width=4&height=4&environment=none", content=body, headers=headers)
    assert r.status_code == 200, r.text
    ambient = 0.1 * np.array(BASE[:3])  # c_diff × the default ambient (no environment)
    want = khr_pbr_neutral(head_on(BASE[:3], 0.0, 0.6, np.full(3, 0.04), 1.0) + ambient)
    assert np.abs(png(r.content)[1, 1, :3] - srgb_code(want)).max() <= 1

    query = "width=4&height=4&reflectance=phong&exposure=-1&color_space=linear"
    r = client.post(f"/v1/render?{query}", content=body, headers=headers)
    assert r.status_code == 200, r.text
    phong = 2.0 * (np.array(BASE[:3]) + 0.04) + ambient  # K_D E + K_S E + K_A I_AL
    np.testing.assert_array_equal(png(r.content)[1, 1, :3], np.rint(np.clip(phong / 2, 0, 1) * 255))


def test_bad_reflectance_settings_are_named(client):
    body = quad_gltf(PLAIN)
    headers = {"Content-Type": "model/gltf+json"}
    r = client.post("/v1/render?tone_mapping=filmic", content=body, headers=headers)
    assert r.status_code == 422 and r.headers["content-type"] == "application/problem+json"
    assert "tone_mapping" in r.text
    r = client.post("/v1/render?exposure=bright", content=body, headers=headers)
    assert r.status_code == 422 and "exposure" in r.text
    r = client.post(
        "/v1/render",
        json={"scene": {"meshes": [{"type": "cube"}]}, "settings": {"exposure": 100}},
    )
    assert r.status_code == 422 and "exposure" in r.text

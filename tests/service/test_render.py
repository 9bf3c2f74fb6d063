"""End to end: ``POST /v1/render`` on a real uvicorn, every request form, pixels and depths
checked against the geometry worked out by hand.

The native scene: a unit cube (faces at ±0.5) at the origin, an unlit red material, the camera
at (0, 0, 3) looking at the origin with a 45° vertical field of view. The front face is at
view depth 3 − 0.5 = 2.5 and spans ±0.5 / 2.5 / tan(22.5°) · (W / 2) = ±0.4828 · W / 2 pixels
around the centre; outside ±0.5 / 3.5 / tan(22.5°) · W/2 (the back face's silhouette is
smaller than the front's) nothing is hit.
"""

from __future__ import annotations

import base64
import json
import math

import numpy as np
import pytest

from tests.service.conftest import wait_job
from tests.service.images import exr, png, png_mode
from tests.service.scenes import glb_bytes, gltf_document, quad

W = H = 96
HALF = 0.5 / 2.5 / math.tan(math.radians(22.5)) * (W / 2)  # 23.2 px half side of the face

CUBE = {
    "meshes": [{"type": "cube", "material": 0}],
    "materials": [{"color": [1.0, 0.0, 0.0, 1.0], "unlit": True}],
    "camera": {"eye": [0, 0, 3], "target": [0, 0, 0]},
}


def _settings(**extra) -> dict:
    return {"width": W, "height": H, **extra}


def _masks() -> tuple[np.ndarray, np.ndarray]:
    """(inside: pixel centres well inside the face, outside: well outside it), (H, W) bool."""
    c = (np.arange(W) + 0.5) - W / 2
    dx, dy = np.meshgrid(np.abs(c), np.abs(c))
    extent = np.maximum(dx, dy)
    return extent < HALF - 1, extent > HALF + 1


def check_color(data: bytes) -> None:
    rgba = png(data)
    assert rgba.shape == (H, W, 4) and rgba.dtype == np.uint8
    inside, outside = _masks()
    assert (rgba[inside] == [255, 0, 0, 255]).all()
    assert (rgba[outside] == 0).all()


def check_depth_exr(channels: dict, name: str = "Z") -> None:
    z = channels[name]
    inside, outside = _masks()
    np.testing.assert_allclose(z[inside], 2.5, rtol=1e-5)
    assert np.isinf(z[outside]).all()


def test_json_native_png(client):
    r = client.post("/v1/render", json={"scene": CUBE, "settings": _settings()})
    assert r.status_code == 200, r.text
    assert r.headers["content-type"] == "image/png"
    assert int(r.headers["x-triangles"]) == 12
    assert float(r.headers["x-render-time-ms"]) > 0
    assert int(r.headers["x-pixels"]) == W * H
    timing = {}
    for entry in r.headers["server-timing"].split(", "):
        name, duration = entry.split(";")[:2]
        timing[name] = float(duration.removeprefix("dur="))
    # the API's stages first, then the worker's; the worker's render is X-Render-Time-Ms
    assert list(timing) == ["parse", "pool", "load", "render", "encode"]
    assert all(v >= 0 for v in timing.values())
    assert timing["render"] == float(r.headers["x-render-time-ms"])
    assert r.headers["x-request-id"]
    check_color(r.content)


def test_json_native_formats(client):
    body = {"scene": CUBE, "settings": _settings(format="depth_exr")}
    r = client.post("/v1/render", json=body)
    assert r.status_code == 200 and r.headers["content-type"] == "image/x-exr"
    depth = exr(r.content)
    assert set(depth) == {"Z"}
    check_depth_exr(depth)

    body["settings"]["format"] = "exr"
    image = exr(client.post("/v1/render", json=body).content)
    assert set(image) == {"R", "G", "B", "A", "Z"}
    check_depth_exr(image)
    inside, outside = _masks()
    np.testing.assert_allclose(image["R"][inside], 1.0, atol=1e-6)
    np.testing.assert_allclose(image["G"][inside], 0.0, atol=1e-6)
    assert (image["A"][outside] == 0.0).all()

    body["settings"]["format"] = "depth_png"
    r = client.post("/v1/render", json=body)
    mm = png(r.content)
    assert png_mode(r.content).startswith("I;16") and mm.dtype == np.uint16
    assert (mm[inside] == 2500).all() and (mm[outside] == 0).all()


def test_depth_png_beyond_its_range_saturates_with_a_warning_and_depth_scale_keeps_it(client):
    camera = {"eye": [0, 0, 100.5], "target": [0, 0, 0], "zfar": 1e4, "yfov_deg": 1.0}
    far = {**CUBE, "camera": camera}  # the front face at 100 m covers the middle half
    settings = _settings(format="depth_png", width=16, height=16)
    r = client.post("/v1/render", json={"scene": far, "settings": settings})
    assert r.status_code == 200, r.text
    counts = png(r.content)
    assert counts[8, 8] == 65535 and counts[0, 0] == 0  # the face at 100 m saturates
    assert "depth.png: depths beyond 65.535 m" in r.headers["x-render-warnings"]
    r = client.post(
        "/v1/render", json={"scene": far, "settings": {**settings, "depth_scale": 0.01}}
    )
    assert png(r.content)[8, 8] == 10000 and "x-render-warnings" not in r.headers
    job = client.post(
        "/v1/jobs",
        json={"scene": far, "settings": {**settings, "outputs": ["depth.png", "depth.exr"]}},
    ).json()
    job = wait_job(client, job["id"])
    assert job["status"] == "succeeded"
    assert any(w.startswith("depth.png: depths beyond") for w in job["stats"]["warnings"])


def test_linear_color_space_and_background(client):
    scene = json.loads(json.dumps(CUBE))
    scene["materials"][0]["color"] = [0.6, 0.2, 0.0, 1.0]
    settings = _settings(color_space="linear", background=[0.0, 0.0, 1.0, 1.0])
    rgba = png(client.post("/v1/render", json={"scene": scene, "settings": settings}).content)
    inside, outside = _masks()
    assert (rgba[inside] == [153, 51, 0, 255]).all()  # round(255 · 0.6) = 153, no sRGB curve
    assert (rgba[outside] == [0, 0, 255, 255]).all()
    settings["color_space"] = "srgb"
    rgba = png(client.post("/v1/render", json={"scene": scene, "settings": settings}).content)
    srgb = 1.055 * 0.6 ** (1 / 2.4) - 0.055
    assert (rgba[inside][:, 0] == round(255 * srgb)).all()


def test_multipart_native_file(client):
    files = {"scene": ("cube.json", json.dumps(CUBE).encode(), "application/json")}
    r = client.post("/v1/render", files=files, data={"settings": json.dumps(_settings())})
    assert r.status_code == 200, r.text
    check_color(r.content)


def test_multipart_without_settings_uses_defaults(client):
    files = {"scene": ("cube.json", json.dumps(CUBE).encode(), "application/json")}
    r = client.post("/v1/render", files=files)
    assert r.status_code == 200, r.text
    assert png(r.content).shape == (512, 512, 4)


# glTF forms: a red quad (side 1) at z = -2 in front of a camera at the origin, yfov 60°.
# Its half side projects to 0.5 / 2 / tan(30°) · W/2 pixels.
GLTF_HALF = 0.5 / 2.0 / math.tan(math.radians(30.0)) * (W / 2)


def _gltf(uri_mode: str = "data") -> tuple[dict, bytes]:
    return gltf_document([(*quad(-2.0, 0.5), [0.0, 1.0, 0.0, 1.0])], uri_mode=uri_mode)


def check_gltf_color(data: bytes) -> None:
    rgba = png(data)
    c = np.abs((np.arange(W) + 0.5) - W / 2)
    dx, dy = np.meshgrid(c, c)
    extent = np.maximum(dx, dy)
    assert (rgba[extent < GLTF_HALF - 1] == [0, 255, 0, 255]).all()
    assert (rgba[extent > GLTF_HALF + 1] == 0).all()


@pytest.fixture
def needs_gltf():
    pytest.importorskip("renderer.scene.gltf")


def test_json_gltf(client, needs_gltf):
    doc, _ = _gltf()
    r = client.post("/v1/render", json={"scene": {"gltf": doc}, "settings": _settings()})
    assert r.status_code == 200, r.text
    check_gltf_color(r.content)


def test_json_glb_base64(client, needs_gltf):
    doc, blob = _gltf("glb")
    glb = base64.b64encode(glb_bytes(doc, blob)).decode()
    r = client.post("/v1/render", json={"scene": {"glb": glb}, "settings": _settings()})
    assert r.status_code == 200, r.text
    check_gltf_color(r.content)


def test_multipart_gltf_with_assets(client, needs_gltf):
    doc, blob = _gltf("file")
    files = [
        ("scene", ("quad.gltf", json.dumps(doc).encode(), "model/gltf+json")),
        ("assets", ("scene.bin", blob, "application/octet-stream")),
    ]
    r = client.post("/v1/render", files=files, data={"settings": json.dumps(_settings())})
    assert r.status_code == 200, r.text
    check_gltf_color(r.content)


def test_raw_glb_with_query_settings(client, needs_gltf):
    doc, blob = _gltf("glb")
    r = client.post(
        f"/v1/render?width={W}&height={H}&shading=unlit&format=depth_exr&headlight=false",
        content=glb_bytes(doc, blob),
        headers={"content-type": "model/gltf-binary"},
    )
    assert r.status_code == 200, r.text
    z = exr(r.content)["Z"]
    assert abs(float(z[H // 2, W // 2]) - 2.0) < 1e-5
    assert np.isinf(z[0, 0])


def test_concurrent_renders_all_succeed(service):
    import concurrent.futures

    with service.client() as c, concurrent.futures.ThreadPoolExecutor(6) as pool:
        futures = [
            pool.submit(c.post, "/v1/render", json={"scene": CUBE, "settings": _settings()})
            for _ in range(6)
        ]
        for f in futures:
            r = f.result()
            assert r.status_code == 200
            check_color(r.content)


def test_readme_playground_example_renders(client):
    """The playground's built-in example scene (also the OpenAPI example) is valid."""
    from service.api.schemas import EXAMPLE_NATIVE

    r = client.post(
        "/v1/render", json={"scene": EXAMPLE_NATIVE, "settings": {"width": 32, "height": 32}}
    )
    assert r.status_code == 200, r.text
    assert png(r.content)[16, 16, 3] == 255  # the sphere covers the centre


def test_raw_gltf_json_body_with_query_settings(client, needs_gltf):
    doc, _ = _gltf()
    r = client.post(
        f"/v1/render?width={W}&height={H}&format=depth_png",
        content=json.dumps(doc).encode(),
        headers={"content-type": "model/gltf+json"},
    )
    assert r.status_code == 200, r.text
    mm = png(r.content)
    assert mm[H // 2, W // 2] == 2000 and mm[0, 0] == 0  # the quad at 2 m; nothing in the corner


def _mixed_parts(response) -> list[tuple[str, str, bytes]]:
    """A multipart/mixed body split by the standard library's MIME parser (not ours)."""
    import email.parser
    import email.policy

    head = f"Content-Type: {response.headers['content-type']}\r\n\r\n".encode()
    message = email.parser.BytesParser(policy=email.policy.HTTP).parsebytes(head + response.content)
    assert message.is_multipart()
    return [
        (
            part.get_param("name", header="content-disposition"),
            part.get_content_type(),
            part.get_payload(decode=True),
        )
        for part in message.iter_parts()
    ]


def test_render_outputs_are_exactly_those_asked(client):
    """settings.outputs with several names: a multipart/mixed body, one named part per
    output in the order asked; one name: that file as the body."""
    settings = _settings(outputs=["depth.exr", "color.png", "label.png"])
    r = client.post("/v1/render", json={"scene": CUBE, "settings": settings})
    assert r.status_code == 200, r.text
    assert r.headers["content-type"].startswith("multipart/mixed; boundary=")
    parts = _mixed_parts(r)
    assert [(name, media) for name, media, _ in parts] == [
        ("depth.exr", "image/x-exr"),
        ("color.png", "image/png"),
        ("label.png", "image/png"),
    ]
    check_depth_exr(exr(parts[0][2]))
    check_color(parts[1][2])
    labels = png(parts[2][2])
    inside, outside = _masks()
    assert (labels[inside] == 1).all() and (labels[outside] == 0).all()

    one = client.post(
        "/v1/render", json={"scene": CUBE, "settings": _settings(outputs=["depth.exr"])}
    )
    assert one.status_code == 200 and one.headers["content-type"] == "image/x-exr"
    assert 'filename="depth.exr"' in one.headers["content-disposition"]
    check_depth_exr(exr(one.content))


def test_an_inline_scene_sent_again_is_loaded_once_and_renders_the_same(client):
    """The worker's scene cache takes inline JSON scenes too: the same document (its keys in
    another order the second time) comes back ``load;desc="cached"`` with the same image,
    and another document is loaded anew."""
    scene = {**CUBE, "materials": [{"color": [0.0, 0.0, 1.0, 1.0], "unlit": True}]}
    reordered = dict(reversed(list(scene.items())))
    bodies = [{"scene": s, "settings": _settings()} for s in (scene, reordered, scene, reordered)]
    replies = [client.post("/v1/render", json=body) for body in bodies]
    assert all(r.status_code == 200 for r in replies)
    timings = [r.headers["server-timing"] for r in replies]
    assert "load;dur=" in timings[0] and 'desc="cached"' not in timings[0]
    assert any('desc="cached"' in t for t in timings[1:])
    assert len({r.content for r in replies}) == 1
    inside, outside = _masks()
    rgba = png(replies[0].content)
    assert (rgba[inside] == [0, 0, 255, 255]).all() and (rgba[outside] == 0).all()
    green = {**CUBE, "materials": [{"color": [0.0, 1.0, 0.0, 1.0], "unlit": True}]}
    r = client.post("/v1/render", json={"scene": green, "settings": _settings()})
    assert 'desc="cached"' not in r.headers["server-timing"]
    assert (png(r.content)[inside] == [0, 255, 0, 255]).all()


def test_a_scene_file_sent_again_is_loaded_once_and_renders_the_same(client, needs_gltf):
    """The worker's scene cache: the same GLB bytes come back ``load;desc="cached"`` with the
    same image; the same .gltf with another asset is another scene (loaded, drawn anew)."""
    doc, blob = gltf_document([(*quad(-2.0, 0.5, x0=0.01), [0.0, 1.0, 0.0, 1.0])], uri_mode="glb")
    url = f"/v1/render?width={W}&height={H}"
    headers = {"content-type": "model/gltf-binary"}
    replies = [client.post(url, content=glb_bytes(doc, blob), headers=headers) for _ in range(4)]
    assert all(r.status_code == 200 for r in replies)
    timings = [r.headers["server-timing"] for r in replies]
    assert "load;dur=" in timings[0] and 'desc="cached"' not in timings[0]
    assert any("load;dur=" in t and 'desc="cached"' in t for t in timings[1:])
    assert len({r.content for r in replies}) == 1
    check_gltf_color(replies[0].content)

    doc, near = gltf_document([(*quad(-2.0, 0.5), [0.0, 1.0, 0.0, 1.0])], uri_mode="file")
    _, far = gltf_document([(*quad(-4.0, 0.5), [0.0, 1.0, 0.0, 1.0])], uri_mode="file")
    text = json.dumps(doc).encode()
    for _ in range(2):
        r = client.post(
            "/v1/render",
            files=[("scene", ("q.gltf", text)), ("assets", ("scene.bin", near))],
            data={"settings": json.dumps(_settings())},
        )
        check_gltf_color(r.content)
    r = client.post(
        "/v1/render",
        files=[("scene", ("q.gltf", text)), ("assets", ("scene.bin", far))],
        data={"settings": json.dumps(_settings())},
    )
    assert 'desc="cached"' not in r.headers["server-timing"]
    rgba = png(r.content)  # the quad twice as far: half the size on screen
    c = np.abs((np.arange(W) + 0.5) - W / 2)
    extent = np.maximum(*np.meshgrid(c, c))
    assert (rgba[extent < GLTF_HALF / 2 - 1] == [0, 255, 0, 255]).all()
    assert (rgba[extent > GLTF_HALF / 2 + 1] == 0).all()

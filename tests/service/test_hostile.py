"""Regression tests of the defects a load-and-fault run found (issue 10): each over HTTP to the
real service (the session's uvicorn and worker processes)."""

from __future__ import annotations

import base64
import json
import socket
import struct
import time
import zlib

import pytest

from tests.service.test_render import CUBE

PROBLEM = "application/problem+json"
DEPTH = 600  # passes json.loads, broke pickling for the worker before the depth bound


def _nested(depth: int) -> list:
    return json.loads("[" * depth + "]" * depth)


def _glb(document: dict, magic: bytes = b"glTF") -> bytes:
    js = json.dumps(document).encode()
    js += b" " * (-len(js) % 4)
    header = struct.pack("<4sII", magic, 2, 20 + len(js))
    return header + struct.pack("<II", len(js), 0x4E4F534A) + js


DEEP_NATIVE = {**CUBE, "extras": _nested(DEPTH)}
DEEP_GLTF = {"asset": {"version": "2.0"}, "extras": _nested(DEPTH)}
DEEP_FORMS = {
    "json-native": ("/v1/render", {"json": {"scene": DEEP_NATIVE}}),
    "json-native-job": ("/v1/jobs", {"json": {"scene": DEEP_NATIVE}}),
    "json-gltf": ("/v1/render", {"json": {"scene": {"gltf": DEEP_GLTF}}}),
    "json-gltf-job": ("/v1/jobs", {"json": {"scene": {"gltf": DEEP_GLTF}}}),
    "json-glb-base64": (
        "/v1/jobs",
        {"json": {"scene": {"glb": base64.b64encode(_glb(DEEP_GLTF)).decode()}}},
    ),
    "raw-glb": (
        "/v1/render",
        {"content": _glb(DEEP_GLTF), "headers": {"content-type": "model/gltf-binary"}},
    ),
    "raw-gltf-job": (
        "/v1/jobs",
        {"content": json.dumps(DEEP_GLTF), "headers": {"content-type": "model/gltf+json"}},
    ),
    "multipart-gltf": ("/v1/jobs", {"files": {"scene": ("a.gltf", json.dumps(DEEP_GLTF))}}),
    "multipart-glb": ("/v1/render", {"files": {"scene": ("a.glb", _glb(DEEP_GLTF))}}),
    "multipart-native": ("/v1/jobs", {"files": {"scene": ("a.json", json.dumps(DEEP_NATIVE))}}),
    "multipart-settings": (
        "/v1/render",
        {
            "files": {"scene": ("a.json", json.dumps(CUBE))},
            "data": {"settings": json.dumps({"camera": _nested(DEPTH)})},
        },
    ),
}


@pytest.mark.parametrize("form", sorted(DEEP_FORMS))
def test_nesting_depth_is_bounded_at_parse_time_in_every_form(client, form):
    """A JSON nested 600 deep anywhere is a 400 naming RENDER_MAX_JSON_DEPTH, before a job is
    made (never a 500, never a 202 whose job fails)."""
    path, kwargs = DEEP_FORMS[form]
    before = client.get("/v1/jobs", params={"page_size": 1000}).json()["jobs"]
    response = client.post(path, **kwargs)
    assert response.status_code == 400, response.text
    assert response.headers["content-type"].startswith(PROBLEM)
    problem = response.json()
    assert "RENDER_MAX_JSON_DEPTH = 64" in problem["detail"], problem
    assert problem["max_json_depth"] == 64
    after = client.get("/v1/jobs", params={"page_size": 1000}).json()["jobs"]
    assert len(after) == len(before)


def test_drake_endpoint_bounds_the_depth_too(client):
    form = {"width": "32", "height": "32", "image_type": "color", "near": "0.1", "far": "10"}
    form |= {"focal_x": "30", "focal_y": "30", "fov_x": "1", "fov_y": "1"}
    form |= {"center_x": "16", "center_y": "16"}
    response = client.post("/render", files={"scene": ("a.gltf", json.dumps(DEEP_GLTF))}, data=form)
    assert response.status_code == 400, response.text
    assert "RENDER_MAX_JSON_DEPTH" in response.text


def test_a_scene_within_the_depth_renders(client):
    from service.api.schemas import _triangle_gltf

    shallow = {**_triangle_gltf(), "extras": {"deep": _nested(40)}}
    response = client.post(
        "/v1/render", json={"scene": {"gltf": shallow}, "settings": {"width": 16, "height": 16}}
    )
    assert response.status_code == 200, response.text


def test_a_lone_surrogate_key_is_an_encodable_422(client):
    response = client.post(
        "/v1/render",
        content=b'{"\\ud800": 1, "scene": {"meshes": []}}',
        headers={"content-type": "application/json"},
    )
    assert response.status_code == 422, response.text
    assert response.headers["content-type"].startswith(PROBLEM)
    problem = json.loads(response.content.decode("utf-8"))  # valid UTF-8
    assert problem["errors"][0]["loc"] == ["\\ud800"]


def test_error_lists_are_capped_with_a_count_of_the_rest(client):
    """20k bad materials: a short 422 (the first 20 errors, the count of the rest), fast."""
    junk = {**CUBE, "materials": [{"color": "red", "junk": 1}] * 20000}
    started = time.monotonic()
    response = client.post("/v1/render", json={"scene": junk})
    elapsed = time.monotonic() - started
    assert response.status_code == 422, response.text[:500]
    problem = response.json()
    assert len(problem["errors"]) == 20
    assert problem["errors_omitted"] == 40000 - 20  # two errors a material
    assert len(response.content) < 10_000 and elapsed < 5.0
    junk_settings = {f"k{i}": i for i in range(20000)}
    response = client.post("/v1/render", json={"scene": CUBE, "settings": junk_settings})
    assert response.status_code == 422 and len(response.content) < 10_000
    assert response.json()["errors_omitted"] == 20000 - 20


def test_a_glb_with_the_wrong_magic_says_so(client):
    glb = _glb({"asset": {"version": "2.0"}}, magic=b"GLTF")
    for kwargs in (
        {"content": glb, "headers": {"content-type": "model/gltf-binary"}},
        {"json": {"scene": {"glb": base64.b64encode(glb).decode()}}},
    ):
        response = client.post("/v1/render", **kwargs)
        assert response.status_code == 422, response.text
        detail = response.json()["detail"]
        assert "a GLB file" in detail and "b'glTF'" in detail and "UTF-8" not in detail


def _png_header(width: int, height: int) -> bytes:
    def chunk(kind: bytes, data: bytes) -> bytes:
        crc = zlib.crc32(kind + data) & 0xFFFFFFFF
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", crc)

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    return (
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", ihdr)
        + chunk(b"IDAT", zlib.compress(b"\0" * 16))
        + chunk(b"IEND", b"")
    )


def test_an_image_bomb_quotes_the_configured_limit(client):
    """A 100000² PNG header (over Pillow's own bomb threshold): 413 naming the configured
    texture limit (the tests' RENDER_MAX_TEXTURE_PIXELS = 65536), not Pillow's."""
    bomb = base64.b64encode(_png_header(100_000, 100_000)).decode()
    settings = {"width": 16, "height": 16, "environment": {"image": bomb}}
    response = client.post("/v1/render", json={"scene": CUBE, "settings": settings})
    assert response.status_code == 413, response.text
    detail = response.json()["detail"]
    assert "65536 pixels" in detail and "89478485" not in detail, detail


def _metric(client, name: str, labels: str = "") -> float:
    total = 0.0
    for line in client.get("/metrics").text.splitlines():
        if line.startswith(name + ("{" if labels else "")) and labels in line:
            total += float(line.rsplit(" ", 1)[1])
    return total


def test_a_hang_up_mid_upload_is_a_client_disconnect_not_a_500(service, client):
    errors_before = _metric(client, "render_http_requests_total", 'status="500"')
    before = _metric(client, "render_client_disconnects_total", 'stage="upload"')
    for _ in range(3):
        with socket.create_connection(("127.0.0.1", service.port), timeout=10) as s:
            s.sendall(
                b"POST /v1/render HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
                b'Content-Length: 100000\r\n\r\n{"scene": {"meshes": ['
            )
            time.sleep(0.2)
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        if _metric(client, "render_client_disconnects_total", 'stage="upload"') >= before + 3:
            break
        time.sleep(0.1)
    assert _metric(client, "render_client_disconnects_total", 'stage="upload"') >= before + 3
    assert _metric(client, "render_http_requests_total", 'status="500"') == errors_before
    assert _metric(client, "render_http_requests_total", 'status="499"') >= 3
    assert client.get("/readyz").status_code == 200


def test_the_texture_cache_is_a_setting(monkeypatch):
    from renderer.textures import TEXTURE_CACHE
    from service.core.config import ServiceSettings
    from service.workers.tasks import setup_worker

    monkeypatch.setenv("RENDER_TEXTURE_CACHE_BYTES", "12345")
    assert ServiceSettings().texture_cache_bytes == 12345
    kept = TEXTURE_CACHE.max_bytes
    try:
        setup_worker(1, 12345)
        assert TEXTURE_CACHE.max_bytes == 12345
    finally:
        TEXTURE_CACHE.max_bytes = kept


def test_the_prepared_scene_cache_is_a_setting(monkeypatch):
    """RENDER_PREPARED_CACHE_BYTES bounds each worker's prepared scenes; unset, the renderer's
    default stays."""
    from pydantic import ValidationError

    from renderer.pipeline.prepared import PREPARED_SCENE_BYTES, PREPARED_SCENES
    from service.core.config import ServiceSettings
    from service.workers.tasks import setup_worker

    assert ServiceSettings().prepared_cache_bytes is None
    monkeypatch.setenv("RENDER_PREPARED_CACHE_BYTES", "0")
    settings = ServiceSettings()
    assert settings.prepared_cache_bytes == 0
    kept = PREPARED_SCENES.max_bytes
    assert kept == PREPARED_SCENE_BYTES
    try:
        setup_worker(1, None, None, settings.prepared_cache_bytes)
        assert PREPARED_SCENES.max_bytes == 0
        setup_worker(1)  # unset: left as it is
        assert PREPARED_SCENES.max_bytes == 0
    finally:
        PREPARED_SCENES.max_bytes = kept
    monkeypatch.setenv("RENDER_PREPARED_CACHE_BYTES", "-1")
    with pytest.raises(ValidationError):
        ServiceSettings()


def test_each_limit_is_defined_once():
    """ServiceSettings has a field for each renderer Limit, with the Limit's default, and
    builds the Limits from them."""
    from dataclasses import fields

    from renderer.settings import Limits
    from service.core.config import ServiceSettings

    settings = ServiceSettings()
    for f in fields(Limits):
        assert ServiceSettings.model_fields[f.name].default == f.default
    assert settings.limits == Limits()

"""Bad requests: each kind gets its 4xx and an RFC 9457 problem+json body naming the fault."""

from __future__ import annotations

import base64
import json

import numpy as np
import pytest

from tests.service.scenes import glb_bytes, gltf_document, grid, quad, two_quads_scene

MAX_BODY = 4 * 1024 * 1024


def _json(body) -> dict:
    return {"content": json.dumps(body).encode(), "headers": {"content-type": "application/json"}}


def _scene() -> dict:
    return {"gltf": two_quads_scene()}


def _gltf_with_uri(uri: str) -> dict:
    doc = two_quads_scene()
    doc["buffers"][0]["uri"] = uri
    return {"gltf": doc}


def _truncated_glb() -> bytes:
    doc, blob = gltf_document([(*quad(-2.0, 0.5), [1, 0, 0, 1])], uri_mode="glb")
    return glb_bytes(doc, blob)[:-40]


def _bad_accessor() -> dict:
    doc = two_quads_scene()
    doc["meshes"][0]["primitives"][0]["indices"] = 99
    return {"gltf": doc}


def _many_triangles() -> bytes:
    doc, blob = gltf_document([(*grid(320, -2.0, 1.0), [1, 1, 1, 1])], uri_mode="glb")
    return glb_bytes(doc, blob)  # 204 800 triangles > RENDER_MAX_TRIANGLES = 200 000


def _big_texture() -> dict:
    import io

    from PIL import Image

    doc = two_quads_scene()
    png = io.BytesIO()
    Image.fromarray(np.zeros((300, 300, 3), np.uint8)).save(png, format="PNG")
    doc["images"] = [{"uri": "data:image/png;base64," + base64.b64encode(png.getvalue()).decode()}]
    doc["textures"] = [{"source": 0}]
    doc["materials"][0]["pbrMetallicRoughness"]["baseColorTexture"] = {"index": 0}
    doc["meshes"][0]["primitives"][0]["attributes"]["TEXCOORD_0"] = 0  # reuses POSITION: wrong
    return {"gltf": doc}


def _multipart(files, data=None) -> dict:
    return {"files": files, "data": data or {}}


def _chunked_big():
    def gen():
        chunk = b"x" * 65536
        for _ in range(MAX_BODY // len(chunk) + 2):
            yield chunk

    return {"content": gen(), "headers": {"content-type": "application/json"}}


# (id, method, path, request kwargs, status, a loc element expected in errors (or None))
CASES = [
    (
        "malformed-json",
        "POST",
        "/v1/render",
        {"content": b'{"scene": ', "headers": {"content-type": "application/json"}},
        400,
        "body",
    ),
    (
        "deeply-nested-json",
        "POST",
        "/v1/render",
        {"content": b"[" * 100000, "headers": {"content-type": "application/json"}},
        400,
        "body",
    ),
    ("json-not-object", "POST", "/v1/render", _json([1, 2]), 422, "body"),
    ("missing-scene", "POST", "/v1/render", _json({"settings": {}}), 422, "scene"),
    ("unknown-top-key", "POST", "/v1/render", _json({"scene": _scene(), "x": 1}), 422, "x"),
    (
        "width-wrong-type",
        "POST",
        "/v1/render",
        _json({"scene": _scene(), "settings": {"width": "abc"}}),
        422,
        "width",
    ),
    (
        "width-zero",
        "POST",
        "/v1/render",
        _json({"scene": _scene(), "settings": {"width": 0}}),
        422,
        "width",
    ),
    (
        "samples-not-square",
        "POST",
        "/v1/render",
        _json({"scene": _scene(), "settings": {"samples": 3}}),
        422,
        "samples",
    ),
    (
        "unknown-shading",
        "POST",
        "/v1/render",
        _json({"scene": _scene(), "settings": {"shading": "raytraced"}}),
        422,
        "shading",
    ),
    (
        "unknown-setting",
        "POST",
        "/v1/render",
        _json({"scene": _scene(), "settings": {"speed": 11}}),
        422,
        "speed",
    ),
    (
        "unknown-format",
        "POST",
        "/v1/render",
        _json({"scene": _scene(), "settings": {"format": "gif"}}),
        422,
        "format",
    ),
    (
        "unknown-output",
        "POST",
        "/v1/jobs",
        _json({"scene": _scene(), "settings": {"outputs": ["color.jpg"]}}),
        422,
        "outputs",
    ),
    (
        "bad-camera",
        "POST",
        "/v1/render",
        _json(
            {"scene": _scene(), "settings": {"camera": {"eye": [0, 0, 1], "znear": 2, "zfar": 1}}}
        ),
        422,
        "camera",
    ),
    (
        "settings-not-object",
        "POST",
        "/v1/render",
        _json({"scene": _scene(), "settings": [1]}),
        422,
        "settings",
    ),
    (
        "width-over-limit",
        "POST",
        "/v1/render",
        _json({"scene": _scene(), "settings": {"width": 4096}}),
        413,
        "width",
    ),
    (
        "pixels-over-limit",
        "POST",
        "/v1/render",
        _json({"scene": _scene(), "settings": {"width": 2000, "height": 2000}}),
        413,
        "width",
    ),
    (
        "samples-over-limit",
        "POST",
        "/v1/render",
        _json({"scene": _scene(), "settings": {"samples": 25}}),
        413,
        "samples",
    ),
    (
        "shadow-map-over-limit",
        "POST",
        "/v1/render",
        _json({"scene": _scene(), "settings": {"shadows": True, "shadow_map_size": 8192}}),
        413,
        "shadow_map_size",
    ),
    (
        "body-over-limit",
        "POST",
        "/v1/render",
        {"content": b"{" + b" " * MAX_BODY + b"}", "headers": {"content-type": "application/json"}},
        413,
        "body",
    ),
    ("chunked-body-over-limit", "POST", "/v1/render", _chunked_big(), 413, "body"),
    (
        "unknown-content-type",
        "POST",
        "/v1/render",
        {"content": b"hello", "headers": {"content-type": "text/plain"}},
        415,
        "content-type",
    ),
    ("no-content-type", "POST", "/v1/jobs", {"content": b"hello"}, 415, "content-type"),
    ("scene-not-object", "POST", "/v1/render", _json({"scene": "box"}), 422, "scene"),
    (
        "gltf-with-extra-key",
        "POST",
        "/v1/render",
        _json({"scene": {"gltf": two_quads_scene(), "glb": "AA=="}}),
        422,
        "scene",
    ),
    ("glb-not-string", "POST", "/v1/render", _json({"scene": {"glb": 5}}), 422, "glb"),
    ("glb-bad-base64", "POST", "/v1/render", _json({"scene": {"glb": "%%%not base64"}}), 422, None),
    (
        "path-escaping-uri",
        "POST",
        "/v1/render",
        _json({"scene": _gltf_with_uri("../../../../etc/passwd")}),
        422,
        None,
    ),
    (
        "absolute-file-uri",
        "POST",
        "/v1/render",
        _json({"scene": _gltf_with_uri("file:///etc/passwd")}),
        422,
        None,
    ),
    (
        "network-uri",
        "POST",
        "/v1/render",
        _json({"scene": _gltf_with_uri("http://127.0.0.1:9/x.bin")}),
        422,
        None,
    ),
    ("accessor-out-of-range", "POST", "/v1/render", _json({"scene": _bad_accessor()}), 422, None),
    (
        "triangles-over-limit",
        "POST",
        "/v1/render",
        {"content": _many_triangles(), "headers": {"content-type": "model/gltf-binary"}},
        413,
        None,
    ),
    ("texture-over-limit", "POST", "/v1/render", _json({"scene": _big_texture()}), 413, None),
    (
        "truncated-glb",
        "POST",
        "/v1/render",
        {"content": _truncated_glb(), "headers": {"content-type": "model/gltf-binary"}},
        422,
        None,
    ),
    (
        "empty-glb-body",
        "POST",
        "/v1/render",
        {"content": b"", "headers": {"content-type": "model/gltf-binary"}},
        422,
        "body",
    ),
    (
        "unknown-query-setting",
        "POST",
        "/v1/render?speed=3",
        {"content": b"glTF", "headers": {"content-type": "model/gltf-binary"}},
        422,
        "speed",
    ),
    (
        "query-bool-not-bool",
        "POST",
        "/v1/render?shadows=yes",
        {"content": b"glTF", "headers": {"content-type": "model/gltf-binary"}},
        422,
        "shadows",
    ),
    (
        "query-int-not-int",
        "POST",
        "/v1/render?width=1.5",
        {"content": b"glTF", "headers": {"content-type": "model/gltf-binary"}},
        422,
        "width",
    ),
    (
        "query-settings-with-json",
        "POST",
        "/v1/render?width=64",
        _json({"scene": _scene()}),
        422,
        "query",
    ),
    (
        "multipart-no-scene",
        "POST",
        "/v1/render",
        _multipart({"assets": ("a.bin", b"123")}),
        422,
        "scene",
    ),
    (
        "multipart-unknown-part",
        "POST",
        "/v1/render",
        _multipart({"scene": ("s.gltf", b"{}"), "extra": ("x", b"1")}),
        422,
        "extra",
    ),
    (
        "multipart-bad-settings-json",
        "POST",
        "/v1/render",
        _multipart(
            {"scene": ("s.gltf", json.dumps(two_quads_scene()).encode())}, {"settings": "{width: 3"}
        ),
        400,
        "settings",
    ),
    (
        "multipart-duplicate-assets",
        "POST",
        "/v1/render",
        _multipart(
            [("scene", ("s.gltf", b"{}")), ("assets", ("a.bin", b"1")), ("assets", ("a.bin", b"2"))]
        ),
        422,
        "assets",
    ),
    (
        "multipart-missing-asset",
        "POST",
        "/v1/render",
        _multipart({"scene": ("s.gltf", json.dumps(_gltf_with_uri("scene.bin")["gltf"]).encode())}),
        422,
        None,
    ),
    (
        "multipart-scene-not-gltf",
        "POST",
        "/v1/render",
        _multipart({"scene": ("s.gltf", b"\x00\x01not json")}),
        422,
        None,
    ),
    (
        "multipart-boundary-broken",
        "POST",
        "/v1/render",
        {
            "content": b'--zzz\r\nContent-Disposition: form-data; name="scene"\r\n\r\nabc',
            "headers": {"content-type": "multipart/form-data; boundary=yyy"},
        },
        None,
        None,
    ),
    ("unknown-job", "GET", "/v1/jobs/" + "0" * 32, {}, 404, "job_id"),
    ("malformed-job-id", "GET", "/v1/jobs/..%2F..%2Fetc", {}, 404, None),
    ("cancel-unknown-job", "POST", "/v1/jobs/" + "1" * 32 + "/cancel", {}, 404, "job_id"),
    ("delete-unknown-job", "DELETE", "/v1/jobs/" + "2" * 32, {}, 404, "job_id"),
    ("output-of-unknown-job", "GET", "/v1/jobs/" + "3" * 32 + "/outputs/color.png", {}, 404, None),
    (
        "bad-idempotency-key",
        "POST",
        "/v1/jobs",
        {
            "content": json.dumps({"scene": _scene()}).encode(),
            "headers": {"content-type": "application/json", "idempotency-key": "x" * 300},
        },
        400,
        "Idempotency-Key",
    ),
    ("method-not-allowed", "GET", "/v1/render", {}, 405, None),
    ("unknown-path", "GET", "/v1/nothing", {}, 404, None),
]


# One problem type per kind of mistake, one title per type (docs/service.md "Errors"),
# written out here independently of the service's table.
TITLES = {
    "bad-request": "Bad request",
    "not-found": "Not found",
    "method-not-allowed": "Method not allowed",
    "over-limit": "Over a configured limit",
    "unsupported-media-type": "Unsupported media type",
    "invalid-request": "Invalid request",
    "invalid-settings": "Invalid settings",
    "invalid-scene": "Invalid scene",
}

S, SC = "settings", "scene"
# id -> (status, problem type, the first error's full loc; None: no errors listed)
EXPECTED = {
    "malformed-json": (400, "bad-request", ["body"]),
    "deeply-nested-json": (400, "bad-request", ["body"]),
    "json-not-object": (422, "invalid-request", ["body"]),
    "missing-scene": (422, "invalid-scene", [SC]),
    "unknown-top-key": (422, "invalid-request", ["x"]),
    "width-wrong-type": (422, "invalid-settings", [S, "width"]),
    "width-zero": (422, "invalid-settings", [S, "width"]),
    "samples-not-square": (422, "invalid-settings", [S, "samples"]),
    "unknown-shading": (422, "invalid-settings", [S, "shading"]),
    "unknown-setting": (422, "invalid-settings", [S, "speed"]),
    "unknown-format": (422, "invalid-settings", [S, "format"]),
    "unknown-output": (422, "invalid-settings", [S, "outputs", 0]),
    "bad-camera": (422, "invalid-settings", [S, "camera"]),
    "settings-not-object": (422, "invalid-settings", [S]),
    "width-over-limit": (413, "over-limit", [S, "width"]),
    "pixels-over-limit": (413, "over-limit", [S, "width"]),
    "samples-over-limit": (413, "over-limit", [S, "samples"]),
    "shadow-map-over-limit": (413, "over-limit", [S, "shadow_map_size"]),
    "body-over-limit": (413, "over-limit", ["body"]),
    "chunked-body-over-limit": (413, "over-limit", ["body"]),
    "unknown-content-type": (415, "unsupported-media-type", ["header", "content-type"]),
    "no-content-type": (415, "unsupported-media-type", ["header", "content-type"]),
    "scene-not-object": (422, "invalid-scene", [SC]),
    "gltf-with-extra-key": (422, "invalid-scene", [SC, "glb"]),
    "glb-not-string": (422, "invalid-scene", [SC, "glb"]),
    "glb-bad-base64": (422, "invalid-scene", [SC, "glb"]),
    "path-escaping-uri": (422, "invalid-scene", [SC, "gltf", "buffers", 0, "uri"]),
    "absolute-file-uri": (422, "invalid-scene", [SC, "gltf", "buffers", 0, "uri"]),
    "network-uri": (422, "invalid-scene", [SC, "gltf", "buffers", 0, "uri"]),
    "accessor-out-of-range": (
        422,
        "invalid-scene",
        [SC, "gltf", "meshes", 0, "primitives", 0, "indices"],
    ),
    "triangles-over-limit": (413, "over-limit", [SC, "gltf", "accessors", 1, "count"]),
    "texture-over-limit": (413, "over-limit", [SC, "gltf", "images", 0]),
    "truncated-glb": (422, "invalid-scene", [SC, "glb", "header", "length"]),
    "empty-glb-body": (422, "invalid-scene", [SC]),
    "unknown-query-setting": (422, "invalid-settings", ["query", "speed"]),
    "query-bool-not-bool": (422, "invalid-settings", ["query", "shadows"]),
    "query-int-not-int": (422, "invalid-settings", ["query", "width"]),
    "query-settings-with-json": (422, "invalid-settings", ["query"]),
    "multipart-no-scene": (422, "invalid-scene", [SC]),
    "multipart-unknown-part": (422, "invalid-request", ["extra"]),
    "multipart-bad-settings-json": (400, "bad-request", [S]),
    "multipart-duplicate-assets": (422, "invalid-scene", ["assets", 1]),
    "multipart-missing-asset": (422, "invalid-scene", [SC, "gltf", "buffers", 0, "uri"]),
    "multipart-scene-not-gltf": (422, "invalid-scene", [SC]),
    "multipart-garbage-glb": (422, "invalid-scene", [SC, "glb", "header", "magic"]),
    "multipart-gltf-assets-missing": (422, "invalid-scene", [SC, "gltf", "buffers", 0, "uri"]),
    "native-bad-radius": (422, "invalid-scene", [SC, "meshes", 0, "radius"]),
    "native-unknown-material": (422, "invalid-scene", [SC, "meshes", 0, "material"]),
    "environment-not-base64": (422, "invalid-settings", [S, "environment", "image"]),
    "environment-not-an-image": (422, "invalid-settings", [S, "environment", "image"]),
    "multipart-boundary-broken": (400, "bad-request", ["body"]),
    "unknown-job": (404, "not-found", ["path", "job_id"]),
    "malformed-job-id": (404, "not-found", None),
    "cancel-unknown-job": (404, "not-found", ["path", "job_id"]),
    "delete-unknown-job": (404, "not-found", ["path", "job_id"]),
    "output-of-unknown-job": (404, "not-found", ["path", "job_id"]),
    "bad-idempotency-key": (400, "bad-request", ["header", "Idempotency-Key"]),
    "method-not-allowed": (405, "method-not-allowed", None),
    "unknown-path": (404, "not-found", None),
}

_TWO_MISSING = two_quads_scene()
_TWO_MISSING["buffers"][0]["uri"] = "geometry.bin"
_TWO_MISSING["images"] = [{"uri": "albedo.png"}, {"uri": "normal%20map.png"}]

CASES += [
    (
        "multipart-garbage-glb",
        "POST",
        "/v1/render",
        _multipart({"scene": ("model.glb", b"PK\x03\x04 this is a zip, not a GLB" * 4)}),
        None,
        None,
    ),
    (
        "multipart-gltf-assets-missing",
        "POST",
        "/v1/render",
        _multipart({"scene": ("s.gltf", json.dumps(_TWO_MISSING).encode())}),
        None,
        None,
    ),
    (
        "native-bad-radius",
        "POST",
        "/v1/render",
        _json({"scene": {"meshes": [{"type": "sphere", "radius": -1}]}}),
        None,
        None,
    ),
    (
        "native-unknown-material",
        "POST",
        "/v1/render",
        _json({"scene": {"meshes": [{"type": "cube", "material": "gold"}]}}),
        None,
        None,
    ),
    (
        "environment-not-base64",
        "POST",
        "/v1/render",
        _json({"scene": _scene(), "settings": {"environment": {"image": "%%%"}}}),
        None,
        None,
    ),
    (
        "environment-not-an-image",
        "POST",
        "/v1/render",
        _json({"scene": _scene(), "settings": {"environment": {"image": "aGVsbG8gd29ybGQ="}}}),
        None,
        None,
    ),
]


def _loc_ok(loc) -> bool:
    return isinstance(loc, list) and all(
        isinstance(p, str) or (isinstance(p, int) and not isinstance(p, bool)) for p in loc
    )


@pytest.mark.parametrize(
    ("name", "method", "path", "kwargs"),
    [c[:4] for c in CASES],
    ids=[c[0] for c in CASES],
)
def test_bad_request_is_problem_json(client, name, method, path, kwargs):
    """Every kind of mistake: its status, its one type and title, and every loc an array of
    path segments from the top of the request (a glTF path under ["scene", "gltf"])."""
    status, kind, loc = EXPECTED[name]
    response = client.request(method, path, **kwargs)
    assert response.status_code == status, response.text
    assert response.headers["content-type"].startswith("application/problem+json")
    problem = response.json()
    assert set(problem) >= {"type", "title", "status", "detail", "errors"}
    assert problem["status"] == response.status_code
    assert problem["type"] == f"urn:render-service:problem:{kind}", problem
    assert problem["title"] == TITLES[kind], problem
    assert isinstance(problem["errors"], list)
    for error in problem["errors"]:
        assert set(error) == {"loc", "msg"} and _loc_ok(error["loc"]), error
        assert not error["msg"].startswith(("Value error", "Assertion failed")), error
    assert "Value error, " not in problem["detail"]
    if loc is not None:
        assert problem["errors"] and problem["errors"][0]["loc"] == loc, problem


def test_every_missing_gltf_asset_in_one_error(client):
    response = client.post(
        "/v1/render", files={"scene": ("s.gltf", json.dumps(_TWO_MISSING).encode())}
    )
    problem = response.json()
    assert [e["loc"] for e in problem["errors"]] == [
        ["scene", "gltf", "buffers", 0, "uri"],
        ["scene", "gltf", "images", 0, "uri"],
        ["scene", "gltf", "images", 1, "uri"],
    ]
    for name in ("geometry.bin", "albedo.png", "normal map.png"):
        assert name in problem["detail"]


def test_at_least_25_kinds():
    assert len(CASES) >= 25


def test_idempotency_key_reused_with_other_body(client):
    headers = {"content-type": "application/json", "idempotency-key": "reuse-test-1"}
    first = client.post("/v1/jobs", content=json.dumps({"scene": _scene()}), headers=headers)
    assert first.status_code == 202
    again = client.post("/v1/jobs", content=json.dumps({"scene": _scene()}), headers=headers)
    assert again.status_code == 200 and again.json()["id"] == first.json()["id"]
    other = client.post(
        "/v1/jobs",
        headers=headers,
        content=json.dumps({"scene": _scene(), "settings": {"width": 64}}),
    )
    assert other.status_code == 422
    assert "Idempotency-Key" in json.dumps(other.json()["errors"])


def test_output_before_success_and_unknown_name(client):
    body = {"scene": _scene(), "settings": {"width": 32, "height": 32}}
    job = client.post("/v1/jobs", json=body).json()
    unknown = client.get(f"/v1/jobs/{job['id']}/outputs/secret.txt")
    assert unknown.status_code == 404
    assert unknown.headers["content-type"].startswith("application/problem+json")


def test_a_stalled_body_is_408(tmp_path):
    """A client that stops sending its body is cut off (RENDER_BODY_TIMEOUT_SECONDS)."""
    import socket

    from tests.service.conftest import ServiceProcess

    svc = ServiceProcess(
        tmp_path / "data", workers=1, env={"RENDER_BODY_TIMEOUT_SECONDS": "1"}
    ).start()
    try:
        with socket.create_connection(("127.0.0.1", svc.port), timeout=10) as s:
            s.sendall(
                b"POST /v1/render HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
                b'Content-Length: 1000\r\n\r\n{"scene": '
            )
            reply = s.recv(4096).decode()
        assert reply.startswith("HTTP/1.1 408"), reply
        assert "application/problem+json" in reply
    finally:
        svc.stop()


def test_a_renderer_crash_and_a_service_crash_are_one_problem_type():
    """A worker whose render raises something unexpected (here: limits that are not a
    Limits) answers the same internal-error problem as the app's handler of a crash."""
    import asyncio

    import httpx
    from fastapi import FastAPI

    from renderer.settings import RenderSettings
    from service.core.problems import install_handlers
    from service.workers.tasks import RenderTask, run_task

    crashed = run_task(
        RenderTask(
            settings=RenderSettings(width=8, height=8),
            document=_scene(),
            limits="not limits",  # type: ignore[arg-type]
        )
    )
    assert not crashed.ok
    worker = crashed.problem
    app = FastAPI()
    install_handlers(app)

    @app.get("/boom")
    def boom():
        raise ZeroDivisionError("a bug")

    async def get() -> dict:
        transport = httpx.ASGITransport(app=app, raise_app_exceptions=False)
        async with httpx.AsyncClient(transport=transport, base_url="http://app") as client:
            return (await client.get("/boom")).json()

    served = asyncio.run(get())
    assert worker["type"] == served["type"] == "urn:render-service:problem:internal-error"
    assert worker["title"] == served["title"] == "Internal error"
    assert worker["status"] == served["status"] == 500
    assert "AttributeError" in worker["detail"]

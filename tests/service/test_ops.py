"""Operations: health, readiness, metrics, request ids, bearer-token auth and CORS."""

from __future__ import annotations

import json

import pytest

from tests.service.conftest import ServiceProcess
from tests.service.test_render import CUBE


def test_health_and_ready(client):
    assert client.get("/healthz").json() == {"status": "ok"}
    ready = client.get("/readyz")
    assert ready.status_code == 200 and ready.json()["status"] == "ready"
    assert ready.json()["workers"] == 2


def test_metrics_count_requests_and_renders(client):
    r = client.post("/v1/render", json={"scene": CUBE, "settings": {"width": 16, "height": 16}})
    assert r.status_code == 200
    client.post("/v1/render", content=b"x", headers={"content-type": "text/plain"})
    text = client.get("/metrics").text
    lines = {
        line.rsplit(" ", 1)[0]: float(line.rsplit(" ", 1)[1])
        for line in text.splitlines()
        if line and not line.startswith("#")
    }
    assert lines['render_http_requests_total{method="POST",route="/v1/render",status="200"}'] >= 1
    assert lines['render_http_requests_total{method="POST",route="/v1/render",status="415"}'] >= 1
    assert lines['render_render_seconds_count{kind="render"}'] >= 1
    assert 'render_http_request_duration_seconds_bucket{le="0.005",route="/v1/render"}' in lines
    assert "render_queue_depth" in lines and "render_worker_restarts_total" in lines


def test_request_id_is_echoed(client):
    r = client.get("/healthz", headers={"X-Request-ID": "abc-123"})
    assert r.headers["x-request-id"] == "abc-123"
    assert len(client.get("/healthz").headers["x-request-id"]) == 32


@pytest.fixture(scope="module")
def secured(tmp_path_factory):
    svc = ServiceProcess(
        tmp_path_factory.mktemp("auth") / "data",
        workers=1,
        env={
            "RENDER_API_KEYS": "first-key,second-key",
            "RENDER_CORS_ORIGINS": "https://app.example",
            "RENDER_LOG_LEVEL": "INFO",
        },
    ).start()
    yield svc
    svc.stop()


def test_api_keys_guard_every_api_call(secured):
    body = {"scene": CUBE, "settings": {"width": 8, "height": 8}}
    with secured.client() as c:
        for method, path in [
            ("POST", "/v1/render"),
            ("POST", "/v1/jobs"),
            ("GET", "/v1/jobs/" + "0" * 32),
            ("POST", "/render"),
            ("DELETE", "/v1/jobs/" + "0" * 32),
        ]:
            r = c.request(method, path, json=body)
            assert r.status_code == 401, (method, path, r.text)
            assert r.headers["www-authenticate"].startswith("Bearer")
        wrong = c.post("/v1/render", json=body, headers={"Authorization": "Bearer nope"})
        assert wrong.status_code == 401
        assert wrong.headers["content-type"].startswith("application/problem+json")
        basic = c.post("/v1/render", json=body, headers={"Authorization": "Basic first-key"})
        assert basic.status_code == 401
        for key in ("first-key", "second-key"):
            ok = c.post("/v1/render", json=body, headers={"Authorization": f"Bearer {key}"})
            assert ok.status_code == 200
        for open_path in ("/healthz", "/readyz", "/metrics", "/docs", "/openapi.json", "/"):
            assert c.get(open_path).status_code == 200, open_path


def test_cors_preflight(secured):
    with secured.client() as c:
        r = c.options(
            "/v1/render",
            headers={
                "Origin": "https://app.example",
                "Access-Control-Request-Method": "POST",
                "Access-Control-Request-Headers": "authorization,content-type",
            },
        )
        assert r.status_code == 200
        assert r.headers["access-control-allow-origin"] == "https://app.example"
        other = c.options(
            "/v1/render",
            headers={"Origin": "https://evil.example", "Access-Control-Request-Method": "POST"},
        )
        assert "access-control-allow-origin" not in other.headers


def test_logs_are_json_with_request_ids(secured):
    import time

    with secured.client() as c:
        c.get("/healthz", headers={"X-Request-ID": "log-check-1"})
        job = c.post(
            "/v1/jobs",
            json={"scene": CUBE, "settings": {"width": 8, "height": 8}},
            headers={"Authorization": "Bearer first-key"},
        ).json()
        time.sleep(1.0)
    records = []
    for line in secured.log_path.read_text().splitlines():
        try:
            records.append(json.loads(line))
        except ValueError:
            continue
    assert records, "no JSON log lines"
    assert all({"ts", "level", "logger", "msg"} <= set(r) for r in records)
    mine = [r for r in records if r.get("request_id") == "log-check-1"]
    assert mine and mine[0]["path"] == "/healthz" and mine[0]["status"] == 200
    assert any(r.get("job_id") == job["id"] and r["msg"] == "job finished" for r in records)

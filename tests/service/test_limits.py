"""Per-key limits over HTTP against the real service: each quota and the rate limit hit
(429 problem+json naming the limit, Retry-After) and recovered, the limits in /metrics per key
name behind RENDER_METRICS_KEY, and a key file rotated under SIGHUP while a request that
authenticated with the old key is still uploading."""

from __future__ import annotations

import json
import os
import signal
import threading
import time

import httpx
import pytest

from renderer.settings import SHADINGS
from tests.service.conftest import ServiceProcess, wait_job
from tests.service.test_jobs import slow_body, wait_status
from tests.service.test_render import CUBE

KEYS = {
    "runner": "runner-key-11",
    "queuer": "queuer-key-22",
    "pixeler": "pixeler-key-33",
    "chatty": "chatty-key-44",
    "other": "other-key-55",
    "sheeter": "sheeter-key-77",
    "sheetpix": "sheetpix-key-88",
}
METRICS_KEY = "metrics-key-66"
LIMITS = {
    "runner": {"running_jobs": 1},
    "queuer": {"running_jobs": 1, "queued_jobs": 1},
    "pixeler": {"pixels_per_hour": 2048},
    "chatty": {"requests_per_minute": 60, "request_burst": 3},
    "sheeter": {"running_jobs": 1},
    "sheetpix": {"pixels_per_hour": 1000},
}
QUICK = {"scene": CUBE, "settings": {"width": 8, "height": 8, "outputs": ["color.png"]}}


def auth(key: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {key}"}


def limit_problem(limit: str, setting: str, detail: str) -> dict:
    return {
        "type": "urn:render-service:problem:limit-reached",
        "title": "Limit reached",
        "status": 429,
        "detail": detail,
        "errors": [{"loc": ["limit", limit], "msg": f"over {setting}"}],
        "limit": limit,
    }


@pytest.fixture(scope="module")
def limited(tmp_path_factory):
    root = tmp_path_factory.mktemp("limits")
    keys_file = root / "keys.txt"
    keys_file.write_text("# rotated under SIGHUP\nrotating:first-file-key\n")
    svc = ServiceProcess(
        root / "data",
        env={
            "RENDER_API_KEYS": ",".join(f"{n}:{k}" for n, k in KEYS.items()),
            "RENDER_API_KEYS_FILE": str(keys_file),
            "RENDER_KEY_LIMITS": json.dumps(LIMITS),
            "RENDER_KEY_PIXELS_WINDOW_SECONDS": "3",
            "RENDER_METRICS_KEY": METRICS_KEY,
            "RENDER_LOG_LEVEL": "INFO",
        },
    ).start()
    svc.keys_file = keys_file
    yield svc
    svc.stop()


@pytest.fixture(scope="module")
def clients(limited):
    made = {name: limited.client(headers=auth(key)) for name, key in KEYS.items()}
    yield made
    for c in made.values():
        c.close()


def test_running_jobs_limit(clients):
    runner, other = clients["runner"], clients["other"]
    slow = runner.post("/v1/jobs", json=slow_body(1024)).json()
    wait_status(runner, slow["id"], "running")
    refused = runner.post("/v1/render", json=QUICK)
    assert refused.status_code == 429
    assert refused.headers["retry-after"] == "2"  # RENDER_RETRY_AFTER_SECONDS
    assert refused.headers["content-type"] == "application/problem+json"
    assert refused.json() == limit_problem(
        "running_jobs",
        "RENDER_KEY_MAX_RUNNING_JOBS",
        "the key 'runner' has 1 renders running; its running_jobs limit is 1",
    )
    # a job over the limit is accepted and waits, though a worker is free for other keys
    waiting = runner.post("/v1/jobs", json=QUICK)
    assert waiting.status_code == 202
    assert other.post("/v1/render", json=QUICK).status_code == 200
    time.sleep(1.2)  # the dispatcher looks at least once a second
    assert runner.get(f"/v1/jobs/{waiting.json()['id']}").json()["status"] == "queued"
    assert runner.post(f"/v1/jobs/{slow['id']}/cancel").status_code == 200
    assert wait_job(runner, waiting.json()["id"])["status"] == "succeeded"
    again = runner.post("/v1/render", json=QUICK)
    assert again.status_code == 200 and again.content.startswith(b"\x89PNG")


def test_queued_jobs_limit(clients):
    queuer = clients["queuer"]
    slow = queuer.post("/v1/jobs", json=slow_body(1024)).json()
    wait_status(queuer, slow["id"], "running")
    second = queuer.post("/v1/jobs", json=QUICK)
    assert second.status_code == 202 and second.json()["status"] == "queued"
    refused = queuer.post("/v1/jobs", json=QUICK)
    assert refused.status_code == 429 and refused.headers["retry-after"] == "2"
    assert refused.json() == limit_problem(
        "queued_jobs",
        "RENDER_KEY_MAX_QUEUED_JOBS",
        "the key 'queuer' has 1 jobs queued; its queued_jobs limit is 1",
    )
    assert clients["other"].post("/v1/jobs", json=QUICK).status_code == 202  # others unaffected
    assert queuer.post(f"/v1/jobs/{second.json()['id']}/cancel").json()["status"] == "cancelled"
    third = queuer.post("/v1/jobs", json=QUICK)
    assert third.status_code == 202
    assert queuer.post(f"/v1/jobs/{slow['id']}/cancel").status_code == 200
    assert wait_job(queuer, third.json()["id"])["status"] == "succeeded"


def test_pixels_per_window_limit(clients):
    pixeler = clients["pixeler"]
    body = {"scene": CUBE, "settings": {"width": 32, "height": 32}}  # 1024 pixels each
    assert pixeler.post("/v1/render", json=body).status_code == 200
    job = pixeler.post("/v1/jobs", json=body)
    assert job.status_code == 202
    refused = pixeler.post("/v1/render", json=body)
    assert refused.status_code == 429
    assert refused.json() == limit_problem(
        "pixels_per_hour",
        "RENDER_KEY_PIXELS_PER_HOUR",
        "the key 'pixeler' asked for 2048 pixels in the last 3 s; 1024 more would pass its"
        " pixels_per_hour limit of 2048",
    )
    retry = int(refused.headers["retry-after"])
    assert 1 <= retry <= 3  # when the first render leaves the 3 s window
    assert pixeler.post("/v1/jobs", json=body).status_code == 429  # jobs count too
    small = {"scene": CUBE, "settings": {"width": 8, "height": 8}}
    assert clients["other"].post("/v1/render", json=small).status_code == 200
    time.sleep(retry + 0.05)
    assert pixeler.post("/v1/render", json=body).status_code == 200
    wait_job(pixeler, job.json()["id"])


def test_a_batch_counts_every_frames_pixels(clients):
    """A batch asks for width × height of each frame at once: three 32² frames (3072 pixels)
    pass the 2048 window, two (2048) fill it."""
    pixeler = clients["pixeler"]
    time.sleep(3.1)  # the window of the test before is empty again
    frames = {"width": 32, "height": 32, "outputs": ["color.png"]}
    three = {"scene": CUBE, "settings": {**frames, "turntable": {"frames": 3}}}
    refused = pixeler.post("/v1/jobs", json=three)
    assert refused.status_code == 429
    assert refused.json() == limit_problem(
        "pixels_per_hour",
        "RENDER_KEY_PIXELS_PER_HOUR",
        "the key 'pixeler' asked for 0 pixels in the last 3 s; 3072 more would pass its"
        " pixels_per_hour limit of 2048",
    )
    two = {"scene": CUBE, "settings": {**frames, "frames": [{}, {"width": 32}]}}
    job = pixeler.post("/v1/jobs", json=two)
    assert job.status_code == 202
    small = {"scene": CUBE, "settings": {"width": 1, "height": 1}}
    assert pixeler.post("/v1/render", json=small).status_code == 429  # the window is full
    assert wait_job(pixeler, job.json()["id"])["status"] == "succeeded"


def test_a_compare_keeps_within_the_keys_running_and_pixel_limits(clients):
    """A key allowed one render at a time still gets its sheet (the variants take turns);
    a sheet over the key's pixel allowance is refused whole, before any render."""
    body = {"scene": CUBE, "settings": {"width": 16, "height": 16}, "preset": "shading"}
    sheet = clients["sheeter"].post("/v1/compare", json=body)
    count = len(SHADINGS)
    assert sheet.status_code == 200 and sheet.headers["x-variants"] == str(count), sheet.text
    refused = clients["sheetpix"].post("/v1/compare", json=body)  # count × 256 > 1000
    assert refused.status_code == 429 and refused.json()["limit"] == "pixels_per_hour"
    small = {**body, "preset": "interpolation"}  # 2 × 256: nothing was charged before
    assert clients["sheetpix"].post("/v1/compare", json=small).status_code == 200


def test_requests_per_minute_token_bucket(clients):
    chatty = clients["chatty"]
    time.sleep(0.1)
    for _ in range(3):  # the bucket holds 3 (request_burst)
        assert chatty.get("/v1/jobs").status_code == 200
    refused = chatty.get("/v1/jobs")
    assert refused.status_code == 429
    assert refused.headers["retry-after"] == "1"  # 60 a minute: one token a second
    assert refused.json() == limit_problem(
        "requests_per_minute",
        "RENDER_KEY_REQUESTS_PER_MINUTE",
        "the key 'chatty' sent more than 60 requests a minute (bursts of 3)",
    )
    assert clients["other"].get("/v1/jobs").status_code == 200
    time.sleep(1.05)
    assert chatty.get("/v1/jobs").status_code == 200
    assert chatty.get("/v1/jobs").status_code == 429


def test_key_file_rotated_under_sighup_keeps_in_flight_requests(limited):
    body = json.dumps({"scene": CUBE, "settings": {"width": 16, "height": 16}}).encode()
    result: dict = {}

    def chunks():
        yield body[:20]
        time.sleep(1.5)  # the key is rotated while this request is still uploading
        yield body[20:]

    def upload() -> None:
        result["response"] = httpx.post(
            limited.url + "/v1/render",
            content=chunks(),
            headers={**auth("first-file-key"), "content-type": "application/json"},
            timeout=30,
        )

    def authenticated(c) -> float:
        """Requests the service has authenticated for the key named "rotating"."""
        text = c.get("/metrics", headers=auth(METRICS_KEY)).text
        for line in text.splitlines():
            if line.startswith('render_key_requests_total{key="rotating"}'):
                return float(line.rsplit(" ", 1)[1])
        return 0.0

    with limited.client() as c:
        assert c.get("/v1/jobs", headers=auth("first-file-key")).status_code == 200
        assert c.get("/v1/jobs", headers=auth("second-file-key")).status_code == 401
        before = authenticated(c)
        in_flight = threading.Thread(target=upload)
        in_flight.start()
        deadline = time.monotonic() + 5
        while authenticated(c) == before:  # the upload got past the key check
            assert time.monotonic() < deadline and in_flight.is_alive()
            time.sleep(0.02)
        limited.keys_file.write_text("rotating:second-file-key\n")
        os.kill(limited.proc.pid, signal.SIGHUP)
        deadline = time.monotonic() + 5
        while c.get("/v1/jobs", headers=auth("second-file-key")).status_code != 200:
            assert time.monotonic() < deadline, "the new key never worked"
            time.sleep(0.05)
        assert in_flight.is_alive()  # still uploading when the keys changed
        old = c.get("/v1/jobs", headers=auth("first-file-key"))
        assert old.status_code == 401 and old.json()["title"] == "Unauthorized"
        assert c.get("/v1/jobs", headers=auth(KEYS["other"])).status_code == 200  # env keys stay
        in_flight.join()
        done = result["response"]
        assert done.status_code == 200 and done.content.startswith(b"\x89PNG")
        # an unusable file keeps the keys in force
        limited.keys_file.write_text("not a name:key\n")
        os.kill(limited.proc.pid, signal.SIGHUP)
        time.sleep(0.5)
        assert c.get("/v1/jobs", headers=auth("second-file-key")).status_code == 200
        assert limited.proc.poll() is None
    messages = [r["msg"] for r in limited.log_records()]
    assert "keys reloaded" in messages
    assert "key file not reloaded; the previous keys stay" in messages


def test_metrics_need_the_metrics_key_and_show_limits_per_key_name(limited):
    with limited.client() as c:
        for headers in ({}, auth("wrong"), auth(KEYS["other"])):
            r = c.get("/metrics", headers=headers)
            assert r.status_code == 401 and r.headers["www-authenticate"].startswith("Bearer")
            assert r.json()["title"] == "Unauthorized"
        r = c.get("/metrics", headers=auth(METRICS_KEY))
        assert r.status_code == 200
    lines = {
        line.rsplit(" ", 1)[0]: float(line.rsplit(" ", 1)[1])
        for line in r.text.splitlines()
        if line and not line.startswith("#")
    }
    for name, limit in [
        ("runner", "running_jobs"),
        ("queuer", "queued_jobs"),
        ("pixeler", "pixels_per_hour"),
        ("chatty", "requests_per_minute"),
    ]:
        assert lines[f'render_key_rejected_total{{key="{name}",limit="{limit}"}}'] >= 1
        assert lines[f'render_key_limit{{key="{name}",limit="{limit}"}}'] == LIMITS[name][limit]
    assert lines['render_key_limit{key="other",limit="queued_jobs"}'] == 0
    assert lines['render_key_usage{key="runner",limit="running_jobs"}'] == 0
    # chatty: 3 served, 1 refused, 1 served, 1 refused: every authenticated request counted
    assert lines['render_key_requests_total{key="chatty"}'] == 6
    assert lines['render_key_limit{key="rotating",limit="running_jobs"}'] == 0
    for key in [*KEYS.values(), "second-file-key", METRICS_KEY]:
        assert key not in r.text

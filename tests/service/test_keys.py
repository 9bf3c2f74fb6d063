"""Jobs belong to the key that made them, over HTTP against the real service: two keys and an
admin key on every job endpoint and every request form, idempotency keys per API key, the
listing's pages under concurrent inserts, names (never keys) in logs."""

from __future__ import annotations

import json
import re
import threading
import time

import pytest

from tests.service.conftest import ServiceProcess, wait_job
from tests.service.scenes import glb_bytes
from tests.service.test_render import CUBE, _gltf

KEYS = {
    "alice": "alice-key-0f3a9c",
    "bob": "bob-key-77d1e2",
    "carol": "carol-key-5b6c70",
}
PLAIN = "a-plain-key-without-a-name"
ADMIN = "ops-admin-key-c0ffee"
SMALL = {"width": 16, "height": 16, "outputs": ["color.png"]}


def auth(key: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {key}"}


@pytest.fixture(scope="module")
def keyed(tmp_path_factory):
    svc = ServiceProcess(
        tmp_path_factory.mktemp("keys") / "data",
        env={
            "RENDER_API_KEYS": ",".join(f"{n}:{k}" for n, k in KEYS.items()) + f",{PLAIN}",
            "RENDER_ADMIN_KEYS": f"ops:{ADMIN}",
            "RENDER_QUEUE_LENGTH": "64",
            "RENDER_LOG_LEVEL": "INFO",
        },
    ).start()
    yield svc
    svc.stop()


@pytest.fixture(scope="module")
def clients(keyed):
    made = {name: keyed.client(headers=auth(key)) for name, key in KEYS.items()}
    made["admin"] = keyed.client(headers=auth(ADMIN))
    made["plain"] = keyed.client(headers=auth(PLAIN))
    yield made
    for c in made.values():
        c.close()


def request_forms() -> dict[str, dict]:
    """The three forms of POST /v1/jobs: JSON, multipart, raw model/gltf-binary."""
    doc, blob = _gltf("glb")
    return {
        "json": {"json": {"scene": CUBE, "settings": SMALL}},
        "multipart": {
            "files": {"scene": ("cube.json", json.dumps(CUBE).encode(), "application/json")},
            "data": {"settings": json.dumps(SMALL)},
        },
        "raw": {
            "content": glb_bytes(doc, blob),
            "headers": {"content-type": "model/gltf-binary"},
            "params": {"width": 16, "height": 16, "outputs": "color.png"},
        },
    }


def not_found(job_id: str) -> dict:
    return {
        "type": "urn:render-service:problem:not-found",
        "title": "Not found",
        "status": 404,
        "detail": f"no job {job_id!r}",
        "errors": [{"loc": ["path", "job_id"], "msg": "unknown job"}],
    }


def test_every_job_endpoint_and_form_answers_only_its_owner_and_the_admin(clients):
    alice, bob, admin = clients["alice"], clients["bob"], clients["admin"]
    unknown = "f" * 32
    assert alice.get(f"/v1/jobs/{unknown}").json() == not_found(unknown)
    jobs = {}
    for form, kwargs in request_forms().items():
        r = alice.post("/v1/jobs", **kwargs)
        assert r.status_code == 202, (form, r.text)
        jobs[form] = wait_job(alice, r.json()["id"])
        assert jobs[form]["status"] == "succeeded", (form, jobs[form])
    for form, job in jobs.items():
        path = f"/v1/jobs/{job['id']}"
        mine = alice.get(path)
        assert mine.status_code == 200 and mine.json() == job
        png = alice.get(f"{path}/outputs/color.png")
        assert png.status_code == 200 and png.content.startswith(b"\x89PNG")
        # another key: exactly the answer for an id that does not exist, on every endpoint
        for method, url in [
            ("GET", path),
            ("GET", f"{path}/outputs/color.png"),
            ("POST", f"{path}/cancel"),
            ("DELETE", path),
        ]:
            r = bob.request(method, url)
            assert r.status_code == 404, (form, method, url)
            assert r.headers["content-type"] == "application/problem+json"
            assert r.json() == not_found(job["id"]), (form, method, url)
        assert alice.get(path).status_code == 200  # bob's DELETE did nothing
        # the admin key sees the job and its files
        assert admin.get(path).json() == job
        assert admin.get(f"{path}/outputs/color.png").content == png.content
        assert alice.post(f"{path}/cancel").status_code == 409  # the owner: it finished
    ids = {job["id"] for job in jobs.values()}
    assert ids <= {j["id"] for j in alice.get("/v1/jobs").json()["jobs"]}
    assert not ids & {j["id"] for j in bob.get("/v1/jobs").json()["jobs"]}
    assert ids <= {
        j["id"] for j in admin.get("/v1/jobs", params={"page_size": 1000}).json()["jobs"]
    }
    # the owner deletes one, the admin another; both are gone for everyone
    assert alice.delete(f"/v1/jobs/{jobs['json']['id']}").status_code == 204
    assert admin.delete(f"/v1/jobs/{jobs['multipart']['id']}").status_code == 204
    for form in ("json", "multipart"):
        job_id = jobs[form]["id"]
        assert alice.get(f"/v1/jobs/{job_id}").json() == not_found(job_id)
        assert admin.get(f"/v1/jobs/{job_id}").status_code == 404
    # bob's own job is his, not alice's; the admin key sees it too
    his = wait_job(bob, bob.post("/v1/jobs", json={"scene": CUBE, "settings": SMALL}).json()["id"])
    assert his["status"] == "succeeded"
    assert bob.get(f"/v1/jobs/{his['id']}").json() == his
    assert admin.get(f"/v1/jobs/{his['id']}").json() == his
    for method, url in [
        ("GET", f"/v1/jobs/{his['id']}"),
        ("GET", f"/v1/jobs/{his['id']}/outputs/color.png"),
        ("POST", f"/v1/jobs/{his['id']}/cancel"),
        ("DELETE", f"/v1/jobs/{his['id']}"),
    ]:
        assert alice.request(method, url).json() == not_found(his["id"]), (method, url)
    listed = {j["id"] for j in admin.get("/v1/jobs", params={"page_size": 1000}).json()["jobs"]}
    assert {his["id"], jobs["raw"]["id"]} <= listed  # both keys' jobs
    assert bob.delete(f"/v1/jobs/{his['id']}").status_code == 204


def test_idempotency_keys_are_scoped_per_api_key(clients):
    alice, bob = clients["alice"], clients["bob"]
    body = {"scene": CUBE, "settings": SMALL}
    same = {"Idempotency-Key": "nightly-render-1"}
    a1 = alice.post("/v1/jobs", json=body, headers=same)
    b1 = bob.post("/v1/jobs", json=body, headers=same)
    assert a1.status_code == 202 and b1.status_code == 202  # bob's key is not alice's
    assert a1.json()["id"] != b1.json()["id"]
    a2 = alice.post("/v1/jobs", json=body, headers=same)
    b2 = bob.post("/v1/jobs", json=body, headers=same)
    assert (a2.status_code, a2.json()["id"]) == (200, a1.json()["id"])
    assert (b2.status_code, b2.json()["id"]) == (200, b1.json()["id"])
    other = {"scene": CUBE, "settings": {**SMALL, "width": 8}}
    reused = bob.post("/v1/jobs", json=other, headers=same)
    assert reused.status_code == 422
    assert reused.json()["title"] == "Idempotency-Key reused"
    assert alice.post("/v1/jobs", json=body, headers=same).status_code == 200


def test_listing_pages_stay_stable_while_jobs_are_inserted(clients):
    carol, alice = clients["carol"], clients["alice"]
    body = {"scene": CUBE, "settings": {"width": 8, "height": 8, "outputs": ["color.png"]}}
    initial = [carol.post("/v1/jobs", json=body).json()["id"] for _ in range(12)]
    stop = threading.Event()
    inserted: list[str] = []

    def insert() -> None:
        while not stop.is_set():
            inserted.append(carol.post("/v1/jobs", json=body).json()["id"])
            time.sleep(0.01)

    inserter = threading.Thread(target=insert)
    inserter.start()
    seen: list[str] = []
    pages = 0
    token = ""
    try:
        while True:
            params = {"page_size": 5, **({"page_token": token} if token else {})}
            r = carol.get("/v1/jobs", params=params)
            assert r.status_code == 200, r.text
            page = r.json()
            assert len(page["jobs"]) <= 5
            seen += [j["id"] for j in page["jobs"]]
            pages += 1
            token = page["next_page_token"]
            if not token:
                break
            time.sleep(0.15)  # inserts land between pages
    finally:
        stop.set()
        inserter.join()
    assert len(inserted) >= 3, "nothing was inserted while paging"
    assert len(seen) == len(set(seen)), "a job appeared twice"
    assert [j for j in seen if j in set(initial)] == initial[::-1], "skipped or out of order"
    # only jobs created before the first page was read can be in it; none came later
    late = set(inserted) & set(seen)
    assert all(seen.index(j) < 5 for j in late)
    assert pages >= 3
    assert not set(seen) & {j["id"] for j in alice.get("/v1/jobs").json()["jobs"]}
    for job_id in initial + inserted:
        wait_job(carol, job_id)


def test_listing_filters_and_bad_tokens(clients):
    carol = clients["carol"]
    listed = carol.get("/v1/jobs", params={"page_size": 1000}).json()
    jobs = listed["jobs"]
    assert listed["next_page_token"] == "" and len(jobs) >= 12
    created = [j["created_at"] for j in jobs]
    assert created == sorted(created, reverse=True)  # newest first
    assert all(j["status"] == "succeeded" for j in jobs)
    ok = carol.get("/v1/jobs", params={"status": ["succeeded", "failed"], "page_size": 1000})
    assert [j["id"] for j in ok.json()["jobs"]] == [j["id"] for j in jobs]
    assert carol.get("/v1/jobs", params={"status": "queued"}).json() == {
        "jobs": [],
        "next_page_token": "",
    }
    middle = jobs[len(jobs) // 2]
    after = carol.get("/v1/jobs", params={"created_after": middle["created_at"], "page_size": 1000})
    before = carol.get("/v1/jobs", params={"created_before": middle["created_at"]})
    assert [j["id"] for j in after.json()["jobs"]] == [j["id"] for j in jobs[: len(jobs) // 2]]
    assert [j["id"] for j in before.json()["jobs"]] == [
        j["id"] for j in jobs[len(jobs) // 2 + 1 :]
    ][:50]
    # a token is only good with the filters it was made for
    first = carol.get("/v1/jobs", params={"page_size": 2}).json()
    assert len(first["jobs"]) == 2 and first["next_page_token"]
    second = carol.get("/v1/jobs", params={"page_size": 2, "page_token": first["next_page_token"]})
    assert [j["id"] for j in second.json()["jobs"]] == [j["id"] for j in jobs[2:4]]
    other = carol.get(
        "/v1/jobs", params={"page_token": first["next_page_token"], "status": "succeeded"}
    )
    assert other.status_code == 400
    assert other.json() == {
        "type": "urn:render-service:problem:bad-request",
        "title": "Bad request",
        "status": 400,
        "detail": "page_token belongs to a listing with other filters",
        "errors": [
            {
                "loc": ["query", "page_token"],
                "msg": "page_token belongs to a listing with other filters",
            }
        ],
    }
    junk = carol.get("/v1/jobs", params={"page_token": "not a token"})
    assert junk.status_code == 400
    assert junk.json()["detail"] == "page_token is not a token this service gave out"
    assert carol.get("/v1/jobs", params={"page_size": -1}).status_code == 422
    bad_status = carol.get("/v1/jobs", params={"status": "lost"})
    assert bad_status.status_code == 422 and bad_status.json()["errors"][0]["loc"] == [
        "query",
        "status",
        0,
    ]
    assert carol.get("/v1/jobs", params={"created_after": "yesterday"}).status_code == 422


def test_logs_and_metrics_name_keys_and_never_show_them(keyed, clients):
    plain = clients["plain"]
    r = plain.get("/v1/jobs", headers={"X-Request-ID": "plain-key-request"})
    assert r.status_code == 200
    clients["alice"].get("/v1/jobs", headers={"X-Request-ID": "alice-request"})
    time.sleep(0.3)
    text = keyed.log_path.read_text()
    metrics = clients["alice"].get("/metrics").text
    for key in [*KEYS.values(), PLAIN, ADMIN]:
        assert key not in text and key not in metrics
    records = keyed.log_records()
    by_request = {r.get("request_id"): r for r in records if r.get("msg") == "request"}
    assert by_request["alice-request"]["key"] == "alice"
    assert re.fullmatch(r"key-[0-9a-f]{8}", by_request["plain-key-request"]["key"])
    finished = [r for r in records if r.get("msg") == "job finished"]
    assert finished and {r.get("key") for r in finished} <= {"alice", "bob", "carol"}
    assert 'render_key_requests_total{key="alice"}' in metrics
    # the store holds hashes, never keys
    db = (keyed.data_dir / "jobs.sqlite3").read_bytes()
    db += (keyed.data_dir / "jobs.sqlite3-wal").read_bytes()
    assert not any(key.encode() in db for key in [*KEYS.values(), ADMIN])


def test_an_unusable_key_setting_stops_start_up_naming_the_entry_not_the_key(tmp_path):
    svc = ServiceProcess(
        tmp_path / "data",
        env={"RENDER_API_KEYS": "good:first-secret-1,bad name:second-secret-2"},
        workers=1,
    )
    with pytest.raises(RuntimeError) as failed:
        svc.start(timeout=30)
    assert "RENDER_API_KEYS entry 2: the name before ':' must be" in str(failed.value)
    assert "second-secret-2" not in svc.log_path.read_text()

"""Jobs end to end: create (202 + Location), poll, outputs, cancel, delete, idempotency,
durability across restarts, a SIGKILLed worker, cooperative cancellation, time limits and a
full queue. The slow scenes are real: a 160 000-triangle sphere at 16 samples per pixel."""

from __future__ import annotations

import json
import signal
import threading
import time
from pathlib import Path

import httpx
import numpy as np
import pytest

from tests.service.conftest import ServiceProcess, wait_job
from tests.service.images import exr, png
from tests.service.test_render import CUBE, H, W, _masks, check_color, check_depth_exr

ALL_OUTPUTS = ["color.png", "image.exr", "depth.exr", "depth.png", "label.png", "normal.exr"]


def slow_body(size: int, lights: int = 16) -> dict:
    """A real, slow render: 192 000 triangles at ``size``² × 16 samples, lit by ``lights``
    point lights (1024 and 16 lights: seconds of work for one worker even with the compiled
    kernels; the time grows with the lights)."""
    lights = [
        {
            "type": "point",
            "position": [3 * (i % 4 - 1.5), 2, 3 * (i // 4 % 4 - 1.5)],
            "intensity": 2,
        }
        for i in range(lights)
    ]
    return {
        "scene": {
            "meshes": [{"type": "sphere", "kind": "uv", "segments": 400, "rings": 240}],
            "lights": lights,
            "camera": {"eye": [0, 0, 3], "target": [0, 0, 0]},
        },
        "settings": {"width": size, "height": size, "samples": 16, "outputs": ["color.png"]},
    }


def wait_status(client, job_id: str, status: str, timeout: float = 30.0) -> dict:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        job = client.get(f"/v1/jobs/{job_id}").json()
        if job["status"] == status:
            return job
        time.sleep(0.05)
    raise AssertionError(f"job never {status}: {job}")


def worker_pids(service_pid: int) -> list[int]:
    """The service's pool processes: the children of its fork server (multiprocessing's
    forkserver, the service's child; the workers run its command line too)."""
    parents: dict[int, int] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
            cmdline = (stat.parent / "cmdline").read_bytes()
        except OSError:
            continue
        if b"multiprocessing.forkserver" in cmdline:
            parents[int(stat.parent.name)] = int(fields[1])
    servers = {pid for pid, parent in parents.items() if parent == service_pid}
    return [pid for pid, parent in parents.items() if parent in servers]


def test_job_lifecycle_all_outputs(client):
    body = {"scene": CUBE, "settings": {"width": W, "height": H, "outputs": ALL_OUTPUTS}}
    r = client.post("/v1/jobs", json=body)
    assert r.status_code == 202, r.text
    job = r.json()
    assert r.headers["location"] == f"/v1/jobs/{job['id']}"
    assert job["status"] in ("queued", "running") and job["outputs"] == {}
    job = wait_job(client, job["id"])
    assert job["status"] == "succeeded", job
    assert job["progress"] == 1.0 and job["error"] is None
    assert job["created_at"] <= job["started_at"] <= job["finished_at"]
    assert set(job["outputs"]) == set(ALL_OUTPUTS)
    assert job["stats"]["triangles"] == 12
    files = {}
    for name, url in job["outputs"].items():
        r = client.get(url)
        assert r.status_code == 200
        assert r.headers["content-type"] == ("image/png" if name.endswith("png") else "image/x-exr")
        files[name] = r.content
    inside, outside = _masks()
    check_color(files["color.png"])
    check_depth_exr(exr(files["depth.exr"]))
    check_depth_exr(exr(files["image.exr"]))
    mm = png(files["depth.png"])
    assert (mm[inside] == 2500).all() and (mm[outside] == 0).all()
    labels = png(files["label.png"])
    assert labels.dtype == np.uint16
    assert (labels[inside] == 1).all() and (labels[outside] == 0).all()
    normals = exr(files["normal.exr"])
    assert set(normals) == {"N.X", "N.Y", "N.Z"}
    np.testing.assert_allclose(normals["N.Z"][inside], 1.0, atol=1e-5)
    np.testing.assert_allclose(normals["N.X"][inside], 0.0, atol=1e-5)
    assert (normals["N.Z"][outside] == 0).all()
    # an output that was not requested, then delete
    assert client.get(f"/v1/jobs/{job['id']}/outputs/nope.png").status_code == 404
    assert client.post(f"/v1/jobs/{job['id']}/cancel").status_code == 409
    assert client.delete(f"/v1/jobs/{job['id']}").status_code == 204
    assert client.get(f"/v1/jobs/{job['id']}").status_code == 404
    assert client.get(job["outputs"]["color.png"]).status_code == 404


def test_job_multipart_form(client):
    files = {"scene": ("cube.json", json.dumps(CUBE).encode(), "application/json")}
    settings = {"width": W, "height": H, "outputs": ["depth.exr"]}
    r = client.post("/v1/jobs", files=files, data={"settings": json.dumps(settings)})
    assert r.status_code == 202, r.text
    job = wait_job(client, r.json()["id"])
    assert job["status"] == "succeeded", job
    check_depth_exr(exr(client.get(job["outputs"]["depth.exr"]).content))


def test_job_with_a_bad_scene_fails_with_a_problem(client):
    scene = {"meshes": [{"type": "cube", "material": 7}]}
    job = client.post("/v1/jobs", json={"scene": scene}).json()
    job = wait_job(client, job["id"])
    assert job["status"] == "failed"
    assert job["error"]["status"] == 422
    assert job["error"]["errors"][0]["loc"][:3] == ["scene", "meshes", 0]


def test_idempotency_key_returns_the_same_job(client):
    body = {"scene": CUBE, "settings": {"width": 16, "height": 16}}
    headers = {"Idempotency-Key": "same-request-42"}
    first = client.post("/v1/jobs", json=body, headers=headers)
    second = client.post("/v1/jobs", json=body, headers=headers)
    assert first.status_code == 202 and second.status_code == 200
    assert first.json()["id"] == second.json()["id"]


@pytest.fixture(scope="module")
def single(tmp_path_factory):
    """One worker, no waiting line: cancellation, a killed worker, a full queue."""
    svc = ServiceProcess(
        tmp_path_factory.mktemp("single") / "data", workers=1, env={"RENDER_QUEUE_LENGTH": "0"}
    ).start()
    yield svc
    svc.stop()


def test_cancel_running_job_frees_the_worker(single):
    with single.client() as c:
        slow = c.post("/v1/jobs", json=slow_body(1024)).json()  # about 6 s of rendering
        running = wait_status(c, slow["id"], "running")
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:  # progress moves while it renders
            live = c.get(f"/v1/jobs/{slow['id']}").json()
            if live["progress"] > 0:
                break
            time.sleep(0.1)
        assert 0.0 < live["progress"] < 1.0, live
        assert running["started_at"] is not None
        cancelled = c.post(f"/v1/jobs/{slow['id']}/cancel")
        assert cancelled.status_code == 200 and cancelled.json()["status"] == "cancelled"
        t0 = time.monotonic()
        quick = c.post("/v1/jobs", json={"scene": CUBE, "settings": {"width": 16, "height": 16}})
        quick = wait_job(c, quick.json()["id"], timeout=30)
        assert quick["status"] == "succeeded"
        # the worker stopped at a band boundary instead of finishing its ~6 s render
        assert time.monotonic() - t0 < 4.0
        assert c.get(f"/v1/jobs/{slow['id']}").json()["status"] == "cancelled"


def test_cancel_queued_job(single):
    with single.client() as c:
        slow = c.post("/v1/jobs", json=slow_body(1024)).json()
        wait_status(c, slow["id"], "running")
        queued = c.post("/v1/jobs", json={"scene": CUBE}).json()
        assert c.get(f"/v1/jobs/{queued['id']}").json()["status"] == "queued"
        # the waiting line (1 job when RENDER_QUEUE_LENGTH is 0) is full: 429 with Retry-After
        full = c.post("/v1/jobs", json={"scene": CUBE})
        assert full.status_code == 429 and int(full.headers["retry-after"]) >= 1
        assert full.headers["content-type"].startswith("application/problem+json")
        # the worker is busy and nothing may wait: a synchronous render is refused too
        busy = c.post("/v1/render", json={"scene": CUBE})
        assert busy.status_code == 429 and "retry-after" in busy.headers
        assert c.post(f"/v1/jobs/{queued['id']}/cancel").json()["status"] == "cancelled"
        assert c.delete(f"/v1/jobs/{slow['id']}").status_code == 204
        assert c.get(f"/v1/jobs/{queued['id']}").json()["status"] == "cancelled"


def test_sigkilled_worker_is_replaced_and_the_job_retried(single):
    with single.client() as c:
        # 768²: seconds of rendering (killed after 0.5 s), then the whole rerun to wait for
        job = c.post("/v1/jobs", json=slow_body(768)).json()
        wait_status(c, job["id"], "running")
        time.sleep(0.5)
        pids = worker_pids(single.proc.pid)
        assert len(pids) == 1
        import os

        os.kill(pids[0], signal.SIGKILL)
        assert c.get("/healthz").status_code == 200  # the service itself is unharmed
        job = wait_job(c, job["id"], timeout=120)
        assert job["status"] == "succeeded", job  # re-run once on the new worker
        new_pids = worker_pids(single.proc.pid)
        assert new_pids and pids[0] not in new_pids
        metrics = c.get("/metrics").text
        restarts = [
            line for line in metrics.splitlines() if line.startswith("render_worker_restarts_total")
        ]
        assert float(restarts[0].split()[-1]) >= 1
        r = c.post("/v1/render", json={"scene": CUBE, "settings": {"width": W, "height": H}})
        assert r.status_code == 200
        check_color(r.content)


def test_killed_worker_twice_fails_the_job_with_a_reason(single):
    with single.client() as c:
        job = c.post("/v1/jobs", json=slow_body(1024)).json()  # seconds: killed mid-render
        import os

        wait_status(c, job["id"], "running")
        killed: set[int] = set()
        for _ in range(2):
            deadline = time.monotonic() + 30
            while time.monotonic() < deadline:  # the (replacement) worker
                now = set(worker_pids(single.proc.pid)) - killed
                if now:
                    break
                time.sleep(0.05)
            time.sleep(1.5)  # it has started (or is starting) the render
            for pid in now:
                os.kill(pid, signal.SIGKILL)
            killed |= now
        job = wait_job(c, job["id"], timeout=60)
        assert job["status"] == "failed"
        assert job["error"]["status"] == 500 and "died" in job["error"]["detail"]


@pytest.fixture(scope="module")
def limited(tmp_path_factory):
    """A 0.3 s render time limit (the slow scene takes seconds); jobs kept for two seconds."""
    svc = ServiceProcess(
        tmp_path_factory.mktemp("limited") / "data",
        workers=1,
        env={"RENDER_RENDER_SECONDS": "0.3", "RENDER_JOB_RETENTION_SECONDS": "2"},
    ).start()
    yield svc
    svc.stop()


def test_time_limit_is_504(limited):
    with limited.client() as c:
        t0 = time.monotonic()
        r = c.post("/v1/render", json=slow_body(1024))
        assert r.status_code == 504, r.text
        assert r.headers["content-type"].startswith("application/problem+json")
        assert time.monotonic() - t0 < 10
        job = c.post("/v1/jobs", json=slow_body(1024)).json()
        job = wait_job(c, job["id"])
        assert job["status"] == "failed" and job["error"]["status"] == 504


def test_finished_jobs_expire(limited):
    with limited.client() as c:
        job = c.post("/v1/jobs", json={"scene": CUBE, "settings": {"width": 8, "height": 8}})
        job = wait_job(c, job.json()["id"])
        assert job["status"] == "succeeded"
        folder = limited.data_dir / "jobs" / job["id"]
        assert (folder / "outputs" / "color.png").exists()
        deadline = time.monotonic() + 15
        while time.monotonic() < deadline and c.get(f"/v1/jobs/{job['id']}").status_code == 200:
            time.sleep(0.2)
        assert c.get(f"/v1/jobs/{job['id']}").status_code == 404
        # the store deletes the row, then the folder: a poll can land between the two
        while time.monotonic() < deadline and folder.exists():
            time.sleep(0.05)
        assert not folder.exists()


def test_jobs_survive_restarts(tmp_path):
    svc = ServiceProcess(tmp_path / "data", workers=1).start()
    try:
        with svc.client() as c:
            body = {"scene": CUBE, "settings": {"width": W, "height": H}}
            done = wait_job(c, c.post("/v1/jobs", json=body).json()["id"])
            color = c.get(done["outputs"]["color.png"]).content
            slow = c.post("/v1/jobs", json=slow_body(384)).json()
            wait_status(c, slow["id"], "running")
        workers = worker_pids(svc.proc.pid)
        assert workers
        svc.stop(signal.SIGKILL)  # the process dies with a job running
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and any(Path(f"/proc/{p}").exists() for p in workers):
            time.sleep(0.05)
        assert not any(Path(f"/proc/{p}").exists() for p in workers)  # no orphaned workers
        svc.start()
        with svc.client() as c:
            again = c.get(f"/v1/jobs/{done['id']}").json()
            assert again["status"] == "succeeded" and again["outputs"] == done["outputs"]
            assert c.get(done["outputs"]["color.png"]).content == color
            interrupted = c.get(f"/v1/jobs/{slow['id']}").json()
            assert interrupted["status"] in ("queued", "running")  # re-queued, not left over
            finished = wait_job(c, slow["id"], timeout=120)
            assert finished["status"] == "succeeded"
            queued = c.post("/v1/jobs", json=slow_body(384)).json()
            after = c.post("/v1/jobs", json=body).json()
        svc.stop()  # a clean stop with a job running and one queued
        svc.start()
        with svc.client() as c:
            for job_id in (queued["id"], after["id"]):
                assert wait_job(c, job_id, timeout=120)["status"] == "succeeded"
    finally:
        svc.stop()


def test_sync_renders_while_jobs_queue(client):
    """Jobs and synchronous renders share the pool without starving each other."""
    results = []

    def sync_render():
        r = client.post("/v1/render", json={"scene": CUBE, "settings": {"width": W, "height": H}})
        results.append(r.status_code)

    jobs = [
        client.post("/v1/jobs", json={"scene": CUBE, "settings": {"width": 32}}).json()
        for _ in range(3)
    ]
    threads = [threading.Thread(target=sync_render) for _ in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert results == [200, 200, 200]
    for job in jobs:
        assert wait_job(client, job["id"])["status"] == "succeeded"


def test_client_hanging_up_cancels_its_synchronous_render(single):
    with single.client() as c:
        t0 = time.monotonic()
        with pytest.raises(httpx.ReadTimeout):  # a ~6 s render; the client leaves after 1 s
            c.post("/v1/render", json=slow_body(1024), timeout=1.0)
        body = {"scene": CUBE, "settings": {"width": W, "height": H}}
        while (r := c.post("/v1/render", json=body)).status_code == 429:
            time.sleep(0.1)  # the worker is finishing its current band
        assert r.status_code == 200
        check_color(r.content)
        # the one worker was freed within a band of the hang-up, not after the whole render
        assert time.monotonic() - t0 < 4.0


def test_progress_moves_through_rendering_and_encoding(client):
    """Polled over HTTP, a job's progress rises while it renders (0 to 0.9) and keeps rising
    while its outputs are encoded (0.9 to 1, one step per output), never backwards."""
    body = slow_body(1024)
    body["settings"].update(samples=4, outputs=ALL_OUTPUTS)
    job = client.post("/v1/jobs", json=body).json()
    seen: list[float] = []
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        live = client.get(f"/v1/jobs/{job['id']}").json()
        if live["status"] in ("succeeded", "failed", "cancelled"):
            break
        if live["status"] == "running":
            seen.append(live["progress"])
        time.sleep(0.02)
    assert live["status"] == "succeeded" and live["progress"] == 1.0, live
    assert seen == sorted(seen), seen
    assert any(0.0 < p < 0.9 for p in seen), seen  # rendering
    assert any(0.9 <= p < 1.0 for p in seen), seen  # encoding, before the job is done

"""Two API replicas (real ``python -m service`` processes) on one PostgreSQL database and one
shared data dir: a job made on one is readable, downloadable, cancellable and deletable through
the other; every queued job runs on exactly one replica; a dead replica's running job is taken
over once its lease lapses, a live replica's never; jobs survive a restart of every replica."""

from __future__ import annotations

import signal
import time

import pytest

from tests.service.conftest import ServiceProcess, wait_job
from tests.service.test_jobs import slow_body, wait_status
from tests.service.test_render import CUBE

ALICE, BOB = "alice-shared-key", "bob-shared-key"
LEASE = 2


@pytest.fixture(scope="module")
def replicas(tmp_path_factory, postgres_url):
    from tests.service.postgres import new_database

    url = new_database(postgres_url)
    data = tmp_path_factory.mktemp("shared") / "data"
    env = {
        "RENDER_DATABASE_URL": url,
        "RENDER_JOB_LEASE_SECONDS": str(LEASE),
        "RENDER_API_KEYS": f"alice:{ALICE},bob:{BOB}",
        "RENDER_QUEUE_LENGTH": "32",
        "RENDER_LOG_LEVEL": "INFO",
    }
    a = ServiceProcess(data, env=env, workers=1, name="replica-a")
    b = ServiceProcess(data, env=env, workers=1, name="replica-b")
    a.spawn(), b.spawn()
    a.wait_ready(), b.wait_ready()
    yield a, b
    a.stop()
    b.stop()


def auth(key: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {key}"}


def running_on(replicas, deadline_s: float = 10.0) -> ServiceProcess:
    """The replica whose worker is busy (one job running on exactly one of them)."""
    deadline = time.monotonic() + deadline_s
    while time.monotonic() < deadline:
        busy = []
        for svc in replicas:
            with svc.client() as c:
                if c.get("/readyz").json()["in_flight"] > 0:
                    busy.append(svc)
        if len(busy) == 1:
            return busy[0]
        time.sleep(0.05)
    raise AssertionError("no single replica runs the job")


def started(replicas, job_id: str) -> int:
    """How many times any replica logged starting the job."""
    return sum(
        1
        for svc in replicas
        for r in svc.log_records()
        if r.get("msg") == "job started" and r.get("job_id") == job_id
    )


def test_no_sqlite_file_is_made_with_postgresql(replicas):
    assert not (replicas[0].data_dir / "jobs.sqlite3").exists()


def test_a_job_made_on_one_replica_is_served_by_the_other(replicas):
    a, b = replicas
    with a.client(headers=auth(ALICE)) as on_a, b.client(headers=auth(ALICE)) as on_b:
        body = {"scene": CUBE, "settings": {"width": 32, "outputs": ["color.png", "depth.exr"]}}
        made = on_a.post("/v1/jobs", json=body)
        assert made.status_code == 202
        job = wait_job(on_b, made.json()["id"])
        assert job["status"] == "succeeded" and set(job["outputs"]) == {"color.png", "depth.exr"}
        assert on_a.get(f"/v1/jobs/{job['id']}").json() == job
        for url in job["outputs"].values():
            from_b = on_b.get(url)
            assert from_b.status_code == 200 and from_b.content == on_a.get(url).content
        assert job["id"] in [j["id"] for j in on_b.get("/v1/jobs").json()["jobs"]]
        # both replicas hash keys with the one secret kept in the database
        with b.client(headers=auth(BOB)) as bob_b:
            assert bob_b.get(f"/v1/jobs/{job['id']}").status_code == 404
        assert on_b.delete(f"/v1/jobs/{job['id']}").status_code == 204
        assert on_a.get(f"/v1/jobs/{job['id']}").status_code == 404
        assert not (a.data_dir / "jobs" / job["id"]).exists()


def test_cancel_through_the_other_replica_stops_the_render(replicas):
    with replicas[0].client(headers=auth(ALICE)) as c:
        job = c.post("/v1/jobs", json=slow_body(1024)).json()
        wait_status(c, job["id"], "running")
    runner = running_on(replicas)
    other = replicas[1] if runner is replicas[0] else replicas[0]
    with other.client(headers=auth(ALICE)) as c:
        cancelled = c.post(f"/v1/jobs/{job['id']}/cancel")
        assert cancelled.status_code == 200 and cancelled.json()["status"] == "cancelled"
    t0 = time.monotonic()
    with runner.client() as c:
        while c.get("/readyz").json()["in_flight"]:
            assert time.monotonic() - t0 < 4, "the render went on after a cancel elsewhere"
            time.sleep(0.05)
        assert c.get(f"/v1/jobs/{job['id']}", headers=auth(ALICE)).json()["status"] == "cancelled"


def test_each_queued_job_runs_on_exactly_one_replica(replicas):
    ids = []
    body = {"scene": CUBE, "settings": {"width": 16, "height": 16, "outputs": ["color.png"]}}
    for i in range(8):
        with replicas[i % 2].client(headers=auth(ALICE)) as c:
            ids.append(c.post("/v1/jobs", json=body).json()["id"])
    with replicas[0].client(headers=auth(ALICE)) as c:
        for job_id in ids:
            assert wait_job(c, job_id)["status"] == "succeeded"
    time.sleep(0.2)
    assert [started(replicas, job_id) for job_id in ids] == [1] * len(ids)


def test_a_dead_replicas_job_is_taken_over_and_a_live_ones_is_not(replicas):
    with replicas[0].client(headers=auth(ALICE)) as c:
        job = c.post("/v1/jobs", json=slow_body(384)).json()
        wait_status(c, job["id"], "running")
    dead = running_on(replicas)
    alive = replicas[1] if dead is replicas[0] else replicas[0]
    dead.stop(signal.SIGKILL)  # its job stays "running" with a lease nobody renews
    t0 = time.monotonic()
    with alive.client(headers=auth(ALICE)) as c:
        done = wait_job(c, job["id"], timeout=60)
        assert done["status"] == "succeeded", done
        assert time.monotonic() - t0 >= LEASE - 1  # not before the lease lapsed
        messages = [r["msg"] for r in alive.log_records()]
        assert "recovered jobs whose replica stopped renewing their lease" in messages
        # the survivor runs a long job; the dead replica comes back and must leave it alone
        long = c.post("/v1/jobs", json=slow_body(1024, lights=64)).json()  # outlasts a restart
        before = wait_status(c, long["id"], "running")
        dead.start()
        deadline = time.monotonic() + 1.5  # its start-up recovery, then a periodic one
        while time.monotonic() < deadline:
            now = c.get(f"/v1/jobs/{long['id']}").json()
            assert now["status"] == "running" and now["started_at"] == before["started_at"]
            time.sleep(0.2)
        assert c.post(f"/v1/jobs/{long['id']}/cancel").status_code == 200
    assert started(replicas, long["id"]) == 1
    assert started(replicas, job["id"]) == 2  # once on the dead replica, once on the survivor
    # the restarted replica serves what was done while it was away
    with dead.client(headers=auth(ALICE)) as c:
        again = c.get(f"/v1/jobs/{job['id']}").json()
        assert again["status"] == "succeeded"
        assert c.get(again["outputs"]["color.png"]).content.startswith(b"\x89PNG")


def test_jobs_survive_a_clean_restart_of_every_replica(replicas):
    a, b = replicas
    with a.client(headers=auth(ALICE)) as c:
        done = c.post("/v1/jobs", json={"scene": CUBE, "settings": {"width": 16}}).json()
        done = wait_job(c, done["id"])
        running = c.post("/v1/jobs", json=slow_body(384)).json()
        wait_status(c, running["id"], "running")
    a.stop(), b.stop()  # SIGTERM: each re-queues the job it runs, costing no attempt
    a.start()
    with a.client(headers=auth(ALICE)) as c:
        again = c.get(f"/v1/jobs/{done['id']}").json()
        assert again["status"] == "succeeded" and again["outputs"] == done["outputs"]
        assert c.get(again["outputs"]["color.png"]).content.startswith(b"\x89PNG")
        assert wait_job(c, running["id"], timeout=60)["status"] == "succeeded"
    # (b stays stopped: this is the module's last test)

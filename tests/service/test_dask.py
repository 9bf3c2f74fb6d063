"""The Dask backend for real: a ``dask scheduler`` and two ``dask worker --nthreads 1``
processes on 127.0.0.1, the service with ``RENDER_EXECUTOR=dask`` in front; every request form,
jobs and Drake's endpoint render through the cluster; a worker SIGKILLed mid-render has its
task rerun on the other; a scheduler restart loses no accepted job."""

from __future__ import annotations

import time

import pytest

pytest.importorskip("distributed")

from tests.service import test_batch, test_drake, test_jobs, test_render  # noqa: E402
from tests.service.conftest import ServiceProcess, wait_job  # noqa: E402
from tests.service.dask_cluster import DaskCluster, tasks_done, worker_pid  # noqa: E402
from tests.service.test_jobs import slow_body, wait_status  # noqa: E402


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    cluster = DaskCluster(tmp_path_factory.mktemp("dask")).start()
    yield cluster
    cluster.stop()


@pytest.fixture(scope="module")
def dask_service(cluster, tmp_path_factory):
    svc = ServiceProcess(
        tmp_path_factory.mktemp("dask-svc") / "data",
        workers=2,
        env={"RENDER_EXECUTOR": "dask", "RENDER_DASK_SCHEDULER": cluster.address},
    ).start()
    yield svc
    svc.stop()


@pytest.fixture(scope="module")
def dask_client(dask_service):
    with dask_service.client() as c:
        yield c


FORMS = [
    test_render.test_json_native_png,
    test_render.test_json_native_formats,
    test_render.test_multipart_native_file,
    test_render.test_json_gltf,
    test_render.test_json_glb_base64,
    test_render.test_multipart_gltf_with_assets,
    test_render.test_raw_glb_with_query_settings,
    test_render.test_raw_gltf_json_body_with_query_settings,
    test_jobs.test_job_lifecycle_all_outputs,
    test_jobs.test_job_multipart_form,
    test_jobs.test_job_with_a_bad_scene_fails_with_a_problem,
    test_batch.test_turntable_frames_see_the_faces_one_by_one,
    test_batch.test_frames_list_and_the_zip_of_every_output,
    test_drake.test_depth_is_float32_tiff_metres_with_sentinels,
    test_drake.test_label_is_exact_colours_on_white,
    test_drake.test_color_is_rgba_png,
]


@pytest.mark.parametrize("check", FORMS, ids=[f.__name__ for f in FORMS])
def test_every_request_form_renders_on_the_cluster(dask_client, check):
    """The same assertions as against the local pool, through the Dask workers."""
    import inspect

    args = [dask_client] + [None] * (len(inspect.signature(check).parameters) - 1)
    check(*args)


def test_the_renders_ran_on_the_dask_workers(cluster, dask_client):
    with cluster.client() as c:
        before = sum(c.run(tasks_done).values())
    r = dask_client.post("/v1/render", json={"scene": test_render.CUBE})
    assert r.status_code == 200
    with cluster.client() as c:
        assert sum(c.run(tasks_done).values()) > before


def test_a_split_frame_renders_across_the_dask_workers(cluster, client, tmp_path):
    """A service on the same cluster splitting frames over 1000 pixels into 2 tiles: each tile
    is a task of its own on the workers, and every output's bytes are the one-task render's
    (the local pool's, unsplit)."""
    from tests.service.test_tile_split import VARIANTS, outputs_of

    svc = ServiceProcess(
        tmp_path / "data",
        workers=2,
        env={
            "RENDER_EXECUTOR": "dask",
            "RENDER_DASK_SCHEDULER": cluster.address,
            "RENDER_TILE_SPLIT_PIXELS": "1000",
        },
    ).start()
    try:
        with svc.client() as c:
            for variant in ("textured", "supersampled", "wireframe"):
                settings = {"width": 64, "height": 50, **VARIANTS[variant]}
                with cluster.client() as dc:
                    before = sum(dc.run(tasks_done).values())
                split, tiles = outputs_of(c, settings)
                with cluster.client() as dc:
                    assert sum(dc.run(tasks_done).values()) >= before + 4  # one task a tile
                whole, _ = outputs_of(client, settings)
                assert tiles == "4"  # RENDER_TILES unset: 2 per worker
                assert split == whole, variant
    finally:
        svc.stop()


def test_a_batch_spreads_its_frames_over_the_dask_workers(cluster, dask_client):
    """Each frame is a task: a 4-frame batch keeps both workers busy (two frames at once)."""
    with cluster.client() as c:
        before = c.run(tasks_done)
    body = test_batch.slow_turntable(4)
    job = wait_job(dask_client, dask_client.post("/v1/jobs", json=body).json()["id"], 120)
    assert job["status"] == "succeeded" and job["frames_done"] == 4, job
    with cluster.client() as c:
        after = c.run(tasks_done)
    ran = {w: after[w] - before.get(w, 0) for w in after}
    assert len(ran) == 2 and all(n >= 1 for n in ran.values()), ran
    assert sum(ran.values()) >= 4


def test_progress_moves_while_a_frame_renders_on_dask(dask_client):
    """The worker's progress events reach the job while it renders: values strictly between
    0 and 1 (not a jump from 0 to 1), never going back."""
    job = dask_client.post("/v1/jobs", json=slow_body(512)).json()
    seen = []
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        now = dask_client.get(f"/v1/jobs/{job['id']}").json()
        seen.append(now["progress"])
        if now["status"] not in ("queued", "running"):
            break
        time.sleep(0.05)
    assert now["status"] == "succeeded", now
    partial = sorted({p for p in seen if 0.0 < p < 1.0})
    assert len(partial) >= 2, seen
    assert seen == sorted(seen)


def test_a_cancelled_job_stops_on_its_dask_worker(dask_client):
    job = dask_client.post("/v1/jobs", json=slow_body(1024)).json()
    wait_status(dask_client, job["id"], "running")
    time.sleep(1.0)
    cancelled = dask_client.post(f"/v1/jobs/{job['id']}/cancel")
    assert cancelled.json()["status"] == "cancelled"
    started = time.monotonic()  # the worker is free again soon (not after the whole render)
    r = dask_client.post("/v1/render", json={"scene": test_render.CUBE})
    r2 = dask_client.post("/v1/render", json={"scene": test_render.CUBE})
    assert r.status_code == r2.status_code == 200
    assert time.monotonic() - started < 15


def test_the_time_limit_holds_on_the_cluster(cluster, tmp_path):
    """A second service on the same cluster with a 0.5 s limit: the slow job fails with the
    504 problem (the worker stops at its own deadline; nothing to kill there)."""
    svc = ServiceProcess(
        tmp_path / "data",
        workers=2,
        env={
            "RENDER_EXECUTOR": "dask",
            "RENDER_DASK_SCHEDULER": cluster.address,
            "RENDER_RENDER_SECONDS": "0.5",
        },
    ).start()
    try:
        with svc.client() as c:
            job = c.post("/v1/jobs", json=slow_body(1024)).json()
            done = wait_job(c, job["id"], timeout=60)
            assert done["status"] == "failed" and done["error"]["status"] == 504, done
    finally:
        svc.stop()


def test_a_worker_killed_mid_render_has_its_task_rerun_on_the_other(cluster, dask_client):
    job = dask_client.post("/v1/jobs", json=slow_body(1024)).json()
    wait_status(dask_client, job["id"], "running")
    busy = None
    deadline = time.monotonic() + 30
    with cluster.client() as c:
        while busy is None and time.monotonic() < deadline:
            busy = next((w for w, keys in c.processing().items() if keys), None)
            time.sleep(0.1)
        assert busy is not None
        pid = c.run(worker_pid, workers=[busy])[busy]
    victim = next(p for p in cluster.worker_procs if p.pid == pid)
    time.sleep(0.5)
    victim.kill()
    done = wait_job(dask_client, job["id"], timeout=180)
    assert done["status"] == "succeeded", done
    assert len(cluster.live_workers()) == 1
    cluster.start_worker()  # back to two for the tests after
    cluster.wait_workers(2)


def test_a_scheduler_restart_loses_no_accepted_job(cluster, dask_client):
    """SIGKILL the scheduler with a job rendering and two queued; a new scheduler on the same
    address and new workers (as a supervisor would start them): every job succeeds."""
    jobs = [dask_client.post("/v1/jobs", json=slow_body(512)).json()]
    jobs += [
        dask_client.post("/v1/jobs", json={"scene": test_render.CUBE}).json() for _ in range(2)
    ]
    wait_status(dask_client, jobs[0]["id"], "running")
    time.sleep(0.5)
    cluster.kill_scheduler()  # its workers (no nanny) shut down with it
    time.sleep(2)
    cluster.start_scheduler()
    cluster.start_worker()
    cluster.start_worker()
    cluster.wait_workers(2)
    for job in jobs:
        assert wait_job(dask_client, job["id"], timeout=120)["status"] == "succeeded"
    r = dask_client.post("/v1/render", json={"scene": test_render.CUBE})
    assert r.status_code == 200

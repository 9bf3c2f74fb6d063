"""The job store on its own: recovery after a crash, expiry, idempotency keys, files."""

from __future__ import annotations

import time

from service.core.store import JobStore


def _create(store: JobStore, key: str | None = None):
    return store.create(
        settings={"width": 8},
        requested_outputs=["color.png"],
        source="file",
        filename="a.glb",
        document=None,
        scene_bytes=b"glTF....",
        assets={"../evil name.bin": b"123"},
        idempotency_key=key,
        request_hash="h",
    )


def test_running_jobs_are_requeued_then_failed_never_left_running(tmp_path):
    store = JobStore(tmp_path)
    job, created = _create(store)
    assert created and job.status == "queued"
    assert store.next_queued().status == "running"  # attempt 1 starts; the process "dies"
    store.close()
    store = JobStore(tmp_path)
    assert store.recover(max_attempts=2) == (1, 0)
    assert store.get(job.id).status == "queued"
    assert store.next_queued().attempts == 2  # attempt 2 starts; the process dies again
    store.close()
    store = JobStore(tmp_path)
    assert store.recover(max_attempts=2) == (0, 1)
    failed = store.get(job.id)
    assert failed.status == "failed" and failed.error["title"] == "Interrupted"
    assert failed.finished_at is not None


def test_request_files_round_trip_under_the_job_folder(tmp_path):
    store = JobStore(tmp_path)
    job, _ = _create(store)
    document, scene, assets = store.load_request(job)
    assert document is None and scene == b"glTF...." and assets == {"../evil name.bin": b"123"}
    # asset names never become paths: they are stored by index
    stored = sorted(
        p.relative_to(tmp_path).as_posix()
        for p in tmp_path.rglob("*")
        if p.is_file() and "jobs/" in p.as_posix()
    )
    assert stored == [f"jobs/{job.id}/request/assets/0", f"jobs/{job.id}/request/scene.bin"]


def test_expiry_deletes_only_old_finished_jobs(tmp_path):
    store = JobStore(tmp_path)
    old, _ = _create(store)
    queued, _ = _create(store)
    store.next_queued()
    assert store.finish(old.id, "succeeded", outputs=["color.png"])
    assert not store.finish(old.id, "failed")  # a final status is final
    time.sleep(0.05)
    assert store.expire(older_than_s=10) == 0
    assert store.expire(older_than_s=0.01) == 1
    assert store.get(old.id) is None and not store.job_dir(old.id).exists()
    assert store.get(queued.id) is not None


def test_idempotency_key_finds_the_first_job(tmp_path):
    store = JobStore(tmp_path)
    first, created = _create(store, key="k1")
    again, created_again = _create(store, key="k1")
    assert created and not created_again and again.id == first.id

"""The job store on its own, against both databases (SQLite and a real PostgreSQL server):
recovery after a crash, leases between replicas, expiry, idempotency keys per owner, listing,
files, and the upgrade of a first-schema SQLite database."""

from __future__ import annotations

import contextlib
import sqlite3
import threading
import time

import pytest

from service.core.store import JobStore


@pytest.fixture(params=["sqlite", "postgresql"])
def open_store(request, tmp_path):
    """``open_store(**kwargs)`` opens a JobStore on this test's database (each call a new
    connection, as a restarted process or another replica would have)."""
    url = request.getfixturevalue("database_url") if request.param == "postgresql" else None
    opened: list[JobStore] = []

    def factory(**kwargs) -> JobStore:
        store = JobStore(tmp_path, url, **kwargs)
        opened.append(store)
        return store

    yield factory
    for store in opened:
        with contextlib.suppress(Exception):
            store.close()


def _create(store: JobStore, key: str | None = None, owner: str = ""):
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
        owner=owner,
    )


def test_running_jobs_are_requeued_then_failed_never_left_running(open_store):
    store = open_store(lease_seconds=0)  # a lease that lapses at once: the process "died"
    job, created = _create(store)
    assert created and job.status == "queued"
    assert store.next_queued().status == "running"  # attempt 1 starts; the process "dies"
    store.close()
    time.sleep(0.01)
    store = open_store()
    assert store.recover(max_attempts=2) == (1, 0)
    assert store.get(job.id).status == "queued"
    store.lease_seconds = 0
    assert store.next_queued().attempts == 2  # attempt 2 starts; the process dies again
    store.close()
    time.sleep(0.01)
    store = open_store()
    assert store.recover(max_attempts=2) == (0, 1)
    failed = store.get(job.id)
    assert failed.status == "failed" and failed.error.title == "Interrupted"
    assert failed.finished_at is not None


def test_a_live_replicas_running_job_is_not_taken_over(open_store):
    a = open_store(replica="a", lease_seconds=30)
    b = open_store(replica="b", lease_seconds=30)
    job, _ = _create(a)
    assert a.next_queued().replica == "a"
    assert b.recover(max_attempts=2, every=False) == (0, 0)  # a's lease is live
    assert b.get(job.id).status == "running"
    assert a.heartbeat([job.id]) == {job.id} and b.heartbeat([job.id]) == set()
    a.lease_seconds = 0
    a.heartbeat([job.id])  # a's last renewal, then a dies
    time.sleep(0.01)
    assert b.recover(max_attempts=2, every=False) == (1, 0)
    again = b.next_queued()
    assert again.id == job.id and again.replica == "b" and again.attempts == 2
    # a's render, finishing late, no longer owns the job: b's result is the one kept
    assert not a.finish(job.id, "succeeded", outputs=["color.png"], mine=True)
    assert b.finish(job.id, "succeeded", outputs=["color.png"], mine=True)


def test_a_clean_stop_requeues_only_its_own_jobs_without_counting_the_attempt(open_store):
    a = open_store(replica="a")
    b = open_store(replica="b")
    job, _ = _create(a)
    assert a.next_queued().attempts == 1
    b.requeue(job.id)  # not b's job: nothing happens
    assert a.get(job.id).status == "running"
    a.requeue(job.id)
    again = b.get(job.id)
    assert (again.status, again.attempts, again.replica, again.started_at) == (
        "queued",
        0,
        None,
        None,
    )


def test_each_queued_job_is_claimed_exactly_once(open_store):
    stores = [open_store(replica=f"r{i}") for i in range(4)]
    ids = {_create(stores[0])[0].id for _ in range(40)}
    claimed: list[str] = []
    lock = threading.Lock()

    def claim(store: JobStore) -> None:
        while (job := store.next_queued()) is not None:
            with lock:
                claimed.append(job.id)

    threads = [threading.Thread(target=claim, args=(s,)) for s in stores]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert sorted(claimed) == sorted(ids)  # every job once, none twice


def test_request_files_round_trip_under_the_job_folder(open_store, tmp_path):
    store = open_store()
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


def test_job_files_no_row_names_are_removed_once_stale(open_store):
    """A process killed between a job's files and its row (or a row's deletion and its
    files) leaves files that no row names: the sweep removes them once unchanged for the
    grace period, and never a job's own files, a fresh directory or another name."""
    import os

    store = open_store()
    job, _ = _create(store)
    kept, _ = _create(store)
    lost = store.job_dir(job.id)
    store._db.execute("DELETE FROM jobs WHERE id = ?", (job.id,))  # a delete cut short
    stranger = store.root / "jobs" / "not-a-job"
    stranger.mkdir()
    fresh = store.job_dir("0" * 32)  # a job being created: files first, then its row
    fresh.mkdir(parents=True)
    old = time.time() - 7200
    for path in (lost, stranger, store.job_dir(kept.id)):
        os.utime(path, (old, old))
    assert store.sweep_orphans(grace_s=3600) == 1
    assert not lost.exists()
    assert stranger.is_dir() and fresh.is_dir()
    assert (store.request_dir(kept.id) / "scene.bin").is_file()
    assert store.get(kept.id) is not None
    assert store.sweep_orphans(grace_s=3600) == 0
    assert store.sweep_orphans(grace_s=0) == 1  # the fresh one, past a grace of 0
    assert not fresh.exists() and store.job_dir(kept.id).is_dir()


def test_expiry_deletes_only_old_finished_jobs(open_store):
    store = open_store()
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


def test_idempotency_key_finds_the_first_job_of_its_owner(open_store):
    store = open_store()
    first, created = _create(store, key="k1")
    again, created_again = _create(store, key="k1")
    assert created and not created_again and again.id == first.id
    other, created_other = _create(store, key="k1", owner="someone-else")
    assert created_other and other.id != first.id
    assert store.by_idempotency_key("k1", "someone-else").id == other.id


def test_listing_is_newest_first_by_keyset_per_owner(open_store):
    store = open_store()
    mine = [_create(store, owner="me")[0].id for _ in range(5)]
    _create(store, owner="you")
    page = store.list_jobs(owner="me", limit=2)
    assert [j.id for j in page] == mine[::-1][:2]
    rest = store.list_jobs(owner="me", after=(page[-1].created_at, page[-1].id), limit=10)
    assert [j.id for j in rest] == mine[::-1][2:]
    assert len(store.list_jobs(limit=10)) == 6
    assert store.list_jobs(owner="me", statuses=["running"]) == []


def test_the_key_hash_secret_is_made_once_per_database(open_store):
    first = open_store().secret()
    assert len(first) == 64 and open_store().secret() == first


def test_a_first_schema_sqlite_database_is_upgraded(tmp_path):
    db = sqlite3.connect(tmp_path / "jobs.sqlite3")
    db.executescript(
        "CREATE TABLE jobs (id TEXT PRIMARY KEY, status TEXT NOT NULL, progress REAL NOT NULL"
        " DEFAULT 0, created_at REAL NOT NULL, started_at REAL, finished_at REAL, error TEXT,"
        " outputs TEXT NOT NULL DEFAULT '[]', requested_outputs TEXT NOT NULL, settings TEXT"
        " NOT NULL, source TEXT NOT NULL, filename TEXT NOT NULL DEFAULT '', asset_names TEXT"
        " NOT NULL DEFAULT '[]', idempotency_key TEXT UNIQUE, request_hash TEXT NOT NULL"
        " DEFAULT '', attempts INTEGER NOT NULL DEFAULT 0, stats TEXT, timings TEXT);"
        "CREATE INDEX jobs_status ON jobs(status, created_at);"
        "INSERT INTO jobs (id, status, created_at, requested_outputs, settings, source,"
        " idempotency_key) VALUES ('0123', 'succeeded', 1.0, '[]', '{}', 'file', 'k');"
    )
    db.commit()
    db.close()
    store = JobStore(tmp_path)
    old = store.get("0123")
    assert old.status == "succeeded" and old.owner == "" and old.idempotency_key == "k"
    assert store.by_idempotency_key("k").id == "0123"
    _, created = _create(store, key="k", owner="a-key")  # the key is now scoped per owner
    assert created
    store.close()


def test_the_postgresql_store_reconnects_after_a_server_restart(
    postgres_server, database_url, tmp_path
):
    if postgres_server is None:
        pytest.skip("RENDER_TEST_DATABASE_URL names a server these tests must not restart")
    store = JobStore(tmp_path, database_url)
    job, _ = _create(store)
    postgres_server.restart()
    assert store.get(job.id).status == "queued"  # the cut connection is replaced once
    store.close()


def test_a_second_schema_database_gains_the_batch_columns(tmp_path):
    """A database made before batches (no frames_total, frame_results) is upgraded in place:
    its jobs read as one-frame jobs; a batch's finished frames are kept across a requeue."""
    from service.core import store as store_module

    columns = store_module._COLUMNS
    for name, kind in store_module._ADDED_COLUMNS:
        columns = columns.replace(f",\n    {name} {kind}", "")
    assert "frames_total" not in columns
    db = sqlite3.connect(tmp_path / "jobs.sqlite3")
    db.execute(f"CREATE TABLE jobs ({columns})")
    db.execute(
        "INSERT INTO jobs (id, status, created_at, requested_outputs, settings, source)"
        " VALUES ('0123', 'queued', 1.0, '[]', '{}', 'file')"
    )
    db.commit()
    db.close()
    store = JobStore(tmp_path)
    old = store.get("0123")
    assert (old.frames_total, old.frames_done, old.frame_results) == (1, 0, {})
    job, _ = _create(store)
    claimed = store.next_queued()
    assert claimed.id == "0123"
    batch, _ = store.create(
        settings={"turntable": {"frames": 3}},
        requested_outputs=["color.png"],
        source="document",
        filename="",
        document=b"{}",
        scene_bytes=None,
        assets={},
        idempotency_key=None,
        request_hash="",
        frames_total=3,
    )
    store.finish("0123", "succeeded")
    store.next_queued()  # the job made by _create
    store.finish(job.id, "succeeded")
    assert store.next_queued().id == batch.id
    store.set_frame_results(batch.id, {"1": {"outputs": ["frames/0001/color.png"]}}, 1 / 3)
    store.requeue(batch.id)  # a clean stop: the finished frame stays finished
    again = store.get(batch.id)
    assert again.status == "queued" and again.frames_done == 1 and again.frames_total == 3
    assert again.frame_results == {"1": {"outputs": ["frames/0001/color.png"]}}
    store.close()

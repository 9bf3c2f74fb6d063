"""Durable job store: one SQLite database and one folder per job under the data dir.

Layout::

    DATA_DIR/jobs.sqlite3               job rows (status, times, error, outputs, request info)
    DATA_DIR/jobs/<id>/request/         the scene as uploaded (scene.json or scene.bin, assets/N)
    DATA_DIR/jobs/<id>/outputs/<name>   the encoded outputs, written by the worker

Calls are short (milliseconds) and serialized by a lock; the routes call them directly.
"""

from __future__ import annotations

import json
import shutil
import sqlite3
import threading
import time
import uuid
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

STATUSES = ("queued", "running", "succeeded", "failed", "cancelled")
FINISHED = ("succeeded", "failed", "cancelled")

_SCHEMA = """
CREATE TABLE IF NOT EXISTS jobs (
    id TEXT PRIMARY KEY,
    status TEXT NOT NULL,
    progress REAL NOT NULL DEFAULT 0,
    created_at REAL NOT NULL,
    started_at REAL,
    finished_at REAL,
    error TEXT,
    outputs TEXT NOT NULL DEFAULT '[]',
    requested_outputs TEXT NOT NULL,
    settings TEXT NOT NULL,
    source TEXT NOT NULL,
    filename TEXT NOT NULL DEFAULT '',
    asset_names TEXT NOT NULL DEFAULT '[]',
    idempotency_key TEXT UNIQUE,
    request_hash TEXT NOT NULL DEFAULT '',
    attempts INTEGER NOT NULL DEFAULT 0,
    stats TEXT,
    timings TEXT
);
CREATE INDEX IF NOT EXISTS jobs_status ON jobs(status, created_at);
"""


def iso(t: float | None) -> str | None:
    """A Unix time as RFC 3339 UTC text (None stays None)."""
    if t is None:
        return None
    return datetime.fromtimestamp(t, UTC).isoformat().replace("+00:00", "Z")


@dataclass
class Job:
    """One job row."""

    id: str
    status: str
    progress: float
    created_at: float
    started_at: float | None
    finished_at: float | None
    error: dict[str, Any] | None
    outputs: list[str]
    requested_outputs: list[str]
    settings: dict[str, Any]
    source: str
    filename: str
    asset_names: list[str]
    idempotency_key: str | None
    request_hash: str
    attempts: int
    stats: dict[str, Any] | None = None
    timings: dict[str, Any] | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def public(self, live_progress: float | None = None) -> dict[str, Any]:
        """The job as the API shows it (API.md "Jobs")."""
        progress = self.progress
        if self.status == "running" and live_progress is not None:
            progress = live_progress
        if self.status == "succeeded":
            progress = 1.0
        return {
            "id": self.id,
            "status": self.status,
            "progress": round(float(progress), 4),
            "created_at": iso(self.created_at),
            "started_at": iso(self.started_at),
            "finished_at": iso(self.finished_at),
            "error": self.error,
            "outputs": {n: f"/v1/jobs/{self.id}/outputs/{n}" for n in self.outputs},
            "requested_outputs": list(self.requested_outputs),
            "settings": self.settings,
            "stats": self.stats,
            "timings_ms": self.timings,
        }


class JobStore:
    """SQLite-backed jobs with their request and output files under ``root``."""

    def __init__(self, root: Path):
        self.root = Path(root)
        self.root.mkdir(parents=True, exist_ok=True)
        (self.root / "jobs").mkdir(exist_ok=True)
        self._lock = threading.Lock()
        self._db = sqlite3.connect(
            self.root / "jobs.sqlite3", check_same_thread=False, isolation_level=None
        )
        self._db.row_factory = sqlite3.Row
        with self._lock:
            self._db.execute("PRAGMA journal_mode=WAL")
            self._db.execute("PRAGMA synchronous=NORMAL")
            self._db.executescript(_SCHEMA)

    def close(self) -> None:
        with self._lock:
            self._db.close()

    # files
    def job_dir(self, job_id: str) -> Path:
        return self.root / "jobs" / job_id

    def request_dir(self, job_id: str) -> Path:
        return self.job_dir(job_id) / "request"

    def output_dir(self, job_id: str) -> Path:
        return self.job_dir(job_id) / "outputs"

    def output_path(self, job_id: str, name: str) -> Path:
        return self.output_dir(job_id) / name

    # rows
    def create(
        self,
        *,
        settings: dict[str, Any],
        requested_outputs: list[str],
        source: str,
        filename: str,
        document: bytes | None,
        scene_bytes: bytes | None,
        assets: dict[str, bytes],
        idempotency_key: str | None,
        request_hash: str,
    ) -> tuple[Job, bool]:
        """Stores a new queued job with its request files.

        Returns ``(job, created)``; with a known ``idempotency_key`` the existing job and False.
        """
        if idempotency_key is not None:
            existing = self.by_idempotency_key(idempotency_key)
            if existing is not None:
                return existing, False
        job_id = uuid.uuid4().hex
        request_dir = self.request_dir(job_id)
        (request_dir / "assets").mkdir(parents=True)
        if document is not None:
            (request_dir / "scene.json").write_bytes(document)
        else:
            (request_dir / "scene.bin").write_bytes(scene_bytes or b"")
        names = list(assets)
        for index, name in enumerate(names):
            (request_dir / "assets" / str(index)).write_bytes(assets[name])
        now = time.time()
        try:
            with self._lock:
                self._db.execute(
                    "INSERT INTO jobs (id, status, created_at, requested_outputs, settings,"
                    " source, filename, asset_names, idempotency_key, request_hash)"
                    " VALUES (?, 'queued', ?, ?, ?, ?, ?, ?, ?, ?)",
                    (
                        job_id,
                        now,
                        json.dumps(requested_outputs),
                        json.dumps(settings),
                        source,
                        filename,
                        json.dumps(names),
                        idempotency_key,
                        request_hash,
                    ),
                )
        except sqlite3.IntegrityError:  # the same key raced in
            shutil.rmtree(self.job_dir(job_id), ignore_errors=True)
            existing = self.by_idempotency_key(idempotency_key or "")
            if existing is None:
                raise
            return existing, False
        job = self.get(job_id)
        assert job is not None
        return job, True

    def load_request(self, job: Job) -> tuple[bytes | None, bytes | None, dict[str, bytes]]:
        """(scene JSON bytes or None, scene file bytes or None, assets by name) of a job."""
        request_dir = self.request_dir(job.id)
        document = scene_bytes = None
        if job.source == "document":
            document = (request_dir / "scene.json").read_bytes()
        else:
            scene_bytes = (request_dir / "scene.bin").read_bytes()
        assets = {
            name: (request_dir / "assets" / str(i)).read_bytes()
            for i, name in enumerate(job.asset_names)
        }
        return document, scene_bytes, assets

    def _row(self, row: sqlite3.Row | None) -> Job | None:
        if row is None:
            return None
        return Job(
            id=row["id"],
            status=row["status"],
            progress=row["progress"],
            created_at=row["created_at"],
            started_at=row["started_at"],
            finished_at=row["finished_at"],
            error=json.loads(row["error"]) if row["error"] else None,
            outputs=json.loads(row["outputs"]),
            requested_outputs=json.loads(row["requested_outputs"]),
            settings=json.loads(row["settings"]),
            source=row["source"],
            filename=row["filename"],
            asset_names=json.loads(row["asset_names"]),
            idempotency_key=row["idempotency_key"],
            request_hash=row["request_hash"],
            attempts=row["attempts"],
            stats=json.loads(row["stats"]) if row["stats"] else None,
            timings=json.loads(row["timings"]) if row["timings"] else None,
        )

    def get(self, job_id: str) -> Job | None:
        with self._lock:
            row = self._db.execute("SELECT * FROM jobs WHERE id = ?", (job_id,)).fetchone()
        return self._row(row)

    def by_idempotency_key(self, key: str) -> Job | None:
        with self._lock:
            row = self._db.execute(
                "SELECT * FROM jobs WHERE idempotency_key = ?", (key,)
            ).fetchone()
        return self._row(row)

    def count(self, status: str) -> int:
        with self._lock:
            row = self._db.execute("SELECT COUNT(*) FROM jobs WHERE status = ?", (status,))
            return int(row.fetchone()[0])

    def next_queued(self) -> Job | None:
        """The oldest queued job, marked running (None when none waits)."""
        with self._lock:
            row = self._db.execute(
                "SELECT * FROM jobs WHERE status = 'queued' ORDER BY created_at LIMIT 1"
            ).fetchone()
            if row is None:
                return None
            self._db.execute(
                "UPDATE jobs SET status = 'running', started_at = ?, attempts = attempts + 1,"
                " progress = 0 WHERE id = ? AND status = 'queued'",
                (time.time(), row["id"]),
            )
        return self.get(row["id"])

    def finish(
        self,
        job_id: str,
        status: str,
        *,
        error: dict[str, Any] | None = None,
        outputs: list[str] | None = None,
        stats: dict[str, Any] | None = None,
        timings: dict[str, Any] | None = None,
    ) -> bool:
        """Moves a queued or running job to a final status; False when it had one already."""
        with self._lock:
            cursor = self._db.execute(
                "UPDATE jobs SET status = ?, finished_at = ?, error = ?, outputs = ?, stats = ?,"
                " timings = ?, progress = CASE WHEN ? = 'succeeded' THEN 1 ELSE progress END"
                " WHERE id = ? AND status IN ('queued', 'running')",
                (
                    status,
                    time.time(),
                    json.dumps(error) if error else None,
                    json.dumps(outputs or []),
                    json.dumps(stats) if stats else None,
                    json.dumps(timings) if timings else None,
                    status,
                    job_id,
                ),
            )
            return cursor.rowcount == 1

    def set_progress(self, job_id: str, progress: float) -> None:
        with self._lock:
            self._db.execute(
                "UPDATE jobs SET progress = ? WHERE id = ? AND status = 'running'",
                (progress, job_id),
            )

    def requeue(self, job_id: str) -> None:
        """A running job back to queued without counting the attempt (a clean shutdown)."""
        with self._lock:
            self._db.execute(
                "UPDATE jobs SET status = 'queued', progress = 0, started_at = NULL,"
                " attempts = MAX(attempts - 1, 0) WHERE id = ? AND status = 'running'",
                (job_id,),
            )

    def delete(self, job_id: str) -> bool:
        with self._lock:
            cursor = self._db.execute("DELETE FROM jobs WHERE id = ?", (job_id,))
        shutil.rmtree(self.job_dir(job_id), ignore_errors=True)
        return cursor.rowcount == 1

    def recover(self, max_attempts: int) -> tuple[int, int]:
        """On start-up: jobs left ``running`` by a dead process are re-queued (while they have
        attempts left) or failed with a reason. Returns (requeued, failed)."""
        from service.core.problems import ProblemError

        problem = ProblemError(
            500,
            "Interrupted",
            "the service stopped while this job was running, and it had no retries left",
            slug="interrupted",
        ).body()
        with self._lock:
            requeued = self._db.execute(
                "UPDATE jobs SET status = 'queued', progress = 0, started_at = NULL"
                " WHERE status = 'running' AND attempts < ?",
                (max_attempts,),
            ).rowcount
            failed = self._db.execute(
                "UPDATE jobs SET status = 'failed', finished_at = ?, error = ?"
                " WHERE status = 'running'",
                (time.time(), json.dumps(problem)),
            ).rowcount
        return requeued, failed

    def expire(self, older_than_s: float) -> int:
        """Deletes finished jobs (and their files) that finished over ``older_than_s`` ago."""
        cutoff = time.time() - older_than_s
        with self._lock:
            ids = [
                r[0]
                for r in self._db.execute(
                    "SELECT id FROM jobs WHERE status IN ('succeeded', 'failed', 'cancelled')"
                    " AND finished_at < ?",
                    (cutoff,),
                ).fetchall()
            ]
        for job_id in ids:
            self.delete(job_id)
        return len(ids)

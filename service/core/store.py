"""Durable job store: job rows in SQLite (embedded, the default) or PostgreSQL (shared by
several replicas), and one folder per job under the data dir.

Layout::

    DATA_DIR/jobs.sqlite3               job rows (SQLite only; PostgreSQL keeps them itself)
    DATA_DIR/jobs/<id>/request/         the scene as uploaded (scene.json or scene.bin, assets/N)
    DATA_DIR/jobs/<id>/outputs/<name>   the encoded outputs, written by the worker

``RENDER_DATABASE_URL=postgresql://…`` selects PostgreSQL; the data dir then holds only the
files and must be shared by every replica. One schema and one set of queries serve both
databases: the queries are written with ``?`` placeholders in the SQL both understand, and the
few differences (placeholders, ``GREATEST`` vs ``MAX``, row locks) live in :class:`Dialect`.

Several replicas on one database: a queued job is claimed by exactly one of them (one atomic
``UPDATE … RETURNING``, ``FOR UPDATE SKIP LOCKED`` on PostgreSQL); a running job carries the
replica that runs it and a lease that replica renews while it runs; a running job whose lease
expired (its replica died) is re-queued by any replica, one whose lease is live is left alone.

Calls are short and serialized by a lock (one connection per process); the routes make them
through ``Runtime.db``: directly with SQLite, in a thread with PostgreSQL (a round trip).
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import re
import secrets
import shutil
import sqlite3
import threading
import time
import uuid
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Annotated, Any, Literal, get_args

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    PlainSerializer,
    ValidationError,
    computed_field,
)

from renderer.settings import RenderSettings
from service.core.problems import Problem

ORPHAN_GRACE_S = 3600.0
"""How long a job directory that no row names stays before :meth:`JobStore.sweep_orphans`
removes it (a job's files are written a moment before its row)."""
_JOB_ID = re.compile(r"[0-9a-f]{32}")
"""A job id as :meth:`JobStore.create` makes it (uuid4 hex): its directory's name."""

_COLUMNS = """
    id TEXT PRIMARY KEY,
    status TEXT NOT NULL,
    progress DOUBLE PRECISION NOT NULL DEFAULT 0,
    created_at DOUBLE PRECISION NOT NULL,
    started_at DOUBLE PRECISION,
    finished_at DOUBLE PRECISION,
    error TEXT,
    outputs TEXT NOT NULL DEFAULT '[]',
    requested_outputs TEXT NOT NULL,
    settings TEXT NOT NULL,
    source TEXT NOT NULL,
    filename TEXT NOT NULL DEFAULT '',
    asset_names TEXT NOT NULL DEFAULT '[]',
    idempotency_key TEXT,
    request_hash TEXT NOT NULL DEFAULT '',
    attempts INTEGER NOT NULL DEFAULT 0,
    stats TEXT,
    timings TEXT,
    owner TEXT NOT NULL DEFAULT '',
    owner_name TEXT NOT NULL DEFAULT '',
    replica TEXT,
    lease_until DOUBLE PRECISION,
    frames_total INTEGER NOT NULL DEFAULT 1,
    frame_results TEXT NOT NULL DEFAULT '{}'
"""

# Columns added since the second schema: (name, type and default), added when missing.
_ADDED_COLUMNS = (
    ("frames_total", "INTEGER NOT NULL DEFAULT 1"),
    ("frame_results", "TEXT NOT NULL DEFAULT '{}'"),
)

# One schema for both databases (DOUBLE PRECISION is REAL to SQLite).
_TABLES = f"""
CREATE TABLE IF NOT EXISTS jobs ({_COLUMNS});
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
"""
_INDEXES = """
CREATE INDEX IF NOT EXISTS jobs_status ON jobs(status, created_at);
CREATE INDEX IF NOT EXISTS jobs_owner_created ON jobs(owner, created_at, id);
CREATE INDEX IF NOT EXISTS jobs_created ON jobs(created_at, id);
CREATE UNIQUE INDEX IF NOT EXISTS jobs_idempotency ON jobs(owner, idempotency_key);
"""

# Columns of the first schema (SQLite only), copied when an old database is upgraded.
_V1_COLUMNS = (
    "id, status, progress, created_at, started_at, finished_at, error, outputs,"
    " requested_outputs, settings, source, filename, asset_names, idempotency_key,"
    " request_hash, attempts, stats, timings"
)


DISK_FULL_ERRNOS = (errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EROFS)
"""A data disk that takes no more bytes: full, over quota, over a file size limit, read-only."""


def is_disk_full(exc: BaseException) -> bool:
    """Whether ``exc`` is a write the data disk or the database refused for want of room."""
    if isinstance(exc, OSError) and exc.errno in DISK_FULL_ERRNOS:
        return True
    if isinstance(exc, sqlite3.DatabaseError):
        text = str(exc).lower()
        return "disk is full" in text or "disk i/o error" in text or "readonly" in text
    return type(exc).__name__ in ("DiskFull", "ReadOnlySqlTransaction")  # psycopg's


class DataDirError(RuntimeError):
    """The data dir cannot be used (read-only, not a directory): the service does not start."""


def iso(t: float | None) -> str | None:
    """A Unix time as RFC 3339 UTC text (None stays None)."""
    if t is None:
        return None
    return datetime.fromtimestamp(t, UTC).isoformat().replace("+00:00", "Z")


def _iso_or_none(t: float | None) -> str | None:
    return iso(t)


Timestamp = Annotated[
    float | None,
    PlainSerializer(_iso_or_none, return_type=str | None),
    Field(description="RFC 3339 UTC"),
]
"""A Unix time in the row, RFC 3339 UTC text in the API."""

JobStatus = Literal["queued", "running", "succeeded", "failed", "cancelled"]
STATUSES: tuple[str, ...] = get_args(JobStatus)
FINISHED = ("succeeded", "failed", "cancelled")


def _with_defaults(given: dict[str, Any]) -> dict[str, Any]:
    """A job's settings as given, with the defaults filled in (as given if they no longer
    validate: a row from an older settings model is still shown)."""
    try:
        return RenderSettings.model_validate(given).model_dump(mode="json")
    except ValidationError:
        return given


# One definition of a job: the store's row is a Job, the API answers its dump (the OpenAPI
# document's Job schema is this model's); fields excluded from the dump are the service's own.
class Job(BaseModel):
    """A render job (docs/service.md, "Jobs"): one render, or a batch of frames."""

    model_config = ConfigDict(json_schema_serialization_defaults_required=True)

    id: str = Field(..., examples=["5f0c7d0b0a2e4d43a7e1c52c0d3f9e11"])
    status: JobStatus
    progress: float = Field(..., ge=0.0, le=1.0)
    frames_done: int = Field(0, ge=0, description="frames finished so far")
    frames_total: int = Field(1, ge=1, description="frames of the job: 1, or a batch's")
    created_at: Timestamp
    started_at: Timestamp = None
    finished_at: Timestamp = None
    error: Problem | None = None
    output_names: list[str] = Field(default_factory=list, exclude=True)
    requested_outputs: list[str]
    settings: dict[str, Any] = Field(..., description="the job's settings, defaults filled in")
    stats: dict[str, Any] | None = None
    timings_ms: dict[str, float] | None = None
    # the service's own
    given_settings: dict[str, Any] = Field(default_factory=dict, exclude=True)
    frame_results: dict[str, Any] = Field(default_factory=dict, exclude=True)
    source: str = Field("document", exclude=True)
    filename: str = Field("", exclude=True)
    asset_names: list[str] = Field(default_factory=list, exclude=True)
    idempotency_key: str | None = Field(None, exclude=True)
    request_hash: str = Field("", exclude=True)
    attempts: int = Field(0, exclude=True)
    owner: str = Field("", exclude=True)
    owner_name: str = Field("", exclude=True)
    replica: str | None = Field(None, exclude=True)
    lease_until: float | None = Field(None, exclude=True)

    @computed_field(  # type: ignore[prop-decorator]
        description="output name → URL of the file (once succeeded)",
        examples=[{"color.png": "/v1/jobs/5f0c…/outputs/color.png"}],
    )
    @property
    def outputs(self) -> dict[str, str]:
        return {n: f"/v1/jobs/{self.id}/outputs/{n}" for n in self.output_names}

    def public(self, live_progress: float | None = None) -> dict[str, Any]:
        """The job as the API shows it: ``live_progress`` (of a running job, from its
        workers) replaces the stored progress; a succeeded job is at 1."""
        progress = max(self.progress, self.frames_done / self.frames_total)
        if self.status == "running" and live_progress is not None:
            progress = live_progress
        if self.status == "succeeded":
            progress = 1.0
        return self.model_copy(update={"progress": round(float(progress), 4)}).model_dump(
            mode="json"
        )


@dataclass(frozen=True)
class Dialect:
    """What differs between the two databases; everything else is shared SQL."""

    name: str
    placeholder: str  # what ``?`` becomes
    greatest: str  # the two-argument maximum
    skip_locked: str  # row lock of the claim's sub-select
    distinct: str  # NULL-safe "is not equal"
    shared: bool  # may several service processes use one database?


SQLITE = Dialect("sqlite", "?", "MAX", "", "IS NOT", shared=False)
POSTGRES = Dialect(
    "postgresql", "%s", "GREATEST", " FOR UPDATE SKIP LOCKED", "IS DISTINCT FROM", shared=True
)


class _Database:
    """One connection behind a lock; ``execute`` takes ``?`` placeholders for both dialects."""

    dialect: Dialect

    def __init__(self) -> None:
        self.lock = threading.RLock()

    def execute(self, sql: str, params: Sequence[Any] = ()) -> tuple[list[Any], int]:
        """Runs one statement; returns (rows, rowcount)."""
        sql = sql.replace("?", self.dialect.placeholder)
        with self.lock:
            return self._execute(sql, tuple(params))

    def _execute(self, sql: str, params: tuple) -> tuple[list[Any], int]:
        raise NotImplementedError

    @contextmanager
    def transaction(self) -> Iterator[None]:
        raise NotImplementedError
        yield

    def close(self) -> None:
        raise NotImplementedError


class _Sqlite(_Database):
    dialect = SQLITE

    def __init__(self, path: Path):
        super().__init__()
        self.conn = sqlite3.connect(path, check_same_thread=False, isolation_level=None)
        self.conn.row_factory = sqlite3.Row
        self.conn.execute("PRAGMA journal_mode=WAL")
        self.conn.execute("PRAGMA synchronous=NORMAL")
        self.conn.execute("PRAGMA busy_timeout=5000")
        with self.transaction():
            columns = [r["name"] for r in self.conn.execute("PRAGMA table_info(jobs)")]
            if columns and "owner" not in columns:  # a database of the first schema
                self.conn.execute("ALTER TABLE jobs RENAME TO jobs_v1")
                self.conn.execute("DROP INDEX IF EXISTS jobs_status")
            for statement in filter(str.strip, (_TABLES + _INDEXES).split(";")):
                self.conn.execute(statement)
            if columns and "owner" not in columns:
                self.conn.execute(
                    f"INSERT INTO jobs ({_V1_COLUMNS}) SELECT {_V1_COLUMNS} FROM jobs_v1"
                )
                self.conn.execute("DROP TABLE jobs_v1")
            present = {r["name"] for r in self.conn.execute("PRAGMA table_info(jobs)")}
            for name, kind in _ADDED_COLUMNS:
                if name not in present:
                    self.conn.execute(f"ALTER TABLE jobs ADD COLUMN {name} {kind}")

    def _execute(self, sql: str, params: tuple) -> tuple[list[Any], int]:
        cursor = self.conn.execute(sql, params)
        rows = cursor.fetchall()
        return rows, cursor.rowcount

    @contextmanager
    def transaction(self) -> Iterator[None]:
        with self.lock:
            self.conn.execute("BEGIN IMMEDIATE")
            try:
                yield
            except BaseException:
                self.conn.execute("ROLLBACK")
                raise
            self.conn.execute("COMMIT")

    def close(self) -> None:
        with self.lock:
            self.conn.close()


class _Postgres(_Database):
    dialect = POSTGRES
    _SCHEMA_LOCK = 0x72656E64  # advisory lock: replicas starting together create it once

    def __init__(self, url: str):
        super().__init__()
        import psycopg  # only needed with RENDER_DATABASE_URL

        self._psycopg = psycopg
        self.url = url
        self.conn = self._connect()
        with self.transaction():
            self.conn.execute("SELECT pg_advisory_xact_lock(%s)", (self._SCHEMA_LOCK,))
            for statement in filter(str.strip, (_TABLES + _INDEXES).split(";")):
                self.conn.execute(statement)
            for name, kind in _ADDED_COLUMNS:
                self.conn.execute(f"ALTER TABLE jobs ADD COLUMN IF NOT EXISTS {name} {kind}")

    def _connect(self) -> Any:
        from psycopg.rows import dict_row

        return self._psycopg.connect(self.url, autocommit=True, row_factory=dict_row)

    def _execute(self, sql: str, params: tuple) -> tuple[list[Any], int]:
        for attempt in (0, 1):
            try:
                cursor = self.conn.execute(sql, params)
                rows = cursor.fetchall() if cursor.description else []
                return rows, cursor.rowcount
            except self._psycopg.OperationalError:
                if attempt or not self.conn.closed:
                    raise
                self.conn = self._connect()  # the server restarted or dropped us: once more
        raise AssertionError("unreachable")

    @contextmanager
    def transaction(self) -> Iterator[None]:
        with self.lock, self.conn.transaction():
            yield

    def close(self) -> None:
        with self.lock:
            self.conn.close()


def open_database(root: Path, url: str | None) -> _Database:
    """PostgreSQL for a ``postgresql://`` URL, else SQLite in ``root/jobs.sqlite3``."""
    if url:
        if not url.startswith(("postgresql://", "postgres://")):
            raise ValueError("RENDER_DATABASE_URL must be a postgresql:// URL")
        return _Postgres(url)
    return _Sqlite(root / "jobs.sqlite3")


class JobStore:
    """Job rows in SQLite or PostgreSQL with their request and output files under ``root``.

    ``replica`` names this process in the rows it runs; ``lease_seconds`` is how long a
    running job stays its own without a :meth:`heartbeat`.
    """

    def __init__(
        self,
        root: Path,
        database_url: str | None = None,
        *,
        replica: str | None = None,
        lease_seconds: float = 30.0,
    ):
        self.root = Path(root)
        try:
            self.root.mkdir(parents=True, exist_ok=True)
            (self.root / "jobs").mkdir(exist_ok=True)
            probe = self.root / f".write-probe-{os.getpid()}"
            probe.write_bytes(b"ok")
            probe.unlink()
        except OSError as exc:
            reason = os.strerror(exc.errno) if exc.errno else str(exc)
            kind = "read-only" if exc.errno == errno.EROFS else "not writable"
            raise DataDirError(
                f"the data dir {self.root} (RENDER_DATA_DIR) is {kind}: {reason}"
            ) from None
        self.replica = replica or uuid.uuid4().hex
        self.lease_seconds = lease_seconds
        self._db = open_database(self.root, database_url)
        self.dialect = self._db.dialect

    def close(self) -> None:
        self._db.close()

    # the key-hash secret
    def secret(self) -> str:
        """A random secret made once per database and kept in it (replicas share it)."""
        self._db.execute(
            "INSERT INTO meta (key, value) VALUES ('key_hash_secret', ?)"
            " ON CONFLICT (key) DO NOTHING",
            (secrets.token_hex(32),),
        )
        rows, _ = self._db.execute("SELECT value FROM meta WHERE key = 'key_hash_secret'")
        return str(rows[0]["value"])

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
        owner: str = "",
        owner_name: str = "",
        frames_total: int = 1,
    ) -> tuple[Job, bool]:
        """Stores a new queued job with its request files (``frames_total``: a batch's).

        Returns ``(job, created)``; with an ``idempotency_key`` this ``owner`` used before,
        the existing job and False (idempotency keys are scoped per owner).
        """
        if idempotency_key is not None:
            existing = self.by_idempotency_key(idempotency_key, owner)
            if existing is not None:
                return existing, False
        job_id = uuid.uuid4().hex
        try:
            return self._create(
                job_id,
                settings=settings,
                requested_outputs=requested_outputs,
                source=source,
                filename=filename,
                document=document,
                scene_bytes=scene_bytes,
                assets=assets,
                idempotency_key=idempotency_key,
                request_hash=request_hash,
                owner=owner,
                owner_name=owner_name,
                frames_total=frames_total,
            )
        except BaseException:  # a full disk (or anything else) leaves no half-written job
            shutil.rmtree(self.job_dir(job_id), ignore_errors=True)
            raise

    def _create(
        self,
        job_id: str,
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
        owner: str,
        owner_name: str,
        frames_total: int,
    ) -> tuple[Job, bool]:
        request_dir = self.request_dir(job_id)
        (request_dir / "assets").mkdir(parents=True)
        if document is not None:
            (request_dir / "scene.json").write_bytes(document)
        else:
            (request_dir / "scene.bin").write_bytes(scene_bytes or b"")
        names = list(assets)
        for index, name in enumerate(names):
            (request_dir / "assets" / str(index)).write_bytes(assets[name])
        _, inserted = self._db.execute(
            "INSERT INTO jobs (id, status, created_at, requested_outputs, settings, source,"
            " filename, asset_names, idempotency_key, request_hash, owner, owner_name,"
            " frames_total) VALUES (?, 'queued', ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)"
            " ON CONFLICT (owner, idempotency_key) DO NOTHING",
            (
                job_id,
                round(time.time(), 6),  # what the API shows (µs), so time filters are exact
                json.dumps(requested_outputs),
                json.dumps(settings),
                source,
                filename,
                json.dumps(names),
                idempotency_key,
                request_hash,
                owner,
                owner_name,
                frames_total,
            ),
        )
        if inserted != 1:  # the same idempotency key raced in
            shutil.rmtree(self.job_dir(job_id), ignore_errors=True)
            existing = self.by_idempotency_key(idempotency_key or "", owner)
            if existing is None:
                raise RuntimeError("job insert was refused and no job holds its key")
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

    @staticmethod
    def _row(row: Any) -> Job | None:
        if row is None:
            return None
        given = json.loads(row["settings"])
        frame_results = json.loads(row["frame_results"])
        return Job(
            id=row["id"],
            status=row["status"],
            progress=row["progress"],
            frames_done=len(frame_results) if row["status"] != "succeeded" else row["frames_total"],
            frames_total=row["frames_total"],
            created_at=row["created_at"],
            started_at=row["started_at"],
            finished_at=row["finished_at"],
            error=json.loads(row["error"]) if row["error"] else None,
            output_names=json.loads(row["outputs"]),
            requested_outputs=json.loads(row["requested_outputs"]),
            settings=_with_defaults(given),
            given_settings=given,
            frame_results=frame_results,
            source=row["source"],
            filename=row["filename"],
            asset_names=json.loads(row["asset_names"]),
            idempotency_key=row["idempotency_key"],
            request_hash=row["request_hash"],
            attempts=row["attempts"],
            stats=json.loads(row["stats"]) if row["stats"] else None,
            timings_ms=json.loads(row["timings"]) if row["timings"] else None,
            owner=row["owner"],
            owner_name=row["owner_name"],
            replica=row["replica"],
            lease_until=row["lease_until"],
        )

    def _one(self, sql: str, params: Sequence[Any]) -> Job | None:
        rows, _ = self._db.execute(sql, params)
        return self._row(rows[0]) if rows else None

    def get(self, job_id: str) -> Job | None:
        return self._one("SELECT * FROM jobs WHERE id = ?", (job_id,))

    def by_idempotency_key(self, key: str, owner: str = "") -> Job | None:
        return self._one("SELECT * FROM jobs WHERE owner = ? AND idempotency_key = ?", (owner, key))

    def count(self, status: str, owner: str | None = None) -> int:
        """Jobs in ``status`` (of one owner when given)."""
        if owner is None:
            rows, _ = self._db.execute("SELECT COUNT(*) AS n FROM jobs WHERE status = ?", (status,))
        else:
            rows, _ = self._db.execute(
                "SELECT COUNT(*) AS n FROM jobs WHERE status = ? AND owner = ?", (status, owner)
            )
        return int(rows[0]["n"])

    def counts_by_owner(self, status: str) -> dict[str, int]:
        """{owner: jobs in ``status``} for every owner that has some."""
        rows, _ = self._db.execute(
            "SELECT owner, COUNT(*) AS n FROM jobs WHERE status = ? GROUP BY owner", (status,)
        )
        return {r["owner"]: int(r["n"]) for r in rows}

    def list_jobs(
        self,
        *,
        owner: str | None = None,
        statuses: Sequence[str] = (),
        created_after: float | None = None,
        created_before: float | None = None,
        after: tuple[float, str] | None = None,
        limit: int = 50,
    ) -> list[Job]:
        """Jobs newest first (``created_at``, then ``id``, both descending).

        ``after`` is a keyset cursor: the (created_at, id) of the last job of the previous
        page; rows inserted since then sort before it, so pages never repeat or skip a job.
        """
        where, params = [], []
        if owner is not None:
            where.append("owner = ?")
            params.append(owner)
        if statuses:
            where.append(f"status IN ({', '.join('?' for _ in statuses)})")
            params += list(statuses)
        if created_after is not None:
            where.append("created_at > ?")
            params.append(created_after)
        if created_before is not None:
            where.append("created_at < ?")
            params.append(created_before)
        if after is not None:
            where.append("(created_at < ? OR (created_at = ? AND id < ?))")
            params += [after[0], after[0], after[1]]
        sql = "SELECT * FROM jobs"
        if where:
            sql += " WHERE " + " AND ".join(where)
        sql += " ORDER BY created_at DESC, id DESC LIMIT ?"
        rows, _ = self._db.execute(sql, (*params, limit))
        return [job for job in map(self._row, rows) if job is not None]

    def next_queued(self, exclude_owners: Sequence[str] = ()) -> Job | None:
        """Claims the oldest queued job (of an owner not in ``exclude_owners``) for this
        replica: marked running with a lease, in one atomic statement, so two replicas never
        claim the same job. None when none waits."""
        now = time.time()
        skip = ""
        if exclude_owners:
            skip = f" AND owner NOT IN ({', '.join('?' for _ in exclude_owners)})"
        return self._one(
            "UPDATE jobs SET status = 'running', started_at = ?, attempts = attempts + 1,"
            " progress = 0, replica = ?, lease_until = ?"
            " WHERE status = 'queued' AND id = (SELECT id FROM jobs WHERE status = 'queued'"
            f"{skip} ORDER BY created_at, id LIMIT 1{self.dialect.skip_locked})"
            " RETURNING *",
            (now, self.replica, now + self.lease_seconds, *exclude_owners),
        )

    def heartbeat(self, job_ids: Sequence[str]) -> set[str]:
        """Renews the leases of the jobs this replica runs (``job_ids``: only those it really
        has on its workers, so a claim it lost track of lapses); returns the ids still its
        own and running (a job missing from the answer was cancelled, deleted or taken over).
        """
        if not job_ids:
            return set()
        marks = ", ".join("?" for _ in job_ids)
        rows, _ = self._db.execute(
            "UPDATE jobs SET lease_until = ? WHERE replica = ? AND status = 'running'"
            f" AND id IN ({marks}) RETURNING id",
            (time.time() + self.lease_seconds, self.replica, *job_ids),
        )
        return {r["id"] for r in rows}

    def finish(
        self,
        job_id: str,
        status: str,
        *,
        error: dict[str, Any] | None = None,
        outputs: list[str] | None = None,
        stats: dict[str, Any] | None = None,
        timings: dict[str, Any] | None = None,
        mine: bool = False,
    ) -> bool:
        """Moves a queued or running job to a final status; False when it had one already.

        ``mine``: only while this replica still runs it (a render whose lease was lost and
        whose job another replica took over does not overwrite that replica's result).
        """
        guard = " AND status IN ('queued', 'running')"
        params: list[Any] = [job_id]
        if mine:
            guard = " AND status = 'running' AND replica = ?"
            params.append(self.replica)
        _, changed = self._db.execute(
            "UPDATE jobs SET status = ?, finished_at = ?, error = ?, outputs = ?, stats = ?,"
            " timings = ?, progress = CASE WHEN ? = 'succeeded' THEN 1 ELSE progress END,"
            " lease_until = NULL WHERE id = ?" + guard,
            (
                status,
                time.time(),
                json.dumps(error) if error else None,
                json.dumps(outputs or []),
                json.dumps(stats) if stats else None,
                json.dumps(timings) if timings else None,
                status,
                *params,
            ),
        )
        return changed == 1

    def set_progress(self, job_id: str, progress: float) -> None:
        self._db.execute(
            "UPDATE jobs SET progress = ? WHERE id = ? AND status = 'running' AND replica = ?",
            (progress, job_id, self.replica),
        )

    def set_frame_results(
        self, job_id: str, frame_results: dict[str, Any], progress: float
    ) -> None:
        """Records the finished frames of a running batch of this replica (frame index →
        ``{"outputs", "stats", "timings_ms"}``): a restarted job renders only the others."""
        self._db.execute(
            "UPDATE jobs SET frame_results = ?, progress = ? WHERE id = ? AND status = 'running'"
            " AND replica = ?",
            (json.dumps(frame_results), progress, job_id, self.replica),
        )

    def requeue(self, job_id: str) -> None:
        """A running job of this replica back to queued without counting the attempt (a clean
        shutdown)."""
        self._db.execute(
            "UPDATE jobs SET status = 'queued', progress = 0, started_at = NULL, replica = NULL,"
            f" lease_until = NULL, attempts = {self.dialect.greatest}(attempts - 1, 0)"
            " WHERE id = ? AND status = 'running' AND replica = ?",
            (job_id, self.replica),
        )

    def delete(self, job_id: str) -> bool:
        _, deleted = self._db.execute("DELETE FROM jobs WHERE id = ?", (job_id,))
        shutil.rmtree(self.job_dir(job_id), ignore_errors=True)
        return deleted == 1

    def recover(self, max_attempts: int, *, every: bool | None = None) -> tuple[int, int]:
        """Jobs left ``running`` by a dead process are re-queued (while they have attempts
        left) or failed with a reason. Returns (requeued, failed).

        ``every``: take every running job (a process that owns its database alone, SQLite, at
        start-up); else only those whose lease expired, so a live replica's jobs stay its
        own. Default: every job with SQLite, expired leases with PostgreSQL.
        """
        from service.core.problems import ProblemError

        if every is None:
            every = not self.dialect.shared
        problem = ProblemError(
            500,
            "Interrupted",
            "the service stopped while this job was running, and it had no retries left",
            slug="interrupted",
        ).body()
        if every:
            stale, marker = f" AND replica {self.dialect.distinct} ?", self.replica
        else:
            stale, marker = " AND (lease_until IS NULL OR lease_until < ?)", time.time()
        with self._db.transaction():
            _, requeued = self._db.execute(
                "UPDATE jobs SET status = 'queued', progress = 0, started_at = NULL,"
                " replica = NULL, lease_until = NULL"
                " WHERE status = 'running' AND attempts < ?" + stale,
                (max_attempts, marker),
            )
            _, failed = self._db.execute(
                "UPDATE jobs SET status = 'failed', finished_at = ?, error = ?,"
                " lease_until = NULL WHERE status = 'running'" + stale,
                (time.time(), json.dumps(problem), marker),
            )
        return requeued, failed

    def sweep_orphans(self, grace_s: float = ORPHAN_GRACE_S) -> int:
        """Removes job directories that no job row names (the files of a process killed
        between writing a new job's request and inserting its row, or between deleting a
        row and its files), once unchanged for ``grace_s`` seconds: a job being created by
        this or another replica writes its files a moment before its row. Only names of the
        store's own job ids (32 hex digits) are touched. Returns the directories removed."""
        jobs = self.root / "jobs"
        cutoff = time.time() - grace_s
        stale = []
        with contextlib.suppress(FileNotFoundError):
            for entry in os.scandir(jobs):
                with contextlib.suppress(FileNotFoundError):
                    if (
                        _JOB_ID.fullmatch(entry.name)
                        and entry.is_dir(follow_symlinks=False)
                        and entry.stat(follow_symlinks=False).st_mtime < cutoff
                    ):
                        stale.append(entry.name)
        removed = 0
        for start in range(0, len(stale), 500):
            chunk = stale[start : start + 500]
            marks = ", ".join("?" for _ in chunk)
            rows, _ = self._db.execute(f"SELECT id FROM jobs WHERE id IN ({marks})", tuple(chunk))
            known = {row["id"] for row in rows}
            for job_id in chunk:
                if job_id not in known:
                    shutil.rmtree(jobs / job_id, ignore_errors=True)
                    removed += 1
        return removed

    def expire(self, older_than_s: float) -> int:
        """Deletes finished jobs (and their files) that finished over ``older_than_s`` ago."""
        cutoff = time.time() - older_than_s
        rows, _ = self._db.execute(
            "SELECT id FROM jobs WHERE status IN ('succeeded', 'failed', 'cancelled')"
            " AND finished_at < ?",
            (cutoff,),
        )
        for row in rows:
            self.delete(row["id"])
        return len(rows)

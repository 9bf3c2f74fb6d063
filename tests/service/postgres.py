"""A throwaway PostgreSQL server for the tests: Debian's ``initdb``/``pg_ctl`` in a temporary
folder, listening only on a Unix socket in that folder (no TCP), removed afterwards.

``RENDER_TEST_DATABASE_URL`` points the tests at an existing server instead; each test then
gets its own database on it all the same (``CREATE DATABASE``).
"""

from __future__ import annotations

import contextlib
import glob
import os
import pwd
import shutil
import subprocess
import tempfile
import uuid
from pathlib import Path
from urllib.parse import quote, urlsplit, urlunsplit


def binaries() -> Path | None:
    """The newest ``/usr/lib/postgresql/N/bin`` holding initdb and pg_ctl (None: absent)."""
    found = [
        Path(p).parent
        for p in glob.glob("/usr/lib/postgresql/*/bin/initdb")
        if Path(p).with_name("pg_ctl").exists()
    ]
    return max(found, key=lambda p: int(p.parent.name)) if found else None


class PostgresServer:
    """``initdb`` + ``pg_ctl start`` as the ``postgres`` user when run as root."""

    def __init__(self, bin_dir: Path):
        self.bin_dir = bin_dir
        self.dir = Path(tempfile.mkdtemp(prefix="render-pg-"))
        self.data = self.dir / "data"
        self.port = 5432
        self._as: list[str] = []
        if os.geteuid() == 0:  # initdb refuses root
            user = pwd.getpwnam("postgres")
            os.chown(self.dir, user.pw_uid, user.pw_gid)
            self._as = ["runuser", "-u", "postgres", "--"]

    def _run(self, *args: str) -> None:
        subprocess.run(
            [*self._as, *args], check=True, stdout=subprocess.PIPE, stderr=subprocess.STDOUT
        )

    def start(self) -> PostgresServer:
        initdb = str(self.bin_dir / "initdb")
        self._run(initdb, "-D", str(self.data), "-A", "trust", "-U", "postgres")
        self._pg_ctl("start")
        return self

    def _pg_ctl(self, action: str, *extra: str) -> None:
        options = f"-k {self.dir} -p {self.port} -c listen_addresses='' -c fsync=off"
        log = str(self.dir / "server.log")  # never our pipe: run() would wait for the server
        pg_ctl = str(self.bin_dir / "pg_ctl")
        self._run(pg_ctl, "-D", str(self.data), "-o", options, "-l", log, "-w", *extra, action)

    def restart(self) -> None:
        """A fast restart: every client connection is cut."""
        self._pg_ctl("restart", "-m", "fast")

    @property
    def url(self) -> str:
        return f"postgresql://postgres@/postgres?host={quote(str(self.dir))}&port={self.port}"

    def stop(self) -> None:
        with contextlib.suppress(subprocess.CalledProcessError):
            self._run(str(self.bin_dir / "pg_ctl"), "-D", str(self.data), "-m", "immediate", "stop")
        shutil.rmtree(self.dir, ignore_errors=True)


def with_database(url: str, name: str) -> str:
    """``url`` with its database (the path) replaced by ``name``."""
    parts = urlsplit(url)
    return urlunsplit(parts._replace(path="/" + name))


def new_database(url: str) -> str:
    """Creates a fresh database on the server at ``url``; returns its URL."""
    import psycopg

    name = "render_test_" + uuid.uuid4().hex[:12]
    with psycopg.connect(url, autocommit=True) as conn:
        conn.execute(f'CREATE DATABASE "{name}"')
    return with_database(url, name)

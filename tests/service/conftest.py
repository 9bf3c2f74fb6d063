"""Fixtures that run the real service: uvicorn in a subprocess on a free loopback port with a
temporary data dir, talked to over HTTP (httpx)."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

ROOT = Path(__file__).resolve().parents[2]

TEST_LIMITS = {
    "RENDER_MAX_BODY_BYTES": str(4 * 1024 * 1024),
    "RENDER_MAX_WIDTH": "2048",
    "RENDER_MAX_HEIGHT": "2048",
    "RENDER_MAX_PIXELS": str(1024 * 1024),
    "RENDER_MAX_SAMPLES": "16",
    "RENDER_MAX_TRIANGLES": "200000",
    "RENDER_MAX_TEXTURE_PIXELS": str(256 * 256),
    "RENDER_QUEUE_LENGTH": "8",
    "RENDER_MAX_FRAMES": "64",
    "RENDER_MAX_BATCH_PIXELS": str(4 * 1024 * 1024),
    "RENDER_MAX_COMPARE_VARIANTS": "8",
    "RENDER_MAX_COMPARE_PIXELS": str(4 * 1024 * 1024),
}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class ServiceProcess:
    """``python -m service`` in a subprocess; restartable on the same data dir.

    ``test_limits``: the tests' small limits (TEST_LIMITS) under ``env``; False keeps the
    service's defaults, as deployed (the benchmarks)."""

    def __init__(
        self,
        data_dir: Path,
        env: dict[str, str] | None = None,
        workers: int = 2,
        name: str | None = None,
        test_limits: bool = True,
    ):
        self.data_dir = data_dir
        self.env = {
            **os.environ,
            **(TEST_LIMITS if test_limits else {}),
            "RENDER_DATA_DIR": str(data_dir),
            "RENDER_WORKERS": str(workers),
            "PYTHONPATH": str(ROOT),
            "RENDER_LOG_LEVEL": "WARNING",
            **(env or {}),
        }
        self.proc: subprocess.Popen | None = None
        self.port = 0
        # ``name`` tells apart the logs of replicas sharing one data dir
        self.log_path = data_dir.parent / f"{name or data_dir.name}-service.log"

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def start(self, timeout: float = 60.0) -> ServiceProcess:
        self.spawn()
        try:
            return self.wait_ready(timeout)
        except BaseException:
            if self.proc is not None and self.proc.poll() is None:
                self.stop()  # a service that did not start is not left running (compiling)
            raise

    def spawn(self) -> ServiceProcess:
        """Starts the process without waiting (several can then start side by side)."""
        self.port = free_port()
        with open(self.log_path, "ab") as log:  # the child keeps its own descriptor
            self.proc = subprocess.Popen(
                [sys.executable, "-m", "service", "--host", "127.0.0.1", "--port", str(self.port)],
                cwd=ROOT,
                env=self.env,
                stdout=log,
                stderr=subprocess.STDOUT,
            )
        return self

    def wait_ready(self, timeout: float = 60.0) -> ServiceProcess:
        assert self.proc is not None
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"service exited: {self.log_path.read_text()[-3000:]}")
            try:
                if httpx.get(self.url + "/readyz", timeout=1).status_code == 200:
                    return self
            except httpx.HTTPError:
                pass
            time.sleep(0.1)
        raise RuntimeError("service did not become ready")

    def stop(self, sig: int = signal.SIGTERM) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(20)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        self.proc = None

    def client(self, **kwargs) -> httpx.Client:
        return httpx.Client(base_url=self.url, timeout=kwargs.pop("timeout", 60), **kwargs)

    def log_records(self) -> list[dict]:
        """The JSON lines of this process's log so far."""
        import json

        records = []
        for line in self.log_path.read_text().splitlines():
            try:
                records.append(json.loads(line))
            except ValueError:
                continue
        return records


@pytest.fixture(scope="session")
def service(tmp_path_factory) -> ServiceProcess:
    """One service for the session: 2 workers, the test limits."""
    svc = ServiceProcess(tmp_path_factory.mktemp("svc") / "data").start()
    yield svc
    svc.stop()


@pytest.fixture(scope="session")
def client(service) -> httpx.Client:
    with service.client() as c:
        yield c


def wait_job(client: httpx.Client, job_id: str, timeout: float = 60.0) -> dict:
    """Polls a job until it is finished; returns it."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        job = client.get(f"/v1/jobs/{job_id}").json()
        if job["status"] in ("succeeded", "failed", "cancelled"):
            return job
        time.sleep(0.05)
    raise AssertionError(f"job {job_id} did not finish: {job}")


@pytest.fixture(scope="session")
def postgres_server():
    """The session's throwaway PostgreSQL server started from Debian's binaries (None when
    ``RENDER_TEST_DATABASE_URL`` names one; skipped, saying why, only when they are absent)."""
    from tests.service.postgres import PostgresServer, binaries

    if os.environ.get("RENDER_TEST_DATABASE_URL"):
        yield None
        return
    bin_dir = binaries()
    if bin_dir is None:
        pytest.skip("PostgreSQL binaries (/usr/lib/postgresql/*/bin) absent: `make install`")
    server = PostgresServer(bin_dir).start()
    try:
        yield server
    finally:
        server.stop()


@pytest.fixture(scope="session")
def postgres_url(postgres_server) -> str:
    """The PostgreSQL server of the session: ``RENDER_TEST_DATABASE_URL`` or the throwaway one."""
    return postgres_server.url if postgres_server else os.environ["RENDER_TEST_DATABASE_URL"]


@pytest.fixture
def database_url(postgres_url) -> str:
    """A fresh, empty database on the session's PostgreSQL server."""
    from tests.service.postgres import new_database

    return new_database(postgres_url)

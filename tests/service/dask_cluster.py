"""A real Dask cluster on 127.0.0.1 for the tests: ``dask scheduler`` and ``dask worker
--nthreads 1`` processes (no nanny: a killed worker stays dead, its task goes elsewhere)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from tests.service.conftest import ROOT, free_port

DASK = str(Path(sys.executable).with_name("dask"))


class DaskCluster:
    def __init__(self, log_dir: Path, workers: int = 2):
        self.log_dir = log_dir
        self.port = free_port()
        self.workers = workers
        self.scheduler: subprocess.Popen | None = None
        self.worker_procs: list[subprocess.Popen] = []
        self.env = {**os.environ, "PYTHONPATH": str(ROOT), "RENDER_RENDER_THREADS": "1"}

    @property
    def address(self) -> str:
        return f"tcp://127.0.0.1:{self.port}"

    def _spawn(self, args: list[str], name: str) -> subprocess.Popen:
        log = open(self.log_dir / f"{name}.log", "ab")  # noqa: SIM115 - the child keeps it
        return subprocess.Popen(
            [DASK, *args], cwd=ROOT, env=self.env, stdout=log, stderr=subprocess.STDOUT
        )

    def start_scheduler(self) -> None:
        self.scheduler = self._spawn(
            ["scheduler", "--host", "127.0.0.1", "--port", str(self.port), "--no-dashboard"],
            "scheduler",
        )

    def start_worker(self) -> subprocess.Popen:
        args = ["worker", self.address, "--nthreads", "1", "--no-nanny", "--no-dashboard"]
        args += ["--host", "127.0.0.1", "--preload", "service.workers.dask_preload"]
        proc = self._spawn(args, f"worker-{len(self.worker_procs)}")
        self.worker_procs.append(proc)
        return proc

    def start(self, timeout: float = 60.0) -> DaskCluster:
        self.start_scheduler()
        for _ in range(self.workers):
            self.start_worker()
        self.wait_workers(self.workers, timeout)
        return self

    def client(self):
        from distributed import Client

        return Client(self.address, timeout=30, set_as_default=False)

    def wait_workers(self, count: int, timeout: float = 60.0) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                with self.client() as c:
                    if len(c.scheduler_info(n_workers=-1)["workers"]) >= count:
                        return
            except OSError:
                pass
            time.sleep(0.3)
        raise RuntimeError(f"{count} Dask workers did not join {self.address}")

    def live_workers(self) -> list[subprocess.Popen]:
        return [p for p in self.worker_procs if p.poll() is None]

    def kill_scheduler(self) -> None:
        assert self.scheduler is not None
        self.scheduler.send_signal(signal.SIGKILL)
        self.scheduler.wait(10)

    def stop(self) -> None:
        for proc in [*self.worker_procs, self.scheduler]:
            if proc is not None and proc.poll() is None:
                proc.terminate()
        for proc in [*self.worker_procs, self.scheduler]:
            if proc is not None:
                try:
                    proc.wait(10)
                except subprocess.TimeoutExpired:
                    proc.kill()


def tasks_done(dask_worker=None) -> int:
    """Run on a worker (``Client.run``): the tasks it has executed."""
    return int(getattr(dask_worker.state, "executed_count", 0)) if dask_worker else 0


def worker_pid() -> int:
    """Run on a worker (``Client.run``): its process id."""
    return os.getpid()

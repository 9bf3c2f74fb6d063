"""Faults over HTTP against the real service: a worker SIGKILLed costs only its own task; the
queue wait is in /metrics."""

from __future__ import annotations

import os
import signal
import time

import pytest

from tests.service.conftest import ServiceProcess, wait_job
from tests.service.test_jobs import slow_body, wait_status, worker_pids
from tests.service.test_render import CUBE


@pytest.fixture(scope="module")
def no_retries(tmp_path_factory):
    """Two workers and no rerun of a task whose worker died: a death shows in the job."""
    svc = ServiceProcess(
        tmp_path_factory.mktemp("faults") / "data",
        workers=2,
        env={"RENDER_WORKER_RETRIES": "0"},
    ).start()
    yield svc
    svc.stop()


def test_one_worker_death_costs_only_that_workers_task(no_retries):
    with no_retries.client() as c:
        # 768²: ~10 s of rendering for each of the two workers side by side, killed after ~1 s
        jobs = [c.post("/v1/jobs", json=slow_body(768)).json() for _ in range(2)]
        for job in jobs:
            wait_status(c, job["id"], "running")
        time.sleep(1.0)  # both renders on their workers
        pids = worker_pids(no_retries.proc.pid)
        assert len(pids) == 2
        os.kill(pids[0], signal.SIGKILL)
        ends = [wait_job(c, job["id"], timeout=120) for job in jobs]
        statuses = sorted(end["status"] for end in ends)
        assert statuses == ["failed", "succeeded"], ends  # before: both failed
        failed = next(end for end in ends if end["status"] == "failed")
        assert "died" in failed["error"]["detail"]
        survivors = worker_pids(no_retries.proc.pid)
        assert pids[1] in survivors and pids[0] not in survivors and len(survivors) == 2
        r = c.post("/v1/render", json={"scene": CUBE, "settings": {"width": 32, "height": 32}})
        assert r.status_code == 200


def test_queue_wait_is_in_the_metrics(no_retries):
    with no_retries.client() as c:
        job = c.post("/v1/jobs", json={"scene": CUBE, "settings": {"width": 32}}).json()
        assert wait_job(c, job["id"])["status"] == "succeeded"
        r = c.post("/v1/render", json={"scene": CUBE, "settings": {"width": 32, "height": 32}})
        assert r.status_code == 200
        metrics = c.get("/metrics").text
        for kind in ("job", "render"):
            assert f'render_queue_wait_seconds_count{{kind="{kind}"}}' in metrics

"""The data disk full or read-only, for real: a small tmpfs mounted as the data dir (the tests
run as root here; without the right to mount they are skipped, saying why)."""

from __future__ import annotations

import os
import subprocess
import time
from pathlib import Path

import pytest

from tests.service.conftest import ServiceProcess, wait_job
from tests.service.test_jobs import slow_body, wait_status
from tests.service.test_render import CUBE


@pytest.fixture
def small_disk(tmp_path):
    """A 24 MiB tmpfs (a real ENOSPC when full), unmounted afterwards."""
    mnt = tmp_path / "mnt"
    mnt.mkdir()
    done = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=24m", "tmpfs", str(mnt)], capture_output=True
    )
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {done.stderr.decode().strip()}")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


def fill(directory: Path) -> Path:
    """Writes a file until the disk refuses (ENOSPC); returns it."""
    filler = directory / "filler"
    fd = os.open(filler, os.O_WRONLY | os.O_CREAT | os.O_TRUNC)
    try:
        for size in (1 << 16, 4096, 512, 1):
            try:
                while True:
                    os.write(fd, b"\0" * size)
            except OSError:
                pass
    finally:
        os.close(fd)
    return filler


def met_full_disk(client, job_id: str, timeout: float = 180.0) -> None:
    """Waits until the job's outputs were refused by the disk (or the job ended)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if 'render_disk_full_total{what="output"}' in client.get("/metrics").text:
            return
        if client.get(f"/v1/jobs/{job_id}").json()["status"] != "running":
            return
        time.sleep(0.2)
    raise AssertionError("the job never met the full disk")


def test_a_full_disk_fails_the_running_job_and_refuses_new_ones_with_503(small_disk):
    svc = ServiceProcess(small_disk / "data", workers=1).start()
    try:
        with svc.client() as c:
            settings = {"width": 1024, "height": 1024, "samples": 16}
            body = slow_body(1024)
            body["settings"] = {**settings, "outputs": ["color.png", "image.exr", "depth.exr"]}
            job = c.post("/v1/jobs", json=body).json()
            wait_status(c, job["id"], "running")
            filler = fill(small_disk)
            refused = c.post("/v1/jobs", json={"scene": CUBE})
            assert refused.status_code == 503, refused.text
            assert refused.headers["content-type"].startswith("application/problem+json")
            assert int(refused.headers["Retry-After"]) >= 1
            problem = refused.json()
            assert problem["type"].endswith(":disk-full") and "disk" in problem["detail"]
            met_full_disk(c, job["id"])  # the render ended and its outputs met the full disk
            filler.unlink()  # room again: no restart
            failed = wait_job(c, job["id"], timeout=60)
            assert failed["status"] == "failed", failed
            assert failed["error"]["type"].endswith(":disk-full"), failed
            assert not list((svc.data_dir / "jobs" / job["id"]).rglob(".*.tmp"))
            again = c.post("/v1/jobs", json={"scene": CUBE, "settings": {"width": 32}})
            assert again.status_code == 202, again.text
            assert wait_job(c, again.json()["id"])["status"] == "succeeded"
            metrics = c.get("/metrics").text
            assert 'render_disk_full_total{what="request"}' in metrics
            assert 'status="500"' not in metrics
    finally:
        svc.stop()


def test_a_read_only_data_dir_at_start_says_so(small_disk):
    data = small_disk  # the log goes beside it, off the read-only mount
    subprocess.run(["mount", "-o", "remount,ro", str(small_disk)], check=True)
    svc = ServiceProcess(data, workers=1)
    with pytest.raises(RuntimeError) as failed:
        svc.start(timeout=60)
    assert "read-only" in str(failed.value) and str(data) in str(failed.value)
    assert svc.proc is not None and svc.proc.wait(10) != 0
    assert os.path.ismount(small_disk)

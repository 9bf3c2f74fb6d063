"""A frame over ``RENDER_TILE_SPLIT_PIXELS`` is split into tiles of rows rendered by the workers
side by side, then stitched: over HTTP, every output's bytes equal the one-task render's (the
session's service, which never splits these small frames), for synchronous renders and jobs;
a cancel stops every tile, a killed worker costs only its tile, the time limit holds.
"""

from __future__ import annotations

import os
import signal
import time

import pytest

from tests.service.conftest import ServiceProcess, wait_job
from tests.service.test_jobs import slow_body, wait_status, worker_pids
from tests.service.test_render import _mixed_parts
from tests.test_tiles import ORTHO, SCENE_DOC, TEXTURE

ALL_OUTPUTS = ["color.png", "image.exr", "depth.exr", "depth.png", "label.png", "normal.exr"]
SPLIT = {"RENDER_TILE_SPLIT_PIXELS": "1000", "RENDER_TILES": "3"}
"""Frames over 1000 pixels split in 3 tiles (on 2 workers: the third goes to the first worker
that is free)."""

VARIANTS = {
    "textured": {},
    "shadows": {"shadows": True},
    "supersampled": {"samples": 4},
    "wireframe": {"shading": "wireframe", "wireframe": {"line_width": 2}},
    "painter": {"visibility": "painter"},
    "orthographic": {"camera": ORTHO},
    "environment": {"environment": TEXTURE, "background": "environment"},
}


@pytest.fixture(scope="module")
def tiled(tmp_path_factory):
    svc = ServiceProcess(tmp_path_factory.mktemp("tiled") / "data", env=SPLIT).start()
    yield svc
    svc.stop()


def outputs_of(client, settings: dict) -> tuple[dict[str, bytes], str]:
    """Every output of a synchronous render, by name, and the X-Render-Tiles header."""
    body = {"scene": SCENE_DOC, "settings": {**settings, "outputs": ALL_OUTPUTS}}
    r = client.post("/v1/render", json=body)
    assert r.status_code == 200, r.text
    parts = _mixed_parts(r)
    assert [name for name, _, _ in parts] == ALL_OUTPUTS
    return {name: data for name, _, data in parts}, r.headers["x-render-tiles"]


@pytest.mark.parametrize("variant", list(VARIANTS))
def test_a_split_render_is_the_one_task_render_byte_for_byte(client, tiled, variant):
    settings = {"width": 64, "height": 50, **VARIANTS[variant]}
    whole, whole_tiles = outputs_of(client, settings)
    with tiled.client() as c:
        split, split_tiles = outputs_of(c, settings)
    assert (whole_tiles, split_tiles) == ("1", "3")
    for name in ALL_OUTPUTS:
        assert split[name] == whole[name], name


def test_a_split_job_writes_the_one_task_outputs(client, tiled):
    settings = {"width": 70, "height": 45, "samples": 4, "shadows": True}
    whole, _ = outputs_of(client, settings)
    with tiled.client() as c:
        body = {"scene": SCENE_DOC, "settings": {**settings, "outputs": ALL_OUTPUTS}}
        job = wait_job(c, c.post("/v1/jobs", json=body).json()["id"])
        assert job["status"] == "succeeded", job
        assert job["stats"]["tiles"] == 3 and job["stats"]["pixels"] == 70 * 45
        for name in ALL_OUTPUTS:
            assert c.get(f"/v1/jobs/{job['id']}/outputs/{name}").content == whole[name], name


def test_a_frame_under_the_threshold_renders_whole(tiled):
    with tiled.client() as c:
        body = {"scene": SCENE_DOC, "settings": {"width": 40, "height": 25}}  # 1000 pixels
        r = c.post("/v1/render", json=body)
        assert r.status_code == 200 and r.headers["x-render-tiles"] == "1"


def test_limits_are_checked_once_for_the_whole_frame(tiled):
    """2048 × 1024 is over the test limit of 1M pixels: refused before any tile starts."""
    with tiled.client() as c:
        body = {"scene": SCENE_DOC, "settings": {"width": 2048, "height": 1024}}
        r = c.post("/v1/render", json=body)
        assert r.status_code == 413, r.text
        assert "pixels" in r.text


def test_cancelling_a_split_job_stops_every_tile(tiled):
    with tiled.client() as c:
        slow = c.post("/v1/jobs", json=slow_body(1024)).json()
        wait_status(c, slow["id"], "running")
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:  # progress: the mean of the tiles'
            live = c.get(f"/v1/jobs/{slow['id']}").json()
            if live["progress"] > 0:
                break
            time.sleep(0.1)
        assert 0.0 < live["progress"] < 0.9, live
        assert c.post(f"/v1/jobs/{slow['id']}/cancel").json()["status"] == "cancelled"
        t0 = time.monotonic()
        # both workers free within a band: a 2-tile-wide render gets both at once
        r = c.post("/v1/render", json={"scene": SCENE_DOC, "settings": {"width": 64, "height": 50}})
        assert r.status_code == 200 and r.headers["x-render-tiles"] == "3"
        assert time.monotonic() - t0 < 6.0


def test_a_killed_worker_reruns_only_its_tile(client, tiled):
    # Shaded by 16 lights, each of the 3 tiles takes over a second even on an idle machine, so
    # the worker killed 0.3 s after the job starts is still on its first tile.
    body = slow_body(512, lights=16)
    body["settings"]["outputs"] = ["color.png", "depth.exr"]
    whole = client.post("/v1/render", json=body)
    assert whole.status_code == 200
    with tiled.client() as c:
        job = c.post("/v1/jobs", json=body).json()
        wait_status(c, job["id"], "running")
        time.sleep(0.3)  # both workers on their tiles
        pids = sorted(worker_pids(tiled.proc.pid))
        assert len(pids) == 2
        os.kill(pids[0], signal.SIGKILL)
        job = wait_job(c, job["id"], timeout=120)
        assert job["status"] == "succeeded", job
        assert job["stats"]["tiles"] == 3
        for name, _, part in _mixed_parts(whole):
            assert c.get(f"/v1/jobs/{job['id']}/outputs/{name}").content == part, name
        survivors = worker_pids(tiled.proc.pid)
        assert pids[1] in survivors and pids[0] not in survivors  # the other worker lived on
    retried = [r for r in tiled.log_records() if "retrying the render" in r.get("msg", "")]
    # the killed worker's tile ran again, never the tile of the worker that lived (the third
    # tile waits in the service for a free worker, never in a worker's line)
    assert len(retried) == 1, retried


@pytest.fixture(scope="module")
def tiled_limited(tmp_path_factory):
    env = {**SPLIT, "RENDER_RENDER_SECONDS": "0.3"}
    svc = ServiceProcess(tmp_path_factory.mktemp("tiled-limited") / "data", env=env).start()
    yield svc
    svc.stop()


def test_the_time_limit_holds_for_split_renders(tiled_limited):
    with tiled_limited.client() as c:
        t0 = time.monotonic()
        r = c.post("/v1/render", json=slow_body(1024))
        assert r.status_code == 504, r.text
        assert r.headers["content-type"].startswith("application/problem+json")
        assert time.monotonic() - t0 < 10
        job = wait_job(c, c.post("/v1/jobs", json=slow_body(1024)).json()["id"])
        assert job["status"] == "failed" and job["error"]["status"] == 504


def test_the_pool_default_tiles_per_worker_is_the_renderers():
    from renderer.tiles import TILES_PER_WORKER
    from service.workers import pool

    assert pool.TILES_PER_WORKER == TILES_PER_WORKER

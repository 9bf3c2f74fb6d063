"""Cancelling while the scene loads (issue 10): a job cancelled, or a synchronous render whose
client hangs up, during a long load frees its one worker for the next request, and the
service's log says the loader noticed (stage ``load``), not the render after it.

The slow scene is real: a glTF of 20 000 meshes, one triangle each, which the loader reads
primitive by primitive (seconds of work; it polls the cancel flag before each primitive)."""

from __future__ import annotations

import base64
import time

import httpx
import numpy as np
import pytest

from tests.service.conftest import ServiceProcess, wait_job
from tests.service.test_jobs import wait_status
from tests.service.test_render import CUBE

MESHES = 20_000


def many_meshes(n: int = MESHES) -> dict:
    """A ``{"gltf": ...}`` scene of ``n`` meshes of one triangle each, one node each."""
    blob = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32).tobytes()
    blob += np.array([0, 1, 2, 0], np.uint16).tobytes()
    uri = "data:application/octet-stream;base64," + base64.b64encode(blob).decode()
    return {
        "gltf": {
            "asset": {"version": "2.0"},
            "buffers": [{"byteLength": len(blob), "uri": uri}],
            "bufferViews": [
                {"buffer": 0, "byteLength": 36},
                {"buffer": 0, "byteOffset": 36, "byteLength": 6},
            ],
            "accessors": [
                {
                    "bufferView": 0,
                    "componentType": 5126,
                    "count": 3,
                    "type": "VEC3",
                    "min": [0, 0, 0],
                    "max": [1, 1, 0],
                },
                {"bufferView": 1, "componentType": 5123, "count": 3, "type": "SCALAR"},
            ],
            "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "indices": 1}]}] * n,
            "nodes": [{"mesh": i, "translation": [i % 100, i // 100, 0]} for i in range(n)],
            "scenes": [{"nodes": list(range(n))}],
        }
    }


@pytest.fixture(scope="module")
def single(tmp_path_factory):
    """One worker: the next request runs only once the cancelled one has let it go."""
    svc = ServiceProcess(
        tmp_path_factory.mktemp("loading") / "data", workers=1, env={"RENDER_LOG_LEVEL": "INFO"}
    ).start()
    yield svc
    svc.stop()


def _cancelled_in(service: ServiceProcess, message: str, job_id: str | None = None) -> list:
    return [
        r.get("stage")
        for r in service.log_records()
        if r.get("msg") == message and (job_id is None or r.get("job_id") == job_id)
    ]


def test_a_job_cancelled_while_loading_frees_its_worker(single):
    with single.client() as c:
        slow = c.post("/v1/jobs", json={"scene": many_meshes()})
        assert slow.status_code == 202, slow.text
        slow = slow.json()
        wait_status(c, slow["id"], "running")
        assert c.post(f"/v1/jobs/{slow['id']}/cancel").json()["status"] == "cancelled"
        quick = c.post("/v1/jobs", json={"scene": CUBE, "settings": {"width": 16, "height": 16}})
        # generous: the worker is free within a primitive of the cancel, not after the load
        assert wait_job(c, quick.json()["id"], timeout=60)["status"] == "succeeded"
        assert c.get(f"/v1/jobs/{slow['id']}").json()["status"] == "cancelled"
    deadline = time.monotonic() + 10
    while not (stages := _cancelled_in(single, "job cancelled", slow["id"])):
        assert time.monotonic() < deadline, "the cancelled job was never logged"
        time.sleep(0.1)
    assert stages == ["load"]


def test_a_client_hanging_up_while_its_scene_loads_frees_the_worker(single):
    with single.client() as c:
        before = len(_cancelled_in(single, "render cancelled: the client went away"))
        with pytest.raises(httpx.ReadTimeout):  # seconds of loading; the client leaves at 1 s
            c.post("/v1/render", json={"scene": many_meshes()}, timeout=1.0)
        body = {"scene": CUBE, "settings": {"width": 16, "height": 16}}
        deadline = time.monotonic() + 60
        while (r := c.post("/v1/render", json=body)).status_code == 429:
            assert time.monotonic() < deadline, "the worker was never freed"
            time.sleep(0.1)
        assert r.status_code == 200, r.text
    deadline = time.monotonic() + 10
    while len(stages := _cancelled_in(single, "render cancelled: the client went away")) == before:
        assert time.monotonic() < deadline, "the hang-up was never logged"
        time.sleep(0.1)
    assert stages[before:] == ["load"]

"""Batch jobs over HTTP (README "Batches"): a turntable whose every frame is predicted (a cube
with one colour per face, unlit), the same bytes as single renders with the same camera, a
``frames`` list, the zip of every output, progress counted in frames, cancel, bad entries and
the batch limits, the raw and multipart forms, a restart that resumes a half-done batch."""

from __future__ import annotations

import io
import json
import math
import os
import signal
import time
import zipfile
import zlib

import pytest

from tests.helpers import CUBE_FACES, FACE_COLOURS
from tests.service.conftest import ServiceProcess, wait_job
from tests.service.images import exr, png
from tests.service.scenes import glb_bytes, gltf_document, quad
from tests.service.test_jobs import slow_body, worker_pids

SIZE = 32
BASE = {"width": SIZE, "height": SIZE, "shading": "unlit", "outputs": ["color.png", "depth.exr"]}


def centre_rgba(data: bytes) -> tuple[int, ...]:
    return tuple(int(v) for v in png(data)[SIZE // 2, SIZE // 2])


def expected_rgba(index: int) -> tuple[int, ...]:
    return (*(round(255 * c) for c in FACE_COLOURS[index]), 255)


def test_turntable_frames_see_the_faces_one_by_one(client):
    """Frame k of a 4-frame turntable about +Y at elevation 0 around the look-at camera at
    (0, 0, 4): the eye at 4·(sin 90k°, 0, cos 90k°), facing the cube's k-th side face, 3.5 m
    away at the centre pixel; each frame's bytes are a single render's from that eye."""
    settings = {
        **BASE,
        "camera": {"eye": [0, 0, 4], "target": [0, 0, 0]},
        "turntable": {"frames": 4, "elevation_deg": 0},
    }
    r = client.post("/v1/jobs", json={"scene": CUBE_FACES, "settings": settings})
    assert r.status_code == 202, r.text
    created = r.json()
    assert created["frames_total"] == 4 and created["frames_done"] == 0
    seen = []
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        job = client.get(f"/v1/jobs/{created['id']}").json()
        seen.append((job["frames_done"], job["progress"]))
        if job["status"] in ("succeeded", "failed", "cancelled"):
            break
        time.sleep(0.02)
    assert job["status"] == "succeeded", job
    assert [d for d, _ in seen] == sorted(d for d, _ in seen)  # monotone
    assert [p for _, p in seen] == sorted(p for _, p in seen)
    assert job["frames_done"] == 4 and job["progress"] == 1.0
    names = [f"frames/{k:04d}/{n}" for k in range(4) for n in ("color.png", "depth.exr")]
    assert list(job["outputs"]) == names
    assert job["stats"]["pixels"] == 4 * SIZE * SIZE and job["stats"]["frames"] == 4
    for k in range(4):
        color = client.get(job["outputs"][f"frames/{k:04d}/color.png"])
        assert color.status_code == 200 and color.headers["content-type"] == "image/png"
        assert centre_rgba(color.content) == expected_rgba(k)
        depth = exr(client.get(job["outputs"][f"frames/{k:04d}/depth.exr"]).content)["Z"]
        assert depth[SIZE // 2, SIZE // 2] == pytest.approx(3.5, abs=1e-4)
        az = math.radians(90 * k)
        eye = [round(4 * math.sin(az)), 0, round(4 * math.cos(az))]
        camera = {"eye": eye, "target": [0, 0, 0], "up": [0, 1, 0]}
        single = {**BASE, "camera": camera, "outputs": ["color.png"]}
        alone = client.post("/v1/render", json={"scene": CUBE_FACES, "settings": single})
        assert alone.status_code == 200
        assert alone.content == color.content  # the same bytes as a single render


def test_auto_turntable_orbits_at_the_framing_distance(client):
    """Automatic framing's distance d = r / sin(yfov / 2) · (1 + margin), r = √3 / 2 the
    cube's bounding sphere: the centre pixel is d − 0.5 away; frames 0..3 at azimuths 0, 90,
    180, 270 about +Y see the +Z, +X, -Z, -X faces."""
    settings = {**BASE, "turntable": {"frames": 4, "elevation_deg": 0}}
    job = wait_job(
        client,
        client.post("/v1/jobs", json={"scene": CUBE_FACES, "settings": settings}).json()["id"],
    )
    assert job["status"] == "succeeded", job
    distance = (math.sqrt(3) / 2) / math.sin(math.radians(45) / 2) * 1.05
    for k in range(4):
        depth = exr(client.get(job["outputs"][f"frames/{k:04d}/depth.exr"]).content)["Z"]
        assert depth[SIZE // 2, SIZE // 2] == pytest.approx(distance - 0.5, rel=1e-5)
        color = client.get(job["outputs"][f"frames/{k:04d}/color.png"]).content
        assert centre_rgba(color) == expected_rgba(k)


def test_turntable_about_x_sees_top_and_bottom(client):
    """About +X, azimuth 0 is from +Y and 90° from +Z: frames 0..3 see the +Y, +Z, -Y, -Z
    faces."""
    settings = {
        **BASE,
        "camera": {"eye": [0, 0, 4], "target": [0, 0, 0]},
        "turntable": {"frames": 4, "axis": "x", "elevation_deg": 0},
    }
    job = wait_job(
        client,
        client.post("/v1/jobs", json={"scene": CUBE_FACES, "settings": settings}).json()["id"],
    )
    assert job["status"] == "succeeded", job
    for k, face_index in enumerate((4, 0, 5, 2)):
        color = client.get(job["outputs"][f"frames/{k:04d}/color.png"]).content
        assert centre_rgba(color) == expected_rgba(face_index)


def test_frames_list_and_the_zip_of_every_output(client):
    """Two ``frames`` entries deep-merged over the settings (only the camera's eye changes:
    target and the rest stay); the zip holds every output under its name, byte for byte."""
    settings = {
        **BASE,
        "camera": {"eye": [0, 0, 4], "target": [0, 0, 0]},
        "frames": [{"camera": {"eye": [4, 0, 0]}}, {"camera": {"eye": [0, 0, -4]}, "width": 16}],
    }
    job = wait_job(
        client,
        client.post("/v1/jobs", json={"scene": CUBE_FACES, "settings": settings}).json()["id"],
    )
    assert job["status"] == "succeeded", job
    assert job["frames_total"] == 2 and job["stats"]["pixels"] == SIZE * SIZE + 16 * SIZE
    first = client.get(job["outputs"]["frames/0000/color.png"]).content
    second = client.get(job["outputs"]["frames/0001/color.png"]).content
    assert centre_rgba(first) == expected_rgba(1)
    assert png(second).shape == (SIZE, 16, 4)
    assert tuple(png(second)[SIZE // 2, 8]) == expected_rgba(2)
    r = client.get(f"/v1/jobs/{job['id']}/outputs.zip")
    assert r.status_code == 200 and r.headers["content-type"] == "application/zip"
    archive = zipfile.ZipFile(io.BytesIO(r.content))
    assert archive.testzip() is None
    assert archive.namelist() == list(job["outputs"])
    for info in archive.infolist():
        download = client.get(job["outputs"][info.filename]).content
        assert zlib.crc32(download) == info.CRC and info.file_size == len(download)
        assert archive.read(info.filename) == download
    unfinished = client.post("/v1/jobs", json=slow_body(256)).json()
    assert client.get(f"/v1/jobs/{unfinished['id']}/outputs.zip").status_code == 409
    client.post(f"/v1/jobs/{unfinished['id']}/cancel")
    missing = client.get(f"/v1/jobs/{job['id']}/outputs/frames/0009/color.png")
    assert missing.status_code == 404


def test_a_single_job_zip_and_its_frame_counts(client):
    job = wait_job(
        client, client.post("/v1/jobs", json={"scene": CUBE_FACES, "settings": BASE}).json()["id"]
    )
    assert job["frames_total"] == 1 and job["frames_done"] == 1
    archive = zipfile.ZipFile(io.BytesIO(client.get(f"/v1/jobs/{job['id']}/outputs.zip").content))
    assert archive.namelist() == ["color.png", "depth.exr"]


@pytest.mark.parametrize(
    ("settings", "status", "loc"),
    [
        (
            {"frames": [{}, {}, {}, {"camera": {"eye": "x"}}]},
            422,
            ["settings", "frames", 3, "camera", "eye"],
        ),
        ({"frames": [{"width": -1}]}, 422, ["settings", "frames", 0, "width"]),
        ({"frames": [{"outputs": ["color.png"]}]}, 422, ["settings", "frames", 0, "outputs"]),
        ({"frames": [7]}, 422, ["settings", "frames", 0]),
        ({"frames": []}, 422, ["settings", "frames"]),
        ({"turntable": {"frames": 0}}, 422, ["settings", "turntable", "frames"]),
        ({"turntable": {"frames": 2, "axis": "w"}}, 422, ["settings", "turntable", "axis"]),
        (
            {"turntable": {"frames": 2, "elevation_deg": 90}},
            422,
            ["settings", "turntable", "elevation_deg"],
        ),
        (
            {"turntable": {"frames": 2}, "camera": {"gltf_camera": 0}},
            422,
            ["settings", "camera", "gltf_camera"],
        ),
        ({"turntable": {"frames": 65}}, 413, ["settings", "turntable", "frames"]),
        ({"frames": [{}] * 65}, 413, ["settings", "frames"]),
        (
            {"turntable": {"frames": 5}, "width": 1024, "height": 1024},
            413,
            ["settings", "turntable"],
        ),
        ({"frames": [{"width": 4096}]}, 413, ["settings", "frames", 0, "width"]),
    ],
)
def test_bad_batches_are_refused_naming_the_place(client, settings, status, loc):
    r = client.post("/v1/jobs", json={"scene": CUBE_FACES, "settings": settings})
    assert r.status_code == status, r.text
    problem = r.json()
    assert r.headers["content-type"] == "application/problem+json"
    assert problem["errors"][0]["loc"] == loc, problem
    if status == 413:
        assert (
            "max_frames" in problem["detail"]
            or "max_batch_pixels" in problem["detail"]
            or ("4096" in problem["detail"])
        )


def test_a_batch_is_not_a_single_render(client):
    settings = {"turntable": {"frames": 2}}
    r = client.post("/v1/render", json={"scene": CUBE_FACES, "settings": settings})
    assert r.status_code == 422
    assert r.json()["errors"][0]["loc"] == ["settings", "turntable"]


def test_turntable_from_a_raw_glb_and_frames_from_multipart(client):
    red = quad(0.0, 0.5)
    doc, blob = gltf_document([(*red, [1.0, 0.0, 0.0, 1.0])], uri_mode="glb")
    body = glb_bytes(doc, blob)
    r = client.post(
        "/v1/jobs?turntable=2&turntable_elevation_deg=0&width=16&height=16&outputs=depth.exr",
        content=body,
        headers={"content-type": "model/gltf-binary"},
    )
    assert r.status_code == 202, r.text
    job = wait_job(client, r.json()["id"])
    assert job["status"] == "succeeded", job
    assert list(job["outputs"]) == ["frames/0000/depth.exr", "frames/0001/depth.exr"]
    assert job["settings"]["turntable"] == {"frames": 2, "axis": "y", "elevation_deg": 0.0}
    bad = client.post(
        "/v1/jobs?turntable=two", content=body, headers={"content-type": "model/gltf-binary"}
    )
    assert bad.status_code == 422 and bad.json()["errors"][0]["loc"] == [
        "settings",
        "turntable",
        "frames",
    ]
    settings = {
        **BASE,
        "camera": {"eye": [0, 0, 4]},
        "frames": [{}, {"camera": {"eye": [-4, 0, 0]}}],
    }
    files = {"scene": ("cube.json", json.dumps(CUBE_FACES).encode(), "application/json")}
    r = client.post("/v1/jobs", files=files, data={"settings": json.dumps(settings)})
    assert r.status_code == 202, r.text
    job = wait_job(client, r.json()["id"])
    assert centre_rgba(
        client.get(job["outputs"]["frames/0001/color.png"]).content
    ) == expected_rgba(3)
    bad_settings = {"frames": [{"camera": {"eye": [0, 0]}}]}
    r = client.post("/v1/jobs", files=files, data={"settings": json.dumps(bad_settings)})
    assert r.status_code == 422 and r.json()["errors"][0]["loc"] == [
        "settings",
        "frames",
        0,
        "camera",
        "eye",
    ]


def test_a_gltf_cameras_clip_distances_survive_the_job_boundary(client):
    """``camera: {"gltf_camera": 0}`` keeps the glTF camera's own znear (3 m here): the quad
    2 m away is clipped. Settings crossing to the worker as a full dump made every field
    "given" and replaced it by the default 0.01, drawing the quad."""
    doc, _ = gltf_document([(*quad(-2.0, 0.5), [1.0, 0.0, 0.0, 1.0])])
    doc["cameras"][0]["perspective"]["znear"] = 3.0
    settings = {"width": 16, "height": 16, "camera": {"gltf_camera": 0}, "outputs": ["color.png"]}
    job = wait_job(
        client,
        client.post("/v1/jobs", json={"scene": {"gltf": doc}, "settings": settings}).json()["id"],
    )
    assert job["status"] == "succeeded", job
    assert png(client.get(job["outputs"]["color.png"]).content)[8, 8, 3] == 0  # clipped
    doc["cameras"][0]["perspective"]["znear"] = 1.0
    job = wait_job(
        client,
        client.post("/v1/jobs", json={"scene": {"gltf": doc}, "settings": settings}).json()["id"],
    )
    assert tuple(png(client.get(job["outputs"]["color.png"]).content)[8, 8]) == (255, 0, 0, 255)


def slow_turntable(frames: int, size: int = 96) -> dict:
    body = slow_body(size, lights=4)
    body["settings"]["turntable"] = {"frames": frames}
    return body


def test_cancel_mid_batch_stops_the_remaining_frames(client):
    job = client.post("/v1/jobs", json=slow_turntable(40)).json()
    deadline = time.monotonic() + 60
    while client.get(f"/v1/jobs/{job['id']}").json()["frames_done"] < 1:
        assert time.monotonic() < deadline
        time.sleep(0.05)
    cancelled = client.post(f"/v1/jobs/{job['id']}/cancel").json()
    assert cancelled["status"] == "cancelled"
    time.sleep(1.5)
    after = client.get(f"/v1/jobs/{job['id']}").json()
    assert after["status"] == "cancelled" and after["frames_done"] < 40
    assert client.get(f"/v1/jobs/{job['id']}/outputs.zip").status_code == 409
    # the workers are free again: a small job runs at once
    quick = wait_job(
        client,
        client.post("/v1/jobs", json={"scene": CUBE_FACES, "settings": BASE}).json()["id"],
        30,
    )
    assert quick["status"] == "succeeded"


def test_a_worker_crash_and_a_restart_redo_no_finished_frame(tmp_path):
    """A batch on one worker: its worker is SIGKILLed mid-frame (that frame alone runs again),
    then the service itself with frames done; after the restart the batch finishes without
    rendering the finished frames again (their files are the same files, untouched)."""
    n_frames = 16
    svc = ServiceProcess(tmp_path / "data", workers=1).start()
    outputs = svc.data_dir / "jobs"

    def finished_frames(job_id: str) -> dict:
        files = (outputs / job_id / "outputs" / "frames").glob("*/color.png")
        return {p: p.stat().st_mtime_ns for p in files}

    def wait_frames(c, job_id: str, count: int) -> None:
        deadline = time.monotonic() + 90
        while c.get(f"/v1/jobs/{job_id}").json()["frames_done"] < count:
            assert time.monotonic() < deadline
            time.sleep(0.05)

    try:
        with svc.client() as c:
            # 16 frames of 256²: the scene is loaded and prepared once per worker (its scene
            # cache), so each frame is only its render (about 0.1 s): enough frames are left
            # when the service is killed below
            job = c.post("/v1/jobs", json=slow_turntable(n_frames, size=256)).json()
            wait_frames(c, job["id"], 1)
            before_crash = finished_frames(job["id"])
            time.sleep(0.2)  # into the next frame
            for pid in worker_pids(svc.proc.pid):
                os.kill(pid, signal.SIGKILL)
            wait_frames(c, job["id"], 3)
            assert c.get(f"/v1/jobs/{job['id']}").json()["status"] == "running"
        finished = finished_frames(job["id"])
        for path, mtime in before_crash.items():
            assert finished[path] == mtime
        svc.stop(signal.SIGKILL)
        svc.start()
        with svc.client() as c:
            resumed = c.get(f"/v1/jobs/{job['id']}").json()
            assert resumed["frames_done"] >= 3 and resumed["status"] in ("queued", "running")
            done = wait_job(c, job["id"], timeout=120)
            assert done["status"] == "succeeded" and done["frames_done"] == n_frames
            assert len(done["outputs"]) == n_frames
            for path, mtime in finished.items():
                assert path.stat().st_mtime_ns == mtime  # not rendered again
    finally:
        svc.stop()

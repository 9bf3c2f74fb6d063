"""Compressed and animated glTF files over the real service (uvicorn on loopback)."""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np
from PIL import Image

ROOT = Path(__file__).resolve().parents[2]


def _alpha(png: bytes) -> np.ndarray:
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGBA"))[..., 3]


def test_draco_upload_covers_what_the_original_covers(client) -> None:
    settings = json.dumps({"width": 64, "height": 64, "outputs": ["color.png"]})
    original = client.post(
        "/v1/render",
        files={"scene": ("s.glb", (ROOT / "examples/small_scene.glb").read_bytes())},
        data={"settings": settings},
    )
    draco = client.post(
        "/v1/render",
        files={
            "scene": (
                "d.glb",
                (ROOT / "tests/fixtures/compressed/small_scene_draco.glb").read_bytes(),
            )
        },
        data={"settings": settings},
    )
    assert original.status_code == 200 and draco.status_code == 200, draco.text
    np.testing.assert_array_equal(_alpha(original.content) > 0, _alpha(draco.content) > 0)


def test_animation_time_moves_the_arm(client) -> None:
    # examples/arm.gltf bends its upper half 90° towards −x over 2 s: with a fixed camera the
    # bent arm covers pixels left of the straight bar that the rest pose leaves empty
    camera = {"eye": [0, 1, 6], "target": [0, 1, 0]}
    covered = {}
    for t in (0.0, 2.0):
        settings = {
            "width": 64,
            "height": 64,
            "camera": camera,
            "animation": {"name": "bend", "time_s": t},
        }
        response = client.post(
            "/v1/render",
            files={"scene": ("arm.gltf", (ROOT / "examples/arm.gltf").read_bytes())},
            data={"settings": json.dumps(settings)},
        )
        assert response.status_code == 200, response.text
        covered[t] = _alpha(response.content) > 0
    left = slice(0, 24)  # the bar's 0.4 width at distance 6 spans the middle columns
    assert not covered[0.0][:, left].any()
    assert covered[2.0][:, left].any()


def test_unknown_animation_and_corrupt_draco_are_problems(client) -> None:
    response = client.post(
        "/v1/render",
        files={"scene": ("arm.gltf", (ROOT / "examples/arm.gltf").read_bytes())},
        data={"settings": json.dumps({"width": 32, "height": 32, "animation": {"name": "x"}})},
    )
    assert response.status_code == 422
    assert response.headers["content-type"].startswith("application/problem+json")
    assert response.json()["errors"][0]["loc"] == ["settings", "animation", "name"]
    blob = bytearray((ROOT / "tests/fixtures/compressed/small_scene_draco.glb").read_bytes())
    doc_length = int.from_bytes(blob[12:16], "little")
    doc = json.loads(blob[20 : 20 + doc_length])
    ext = doc["meshes"][0]["primitives"][0]["extensions"]["KHR_draco_mesh_compression"]
    view = doc["bufferViews"][ext["bufferView"]]
    start = 20 + doc_length + 8 + view.get("byteOffset", 0)  # in the BIN chunk
    blob[start : start + view["byteLength"]] = b"\xff" * view["byteLength"]
    response = client.post("/v1/render", files={"scene": ("d.glb", bytes(blob))})
    assert response.status_code == 422, response.text
    loc = response.json()["errors"][0]["loc"]
    assert loc == [
        "scene",
        "gltf",
        "meshes",
        0,
        "primitives",
        0,
        "extensions",
        "KHR_draco_mesh_compression",
    ], loc


def test_ktx2_texture_renders_and_a_damaged_one_is_a_problem_naming_the_image(client) -> None:
    fixtures = ROOT / "tests/fixtures/ktx2"
    settings = json.dumps({"width": 32, "height": 32, "outputs": ["color.png"]})
    renders = {
        name: client.post(
            "/v1/render",
            files={"scene": (f"{name}.glb", (fixtures / f"{name}.glb").read_bytes())},
            data={"settings": settings},
        )
        for name in ("quad_png", "quad_uastc")
    }
    assert all(r.status_code == 200 for r in renders.values()), renders["quad_uastc"].text
    np.testing.assert_array_equal(
        _alpha(renders["quad_png"].content), _alpha(renders["quad_uastc"].content)
    )
    # the KTX2 payload after its 80-byte header (level index, data format descriptor, the
    # Zstandard-compressed blocks) overwritten with 0xff inside the GLB's BIN chunk
    blob = bytearray((fixtures / "quad_uastc.glb").read_bytes())
    doc_length = int.from_bytes(blob[12:16], "little")
    doc = json.loads(blob[20 : 20 + doc_length])
    view = doc["bufferViews"][doc["images"][0]["bufferView"]]
    start = 20 + doc_length + 8 + view.get("byteOffset", 0) + 80
    end = start - 80 + view["byteLength"]
    blob[start:end] = b"\xff" * (end - start)
    response = client.post("/v1/render", files={"scene": ("k.glb", bytes(blob))})
    assert response.status_code == 422, response.text
    assert response.headers["content-type"].startswith("application/problem+json")
    assert response.json()["errors"][0]["loc"] == ["scene", "gltf", "images", 0]

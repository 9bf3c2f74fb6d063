"""The visibility modes and the sweep-line rasterizer over HTTP, against a real service: each
mode's label image of the penetrating pair (where the painter fails) is the z-buffer's, byte
for byte, and a scene that would split into more fragments than the configured limit is a 413
problem naming the setting."""

from __future__ import annotations

import pytest

from renderer.settings import VISIBILITIES
from tests.service.conftest import ServiceProcess

LIMIT = 6
CAMERA = {"eye": [0, 0, 0], "target": [0, 0, -1], "yfov_deg": 60}
MATERIALS = [{"color": [1, 0, 0, 1], "unlit": True}, {"color": [0, 0, 1, 1], "unlit": True}]
# Triangle A tilts through triangle B: A nearer on the left, B on the right (one split).
PAIR = {
    "meshes": [
        {
            "type": "mesh",
            "positions": [[-1, -1, -2], [1, -1, -4], [0, 1, -3]],
            "indices": [[0, 1, 2]],
            "material": 0,
        },
        {
            "type": "mesh",
            "positions": [[-1, -0.8, -3], [1, -0.8, -3], [0, 0.9, -3]],
            "indices": [[0, 1, 2]],
            "material": 1,
        },
    ],
    "materials": MATERIALS,
    "camera": CAMERA,
}


def _strips() -> dict:
    """Three strips in a cycle, each over the next: splitting it needs more than LIMIT pieces."""
    import math

    meshes = []
    for k in range(3):
        a = 2 * math.pi * k / 3
        d, n = (math.cos(a), math.sin(a)), (-math.sin(a), math.cos(a))
        ends = [(-1.2 * d[0], -1.2 * d[1]), (1.2 * d[0], 1.2 * d[1])]
        pts = [
            [ends[0][0] - 0.25 * n[0], ends[0][1] - 0.25 * n[1], -3.0],
            [ends[1][0] - 0.25 * n[0], ends[1][1] - 0.25 * n[1], -3.6],
            [ends[1][0] + 0.25 * n[0], ends[1][1] + 0.25 * n[1], -3.6],
            [ends[0][0] + 0.25 * n[0], ends[0][1] + 0.25 * n[1], -3.0],
        ]
        meshes.append(
            {"type": "mesh", "positions": pts, "indices": [[0, 1, 2], [0, 2, 3]], "material": 0}
        )
    return {"meshes": meshes, "materials": MATERIALS, "camera": CAMERA}


@pytest.fixture(scope="module")
def limited(tmp_path_factory):
    svc = ServiceProcess(
        tmp_path_factory.mktemp("visibility") / "data",
        env={"RENDER_MAX_VISIBILITY_FRAGMENTS": str(LIMIT)},
        workers=1,
    ).start()
    with svc.client() as client:
        yield client
    svc.stop()


def _labels(client, **settings) -> bytes:
    body = {
        "scene": PAIR,
        "settings": {"width": 64, "height": 48, "outputs": ["label.png"], **settings},
    }
    r = client.post("/v1/render", json=body)
    assert r.status_code == 200, r.text
    return r.content


def test_every_mode_and_the_sweep_line_draw_the_zbuffers_labels(limited):
    reference = _labels(limited)
    assert _labels(limited, visibility="painter") != reference  # the painter's failure
    assert _labels(limited, rasterizer="sweep_line") == reference
    for mode in VISIBILITIES:
        if mode not in ("zbuffer", "painter"):
            assert _labels(limited, visibility=mode) == reference, mode


@pytest.mark.parametrize("mode", ["newell", "bsp"])
def test_too_many_fragments_is_a_413_naming_the_setting(limited, mode):
    body = {"scene": _strips(), "settings": {"width": 48, "height": 48, "visibility": mode}}
    r = limited.post("/v1/render", json=body)
    assert r.status_code == 413, r.text
    assert r.headers["content-type"] == "application/problem+json"
    problem = r.json()
    assert problem["errors"][0]["loc"] == ["settings", "visibility"]
    assert f"more than {LIMIT} fragments" in problem["errors"][0]["msg"]


def test_an_unknown_mode_is_a_422_naming_the_field(limited):
    r = limited.post("/v1/render", json={"scene": PAIR, "settings": {"visibility": "raytrace"}})
    assert r.status_code == 422, r.text
    assert r.json()["errors"][0]["loc"] == ["settings", "visibility"]

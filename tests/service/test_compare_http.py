"""``POST /v1/compare`` on a real service: every cell of the sheet is byte for byte the
image ``POST /v1/render`` gives for that variant, captions lie where the layout puts them,
presets are the Literal's values, and bad variants and limits are 4xx naming the field."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from renderer.compare import caption, merge_settings, preset_values, sheet_layout
from tests.service.images import png

SCENE = {
    "meshes": [
        {"type": "sphere", "radius": 0.8, "segments": 12, "rings": 6, "material": 0},
        {"type": "plane", "size": 4, "translation": [0, -0.8, 0], "material": 1},
    ],
    "materials": [{"color": [0.8, 0.2, 0.2], "roughness": 0.3}, {"color": [0.5, 0.5, 0.5]}],
    "lights": [{"type": "directional", "direction": [-0.4, -1, -0.6], "intensity": 2}],
    "camera": {"eye": [0, 1, 3], "target": [0, 0, 0]},
}
BASE = {"width": 40, "height": 32}


def render(client, settings: dict) -> np.ndarray:
    r = client.post("/v1/render", json={"scene": SCENE, "settings": settings})
    assert r.status_code == 200, r.text
    return png(r.content)


def check_sheet(client, sheet: np.ndarray, variants: list[dict], columns=None) -> None:
    """Each cell equals the variant's own render; outside the images and the caption areas
    the sheet is white, and every caption area has dark (text) pixels."""
    sizes = [
        (merge_settings(BASE, v).get("height", 512), merge_settings(BASE, v).get("width", 512))
        for v in variants
    ]
    (height, width), cells = sheet_layout(sizes, columns)
    assert sheet.shape == (height, width, 4)
    covered = np.zeros((height, width), bool)
    for variant, cell in zip(variants, cells, strict=True):
        x, y, w, h = cell.image
        alone = render(client, merge_settings(BASE, variant))
        assert np.array_equal(sheet[y : y + h, x : x + w], alone), variant
        covered[y : y + h, x : x + w] = True
        cx, cy, cw, ch = cell.caption
        text = sheet[cy : cy + ch, cx : cx + cw]
        assert (text[..., :3].min(axis=-1) < 128).sum() > 10, caption(variant)
        covered[cy : cy + ch, cx : cx + cw] = True
    assert (sheet[~covered] == 255).all()


def test_preset_cells_are_the_single_renders(client):
    r = client.post("/v1/compare", json={"scene": SCENE, "settings": BASE, "preset": "shading"})
    assert r.status_code == 200, r.text
    assert r.headers["content-type"] == "image/png"
    values = preset_values("shading")
    assert r.headers["x-variants"] == str(len(values))
    check_sheet(client, png(r.content), [{"shading": v} for v in values])


def test_explicit_variants_of_other_sizes_and_columns_multipart(client):
    variants = [{"shading": "flat", "width": 24}, {"samples": 4, "wireframe": {"line_width": 2}}]
    r = client.post(
        "/v1/compare",
        files={"scene": ("scene.json", json.dumps(SCENE).encode(), "application/json")},
        data={"settings": json.dumps(BASE), "variants": json.dumps(variants), "columns": "1"},
    )
    assert r.status_code == 200, r.text
    check_sheet(client, png(r.content), variants, columns=1)


def test_raw_glb_with_query_preset(client):
    glb = (Path(__file__).resolve().parents[2] / "examples" / "small_scene.glb").read_bytes()
    r = client.post(
        "/v1/compare?preset=interpolation&width=32&height=24",
        content=glb,
        headers={"Content-Type": "model/gltf-binary"},
    )
    assert r.status_code == 200, r.text
    (height, width), cells = sheet_layout([(24, 32)] * 2)
    sheet = png(r.content)
    assert sheet.shape == (height, width, 4)
    for value, cell in zip(preset_values("interpolation"), cells, strict=True):
        one = client.post(
            f"/v1/render?interpolation={value}&width=32&height=24",
            content=glb,
            headers={"Content-Type": "model/gltf-binary"},
        )
        x, y, w, h = cell.image
        assert np.array_equal(sheet[y : y + h, x : x + w], png(one.content))


@pytest.mark.parametrize(
    "body, status, loc",
    [
        ({"variants": [{}, {}, {"shading": "glossy"}]}, 422, ["variants", 2, "shading"]),
        ({"variants": [{"camera": {"yfov_deg": -1}}]}, 422, ["variants", 0, "camera", "yfov_deg"]),
        ({"variants": [{"width": 4096}]}, 413, ["variants", 0, "width"]),
        ({"variants": [{"format": "exr"}]}, 422, ["variants", 0, "format"]),
        ({"variants": []}, 422, ["variants"]),
        ({"variants": [3]}, 422, ["variants", 0]),
        ({"preset": "colour"}, 422, ["preset"]),
        ({}, 422, ["variants"]),
        ({"preset": "shading", "variants": [{}]}, 422, ["variants"]),
        ({"preset": "shading", "columns": 0}, 422, ["columns"]),
        ({"variants": [{}] * 9}, 413, ["variants"]),  # RENDER_MAX_COMPARE_VARIANTS = 8
        ({"variants": [{"width": 1024, "height": 1024}] * 5}, 413, ["variants"]),  # 5M > 4M px
        ({"preset": "shading", "bogus": 1}, 422, ["bogus"]),
        ({"variants": "[{}]"}, 422, ["variants"]),  # JSON text only in the text forms
        ({"preset": "shading", "columns": "2"}, 422, ["columns"]),
    ],
)
def test_bad_compares_name_the_field(client, body, status, loc):
    r = client.post("/v1/compare", json={"scene": SCENE, "settings": BASE, **body})
    assert r.status_code == status, r.text
    problem = r.json()
    assert r.headers["content-type"] == "application/problem+json"
    assert problem["errors"][0]["loc"] == loc, problem


def test_multipart_variants_must_be_json(client):
    r = client.post(
        "/v1/compare",
        files={"scene": ("scene.json", json.dumps(SCENE).encode(), "application/json")},
        data={"variants": "[{"},
    )
    assert r.status_code == 400 and r.json()["errors"][0]["loc"] == ["variants"], r.text


def test_a_scene_the_workers_refuse_is_one_problem(client):
    """Every variant fails in its worker the same way: the answer is that 422, once."""
    scene = {"meshes": [{"type": "sphere", "material": 3}]}  # no such material
    r = client.post("/v1/compare", json={"scene": scene, "settings": BASE, "preset": "shading"})
    assert r.status_code == 422, r.text
    assert r.json()["errors"][0]["loc"][0] == "scene", r.json()
    ok = client.post(
        "/v1/compare", json={"scene": SCENE, "settings": BASE, "preset": "reflectance"}
    )
    assert ok.status_code == 200  # the pool is whole afterwards

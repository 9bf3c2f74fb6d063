"""Bad scenes and settings: each is a clear error naming the field, never a crash."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

from renderer.errors import LimitError, SceneError, SettingsError
from renderer.render import render
from renderer.scene.native import load_native
from renderer.settings import Limits, RenderSettings

TRI = {"type": "mesh", "positions": [[-1, -1, 0], [1, -1, 0], [0, 1, 0]], "indices": [[0, 1, 2]]}
CAM = {"eye": [0, 0, 3], "target": [0, 0, 0]}


def _scene(**mesh):
    return {"meshes": [{**TRI, **mesh}], "camera": CAM}


def test_nan_and_infinite_positions_name_the_vertex():
    for bad in (float("nan"), float("inf")):
        with pytest.raises(SceneError) as exc:
            load_native(_scene(positions=[[-1, -1, 0], [1, bad, 0], [0, 1, 0]]))
        assert exc.value.errors[0]["loc"] == ["scene", "meshes", 0, "positions", 1]


def test_index_out_of_range_names_the_index():
    with pytest.raises(SceneError) as exc:
        load_native(_scene(indices=[[0, 1, 2], [0, 2, 3]]))
    assert exc.value.errors[0]["loc"] == ["scene", "meshes", 0, "indices", 5]
    assert "out of range" in exc.value.errors[0]["msg"]
    with pytest.raises(SceneError):
        load_native(_scene(indices=[[0, -1, 2]]))


def test_index_count_and_attribute_lengths():
    with pytest.raises(SceneError) as exc:
        load_native(_scene(indices=[0, 1]))
    assert exc.value.errors[0]["loc"] == ["scene", "meshes", 0, "indices"]
    with pytest.raises(SceneError) as exc:
        load_native(_scene(normals=[[0, 0, 1]]))
    assert exc.value.errors[0]["loc"] == ["scene", "meshes", 0, "normals"]


def test_empty_scene_is_an_error_at_render_time():
    scene = load_native({"meshes": [], "camera": CAM})
    with pytest.raises(SceneError) as exc:
        render(scene, RenderSettings(width=8, height=8))
    assert exc.value.errors[0]["loc"] == ["scene"]


def test_scene_schema_errors_carry_their_location():
    with pytest.raises(SceneError) as exc:
        load_native({"meshes": [{"type": "sphere", "radius": -1}]})
    assert exc.value.errors[0]["loc"] == ["scene", "meshes", 0, "radius"]  # no union tag
    with pytest.raises(SceneError) as exc:
        load_native({"meshes": [{"type": "teapot"}]})
    assert exc.value.errors[0]["loc"][:3] == ["scene", "meshes", 0]
    with pytest.raises(SceneError) as exc:
        load_native({"meshes": [TRI], "materials": [], "unknown": 1})
    assert exc.value.errors[0]["loc"] == ["scene", "unknown"]


def test_unknown_material_reference():
    with pytest.raises(SceneError) as exc:
        load_native({"meshes": [{**TRI, "material": "gold"}]})
    assert exc.value.errors[0]["loc"] == ["scene", "meshes", 0, "material"]


def test_width_and_height_must_be_positive():
    for field in ("width", "height"):
        for value in (0, -5):
            with pytest.raises(ValidationError) as exc:
                RenderSettings(**{field: value})
            assert exc.value.errors()[0]["loc"] == (field,)


def test_sizes_over_the_configured_limits_are_413():
    scene = load_native(_scene())
    limits = Limits(max_width=100, max_height=100, max_pixels=5000, max_samples=4)
    cases = [
        ({"width": 101}, ["settings", "width"]),
        ({"width": 50, "height": 200}, ["settings", "height"]),
        ({"width": 80, "height": 80}, ["settings", "width"]),
        ({"width": 10, "height": 10, "samples": 9}, ["settings", "samples"]),
    ]
    for settings, loc in cases:
        with pytest.raises(LimitError) as exc:
            render(scene, RenderSettings(**settings), limits)
        assert exc.value.status == 413 and exc.value.errors[0]["loc"] == loc


def test_triangle_limit_is_checked_before_generating():
    with pytest.raises(LimitError) as exc:
        load_native(
            {"meshes": [{"type": "sphere", "segments": 8000, "rings": 8000}]},
            Limits(max_triangles=1_000_000),
        )
    assert exc.value.errors[0]["loc"] == ["scene", "meshes"]


def test_camera_errors_name_the_field():
    scene = load_native({"meshes": [TRI]})
    with pytest.raises(SettingsError) as exc:
        render(scene, RenderSettings(camera={"eye": [1, 2, 3], "target": [1, 2, 3]}))
    assert exc.value.errors[0]["loc"] == ["settings", "camera", "eye"]
    with pytest.raises(SettingsError) as exc:
        render(scene, RenderSettings(camera={"eye": [0, 0, 3], "up": [0, 0, 0]}))
    assert exc.value.errors[0]["loc"] == ["settings", "camera", "up"]
    with pytest.raises(SettingsError) as exc:
        render(scene, RenderSettings(camera={"eye": [0, 3, 0], "up": [0, 1, 0]}))
    assert exc.value.errors[0]["loc"] == ["settings", "camera", "up"]
    for znear in (0, -1):
        with pytest.raises(ValidationError) as verr:
            RenderSettings(camera={"eye": [0, 0, 3], "znear": znear})
        assert verr.value.errors()[0]["loc"] == ("camera", "znear")
    with pytest.raises(SettingsError) as exc:
        render(scene, RenderSettings(camera={"gltf_camera": 3}))
    assert exc.value.errors[0]["loc"] == ["settings", "camera", "gltf_camera"]
    with pytest.raises(SettingsError) as exc:
        render(scene, RenderSettings(camera={"eye": [0, 0, 3], "projection": "orthographic"}))
    assert exc.value.errors[0]["loc"] == ["settings", "camera", "ymag"]


def test_settings_outside_the_schema():
    bad = [
        {"samples": 3},
        {"samples": 0},
        {"shading": "raytraced"},
        {"visibility": "raytrace"},
        {"format": "gif"},
        {"ambient": [0.1, 0.1]},
        {"background": "environment", "environment": "none"},
        {"camera": {"eye": [0, 0, 1], "fx": 100}},
        {"colour": 1},
        {"outputs": ["secret.txt"]},
        {"ambient": [float("nan"), 0, 0]},
    ]
    for settings in bad:
        with pytest.raises(ValidationError):
            RenderSettings(**settings)


def test_degenerate_triangles_are_skipped_silently():
    scene = load_native(
        {
            "meshes": [
                {
                    "type": "mesh",
                    "positions": [[0, 0, 0]] * 3 + TRI["positions"],
                    "indices": [[0, 1, 2], [3, 4, 5]],
                }
            ],
            "camera": CAM,
        }
    )
    result = render(scene, RenderSettings(width=32, height=32))
    assert set(np.unique(result.triangle_ids)) == {-1, 1}


def test_non_finite_node_matrix_is_an_error():
    doc = _scene()
    doc["meshes"][0]["matrix"] = [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, float("nan"), 0, 1]
    with pytest.raises(SceneError) as exc:
        load_native(doc)
    assert exc.value.errors[0]["loc"] == ["scene", "meshes", 0, "matrix"]

"""Many small objects (issue 10): generated primitives of one shape share their arrays and the
vertex stage gathers consecutive items sharing them as one batch, with the same result as item
by item; loading a native scene is cancellable."""

from __future__ import annotations

import numpy as np
import pytest

from renderer.errors import RenderCancelled
from renderer.loading import load_scene_document
from renderer.pipeline import geometry
from renderer.render import render
from renderer.settings import RenderSettings


def _scene() -> dict:
    meshes = []
    for i in range(60):
        mesh = {"type": "cube", "size": 0.3, "translation": [i % 8 - 4, i // 8 - 4, 0]}
        if i % 3 == 1:
            mesh["rotation"] = [0.2, 0.3, 0.1, 0.9]
        if i % 5 == 2:
            mesh["scale"] = [1.0, -1.5, 0.5]  # mirrored: its faces are flipped
        if i % 7 == 3:
            mesh["material"] = 1
        meshes.append(mesh)
    meshes.insert(30, {"type": "sphere", "radius": 0.4, "segments": 8, "rings": 4})
    meshes.append({"type": "cube", "size": 0.7, "matrix": [1, 0, 0, 0, 0, 2, 0, 0] + [0] * 8})
    return {
        "meshes": meshes,
        "materials": [{"color": [1, 0, 0, 1]}, {"color": [0, 1, 0, 1]}],
        "camera": {"eye": [0, 0, 12], "target": [0, 0, 0]},
    }


def test_batched_gather_equals_the_item_by_item_loop(monkeypatch):
    scene = load_scene_document(_scene())
    prims = [mesh.primitives[0] for mesh in scene.meshes]
    assert prims[0].positions is prims[1].positions  # one cube's arrays, shared
    batched = geometry.gather_geometry(scene)
    monkeypatch.setattr(geometry, "_shared_run", lambda items, start: 1)
    looped = geometry.gather_geometry(scene)
    for name in ("positions", "object_positions", "normals", "colors", "tangents", "faces"):
        np.testing.assert_array_equal(getattr(batched, name), getattr(looped, name), name)
    np.testing.assert_array_equal(batched.face_item, looped.face_item)
    np.testing.assert_array_equal(batched.item_uv_sets, looped.item_uv_sets)
    for a, b in zip(batched.uvs, looped.uvs, strict=True):
        np.testing.assert_array_equal(a, b)


def test_cubes_render_the_same_batched_or_not(monkeypatch):
    settings = RenderSettings(width=96, height=96)
    batched = render(load_scene_document(_scene()), settings)
    monkeypatch.setattr(geometry, "_shared_run", lambda items, start: 1)
    looped = render(load_scene_document(_scene()), settings)
    np.testing.assert_array_equal(batched.color, looped.color)
    np.testing.assert_array_equal(batched.depth, looped.depth)
    np.testing.assert_array_equal(batched.labels, looped.labels)


def test_loading_many_objects_is_cancellable():
    doc = {"meshes": [{"type": "cube", "translation": [i, 0, 0]} for i in range(5000)]}
    polls = []

    def cancel() -> bool:
        polls.append(1)
        return len(polls) >= 2

    with pytest.raises(RenderCancelled):
        load_scene_document(doc, cancel=cancel)
    assert len(polls) == 2


def test_a_bad_placement_among_many_names_its_mesh():
    from renderer.errors import SceneError

    doc = {"meshes": [{"type": "cube"}] * 10 + [{"type": "cube", "rotation": [0, 0, 0, 0]}]}
    with pytest.raises(SceneError) as raised:
        load_scene_document(doc)
    assert raised.value.errors[0]["loc"] == ["scene", "meshes", 10, "rotation"]

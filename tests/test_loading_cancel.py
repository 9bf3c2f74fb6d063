"""Cancellable loading (issue 10), in process: the glTF loader polls its cancel flag before
each material and primitive and every 256 nodes; the native loader validates a long object
list 4096 objects at a time between polls, and its errors are those of validating the whole
document at once."""

from __future__ import annotations

import pytest

from renderer.errors import RenderCancelled, SceneError
from renderer.loading import load_scene_document
from renderer.scene.native import OBJECTS_PER_POLL
from tests.service.test_cancel_loading import many_meshes


def _cancel_on(poll: int) -> tuple[list, object]:
    polls: list[int] = []

    def cancel() -> bool:
        polls.append(1)
        return len(polls) >= poll

    return polls, cancel


def test_a_gltf_of_many_meshes_stops_at_the_poll_that_says_so():
    polls, cancel = _cancel_on(50)
    with pytest.raises(RenderCancelled):
        load_scene_document(many_meshes(2000), cancel=cancel)
    assert len(polls) == 50  # one per primitive: it stopped at the 50th, not at the end


def test_a_gltf_loads_whole_when_never_cancelled():
    polls, cancel = _cancel_on(10**9)
    scene = load_scene_document(many_meshes(600), cancel=cancel)
    assert len(scene.nodes) == 600 and scene.triangle_count == 600
    # before the materials, each of 600 primitives, every 256 nodes (2), before the scenes
    assert len(polls) == 1 + 600 + 2 + 1


def test_native_validation_polls_between_chunks():
    doc = {"meshes": [{"type": "cube"}] * (3 * OBJECTS_PER_POLL)}
    polls, cancel = _cancel_on(3)
    with pytest.raises(RenderCancelled):
        load_scene_document(doc, cancel=cancel)
    assert len(polls) == 3  # the third chunk's poll, before any object was converted


def test_native_errors_are_the_same_chunked_or_not():
    meshes = [{"type": "cube"}] * (2 * OBJECTS_PER_POLL)
    meshes[OBJECTS_PER_POLL + 7] = {"type": "cube", "size": -1}
    meshes[5] = {"type": "cone", "radius": "wide"}
    doc = {"meshes": meshes, "materials": [{"metallic": 3}]}
    errors = []
    for cancel in (None, lambda: False):
        with pytest.raises(SceneError) as raised:
            load_scene_document(doc, cancel=cancel)
        errors.append(raised.value.errors)
    assert errors[0] == errors[1]
    assert [e["loc"] for e in errors[0]] == [
        ["scene", "meshes", 5, "radius"],
        ["scene", "meshes", OBJECTS_PER_POLL + 7, "size"],
        ["scene", "materials", 0, "metallic"],
    ]

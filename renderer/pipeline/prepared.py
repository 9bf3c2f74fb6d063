"""What a frame's set-up derives from the scene alone, kept across frames of the same scene.

A render starts by selecting the glTF scene and material variant the settings name, posing
it (animation, skins, morph targets), gathering every primitive into one world-space triangle
list (:func:`renderer.pipeline.geometry.gather_geometry`) and placing the lights: about a
millisecond of numpy and Python calls for a scene of a few hundred triangles, the same result
every time the same scene is drawn with the same ``scene``, ``material_variant`` and
``animation`` settings. :data:`PREPARED_SCENES` keeps those results
(:class:`PreparedScene`), and each entry memoizes what later stages derive from it alone and a
few settings (the camera, the material table, the fused shading kernel's scene tables), keyed
by exactly the settings they read.

Scenes are never modified once loaded (renderer.loading.SceneCache's rule; a modified copy is
made with ``dataclasses.replace``, a new object with its own entry), so an entry is valid for
as long as its scene object lives; the entry holds the scene, so its ``id`` is not reused
while it is cached. Bounded in entries and bytes (:class:`renderer.lru.BoundedLRU`): a scene
whose geometry alone is over the budget is prepared afresh for every frame, as before.
"""

from __future__ import annotations

import functools
import json
from collections.abc import Callable, Hashable
from dataclasses import dataclass, field
from typing import Any, TypeVar

from renderer.lru import BoundedLRU
from renderer.pipeline.geometry import WorldGeometry, gather_geometry
from renderer.scene.model import Scene, WorldLight
from renderer.scene.posing import pose_scene
from renderer.settings import RenderSettings

T = TypeVar("T")

MEMO_ENTRIES = 32
"""Derived values one prepared scene keeps (cameras, tables, packs); the least recently used
go first (a turntable's cameras do not push out the tables every frame uses)."""


@dataclass(eq=False)
class PreparedScene:
    """A scene as the settings select and pose it, its world geometry and lights.

    Attributes:
        source: the scene ``render()`` was given (held: its id keys the cache).
        scene: the scene drawn (glTF scene and material variant selected, posed).
        geometry: ``gather_geometry(scene)``.
        lights: ``scene.world_lights()``.
    """

    source: Scene
    scene: Scene
    geometry: WorldGeometry
    lights: list[WorldLight]
    _memo: dict[Hashable, Any] = field(default_factory=dict, repr=False)

    def memo(self, key: Hashable, build: Callable[[], T]) -> T:
        """The value stored under ``key``, else ``build()`` stored under it (an exception
        stores nothing). ``key`` must name everything ``build`` reads besides this scene."""
        value = self._memo.pop(key, None)  # reinserted last: the least recently used go first
        if value is None:
            value = build()
            while len(self._memo) >= MEMO_ENTRIES:
                self._memo.pop(next(iter(self._memo)))
        self._memo[key] = value
        return value

    @functools.cached_property
    def nbytes(self) -> int:
        """What the entry holds: the scene it keeps alive (renderer.loading.scene_nbytes)
        and the geometry's arrays, counted twice (the memoized tables hold transposed copies
        of the vertex attributes; the rest they hold is per material, small)."""
        from renderer.loading import scene_nbytes

        g = self.geometry
        arrays = [
            g.positions, g.object_positions, g.normals, g.colors, g.tangents, g.faces,
            g.face_item, g.face_material, *g.uvs,
        ]  # fmt: skip
        return scene_nbytes(self.source) + 2 * sum(a.nbytes for a in arrays)


def scene_key(scene: Scene, settings: RenderSettings, kernels: str) -> tuple:
    """What a prepared scene depends on: the scene object, the settings it reads (``scene``,
    ``material_variant``, ``animation``) and the kernels' implementation (the numpy reference
    gathers its own geometry, so the two are compared, not shared)."""
    animation = settings.animation
    posed = None if animation is None else json.dumps(animation.model_dump(), sort_keys=True)
    return (id(scene), settings.scene, settings.material_variant, posed, kernels)


PREPARED_SCENE_BYTES = 256 << 20
"""The default budget: a million-triangle scene (bench/scenes/sphere_1m.glb, 500k vertices)
counts 191 MB and is kept, which saves its 35-45 ms gather every frame; 64 MB (the former
budget) re-prepared it each frame."""


class PreparedScenes(BoundedLRU[tuple, PreparedScene]):
    """The process's prepared scenes by :func:`scene_key` (see the module's docstring)."""

    def __init__(self, max_bytes: int = PREPARED_SCENE_BYTES, max_entries: int = 16):
        super().__init__(
            lambda p: p.nbytes, keep_oversized=False, max_entries=max_entries, max_bytes=max_bytes
        )

    def prepare(self, scene: Scene, settings: RenderSettings, kernels: str) -> PreparedScene:
        """The prepared ``scene`` for ``settings`` (from the cache, or made and stored).

        Raises:
            SettingsError: no such glTF scene, material variant or animation.
            SceneError: non-finite positions, indices out of range (nothing is stored).
        """
        key = scene_key(scene, settings, kernels)
        if self.max_entries > 0 and self.max_bytes > 0:
            found = self.get(key)
            if found is not None and found.source is scene:
                return found
        drawn = scene.select_scene(settings.scene).select_variant(settings.material_variant)
        drawn = pose_scene(drawn, settings.animation)
        prepared = PreparedScene(scene, drawn, gather_geometry(drawn), drawn.world_lights())
        if self.max_entries > 0 and self.max_bytes > 0:
            return self.put(key, prepared)
        return prepared


PREPARED_SCENES = PreparedScenes()
"""The process-wide cache of prepared scenes ``render()`` uses."""

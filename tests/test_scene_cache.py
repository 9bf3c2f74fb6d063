"""The scene cache (renderer.loading.SceneCache): a scene file loaded once per distinct input,
bounded by entries and by the bytes its scenes hold, and a cached scene renders exactly as a
freshly loaded one."""

from __future__ import annotations

import json

import numpy as np

from renderer.loading import SceneCache, load_scene_bytes, scene_nbytes
from renderer.render import render
from renderer.scene.model import Material, Mesh, Primitive, Scene, TextureImage, TextureRef
from renderer.settings import Limits, RenderSettings

SCENE = {
    "meshes": [{"type": "sphere", "segments": 12, "rings": 6, "material": 0}],
    "materials": [{"color": [0.8, 0.2, 0.2, 1]}],
    "camera": {"eye": [0, 0, 3], "target": [0, 0, 0]},
}


def _file(**change) -> bytes:
    return json.dumps({**SCENE, **change}).encode()


def test_scene_nbytes_counts_arrays_and_each_image_once():
    image = TextureImage(b"0123456789", "/images/0")
    prim = Primitive(
        positions=np.zeros((5, 3), np.float32),  # 60 bytes
        indices=np.zeros((2, 3), np.int64),  # 48
        uvs=[np.zeros((5, 2), np.float32)],  # 40
    )
    material = Material(textures={"base_color": TextureRef(image), "emissive": TextureRef(image)})
    scene = Scene(meshes=[Mesh(primitives=[prim])], materials=[material])
    assert scene_nbytes(scene) == 60 + 48 + 40 + 10


def test_the_same_file_is_loaded_once_and_renders_as_a_fresh_load():
    cache = SceneCache()
    first, hit1 = cache.load(_file(), "s.json")
    second, hit2 = cache.load(_file(), "s.json")
    assert (hit1, hit2) == (False, True) and second is first
    assert cache.info()["hits"] == 1 and cache.info()["misses"] == 1
    settings = RenderSettings(width=40, height=30)
    cached = render(second, settings)
    fresh = render(load_scene_bytes(_file(), "s.json"), settings)
    for name in ("color", "depth", "normals", "labels", "triangle_ids"):
        assert np.array_equal(getattr(cached, name), getattr(fresh, name), equal_nan=True), name


def test_everything_the_scene_depends_on_is_in_the_key():
    cache = SceneCache()
    base, _ = cache.load(_file(), "s.json")
    other = [
        cache.load(_file(materials=[{"color": [0, 1, 0, 1]}]), "s.json"),  # other bytes
        cache.load(_file(), "s.json", {"x.bin": b"1"}),  # assets
        cache.load(_file(), "s.json", {"x.bin": b"2"}),
        cache.load(_file(), "s.json", limits=Limits(max_triangles=10_000)),  # limits
    ]
    assert [hit for _, hit in other] == [False] * 4
    assert all(scene is not base for scene, _ in other)
    assert cache.load(_file(), "s.json", {"x.bin": b"2"})[1]


def test_the_cache_is_bounded_by_entries_and_bytes():
    one, _ = SceneCache().load(_file(), "s.json")
    size = scene_nbytes(one)
    files = [_file(camera={"eye": [0, 0, 3 + i], "target": [0, 0, 0]}) for i in range(4)]
    by_entries = SceneCache(max_entries=2)
    for data in files:
        by_entries.load(data, "s.json")
    assert by_entries.info()["entries"] == 2
    assert by_entries.load(files[3], "s.json")[1] and not by_entries.load(files[0], "s.json")[1]
    by_bytes = SceneCache(max_bytes=2 * size)  # every file's scene holds the same arrays
    for data in files:
        by_bytes.load(data, "s.json")
    assert by_bytes.info() == {"hits": 0, "misses": 4, "entries": 2, "bytes": 2 * size}
    too_small = SceneCache(max_bytes=size - 1)
    too_small.load(files[0], "s.json")
    assert too_small.info()["entries"] == 0 and not too_small.load(files[0], "s.json")[1]
    off = SceneCache(max_bytes=0)
    off.load(files[0], "s.json")
    assert not off.load(files[0], "s.json")[1]


def test_an_inline_document_sent_again_is_loaded_once_whatever_its_key_order():
    """SceneCache.load_document: the same scene document (its keys in any order) comes from
    the cache and renders as a fresh load; another document, other assets or other limits
    do not; a document that is not plain JSON data is loaded without the cache."""
    from renderer.loading import load_scene_document

    cache = SceneCache()
    first, hit1 = cache.load_document(SCENE)
    reordered = json.loads(json.dumps(dict(reversed(list(SCENE.items())))))
    assert list(reordered) != list(SCENE)
    second, hit2 = cache.load_document(reordered)
    assert (hit1, hit2) == (False, True) and second is first
    other = [
        cache.load_document({**SCENE, "materials": [{"color": [0, 1, 0, 1]}]}),
        cache.load_document(SCENE, {"x.bin": b"1"}),
        cache.load_document(SCENE, limits=Limits(max_triangles=10_000)),
    ]
    assert [hit for _, hit in other] == [False] * 3
    assert all(scene is not first for scene, _ in other)
    # a file of the same JSON is another entry (the key names the document form)
    assert (
        cache.load(json.dumps(SCENE, sort_keys=True, separators=(",", ":")).encode(), "s")[1]
        is False
    )
    settings = RenderSettings(width=40, height=30)
    cached, fresh = render(second, settings), render(load_scene_document(SCENE), settings)
    for name in ("color", "depth", "normals", "labels", "triangle_ids"):
        assert np.array_equal(getattr(cached, name), getattr(fresh, name), equal_nan=True), name
    arrays = {**SCENE, "camera": {"eye": np.array([0.0, 0.0, 3.0]), "target": [0, 0, 0]}}
    hits = [cache.load_document(arrays)[1] for _ in range(2)]
    assert hits == [False, False] and cache.info()["hits"] == 1

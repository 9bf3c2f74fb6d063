"""The prepared-scene cache (renderer/pipeline/prepared.py): a frame drawn from what an
earlier frame of the same scene left there is the frame drawn afresh, bit for bit, and no
setting, scene copy or re-decoded texture ever gets another frame's tables."""

from __future__ import annotations

import contextlib
import dataclasses
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from renderer.loading import load_scene_file
from renderer.pipeline.prepared import PREPARED_SCENES, PreparedScenes
from renderer.render import RenderResult, render
from renderer.scene.gltf import load_gltf
from renderer.settings import RenderSettings
from renderer.textures import TEXTURE_CACHE
from tests.test_gltf_variants import SCENE as VARIANT_QUADS

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
SMALL = load_scene_file(EXAMPLES / "small_scene.glb")  # a textured cube and a sphere, 2 lights
ARM = load_scene_file(EXAMPLES / "arm.gltf")  # a skinned arm with the animation "bend"
VARIANTS = load_gltf(VARIANT_QUADS.glb())  # unlit quads, variants "green" and "blue"
SIZE = {"width": 48, "height": 40}
BRIGHT = {"name": "neutral", "intensity": 2}


@contextlib.contextmanager
def uncached() -> Iterator[None]:
    """Renders in the block prepare their scene afresh (nothing read from or kept in the
    cache): the general path."""
    entries = PREPARED_SCENES.max_entries
    PREPARED_SCENES.max_entries = 0
    try:
        yield
    finally:
        PREPARED_SCENES.max_entries = entries


def fresh(scene, settings: RenderSettings) -> RenderResult:  # noqa: ANN001
    with uncached():
        return render(scene, settings)


def assert_same(a: RenderResult, b: RenderResult) -> None:
    for name in ("color", "depth", "normals", "labels", "triangle_ids"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


@pytest.fixture(autouse=True)
def empty_cache() -> Iterator[None]:
    PREPARED_SCENES.clear()
    yield
    PREPARED_SCENES.clear()


@pytest.mark.parametrize(
    "extra",
    [
        {"reflectance": "phong", "cull_backfaces": True},  # bench/run.py's small_scene row
        {},  # the service's default: PBR with the neutral environment
        {"shading": "gouraud"},  # the stage-by-stage path
        {"texture_filter": "anisotropic", "samples": 4},
    ],
)
def test_a_frame_from_the_cache_is_the_frame_drawn_afresh(extra: dict) -> None:
    settings = RenderSettings(**SIZE, **extra)
    first = render(SMALL, settings)
    assert PREPARED_SCENES.info()["entries"] == 1
    again = render(SMALL, settings)
    assert PREPARED_SCENES.info()["hits"] >= 1
    assert_same(again, fresh(SMALL, settings))
    assert_same(first, again)
    assert (again.labels > 0).sum() > 100  # something was drawn


@pytest.mark.parametrize(
    "a, b",
    [
        ({"reflectance": "phong"}, {"reflectance": "pbr"}),
        ({"reflectance": "phong"}, {"reflectance": "blinn_phong"}),
        ({"texture_filter": "nearest"}, {"texture_filter": "trilinear"}),
        ({"shading": "phong"}, {"shading": "unlit"}),
        ({"shading": "phong"}, {"shading": "normals"}),
        ({"width": 48, "height": 40}, {"width": 40, "height": 48}),
        ({}, {"camera": {"eye": [0.5, 2.0, 3.0], "target": [0, 0, 0]}}),
        ({}, {"camera": {"auto": True, "azimuth_deg": 60}}),
        ({}, {"ambient": [0.5, 0.2, 0.1]}),
        ({"reflectance": "pbr"}, {"reflectance": "pbr", "environment": "none"}),
        ({"reflectance": "pbr"}, {"reflectance": "pbr", "environment": BRIGHT}),
    ],
)
def test_a_changed_setting_never_reuses_the_other_frames_tables(a: dict, b: dict) -> None:
    """Frames alternating between two settings each equal their own fresh frame, and the
    two differ (the setting matters to the picture)."""
    first, second = (RenderSettings(**{**SIZE, **s}) for s in (a, b))
    expected = [fresh(SMALL, first), fresh(SMALL, second)]
    assert not np.array_equal(expected[0].color, expected[1].color)
    for _ in range(2):
        for settings, want in zip((first, second), expected, strict=True):
            assert_same(render(SMALL, settings), want)


def test_variants_and_poses_are_prepared_apart() -> None:
    plain, green = (RenderSettings(**SIZE, material_variant=v) for v in (None, "green"))
    want = [fresh(VARIANTS, plain), fresh(VARIANTS, green)]
    assert not np.array_equal(want[0].color, want[1].color)
    for _ in range(2):
        assert_same(render(VARIANTS, plain), want[0])
        assert_same(render(VARIANTS, green), want[1])

    poses = [
        RenderSettings(**SIZE, animation=None if t is None else {"name": "bend", "time_s": t})
        for t in (None, 0.5, 1.5)
    ]
    want = [fresh(ARM, s) for s in poses]
    assert not np.array_equal(want[1].depth, want[2].depth)
    for _ in range(2):
        for settings, expected in zip(poses, want, strict=True):
            assert_same(render(ARM, settings), expected)
    assert PREPARED_SCENES.info()["entries"] == 5  # 2 variants, 3 poses


def test_a_modified_copy_of_a_scene_is_another_scene() -> None:
    settings = RenderSettings(**SIZE, reflectance="phong")
    render(SMALL, settings)
    blue = [dataclasses.replace(m, base_color=np.array([0, 0, 1, 1.0])) for m in SMALL.materials]
    copy = dataclasses.replace(SMALL, materials=blue)
    result = render(copy, settings)
    assert_same(result, fresh(copy, settings))
    assert not np.array_equal(result.color, render(SMALL, settings).color)


def test_a_texture_decoded_again_is_packed_again() -> None:
    """The fused kernel's tables hold the decoded textures; a texture cache that let one go
    (RENDER_TEXTURE_CACHE_BYTES=0 clears it after every render) decodes a new object, which
    gets tables of its own: the same picture."""
    settings = RenderSettings(**SIZE, reflectance="phong")
    first = render(SMALL, settings)
    TEXTURE_CACHE.clear()
    assert_same(render(SMALL, settings), first)
    (entry,) = PREPARED_SCENES._entries.values()
    packs = [k for k in entry._memo if k[0] == "fused_scene_tables"]
    assert len(packs) == 2  # one per decoded texture object


def test_the_cache_is_bounded() -> None:
    cache = PreparedScenes(max_bytes=1 << 20, max_entries=2)
    settings = RenderSettings(**SIZE)
    prepared = cache.prepare(SMALL, settings, "numba")
    assert cache.prepare(SMALL, settings, "numba") is prepared  # kept
    assert cache.prepare(SMALL, settings, "numpy") is not prepared  # the reference's own
    cache.prepare(ARM, settings, "numba")
    assert cache.info()["entries"] == 2  # the oldest went
    assert cache.prepare(SMALL, settings, "numba") is not prepared
    tiny = PreparedScenes(max_bytes=prepared.nbytes - 1)
    tiny.prepare(SMALL, settings, "numba")
    assert tiny.info()["entries"] == 0  # a scene over the budget is prepared every frame


def test_many_cameras_keep_the_tables_every_frame_uses() -> None:
    """A turntable's frames each add a camera; the least recently used entries go, never the
    material table and the fused kernel's tables that every frame reads."""
    from renderer.pipeline.prepared import MEMO_ENTRIES

    for i in range(MEMO_ENTRIES + 4):
        eye = [3.0 * np.cos(i / 7), 1.0, 3.0 * np.sin(i / 7)]
        settings = RenderSettings(**SIZE, camera={"eye": eye, "target": [0, 0, 0]})
        result = render(SMALL, settings)
    assert_same(result, fresh(SMALL, settings))
    (entry,) = PREPARED_SCENES._entries.values()
    kinds = [k[0] for k in entry._memo]
    assert len(kinds) == MEMO_ENTRIES
    assert {"material_table", "vertex_attributes", "fused_scene_tables"} <= set(kinds)


def test_a_million_triangle_scene_is_kept() -> None:
    """A scene counted over the former 64 MB budget (a 500 × 500 vertex grid: 250k vertices,
    498k triangles, as bench/scenes/sphere_1m.glb's million count 191 MB) stays prepared
    under the default budget: the second frame is a hit, and the frame drawn afresh."""
    from tests.helpers import mesh_scene

    n = 500
    u, v = np.meshgrid(np.linspace(-1, 1, n), np.linspace(-1, 1, n))
    positions = np.stack([u.ravel(), v.ravel(), np.zeros(n * n)], axis=1)
    corner = (np.arange(n - 1)[:, None] * n + np.arange(n - 1)).ravel()
    quads = np.stack([corner, corner + 1, corner + n + 1, corner + n], axis=1)
    indices = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])
    grid = mesh_scene(positions, indices)
    camera = {"eye": [0.0, 0.0, 2.0], "target": [0.0, 0.0, 0.0]}  # the grid fills the frame
    settings = RenderSettings(width=24, height=24, camera=camera)
    first = render(grid, settings)
    (entry,) = PREPARED_SCENES._entries.values()
    assert entry.nbytes > 64 << 20
    hits = PREPARED_SCENES.info()["hits"]
    assert_same(render(grid, settings), first)
    assert PREPARED_SCENES.info()["hits"] == hits + 1
    assert_same(first, fresh(grid, settings))
    assert (first.labels == 1).all()

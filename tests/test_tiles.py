"""One frame split into tiles of rows (sort-first) and stitched is the one-task render, bit for
bit: colour bytes, depth, normals, labels and triangle ids, for every feature that depends on
the whole frame (shadows, supersampling, wireframe lines, blending, painter, orthographic and
automatic cameras, a triangle through the near plane and across every tile edge, the
environment behind). A tile sets up only the triangles overlapping it, each exactly as the
whole frame's setup has it; where the frame's bands begin changes no pixel.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

from renderer.kernels import KERNELS
from renderer.outputs import (
    OUTPUT_MEDIA_TYPES,
    encode_output,
    output_planes,
    pack_output,
    stitch_planes,
)
from renderer.pipeline import bands
from renderer.pipeline.render import set_up, set_up_triangles, transform_and_clip
from renderer.render import RenderResult, render
from renderer.scene.native import load_native
from renderer.settings import RenderSettings
from renderer.tiles import TILE_ROW_ALIGN, render_tiled, split_rows, stitch_results
from tests.helpers import png_base64

IMAGES = ("color", "depth", "normals", "labels", "triangle_ids")


def _checker() -> str:
    cells = (np.indices((8, 8)).sum(axis=0) % 2 * 200 + 40).astype(np.uint8)
    return png_base64(np.stack([cells, cells // 2, 255 - cells], axis=-1))


TEXTURE = {"image": _checker()}
SCENE_DOC = {
    "meshes": [
        {"type": "plane", "size": 4, "translation": [0, -1, 0], "material": 0},
        {"type": "sphere", "segments": 24, "rings": 12, "material": 1},
        {"type": "cube", "size": 0.5, "translation": [0.8, 0, 0.5], "material": 2},
        # through the near plane (a corner behind the eye) and across every tile edge
        {
            "type": "mesh",
            "positions": [[-3, -0.5, -2], [3, -0.5, -2], [0, 1.5, 3.2]],
            "indices": [[0, 1, 2]],
            "material": 3,
        },
    ],
    "materials": [
        {"textures": {"base_color": TEXTURE, "normal": TEXTURE}},
        {"color": [0.8, 0.2, 0.2, 1]},
        {"color": [0.2, 0.2, 0.8, 0.5], "alpha_mode": "blend"},
        {"color": [0.2, 0.8, 0.2, 1], "double_sided": True},
    ],
    "lights": [
        {"type": "directional", "direction": [-1, -1, -1]},
        {"type": "point", "position": [1, 2, 2], "intensity": 5},
    ],
    "camera": {"eye": [0.5, 1.0, 3.0], "target": [0, 0, 0]},
}
"""A textured plane, a sphere, a blended cube and a big triangle through the near plane."""
SCENE = load_native(SCENE_DOC)
ORTHO = {"eye": [0, 0, 3], "target": [0, 0, 0], "projection": "orthographic", "ymag": 2}
VARIANTS = {
    "textured": {"texture_filter": "anisotropic"},
    "shadows": {"shadows": True},
    "supersampled": {"samples": 4},
    "wireframe": {"shading": "wireframe"},
    "wireframe_thick_supersampled": {
        "shading": "wireframe",
        "samples": 4,
        "wireframe": {"line_width": 3, "hidden_line_removal": False},
    },
    "painter": {"visibility": "painter"},
    "flat": {"shading": "flat"},
    "gouraud": {"shading": "gouraud", "cull_backfaces": True},
    "orthographic": {"camera": ORTHO},
    "automatic_camera": {"camera": {"auto": True, "azimuth_deg": 30, "elevation_deg": 20}},
    "environment": {"environment": TEXTURE, "background": "environment"},
}


def assert_same(whole: RenderResult, tiled: RenderResult, settings: RenderSettings) -> None:
    for name in IMAGES:
        a, b = getattr(whole, name), getattr(tiled, name)
        assert a.shape == b.shape and a.dtype == b.dtype, name
        # bit for bit (NaN-free float arrays: equal bit patterns)
        assert a.tobytes() == b.tobytes(), f"{name}: {np.count_nonzero(a != b)} pixels differ"
    assert encode_output(whole, "color.png", settings) == encode_output(
        tiled, "color.png", settings
    )


@pytest.mark.parametrize("variant", list(VARIANTS))
def test_stitched_tiles_are_the_one_task_render(variant):
    settings = RenderSettings(width=72, height=61, **VARIANTS[variant])
    whole = render(SCENE, settings)
    assert (whole.labels == 4).any() and (whole.labels == 2).any()  # the big triangle, the sphere
    for tiles in (2, 5):
        rows = split_rows(settings.height, tiles)
        parts = [render(SCENE, settings, rows=r) for r in rows]
        assert [p.depth.shape[0] for p in parts] == [b - a for a, b in rows]
        assert_same(whole, stitch_results(parts), settings)


def test_the_numpy_reference_tiles_exactly_too():
    settings = RenderSettings(width=48, height=40, samples=4, shadows=True)
    whole = render(SCENE, settings, kernels="numpy")
    parts = [render(SCENE, settings, rows=r, kernels="numpy") for r in split_rows(40, 3)]
    assert_same(whole, stitch_results(parts), settings)


def test_render_tiled_in_threads_and_its_stats():
    settings = RenderSettings(width=64, height=64, shading="flat")
    whole = render(SCENE, settings)
    with ThreadPoolExecutor(2) as pool:
        tiled = render_tiled(SCENE, settings, 4, executor=pool, threads=1)
    assert_same(whole, tiled, settings)
    assert tiled.stats["tiles"] == 4
    assert tiled.stats["pixels"] == 64 * 64
    assert tiled.stats["triangles"] == whole.stats["triangles"]


def test_a_tile_sets_up_only_its_triangles_each_as_the_frame_does():
    """Sort-first: the tile's setup is the frame's setup restricted, in order, to the triangles
    whose box overlaps the tile's rows."""
    settings = RenderSettings(width=80, height=64)
    for kernels in KERNELS:
        scene, geometry, camera, _ = set_up(SCENE, settings, _limits())
        tris = transform_and_clip(geometry, camera, 80, 64, kernels)
        full = set_up_triangles(tris, geometry, camera, settings, 80, 64, kernels)
        for rows in ((0, 16), (20, 45), (63, 64)):
            tile = set_up_triangles(tris, geometry, camera, settings, 80, 64, kernels, rows)
            overlaps = (full.box[:, 1] < rows[1]) & (full.box[:, 3] >= rows[0])
            assert 0 < len(tile) == int(overlaps.sum()) < len(full)
            for name in ("edge", "box", "depth_plane", "source", "front", "piece"):
                expected = getattr(full, name)[overlaps]
                if name == "piece":  # rows of the tile's own piece table
                    expected = np.where(expected >= 0, np.cumsum(expected >= 0) - 1, -1)
                np.testing.assert_array_equal(getattr(tile, name), expected, err_msg=name)
            for name in ("sx", "sy", "inv_w", "view_depth", "lam_plane"):
                np.testing.assert_array_equal(
                    getattr(tile, name), getattr(full, name)[:, overlaps], err_msg=name
                )
            np.testing.assert_array_equal(
                tile.bary, full.bary[full.piece[overlaps & (full.piece >= 0)]]
            )


def _limits():
    from renderer.settings import Limits

    return Limits()


def test_where_the_bands_begin_changes_no_pixel(monkeypatch):
    """Depth keys step from each triangle's box (or its 32-pixel tile), never from its band:
    bands of 7 rows draw the frame a band of the whole frame draws."""
    settings = RenderSettings(width=64, height=64, samples=4)
    whole = render(SCENE, settings)
    monkeypatch.setattr(bands, "BAND_PIXELS", 7 * 64 * 2)
    assert len(bands.band_ranges(128, 128)) == 19
    assert_same(whole, render(SCENE, settings), settings)


def test_split_rows_cover_the_frame_in_aligned_bands():
    assert split_rows(100, 1) == [(0, 100)]
    assert split_rows(4096, 2) == [(0, 2048), (2048, 4096)]
    rows = split_rows(1000, 3)
    assert rows[0][0] == 0 and rows[-1][1] == 1000
    assert all(a[1] == b[0] for a, b in zip(rows, rows[1:], strict=False))
    assert all(a % TILE_ROW_ALIGN == 0 for a, _ in rows)
    assert [b - a for a, b in rows] == [336, 336, 328]
    assert split_rows(40, 3) == [(0, 13), (13, 27), (27, 40)]  # too short to align
    assert split_rows(2, 5) == [(0, 1), (1, 2)]  # never an empty tile


def test_every_output_stitches_from_its_tiles_planes():
    settings = RenderSettings(width=40, height=33, samples=4)
    whole = render(SCENE, settings)
    parts = [render(SCENE, settings, rows=r) for r in split_rows(33, 3)]
    for name in OUTPUT_MEDIA_TYPES:
        planes = stitch_planes([output_planes(p, name, settings) for p in parts])
        assert pack_output(name, planes) == encode_output(whole, name, settings), name


@pytest.mark.parametrize("rows", [(0, 0), (5, 3), (-1, 4), (0, 34)])
def test_rows_outside_the_frame_are_refused(rows):
    with pytest.raises(ValueError, match="rows"):
        render(SCENE, RenderSettings(width=8, height=33), rows=rows)

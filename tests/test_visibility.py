"""The sweep-line rasterizer and the classic hidden-surface algorithms against independent
results: the edge-function rasterizer's pixels (triangle by triangle), the z-buffer's image
where an algorithm is exact, analytic depth orders, and the cases where a mode is not exact
(and why)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import settings as hyp_settings
from hypothesis import strategies as st

from bench.scenes import uv_sphere
from renderer.errors import LimitError
from renderer.outputs import encode_output
from renderer.pipeline.camera import resolve_camera
from renderer.pipeline.clip import clip_triangles, guard_band
from renderer.pipeline.geometry import gather_geometry, to_clip
from renderer.pipeline.rasterize import coverage_count, rasterize, setup_triangles
from renderer.render import render
from renderer.scene.model import Mesh, Node, Primitive, Scene
from renderer.scene.primitives import icosphere
from renderer.settings import Limits, RenderSettings
from tests.helpers import camera_at_origin, jittered_grid, mesh_scene, unlit

HIDDEN = ("newell", "warnock", "watkins", "bsp")
CAMERA = camera_at_origin(60)


def _setup(scene: Scene, width: int, height: int, camera: dict = CAMERA):
    settings = RenderSettings(width=width, height=height, camera=camera)
    g = gather_geometry(scene)
    cam = resolve_camera(scene, settings)
    clip = to_clip(g.positions, cam.view, cam.projection)
    tris = clip_triangles(clip, g.faces, guard_band(width, height))
    return setup_triangles(tris, width, height, cam.kind == "perspective")


def _pixels_by_triangle(setup, rasterizer: str) -> dict[int, set[int]]:
    vis = rasterize(setup, 0, setup.height, rasterizer=rasterizer)
    out: dict[int, set[int]] = {}
    for p, r in zip(vis.pixel.tolist(), vis.raster.tolist(), strict=True):
        out.setdefault(r, set()).add(p)
    return out


@pytest.mark.parametrize("seed, size", [(7, (128, 128)), (8, (211, 97)), (9, (64, 173))])
def test_sweep_line_covers_the_edge_functions_pixels_triangle_by_triangle(seed, size):
    setup = _setup(jittered_grid(seed), *size, camera_at_origin(90))
    sweep = _pixels_by_triangle(setup, "sweep_line")
    edges = _pixels_by_triangle(setup, "edge_function")
    assert sweep == edges
    assert len(edges) > 0.6 * len(setup)  # most triangles in the frame cover pixel centres
    # and the grid is still watertight: every pixel centre exactly once
    counts = coverage_count(setup, rasterizer="sweep_line")
    assert counts.min() == 1 and counts.max() == 1


# Vertices on a 1/8-pixel lattice, so that vertices on pixel centres, horizontal and vertical
# edges and edges through pixel centres (the top-left rule's cases) come up often.
_coord = st.integers(min_value=-40, max_value=8 * 24 + 40).map(lambda v: v / 8.0)


@hyp_settings(max_examples=150, deadline=None)
@given(st.lists(st.tuples(_coord, _coord), min_size=3, max_size=3))
def test_sweep_line_matches_edge_functions_on_any_triangle(points):
    # An orthographic camera over [0, 24] × [0, 24] pixels: world x, y are pixel positions.
    pos = np.array([[x, 24.0 - y, -1.0] for x, y in points], np.float32)
    scene = mesh_scene(pos, np.array([[0, 1, 2]]))
    camera = {"eye": [12, 12, 0], "target": [12, 12, -1], "projection": "orthographic", "ymag": 12}
    setup = _setup(scene, 24, 24, camera)
    sweep = coverage_count(setup, rasterizer="sweep_line")
    edges = coverage_count(setup, rasterizer="edge_function")
    assert np.array_equal(sweep, edges)


def _benchmark_sphere(slices: int, stacks: int) -> Scene:
    positions, normals, _, indices = uv_sphere(slices, stacks)
    return mesh_scene(
        positions + np.float32([0, 0, -3.2]), indices.astype(np.int64), normals=normals
    )


def test_sweep_line_on_the_benchmark_sphere_and_the_whole_image_bytes():
    scene = _benchmark_sphere(250, 201)  # sphere_100k: 100,000 triangles
    setup = _setup(scene, 256, 256)
    assert _pixels_by_triangle(setup, "sweep_line") == _pixels_by_triangle(setup, "edge_function")
    assert np.array_equal(coverage_count(setup, rasterizer="sweep_line"), coverage_count(setup))
    for extra in ({}, {"visibility": "painter"}, {"samples": 4, "shading": "gouraud"}):
        settings = RenderSettings(width=160, height=120, camera=CAMERA, **extra)
        edge = render(scene, settings)
        sweep = render(scene, settings.model_copy(update={"rasterizer": "sweep_line"}))
        for name in ("color.png", "depth.exr", "label.png"):
            assert encode_output(sweep, name, settings) == encode_output(edge, name, settings)


# --- the hidden-surface modes ------------------------------------------------------------------


def _scene(polys: list[np.ndarray], faces: list[np.ndarray] | None = None) -> Scene:
    """One node per polygon mesh (positions (V, 3), faces (F, 3)), unlit colours by index."""
    faces = faces or [np.array([[0, 1, 2]])] * len(polys)
    rng = np.random.default_rng(0)
    return Scene(
        meshes=[
            Mesh(primitives=[Primitive(positions=np.asarray(p, np.float32), indices=f, material=i)])
            for i, (p, f) in enumerate(zip(polys, faces, strict=True))
        ],
        materials=[unlit(tuple(rng.uniform(0.1, 1.0, 3))) for _ in polys],
        nodes=[Node(mesh=i) for i in range(len(polys))],
        roots=list(range(len(polys))),
    )


def _random_stack(seed: int, count: int) -> Scene:
    """``count`` random triangles, each in its own depth slab (no two intersect), tilted."""
    rng = np.random.default_rng(seed)
    polys = []
    for k in range(count):
        centre = rng.uniform(-1.2, 1.2, 2)
        corners = centre + rng.uniform(-1.0, 1.0, (3, 2))
        z = -2.0 - 0.1 * k - rng.uniform(0.0, 0.08, 3)  # slab [−2 − 0.1k − 0.08, −2 − 0.1k]
        polys.append(np.column_stack([corners * -z[:, None] / 2.5, z]))
    rng.shuffle(polys)
    return _scene(polys)


def _closed_meshes() -> Scene:
    ico = icosphere(0.8, 2)
    positions, _, _, indices = uv_sphere(24, 12, 0.6)
    cube = np.array(
        [[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)], np.float32
    )
    cube_faces = np.array(
        [
            [0, 1, 3],
            [0, 3, 2],
            [4, 6, 7],
            [4, 7, 5],
            [0, 4, 5],
            [0, 5, 1],
            [2, 3, 7],
            [2, 7, 6],
            [0, 2, 6],
            [0, 6, 4],
            [1, 5, 7],
            [1, 7, 3],
        ]
    )
    rot = np.array([[0.8, 0, 0.6], [0.0, 1, 0], [-0.6, 0, 0.8]], np.float32)
    return _scene(
        [
            ico.positions + np.float32([-0.9, 0.3, -4.0]),
            positions + np.float32([0.7, 0.5, -3.2]),
            cube @ rot.T @ rot.T + np.float32([0.2, -0.7, -3.6]),
        ],
        [ico.indices, indices.astype(np.int64), cube_faces],
    )


def _cyclic_triple() -> Scene:
    """Three strips, each over the next and under the previous: no back-to-front order."""
    strips = []
    for k in range(3):
        angle = 2 * np.pi * k / 3
        d = np.array([np.cos(angle), np.sin(angle)])
        n = np.array([-d[1], d[0]])
        a, b = -1.2 * d, 1.2 * d
        pts = [a - 0.25 * n, b - 0.25 * n, b + 0.25 * n, a + 0.25 * n]
        zs = [-3.0, -3.6, -3.6, -3.0]
        strips.append(np.array([[p[0], p[1], z] for p, z in zip(pts, zs, strict=True)]))
    return _scene(strips, [np.array([[0, 1, 2], [0, 2, 3]])] * 3)


def _penetrating_pair() -> Scene:
    """Triangle A tilts through triangle B: A is nearer on the left, B on the right."""
    return _scene(
        [
            np.array([[-1, -1, -2], [1, -1, -4], [0, 1, -3]]),
            np.array([[-1, -0.8, -3], [1, -0.8, -3], [0, 0.9, -3]]),
        ]
    )


def _assert_same_image(result, reference, what: str) -> None:
    for name in ("triangle_ids", "labels", "depth", "color", "normals"):
        assert np.array_equal(getattr(result, name), getattr(reference, name)), (what, name)


SCENES = {
    "random non-intersecting triangles": lambda: _random_stack(3, 40),
    "closed meshes": _closed_meshes,
    "cyclic overlap": _cyclic_triple,
    "penetrating pair": _penetrating_pair,
}


@pytest.mark.parametrize("scene_name", list(SCENES))
@pytest.mark.parametrize("mode", HIDDEN)
def test_each_mode_gives_the_zbuffers_image(mode, scene_name):
    scene = SCENES[scene_name]()
    settings = RenderSettings(width=120, height=96, camera=CAMERA, shading="flat")
    reference = render(scene, settings)
    result = render(scene, settings.model_copy(update={"visibility": mode}))
    _assert_same_image(result, reference, f"{mode} on {scene_name}")


@pytest.mark.parametrize("scene_name", ["cyclic overlap", "penetrating pair"])
def test_the_painters_failures_are_real_and_newell_and_bsp_split_to_fix_them(scene_name):
    scene = SCENES[scene_name]()
    settings = RenderSettings(width=120, height=96, camera=CAMERA)
    reference = render(scene, settings)
    painter = render(scene, settings.model_copy(update={"visibility": "painter"}))
    assert (painter.triangle_ids != reference.triangle_ids).sum() > 50
    for mode in ("newell", "bsp"):
        result = render(scene, settings.model_copy(update={"visibility": mode}))
        assert result.stats["visibility"]["splits"] >= 1, mode
        assert np.array_equal(result.triangle_ids, reference.triangle_ids), mode


def test_the_nearest_surface_is_the_analytic_one_on_a_stack_of_parallel_quads():
    # Quads parallel to the image plane at z = −2 … −2.9, each shifted right: at every pixel
    # the visible quad is the nearest one (the largest z) whose projection covers the pixel.
    quads, faces = [], []
    for k in range(10):
        z = -2.0 - 0.1 * k
        x0 = -1.0 + 0.12 * k
        quads.append(
            np.array([[x0, -0.6, z], [x0 + 0.8, -0.6, z], [x0 + 0.8, 0.6, z], [x0, 0.6, z]])
        )
        faces.append(np.array([[0, 1, 2], [0, 2, 3]]))
    order = [3, 7, 0, 9, 5, 1, 8, 2, 6, 4]  # scene order unrelated to depth
    scene = _scene([quads[k] for k in order], [faces[k] for k in order])
    w, h = 128, 64
    tan = np.tan(np.radians(30))
    px = ((np.arange(w) + 0.5) / w * 2 - 1) * tan * (w / h)
    expected = np.zeros(w, np.int64)
    for k in reversed(range(10)):  # far to near: nearer quads overwrite
        z = -2.0 - 0.1 * k
        x0 = -1.0 + 0.12 * k
        hit = (px * -z > x0 + 1e-3) & (px * -z < x0 + 0.8 - 1e-3)
        expected[hit] = order.index(k) + 1
    unsure = np.zeros(w, bool)
    for k in range(10):  # pixels within 1e-3 of a quad edge: exactly on the edge, skip
        z = -2.0 - 0.1 * k
        x0 = -1.0 + 0.12 * k
        unsure |= (np.abs(px * -z - x0) <= 1e-3) | (np.abs(px * -z - x0 - 0.8) <= 1e-3)
    for mode in ("zbuffer", "painter", *HIDDEN):
        result = render(scene, RenderSettings(width=w, height=h, camera=CAMERA, visibility=mode))
        row = result.labels[h // 2]
        assert np.array_equal(row[~unsure], expected[~unsure]), mode
        hit = row > 0
        z_expected = 2.0 + 0.1 * np.array([order[i - 1] for i in row[hit]])
        np.testing.assert_allclose(result.depth[h // 2][hit], z_expected, rtol=1e-5)


def test_where_newell_and_bsp_are_not_exact_depth_ties():
    # Two coplanar, overlapping triangles: a depth tie at every shared pixel. The z-buffer
    # breaks ties by the lowest triangle (its packed keys); Warnock and Watkins compare the same
    # keys; Newell and BSP order whole polygons and paint, so one triangle wins the whole
    # overlap by list order (here the second: both are painted, the later over the earlier).
    a = np.array([[-1, -1, -3], [1, -1, -3], [0, 1, -3]])
    b = np.array([[-1, 1, -3], [1, 1, -3], [0, -1, -3]])
    scene = _scene([a, b])
    settings = RenderSettings(width=64, height=64, camera=CAMERA)
    reference = render(scene, settings)
    first = render(scene, settings.model_copy(update={"visibility": "zbuffer"}))
    both = (_only(scene, 0, settings) >= 0) & (_only(scene, 1, settings) >= 0)
    assert both.sum() > 200
    assert (first.triangle_ids[both] == 0).all()  # the lowest triangle wins every tie
    for mode in ("warnock", "watkins"):
        result = render(scene, settings.model_copy(update={"visibility": mode}))
        assert np.array_equal(result.triangle_ids, reference.triangle_ids), mode
    for mode in ("newell", "bsp"):
        result = render(scene, settings.model_copy(update={"visibility": mode}))
        winners = np.unique(result.triangle_ids[both])
        assert winners.size == 1, mode  # one polygon over the whole overlap, by list order
        assert (result.triangle_ids[~both] == reference.triangle_ids[~both]).all(), mode
        np.testing.assert_allclose(result.depth[both], reference.depth[both], rtol=1e-6)


def _only(scene: Scene, node: int, settings: RenderSettings) -> np.ndarray:
    """The triangle ids of a render of one node alone (with its triangle's global id)."""
    alone = Scene(meshes=scene.meshes, materials=scene.materials, nodes=scene.nodes, roots=[node])
    ids = render(alone, settings).triangle_ids
    return np.where(ids >= 0, node, -1)


def test_orthographic_views_and_supersampling():
    scene = _closed_meshes()
    camera = {"eye": [0, 0, 0], "target": [0, 0, -1], "projection": "orthographic", "ymag": 1.6}
    settings = RenderSettings(width=80, height=64, camera=camera, samples=4, shading="flat")
    reference = render(scene, settings)
    for mode in HIDDEN:
        result = render(scene, settings.model_copy(update={"visibility": mode}))
        _assert_same_image(result, reference, mode)


def test_the_fragment_limit_is_a_limit_error_naming_the_setting():
    scene = _cyclic_triple()
    settings = RenderSettings(width=48, height=48, camera=CAMERA)
    for mode in ("newell", "bsp"):
        with pytest.raises(LimitError) as err:
            render(
                scene,
                settings.model_copy(update={"visibility": mode}),
                Limits(max_visibility_fragments=6),
            )
        assert err.value.errors[0]["loc"] == ["settings", "visibility"], mode
        assert "max_visibility_fragments" in err.value.errors[0]["msg"]


def test_the_command_line_takes_every_mode_and_rasterizer(tmp_path):
    import json
    import os
    import subprocess
    import sys
    from pathlib import Path

    from tests.service.test_visibility_modes import PAIR

    (tmp_path / "pair.json").write_text(json.dumps(PAIR))
    root = Path(__file__).resolve().parents[1]

    def run(name: str, extra: dict) -> bytes:
        settings = json.dumps({"width": 64, "height": 48, **extra})
        done = subprocess.run(
            [sys.executable, "-m", "renderer", "pair.json", "-o", f"{name}.png", "--quiet",
             "--settings", settings],
            cwd=tmp_path, capture_output=True, text=True, timeout=120,
            env={**os.environ, "PYTHONPATH": str(root)},
        )  # fmt: skip
        assert done.returncode == 0, done.stderr
        return (tmp_path / f"{name}.png").read_bytes()

    reference = run("zbuffer", {})
    # the other modes as one batch (--frames): one process, each mode named on the command line
    frames = [{"visibility": "painter"}, {"rasterizer": "sweep_line"}]
    frames += [{"visibility": mode} for mode in HIDDEN]
    settings = json.dumps({"width": 64, "height": 48})
    done = subprocess.run(
        [sys.executable, "-m", "renderer", "pair.json", "-o", "modes", "--quiet",
         "--settings", settings, "--frames", json.dumps(frames)],
        cwd=tmp_path, capture_output=True, text=True, timeout=120,
        env={**os.environ, "PYTHONPATH": str(root)},
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    drawn = [(tmp_path / f"modes/frames/{k:04d}/color.png").read_bytes() for k in range(6)]
    assert drawn[0] != reference  # the painter's algorithm gets the pair wrong
    assert drawn[1] == reference, "sweep_line"
    for mode, png in zip(HIDDEN, drawn[2:], strict=True):
        assert png == reference, mode

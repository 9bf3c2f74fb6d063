"""The compiled kernels against the numpy reference (renderer.kernels).

Every scene here is rendered both ways: triangle ids, labels, coverage and depth must be
identical, colour and normals within 1e-5. Stage by stage, the setup arrays must be
bit-identical and the rasterizer's packed keys equal, on jittered grids and random soups.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numba import njit, prange

from renderer.kernels import (
    KERNELS,
    SERIAL_FRAME_PIXELS,
    SERIAL_ITEMS,
    KernelTwins,
    prefers_serial,
    resolve_kernels,
    serial_kernels,
)
from renderer.outputs import color_to_rgba8
from renderer.pipeline.clip import clip_triangles, clip_world_triangles, guard_band
from renderer.pipeline.geometry import to_clip
from renderer.pipeline.rasterize import coverage_count, painter_order, rasterize, setup_triangles
from renderer.render import render
from renderer.scene.native import load_native
from renderer.settings import RenderSettings
from tests.helpers import png_base64, quad_mesh

LIGHTS = [
    {"type": "directional", "direction": [-1, -1, -1], "intensity": 1.5},
    {"type": "point", "position": [2, 2, 2], "intensity": 8.0, "color": [1, 0.8, 0.6]},
]
PERSPECTIVE = {"eye": [0.3, 0.4, 3.0], "target": [0, 0, 0], "yfov_deg": 50}
ORTHO = {"eye": [2, 2, 4], "target": [0, 0, 0], "projection": "orthographic", "ymag": 1.6}


SHAPES = [
    {"type": "sphere", "radius": 0.8, "segments": 48, "rings": 24, "material": 0},
    {"type": "cube", "size": 0.6, "material": 1, "translation": [0.9, 0.2, -0.4]},
    {"type": "torus", "material": 2, "translation": [-0.8, -0.3, 0.3]},
]
MATERIALS = [
    {"color": [0.8, 0.2, 0.2, 1], "roughness": 0.3},
    {"color": [0.2, 0.7, 0.3, 1], "metallic": 0.6, "roughness": 0.5},
    {"kd": [0.2, 0.3, 0.9], "ks": [0.5, 0.5, 0.5], "shininess": 40},
]

CASES = {
    "phong_perspective": ({}, PERSPECTIVE),
    "gouraud": ({"shading": "gouraud"}, PERSPECTIVE),
    "flat": ({"shading": "flat"}, PERSPECTIVE),
    "blinn_phong_orthographic": ({"reflectance": "blinn_phong"}, ORTHO),
    "normals": ({"shading": "normals"}, PERSPECTIVE),
    "unlit_affine": ({"shading": "unlit", "interpolation": "affine"}, PERSPECTIVE),
    "wireframe": ({"shading": "wireframe"}, PERSPECTIVE),
    "painter": ({"visibility": "painter"}, PERSPECTIVE),
    "culled_supersampled": ({"cull_backfaces": True, "samples": 4}, PERSPECTIVE),
    "shadows": ({"shadows": True}, PERSPECTIVE),
    "pbr_perspective": ({"reflectance": "pbr"}, PERSPECTIVE),
    "pbr_orthographic_shadows": ({"reflectance": "pbr", "shadows": True}, ORTHO),
    # The camera inside the scene: triangles cross the near plane and are cut.
    "near_clipped": ({}, {"eye": [0, 0, 0.2], "target": [0, 0, -1], "znear": 0.05}),
}


def _assert_same(a, b) -> None:  # noqa: ANN001 - RenderResults
    assert np.array_equal(a.triangle_ids, b.triangle_ids)
    assert np.array_equal(a.labels, b.labels)
    assert np.array_equal(a.depth, b.depth)  # +inf where empty on both
    np.testing.assert_allclose(a.color, b.color, rtol=0, atol=1e-5)
    np.testing.assert_allclose(a.normals, b.normals, rtol=0, atol=1e-5)


def _both(doc: dict, settings: RenderSettings, monkeypatch: pytest.MonkeyPatch):  # noqa: ANN202
    out = []
    for kernels in ("numpy", "numba"):
        monkeypatch.setenv("RENDER_KERNELS", kernels)  # stages called without the argument
        out.append(render(load_native(doc), settings, kernels=kernels))
    return out


@pytest.mark.parametrize("case", sorted(CASES))
def test_render_is_the_same_with_both_kernels(case: str, monkeypatch: pytest.MonkeyPatch):
    extra, camera = CASES[case]
    doc = {"meshes": SHAPES, "materials": MATERIALS, "lights": LIGHTS, "camera": camera}
    s = RenderSettings(width=96, height=72, **extra)
    a, b = _both(doc, s, monkeypatch)
    assert (a.triangle_ids >= 0).sum() > 500  # the scene is on screen
    _assert_same(a, b)


def test_alpha_mask_and_blend_are_the_same_with_both_kernels(monkeypatch: pytest.MonkeyPatch):
    doc = {
        "meshes": [quad_mesh(-2, 0), quad_mesh(-3, 1, 0.7), quad_mesh(-4, 2, 1.5)],
        "materials": [
            {"color": [0, 0, 1, 0.4], "alpha_mode": "blend"},
            {"color": [1, 0, 0, 0.3], "alpha_mode": "mask"},
            {"color": [0, 1, 0, 1]},
        ],
        "camera": {"eye": [0.2, 0.1, 0], "target": [0, 0, -1]},
    }
    a, b = _both(doc, RenderSettings(width=64, height=48), monkeypatch)
    _assert_same(a, b)


@pytest.mark.parametrize(
    "texture_filter, reflectance",
    [("trilinear", "phong"), ("anisotropic", "phong"), ("summed_area", "phong"),
     ("trilinear", "pbr")],
)  # fmt: skip
def test_textured_scene_is_the_same_with_both_kernels(texture_filter, reflectance, monkeypatch):
    """Base colour, normal and metallic-roughness maps on a grazing plane and a sphere, a
    masked textured quad, vertex-colour-free materials with overrides beside them (under PBR
    the reference's stage path and the fused kernel evaluate the BRDF from the mapped
    metallic and roughness)."""
    rng = np.random.default_rng(5)
    colour = png_base64(rng.integers(0, 256, (32, 32, 3), dtype=np.uint8))
    normal = png_base64(
        np.clip(rng.normal([128, 128, 230], 20, (16, 16, 3)), 0, 255).astype(np.uint8)
    )
    mr = png_base64(rng.integers(0, 256, (8, 8, 3), dtype=np.uint8))
    doc = {
        "meshes": [
            {"type": "plane", "size": 6, "translation": [0, -1, 0], "material": 0},
            {"type": "sphere", "radius": 0.6, "material": 1},
            quad_mesh(-0.5, 2, 0.5),
            {"type": "cube", "size": 0.5, "translation": [1.0, -0.5, 0.3], "material": 3},
        ],
        "materials": [
            {"textures": {"base_color": {"image": colour}, "normal": {"image": normal}}},
            {"textures": {"metallic_roughness": {"image": mr}, "base_color": {"image": colour}}},
            {"alpha_mode": "mask", "textures": {"base_color": {"image": colour}}},
            {"kd": [0.3, 0.3, 0.9], "shininess": 12},
        ],
        "lights": LIGHTS,
        "camera": {"eye": [0.4, 0.3, 2.6], "target": [0, -0.4, 0]},
    }
    s = RenderSettings(width=120, height=80, texture_filter=texture_filter, reflectance=reflectance)
    a, b = _both(doc, s, monkeypatch)
    assert (a.triangle_ids >= 0).sum() > 5000
    _assert_same(a, b)


def _serial_and_parallel(doc: dict, settings: RenderSettings) -> list:
    out = []
    for serial in (True, False):
        with serial_kernels(serial):
            out.append(render(load_native(doc), settings, kernels="numba"))
    return out


@pytest.mark.parametrize("case", sorted(CASES))
def test_the_serial_twins_give_exactly_the_parallel_kernels_frame(case: str):
    """The small-frame path (every kernel's serial twin on the calling thread) and the
    general one (the parallel kernels): every output array bit for bit the same."""
    extra, camera = CASES[case]
    doc = {"meshes": SHAPES, "materials": MATERIALS, "lights": LIGHTS, "camera": camera}
    a, b = _serial_and_parallel(doc, RenderSettings(width=96, height=72, **extra))
    assert (a.triangle_ids >= 0).sum() > 500
    for name in ("color", "depth", "normals", "labels", "triangle_ids"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name


def test_single_thread_or_tiny_frames_and_small_setups_pick_the_serial_twins():
    from renderer.pipeline import rasterize_kernels as rk
    from renderer.pipeline import vertex_kernels as vk

    assert isinstance(rk.rasterize_kernel, KernelTwins)
    assert isinstance(vk.to_clip_kernel, KernelTwins)
    big = SERIAL_FRAME_PIXELS + 1
    assert prefers_serial(64 * 64, threads=2)
    assert prefers_serial(big, threads=1)  # one thread: nothing to fan out to
    assert not prefers_serial(big, threads=2)
    assert not prefers_serial(16 * 16, threads=2, shadows=True)  # 1024² shadow maps
    with serial_kernels(False):
        assert not prefers_serial(16, threads=1)  # an explicit choice wins
    with serial_kernels(True):
        assert prefers_serial(big, threads=2)
    # outside a choice, the vertex and setup kernels go by their vertex or triangle count
    few, many = np.zeros((SERIAL_ITEMS, 3)), np.zeros((SERIAL_ITEMS + 1, 3))
    assert vk.to_clip_kernel.pick((few,)) is vk.to_clip_kernel.serial
    assert vk.to_clip_kernel.pick((many,)) is vk.to_clip_kernel.parallel
    assert rk.setup_kernel.pick((None,) * 5 + (np.arange(10),)) is rk.setup_kernel.serial
    assert rk.rasterize_kernel.pick((few,)) is rk.rasterize_kernel.parallel  # per pixel
    with serial_kernels(False):
        assert vk.to_clip_kernel.pick((few,)) is vk.to_clip_kernel.parallel
    with serial_kernels(True):
        assert rk.rasterize_kernel.pick((few,)) is rk.rasterize_kernel.serial


def _prefix_sums(values, out):  # noqa: ANN001, ANN202 - a parallel kernel that allocates
    for i in prange(values.shape[0]):
        partial = np.zeros(1)
        for j in range(i + 1):
            partial[0] += values[j]
        out[i] = partial[0]


def _doubled(values, out):  # noqa: ANN001, ANN202 - one that does not
    for i in prange(values.shape[0]):
        out[i] = 2.0 * values[i]


def test_serial_twins_run_without_reference_counts_unless_they_allocate():
    from renderer.pipeline import frame_kernels as fk
    from renderer.pipeline import rasterize_kernels as rk

    for twins in (rk.rasterize_kernel, rk.setup_kernel, fk.frame_write_kernel):
        assert twins.serial.targetoptions["_nrt"] is False
    assert rk.sweep_kernel.allocates and "_nrt" not in rk.sweep_kernel.serial.targetoptions

    values = np.array([1.0, 2.0, 3.0, 4.0])
    doubled = KernelTwins(njit(parallel=True)(_doubled))
    out = np.empty(4)
    with serial_kernels(True):
        doubled(values, out)
    assert out.tolist() == [2.0, 4.0, 6.0, 8.0]
    # an allocating kernel not named so still runs, its twin compiled with the runtime
    sums = KernelTwins(njit(parallel=True)(_prefix_sums))
    with serial_kernels(True), pytest.warns(RuntimeWarning, match="_prefix_sums allocates"):
        sums(values, out)
        assert sums.allocates and sums.pick((values, out)) is sums.serial
    assert out.tolist() == [1.0, 3.0, 6.0, 10.0]


FORKED_RENDER = """
import multiprocessing

import numba

from renderer.render import render
from renderer.scene.native import load_native
from renderer.settings import RenderSettings
from tests.helpers import quad_mesh

# a square of side 1 seen orthographically, the view 2 high: the middle 256 × 256 pixels
DOC = {"meshes": [quad_mesh(-1.0, 0, half=0.5)], "materials": [{"color": [0.8, 0.5, 0.2, 1]}],
       "camera": {"eye": [0, 0, 1], "target": [0, 0, -1], "projection": "orthographic",
                  "ymag": 1.0}}


def ids():
    return render(load_native(DOC), RenderSettings(width=512, height=512), threads=2).triangle_ids


def child(queue):
    queue.put(ids().tobytes())


if __name__ == "__main__":
    ours = ids()  # the parallel kernels run here before the fork
    fork = multiprocessing.get_context("fork")
    queue = fork.Queue()
    p = fork.Process(target=child, args=(queue,))
    p.start()
    theirs = queue.get(timeout=120)
    p.join(60)
    print(numba.threading_layer(), p.exitcode, theirs == ours.tobytes(), int((ours >= 0).sum()))
"""


def test_the_tbb_layer_runs_and_a_child_forked_after_parallel_kernels_runs_them_too():
    """pyproject installs tbb on Linux x86-64, and numba uses it (renderer.kernels); the
    worker pool forks its workers from a server that ran parallel kernels, which the layer
    must survive (GNU OpenMP's terminates the child)."""
    import platform
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    done = subprocess.run(
        [sys.executable, "-c", FORKED_RENDER], cwd=root, capture_output=True, text=True,
        timeout=300,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    layer, exitcode, same, covered = done.stdout.split()
    if platform.system() == "Linux" and platform.machine() == "x86_64":
        assert layer == "tbb"
    assert (exitcode, same) == ("0", "True")
    assert int(covered) == 256 * 256


def _map_scene() -> dict:
    """Every texture slot the fused kernel samples, on four materials with different wrap
    modes: a grazing plane (base colour, emissive, occlusion, normal map), a blended sphere
    (metallic-roughness, kd, ks, shininess and alpha maps), a masked quad with vertex colours
    and a textured alpha, an unlit textured cube; directional, point (with a range) and spot
    lights."""
    rng = np.random.default_rng(11)

    def image(size: int, channels: int = 3, mean=None) -> str:  # noqa: ANN001
        if mean is not None:
            px = np.clip(rng.normal(mean, 20, (size, size, channels)), 0, 255).astype(np.uint8)
        else:
            px = rng.integers(0, 256, (size, size, channels), dtype=np.uint8)
        return png_base64(px[..., 0] if channels == 1 else px)

    def tex(img: str, wrap: str, **extra) -> dict:  # noqa: ANN003
        return {"image": img, "wrap_s": wrap, "wrap_t": wrap, **extra}

    colour, rgba, grey = image(32), image(16, 4), image(8, 1)
    quad = quad_mesh(-0.4, 2, 0.6)
    quad["colors"] = [[1, 0.2, 0.2, 1], [0.2, 1, 0.2, 0.5], [0.2, 0.2, 1, 1], [1, 1, 1, 0.9]]
    quad["positions"] = [[x + 0.4, y + 0.5, z] for x, y, z in quad["positions"]]
    return {
        "meshes": [
            {"type": "plane", "size": 6, "translation": [0, -1, 0], "material": 0},
            {"type": "sphere", "radius": 0.6, "material": 1},
            quad,
            {"type": "cube", "size": 0.5, "translation": [1.0, -0.5, 0.3], "material": 3},
        ],
        "materials": [
            {
                "color": [0.9, 0.8, 0.7, 1],
                "emissive": [0.2, 0.1, 0.0],
                "textures": {
                    "base_color": tex(colour, "repeat"),
                    "emissive": tex(image(8), "repeat"),
                    "occlusion": tex(grey, "repeat", scale=0.6),
                    "normal": tex(image(16, mean=[128, 128, 230]), "repeat", scale=0.8),
                },
            },
            {
                "color": [0.8, 0.8, 0.9, 0.7],
                "alpha_mode": "blend",
                "metallic": 0.7,
                "textures": {
                    "metallic_roughness": tex(image(8), "mirrored_repeat"),
                    "kd": tex(colour, "mirrored_repeat"),
                    "ks": tex(image(8), "clamp_to_edge"),
                    "shininess": tex(grey, "mirrored_repeat"),
                    "alpha": tex(grey, "clamp_to_edge"),
                },
            },
            {
                "alpha_mode": "mask",
                "alpha_cutoff": 0.4,
                "textures": {"base_color": tex(rgba, "clamp_to_edge")},
            },
            {"unlit": True, "textures": {"base_color": tex(colour, "mirrored_repeat")}},
        ],
        "lights": [
            *LIGHTS,
            {"type": "point", "position": [-1, 1, 1.5], "intensity": 4.0, "range": 4.0},
            {
                "type": "spot",
                "position": [0.5, 2.5, 1.0],
                "direction": [-0.2, -1, -0.3],
                "intensity": 9.0,
                "inner_cone_deg": 10,
                "outer_cone_deg": 30,
            },
        ],
        "camera": {"eye": [0.4, 0.3, 2.6], "target": [0, -0.4, 0]},
    }


def _environment_png() -> str:
    rng = np.random.default_rng(3)
    return png_base64(rng.integers(0, 256, (16, 32, 3), dtype=np.uint8))


FUSED_CASES = {
    **{f: {"texture_filter": f} for f in ("nearest", "bilinear", "trilinear")},
    **{f: {"texture_filter": f} for f in ("anisotropic", "summed_area")},
    "environment_blinn": {
        "environment": {"image": _environment_png(), "intensity": 1.5, "rotation_deg": 30},
        "reflectance": "blinn_phong",
    },
    "shadows_supersampled": {"shadows": True, "samples": 4},
    "unlit": {"shading": "unlit"},
    "normals": {"shading": "normals"},
}


@pytest.mark.parametrize("case", sorted(FUSED_CASES))
def test_fused_shading_is_the_same_as_the_reference(case: str, monkeypatch: pytest.MonkeyPatch):
    """The fused kernel (renderer.shading.fused) runs these frames; the numpy reference shades
    them stage by stage. A texture transform and a pixel-art sampler (NEAREST: stays nearest
    whatever the setting) are set on the loaded scene, which the native format cannot say."""
    from renderer.pipeline.render import set_up
    from renderer.scene.model import TextureTransform
    from renderer.settings import Limits
    from renderer.shading.shader import Shader

    s = RenderSettings(width=120, height=80, **FUSED_CASES[case])
    out = []
    for kernels in ("numpy", "numba"):
        monkeypatch.setenv("RENDER_KERNELS", kernels)
        scene = load_native(_map_scene())
        plane, sphere = scene.materials[0], scene.materials[1]
        plane.textures["base_color"].transform = TextureTransform(
            offset=(0.1, -0.2), rotation=0.4, scale=(1.5, 0.8)
        )
        sphere.textures["ks"].sampler.mag_filter = "NEAREST"
        if kernels == "numba":
            _, geometry, camera, lights = set_up(scene, s, Limits())
            assert Shader(geometry, lights, camera, s).fused is not None
        out.append(render(scene, s, kernels=kernels))
    a, b = out
    assert (a.triangle_ids >= 0).sum() > 5000
    assert (a.color[..., 3] > 0).sum() > (a.triangle_ids >= 0).sum() * 0.9
    _assert_same(a, b)


def test_unknown_kernels_name_is_refused():
    assert resolve_kernels(None) in KERNELS
    with pytest.raises(ValueError, match="numba, numpy"):
        resolve_kernels("cuda")


def _random_setup(seed: int, n: int, width: int, height: int, cull: bool):  # noqa: ANN202
    rng = np.random.default_rng(seed)
    centres = rng.uniform(-1.2, 1.2, (n, 1, 3)) * [1, 1, 0] + [0, 0, -3]
    vertices = (centres + rng.normal(0, 0.15, (n, 3, 3))).reshape(-1, 3)
    faces = np.arange(3 * n).reshape(n, 3)
    view = np.eye(4)
    f = 1.0 / np.tan(0.4)
    proj = np.array(
        [[f * height / width, 0, 0, 0], [0, f, 0, 0], [0, 0, -1.02, -0.202], [0, 0, -1, 0]]
    )
    clip = to_clip(vertices, view, proj)
    tris = clip_triangles(clip, faces, guard_band(width, height))
    cull_back = np.ones(n, bool) if cull else None
    return [setup_triangles(tris, width, height, True, cull_back, kernels=k) for k in KERNELS]


def _camera_matrices(width: int, height: int, far: bool) -> tuple[np.ndarray, np.ndarray]:
    """A view looking down -z from the origin; a 0.1-10 (or infinite) perspective projection."""
    f = 1.0 / np.tan(0.4)
    p22, p23 = (-1.02, -0.202) if far else (-1.0, -0.2)
    proj = np.array([[f * height / width, 0, 0, 0], [0, f, 0, 0], [0, 0, p22, p23], [0, 0, -1, 0]])
    return np.eye(4), proj


@pytest.mark.parametrize("far", [True, False])
def test_clip_world_triangles_is_the_reference(far: bool):
    """The one-pass kernel (clip positions and both outcodes) and the compaction give the
    reference's arrays, and the hand-placed triangles land where the planes say: inside (kept,
    also when partly outside the viewport but inside the guard band), behind the camera,
    beyond the guard band or the far plane (rejected), across the near plane (cut); a vertex
    whose clip coordinates overflow takes the planes' dot products in both."""
    rng = np.random.default_rng(5)
    n = 2000
    centres = rng.uniform(-4, 4, (n, 1, 3)) * [1, 1, 1.5] + [0, 0, -5]
    random = centres + rng.normal(0, 1.5, (n, 3, 3))
    placed = [
        [[-0.1, 0, -2], [0.1, 0, -2], [0, 0.1, -2]],  # inside: kept
        [[1.0, 0, -2], [1.2, 0, -2], [1.1, 0.1, -2]],  # right of the viewport, in the guard band
        [[-0.1, 0, 2], [0.1, 0, 2], [0, 0.1, 2]],  # behind the camera: rejected
        [[-0.1, 0, 0.5], [0.1, 0, -2], [0, 0.1, -2]],  # across the near plane: cut
        [[1e4, 0, -2], [1.1e4, 0, -2], [1e4, 1, -2]],  # beyond the guard band: rejected
        [[-0.1, 0, -20], [0.1, 0, -20], [0, 0.1, -20]],  # beyond the far plane (if any)
        [[0, 0, -2], [1e308, 1e308, -2], [0, 1, -2]],  # overflows to inf in clip space
    ]
    vertices = np.concatenate([np.asarray(placed, float), random]).reshape(-1, 3)
    faces = np.arange(vertices.shape[0]).reshape(-1, 3)
    view, proj = _camera_matrices(160, 120, far)
    guard = guard_band(160, 120)
    with np.errstate(over="ignore", invalid="ignore"):  # the overflowing vertex, in numpy
        a, b = [clip_world_triangles(vertices, faces, view, proj, guard, far, k) for k in KERNELS]
    for name in ("vertices", "faces", "kept", "pieces", "piece_source", "piece_bary"):
        assert np.array_equal(getattr(a, name), getattr(b, name), equal_nan=True), name
    assert b.kept[:2].tolist() == [0, 1]
    assert 2 not in b.kept and 2 not in b.piece_source
    assert 3 in b.piece_source and 4 not in b.kept and 4 not in b.piece_source
    assert (5 in b.kept) is not far
    assert 100 < b.unclipped < n and b.piece_source.size > 10  # every kind among the random
    inside = clip_world_triangles(vertices[:3], faces[:1], view, proj, guard, far, "numba")
    assert inside.faces is not None and inside.kept.tolist() == [0]


@pytest.mark.parametrize("cull", [False, True])
def test_setup_arrays_are_bit_identical(cull: bool):
    a, b = _random_setup(1, 3000, 160, 120, cull)
    assert len(a) > 1000
    for name in ("edge", "box", "depth_plane", "sx", "sy", "inv_w", "view_depth", "source"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    for name in ("bary", "piece", "front", "lam_plane"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name


def test_a_vertex_in_the_eye_plane_is_cut_away_alike():
    """A vertex with w = 0 (in the camera's plane, view z = 0): the per-vertex viewport
    transform leaves it (no division by zero); its triangles are cut at the near plane and
    set up exactly as the reference sets them up."""
    view, proj = _camera_matrices(64, 48, True)
    vertices = np.array([[0.5, 0.2, 0.0], [-0.4, -0.3, -2.0], [0.6, -0.2, -2.5], [0, 0.4, -2]])
    faces = np.array([[0, 1, 2], [1, 3, 2]])
    tris = clip_world_triangles(vertices, faces, view, proj, guard_band(64, 48), True, "numba")
    assert tris.vertices[0, 3] == 0.0 and tris.piece_source.tolist().count(0) >= 1
    with np.errstate(divide="ignore", invalid="ignore"):  # the reference's w = 0 vertex
        a, b = [setup_triangles(tris, 64, 48, True, kernels=k) for k in KERNELS]
    assert set(b.source.tolist()) == {0, 1}
    for name in ("edge", "box", "depth_plane", "sx", "sy", "inv_w", "view_depth", "source"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 2**31),
    n=st.integers(1, 400),
    width=st.integers(1, 90),
    height=st.integers(1, 70),
    band=st.integers(1, 70),
)
def test_rasterizer_keys_coverage_and_barycentrics_agree(seed, n, width, height, band):
    a, b = _random_setup(seed, n, width, height, False)
    assert np.array_equal(coverage_count(a, kernels="numpy"), coverage_count(b, kernels="numba"))
    for y0 in range(0, height, band):
        y1 = min(height, y0 + band)
        va = rasterize(a, y0, y1, derivatives=True, kernels="numpy")
        vb = rasterize(b, y0, y1, derivatives=True, kernels="numba")
        assert np.array_equal(va.pixel, vb.pixel)
        assert np.array_equal(va.key, vb.key)
        assert np.array_equal(va.depth, vb.depth)
        np.testing.assert_allclose(va.bary, vb.bary, rtol=0, atol=1e-6)
        np.testing.assert_allclose(va.dbary_dx, vb.dbary_dx, rtol=1e-5, atol=1e-7)
        np.testing.assert_allclose(va.dbary_dy, vb.dbary_dy, rtol=1e-5, atol=1e-7)
    a.order = b.order = painter_order(a, np.arange(n, dtype=np.float64))
    pa = rasterize(a, 0, height, painter=True, kernels="numpy")
    pb = rasterize(b, 0, height, painter=True, kernels="numba")
    assert np.array_equal(pa.key, pb.key)


def test_a_jittered_grid_is_covered_exactly_once_by_the_kernel():
    """Independent of the reference: a grid of quads with jittered shared vertices tiles the
    square, so the top-left rule must count every pixel centre inside it exactly once."""
    rng = np.random.default_rng(7)
    n = 12
    g = np.stack(np.meshgrid(np.linspace(-1, 1, n + 1), np.linspace(-1, 1, n + 1)), -1)
    inner = (slice(1, -1), slice(1, -1))
    g[inner] += rng.uniform(-0.3, 0.3, g[inner].shape) * (2 / n)
    verts = np.concatenate([g.reshape(-1, 2), np.full(((n + 1) ** 2, 1), -1.0)], axis=1)
    idx = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    a, b, c, d = idx[:-1, :-1], idx[:-1, 1:], idx[1:, 1:], idx[1:, :-1]
    faces = np.concatenate([np.stack([a, b, c], -1), np.stack([a, c, d], -1)]).reshape(-1, 3)
    clip = np.concatenate([verts, np.ones((verts.shape[0], 1))], axis=1)
    tris = clip_triangles(clip, faces, guard_band(97, 61))
    setup = setup_triangles(tris, 97, 61, True, kernels="numba")
    counts = coverage_count(setup, kernels="numba")
    assert counts.shape == (61, 97)
    assert np.all(counts == 1)


def test_8_bit_encode_gives_the_same_codes_with_both_kernels():
    """Every float32 bin of the sRGB table (and its steps), partial alpha, out-of-range and
    NaN values: the compiled encode gives exactly the reference's codes, its serial twin and
    its parallel kernel alike; so do the tone map's two."""
    from renderer.outputs import tone_mapped

    rng = np.random.default_rng(3)
    color = rng.uniform(-0.2, 1.3, (64, 80, 4)).astype(np.float32)
    color[..., 3] = rng.choice([0.0, 1.0, 0.5, 0.25, 1.2, -0.1], (64, 80))
    color[0, 0, 0] = np.nan
    color[1, :8] = 0.0  # empty pixels (the kernel's shortcut), and negative zeros
    color[2, :8] = -0.0
    color[2, 8:16, :3] = -0.0
    color[3, :4, 3] = 1.0  # opaque pixels out of range (clipped) and NaN
    color[3, :4, :3] = [[1.5, -0.5, np.nan], [0.0, 1.0, 0.5], [-np.inf, np.inf, 1e-30], [2, 0, 0]]
    ramp = np.zeros((256, 1024, 4), np.float32)
    ramp[..., :3] = np.linspace(0, 1, 256 * 1024 * 3, dtype=np.float32).reshape(256, 1024, 3)
    ramp[..., 3] = 1.0
    for image in (color, ramp):
        for space in ("srgb", "linear"):
            with np.errstate(invalid="ignore"):
                expected = color_to_rgba8(image, space, kernels="numpy")
            for serial in (True, False):
                with serial_kernels(serial):
                    got = color_to_rgba8(image, space, kernels="numba")
                assert np.array_equal(got, expected), (space, serial)
    for tone in ("khr_pbr_neutral", "aces"):
        with serial_kernels(True):
            serial_tones = tone_mapped(ramp, 0.5, tone)
        with serial_kernels(False):
            assert np.array_equal(tone_mapped(ramp, 0.5, tone), serial_tones), tone
    # and by hand: linear 0.5 is sRGB code round(255 · (1.055 · 0.5^(1/2.4) − 0.055)) = 188
    half = np.full((1, 1, 4), 0.5, np.float32)
    half[..., 3] = 1.0
    assert color_to_rgba8(half, "srgb", kernels="numba")[0, 0].tolist() == [188, 188, 188, 255]


CACHED_MODULE = """
import numpy as np
from numba import njit


@njit(cache=True)
def plus_one(x):
    return np.full(1, x + 1)
"""

COMPILE_SHARE = """
import sys
import numpy as np
from renderer.kernels import _locked_compiles
import plus_one_module as m

values = {"0": [np.int64(1), np.float64(1.5), np.complex128(2j)],
          "1": [np.float32(2.5), np.int32(3), np.uint8(4)]}[sys.argv[1]]
with _locked_compiles(sys.argv[2]):
    for v in values:
        assert m.plus_one(v)[0] == v + 1
"""

LOAD_ALL = """
import numpy as np
import plus_one_module as m

for v in (np.int64(1), np.float64(1.5), np.complex128(2j), np.float32(2.5), np.int32(3),
          np.uint8(4)):
    got = m.plus_one(v)
    print(got.dtype, got[0])
print(sum(m.plus_one.stats.cache_misses.values()), sum(m.plus_one.stats.cache_hits.values()))
"""


def test_two_processes_compiling_one_cached_function_leave_every_signature_in_its_file(tmp_path):
    """make install compiles in 2 processes (compile_kernels(2)); numba numbers a function's
    cache data files as it saves them, so two processes saving different signatures of one
    function at once could leave its index naming the other's data. Under _locked_compiles
    they take turns: two processes compile 3 signatures each at once, then a third loads all
    6 from the cache (no compile) and each computes x + 1 in its own type."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    (tmp_path / "plus_one_module.py").write_text(CACHED_MODULE)
    locks = tmp_path / "locks"
    locks.mkdir()
    env = {**os.environ, "PYTHONPATH": f"{tmp_path}{os.pathsep}{root}"}
    env.pop("NUMBA_CACHE_DIR", None)
    shares = [
        subprocess.Popen(
            [sys.executable, "-c", COMPILE_SHARE, str(i), str(locks)], cwd=tmp_path, env=env
        )
        for i in (0, 1)
    ]
    assert [p.wait(120) for p in shares] == [0, 0]
    assert len(list((tmp_path / "__pycache__").glob("plus_one_module.plus_one-*.nbc"))) == 6
    done = subprocess.run(
        [sys.executable, "-c", LOAD_ALL], cwd=tmp_path, env=env, capture_output=True, text=True,
        timeout=120,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert done.stdout.split("\n")[:7] == [
        "int64 2",
        "float64 2.5",
        "complex128 (1+2j)",
        "float64 3.5",  # numba's float32 + int64 is float64
        "int64 4",  # and its int32 + int64 int64
        "int64 5",
        "0 6",  # no compile, six loads
    ]


def test_the_compile_processes_take_the_parallel_steps_then_the_twins_from_both_ends():
    """compile_kernels(2)'s shared lists (_compile_phases): per phase (parallel kernels, then
    serial twins) the fused steps in order at the front, for the first process; at the back,
    for the others taking from there, the other steps in order, then the fused steps'
    stand-ins last-first (so neither process waits on a kernel the other is compiling)."""
    from renderer.kernels import WarmUpStep, _compile_phases

    def step(name: str, fused: bool, serial: bool) -> WarmUpStep:
        tag = f"{name}-{'serial' if serial else 'parallel'}"
        return WarmUpStep(lambda: tag, (lambda: tag + "-stand-in") if fused else None, serial)

    steps = [
        step(name, fused, serial)
        for serial in (False, True)
        for name, fused in (("f1", True), ("o1", False), ("f2", True), ("o2", False))
    ]
    phases = [[call() for call in phase] for phase in _compile_phases(steps)]
    for phase, mode in zip(phases, ("parallel", "serial"), strict=True):
        assert phase == [
            f"f1-{mode}",
            f"f2-{mode}",
            f"f1-{mode}-stand-in",
            f"f2-{mode}-stand-in",
            f"o2-{mode}",
            f"o1-{mode}",
        ]

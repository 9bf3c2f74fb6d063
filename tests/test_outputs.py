"""Writers (PNG, 16-bit depth and label PNG, EXR) and the command line."""

from __future__ import annotations

import io
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import OpenEXR
import pytest
from PIL import Image

from renderer.outputs import encode_output, linear_to_srgb, output_warnings
from renderer.render import render
from renderer.scene.native import load_native
from renderer.settings import RenderSettings

ROOT = Path(__file__).resolve().parents[1]
QUAD = {
    "type": "mesh",
    "positions": [[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]],
    "indices": [[0, 1, 2], [0, 2, 3]],
    "material": 0,
}
SCENE = {
    "meshes": [QUAD],
    "materials": [{"color": [0.25, 0.5, 0.75], "unlit": True}],
    "camera": {"eye": [0, 0, 2.5], "target": [0, 0, 0], "projection": "orthographic", "ymag": 2.0},
}


@pytest.fixture(scope="module")
def result():
    return render(
        load_native(SCENE),
        RenderSettings(width=16, height=16, shading="unlit", outputs=["color.png"]),
    )


def _read_exr(data: bytes) -> dict[str, np.ndarray]:
    with OpenEXR.File(io.BytesIO(data), separate_channels=True) as f:
        return {name: np.array(ch.pixels) for name, ch in f.channels().items()}


def test_color_png_is_srgb_rgba8_with_coverage_alpha(result):
    data = encode_output(result, "color.png", RenderSettings())
    img = Image.open(io.BytesIO(data))
    assert img.mode == "RGBA" and img.size == (16, 16)
    px = np.asarray(img)
    # The quad covers the middle 8 × 8 pixels exactly (ymag 2 → 4 pixels per unit).
    assert (px[..., 3] == 255).sum() == 64 and px[4:12, 4:12, 3].min() == 255
    expected = np.rint(linear_to_srgb(np.array([0.25, 0.5, 0.75])) * 255)
    assert np.array_equal(px[8, 8, :3], expected)
    assert np.array_equal(px[8, 8, :3], [137, 188, 225])  # by the IEC 61966-2-1 formula
    linear = Image.open(
        io.BytesIO(encode_output(result, "color.png", RenderSettings(color_space="linear")))
    )
    assert np.array_equal(np.asarray(linear)[8, 8, :3], [64, 128, 191])


def test_depth_png_is_16_bit_millimetres(result):
    img = Image.open(io.BytesIO(encode_output(result, "depth.png", RenderSettings())))
    assert img.mode == "I;16"
    mm = np.asarray(img)
    assert mm[8, 8] == 2500 and mm[0, 0] == 0


def _far_quad(distance: float):
    """The quad ``distance`` m from an orthographic camera, 8 × 8 pixels."""
    scene = {**SCENE, "camera": {**SCENE["camera"], "eye": [0, 0, distance], "zfar": 1e4}}
    return render(load_native(scene), RenderSettings(width=8, height=8, shading="unlit"))


def test_depth_png_saturates_beyond_its_range_and_warns():
    far = _far_quad(100.0)  # 100 m: 100 000 mm, past 65 535
    settings = RenderSettings()
    counts = np.asarray(Image.open(io.BytesIO(encode_output(far, "depth.png", settings))))
    assert counts[4, 4] == 65535  # saturated, not 0 (0 is "no surface")
    (warning,) = output_warnings(far, ["color.png", "depth.png"], settings)
    assert "depth.png" in warning and "65.535 m" in warning and "depth_scale" in warning
    assert output_warnings(far, ["color.png", "depth.exr"], settings) == []  # EXR keeps floats


def test_depth_scale_sets_the_metres_per_count_of_depth_png():
    far = _far_quad(100.0)
    settings = RenderSettings(depth_scale=0.01)  # centimetres: up to 655.35 m
    counts = np.asarray(Image.open(io.BytesIO(encode_output(far, "depth.png", settings))))
    assert counts[4, 4] == 10000 and output_warnings(far, ["depth.png"], settings) == []
    near = _far_quad(2.5)
    tenth = RenderSettings(depth_scale=0.0001)  # 0.1 mm: 25 000 counts at 2.5 m
    counts = np.asarray(Image.open(io.BytesIO(encode_output(near, "depth.png", tenth))))
    assert counts[4, 4] == 25000


def test_label_png_holds_node_index_plus_one(result):
    img = Image.open(io.BytesIO(encode_output(result, "label.png", RenderSettings())))
    labels = np.asarray(img)
    assert img.mode == "I;16" and labels[8, 8] == 1 and labels[0, 0] == 0


def test_exr_channels_read_back_exactly(result):
    channels = _read_exr(encode_output(result, "image.exr", RenderSettings()))
    assert sorted(channels) == ["A", "B", "G", "R", "Z"]
    assert channels["Z"].dtype == np.float32
    assert channels["Z"][8, 8] == np.float32(2.5) and np.isinf(channels["Z"][0, 0])
    assert np.array_equal(channels["R"], result.color[..., 0])
    depth = _read_exr(encode_output(result, "depth.exr", RenderSettings()))
    assert list(depth) == ["Z"] and np.array_equal(depth["Z"], result.depth)
    normal = _read_exr(encode_output(result, "normal.exr", RenderSettings()))
    assert sorted(normal) == ["N.X", "N.Y", "N.Z"] and normal["N.Z"][8, 8] == 1.0


@pytest.mark.skipif(shutil.which("exrheader") is None, reason="exrheader not installed")
def test_exr_is_readable_by_an_independent_tool(result, tmp_path):
    path = tmp_path / "image.exr"
    path.write_bytes(encode_output(result, "image.exr", RenderSettings()))
    out = subprocess.run(["exrheader", str(path)], capture_output=True, text=True, check=True)
    assert "dataWindow" in out.stdout and "(0 0) - (15 15)" in out.stdout
    for channel in ("A", "B", "G", "R", "Z"):
        assert f"{channel}, 32-bit floating-point" in out.stdout


def test_same_input_gives_identical_bytes():
    scene = load_native({**SCENE, "meshes": [{"type": "torus", "material": 0}]})
    settings = RenderSettings(width=40, height=30, samples=4)
    outputs = ("color.png", "depth.png", "image.exr", "depth.exr", "label.png", "normal.exr")
    first = {n: encode_output(render(scene, settings), n, settings) for n in outputs}
    second = {n: encode_output(render(scene, settings), n, settings) for n in outputs}
    assert first == second


def test_cli_renders_a_native_scene_with_depth_and_timing(tmp_path):
    scene = tmp_path / "scene.json"
    scene.write_text(json.dumps(SCENE))
    out, depth = tmp_path / "out.png", tmp_path / "depth.exr"
    settings = json.dumps({"width": 16, "height": 16, "shading": "unlit"})
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "renderer",
            str(scene),
            "-o",
            str(out),
            "--depth",
            str(depth),
            "--settings",
            settings,
            "--time",
            "2",
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
    )
    timing = json.loads(proc.stdout.strip().splitlines()[-1])
    assert set(timing) == {"median_ms", "min_ms", "triangles", "pixels"}
    assert timing["triangles"] == 2 and timing["pixels"] == 256
    assert np.asarray(Image.open(out))[8, 8, 3] == 255
    assert _read_exr(depth.read_bytes())["Z"][8, 8] == np.float32(2.5)


def test_cli_reports_bad_input_without_a_traceback(tmp_path):
    scene = tmp_path / "scene.json"
    scene.write_text(json.dumps({"meshes": [{**QUAD, "indices": [[0, 1, 9]]}]}))
    proc = subprocess.run(
        [sys.executable, "-m", "renderer", str(scene), "-o", str(tmp_path / "x.png")],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2
    assert "scene.meshes.0.indices" in proc.stderr and "Traceback" not in proc.stderr
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "renderer",
            str(scene),
            "-o",
            "x.png",
            "--settings",
            '{"samples": 3}',
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2 and "settings.samples" in proc.stderr


@pytest.mark.parametrize(
    "shape,dtype",
    [
        ((37, 53, 4), np.uint8),
        ((20, 31, 3), np.uint8),
        ((19, 23), np.uint16),
        ((5, 7), np.uint8),
        ((1, 1, 4), np.uint8),
        ((601, 700, 4), np.uint8),
        ((1031, 1000), np.uint16),
    ],
)
def test_png_writer_round_trips_through_pillow_and_pngcheck(shape, dtype, tmp_path):
    from renderer.outputs import encode_png

    rng = np.random.default_rng(1)
    array = rng.integers(0, np.iinfo(dtype).max + 1, shape, dtype=dtype)
    data = encode_png(array)
    assert np.array_equal(np.asarray(Image.open(io.BytesIO(data))), array)
    assert encode_png(array) == data
    if shutil.which("pngcheck"):
        path = tmp_path / "x.png"
        path.write_bytes(data)
        out = subprocess.run(["pngcheck", str(path)], capture_output=True, text=True)
        assert out.returncode == 0 and out.stdout.startswith("OK")


def test_srgb_encoding_is_exactly_the_formula_at_every_code_step():
    from renderer.outputs import encode_srgb8

    s = (np.arange(1, 256) - 0.5) / 255.0
    steps = np.where(s <= 0.04045, s / 12.92, ((s + 0.055) / 1.055) ** 2.4).astype(np.float32)
    around = np.concatenate(
        [
            np.nextafter(steps, -np.inf),
            steps,
            np.nextafter(steps, np.inf),
            np.linspace(0, 1, 100_001, dtype=np.float32),
            np.float32([-1.0, -0.0, 0.0, 1.0, 2.0, 1e-30]),
        ]
    )
    expected = np.rint(linear_to_srgb(around.astype(np.float64)) * 255).astype(np.uint8)
    assert np.array_equal(encode_srgb8(around), expected)


def test_big_colour_images_convert_the_same_in_two_threads():
    from renderer.outputs import _color_to_rgba8, color_to_rgba8

    rng = np.random.default_rng(5)
    color = rng.random((700, 500, 4)).astype(np.float32)
    color[..., 3] = np.where(rng.random((700, 500)) < 0.3, 0.5, 1.0)
    color[..., :3] *= color[..., 3:]
    assert np.array_equal(color_to_rgba8(color), _color_to_rgba8(color, "srgb"))

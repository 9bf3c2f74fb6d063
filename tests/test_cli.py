"""The command line, run as a user runs it (subprocess; a pseudo-terminal for the progress
bar): --settings as JSON text or @file, errors naming the option, no silent mkdir, the summary
line, --quiet, and --help listing every settings field with its default."""

from __future__ import annotations

import json
import os
import pty
import select
import subprocess
import sys
import time
from pathlib import Path

import pytest

from renderer.settings import RenderSettings

ROOT = Path(__file__).resolve().parents[1]


def cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "renderer", *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )


SMALL = '{"width": 48, "height": 32}'


def test_settings_as_text_and_as_file_and_a_summary_line(tmp_path):
    done = cli("--demo", "a.png", "--settings", SMALL, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "a.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    size = (tmp_path / "a.png").stat().st_size
    line = done.stderr.strip().splitlines()[-1]
    assert line.startswith("wrote a.png (") and "triangles" in line and " s," in line, line
    assert f"{size} B" in line or "KB" in line
    (tmp_path / "s.json").write_text('{"width": 40, "height": 20, "shading": "flat"}')
    from_file = cli("--demo", "b.png", "--settings", "@s.json", "--quiet", cwd=tmp_path)
    assert from_file.returncode == 0 and from_file.stderr == "", from_file.stderr
    from PIL import Image

    assert Image.open(tmp_path / "b.png").size == (40, 20)


def test_tiles_render_the_same_files_side_by_side(tmp_path):
    settings = '{"width": 64, "height": 50, "samples": 4, "shadows": true}'
    whole = cli("--demo", "a.png", "--depth", "a.exr", "--settings", settings, cwd=tmp_path)
    assert whole.returncode == 0, whole.stderr
    split = cli(
        "--demo", "b.png", "--depth", "b.exr", "--settings", settings, "--tiles", "3",
        cwd=tmp_path,
    )  # fmt: skip
    assert split.returncode == 0, split.stderr
    assert (tmp_path / "a.png").read_bytes() == (tmp_path / "b.png").read_bytes()
    assert (tmp_path / "a.exr").read_bytes() == (tmp_path / "b.exr").read_bytes()
    bad = cli("--demo", "c.png", "--tiles", "0", cwd=tmp_path)
    assert bad.returncode == 2 and "--tiles must be at least 1" in bad.stderr


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (["--settings", "{width: 3}"], "error: --settings: not valid JSON"),
        (["--settings", "@missing.json"], "error: --settings: cannot read 'missing.json'"),
        (["--settings", "[1]"], "error: --settings: must be a JSON object"),
        (["--settings", '{"samples": 3}'], "error: --settings: settings.samples: samples must"),
    ],
)
def test_bad_settings_name_the_option(tmp_path, args, expected):
    done = cli("--demo", "a.png", *args, cwd=tmp_path)
    assert done.returncode == 2 and done.stderr.startswith(expected), done.stderr
    assert "Value error" not in done.stderr and not (tmp_path / "a.png").exists()


def test_output_into_a_missing_directory_is_an_error(tmp_path):
    done = cli("--demo", "nowhere/a.png", "--settings", SMALL, cwd=tmp_path)
    assert done.returncode == 2
    assert done.stderr.strip() == "error: --demo: directory 'nowhere' does not exist"
    scene = tmp_path / "s.json"
    scene.write_text(json.dumps({"meshes": [{"type": "cube"}]}))
    done = cli("s.json", "-o", "out/x.png", cwd=tmp_path)
    assert done.returncode == 2 and "error: -o: directory 'out' does not exist" in done.stderr
    done = cli("s.json", "-o", "x.png", "--depth", "d/x.exr", cwd=tmp_path)
    assert done.returncode == 2 and "error: --depth: directory 'd' does not exist" in done.stderr
    assert not (tmp_path / "out").exists() and not (tmp_path / "x.png").exists()


def test_help_lists_every_setting_with_its_default(tmp_path):
    text = cli("--help", cwd=tmp_path).stdout
    for name, field in RenderSettings.model_fields.items():
        default = field.get_default(call_default_factory=True)
        if hasattr(default, "model_dump"):
            default = default.model_dump(mode="json")
        shown = "null" if default is None else json.dumps(default)
        assert any(line.split()[:1] == [name] and shown in line for line in text.splitlines()), (
            name,
            shown,
        )
    assert "--quiet" in text and "@file.json" in text


def test_progress_bar_on_a_terminal_only(tmp_path):
    """A render over a second on a TTY: the bar (rows, then encoding) on stderr, erased before
    the summary; the same render with stderr a pipe shows no bar."""
    slow = '{"width": 1024, "height": 1024, "samples": 9}'
    args = [sys.executable, "-m", "renderer", "--demo", "big.png", "--threads", "1"]
    master, slave = pty.openpty()
    proc = subprocess.Popen(
        [*args, "--settings", slow],
        cwd=tmp_path,
        stdout=subprocess.DEVNULL,
        stderr=slave,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )
    os.close(slave)
    seen = b""
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        ready, _, _ = select.select([master], [], [], 0.5)
        if ready:
            try:
                chunk = os.read(master, 4096)
            except OSError:
                break
            if not chunk:
                break
            seen += chunk
        elif proc.poll() is not None:
            break
    proc.wait(timeout=30)
    os.close(master)
    text = seen.decode()
    assert proc.returncode == 0, text
    assert "rendering [" in text and "% of rows" in text, text
    assert "encoding color.png" in text, text
    assert text.rstrip().splitlines()[-1].split("\x1b[2K")[-1].startswith("wrote big.png")
    piped = cli("--demo", "big2.png", "--settings", SMALL, cwd=tmp_path)
    assert "rendering [" not in piped.stderr and "\r" not in piped.stderr


def test_npr_settings_from_the_command_line(tmp_path):
    """Toon shading with a one-band ramp and red outlines (issue 11): the unit cube's front
    face, seen face-on under a light along the view, is the ramp's colour inside a red ring."""
    import numpy as np
    from PIL import Image

    from tests.helpers import png_base64

    scene = {
        "meshes": [{"type": "cube", "material": 0}],
        "materials": [{"color": [1, 1, 1, 1], "metallic": 0}],
        "lights": [{"type": "directional", "direction": [0, 0, -1]}],
        "camera": {"eye": [0, 0, 3], "target": [0, 0, 0]},
    }
    (tmp_path / "cube.json").write_text(json.dumps(scene))
    ramp = png_base64(np.array([[[40, 90, 250]]], np.uint8))
    settings = {
        "width": 64,
        "height": 64,
        "shading": "toon",
        "ambient": [0, 0, 0],
        "toon": {"ramp": ramp},
        "outlines": {"color": [1, 0, 0, 1]},
    }
    (tmp_path / "s.json").write_text(json.dumps(settings))
    done = cli("cube.json", "-o", "toon.png", "--settings", "@s.json", "--quiet", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    rgba = np.asarray(Image.open(tmp_path / "toon.png"))
    half = 0.5 / 2.5 / np.tan(np.radians(22.5)) * 32  # the face's half side in pixels
    c = np.abs(np.arange(64) + 0.5 - 32)
    extent = np.maximum(*np.meshgrid(c, c))
    assert (rgba[extent < half - 1.5] == [40, 90, 250, 255]).all()
    red = (rgba == [255, 0, 0, 255]).all(axis=-1)
    assert red.any() and (np.abs(extent[red] - half) < 1.5).all()


def test_a_turntable_batch_writes_the_frames_layout(tmp_path):
    """``--turntable 4 --elevation 0`` around a look-at camera at (0, 0, 4): frame k sees the
    cube's k-th side face (tests/helpers.py CUBE_FACES) and is byte for byte the single render
    from 4·(sin 90k°, 0, cos 90k°)."""
    from tests.helpers import CUBE_FACES, FACE_COLOURS
    from tests.service.images import png

    (tmp_path / "cube.json").write_text(json.dumps(CUBE_FACES))
    base = {"width": 24, "height": 24, "shading": "unlit", "camera": {"eye": [0, 0, 4]}}
    done = cli(
        "cube.json", "--turntable", "4", "--elevation", "0", "-o", "out",
        "--settings", json.dumps(base), cwd=tmp_path,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert "wrote 4 frames (8 files" in done.stderr.splitlines()[-1]
    files = sorted(str(p.relative_to(tmp_path / "out")) for p in (tmp_path / "out").rglob("*.*"))
    assert files == [f"frames/{k:04d}/{n}" for k in range(4) for n in ("color.png", "depth.exr")]
    for k, eye in enumerate(([0, 0, 4], [4, 0, 0], [0, 0, -4], [-4, 0, 0])):
        frame = (tmp_path / "out" / f"frames/{k:04d}/color.png").read_bytes()
        expected = (*(round(255 * c) for c in FACE_COLOURS[k]), 255)
        assert tuple(int(v) for v in png(frame)[12, 12]) == expected
        single = {**base, "camera": {"eye": eye}}
        alone = cli("cube.json", "-o", f"{k}.png", "--settings", json.dumps(single), cwd=tmp_path)
        assert alone.returncode == 0, alone.stderr
        assert (tmp_path / f"{k}.png").read_bytes() == frame


def test_a_frames_file_and_its_errors(tmp_path):
    (tmp_path / "cube.json").write_text(json.dumps(CUBE_FACES_TEXT))
    (tmp_path / "frames.json").write_text('[{"width": 8}, {"width": 16, "outputs_": 1}]')
    bad = cli("cube.json", "--frames", "@frames.json", "-o", "out", cwd=tmp_path)
    assert bad.returncode == 2
    assert "error: settings.frames.1.outputs_: Extra inputs are not permitted" in bad.stderr
    assert not (tmp_path / "out").exists()  # nothing rendered before every frame is valid
    (tmp_path / "frames.json").write_text('[{"width": 8, "height": 8}, {"width": 16}]')
    done = cli("cube.json", "--frames", "@frames.json", "-o", "out", "--quiet", cwd=tmp_path)
    assert done.returncode == 0 and done.stderr == "", done.stderr
    from PIL import Image

    assert Image.open(tmp_path / "out/frames/0000/color.png").size == (8, 8)
    assert Image.open(tmp_path / "out/frames/0001/color.png").size == (16, 512)
    both = cli("cube.json", "--frames", "[{}]", "--turntable", "2", "-o", "x", cwd=tmp_path)
    assert both.returncode == 2 and "give one of them" in both.stderr


CUBE_FACES_TEXT = {"meshes": [{"type": "cube"}]}


def test_compile_kernels_takes_a_number_of_processes_of_at_least_one(tmp_path):
    done = cli("--compile-kernels", "0", cwd=tmp_path)
    assert done.returncode == 2
    assert "--compile-kernels JOBS must be at least 1" in done.stderr

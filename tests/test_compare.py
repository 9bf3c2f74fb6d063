"""renderer.compare: presets from the settings' Literals, variants merged and validated with
their errors located, captions, the sheet's layout worked out by hand, cells copied byte for
byte, caption text only in the caption areas; and ``python -m renderer --compare``."""

from __future__ import annotations

import io
import json
from pathlib import Path
from typing import get_args

import numpy as np
import pytest
from PIL import Image

from renderer import settings as settings_module
from renderer.compare import (
    CAPTION_LINES,
    CELL_GAP,
    PRESETS,
    _font,
    caption,
    caption_height,
    contact_sheet,
    preset_variants,
    resolve_variants,
    sheet_layout,
    variant_settings,
    wrap_caption,
)
from renderer.errors import LimitError, SettingsError
from renderer.settings import Limits, RenderSettings
from tests.test_cli import cli

LITERALS = {
    "shading": settings_module.Shading,
    "texture_filter": settings_module.TextureFilter,
    "interpolation": settings_module.Interpolation,
    "visibility": settings_module.Visibility,
    "reflectance": settings_module.Reflectance,
}


def test_each_preset_is_exactly_its_literal():
    assert set(PRESETS) == set(LITERALS)
    for name, literal in LITERALS.items():
        assert preset_variants(name) == [{name: v} for v in get_args(literal)]


def test_variants_merge_over_the_base_and_captions_name_what_they_set():
    base = RenderSettings(width=30, height=20, wireframe={"line_color": [1, 0, 0, 1]})
    variants = variant_settings(
        base, [{}, {"shading": "wireframe", "wireframe": {"line_width": 3}}]
    )
    assert variants[0].settings == base and variants[0].caption == "base"
    second = variants[1].settings
    assert second.wireframe.line_width == 3 and second.wireframe.line_color == [1, 0, 0, 1]
    assert (second.width, second.height, second.shading) == (30, 20, "wireframe")
    assert variants[1].caption == "shading: wireframe, wireframe.line_width: 3"
    assert caption({"environment": {"image": "A" * 100}}) == "environment.image: " + "A" * 23 + "…"


@pytest.mark.parametrize(
    ("variants", "preset", "error", "loc"),
    [
        ([{}, {"shading": "glossy"}], None, SettingsError, ["variants", 1, "shading"]),
        ([{"samples": 3}], None, SettingsError, ["variants", 0, "samples"]),
        ([{"outputs": ["depth.exr"]}], None, SettingsError, ["variants", 0, "outputs"]),
        ([{"width": 9000}], None, LimitError, ["variants", 0, "width"]),
        ([{"width": 4096, "height": 4096}, {}], None, LimitError, ["variants"]),
        ([{}] * 13, None, LimitError, ["variants"]),
        (None, "colour", SettingsError, ["preset"]),
        (None, None, SettingsError, ["variants"]),
        ([], None, SettingsError, ["variants"]),
        (["flat"], None, SettingsError, ["variants", 0]),
    ],
)
def test_bad_variants_are_located(variants, preset, error, loc):
    with pytest.raises(error) as caught:
        variant_settings(RenderSettings(), resolve_variants(variants, preset, Limits()))
    assert caught.value.errors[0]["loc"] == loc


def test_layout_by_hand():
    text = caption_height()
    (height, width), cells = sheet_layout([(10, 20), (30, 5), (10, 10)], columns=2)
    # cells 20 wide (the widest), 30 + text tall (the tallest), gaps of CELL_GAP
    assert width == CELL_GAP + 2 * (20 + CELL_GAP)
    assert height == CELL_GAP + 2 * (30 + text + CELL_GAP)
    assert cells[0].image == (CELL_GAP, CELL_GAP, 20, 10)
    assert cells[1].image == (2 * CELL_GAP + 20, CELL_GAP, 5, 30)
    assert cells[2].image == (CELL_GAP, 2 * CELL_GAP + 30 + text, 10, 10)
    assert cells[2].caption == (CELL_GAP, 2 * CELL_GAP + 30 + text + 30, 20, text)
    assert sheet_layout([(4, 4)] * 5)[1][3].image[0] == CELL_GAP  # ⌈√5⌉ = 3 columns


def test_sheet_copies_the_cells_and_draws_captions_only_in_their_areas():
    rng = np.random.default_rng(1)
    images = [rng.integers(0, 256, (h, w, 4), dtype=np.uint8) for h, w in ((24, 40), (16, 32))]
    captions = ["shading: flat", "samples: 16, texture_filter: anisotropic, interpolation: affine"]
    sheet = contact_sheet(images, captions)
    (height, width), cells = sheet_layout([(24, 40), (16, 32)])
    assert sheet.shape == (height, width, 4) and sheet.dtype == np.uint8
    covered = np.zeros((height, width), bool)
    for image, cell in zip(images, cells, strict=True):
        x, y, w, h = cell.image
        assert np.array_equal(sheet[y : y + h, x : x + w], image)
        covered[y : y + h, x : x + w] = True
        cx, cy, cw, ch = cell.caption
        area = sheet[cy : cy + ch, cx : cx + cw]
        assert (area[..., 0] < 128).sum() > 10  # black text on white
        covered[cy : cy + ch, cx : cx + cw] = True
    assert (sheet[~covered] == 255).all()
    assert np.array_equal(sheet, contact_sheet(images, captions))  # deterministic


def test_captions_wrap_to_the_cell():
    text = "shading: flat, samples: 16, texture_filter: anisotropic, interpolation: affine"
    lines = wrap_caption(text, 60)
    assert len(lines) == CAPTION_LINES and lines[-1].endswith("…")
    assert all(_font().getlength(line) <= 60 for line in lines)
    assert wrap_caption("shading: flat", 400) == ["shading: flat"]


def _png(path: Path) -> np.ndarray:
    return np.array(Image.open(io.BytesIO(path.read_bytes())))


def test_cli_compare_file_cells_are_the_single_renders(tmp_path):
    base = {"width": 36, "height": 28}
    variants = [{"shading": "flat"}, {"samples": 4, "width": 20}]
    (tmp_path / "v.json").write_text(json.dumps(variants))
    done = cli(
        "--demo", "sheet.png", "--compare", "@v.json", "--settings", json.dumps(base), cwd=tmp_path
    )
    assert done.returncode == 0, done.stderr
    assert "2 variants" in done.stderr
    sheet = _png(tmp_path / "sheet.png")
    (height, width), cells = sheet_layout([(28, 36), (28, 20)])
    assert sheet.shape == (height, width, 4)
    for index, (variant, cell) in enumerate(zip(variants, cells, strict=True)):
        one = cli(
            "--demo", f"{index}.png", "--settings", json.dumps({**base, **variant}), cwd=tmp_path
        )
        assert one.returncode == 0, one.stderr
        x, y, w, h = cell.image
        assert np.array_equal(sheet[y : y + h, x : x + w], _png(tmp_path / f"{index}.png"))


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (["--compare", "colour"], "error: --compare: 'colour' is neither a preset"),
        (["--compare", "[{"], "error: --compare: not valid JSON"),
        (["--compare", '[{"shading": "x"}]'], "error: variants.0.shading: "),
        (["--compare", "@none.json"], "error: --compare: cannot read 'none.json'"),
    ],
)
def test_cli_compare_errors_name_the_option(tmp_path, args, expected):
    done = cli("--demo", "sheet.png", *args, cwd=tmp_path)
    assert done.returncode == 2 and done.stderr.startswith(expected), done.stderr
    assert not (tmp_path / "sheet.png").exists()

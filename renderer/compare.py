"""Side-by-side comparisons: one scene, several settings variants, one labelled contact sheet.

Pure functions on settings and arrays, shared by the CLI (``--compare``) and the service
(``POST /v1/compare``):

- :func:`preset_variants` turns a preset name (``shading``, ``texture_filter``,
  ``interpolation``, ``visibility``, ``reflectance``) into one variant per value of that
  setting's Literal type in :mod:`renderer.settings` (the one definition: a value added there
  is a cell here);
- :func:`variant_settings` merges each partial variant over the base settings and validates
  it, errors located at ``["variants", i, field]``;
- :func:`caption` is the text under a cell: the settings the variant sets;
- :func:`sheet_layout` and :func:`contact_sheet` place the images in a grid, each with its
  caption beneath in Pillow's built-in font (deterministic: the same images and captions give
  the same bytes);
- :func:`render_sheet` is the library's one call (the CLI's and docs/make_lecture.py's):
  every variant rendered in turn in this process, then the sheet.
"""

from __future__ import annotations

import functools
import json
import math
import typing
from dataclasses import dataclass
from typing import Any, Literal, get_args

import numpy as np
from pydantic import ValidationError

from renderer.batch import BATCH_FIELDS
from renderer.errors import LimitError, SettingsError
from renderer.settings import Limits, RenderSettings, check_limits, merge_settings

__all__ = ["merge_settings"]  # the one merge of partial settings (renderer.settings), used here

PresetName = Literal["shading", "texture_filter", "interpolation", "visibility", "reflectance"]
PRESETS: tuple[str, ...] = get_args(PresetName)
"""Each preset is the name of a settings field whose type is a Literal."""

SHEET_ONLY_FIELDS = ("format", "outputs")
"""Settings a compare does not take: every cell is the 8-bit colour image (color.png)."""

CELL_GAP = 8
"""Pixels between cells and around the sheet."""
CAPTION_PAD = 4
"""Pixels between an image and its caption's first line, and after the last."""
CAPTION_INSET = 2
"""Pixels kept free left and right of the text (antialiased glyphs overhang their advance)."""
CAPTION_LINES = 3
"""Lines a caption may take; longer captions end in an ellipsis."""
FONT_SIZE = 12
SHEET_BACKGROUND = (255, 255, 255, 255)
CAPTION_COLOR = (0, 0, 0, 255)


def preset_values(preset: str) -> tuple[str, ...]:
    """The values of the Literal type of the settings field ``preset`` (its default first)."""
    if preset not in PRESETS:
        raise SettingsError(["preset"], f"unknown preset {preset!r}: one of {', '.join(PRESETS)}")
    annotation = RenderSettings.model_fields[preset].annotation
    for arg in (annotation, *typing.get_args(annotation)):
        if typing.get_origin(arg) is Literal:
            return tuple(str(v) for v in typing.get_args(arg))
    raise TypeError(f"settings field {preset!r} is not a Literal")  # a programming error


def preset_variants(preset: str) -> list[dict[str, Any]]:
    """One partial settings object per value of the preset's setting: ``[{"shading": "phong"},
    {"shading": "gouraud"}, ...]``."""
    return [{preset: value} for value in preset_values(preset)]


@dataclass(frozen=True)
class Variant:
    """One cell of a comparison: its validated settings and its caption."""

    settings: RenderSettings
    caption: str


def resolve_variants(
    variants: list[Any] | None, preset: str | None, limits: Limits | None = None
) -> list[dict[str, Any]]:
    """The partial settings of each cell: ``variants`` as given, or the preset's.

    Raises :class:`SettingsError` (``["variants"]`` / ``["preset"]``) when neither or both
    are given or ``variants`` is not a non-empty list of objects, and :class:`LimitError`
    (``["variants"]``) when there are more than ``limits.max_compare_variants``.
    """
    if (variants is None) == (preset is None):
        raise SettingsError(["variants"], "give either 'variants' (a list) or 'preset'")
    if preset is not None:
        if not isinstance(preset, str):
            raise SettingsError(["preset"], f"must be one of {', '.join(PRESETS)}")
        chosen = preset_variants(preset)
    else:
        if not isinstance(variants, list) or not variants:
            raise SettingsError(["variants"], "must be a non-empty list of settings objects")
        for index, item in enumerate(variants):
            if not isinstance(item, dict):
                raise SettingsError(["variants", index], "must be a settings object")
        chosen = variants
    limits = limits or Limits()
    if len(chosen) > limits.max_compare_variants:
        raise LimitError(
            ["variants"],
            f"{len(chosen)} variants > max_compare_variants = {limits.max_compare_variants}",
        )
    return chosen


def variant_settings(
    base: RenderSettings,
    variants: list[dict[str, Any]],
    limits: Limits | None = None,
    *,
    strict: bool = True,
) -> list[Variant]:
    """Each variant merged over ``base`` and validated, with its caption.

    Errors name the variant: a pydantic error on field ``shading`` of variant 2 becomes a
    :class:`SettingsError` at ``["variants", 2, "shading"]``; a value over a limit a
    :class:`LimitError` there too; all the cells' pixels together over
    ``limits.max_compare_pixels`` a :class:`LimitError` at ``["variants"]``.
    """
    limits = limits or Limits()
    for name in SHEET_ONLY_FIELDS:
        if name in base.model_fields_set:
            raise SettingsError(
                ["settings", name], "a compare sheet is always a PNG of the colour images"
            )
    for name in BATCH_FIELDS:
        if name in base.model_fields_set and getattr(base, name) is not None:
            raise SettingsError(["settings", name], "a compare cell is one render, not a batch")
    base_raw = base.model_dump(mode="json", exclude_unset=True)
    out: list[Variant] = []
    errors: list[dict[str, Any]] = []
    for index, variant in enumerate(variants):
        for name in BATCH_FIELDS:
            if name in variant:
                errors.append(
                    {"loc": ["variants", index, name], "msg": "a compare cell is one render"}
                )
        for name in SHEET_ONLY_FIELDS:
            if name in variant:
                errors.append(
                    {
                        "loc": ["variants", index, name],
                        "msg": "a compare sheet is always a PNG of the colour images",
                    }
                )
        try:
            settings = RenderSettings.model_validate(
                merge_settings(base_raw, variant), strict=strict
            )
        except ValidationError as exc:
            for item in exc.errors(include_url=False, include_context=False, include_input=False):
                msg = str(item["msg"]).removeprefix("Value error, ")  # pydantic's decoration
                errors.append({"loc": ["variants", index, *item.get("loc", ())], "msg": msg})
            continue
        try:
            check_limits(settings, limits)
        except LimitError as exc:  # check_limits names ["settings", field]
            first = exc.errors[0]
            raise LimitError(["variants", index, *list(first["loc"])[1:]], first["msg"]) from None
        out.append(Variant(settings, caption(variant)))
    if errors:
        first, *more = errors
        raise SettingsError(first["loc"], first["msg"], more=more)
    pixels = sum(v.settings.width * v.settings.height for v in out)
    if pixels > limits.max_compare_pixels:
        raise LimitError(
            ["variants"],
            f"{pixels} pixels in all cells > max_compare_pixels = {limits.max_compare_pixels}",
        )
    return out


def _flatten(prefix: str, value: Any) -> list[tuple[str, Any]]:
    if isinstance(value, dict) and (value or not prefix):
        items: list[tuple[str, Any]] = []
        for key, inner in value.items():
            items += _flatten(f"{prefix}.{key}" if prefix else str(key), inner)
        return items
    return [(prefix, value)]


def _short(value: Any, most: int = 24) -> str:
    text = value if isinstance(value, str) else json.dumps(value, separators=(",", ":"))
    return text if len(text) <= most else text[: most - 1] + "…"


def caption(variant: dict[str, Any]) -> str:
    """The settings a variant sets, ``name: value`` joined by ``, `` (nested fields dotted:
    ``wireframe.line_width: 3``; long values shortened); ``base`` for an empty variant."""
    parts = [f"{name}: {_short(value)}" for name, value in _flatten("", variant)]
    return ", ".join(parts) or "base"


@functools.cache
def _font() -> Any:
    from PIL import ImageFont

    return ImageFont.load_default(size=FONT_SIZE)


def line_height() -> int:
    """Pixels of one caption line in the built-in font."""
    ascent, descent = _font().getmetrics()
    return int(ascent + descent)


def caption_height() -> int:
    """Pixels of the caption area under each image."""
    return 2 * CAPTION_PAD + CAPTION_LINES * line_height()


@dataclass(frozen=True)
class Cell:
    """Where one cell lies on the sheet, in pixels from the top-left corner.

    ``image``: (x, y, width, height) of the image, copied there byte for byte;
    ``caption``: (x, y, width, height) of the caption area beneath it.
    """

    image: tuple[int, int, int, int]
    caption: tuple[int, int, int, int]


def sheet_layout(
    sizes: list[tuple[int, int]], columns: int | None = None
) -> tuple[tuple[int, int], list[Cell]]:
    """The sheet's (height, width) and each cell's place, for images of (height, width).

    Cells are in rows of ``columns`` (default: ⌈√n⌉), each as wide as the widest image and as
    tall as the tallest plus the caption area, separated by :data:`CELL_GAP`; an image sits at
    its cell's top-left corner.
    """
    n = len(sizes)
    columns = max(1, min(columns or math.ceil(math.sqrt(n)), n))
    rows = math.ceil(n / columns)
    cell_h = max(h for h, _ in sizes)
    cell_w = max(w for _, w in sizes)
    text_h = caption_height()
    cells = []
    for index, (h, w) in enumerate(sizes):
        row, col = divmod(index, columns)
        x = CELL_GAP + col * (cell_w + CELL_GAP)
        y = CELL_GAP + row * (cell_h + text_h + CELL_GAP)
        cells.append(Cell(image=(x, y, w, h), caption=(x, y + cell_h, cell_w, text_h)))
    width = CELL_GAP + columns * (cell_w + CELL_GAP)
    height = CELL_GAP + rows * (cell_h + text_h + CELL_GAP)
    return (height, width), cells


def wrap_caption(text: str, width: int) -> list[str]:
    """``text`` broken at spaces into lines at most ``width`` pixels wide in the built-in
    font, at most :data:`CAPTION_LINES` of them (the last ending in "…" when cut)."""
    font = _font()
    lines: list[str] = []
    current = ""
    for word in text.split(" "):
        candidate = f"{current} {word}" if current else word
        if current and font.getlength(candidate) > width:
            lines.append(current)
            current = word
        else:
            current = candidate
    lines.append(current)
    if len(lines) > CAPTION_LINES:
        lines = lines[:CAPTION_LINES]
        lines[-1] += " …"
    for i, line in enumerate(lines):  # a single word wider than the cell is cut
        while len(line) > 1 and font.getlength(line) > width:
            line = line[:-2] + "…"
        lines[i] = line
    return lines


def contact_sheet(
    images: list[np.ndarray], captions: list[str], columns: int | None = None
) -> np.ndarray:
    """(H, W, 4) uint8 RGBA sheet of (h, w, 4) uint8 images with their captions beneath.

    Each image is copied unchanged (its transparent pixels stay transparent) into the place
    :func:`sheet_layout` gives it on a white sheet; each caption is drawn in black in the
    area under it.
    """
    from PIL import Image, ImageDraw

    if len(images) != len(captions) or not images:
        raise ValueError("one caption per image, at least one image")
    (height, width), cells = sheet_layout([im.shape[:2] for im in images], columns)
    sheet = np.empty((height, width, 4), np.uint8)
    sheet[...] = SHEET_BACKGROUND
    canvas = Image.fromarray(sheet, "RGBA")
    draw = ImageDraw.Draw(canvas)
    font = _font()
    step = line_height()
    for cell, text in zip(cells, captions, strict=True):
        x, y, w, _ = cell.caption
        for i, line in enumerate(wrap_caption(text, w - 2 * CAPTION_INSET)):
            place = (x + CAPTION_INSET, y + CAPTION_PAD + i * step)
            draw.text(place, line, fill=CAPTION_COLOR, font=font)
    sheet = np.array(canvas)
    for cell, image in zip(cells, images, strict=True):
        x, y, w, h = cell.image
        sheet[y : y + h, x : x + w] = image
    return sheet


def render_sheet(
    scene: Any, variants: list[Variant], columns: int | None = None, threads: int | None = None
) -> np.ndarray:
    """(H, W, 4) uint8 sheet of ``scene`` rendered with each variant's settings, in this
    process one after the other; each cell the 8-bit colour image ``color.png`` holds."""
    from renderer.outputs import color_to_rgba8, display_color
    from renderer.render import render

    images = []
    for variant in variants:
        result = render(scene, variant.settings, threads=threads)
        color = display_color(result, variant.settings)
        images.append(color_to_rgba8(color, variant.settings.color_space))
    return contact_sheet(images, [v.caption for v in variants], columns)

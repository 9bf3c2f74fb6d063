"""docs/lecture.md is what docs/make_lecture.py writes, without re-rendering: the page's text
is the script's, every JSON block is a topic's request and validates (settings, variants,
scene), every picture exists with the size the sheet layout gives those variants, and the
parts come in the lecture's order."""

from __future__ import annotations

import importlib.util
import json
import re
import struct
import sys
from pathlib import Path

import pytest

from renderer.compare import resolve_variants, sheet_layout, variant_settings
from renderer.loading import load_scene_document
from renderer.settings import RenderSettings

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("make_lecture", ROOT / "docs" / "make_lecture.py")
lecture = importlib.util.module_from_spec(_spec)
sys.modules["make_lecture"] = lecture  # its dataclasses look their module up
_spec.loader.exec_module(lecture)
PAGE = (ROOT / "docs" / "lecture.md").read_text()


def test_the_page_is_the_scripts():
    assert lecture.markdown() == PAGE, "docs/lecture.md is stale: run make lecture"


def test_every_json_block_is_a_topic_request_in_order():
    blocks = [json.loads(b) for b in re.findall(r"^```json\n(.*?)^```", PAGE, re.M | re.S)]
    assert blocks == [t.request for t in lecture.TOPICS]
    headings = re.findall(r"^## (.+)$", PAGE, re.M)
    assert headings == list(lecture.PARTS)
    order = [lecture.PARTS.index(t.part) for t in lecture.TOPICS]
    assert order == sorted(order)  # topics grouped under their part, parts in lecture order


def _png_size(path: Path) -> tuple[int, int]:
    head = path.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n" and head[12:16] == b"IHDR"
    width, height = struct.unpack(">II", head[16:24])
    return height, width


@pytest.mark.parametrize("topic", lecture.TOPICS, ids=lambda t: t.slug)
def test_each_request_validates_and_its_picture_matches(topic):
    request = topic.request
    assert set(request) <= {"scene", "settings", "variants", "preset", "columns"}
    base = RenderSettings.model_validate(request["settings"], strict=True)
    chosen = resolve_variants(request.get("variants"), request.get("preset"))
    variants = variant_settings(base, chosen)
    load_scene_document(request["scene"])
    assert f"![{topic.title}](lecture/{topic.slug}.png)" in PAGE
    sizes = [(v.settings.height, v.settings.width) for v in variants]
    expected, _ = sheet_layout(sizes, request.get("columns"))
    assert _png_size(ROOT / "docs" / "lecture" / f"{topic.slug}.png") == expected

"""Every list of allowed values has one definition (a Literal in renderer.settings or
renderer.scene.model); the code that needs the list derives it, and the docs that show it say
the same."""

from __future__ import annotations

import re
from pathlib import Path
from typing import get_args

import pytest

from renderer import outputs, settings
from renderer.scene import model
from renderer.scene.gltf import materials as gltf_materials
from renderer.scene.native import NativeMaterial, NativeTexture
from renderer.shading import environment
from renderer.shading.modes import SHADING_MODES
from renderer.textures import sampling

README = (Path(__file__).parents[1] / "README.md").read_text()


def _readme_row(field: str) -> list[str]:
    """The backquoted values of the README settings table's row for ``field``."""
    row = re.search(rf"^\| `{field}` \| (.*) \|$", README, re.M)
    assert row is not None, field
    return re.findall(r"`([a-z_]+)`", row.group(1))


@pytest.mark.parametrize(
    "field, literal",
    [
        ("shading", settings.Shading),
        ("reflectance", settings.Reflectance),
        ("visibility", settings.Visibility),
        ("interpolation", settings.Interpolation),
        ("texture_filter", settings.TextureFilter),
    ],
)
def test_the_readme_settings_table_lists_each_literal(field: str, literal: object) -> None:
    assert _readme_row(field) == list(get_args(literal))


def test_derived_lists_are_the_literals() -> None:
    assert set(sampling.FILTERS) == set(get_args(settings.TextureFilter))
    assert set(sampling.WRAP_MODES) == set(get_args(model.WrapMode))
    assert set(SHADING_MODES) == set(settings.SHADINGS)
    assert set(outputs.MEDIA_TYPES) == set(outputs.FORMAT_OUTPUTS) == set(settings.OUTPUT_FORMATS)
    assert set(outputs.FORMAT_OUTPUTS.values()) <= set(settings.OUTPUT_NAMES)
    assert set(outputs.OUTPUT_MEDIA_TYPES) == set(settings.OUTPUT_NAMES)
    assert set(gltf_materials.WRAP_MODES.values()) == set(model.WRAP_MODES)
    assert set(gltf_materials.ALPHA_MODES.values()) == set(model.ALPHA_MODES)
    assert set(model.COLOR_SLOTS) <= set(model.TEXTURE_SLOTS)
    assert set(environment.BUILT_IN) == set(settings.BUILT_IN_ENVIRONMENTS)
    assert set(settings.ENVIRONMENT_CHOICES) == {*settings.BUILT_IN_ENVIRONMENTS, "none"}


def test_the_native_schema_takes_the_model_lists() -> None:
    schema = NativeMaterial.model_json_schema()
    defs = schema.get("$defs", {})
    assert schema["properties"]["alpha_mode"]["enum"] == list(model.ALPHA_MODES)
    assert set(schema["properties"]["textures"]["propertyNames"]["enum"]) == set(
        model.TEXTURE_SLOTS
    )
    wrap = NativeTexture.model_json_schema()["properties"]["wrap_s"]["enum"]
    assert wrap == list(model.WRAP_MODES)
    assert defs  # the nested models are there (solid textures, textures)

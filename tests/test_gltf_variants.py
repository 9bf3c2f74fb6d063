"""KHR_materials_variants (docs/gltf.md): the root's variant names, each primitive's mappings,
the ``material_variant`` setting choosing them before drawing, and the refusals."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from renderer.errors import SceneError, SettingsError
from renderer.render import render
from renderer.scene.gltf import load_gltf
from renderer.settings import RenderSettings
from tests.test_gltf_builder import QUAD_INDICES, QUAD_POSITIONS, GltfBuilder, png_bytes

RED, GREEN, BLUE = (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)
SIZE = 64
# a 2 × 2 quad at distance 5 with tan(yfov / 2) = 0.8 spans the middle quarter of each axis
# of the frame: the quads at x = −2 and x = +2 cover columns 8..23 and 40..55, rows 24..39
CAMERA = {"eye": [0, 0, 5], "target": [0, 0, 0], "yfov_deg": math.degrees(2 * math.atan(0.8))}
LEFT, RIGHT = np.s_[24:40, 8:24], np.s_[24:40, 40:56]


def unlit(rgb: tuple[float, float, float]) -> dict:
    return {
        "pbrMetallicRoughness": {"baseColorFactor": [*rgb, 1.0]},
        "extensions": {"KHR_materials_unlit": {}},
    }


def two_quads(left_mappings: list[dict], right_mappings: list[dict]) -> GltfBuilder:
    """Quads at x = −2 (mesh 0, drawn by two nodes: instances) and x = +2 (mesh 1), both red
    by default, with variants "green" (0) and "blue" (1)."""
    b = GltfBuilder()
    for rgb in (RED, GREEN, BLUE):
        b.add("materials", unlit(rgb))
    b.doc["extensions"] = {
        "KHR_materials_variants": {"variants": [{"name": "green"}, {"name": "blue"}]}
    }
    b.doc["extensionsUsed"] = ["KHR_materials_variants"]
    for mappings in (left_mappings, right_mappings):
        mesh = b.mesh(QUAD_POSITIONS, QUAD_INDICES, material=0)
        b.doc["meshes"][mesh]["primitives"][0]["extensions"] = {
            "KHR_materials_variants": {"mappings": mappings}
        }
    b.scene(
        b.node(mesh=0, translation=[-2, 0, 0]),
        b.node(mesh=0, translation=[-2, 0, -10]),  # a second instance, hidden behind
        b.node(mesh=1, translation=[2, 0, 0]),
    )
    return b


SCENE = two_quads(
    [{"material": 1, "variants": [0]}, {"material": 2, "variants": [1]}],
    [{"material": 2, "variants": [1]}],  # no mapping for "green": keeps its red
)


def colours(variant: str | None) -> tuple[np.ndarray, np.ndarray]:
    settings = RenderSettings(
        width=SIZE, height=SIZE, camera=CAMERA, material_variant=variant, headlight=False
    )
    color = render(load_gltf(SCENE.glb()), settings).color
    return color[LEFT], color[RIGHT]


@pytest.mark.parametrize(
    ("variant", "left", "right"),
    [(None, RED, RED), ("green", GREEN, RED), ("blue", BLUE, BLUE)],
)
def test_a_variant_replaces_the_materials_it_maps(variant, left, right) -> None:
    got_left, got_right = colours(variant)
    np.testing.assert_array_equal(got_left, np.broadcast_to([*left, 1.0], got_left.shape))
    np.testing.assert_array_equal(got_right, np.broadcast_to([*right, 1.0], got_right.shape))


def test_the_loader_keeps_names_and_mappings() -> None:
    scene = load_gltf(SCENE.glb())
    assert scene.variants == ["green", "blue"]
    assert scene.meshes[0].primitives[0].variant_materials == {0: 1, 1: 2}
    assert scene.meshes[1].primitives[0].variant_materials == {1: 2}
    blue = scene.select_variant("blue")
    assert [p.material for m in blue.meshes for p in m.primitives] == [2, 2]
    assert [p.material for m in scene.meshes for p in m.primitives] == [0, 0]  # not modified
    assert blue.meshes[0].primitives[0].positions is scene.meshes[0].primitives[0].positions
    assert scene.select_variant(None) is scene


def test_an_unknown_variant_names_the_setting_and_the_known_ones() -> None:
    with pytest.raises(SettingsError) as err:
        colours("purple")
    assert err.value.errors[0]["loc"] == ["settings", "material_variant"]
    message = err.value.errors[0]["msg"]
    assert "'purple'" in message and "'green', 'blue'" in message


def test_a_file_without_variants_refuses_any_variant() -> None:
    b = GltfBuilder()
    b.add("materials", unlit(RED))
    b.mesh(QUAD_POSITIONS, QUAD_INDICES, material=0)
    b.scene(b.node(mesh=0))
    with pytest.raises(SettingsError, match="its variants: none"):
        render(load_gltf(b.glb()), RenderSettings(width=8, height=8, material_variant="x"))


@pytest.mark.parametrize(
    ("mappings", "loc"),
    [
        ([{"material": 3, "variants": [0]}], "mappings/0/material"),
        ([{"variants": [0]}], "mappings/0/material"),
        ([{"material": 1, "variants": [2]}], "mappings/0/variants/0"),
        ([{"material": 1, "variants": ["green"]}], "mappings/0/variants/0"),
        ([{"material": 1, "variants": []}], "mappings/0/variants"),
        ([{"material": 1}], "mappings/0/variants"),
        (
            [{"material": 1, "variants": [0, 1]}, {"material": 2, "variants": [1]}],
            "mappings/1/variants/0",
        ),
    ],
)
def test_bad_mappings_name_their_gltf_path(mappings, loc) -> None:
    with pytest.raises(SceneError) as err:
        load_gltf(two_quads([], mappings).glb())
    assert err.value.errors[0]["loc"] == (
        f"/meshes/1/primitives/0/extensions/KHR_materials_variants/{loc}"
    )


def test_a_variant_without_a_name_is_refused() -> None:
    b = two_quads([], [])
    b.doc["extensions"]["KHR_materials_variants"]["variants"].append({})
    with pytest.raises(SceneError) as err:
        load_gltf(b.glb())
    assert err.value.errors[0]["loc"] == "/extensions/KHR_materials_variants/variants/2/name"


def test_a_variant_material_needs_its_texcoords_too() -> None:
    # the default material is untextured; the variant's samples TEXCOORD_0, which the quad lacks
    b = two_quads([], [{"material": 1, "variants": [0]}])
    b.doc["materials"][1]["pbrMetallicRoughness"]["baseColorTexture"] = {"index": 0}
    b.texture(png_bytes(np.zeros((2, 2, 4), np.uint8)))
    with pytest.raises(SceneError, match="material 1 samples its base_color texture") as err:
        load_gltf(b.glb())
    assert err.value.errors[0]["loc"] == "/meshes/1/primitives/0/attributes"


def test_the_command_line_takes_the_variant(tmp_path) -> None:
    # examples/khr_materials.gltf: the box at (1.2, −0.2, 0) is red by default, blue in "blue";
    # its centre projects to about pixel (row 34, column 47) of 64 × 48 through the file's camera
    import os
    import subprocess
    import sys
    from pathlib import Path

    from PIL import Image

    root = Path(__file__).resolve().parents[1]

    def cli(variant: str | None) -> subprocess.CompletedProcess:
        settings = {"width": 64, "height": 48, **({"material_variant": variant} if variant else {})}
        return subprocess.run(
            [sys.executable, "-m", "renderer", str(root / "examples/khr_materials.gltf"),
             "-o", str(tmp_path / f"{variant}.png"), "--settings", json.dumps(settings)],
            capture_output=True, text=True, timeout=120,
            env={**os.environ, "PYTHONPATH": str(root)},
        )  # fmt: skip

    for variant, (hot, cold) in ((None, (0, 2)), ("blue", (2, 0))):
        done = cli(variant)
        assert done.returncode == 0, done.stderr
        pixel = np.asarray(Image.open(tmp_path / f"{variant}.png").convert("RGB"))[34, 47]
        assert int(pixel[hot]) > int(pixel[cold]) + 40, pixel
    done = cli("green")
    assert done.returncode == 2
    assert "settings.material_variant: the scene has no material variant 'green'" in done.stderr
    assert "'red', 'blue', 'glass'" in done.stderr

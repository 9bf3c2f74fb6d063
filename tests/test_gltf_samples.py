"""The Khronos sample models of /work/shared/gltf-samples (skipped where that folder is absent):
each loads, and its triangle counts (stored and drawn) equal MANIFEST.md's."""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np
import pytest

from renderer.scene.gltf import load_gltf

SAMPLES = Path(
    os.environ.get("GLTF_SAMPLES", Path(__file__).resolve().parents[1] / "../shared/gltf-samples")
)


def manifest_counts() -> dict[str, tuple[int, int]]:
    """Model name → (stored triangles, drawn triangles) from MANIFEST.md's table."""
    counts = {}
    text = (SAMPLES / "MANIFEST.md").read_text()
    for line in text.splitlines():
        cells = [c.strip() for c in line.split("|")]
        if len(cells) < 6 or not re.fullmatch(r"[\d,]+( \([\d,]+ drawn\))?", cells[4]):
            continue
        numbers = [int(n.replace(",", "")) for n in re.findall(r"[\d,]+", cells[4])]
        counts[cells[1]] = (numbers[0], numbers[-1])
    return counts


def model_files() -> list[Path]:
    if not (SAMPLES / "MANIFEST.md").exists():
        return []
    return sorted(p for p in SAMPLES.glob("*/glTF*/*") if p.suffix in (".glb", ".gltf"))


FILES = model_files()


@pytest.mark.skipif(not FILES, reason="the glTF sample folder is not here")
def test_manifest_lists_every_model() -> None:
    assert {f.parts[-3] for f in FILES} == set(manifest_counts())
    assert len(FILES) == 23


@pytest.mark.skipif(not FILES, reason="the glTF sample folder is not here")
@pytest.mark.parametrize("path", FILES, ids=[f.name for f in FILES])
def test_sample_loads_with_manifest_triangle_counts(path: Path) -> None:
    assets = {p.name: p.read_bytes() for p in path.parent.iterdir() if p != path and p.is_file()}
    scene = load_gltf(path.read_bytes(), assets)
    stored, drawn = manifest_counts()[path.parts[-3]]
    assert sum(p.triangle_count for m in scene.meshes for p in m.primitives) == stored
    assert scene.triangle_count == drawn
    for item in scene.draw_items():
        prim = item.primitive
        v = prim.positions.shape[0]
        assert prim.indices.min() >= 0 and prim.indices.max() < v
        assert prim.normals.shape == (v, 3)
        np.testing.assert_allclose(np.linalg.norm(prim.normals, axis=1), 1, atol=1e-4)
        if "normal" in item.material.textures:
            assert prim.tangents is not None and prim.tangents.shape == (v, 4)
    assert all(w.endswith("is not supported; ignored") for w in scene.warnings)
    if path.stem == "LightsPunctualLamp":
        # its glass: KHR_materials_transmission with a texture (docs/gltf.md)
        assert scene.warnings == []
        glass = scene.materials[2]
        assert glass.gltf_transmission.factor == 1.0 and glass.transmissive
        assert glass.refraction_ior == 1.0  # no volume: thin-walled
        assert glass.textures["transmission"].srgb is False
        assert not any(m.transmissive for i, m in enumerate(scene.materials) if i != 2)


MIRROR = SAMPLES / "NormalTangentMirrorTest/glTF-Binary/NormalTangentMirrorTest.glb"


@pytest.mark.skipif(not MIRROR.exists(), reason="the glTF sample folder is not here")
def test_generated_tangents_match_the_exporters_on_mirrored_uvs() -> None:
    # NormalTangentMirrorTest supplies MikkTSpace tangents with w = ±1 (mirrored uv islands):
    # regenerating them from positions, normals and uvs must give the same frames
    from renderer.scene.meshops import generate_tangents

    prim = load_gltf(MIRROR.read_bytes()).meshes[0].primitives[0]
    generated = generate_tangents(prim.positions, prim.normals, prim.uvs[0], prim.indices)
    assert set(np.unique(prim.tangents[:, 3])) == {-1.0, 1.0}
    cosines = np.sum(generated[:, :3] * prim.tangents[:, :3], axis=1)
    assert np.median(cosines) > 0.999
    assert np.mean(cosines > 0.9) > 0.95
    assert np.mean(generated[:, 3] == prim.tangents[:, 3]) > 0.99

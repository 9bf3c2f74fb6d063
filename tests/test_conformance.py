"""bench/conformance.py on a tiny corpus built here, whose reference screenshots are drawn by
hand from the geometry: an unlit red quad x ∈ [-1, 1], y ∈ [-0.5, 0.5] at z = 0 in a 64 × 32
frame.

The glTF-Sample-Viewer's default view of it: yfov 45°, its x-extent fills yfov × aspect = 90°
(distance 1 / tan 45° = 1) and its y-extent yfov (distance 1 / tan 22.5° = 2.414); it keeps the
larger. Its camera sees y ∈ [-1, 1] and (aspect 2) x ∈ [-2, 2] at z = 0, so the quad covers
rows 8 to 23 and columns 16 to 47. A file camera at z = 1 with yfov 90°
sees the same. The screenshot around it is grey (128) and the composite takes that colour from
its border. Also the real corpus's Box, where ../shared is present.
"""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from bench import conformance
from renderer.image_metrics import ssim
from tests.test_gltf_builder import GltfBuilder

WIDTH, HEIGHT = 64, 32
GREY = 128
SHARED_SAMPLES = Path(__file__).resolve().parents[1] / "../shared/gltf-samples"


def quad_glb(camera: bool = False, used: tuple[str, ...] = ()) -> bytes:
    """The unlit red quad facing +Z (counter-clockwise seen from +Z), optionally with a
    perspective camera (yfov 90°, no aspect ratio) at (0, 0, 1) looking down -Z and more
    ``extensionsUsed``."""
    b = GltfBuilder()
    positions = np.array([[-1, -0.5, 0], [1, -0.5, 0], [1, 0.5, 0], [-1, 0.5, 0]], np.float32)
    b.doc["extensionsUsed"] = ["KHR_materials_unlit", *used]
    material = b.add(
        "materials",
        {
            "pbrMetallicRoughness": {"baseColorFactor": [1, 0, 0, 1]},
            "extensions": {"KHR_materials_unlit": {}},
        },
    )
    b.mesh(positions, np.array([0, 1, 2, 0, 2, 3], np.uint16), material=material)
    roots = [b.node(mesh=0)]
    if camera:
        b.add(
            "cameras", {"type": "perspective", "perspective": {"yfov": math.pi / 2, "znear": 0.1}}
        )
        roots.append(b.node(camera=0, translation=[0, 0, 1]))
    b.scene(*roots)
    return b.glb()


def screenshot(red: int = 255, cols: tuple[int, int] = (16, 48), rows: tuple[int, int] = (8, 24)):
    """(32, 64, 3) uint8: grey, the quad's ``rows`` × ``cols`` (ends excluded) in (red, 0, 0)."""
    image = np.full((HEIGHT, WIDTH, 3), GREY, np.uint8)
    image[rows[0] : rows[1], cols[0] : cols[1]] = (red, 0, 0)
    return image


# A crop of a bigger window, scaled: the quad 1.5 times as large (48 × 24 pixels), its centre
# 2 pixels left of the frame's: columns 6..53, rows 4..27. Our zoomed camera must find focal
# 1.5 × f0 and the centre (30, 16), and then draw exactly this.
CROP = {"cols": (6, 54), "rows": (4, 28)}


def add_model(root: Path, name: str, model: bytes | None, shot: np.ndarray | None) -> None:
    if model is not None:
        (root / name / "glTF-Binary").mkdir(parents=True)
        (root / name / "glTF-Binary" / f"{name}.glb").write_bytes(model)
    if shot is not None:
        (root / name / "screenshot").mkdir(parents=True)
        Image.fromarray(shot).save(root / name / "screenshot" / "screenshot.png")


def test_the_script_frames_composites_and_scores_a_hand_built_corpus(tmp_path: Path) -> None:
    samples, out = tmp_path / "samples", tmp_path / "out"
    add_model(samples, "Same", quad_glb(), screenshot())
    add_model(samples, "Offset", quad_glb(used=("EXT_made_up",)), screenshot(red=245))
    add_model(samples, "Camera", quad_glb(camera=True), screenshot())
    add_model(samples, "Crop", quad_glb(), screenshot(**CROP))
    add_model(samples, "Broken", b"glTF not really", screenshot())
    (samples / "NoShot" / "glTF-Binary").mkdir(parents=True)
    (samples / "NoShot" / "glTF-Binary" / "NoShot.glb").write_bytes(quad_glb())
    docs = tmp_path / "docs" / "gltf.md"
    docs.parent.mkdir()
    docs.write_text(
        f"intro\n\n{conformance.START_MARKER}\nold table\n{conformance.END_MARKER}\nend\n"
    )

    status = conformance.main(
        [str(samples), "--out", str(out), "--write-docs", "--docs", str(docs)]
    )

    assert status == 1  # Broken failed; the others were still scored
    results = json.loads((out / "results.json").read_text())
    models = {m["name"]: m for m in results["models"]}
    assert sorted(models) == ["Broken", "Camera", "Crop", "Offset", "Same"]  # NoShot: no shot
    assert models["Broken"]["error"].startswith("SceneError")
    # PSNR ∞ is null in JSON; the luma ratio is over the pixels both show the quad in
    identical = {"psnr_db": None, "ssim": 1.0, "silhouette_iou": 1.0, "luma_ratio": 1.0}

    same = models["Same"]
    assert (same["width"], same["height"], same["framing"]) == (64, 32, "viewer fit")
    assert same["background"] == [GREY] * 3 and same["background_uniform"]
    assert same["framed"] == identical
    assert np.array_equal(np.asarray(Image.open(out / "Same.png")), screenshot())
    # the zoom that puts our silhouette on the screenshot's is 1: the same image again
    assert same["zoom"] == 1.0 and same["zoomed"] == identical

    camera = models["Camera"]
    assert camera["framing"] == "file camera 0"
    assert camera["framed"] == identical and camera["zoomed"] == identical

    crop = models["Crop"]
    assert crop["framed"]["psnr_db"] < 20 and crop["framed"]["silhouette_iou"] == pytest.approx(
        512 / 1152, abs=1e-3
    )  # our 32 × 16 quad inside its 48 × 24
    assert crop["zoom"] == 1.5 and crop["zoomed"] == identical
    assert np.array_equal(np.asarray(Image.open(out / "Crop-zoomed.png")), screenshot(**CROP))

    # 16 × 32 pixels 10 codes lower in one of 3 channels: MSE = 100 · 512 / (64 · 32 · 3)
    offset = models["Offset"]["framed"]
    assert offset["psnr_db"] == pytest.approx(10 * math.log10(255**2 / (100 / 12)), abs=0.005)
    assert offset["ssim"] == pytest.approx(ssim(screenshot(), screenshot(245)), abs=5e-5)
    assert offset["ssim"] < 1.0 and offset["silhouette_iou"] == 1.0
    assert offset["luma_ratio"] == pytest.approx(255 / 245, abs=1e-3)  # 0.299 R over 0.299 R
    assert models["Offset"]["ignored_extensions"] == ["EXT_made_up"]
    assert models["Same"]["ignored_extensions"] == []
    means = results["means"]
    assert (means["models"], means["zoomed_models"]) == (4, 4)
    # PSNR means leave out the identical (∞) ones
    assert means["framed_psnr_db"] == pytest.approx(
        (offset["psnr_db"] + crop["framed"]["psnr_db"]) / 2, abs=1e-4
    )
    assert means["zoomed_psnr_db"] == pytest.approx(offset["psnr_db"], abs=1e-4)
    assert results["defaults"]["reflectance"] == conformance.RenderSettings().reflectance
    assert results["settings"] == {"samples": 4, "cull_backfaces": True}

    text = docs.read_text()
    assert f'reflectance `"{results["defaults"]["reflectance"]}"`' in text
    assert "old table" not in text and text.startswith("intro\n") and text.endswith("end\n")
    assert "| Same | 64×32 | viewer fit | ∞ | 1.000 | 1.00 | 1.00× | ∞ | 1.000 | 1.00 |" in text
    assert f"| Offset | 64×32 | viewer fit | {offset['psnr_db']:.2f} | " in text
    assert "| Crop | 64×32 | viewer fit | " in text and "| 1.50× | ∞ | 1.000 | 1.00 |" in text
    assert "| Broken | | | | | | | | | | | failed: SceneError" in text
    assert "| 1.04 | ignored: EXT_made_up |" in text
    full = Image.open(out / "contact_sheet.png")
    small = Image.open(docs.parent / "conformance.jpg")
    assert full.width > conformance.DOCS_SHEET_WIDTH  # 2 triples of 192-pixel cells with gaps
    assert small.format == "JPEG" and small.width == conformance.DOCS_SHEET_WIDTH
    assert abs(small.height - full.height * small.width / full.width) <= 1


def test_a_missing_corpus_is_a_message_not_a_failure(tmp_path: Path, capsys) -> None:
    assert conformance.main([str(tmp_path / "absent"), "--out", str(tmp_path / "out")]) == 0
    assert "nothing to do" in capsys.readouterr().out


@pytest.mark.skipif(not (SHARED_SAMPLES / "Box").is_dir(), reason="needs ../shared/gltf-samples")
def test_the_khronos_box_is_scored_against_its_screenshot(tmp_path: Path) -> None:
    shutil.copytree(SHARED_SAMPLES / "Box", tmp_path / "samples" / "Box")
    assert conformance.main([str(tmp_path / "samples"), "--out", str(tmp_path / "out")]) == 0
    (box,) = json.loads((tmp_path / "out" / "results.json").read_text())["models"]
    assert (box["width"], box["height"], box["framing"]) == (128, 128, "viewer fit")
    assert box["background"] == [128, 128, 128] and box["background_uniform"]
    # the viewer's camera is 0.5 / tan 22.5° = 1.207 from the cube's centre, 0.707 from its
    # front face, whose half side 0.5 then projects to 0.5 / 0.707 / tan 22.5° = 1.71 > 1 in
    # NDC: the front face fills the whole frame: no pixel of the background (128, 128, 128)
    # shows, every one is the red face (whatever the reflectance model makes of it)
    ours = np.asarray(Image.open(tmp_path / "out" / "Box.png")).astype(int)
    assert not np.any(np.all(ours == 128, axis=-1))
    assert np.all(ours[..., 0] > ours[..., 1] + 50) and np.all(ours[..., 1] == ours[..., 2])
    assert 5.0 < box["framed"]["psnr_db"] < 40.0 and 0.0 < box["framed"]["ssim"] < 1.0
    # zoomed: the front face, a square, takes the screenshot's silhouette box's centre and the
    # geometric mean of its width and height (the screenshot shows the cube three-quarter on)
    shot = np.asarray(Image.open(SHARED_SAMPLES / "Box" / "screenshot" / "screenshot.png"))
    zoomed = np.asarray(Image.open(tmp_path / "out" / "Box-zoomed.png"))

    def box_of(image: np.ndarray) -> tuple[float, float, float, float]:
        mask = (np.abs(image[..., :3].astype(int) - 128) > 12).any(-1)
        rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
        return cols[0], rows[0], cols[-1] + 1, rows[-1] + 1

    rx0, ry0, rx1, ry1 = box_of(shot)
    zx0, zy0, zx1, zy1 = box_of(zoomed)
    side = math.sqrt((rx1 - rx0) * (ry1 - ry0))
    assert zx1 - zx0 == pytest.approx(side, abs=2) and zy1 - zy0 == pytest.approx(side, abs=2)
    assert (zx0 + zx1) / 2 == pytest.approx((rx0 + rx1) / 2, abs=1.5)
    assert (zy0 + zy1) / 2 == pytest.approx((ry0 + ry1) / 2, abs=1.5)
    assert box["zoom"] < 1.0  # the rule's front face overflowed the frame


def test_the_docs_hold_the_block_that_write_docs_replaces() -> None:
    text = (Path(__file__).resolve().parents[1] / "docs" / "gltf.md").read_text()
    start, end = text.find(conformance.START_MARKER), text.find(conformance.END_MARKER)
    assert 0 <= start < end and "](conformance.jpg)" in text
    assert (
        Path(__file__).resolve().parents[1] / "docs" / "conformance.jpg"
    ).stat().st_size < 400_000

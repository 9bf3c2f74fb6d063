"""Renders every Khronos sample model framed like its reference screenshot and scores it (PSNR, SSIM).

Usage: python bench/conformance.py [SAMPLES_DIR] [--out DIR] [--write-docs] [--docs FILE]

SAMPLES_DIR defaults to ../shared/gltf-samples relative to the repository root. For each model
file (``<Name>/glTF*/<file>.glb|.gltf``, the sibling files supplied as assets) with a reference
``<Name>/screenshot/screenshot.*``:

- renders at the screenshot's width × height with the default settings (so the default
  ``reflectance``, whatever it is) except: the framing, ``cull_backfaces: true`` (glTF's
  single-sided), ``samples: 4`` (the viewer's multisampling). Framing: the file's first camera
  where it has one (yfov kept, the screenshot's aspect), else the glTF-Sample-Viewer's default
  view (:func:`viewer_camera`);
- composites our render (transparent background) over the reference's background colour, the
  median of the screenshot's border pixels (RGBA screenshots are first composited over black);
- scores it: PSNR over the 8-bit sRGB RGB values, SSIM (Wang et al. 2004: 11 × 11 Gaussian
  window, σ = 1.5) on BT.601 luma (``renderer.image_metrics``); where the screenshot's border is
  one colour, also the silhouette IoU (our coverage vs the screenshot's pixels that differ from
  its background), which separates framing from shading;
- writes ``DIR/<Name>.png`` (our render, composited), ``DIR/contact_sheet.png`` (ours beside
  the reference, with the scores) and ``DIR/results.json``.

``--write-docs`` also rewrites the table between the conformance markers of ``--docs``
(docs/gltf.md) and writes the downscaled sheet ``docs/conformance.jpg`` beside it: the one
command that refreshes the docs after the renderer changes. Exits 0 with a message when the
samples folder is missing; 1 when any model failed (its cell says why).
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import numpy as np  # noqa: E402
from PIL import Image, ImageDraw, ImageFont  # noqa: E402

from renderer.image_metrics import psnr, ssim  # noqa: E402
from renderer.pipeline.camera import scene_bounds  # noqa: E402
from renderer.scene.gltf import load_gltf  # noqa: E402
from renderer.scene.model import Scene  # noqa: E402
from renderer.settings import CameraSettings, RenderSettings  # noqa: E402

VIEWER_YFOV_DEG = 45.0
"""glTF-Sample-Viewer's user camera: yfov 45°, looking down -Z from +Z (no rotation)."""
VIEWER_CLIP_FACTOR = 10.0 * 0.6
"""Its clip planes: distance ∓ 0.6 × 10 × the bounds' diagonal, near ≥ far / 10 000."""
SAMPLES_PER_PIXEL = 4
UNIFORM_BORDER = 0.9
"""A screenshot's background counts as one colour when this share of its border pixels is
within ``BACKGROUND_TOLERANCE`` codes of the border's median on every channel."""
BACKGROUND_TOLERANCE = 3
SILHOUETTE_THRESHOLD = 12
"""A screenshot pixel is the model's when a channel differs from the background by more."""

START_MARKER = "<!-- conformance-table:start (bench/conformance.py --write-docs) -->"
END_MARKER = "<!-- conformance-table:end -->"
SHEET_COLUMNS = 3
SHEET_CELL = 192
DOCS_SHEET_WIDTH = 1100
LABEL_HEIGHT = 28
GAP = 8
BACKDROP = (48, 48, 48)

# Why each model still differs from its screenshot, for the docs table (one place to edit when
# the renderer changes; the scores are measured, these are read off the contact sheet).
# Common to all: the references come from PBR viewers under image-based light.
DIFFERENCES: dict[str, str] = {
    "2CylinderEngine": "the file's camera is a close-up of the crank; the screenshot shows the"
    " whole engine (another viewer's view); metals without image-based light",
    "AlphaBlendModeTest": "the reference is lit by an environment (IBL) and tone mapped; the"
    " metal plinth is dark under our headlight",
    "Avocado": "screenshot from another viewer, framed tighter and turned; IBL lighting",
    "Box": "screenshot from a three-quarter view above (Cesium's viewer); ours is the"
    " Sample Viewer's front view",
    "BoxInterleaved": "as Box: three-quarter reference view vs the viewer's front view",
    "BoxTextured": "as Box: three-quarter reference view vs the viewer's front view",
    "BoxVertexColors": "as Box: three-quarter reference view vs the viewer's front view",
    "Cameras": "the file's perspective camera, as the screenshot: small shading and size"
    " differences of the plane",
    "DamagedHelmet": "reference framed tighter from another viewer; metal parts and the"
    " visor need IBL",
    "Duck": "the file's camera; the reference is brighter (IBL, tone mapping)",
    "EmissiveStrengthTest": "the reference's bloom and tone mapping of strong emission;"
    " environment background",
    "LightsPunctualLamp": "glass shade (KHR_materials_transmission) and the metal stand"
    " without IBL; the reference frames the lamp tighter",
    "MultiUVTest": "the reference's skybox background and IBL; the file's camera",
    "NormalTangentMirrorTest": "skybox background and IBL reflections on the metal spheres",
    "NormalTangentTest": "IBL reflections on the metal spheres; framing",
    "OrientationTest": "the reference is a three-quarter view under an environment",
    "ReciprocatingSaw": "the file's camera is a close-up; the screenshot shows the whole saw",
    "SimpleSparseAccessor": "the reference is a front view of the same shape; small framing"
    " differences",
    "TextureCoordinateTest": "lighting of the panels (IBL vs headlight); framing",
    "TextureSettingsTest": "lighting of the panels (IBL vs headlight); framing",
    "TextureTransformTest": "the reference's environment background; lighting",
    "VertexColorTest": "lighting (IBL vs headlight); framing",
}


@dataclass
class ModelResult:
    """One scored model: what was rendered, how it was framed, and the scores."""

    name: str
    file: str
    width: int
    height: int
    framing: str
    background: list[int]
    background_uniform: bool
    psnr_db: float | None = None
    ssim: float | None = None
    silhouette_iou: float | None = None
    triangles: int = 0
    load_ms: float = 0.0
    render_ms: float = 0.0
    warnings: list[str] = field(default_factory=list)
    error: str | None = None


def model_files(samples: Path) -> list[Path]:
    """Every loadable model file of the corpus, sorted by model then variant."""
    return sorted(p for p in samples.glob("*/glTF*/*") if p.suffix in (".glb", ".gltf"))


def output_name(path: Path, taken: set[str]) -> str:
    model, variant = path.parts[-3], path.parts[-2]
    name = model if model not in taken else f"{model}-{variant.removeprefix('glTF-') or 'glTF'}"
    taken.add(name)
    return name


def reference_rgb(path: Path) -> np.ndarray:
    """The screenshot as (H, W, 3) uint8 sRGB; RGBA screenshots composited over black."""
    image = Image.open(path).convert("RGBA")
    flat = Image.new("RGBA", image.size, (0, 0, 0, 255))
    flat.alpha_composite(image)
    return np.asarray(flat.convert("RGB"))


def background_colour(reference: np.ndarray) -> tuple[np.ndarray, bool]:
    """(the median of the screenshot's border pixels (3,) uint8, whether the border is one
    colour: at least ``UNIFORM_BORDER`` of them within ``BACKGROUND_TOLERANCE`` codes)."""
    border = np.concatenate([reference[0], reference[-1], reference[:, 0], reference[:, -1]])
    median = np.median(border, axis=0).round().astype(np.uint8)
    near = np.all(np.abs(border.astype(int) - median) <= BACKGROUND_TOLERANCE, axis=1)
    return median, bool(near.mean() >= UNIFORM_BORDER)


def viewer_camera(scene: Scene, width: int, height: int) -> CameraSettings:
    """The glTF-Sample-Viewer's default view of ``scene`` (its ``UserCamera.resetView``): from
    +Z towards the centre of the world bounds, up +Y, yfov 45°, at the distance where the
    larger of the bounds' x and y extents fills the field of view (the horizontal one taken as
    yfov × aspect, as the viewer does); near and far planes as the viewer sets them."""
    bounds = scene_bounds(scene)
    if bounds is None:
        raise ValueError("the scene has nothing to draw")
    lo, hi = bounds
    centre = (lo + hi) / 2.0
    half_extent = max(hi[0] - lo[0], hi[1] - lo[1]) / 2.0
    yfov = math.radians(VIEWER_YFOV_DEG)
    xfov = yfov * width / height
    distance = max(half_extent / math.tan(yfov / 2.0), half_extent / math.tan(xfov / 2.0))
    if not (math.isfinite(distance) and distance > 0.0):
        distance = 1.0
    reach = VIEWER_CLIP_FACTOR * float(np.linalg.norm(hi - lo))
    zfar = distance + reach
    znear = max(distance - reach, zfar / 10_000.0)
    return CameraSettings(
        eye=[float(centre[0]), float(centre[1]), float(centre[2] + distance)],
        target=[float(v) for v in centre],
        yfov_deg=VIEWER_YFOV_DEG,
        znear=znear,
        zfar=zfar,
    )


def render_model(path: Path, width: int, height: int) -> tuple[np.ndarray, ModelResult]:
    """Our (H, W, 4) uint8 straight-alpha sRGB render of one model file and its record."""
    from renderer.outputs import color_to_rgba8
    from renderer.render import render

    assets = {p.name: p.read_bytes() for p in path.parent.iterdir() if p.is_file() and p != path}
    start = time.perf_counter()
    scene = load_gltf(path.read_bytes(), assets)
    loaded = time.perf_counter()
    if scene.world_cameras():
        camera, framing = None, "file camera 0"
    else:
        camera, framing = viewer_camera(scene, width, height), "viewer fit"
    settings = RenderSettings(
        width=width,
        height=height,
        camera=camera,
        cull_backfaces=True,
        samples=SAMPLES_PER_PIXEL,
        outputs=["color.png"],
    )
    result = render(scene, settings)
    rendered = time.perf_counter()
    record = ModelResult(
        name="",
        file=str(Path(*path.parts[-3:])),
        width=width,
        height=height,
        framing=framing,
        background=[],
        background_uniform=False,
        triangles=scene.triangle_count,
        load_ms=round(1000 * (loaded - start), 1),
        render_ms=round(1000 * (rendered - loaded), 1),
        warnings=list(scene.warnings),
    )
    return color_to_rgba8(result.color, settings.color_space), record


def over_background(rgba: np.ndarray, background: np.ndarray) -> np.ndarray:
    """(H, W, 4) uint8 straight alpha over a flat (3,) colour → (H, W, 3) uint8."""
    alpha = rgba[..., 3:4].astype(np.float64) / 255.0
    mixed = rgba[..., :3] * alpha + background.astype(np.float64) * (1.0 - alpha)
    return np.clip(np.rint(mixed), 0, 255).astype(np.uint8)


def silhouette_iou(rgba: np.ndarray, reference: np.ndarray, background: np.ndarray) -> float:
    """Intersection over union of our coverage (alpha ≥ 50 %) and the screenshot's model
    pixels (a channel more than ``SILHOUETTE_THRESHOLD`` codes from the background)."""
    ours = rgba[..., 3] >= 128
    theirs = np.any(
        np.abs(reference.astype(int) - background.astype(int)) > SILHOUETTE_THRESHOLD, axis=-1
    )
    union = np.count_nonzero(ours | theirs)
    return 1.0 if union == 0 else np.count_nonzero(ours & theirs) / union


def score(name: str, path: Path, shot: Path) -> tuple[ModelResult, np.ndarray | None, np.ndarray]:
    """(record, our composited (H, W, 3) render or None when it failed, the reference)."""
    reference = reference_rgb(shot)
    background, uniform = background_colour(reference)
    height, width = reference.shape[:2]
    try:
        rgba, record = render_model(path, width, height)
    except Exception as exc:  # report and go on: the sheet shows which model failed
        record = ModelResult(name, str(Path(*path.parts[-3:])), width, height, "", [], False)
        record.error = f"{type(exc).__name__}: {exc}"
        record.background, record.background_uniform = background.tolist(), uniform
        return record, None, reference
    ours = over_background(rgba, background)
    record.name = name
    record.background, record.background_uniform = background.tolist(), uniform
    record.psnr_db = round(psnr(ours, reference), 2)
    record.ssim = round(ssim(ours, reference), 4)
    if uniform:
        record.silhouette_iou = round(silhouette_iou(rgba, reference, background), 3)
    return record, ours, reference


def fit(image: Image.Image, size: int) -> Image.Image:
    """``image`` scaled to fit a size×size cell over the backdrop."""
    image = image.convert("RGB")
    image.thumbnail((size, size), Image.Resampling.LANCZOS)
    cell = Image.new("RGB", (size, size), BACKDROP)
    cell.paste(image, ((size - image.width) // 2, (size - image.height) // 2))
    return cell


def caption(record: ModelResult) -> str:
    if record.error:
        return record.error
    iou = f", IoU {record.silhouette_iou:.2f}" if record.silhouette_iou is not None else ""
    return f"PSNR {record.psnr_db:.1f} dB, SSIM {record.ssim:.3f}{iou}, {record.framing}"


def contact_sheet(
    cells: list[tuple[ModelResult, np.ndarray | None, np.ndarray]], size: int
) -> Image.Image:
    """A grid of (ours | reference) pairs, each labelled with its name and scores."""
    font = ImageFont.load_default()
    pair_width = 2 * size + GAP
    rows = -(-len(cells) // SHEET_COLUMNS)
    sheet = Image.new(
        "RGB",
        (SHEET_COLUMNS * (pair_width + GAP) + GAP, rows * (size + LABEL_HEIGHT + GAP) + GAP + 16),
        (255, 255, 255),
    )
    draw = ImageDraw.Draw(sheet)
    draw.text(
        (GAP, 2),
        "each pair: our render (left) | Khronos reference screenshot (right)",
        fill=(0, 0, 0),
        font=font,
    )
    for i, (record, ours, reference) in enumerate(cells):
        x = GAP + (i % SHEET_COLUMNS) * (pair_width + GAP)
        y = GAP + 16 + (i // SHEET_COLUMNS) * (size + LABEL_HEIGHT + GAP)
        if ours is not None:
            sheet.paste(fit(Image.fromarray(ours), size), (x, y))
        else:
            draw.rectangle([x, y, x + size - 1, y + size - 1], fill=(120, 0, 0))
            draw.text((x + 4, y + 4), "FAILED", fill=(255, 255, 255), font=font)
        sheet.paste(fit(Image.fromarray(reference), size), (x + size + GAP, y))
        draw.text((x, y + size + 2), record.name, fill=(0, 0, 0), font=font)
        draw.text((x, y + size + 14), caption(record)[:80], fill=(90, 90, 90), font=font)
    return sheet


def renderer_revision() -> str:
    """``git describe`` of the repository (commit, ``-dirty`` with local changes)."""
    try:
        out = subprocess.run(
            ["git", "-C", str(REPO), "describe", "--always", "--dirty"],
            capture_output=True,
            text=True,
            check=True,
        )
        return out.stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def docs_table(results: dict) -> str:
    """The docs' Markdown table of ``results`` (results.json's shape) with its preamble."""
    defaults = results["settings"]
    lines = [
        f"Measured with `{results['command']}` at renderer `{results['revision']}`"
        f" (default settings: reflectance `{defaults['reflectance']}`, shading"
        f" `{defaults['shading']}`; samples {defaults['samples']}, back faces culled).",
        f"Mean over {len(results['models'])} models: PSNR"
        f" {results['mean_psnr_db']:.2f} dB, SSIM {results['mean_ssim']:.3f}.",
        "",
        "| model | size | framing | PSNR dB | SSIM | silhouette IoU | what still differs |",
        "| --- | ---: | --- | ---: | ---: | ---: | --- |",
    ]
    for m in results["models"]:
        if m["error"]:
            lines.append(f"| {m['name']} | | | | | | failed: {m['error']} |")
            continue
        iou = "" if m["silhouette_iou"] is None else f"{m['silhouette_iou']:.2f}"
        db = "∞" if m.get("identical") else f"{m['psnr_db']:.2f}"
        why = DIFFERENCES.get(m["name"].split("-")[0], "")
        lines.append(
            f"| {m['name']} | {m['width']}×{m['height']} | {m['framing']} |"
            f" {db} | {m['ssim']:.3f} | {iou} | {why} |"
        )
    return "\n".join(lines)


def write_docs(results: dict, sheet: Image.Image, docs: Path) -> None:
    """Replaces the text between the conformance markers of ``docs`` with the table and writes
    the contact sheet, scaled to ``DOCS_SHEET_WIDTH`` pixels wide, as ``conformance.jpg``
    beside it."""
    text = docs.read_text()
    start, end = text.find(START_MARKER), text.find(END_MARKER)
    if start < 0 or end < start:
        raise SystemExit(f"{docs}: no {START_MARKER!r} … {END_MARKER!r} block to replace")
    body = f"{START_MARKER}\n{docs_table(results)}\n"
    docs.write_text(text[:start] + body + text[end:])
    small = sheet.copy()
    small.thumbnail((DOCS_SHEET_WIDTH, DOCS_SHEET_WIDTH * 4), Image.Resampling.LANCZOS)
    small.save(docs.parent / "conformance.jpg", quality=80, optimize=True)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("samples", nargs="?", default=str(REPO / "../shared/gltf-samples"))
    parser.add_argument("--out", default=str(REPO / "conformance"))
    parser.add_argument(
        "--write-docs", action="store_true", help="rewrite the table in --docs (docs/gltf.md)"
    )
    parser.add_argument("--docs", default=str(REPO / "docs" / "gltf.md"))
    args = parser.parse_args(argv)
    samples = Path(args.samples)
    files = model_files(samples) if samples.is_dir() else []
    if not files:
        print(f"conformance: no glTF samples under {samples}; nothing to do")
        return 0
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    cells = []
    taken: set[str] = set()
    for path in files:
        shots = sorted((path.parents[1] / "screenshot").glob("screenshot.*"))
        if not shots:
            print(f"{path.parts[-3]:28s} skipped: no screenshot")
            continue
        name = output_name(path, taken)
        record, ours, reference = score(name, path, shots[0])
        record.name = name
        if ours is not None:
            Image.fromarray(ours).save(out / f"{name}.png")
        print(f"{name:28s} {caption(record)}")
        cells.append((record, ours, reference))
    records = [c[0] for c in cells]
    scored = [r for r in records if r.error is None]
    defaults = RenderSettings()
    finite = [r.psnr_db for r in scored if r.psnr_db is not None and math.isfinite(r.psnr_db)]
    results = {
        "command": "python bench/conformance.py",
        "revision": renderer_revision(),
        "settings": {
            "reflectance": defaults.reflectance,
            "shading": defaults.shading,
            "samples": SAMPLES_PER_PIXEL,
            "cull_backfaces": True,
        },
        "mean_psnr_db": round(float(np.mean(finite)), 2) if finite else None,
        "mean_ssim": round(float(np.mean([r.ssim for r in scored])), 4) if scored else None,
        "models": [asdict(r) for r in records],
    }
    # inf (identical images) is not JSON: written as null, with the mean over finite values
    for m in results["models"]:
        if m["psnr_db"] is not None and not math.isfinite(m["psnr_db"]):
            m["psnr_db"] = None
            m["identical"] = True
    (out / "results.json").write_text(json.dumps(results, indent=1) + "\n")
    sheet = contact_sheet(cells, SHEET_CELL)
    sheet.save(out / "contact_sheet.png")
    if args.write_docs:
        write_docs(results, sheet, Path(args.docs))
        print(f"rewrote the table in {args.docs}")
    failures = len(records) - len(scored)
    print(
        f"scored {len(scored)} of {len(records)} models: mean PSNR {results['mean_psnr_db']} dB,"
        f" mean SSIM {results['mean_ssim']}; wrote {out / 'results.json'}"
    )
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())

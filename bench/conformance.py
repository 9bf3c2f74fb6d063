"""Renders every Khronos sample model framed like its reference screenshot; scores it (PSNR, SSIM).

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
- where that silhouette lies inside the screenshot (most screenshots are crops of a larger
  viewer window), renders and scores it again "zoomed": the same viewpoint through pinhole
  intrinsics that put our silhouette's bounding box on the screenshot's (:func:`zoomed_camera`),
  which is what cropping and scaling a screenshot does;
- writes ``DIR/<Name>.png`` and ``DIR/<Name>-zoomed.png`` (our renders, composited),
  ``DIR/contact_sheet.png`` (ours beside the reference, with the scores) and
  ``DIR/results.json``.

``--write-docs`` also rewrites the table between the conformance markers of ``--docs``
(docs/gltf.md) and writes the downscaled sheet ``docs/conformance.jpg`` beside it: the one
command that refreshes the docs after the renderer changes. Exits 0 with a message when the
samples folder is missing; 1 when any model failed (its cell says why).
"""

from __future__ import annotations

import argparse
import json
import math
import re
import subprocess
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import numpy as np  # noqa: E402
from PIL import Image, ImageDraw, ImageFont  # noqa: E402

from renderer.image_metrics import luma, psnr, ssim  # noqa: E402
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

IGNORED_EXTENSION = re.compile(r"extension (\S+) is not supported; ignored")
"""The loader's warning for an extension a file uses and the renderer does not render."""
DEFAULTS_SHOWN = (
    "reflectance",
    "tone_mapping",
    "exposure",
    "environment",
    "shading",
    "headlight",
    "ambient",
)
"""The default settings that decide the look, written into results.json and the docs (those
this renderer has)."""
START_MARKER = "<!-- conformance-table:start (bench/conformance.py --write-docs) -->"
END_MARKER = "<!-- conformance-table:end -->"
SHEET_COLUMNS = 2
SHEET_CELL = 192
DOCS_SHEET_WIDTH = 1000
LABEL_HEIGHT = 28
GAP = 8
BACKDROP = (48, 48, 48)

# What the scores cannot separate, per model, for the docs table: the screenshot's viewpoint,
# background and effects, read off the contact sheet. They describe the references (and the
# framing), so they stay true as the renderer changes; how bright ours is and which of the
# file's extensions the loader ignored are measured into their own columns.
DIFFERENCES: dict[str, str] = {
    "2CylinderEngine": "viewpoint: the file's camera is a close-up, the screenshot a side view"
    " of the whole engine; the reference's black and gold parts are reflective metals",
    "AlphaBlendModeTest": "zoomed, the silhouettes match; the plinth's metal and the marble"
    " reflect the reference's environment",
    "Avocado": "viewpoint: the screenshot is turned, more of the skin shows",
    "Box": "viewpoint: a three-quarter view from above vs the viewer's front face",
    "BoxInterleaved": "as Box; its material has no metallicFactor: a metal (glTF's default 1)",
    "BoxTextured": "as Box (our front face is the logo, head-on)",
    "BoxTextured-Embedded": "as BoxTextured (the same model, data: URIs)",
    "BoxVertexColors": "as Box; no material (see below)",
    "Cameras": "the file's camera: the plane's shape matches; no material (see below)",
    "DamagedHelmet": "viewpoint (a three-quarter view); metal and visor reflect the reference's"
    " environment; the model touches the screenshot's edges: not zoomed",
    "Duck": "zoomed, the file camera's duck matches in size, but the screenshot shows its other"
    " side",
    "EmissiveStrengthTest": "viewpoint (three-quarter from above); the reference's bloom;"
    " vignetted background: not zoomed",
    "LightsPunctualLamp": "the reference's glass shade is translucent"
    " (KHR_materials_transmission); its stand reflects the environment",
    "MultiUVTest": "the file's camera gives the screenshot's pose; skybox background: not zoomed",
    "NormalTangentMirrorTest": "the right-hand spheres are metals that reflect the reference's"
    " environment; skybox-coloured background",
    "NormalTangentTest": "zoomed, the silhouettes match; the right-hand spheres are metals that"
    " reflect the reference's environment",
    "OrientationTest": "viewpoint: the front view from +Z sees the blue arrow head-on and the"
    " cube's frame at the image's edges; skybox background: not zoomed",
    "ReciprocatingSaw": "viewpoint: the file's camera is a close three-quarter view, the"
    " screenshot a side view of the whole saw",
    "SimpleSparseAccessor": "zoomed, the shape matches exactly; no material (see below)",
    "TextureCoordinateTest": "zoomed, the silhouettes match: colour only",
    "TextureSettingsTest": "framing matches; the model fills the screenshot: not zoomed",
    "TextureTransformTest": "the screenshot is cropped tighter and its background is a"
    " gradient: not zoomed",
    "VertexColorTest": "framing matches; the model fills the screenshot: not zoomed",
}


@dataclass
class Scores:
    """How one render of a model compares with its screenshot (``psnr_db`` None: identical
    images, PSNR ∞, which JSON cannot write)."""

    psnr_db: float | None
    ssim: float
    silhouette_iou: float | None
    luma_ratio: float | None
    """Our mean luma over the reference's where both show the model (both silhouettes where
    the screenshot's background is one colour, else our coverage): > 1, ours is brighter."""


@dataclass
class ModelResult:
    """One scored model: what was rendered, how it was framed, and the scores."""

    name: str
    file: str
    width: int
    height: int
    framing: str = ""
    background: list[int] = field(default_factory=list)
    background_uniform: bool = False
    framed: Scores | None = None
    """The rule's framing: the file's camera, else the Sample Viewer's default view."""
    zoomed: Scores | None = None
    """The same viewpoint zoomed and shifted (intrinsics) onto the screenshot's silhouette."""
    zoom: float | None = None
    """The zoomed render's focal length over the rule's (> 1: the screenshot is tighter)."""
    zoom_note: str = ""
    triangles: int = 0
    load_ms: float = 0.0
    render_ms: float = 0.0
    warnings: list[str] = field(default_factory=list)
    ignored_extensions: list[str] = field(default_factory=list)
    """Extensions the file uses that the loader ignored (its warnings say which)."""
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


def reference_silhouette(reference: np.ndarray, background: np.ndarray) -> np.ndarray:
    """(H, W) bool: the screenshot's pixels with a channel more than ``SILHOUETTE_THRESHOLD``
    codes from its background colour (the model, where the background is one colour)."""
    return np.any(
        np.abs(reference.astype(int) - background.astype(int)) > SILHOUETTE_THRESHOLD, axis=-1
    )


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


@dataclass
class Framing:
    """The rule's camera for one model: ``camera`` None = the file's first camera
    (``gltf_camera`` index ``file_camera``); ``yfov`` its vertical field of view in radians
    (None: orthographic, which the crop match leaves alone)."""

    label: str
    camera: CameraSettings | None
    file_camera: int | None
    yfov: float | None

    def with_intrinsics(self, f: float, cx: float, cy: float) -> CameraSettings:
        """The same viewpoint through pinhole intrinsics (focal ``f``, centre ``cx``, ``cy`` in
        output pixels): a zoom and shift of the image, as cropping a screenshot is."""
        if self.camera is None:
            return CameraSettings(gltf_camera=self.file_camera, fx=f, fy=f, cx=cx, cy=cy)
        c = self.camera
        return CameraSettings(
            eye=c.eye,
            target=c.target,
            up=c.up,
            znear=c.znear,
            zfar=c.zfar,
            fx=f,
            fy=f,
            cx=cx,
            cy=cy,
        )


def rule_framing(scene: Scene, width: int, height: int) -> Framing:
    """The file's first camera where it has one, else :func:`viewer_camera`."""
    cameras = scene.world_cameras()
    if not cameras:
        return Framing(
            "viewer fit",
            viewer_camera(scene, width, height),
            None,
            VIEWER_YFOV_DEG * math.pi / 180.0,
        )
    camera = cameras[0][0]
    index = next(i for i, c in enumerate(scene.cameras) if c is camera)
    yfov = camera.yfov if camera.projection == "perspective" else None
    return Framing(f"file camera {index}", None, index, yfov)


def coverage_box(alpha: np.ndarray) -> tuple[float, float, float, float] | None:
    """(x0, y0, x1, y1) pixel edges around the covered pixels of an (H, W) mask, or None when
    it is empty or touches the image's edge (then the box is not the whole model's)."""
    rows, cols = np.flatnonzero(alpha.any(axis=1)), np.flatnonzero(alpha.any(axis=0))
    if rows.size == 0:
        return None
    y0, y1, x0, x1 = rows[0], rows[-1] + 1, cols[0], cols[-1] + 1
    if x0 == 0 or y0 == 0 or x1 == alpha.shape[1] or y1 == alpha.shape[0]:
        return None
    return float(x0), float(y0), float(x1), float(y1)


def rgba8(scene: Scene, settings: RenderSettings) -> np.ndarray:
    """Our (H, W, 4) uint8 straight-alpha sRGB render: the pixels of ``color.png``, through
    the same conversion (and whatever exposure or tone mapping it applies)."""
    from renderer.outputs import output_planes
    from renderer.render import render

    return output_planes(render(scene, settings), "color.png", settings)["png"]


def settings_for(
    width: int, height: int, camera: CameraSettings | None, samples: int
) -> RenderSettings:
    """The defaults, but for the size, the camera, glTF's single-sided culling, ``samples``."""
    return RenderSettings(
        width=width,
        height=height,
        camera=camera,
        cull_backfaces=True,
        samples=samples,
        outputs=["color.png"],
    )


def zoomed_camera(
    scene: Scene, framing: Framing, width: int, height: int, target: tuple[float, ...]
) -> tuple[CameraSettings | None, float | None, str]:
    """The rule's viewpoint with intrinsics that put our silhouette's bounding box on the
    screenshot's ``target`` box (x0, y0, x1, y1): (camera, zoom over the rule's focal, note).

    Measures our box in a render twice the size with the rule's focal length (twice the field
    of view, so a model that overflows the rule's frame is still seen whole); one focal for
    both axes, the geometric mean of the two boxes' width and height ratios."""
    if framing.yfov is None:
        return None, None, "orthographic camera: not zoomed"
    f0 = height / 2.0 / math.tan(framing.yfov / 2.0)
    measure = framing.with_intrinsics(f0, float(width), float(height))
    box = coverage_box(rgba8(scene, settings_for(2 * width, 2 * height, measure, 1))[..., 3] >= 128)
    if box is None:
        return None, None, "our model overflows even twice the field of view"
    # tangent-plane coordinates (X/Z, Y/Z in pixel orientation) of our box's edges
    u0, v0, u1, v1 = (
        (box[0] - width) / f0,
        (box[1] - height) / f0,
        (box[2] - width) / f0,
        (box[3] - height) / f0,
    )
    f = math.sqrt((target[2] - target[0]) / (u1 - u0) * (target[3] - target[1]) / (v1 - v0))
    cx = (target[0] + target[2]) / 2.0 - f * (u0 + u1) / 2.0
    cy = (target[1] + target[3]) / 2.0 - f * (v0 + v1) / 2.0
    return framing.with_intrinsics(f, cx, cy), f / f0, ""


def over_background(rgba: np.ndarray, background: np.ndarray) -> np.ndarray:
    """(H, W, 4) uint8 straight alpha over a flat (3,) colour → (H, W, 3) uint8."""
    alpha = rgba[..., 3:4].astype(np.float64) / 255.0
    mixed = rgba[..., :3] * alpha + background.astype(np.float64) * (1.0 - alpha)
    return np.clip(np.rint(mixed), 0, 255).astype(np.uint8)


def compare(
    rgba: np.ndarray, reference: np.ndarray, background: np.ndarray, silhouette: np.ndarray | None
) -> tuple[Scores, np.ndarray]:
    """(the scores of one render against the screenshot, the render over the background).

    ``silhouette``: the screenshot's model pixels, where its background is one colour; the
    IoU is of it and our coverage (alpha ≥ 50 %)."""
    ours = over_background(rgba, background)
    db = psnr(ours, reference)
    covered = rgba[..., 3] >= 128
    iou, shared = None, covered
    if silhouette is not None:
        union = np.count_nonzero(covered | silhouette)
        iou = round(1.0 if union == 0 else np.count_nonzero(covered & silhouette) / union, 3)
        shared = covered & silhouette
    ratio = None
    if shared.any():
        theirs = float(luma(reference[shared]).mean())
        ratio = round(float(luma(ours[shared]).mean()) / theirs, 3) if theirs > 0 else None
    return Scores(
        round(db, 2) if math.isfinite(db) else None,
        round(ssim(ours, reference), 4),
        iou,
        ratio,
    ), ours


def score(
    name: str, path: Path, shot: Path
) -> tuple[ModelResult, list[np.ndarray | None], np.ndarray]:
    """(record, [our render framed by the rule, zoomed (None where not)] over the
    screenshot's background (H, W, 3), the screenshot (H, W, 3))."""
    reference = reference_rgb(shot)
    background, uniform = background_colour(reference)
    height, width = reference.shape[:2]
    record = ModelResult(name, str(Path(*path.parts[-3:])), width, height)
    record.background, record.background_uniform = background.tolist(), uniform
    silhouette = reference_silhouette(reference, background) if uniform else None
    try:
        assets = {
            p.name: p.read_bytes() for p in path.parent.iterdir() if p.is_file() and p != path
        }
        start = time.perf_counter()
        scene = load_gltf(path.read_bytes(), assets)
        loaded = time.perf_counter()
        framing = rule_framing(scene, width, height)
        rgba = rgba8(scene, settings_for(width, height, framing.camera, SAMPLES_PER_PIXEL))
        rendered = time.perf_counter()
    except Exception as exc:  # report and go on: the sheet shows which model failed
        record.error = f"{type(exc).__name__}: {exc}"
        return record, [None, None], reference
    record.framing, record.triangles = framing.label, scene.triangle_count
    record.load_ms = round(1000 * (loaded - start), 1)
    record.render_ms = round(1000 * (rendered - loaded), 1)
    record.warnings = list(scene.warnings)
    record.ignored_extensions = [
        m.group(1) for w in scene.warnings if (m := IGNORED_EXTENSION.search(w))
    ]
    record.framed, ours = compare(rgba, reference, background, silhouette)
    zoomed = None
    target = coverage_box(silhouette) if silhouette is not None else None
    if silhouette is None:
        record.zoom_note = "the screenshot's background is not one colour: not zoomed"
    elif target is None:
        record.zoom_note = "the screenshot's model touches its edge: not zoomed"
    else:
        try:
            camera, zoom, record.zoom_note = zoomed_camera(scene, framing, width, height, target)
            if camera is not None:
                rgba = rgba8(scene, settings_for(width, height, camera, SAMPLES_PER_PIXEL))
                record.zoomed, zoomed = compare(rgba, reference, background, silhouette)
                record.zoom = round(zoom, 3)
        except Exception as exc:  # the rule's scores stand; say why there is no zoomed one
            record.zoom_note = f"zoom failed: {type(exc).__name__}: {exc}"
    return record, [ours, zoomed], reference


def fit(image: Image.Image, size: int) -> Image.Image:
    """``image`` scaled to fit a size×size cell over the backdrop."""
    image = image.convert("RGB")
    image.thumbnail((size, size), Image.Resampling.LANCZOS)
    cell = Image.new("RGB", (size, size), BACKDROP)
    cell.paste(image, ((size - image.width) // 2, (size - image.height) // 2))
    return cell


def score_text(scores: Scores | None) -> str:
    if scores is None:
        return "-"
    db = "inf" if scores.psnr_db is None else f"{scores.psnr_db:.1f}"
    iou = "" if scores.silhouette_iou is None else f" IoU {scores.silhouette_iou:.2f}"
    return f"{db} dB SSIM {scores.ssim:.3f}{iou}"


def caption(record: ModelResult) -> str:
    if record.error:
        return record.error
    return f"{record.framing}: {score_text(record.framed)}; zoomed: {score_text(record.zoomed)}"


def contact_sheet(
    cells: list[tuple[ModelResult, list[np.ndarray | None], np.ndarray]], size: int
) -> Image.Image:
    """A grid of (ours by the rule | ours zoomed | reference) triples, each labelled with
    its name and scores."""
    font = ImageFont.load_default()
    group_width = 3 * size + 2 * GAP
    rows = -(-len(cells) // SHEET_COLUMNS)
    sheet = Image.new(
        "RGB",
        (
            SHEET_COLUMNS * (group_width + 2 * GAP) + GAP,
            rows * (size + LABEL_HEIGHT + GAP) + GAP + 16,
        ),
        (255, 255, 255),
    )
    draw = ImageDraw.Draw(sheet)
    draw.text(
        (GAP, 2),
        "each model: ours, framed by the file's camera or the Sample Viewer's default view |"
        " ours, zoomed onto the screenshot's silhouette | the Khronos reference screenshot",
        fill=(0, 0, 0),
        font=font,
    )
    for i, (record, renders, reference) in enumerate(cells):
        x = GAP + (i % SHEET_COLUMNS) * (group_width + 2 * GAP)
        y = GAP + 16 + (i // SHEET_COLUMNS) * (size + LABEL_HEIGHT + GAP)
        for k, ours in enumerate(renders):
            left = x + k * (size + GAP)
            if ours is not None:
                sheet.paste(fit(Image.fromarray(ours), size), (left, y))
            else:
                draw.rectangle([left, y, left + size - 1, y + size - 1], fill=BACKDROP)
                label = "FAILED" if record.error else "not zoomed"
                draw.text((left + 4, y + 4), label, fill=(255, 255, 255), font=font)
        sheet.paste(fit(Image.fromarray(reference), size), (x + 2 * (size + GAP), y))
        draw.text((x, y + size + 2), record.name, fill=(0, 0, 0), font=font)
        draw.text((x, y + size + 14), caption(record)[:100], fill=(90, 90, 90), font=font)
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


def _cells(scores: dict | None) -> str:
    """Three table cells (PSNR dB, SSIM, silhouette IoU) of one results.json score block."""
    if scores is None:
        return " | | "
    db = "∞" if scores["psnr_db"] is None else f"{scores['psnr_db']:.2f}"
    iou = "" if scores["silhouette_iou"] is None else f"{scores['silhouette_iou']:.2f}"
    return f"{db} | {scores['ssim']:.3f} | {iou}"


def docs_table(results: dict) -> str:
    """The docs' Markdown table of ``results`` (results.json's shape) with its preamble."""
    defaults = ", ".join(f"{k} `{json.dumps(v)}`" for k, v in results["defaults"].items())
    means = results["means"]
    lines = [
        f"Measured with `{results['command']}` at renderer `{results['revision']}` (default"
        f" settings: {defaults}; samples {results['settings']['samples']}, back faces culled)."
        " Means over the"
        f" {means['models']} models: PSNR {means['framed_psnr_db']:.2f} dB, SSIM"
        f" {means['framed_ssim']:.3f} as framed by the rule; over the {means['zoomed_models']}"
        f" zoomed ones, PSNR {means['zoomed_psnr_db']:.2f} dB, SSIM"
        f" {means['zoomed_ssim']:.3f} zoomed vs {means['zoomed_framed_ssim']:.3f} unzoomed.",
        "",
        "| model | size | framing | PSNR dB | SSIM | IoU | zoom | zoomed PSNR dB | zoomed SSIM"
        " | zoomed IoU | luma ours/ref | what still differs |",
        "| --- | ---: | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | --- |",
    ]
    for m in results["models"]:
        if m["error"]:
            lines.append(f"| {m['name']} | | | | | | | | | | | failed: {m['error']} |")
            continue
        zoom = "" if m["zoom"] is None else f"{m['zoom']:.2f}×"
        best = m["zoomed"] or m["framed"]
        ratio = "" if best["luma_ratio"] is None else f"{best['luma_ratio']:.2f}"
        notes = [DIFFERENCES.get(m["name"], "")]
        if m["ignored_extensions"]:
            notes.insert(0, "ignored: " + ", ".join(m["ignored_extensions"]))
        why = "; ".join(n for n in notes if n)
        lines.append(
            f"| {m['name']} | {m['width']}×{m['height']} | {m['framing']} |"
            f" {_cells(m['framed'])} | {zoom} | {_cells(m['zoomed'])} | {ratio} | {why} |"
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
    small.save(docs.parent / "conformance.jpg", quality=75, optimize=True)


def _mean(values: list[float | None]) -> float | None:
    """The mean of the finite values (an identical image's PSNR, ∞, is left out)."""
    finite = [v for v in values if v is not None and math.isfinite(v)]
    return round(float(np.mean(finite)), 4) if finite else None


def summary(records: list[ModelResult]) -> dict:
    """results.json's means: by the rule over every scored model; zoomed, over the models that
    were zoomed, beside the rule's SSIM of the same models."""
    scored = [r for r in records if r.framed is not None]
    zoomed = [r for r in scored if r.zoomed is not None]
    return {
        "models": len(scored),
        "framed_psnr_db": _mean([r.framed.psnr_db for r in scored]),
        "framed_ssim": _mean([r.framed.ssim for r in scored]),
        "zoomed_models": len(zoomed),
        "zoomed_psnr_db": _mean([r.zoomed.psnr_db for r in zoomed]),
        "zoomed_ssim": _mean([r.zoomed.ssim for r in zoomed]),
        "zoomed_framed_ssim": _mean([r.framed.ssim for r in zoomed]),
    }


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
        record, renders, reference = score(name, path, shots[0])
        for suffix, ours in zip(("", "-zoomed"), renders, strict=True):
            if ours is not None:
                Image.fromarray(ours).save(out / f"{name}{suffix}.png")
        print(f"{name:24s} {caption(record)}")
        cells.append((record, renders, reference))
    records = [c[0] for c in cells]
    defaults = RenderSettings()
    results = {
        "command": "python bench/conformance.py",
        "revision": renderer_revision(),
        "defaults": defaults.model_dump(mode="json", include=set(DEFAULTS_SHOWN)),
        "settings": {"samples": SAMPLES_PER_PIXEL, "cull_backfaces": True},
        "means": summary(records),
        "models": [asdict(r) for r in records],
    }
    (out / "results.json").write_text(json.dumps(results, indent=1, ensure_ascii=False) + "\n")
    sheet = contact_sheet(cells, SHEET_CELL)
    sheet.save(out / "contact_sheet.png")
    if args.write_docs:
        write_docs(results, sheet, Path(args.docs))
        print(f"rewrote the table in {args.docs}")
    failures = sum(r.error is not None for r in records)
    means = results["means"]
    print(
        f"scored {means['models']} of {len(records)} models: mean PSNR"
        f" {means['framed_psnr_db']} dB, SSIM {means['framed_ssim']}; zoomed"
        f" ({means['zoomed_models']}): PSNR {means['zoomed_psnr_db']} dB, SSIM"
        f" {means['zoomed_ssim']}; wrote {out / 'results.json'}"
    )
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())

"""Renders every Khronos sample model and writes a contact sheet beside the reference shots.

Usage: python bench/conformance.py [SAMPLES_DIR] [--out DIR] [--size N]

SAMPLES_DIR defaults to ../shared/gltf-samples relative to the repository root. For each model
file (``<Name>/glTF*/<file>.glb|.gltf``, the sibling files supplied as assets) this renders a
``size``×``size`` image with the default settings (the file's first camera, else automatic
framing; the headlight when the file has no lights) to ``DIR/<Name>.png`` (a second variant of
the same model gets ``<Name>-<variant>.png``), then ``DIR/contact_sheet.png``: per model our
render beside ``<Name>/screenshot/screenshot.*``, names under them. Exits 0 with a message when
the samples folder is missing; 1 when any model failed (its cell says why).
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from PIL import Image, ImageDraw, ImageFont  # noqa: E402

from renderer.scene.gltf import load_gltf  # noqa: E402
from renderer.settings import RenderSettings  # noqa: E402

COLUMNS = 3
LABEL_HEIGHT = 28
GAP = 8
BACKDROP = (48, 48, 48)


@dataclass
class Entry:
    """One rendered model: its output name, our image (or None) and the reference image."""

    name: str
    ours: Image.Image | None
    reference: Image.Image | None
    note: str


def model_files(samples: Path) -> list[Path]:
    """Every loadable model file of the corpus, sorted by model then variant."""
    return sorted(p for p in samples.glob("*/glTF*/*") if p.suffix in (".glb", ".gltf"))


def output_name(path: Path, taken: set[str]) -> str:
    model, variant = path.parts[-3], path.parts[-2]
    name = model if model not in taken else f"{model}-{variant.removeprefix('glTF-') or 'glTF'}"
    taken.add(name)
    return name


def render_model(path: Path, size: int) -> tuple[bytes, str]:
    """(color.png bytes, a note with triangles and times) for one model file."""
    from renderer.outputs import encode_output
    from renderer.render import render

    assets = {p.name: p.read_bytes() for p in path.parent.iterdir() if p.is_file() and p != path}
    start = time.perf_counter()
    scene = load_gltf(path.read_bytes(), assets)
    loaded = time.perf_counter()
    # glTF semantics: single-sided materials are culled (the API default keeps back faces).
    settings = RenderSettings(width=size, height=size, cull_backfaces=True)
    result = render(scene, settings)
    rendered = time.perf_counter()
    png = encode_output(result, "color.png", settings)
    note = (
        f"{scene.triangle_count} tris, load {1000 * (loaded - start):.0f} ms, "
        f"render {1000 * (rendered - loaded):.0f} ms"
    )
    if scene.warnings:
        note += f", {len(scene.warnings)} warnings"
    return png, note


def fit(image: Image.Image, size: int) -> Image.Image:
    """``image`` scaled to fit a size×size cell over the backdrop (alpha composited)."""
    image = image.convert("RGBA")
    image.thumbnail((size, size), Image.Resampling.LANCZOS)
    cell = Image.new("RGBA", (size, size), BACKDROP + (255,))
    cell.alpha_composite(image, ((size - image.width) // 2, (size - image.height) // 2))
    return cell.convert("RGB")


def contact_sheet(entries: list[Entry], size: int) -> Image.Image:
    """A grid of (ours | reference) pairs, each labelled with its name and note."""
    font = ImageFont.load_default()
    pair_width = 2 * size + GAP
    rows = -(-len(entries) // COLUMNS)
    sheet = Image.new(
        "RGB",
        (COLUMNS * (pair_width + GAP) + GAP, rows * (size + LABEL_HEIGHT + GAP) + GAP + 16),
        (255, 255, 255),
    )
    draw = ImageDraw.Draw(sheet)
    draw.text(
        (GAP, 2),
        "each pair: our render (left) | Khronos reference screenshot (right)",
        fill=(0, 0, 0),
        font=font,
    )
    for i, entry in enumerate(entries):
        x = GAP + (i % COLUMNS) * (pair_width + GAP)
        y = GAP + 16 + (i // COLUMNS) * (size + LABEL_HEIGHT + GAP)
        if entry.ours is not None:
            sheet.paste(fit(entry.ours, size), (x, y))
        else:
            draw.rectangle([x, y, x + size - 1, y + size - 1], fill=(120, 0, 0))
            draw.text((x + 4, y + 4), "FAILED", fill=(255, 255, 255), font=font)
        if entry.reference is not None:
            sheet.paste(fit(entry.reference, size), (x + size + GAP, y))
        draw.text((x, y + size + 2), entry.name, fill=(0, 0, 0), font=font)
        draw.text((x, y + size + 14), entry.note[:80], fill=(90, 90, 90), font=font)
    return sheet


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("samples", nargs="?", default=str(REPO / "../shared/gltf-samples"))
    parser.add_argument("--out", default=str(REPO / "conformance"))
    parser.add_argument("--size", type=int, default=256)
    args = parser.parse_args()
    samples = Path(args.samples)
    files = model_files(samples) if samples.is_dir() else []
    if not files:
        print(f"conformance: no glTF samples under {samples}; nothing to do")
        return 0
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    entries: list[Entry] = []
    taken: set[str] = set()
    failures = 0
    for path in files:
        name = output_name(path, taken)
        shots = sorted((path.parents[1] / "screenshot").glob("screenshot.*"))
        reference = Image.open(shots[0]) if shots else None
        try:
            png, note = render_model(path, args.size)
        except Exception as exc:  # report and go on: the sheet shows which model failed
            failures += 1
            note = f"{type(exc).__name__}: {exc}"
            print(f"{name:28s} FAILED {note}")
            entries.append(Entry(name, None, reference, note))
            continue
        (out / f"{name}.png").write_bytes(png)
        print(f"{name:28s} {note}")
        entries.append(Entry(name, Image.open(out / f"{name}.png"), reference, note))
    contact_sheet(entries, args.size).save(out / "contact_sheet.png")
    print(f"wrote {len(entries) - failures} renders and {out / 'contact_sheet.png'}")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())

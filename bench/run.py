"""Renderer benchmarks beside the llvmpipe peer, measured in the same run.

Writes the scenes (bench/scenes.py), renders each with ``python -m renderer SCENE --time N
--warmup 3`` (rendering only) and with the peer (``peer_render.py --timing N``: draw +
readback, 2 llvmpipe threads), compares the two images (PSNR of the sRGB PNGs), and prints a
Markdown table; ``--write BENCHMARKS.md`` replaces the table between the markers there.

Both sides follow one rule: a fresh process per case, its first ``WARMUP`` frames (3, the
peer's fixed count: shader JIT for the peer; first-touch page faults, the thread pool's start
and numba's dispatch for us) rendered and discarded, then N timed frames (default 20).

The peer is a measuring tool beside the project (``../shared/peer``), never a dependency: its
Python must have moderngl (see its README); without it only our times are reported.

usage: python bench/run.py [--peer-python PY] [--peer-dir DIR] [-n N] [--only SCENE] [--write FILE]
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import re
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
from PIL import Image

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from bench.scenes import write_scenes  # noqa: E402
from renderer.image_metrics import psnr  # noqa: E402

CASES = [  # scene, width, height, shading, our extra settings
    ("sphere_100k", 1024, 1024, "phong", {}),
    ("sphere_100k", 1024, 1024, "phong", {"reflectance": "pbr"}),  # no peer: it draws Phong
    ("sphere_1m", 1024, 1024, "phong", {}),
    ("sphere_1m", 1024, 1024, "gouraud", {}),
    ("textured_plane", 1920, 1080, "phong", {"texture_filter": "trilinear"}),
    ("small_scene", 256, 256, "phong", {}),
]
FILTER_CASES = ["summed_area", "anisotropic"]
"""Filters timed on textured_plane beside its trilinear row (ours only: the peer has one)."""
START, END = "<!-- bench:start -->", "<!-- bench:end -->"
WARMUP = 3  # untimed frames per process; peer_render.py --timing always discards 3


def ours(
    scene: Path,
    width: int,
    height: int,
    shading: str,
    extra: dict,
    n: int,
    png: Path,
    threads: int,
) -> dict:
    # The peer culls back faces of single-sided materials; so do we here, for the same work.
    # The peer draws the README's Phong mapping: so do we (glTF's default would be PBR).
    settings = {
        "width": width,
        "height": height,
        "shading": shading,
        "cull_backfaces": True,
        "reflectance": "phong",
        "tone_mapping": "none",
        **extra,
    }
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "renderer",
            str(scene),
            "-o",
            str(png),
            "--settings",
            json.dumps(settings),
            "--time",
            str(n),
            "--warmup",
            str(WARMUP),
            "--threads",
            str(threads),
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
    )
    return json.loads(proc.stdout.strip().splitlines()[-1])


def peer(
    python: str,
    peer_dir: Path,
    scene: Path,
    width: int,
    height: int,
    shading: str,
    n: int,
    png: Path,
) -> dict | None:
    out = png.with_suffix(".json")
    cmd = [
        python,
        str(peer_dir / "peer_render.py"),
        str(scene),
        "--size",
        f"{width}x{height}",
        "--shading",
        shading,
        "--point-falloff",
        "inverse-square",
        "--srgb",
        "--out",
        str(png),
        "--timing",
        str(n),
        "--json",
        str(out),
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        print(f"peer failed on {scene.name}: {proc.stderr.strip()[-300:]}", file=sys.stderr)
        return None
    return json.loads(out.read_text())


def png_psnr(a: Path, b: Path) -> float | None:
    """renderer.image_metrics.psnr of two PNGs' RGB; None when one is missing or sizes differ."""
    if not (a.exists() and b.exists()):
        return None
    x = np.asarray(Image.open(a).convert("RGB"))
    y = np.asarray(Image.open(b).convert("RGB"))
    return psnr(x, y) if x.shape == y.shape else None


def machine() -> str:
    cpu = "unknown CPU"
    try:
        text = Path("/proc/cpuinfo").read_text()
        cpu = re.search(r"model name\s*:\s*(.+)", text).group(1).strip()
    except (OSError, AttributeError):
        pass
    return (
        f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}, numpy {np.__version__}"
    )


def load_average() -> str:
    try:
        return f"{os.getloadavg()[0]:.1f}"
    except OSError:
        return "unknown"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--peer-python", default=os.environ.get("PEER_PYTHON", ""))
    ap.add_argument(
        "--peer-dir", default=os.environ.get("PEER_DIR", str(ROOT.parent / "shared" / "peer"))
    )
    ap.add_argument("-n", type=int, default=20, help="timed frames per case and process")
    ap.add_argument("--only", action="append", help="run only this scene (repeatable)")
    ap.add_argument("--write", help="update the table in this Markdown file")
    args = ap.parse_args()

    scenes = write_scenes(ROOT / "bench" / "scenes")
    out_dir = Path(tempfile.mkdtemp(prefix="bench-"))
    rows = []
    for name, w, h, shading, extra in CASES:
        if args.only and name not in args.only:
            continue
        reflectance = extra.get("reflectance", "phong")
        label = shading if reflectance == "phong" else f"{shading} ({reflectance})"
        mine_png, peer_png = (
            out_dir / f"{name}-{shading}-{reflectance}-ours.png",
            out_dir / f"{name}-{shading}-{reflectance}-peer.png",
        )
        mine = ours(scenes[name], w, h, shading, extra, args.n, mine_png, 2)
        one = ours(scenes[name], w, h, shading, extra, args.n, mine_png.with_suffix(".1.png"), 1)
        theirs = None
        if args.peer_python and reflectance == "phong":
            theirs = peer(
                args.peer_python,
                Path(args.peer_dir),
                scenes[name],
                w,
                h,
                shading,
                args.n,
                peer_png,
            )
        peer_ms = theirs["draw_readback_median_ms"] if theirs else None
        peer_min_ms = theirs["draw_readback_min_ms"] if theirs else None
        rows.append(
            {
                "scene": name,
                "triangles": mine["triangles"],
                "size": f"{w}×{h}",
                "shading": label,
                "ours_ms": mine["median_ms"],
                "ours_min_ms": mine["min_ms"],
                "ours_1_thread_ms": one["median_ms"],
                "ours_1_thread_min_ms": one["min_ms"],
                "peer_ms": peer_ms,
                "peer_min_ms": peer_min_ms,
                "ratio": round(mine["median_ms"] / peer_ms, 1) if peer_ms else None,
                "min_ratio": round(mine["min_ms"] / peer_min_ms, 1) if peer_min_ms else None,
                "psnr": png_psnr(mine_png, peer_png),
            }
        )
        print(json.dumps(rows[-1]), flush=True)

    today = datetime.date.today().isoformat()
    lines = [
        f"Measured {today} on {machine()}, load average {load_average()} before the run; "
        f"each case a fresh process per column, its first {WARMUP} frames discarded, then "
        f"the median (min) of {args.n} frames: ours rendering only (compiled kernels), the "
        "peer's draw + readback (LP_NUM_THREADS=2). The ratios compare our two threads with "
        "the peer's two: medians, and minimums in brackets.",
        "",
        "| scene | triangles | size | shading | ours, 2 threads: median ms (min) "
        "| ours, 1 thread | llvmpipe peer ms | ratio (of minimums) | PSNR vs peer dB |",
        "| --- | ---: | --- | --- | ---: | ---: | ---: | ---: | ---: |",
    ]
    for r in rows:
        peer_txt = f"{r['peer_ms']:.1f} ({r['peer_min_ms']:.1f})" if r["peer_ms"] else "n/a"
        ratio = f"{r['ratio']}× ({r['min_ratio']}×)" if r["ratio"] else "n/a"
        ps = f"{r['psnr']:.1f}" if r["psnr"] not in (None, float("inf")) else "n/a"
        lines.append(
            f"| {r['scene']} | {r['triangles']:,} | {r['size']} | {r['shading']} | "
            f"{r['ours_ms']:.1f} ({r['ours_min_ms']:.1f}) | "
            f"{r['ours_1_thread_ms']:.1f} ({r['ours_1_thread_min_ms']:.1f}) | "
            f"{peer_txt} | {ratio} | "
            f"{ps} |"
        )
    plane = next((r for r in rows if r["scene"] == "textured_plane"), None)
    if plane is not None:
        lines += [
            "",
            "textured_plane, the other filters (issue 8: ≤ 2× trilinear), same rule:",
            "",
            "| texture_filter | 2 threads: median ms (min) | × trilinear | 1 thread | × trilinear "
            "|",
            "| --- | ---: | ---: | ---: | ---: |",
        ]
        w, h, shading = 1920, 1080, "phong"
        for name in FILTER_CASES:
            extra = {"texture_filter": name}
            png = out_dir / f"textured_plane-{name}.png"
            two = ours(scenes["textured_plane"], w, h, shading, extra, args.n, png, 2)
            one = ours(scenes["textured_plane"], w, h, shading, extra, args.n, png, 1)
            print(json.dumps({"filter": name, "two": two, "one": one}), flush=True)
            lines.append(
                f"| {name} | {two['median_ms']:.1f} ({two['min_ms']:.1f}) | "
                f"{two['median_ms'] / plane['ours_ms']:.2f}× "
                f"({two['min_ms'] / plane['ours_min_ms']:.2f}×) | "
                f"{one['median_ms']:.1f} ({one['min_ms']:.1f}) | "
                f"{one['median_ms'] / plane['ours_1_thread_ms']:.2f}× "
                f"({one['min_ms'] / plane['ours_1_thread_min_ms']:.2f}×) |"
            )
    table = "\n".join(lines)
    print(table)
    if args.write:
        path = Path(args.write)
        text = path.read_text() if path.exists() else f"{START}\n{END}\n"
        pattern = re.compile(re.escape(START) + ".*?" + re.escape(END), re.S)
        path.write_text(pattern.sub(lambda _: f"{START}\n{table}\n{END}", text))
    print(f"images in {out_dir}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())

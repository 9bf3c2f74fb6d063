"""Renderer benchmarks beside the llvmpipe peer, measured in the same run.

Writes the scenes (bench/scenes.py), renders each with ``python -m renderer SCENE --time N
--warmup 3`` (rendering only) and with the peer (``peer_render.py --timing N``: draw +
readback, 2 llvmpipe threads), compares the two images (PSNR of the sRGB PNGs), and prints a
Markdown table; ``--write BENCHMARKS.md`` replaces the table between the markers there.

Both sides follow one rule: a fresh process per case, its first ``WARMUP`` frames (3, the
peer's fixed count: shader JIT for the peer; first-touch page faults, the thread pool's start
and numba's dispatch for us) rendered and discarded, then N timed frames (default 20).

Rounds (``--rounds R``, default 3): each case is measured R times, ours and the peer's
processes alternating (ours 2 threads, the peer, ours 1 thread; the next round starts with
the peer), because a shared machine's speed drifts by up to 1.6× over tens of seconds and a
ratio of two measurements minutes apart measures the drift. A row's ratio is the median of
the rounds' own ratios (each round's two medians, taken seconds apart); its times are the
median of the rounds' medians and the least minimum. The other filters are timed the same
way against trilinear, alternating with it.

The peer is a measuring tool beside the project (``../shared/peer``), never a dependency: its
Python must have moderngl (see its README); without it only our times are reported.

usage: python bench/run.py [--peer-python PY] [--peer-dir DIR] [-n N] [--rounds R] [--only SCENE]
       [--write FILE]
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


def rounds_summary(runs: list[dict]) -> tuple[float, float]:
    """(median of the runs' medians, least minimum) in ms."""
    return float(np.median([r["median_ms"] for r in runs])), min(r["min_ms"] for r in runs)


def round_ratios(mine: list[dict], theirs: list[dict]) -> list[float]:
    """Each round's ours ÷ theirs, of its two medians."""
    return [a["median_ms"] / b["median_ms"] for a, b in zip(mine, theirs, strict=True)]


def paired_ratio(mine: list[dict], theirs: list[dict]) -> tuple[float, float]:
    """(median of :func:`round_ratios`; least minimum ÷ least minimum)."""
    return float(np.median(round_ratios(mine, theirs))), min(a["min_ms"] for a in mine) / min(
        b["min_ms"] for b in theirs
    )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--peer-python", default=os.environ.get("PEER_PYTHON", ""))
    ap.add_argument(
        "--peer-dir", default=os.environ.get("PEER_DIR", str(ROOT.parent / "shared" / "peer"))
    )
    ap.add_argument("-n", type=int, default=20, help="timed frames per case and process")
    ap.add_argument(
        "--rounds", type=int, default=3, help="alternated measurements per case (see above)"
    )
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
        with_peer = bool(args.peer_python) and reflectance == "phong"
        two: list[dict] = []
        one: list[dict] = []
        theirs: list[dict] = []
        for k in range(max(1, args.rounds)):
            # ours (2 threads), the peer, ours (1 thread); every other round the peer first
            order = ("peer", "two", "one") if k % 2 else ("two", "peer", "one")
            for step in order:
                if step == "two":
                    two.append(ours(scenes[name], w, h, shading, extra, args.n, mine_png, 2))
                elif step == "one":
                    png = mine_png.with_suffix(".1.png")
                    one.append(ours(scenes[name], w, h, shading, extra, args.n, png, 1))
                elif with_peer:
                    run = peer(
                        args.peer_python, Path(args.peer_dir), scenes[name], w, h, shading,
                        args.n, peer_png,
                    )  # fmt: skip
                    if run is not None:
                        theirs.append(
                            {
                                "median_ms": run["draw_readback_median_ms"],
                                "min_ms": run["draw_readback_min_ms"],
                            }
                        )
        paired = len(theirs) == len(two)
        ours_ms, ours_min_ms = rounds_summary(two)
        one_ms, one_min_ms = rounds_summary(one)
        peer_ms, peer_min_ms = rounds_summary(theirs) if paired else (None, None)
        ratio, min_ratio = paired_ratio(two, theirs) if paired else (None, None)
        rows.append(
            {
                "scene": name,
                "triangles": two[0]["triangles"],
                "size": f"{w}×{h}",
                "shading": label,
                "ours_ms": ours_ms,
                "ours_min_ms": ours_min_ms,
                "ours_1_thread_ms": one_ms,
                "ours_1_thread_min_ms": one_min_ms,
                "peer_ms": peer_ms,
                "peer_min_ms": peer_min_ms,
                "ratio": round(ratio, 1) if ratio else None,
                "min_ratio": round(min_ratio, 1) if min_ratio else None,
                "round_ratios": (
                    [round(x, 2) for x in round_ratios(two, theirs)] if paired else []
                ),
                "psnr": png_psnr(mine_png, peer_png),
            }
        )
        print(json.dumps(rows[-1]), flush=True)

    today = datetime.date.today().isoformat()
    lines = [
        f"Measured {today} on {machine()}, load average {load_average()} before the run; "
        f"each case a fresh process per column and round, its first {WARMUP} frames "
        f"discarded, then {args.n} frames: ours rendering only (compiled kernels), the peer's "
        f"draw + readback (LP_NUM_THREADS=2); {max(1, args.rounds)} rounds alternating ours "
        "and the peer (bench/run.py). Times: the median of the rounds' medians (the least "
        "minimum). The ratios compare our two threads with the peer's two: the median of the "
        "rounds' own ratios (each round's processes seconds apart), and the least minimums' "
        "in brackets; the rounds' ratios in the last column.",
        "",
        "| scene | triangles | size | shading | ours, 2 threads: median ms (min) "
        "| ours, 1 thread | llvmpipe peer ms | ratio (of minimums) | PSNR vs peer dB "
        "| rounds' ratios |",
        "| --- | ---: | --- | --- | ---: | ---: | ---: | ---: | ---: | --- |",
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
            f"{ps} | {', '.join(f'{x}×' for x in r['round_ratios']) or 'n/a'} |"
        )
    plane = next((r for r in rows if r["scene"] == "textured_plane"), None)
    if plane is not None:
        lines += [
            "",
            "textured_plane, the other filters (issue 8: ≤ 2× trilinear), same rule, each "
            "alternating with trilinear in its rounds (ratios: the median of the rounds' own):",
            "",
            "| texture_filter | 2 threads: median ms (min) | × trilinear | 1 thread | × trilinear "
            "|",
            "| --- | ---: | ---: | ---: | ---: |",
        ]
        w, h, shading = 1920, 1080, "phong"
        trilinear = {"texture_filter": "trilinear"}
        for name in FILTER_CASES:
            extra = {"texture_filter": name}
            png = out_dir / f"textured_plane-{name}.png"
            runs: dict[tuple[str, int], list[dict]] = {}
            for k in range(max(1, args.rounds)):
                for threads in (2, 1):  # the filter and trilinear alternating, seconds apart
                    for f, x in ((name, extra), ("trilinear", trilinear))[:: 1 if k % 2 else -1]:
                        run = ours(scenes["textured_plane"], w, h, shading, x, args.n, png, threads)
                        runs.setdefault((f, threads), []).append(run)
            print(json.dumps({"filter": name, "runs": {str(k): v for k, v in runs.items()}}))
            cells = []
            for threads in (2, 1):
                mine, base = runs[(name, threads)], runs[("trilinear", threads)]
                med, low = rounds_summary(mine)
                ratio, min_ratio = paired_ratio(mine, base)
                cells.append(f"{med:.1f} ({low:.1f}) | {ratio:.2f}× ({min_ratio:.2f}×)")
            lines.append(f"| {name} | {cells[0]} | {cells[1]} |")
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

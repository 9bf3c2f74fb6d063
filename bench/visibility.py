"""The survey's comparison, measured: every visibility mode and both rasterizers on scenes of
growing complexity.

Scenes are stacks of random quads parallel to the image plane, each at its own depth (so no
two intersect and every mode is exact on them), sized so that the frame's mean depth
complexity (covered quads per pixel) is ``depth``; and the benchmark UV sphere (a closed
mesh). Three sweeps: triangles 10 … 1M at depth complexity 4 (256²), depth complexity
1 … 20 at 10k triangles (256²), resolution 128² … 1024² at 10k triangles (depth 4). Each
case is rendered ``--repeats`` times per mode, modes interleaved, and the minimum of the
wall time of ``render()`` (unlit shading, so that visibility dominates) is kept, with the
stages that are visibility (triangle setup, which builds the newell and bsp paint lists, and
rasterize). A mode is not run on a larger case of a sweep when its last time, extrapolated
by the growth of its last two (a power law, exponent between 1 and 2), passes ``--cap``
seconds (the table says "capped").

Writes ``docs/visibility.png`` (matplotlib) and the table between the markers of
``docs/visibility.md``; prints the table.

usage: python bench/visibility.py [--repeats N] [--cap SECONDS] [--quick]
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import re
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from bench.scenes import uv_sphere  # noqa: E402
from renderer.render import render  # noqa: E402
from renderer.scene.model import Material, Mesh, Node, Primitive, Scene  # noqa: E402
from renderer.settings import RenderSettings  # noqa: E402

MODES = [  # label, settings
    ("zbuffer", {}),
    ("zbuffer sweep_line", {"rasterizer": "sweep_line"}),
    ("painter", {"visibility": "painter"}),
    ("painter sweep_line", {"visibility": "painter", "rasterizer": "sweep_line"}),
    ("newell", {"visibility": "newell"}),
    ("warnock", {"visibility": "warnock"}),
    ("watkins", {"visibility": "watkins"}),
    ("bsp", {"visibility": "bsp"}),
]
CAMERA = {"eye": [0, 0, 0], "target": [0, 0, -1], "yfov_deg": 60}
DOC = ROOT / "docs" / "visibility.md"
PLOT = ROOT / "docs" / "visibility.png"
START, END = "<!-- visibility-bench:start -->", "<!-- visibility-bench:end -->"


def quad_stack(triangles: int, depth: float, seed: int = 0) -> Scene:
    """triangles / 2 random quads parallel to the image plane at distinct depths, their
    total projected area ``depth`` frames, in random scene order."""
    rng = np.random.default_rng(seed)
    n = max(1, triangles // 2)
    # The frame at z = −1 spans ±tan(30°) vertically, ±tan(30°) horizontally (square frames).
    half = np.tan(np.radians(30))
    side = min(2 * half * np.sqrt(depth / n), 2 * half)  # in units of the z = −1 plane
    z = -2.0 - 2.0 * np.arange(n) / n  # distinct depths in [−4, −2)
    rng.shuffle(z)
    corner = rng.uniform(-half, half - side, (n, 2)) if side < 2 * half else np.full((n, 2), -half)
    quad = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], np.float64) * side
    xy = (corner[:, None, :] + quad[None]) * -z[:, None, None]  # scaled to their depth
    positions = np.concatenate([xy, np.broadcast_to(z[:, None, None], (n, 4, 1))], axis=2)
    base = 4 * np.arange(n)[:, None]
    faces = np.concatenate([base + [0, 1, 2], base + [0, 2, 3]], axis=1).reshape(-1, 3)
    colors = np.repeat(rng.uniform(0.2, 1.0, (n, 3)), 4, axis=0).astype(np.float32)
    return _scene(positions.reshape(-1, 3), faces, colors)


def sphere(triangles: int) -> Scene:
    """The benchmark UV sphere (bench/scenes.py) with about ``triangles`` triangles."""
    slices = max(4, int(np.sqrt(triangles / 0.8)))
    stacks = max(3, int(triangles / (2 * slices)) + 1)
    positions, _, _, indices = uv_sphere(slices, stacks)
    return _scene(positions + np.float32([0, 0, -3.2]), indices.astype(np.int64), None)


def _scene(positions: np.ndarray, faces: np.ndarray, colors: np.ndarray | None) -> Scene:
    prim = Primitive(
        positions=np.asarray(positions, np.float32),
        indices=np.asarray(faces, np.int64),
        colors=colors,
        material=0,
    )
    material = Material(base_color=np.ones(4, np.float32), metallic=0.0, unlit=True)
    return Scene(meshes=[Mesh(primitives=[prim])], materials=[material], nodes=[Node(mesh=0)],
                 roots=[0], scenes=[[0]])  # fmt: skip


def time_case(scene: Scene, size: int, extra: dict, repeats: int) -> tuple[float, float]:
    """(min total ms, min visibility ms: triangle setup + rasterize) over ``repeats``."""
    settings = RenderSettings(width=size, height=size, camera=CAMERA, shading="unlit", **extra)
    best_total = best_vis = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        result = render(scene, settings)
        total = (time.perf_counter() - t0) * 1000.0
        t = result.stats["timings_ms"]
        best_total = min(best_total, total)
        best_vis = min(best_vis, t["triangle_setup"] + t["rasterize"])
    return best_total, best_vis


SWEEPS = {  # name: (x label, cases: (x, scene factory, size))
    "triangles": (
        "triangles (quads, depth complexity 4, 256²)",
        [
            (n, lambda n=n: quad_stack(n, 4.0), 256)
            for n in (10, 100, 1_000, 10_000, 100_000, 1_000_000)
        ],
    ),
    "depth": (
        "depth complexity (10k triangles, 256²)",
        [(d, lambda d=d: quad_stack(10_000, float(d)), 256) for d in (1, 2, 5, 10, 20)],
    ),
    "resolution": (
        "pixels (10k triangles, depth complexity 4)",
        [(s * s, lambda: quad_stack(10_000, 4.0), s) for s in (128, 256, 512, 1024)],
    ),
    "sphere": (
        "triangles (closed UV sphere, 256²)",
        [(n, lambda n=n: sphere(n), 256) for n in (1_000, 10_000, 100_000, 1_000_000)],
    ),
}


def _predicted_s(runs: list[tuple[float, float]], x: float) -> float:
    """Seconds a run at ``x`` would take: the last run's time grown by the power law of the
    last two runs (exponent clipped to [1, 2]); 0 with no run yet."""
    if not runs:
        return 0.0
    (x1, t1) = runs[-1]
    exponent = 2.0
    if len(runs) > 1:
        (x0, t0) = runs[-2]
        exponent = min(2.0, max(1.0, np.log(max(t1, 1e-3) / max(t0, 1e-3)) / np.log(x1 / x0)))
    return t1 * (x / x1) ** exponent


def run(repeats: int, cap_s: float, quick: bool) -> dict:
    results: dict = {}
    for sweep, (_, cases) in SWEEPS.items():
        results[sweep] = {label: [] for label, _ in MODES}
        runs: dict[str, list[tuple[float, float]]] = {}  # label: its (x, seconds)
        for x, factory, size in cases[:3] if quick else cases:
            scene = factory()
            for label, extra in MODES:
                if _predicted_s(runs.get(label, []), x) > cap_s:
                    results[sweep][label].append((x, None, None))  # would pass the cap
                    continue
                render(scene, RenderSettings(width=16, height=16, camera=CAMERA, **extra))
                total, vis = time_case(scene, size, extra, repeats)
                results[sweep][label].append((x, total, vis))
                print(f"{sweep} {x} {label}: {total:.1f} ms (visibility {vis:.1f})", flush=True)
                runs.setdefault(label, []).append((x, total / 1000.0))
    return results


def table(results: dict) -> str:
    lines = []
    for sweep, (xlabel, _) in SWEEPS.items():
        xs = [x for x, _, _ in results[sweep]["zbuffer"]]
        lines.append(f"**{xlabel}**: total ms (visibility stages ms), minimum of the repeats\n")
        lines.append("| mode | " + " | ".join(f"{x:,}" for x in xs) + " |")
        lines.append("| --- |" + " ---: |" * len(xs))
        for label, _ in MODES:
            cells = [
                "capped" if t is None else f"{t:,.0f} ({v:,.0f})"
                for _, t, v in results[sweep][label]
            ]
            lines.append(f"| {label} | " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


def plot(results: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(12, 9))
    for ax, (sweep, (xlabel, _)) in zip(axes.flat, SWEEPS.items(), strict=True):
        for label, _ in MODES:
            pts = [(x, t) for x, t, _ in results[sweep][label] if t is not None]
            if pts:
                style = "--" if "sweep_line" in label else "-"
                ax.plot(*zip(*pts, strict=True), style, marker="o", label=label)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel(xlabel)
        ax.set_ylabel("render ms (min of repeats)")
        ax.grid(True, which="both", alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--cap", type=float, default=60.0, help="seconds a run may be predicted")
    ap.add_argument("--quick", action="store_true", help="the three smallest cases of each sweep")
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args()
    results = run(args.repeats, args.cap, args.quick)
    load = os.getloadavg()
    header = (
        f"Measured {datetime.date.today()} on {platform.machine()}, {os.cpu_count()} cores,"
        f" load average {load[0]:.1f} at the end (`python bench/visibility.py --repeats"
        f" {args.repeats} --cap {args.cap:g}`).\n"
    )
    text = header + "\n" + table(results)
    print(text)
    if not args.no_write:
        plot(results, PLOT)
        doc = DOC.read_text()
        block = f"{START}\n{text}\n{END}"
        DOC.write_text(
            re.sub(re.escape(START) + ".*?" + re.escape(END), lambda _: block, doc, flags=re.S)
        )


if __name__ == "__main__":
    main()

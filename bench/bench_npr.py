"""Issue 11's modes beside Phong on one scene at 1024²: toon, hatching, outlines, a projector,
transmission. Rendering only (``renderer.render``, compiled kernels), the modes interleaved
round by round so that a noisy machine slows all of them alike; prints a Markdown table of the
median and minimum milliseconds and each mode's ratios to Phong's.

The scene: a 128 × 256 uv sphere (65 k triangles) on a ground plane, one directional light,
the camera 3/4 above. Transmission makes the sphere glass (kt 0.8, ior 1.5); the projector
throws a 512² noise photo from the upper left.

    PYTHONPATH=. python bench/bench_npr.py [--repeat 7] [--size 1024] [--threads 2]
"""

from __future__ import annotations

import argparse
import base64
import io
import platform
import statistics
import time

import numpy as np
from PIL import Image

from renderer.kernels import set_kernel_threads
from renderer.pipeline.render import render
from renderer.scene.native import load_native
from renderer.settings import RenderSettings


def scene(glass: bool) -> dict:
    sphere = {"color": [0.8, 0.3, 0.2, 1.0], "roughness": 0.4}
    if glass:
        sphere = {**sphere, "kt": 0.8, "ior": 1.5}
    return {
        "meshes": [
            {"type": "sphere", "radius": 1, "segments": 256, "rings": 128, "material": 0},
            {"type": "plane", "size": 8, "translation": [0, -1, 0], "material": 1},
        ],
        "materials": [sphere, {"color": [0.5, 0.6, 0.7, 1.0]}],
        "lights": [{"type": "directional", "direction": [-0.4, -1, -0.6]}],
        "camera": {"eye": [0, 1.6, 3.6], "target": [0, -0.1, 0], "yfov_deg": 50},
    }


def photo_base64(size: int = 512) -> str:
    pixels = np.random.default_rng(0).integers(0, 256, (size, size, 3), dtype=np.uint8)
    buf = io.BytesIO()
    Image.fromarray(pixels).save(buf, format="PNG")
    return base64.b64encode(buf.getvalue()).decode()


def cases() -> dict[str, tuple[dict, dict]]:
    projector = {"image": photo_base64(), "camera": {"eye": [-3, 3, 2], "target": [0, 0, 0]}}
    return {
        "phong": (scene(False), {}),
        "toon": (scene(False), {"shading": "toon", "toon": {"specular": True}}),
        "hatching": (scene(False), {"shading": "hatching"}),
        "phong + outlines (3 px)": (scene(False), {"outlines": {"width_px": 3}}),
        "phong + projector": (scene(False), {"projectors": [projector]}),
        "phong + transmission": (scene(True), {}),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=7)
    parser.add_argument("--size", type=int, default=1024)
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    set_kernel_threads(args.threads)
    prepared = {
        name: (load_native(doc), RenderSettings(width=args.size, height=args.size, **extra))
        for name, (doc, extra) in cases().items()
    }
    times: dict[str, list[float]] = {name: [] for name in prepared}
    for s, st in prepared.values():  # warm-up: kernels, decoded images
        render(s, st, kernels="numba")
    for _ in range(args.repeat):
        for name, (s, st) in prepared.items():
            t0 = time.perf_counter()
            render(s, st, kernels="numba")
            times[name].append((time.perf_counter() - t0) * 1000.0)
    base, base_min = statistics.median(times["phong"]), min(times["phong"])
    print(
        f"{platform.processor() or platform.machine()}, {args.threads} kernel threads,"
        f" {args.size}×{args.size}, {args.repeat} rounds interleaved"
    )
    print()
    print("| mode | median ms | min ms | × phong (medians) | × phong (minimums) |")
    print("| --- | ---: | ---: | ---: | ---: |")
    for name, t in times.items():
        med, low = statistics.median(t), min(t)
        print(f"| {name} | {med:.1f} | {low:.1f} | {med / base:.2f} | {low / base_min:.2f} |")


if __name__ == "__main__":
    main()

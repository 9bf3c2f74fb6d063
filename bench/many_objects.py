"""Many small objects against one mesh of the same triangles (issue 10): ``n`` native cubes
(12 triangles each) and one UV sphere of about as many triangles, loaded and rendered at 512²
in this process; best of ``repeat`` runs each.

    .venv/bin/python bench/many_objects.py [--cubes 20000] [--repeat 3]
"""

from __future__ import annotations

import argparse
import math
import time

from renderer.loading import load_scene_document
from renderer.render import render
from renderer.settings import Limits, RenderSettings


def cubes(n: int) -> dict:
    side = math.ceil(n ** (1 / 3))
    meshes = [
        {"type": "cube", "size": 0.5, "translation": [i % side, (i // side) % side, i // side**2]}
        for i in range(n)
    ]
    eye = [side * 2.0, side * 1.5, side * 2.5]
    return {"meshes": meshes, "camera": {"eye": eye, "target": [side / 2] * 3}}


def sphere(triangles: int) -> dict:
    segments = max(3, round(math.sqrt(triangles / 2 * 2)))
    rings = max(2, round(triangles / (2 * segments)) + 1)
    return {
        "meshes": [{"type": "sphere", "segments": segments, "rings": rings, "radius": 10}],
        "camera": {"eye": [30, 20, 30], "target": [0, 0, 0]},
    }


def best(doc: dict, repeat: int) -> tuple[float, float, int]:
    limits = Limits(max_triangles=10_000_000)
    settings = RenderSettings(width=512, height=512)
    loads, renders, triangles = [], [], 0
    for _ in range(repeat):
        started = time.perf_counter()
        scene = load_scene_document(doc, None, limits)
        loaded = time.perf_counter()
        result = render(scene, settings, limits)
        loads.append(loaded - started)
        renders.append(time.perf_counter() - loaded)
        triangles = int(result.stats["triangles"])
    return min(loads), min(renders), triangles


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--cubes", type=int, default=20000)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    best(cubes(8), 1)  # kernels loaded
    c_load, c_render, c_tris = best(cubes(args.cubes), args.repeat)
    s_load, s_render, s_tris = best(sphere(c_tris), args.repeat)
    c_total, s_total = c_load + c_render, s_load + s_render
    print(f"{args.cubes} cubes: {c_tris} triangles, load {c_load:.3f} s + render {c_render:.3f} s")
    print(f"one sphere: {s_tris} triangles, load {s_load:.3f} s + render {s_render:.3f} s")
    print(f"ratio (cubes / one mesh): {c_total / s_total:.2f}")


if __name__ == "__main__":
    main()

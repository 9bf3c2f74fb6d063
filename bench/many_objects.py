"""Many small objects against one mesh of the same triangles (issue 10).

``n`` native cubes (12 triangles each, one JSON object each) against the same cubes flattened
into one mesh (a GLB of one primitive: the same triangles, normals and view), and, as the
earlier runs measured, a UV sphere of about as many triangles; each loaded and rendered at
512² in this process, the three interleaved ``repeat`` times, the best of each kept (the
machine may be shared: minimums are the least disturbed runs). Prints load and render times,
the render's stages, and the ratios.

    .venv/bin/python bench/many_objects.py [--cubes 20000] [--repeat 3]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np
import pygltflib as gl

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from renderer.loading import load_scene_bytes, load_scene_document  # noqa: E402
from renderer.render import render  # noqa: E402
from renderer.scene import primitives  # noqa: E402
from renderer.settings import Limits, RenderSettings  # noqa: E402


def cubes(n: int) -> dict:
    side = math.ceil(n ** (1 / 3))
    meshes = [
        {"type": "cube", "size": 0.5, "translation": [i % side, (i // side) % side, i // side**2]}
        for i in range(n)
    ]
    return {"meshes": meshes, "camera": camera(n)}


def camera(n: int) -> dict:
    side = math.ceil(n ** (1 / 3))
    return {"eye": [side * 2.0, side * 1.5, side * 2.5], "target": [side / 2] * 3}


def one_mesh(n: int) -> bytes:
    """The cubes of :func:`cubes` as one GLB primitive: the same world positions and normals
    (translations are exact in float32), without a material (the default, as the cubes')."""
    side = math.ceil(n ** (1 / 3))
    cube = primitives.cube(0.5)
    i = np.arange(n)
    offsets = np.stack([i % side, (i // side) % side, i // side**2], axis=1).astype(np.float64)
    positions = (cube.positions[None].astype(np.float64) + offsets[:, None]).astype(np.float32)
    v = cube.positions.shape[0]
    normals = np.broadcast_to(cube.normals, (n, v, 3))
    indices = (cube.indices[None] + (i * v)[:, None, None]).astype(np.uint32)
    blobs = [positions.reshape(-1, 3), np.ascontiguousarray(normals).reshape(-1, 3), indices]
    blob, views, accessors = b"", [], []
    for array, kind in zip(blobs, ("VEC3", "VEC3", "SCALAR"), strict=True):
        data = np.ascontiguousarray(array).tobytes()
        views.append(gl.BufferView(buffer=0, byteOffset=len(blob), byteLength=len(data)))
        ctype = gl.UNSIGNED_INT if array.dtype == np.uint32 else gl.FLOAT
        count = array.size if kind == "SCALAR" else array.shape[0]
        accessor = gl.Accessor(bufferView=len(views) - 1, componentType=ctype, count=count)
        accessor.type = kind
        if kind == "VEC3":
            accessor.min, accessor.max = array.min(0).tolist(), array.max(0).tolist()
        accessors.append(accessor)
        blob += data
    prim = gl.Primitive(attributes=gl.Attributes(POSITION=0, NORMAL=1), indices=2)
    doc = gl.GLTF2(
        asset=gl.Asset(version="2.0"),
        scene=0,
        scenes=[gl.Scene(nodes=[0])],
        nodes=[gl.Node(mesh=0)],
        meshes=[gl.Mesh(primitives=[prim])],
        accessors=accessors,
        bufferViews=views,
        buffers=[gl.Buffer(byteLength=len(blob))],
    )
    doc.set_binary_blob(blob)
    return b"".join(doc.save_to_bytes())


def sphere(triangles: int) -> dict:
    segments = max(3, round(math.sqrt(triangles / 2 * 2)))
    rings = max(2, round(triangles / (2 * segments)) + 1)
    return {
        "meshes": [{"type": "sphere", "segments": segments, "rings": rings, "radius": 10}],
        "camera": {"eye": [30, 20, 30], "target": [0, 0, 0]},
    }


def run_once(load, settings: RenderSettings) -> tuple[float, float, dict, int]:  # noqa: ANN001
    limits = Limits(max_triangles=10_000_000)
    started = time.perf_counter()
    scene = load(limits)
    loaded = time.perf_counter()
    result = render(scene, settings, limits)
    done = time.perf_counter()
    return loaded - started, done - loaded, result.stats["timings_ms"], result.stats["triangles"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--cubes", type=int, default=20000)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    n = args.cubes
    doc, glb, ball = cubes(n), one_mesh(n), sphere(12 * n)
    settings = RenderSettings(width=512, height=512)
    framed = RenderSettings(width=512, height=512, camera=camera(n))
    cases = {
        "cubes": (lambda limits: load_scene_document(doc, None, limits), settings),
        "one_mesh": (lambda limits: load_scene_bytes(glb, "cubes.glb", None, limits), framed),
        "sphere": (lambda limits: load_scene_document(ball, None, limits), settings),
    }
    run_once(lambda limits: load_scene_document(cubes(8), None, limits), settings)  # warm
    best: dict[str, dict] = {}
    for _ in range(args.repeat):
        for name, (load, s) in cases.items():
            load_s, render_s, stages, triangles = run_once(load, s)
            entry = best.setdefault(name, {"load_s": 9e9, "render_s": 9e9, "stages_ms": {}})
            entry["triangles"] = triangles
            entry["load_s"] = min(entry["load_s"], load_s)
            entry["render_s"] = min(entry["render_s"], render_s)
            for stage, ms in stages.items():
                entry["stages_ms"][stage] = min(entry["stages_ms"].get(stage, 9e9), ms)
    total = {name: e["load_s"] + e["render_s"] for name, e in best.items()}
    for name, e in best.items():
        stages = ", ".join(f"{k} {v:.1f}" for k, v in e["stages_ms"].items())
        print(
            f"{name}: {e['triangles']} triangles, load {e['load_s']:.3f} s + render "
            f"{e['render_s']:.3f} s = {total[name]:.3f} s  (stages ms: {stages})"
        )
    print(f"ratio cubes / one mesh of the same triangles: {total['cubes'] / total['one_mesh']:.2f}")
    print(f"ratio cubes / sphere of as many triangles: {total['cubes'] / total['sphere']:.2f}")
    print(json.dumps({"cubes": n, **{k: round(v, 4) for k, v in total.items()}}))


if __name__ == "__main__":
    main()

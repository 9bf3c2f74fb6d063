"""The shading stage alone: the fused kernel against the stage-by-stage kernels (issue 8).

Each benchmark scene (bench/scenes.py) is set up and rasterized once, band by band, as a
render does; then the frame's shader shades every band's visibility buffer with the fused
kernel (``renderer.shading.fused``) and with the stage kernels (``Shader.fused`` set to None:
the chunk loop of per-pixel arrays), interleaved, ``--repeat`` times each. Prints the best
CPU milliseconds of the whole process (all numba threads; robust on a shared machine, where
wall-clock time at 2 threads mostly measures how long the threads wait for a core) and the
wall-clock best, per thread count, and ns per shaded pixel. The fused kernel in ``unlit`` mode
(interpolation and texture sampling, no lighting) splits its time.

    python bench/bench_shading.py [--repeat 4] [--threads 1,2] [SCENE ...]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # runnable from any directory
    sys.path.insert(0, str(ROOT))

from bench.scenes import write_scenes  # noqa: E402
from renderer.kernels import kernel_threads, using_kernels  # noqa: E402
from renderer.loading import load_scene_bytes  # noqa: E402
from renderer.pipeline import render as pipeline  # noqa: E402
from renderer.pipeline.bands import band_ranges  # noqa: E402
from renderer.pipeline.rasterize import rasterize  # noqa: E402
from renderer.settings import Limits, RenderSettings  # noqa: E402
from renderer.shading import fused_kernels  # noqa: E402
from renderer.shading.shader import Shader  # noqa: E402

CASES = {  # name: scene, width, height, extra settings (phong, back faces culled)
    "sphere_100k": ("sphere_100k", 1024, 1024, {}),
    "textured_plane": ("textured_plane", 1920, 1080, {"texture_filter": "trilinear"}),
    "textured_plane_anisotropic": ("textured_plane", 1920, 1080, {"texture_filter": "anisotropic"}),
    "textured_plane_summed_area": ("textured_plane", 1920, 1080, {"texture_filter": "summed_area"}),
}
VARIANTS = ("stages", "fused", "fused unlit")


def measure(name: str, threads: int, repeat: int, scenes: dict[str, Path]) -> dict:
    scene_name, width, height, extra = CASES[name]
    path = scenes[scene_name]
    scene = load_scene_bytes(path.read_bytes(), path.name)
    settings = RenderSettings(
        width=width, height=height, shading="phong", cull_backfaces=True, **extra
    )
    with using_kernels("numba"), kernel_threads(threads):
        scene, geometry, camera, lights = pipeline.set_up(scene, settings, Limits())
        tris = pipeline.transform_and_clip(geometry, camera, width, height, "numba")
        setup = pipeline.set_up_triangles(tris, geometry, camera, settings, width, height, "numba")
        shader = Shader(geometry, lights, camera, settings)
        fused = shader.fused
        assert fused is not None, "the fused kernel does not serve this scene"
        bands = [
            rasterize(setup, y0, y1, derivatives=shader.needs_derivatives)
            for y0, y1 in band_ranges(width, height)
        ]
        pixels = sum(v.triangle.size for v in bands)
        cpu = {v: float("inf") for v in VARIANTS}
        wall = dict(cpu)
        for run in range(repeat + 1):  # the first round warms up
            for variant in VARIANTS:
                shader.fused = None if variant == "stages" else fused
                fused.mode = (
                    fused_kernels.UNLIT if variant == "fused unlit" else fused_kernels.PHONG
                )
                c0, w0 = time.process_time(), time.perf_counter()
                for vis in bands:
                    shader.shade(vis)
                if run:
                    cpu[variant] = min(cpu[variant], (time.process_time() - c0) * 1e3)
                    wall[variant] = min(wall[variant], (time.perf_counter() - w0) * 1e3)
        fused.mode = fused_kernels.PHONG
    return {"pixels": pixels, "cpu": cpu, "wall": wall}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("cases", nargs="*", default=list(CASES))
    ap.add_argument("--repeat", type=int, default=4)
    ap.add_argument("--threads", default="1,2")
    args = ap.parse_args()
    scenes = write_scenes(ROOT / "bench" / "scenes")
    print("| scene | shaded pixels | threads | " + " | ".join(VARIANTS) + " |")
    print("| --- | ---: | ---: |" + " ---: |" * len(VARIANTS))
    print("| (CPU ms, best; wall ms best; ns per pixel of CPU) | | |" + " |" * len(VARIANTS))
    for name in args.cases:
        for threads in (int(t) for t in args.threads.split(",")):
            r = measure(name, threads, args.repeat, scenes)
            cells = [
                f"{r['cpu'][v]:.1f}; {r['wall'][v]:.1f}; {r['cpu'][v] * 1e6 / r['pixels']:.0f}"
                for v in VARIANTS
            ]
            print(
                f"| {name} | {r['pixels']:,} | {threads} | " + " | ".join(cells) + " |", flush=True
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())

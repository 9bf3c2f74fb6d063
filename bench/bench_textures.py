"""Texture sampling benchmark: a 1920×1080 frame of a textured ground plane in perspective.

Every pixel samples a 1024² RGBA texture (uv from a homography, with its exact screen-space
derivatives, as the rasterizer's perspective-correct interpolation supplies them): near the
camera the texture is magnified, towards the horizon minified ~60×. Prints one line per
measurement: the median of ``--repeat`` runs in milliseconds.

    PYTHONPATH=. python bench/bench_textures.py [--repeat 5] [--filters trilinear,nearest,...]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from renderer.settings import TEXTURE_FILTERS
from renderer.shading.environment import EnvironmentMap, sample_environment
from renderer.textures import Texture, build_pyramid, build_sat, sample_texture
from renderer.textures.procedural import perlin_noise

WIDTH, HEIGHT, TEX = 1920, 1080, 1024


def perspective_plane_uv(width: int = WIDTH, height: int = HEIGHT):
    """uv (N, 2) and analytic duv/dx, duv/dy (N, 2) of a receding ground plane.

    [U, V, Q] = M · [x, y, 1], uv = (U/Q, V/Q); ∂u/∂x = (M00 − u·M20)/Q etc.
    """
    ys, xs = np.mgrid[0:height, 0:width].astype(np.float64)
    x, y = xs.ravel() + 0.5, ys.ravel() + 0.5
    s = 4.0 / width  # uv per pixel at the bottom row: 4 repeats across
    m = np.array([[s, 0.0, -s * width / 2], [0.0, -s, s * height], [0.0, -12.0 / height, 13.0]])
    U = m[0, 0] * x + m[0, 1] * y + m[0, 2]
    V = m[1, 0] * x + m[1, 1] * y + m[1, 2]
    Q = m[2, 0] * x + m[2, 1] * y + m[2, 2]
    u, v = U / Q, V / Q
    dudx, dudy = (m[0, 0] - u * m[2, 0]) / Q, (m[0, 1] - u * m[2, 1]) / Q
    dvdx, dvdy = (m[1, 0] - v * m[2, 0]) / Q, (m[1, 1] - v * m[2, 1]) / Q
    f32 = np.float32
    return (
        np.stack([u, v], 1).astype(f32),
        np.stack([dudx, dvdx], 1).astype(f32),
        np.stack([dudy, dvdy], 1).astype(f32),
    )


def timed(fn, repeat: int) -> float:
    fn()  # warm-up (page faults, lazy builds)
    runs = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        runs.append((time.perf_counter() - start) * 1e3)
    return statistics.median(runs)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--filters", default=",".join(TEXTURE_FILTERS))
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    data = rng.random((TEX, TEX, 4), dtype=np.float32)
    tex = Texture(data, "bench")
    start = time.perf_counter()
    build_pyramid(data)
    print(f"mip pyramid build {TEX}²: {(time.perf_counter() - start) * 1e3:.1f} ms")
    start = time.perf_counter()
    build_sat(data)
    print(f"summed-area table build {TEX}²: {(time.perf_counter() - start) * 1e3:.1f} ms")
    uv, dx, dy = perspective_plane_uv()
    n = uv.shape[0]
    for name in args.filters.split(","):
        reps = args.repeat if name != "summed_area" else max(1, args.repeat // 2)
        ms = timed(lambda f=name: sample_texture(tex, uv, dx, dy, filter=f), reps)
        print(f"sample_texture {name}: {n} pixels from {TEX}²: median {ms:.1f} ms")
    points = rng.uniform(-10, 10, (n, 3))
    print(f"perlin_noise {n} points: median {timed(lambda: perlin_noise(points), 3):.1f} ms")
    env = EnvironmentMap.from_array(rng.random((1024, 2048, 3), dtype=np.float32))
    dirs = rng.normal(size=(n, 3))
    rough = rng.random(n).astype(np.float32)
    ms = timed(lambda: sample_environment(env, dirs, rough), 3)
    print(f"sample_environment {n} directions from 2048×1024: median {ms:.1f} ms")


if __name__ == "__main__":
    main()

"""Texture sampling, numpy reference vs numba kernels, at 1920×1080 (issue 8).

The frame is ``bench_textures``' perspective ground plane (2,073,600 pixels with the analytic
uv derivatives the rasterizer supplies; magnified near the camera, ~60× minified at the
horizon) sampling a 1024² RGBA texture with its mip pyramid and summed-area table. Prints a
markdown table: the best (and the median) of ``--repeat`` steady-state runs (after a warm-up
call, so no compile is timed; the best is the robust figure on a shared machine) of
``sample_texture`` with ``kernels="numpy"``, and with ``kernels="numba"`` on 1 and on 2 numba
threads, plus the largest difference between the two paths.

``--compile`` also measures the kernels' compile cost: the first call in a fresh process with
an empty numba cache (cold), then in a second fresh process that loads that cache (warm).

    python bench/bench_texture_kernels.py [--repeat 5] [--filters trilinear,...] [--compile]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # runnable from any directory
    sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from bench.bench_textures import TEX, perspective_plane_uv  # noqa: E402
from renderer.kernels import set_kernel_threads  # noqa: E402
from renderer.textures import Texture, sample_texture  # noqa: E402
from renderer.textures.sampling import FILTERS  # noqa: E402

FIRST_CALL = """
import time
import numpy as np
start = time.perf_counter()
from renderer.textures import Texture, sample_texture
import numba
imported = time.perf_counter()
tex = Texture(np.zeros((4, 4, 4), np.float32))
uv = np.zeros((8, 2), np.float32)
sample_texture(tex, uv, uv, uv, filter="trilinear", kernels="numba")
print(f"{imported - start:.3f} {time.perf_counter() - imported:.3f}")
"""


def timed(fn, repeat: int) -> str:
    """ "best (median)" milliseconds of ``repeat`` calls after one warm-up call."""
    fn()
    runs = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        runs.append((time.perf_counter() - start) * 1e3)
    return f"{min(runs):.1f} ({statistics.median(runs):.1f})"


def compile_times() -> list[tuple[str, float, float]]:
    """(label, import s, first call s) for a cold (empty cache) and a warm (cached) process
    (the import: ``renderer.textures`` and numba; the first call: compile or cache load)."""
    rows = []
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache, PYTHONPATH=str(ROOT))
        for label in ("cold (empty cache)", "warm (cache hit)"):
            res = subprocess.run(
                [sys.executable, "-c", FIRST_CALL],
                env=env,
                cwd=ROOT,
                capture_output=True,
                text=True,
                check=True,
            )
            imported, first = (float(x) for x in res.stdout.split())
            rows.append((label, imported, first))
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--filters", default=",".join(FILTERS))
    parser.add_argument("--compile", action="store_true", help="also measure compile/load time")
    args = parser.parse_args()
    if args.compile:
        print("| process | import (renderer.textures, numba) s | first sample_texture call s |")
        print("| --- | ---: | ---: |")
        for label, imported, first in compile_times():
            print(f"| {label} | {imported:.2f} | {first:.2f} |")
        print()
    rng = np.random.default_rng(0)
    tex = Texture(rng.random((TEX, TEX, 4), dtype=np.float32), "bench")
    uv, dx, dy = perspective_plane_uv()
    tex.pyramid, tex.sat  # noqa: B018 - built once, outside the timings
    print(f"{uv.shape[0]:,} pixels from a {TEX}² RGBA texture; ms, best (median) of the runs;")
    print(f"{os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f} at the start")
    print()
    print("| filter | numpy ms | numba ms, 1 thread | numba ms, 2 threads | max abs diff |")
    print("| --- | ---: | ---: | ---: | ---: |")
    for name in args.filters.split(","):

        def run(kernels: str, f: str = name) -> np.ndarray:
            return sample_texture(tex, uv, dx, dy, filter=f, kernels=kernels)

        numpy_reps = args.repeat if name in ("nearest", "bilinear", "trilinear") else 2
        t_numpy = timed(lambda: run("numpy"), max(1, min(args.repeat, numpy_reps)))
        times = []
        for threads in (1, 2):
            set_kernel_threads(threads)
            times.append(timed(lambda: run("numba"), args.repeat))
        set_kernel_threads(os.cpu_count() or 1)
        diff = float(np.abs(run("numpy") - run("numba")).max())
        print(f"| {name} | {t_numpy} | {times[0]} | {times[1]} | {diff:.1e} |")


if __name__ == "__main__":
    main()

"""A repeated DamagedHelmet 512² request in one worker process: the first (textures decoded,
pyramids built) against the repeats (decoded textures from the per-worker cache).

Usage: python bench/bench_texture_cache.py [SAMPLES_DIR] [-n REPEATS] [--budget BYTES ...]
For each texture cache budget (default: the service's RENDER_TEXTURE_CACHE_BYTES default and
the former 256 MiB) the worker's caches are emptied, then one first request and REPEATS
repeats run through the worker's own entry point (service.workers.tasks.run_task: scene file
through the scene cache, render, PNG encode). Prints one JSON line per budget with the first
and the repeats' minimum and median in ms, repeat / first, and the texture cache's counters.
Exits 0 with a message when the samples folder is absent. The target: repeat ≤ 25 % of first.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from renderer.loading import SCENE_CACHE  # noqa: E402
from renderer.settings import RenderSettings  # noqa: E402
from renderer.textures import TEXTURE_CACHE  # noqa: E402
from service.core.config import ServiceSettings  # noqa: E402
from service.workers.tasks import RenderTask, run_task, setup_worker  # noqa: E402

MODEL = "DamagedHelmet/glTF-Binary/DamagedHelmet.glb"


def _request_ms(task: RenderTask) -> float:
    start = time.perf_counter()
    result = run_task(task)
    if result.status != "ok":
        raise SystemExit(f"render failed: {result.problem}")
    return (time.perf_counter() - start) * 1000


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("samples", nargs="?", default=str(REPO / "../shared/gltf-samples"))
    parser.add_argument("-n", "--repeats", type=int, default=5)
    service = ServiceSettings()
    parser.add_argument(
        "--budget", type=int, nargs="+", default=[service.texture_cache_bytes, 256 << 20]
    )
    args = parser.parse_args()
    path = Path(args.samples) / MODEL
    if not path.exists():
        print(f"skipped: {path} is not here (pass the gltf-samples folder)")
        return 0
    setup_worker(1, scene_cache_bytes=service.scene_cache_bytes)  # the kernels loaded
    settings = RenderSettings(width=512, height=512)  # color.png
    task = RenderTask(
        settings=settings, limits=service.limits, scene_bytes=path.read_bytes(),
        filename=path.name,
    )  # fmt: skip
    for budget in args.budget:
        TEXTURE_CACHE.clear()
        SCENE_CACHE.clear()
        TEXTURE_CACHE.max_bytes = budget
        first = _request_ms(task)
        repeats = [_request_ms(task) for _ in range(args.repeats)]
        info = TEXTURE_CACHE.info()
        print(
            json.dumps(
                {
                    "model": path.name,
                    "size": [settings.width, settings.height],
                    "texture_cache_bytes": budget,
                    "first_ms": round(first, 1),
                    "repeat_min_ms": round(min(repeats), 1),
                    "repeat_median_ms": round(statistics.median(repeats), 1),
                    "repeat_over_first": round(min(repeats) / first, 3),
                    "texture_cache": info,
                }
            ),
            flush=True,
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())

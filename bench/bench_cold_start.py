"""Cold start of a fresh worker process: importing the renderer, loading (or compiling) every
kernel, then the first render and a second one, for a warm numba cache (as ``make install``
leaves it) and for an empty one (a first start on a new machine).

Prints one JSON object. Usage: python bench/bench_cold_start.py
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

CHILD = """
import json, time
t0 = time.perf_counter()
from renderer.kernels import compile_kernels
from renderer.loading import load_scene_file
from renderer.render import render
from renderer.settings import RenderSettings
t1 = time.perf_counter()
compile_kernels()
t2 = time.perf_counter()
scene = load_scene_file(SCENE)
settings = RenderSettings(width=512, height=512)
t3 = time.perf_counter()
render(scene, settings)
t4 = time.perf_counter()
render(scene, settings)
t5 = time.perf_counter()
print(json.dumps({"import_ms": round((t1 - t0) * 1e3, 1), "kernels_ms": round((t2 - t1) * 1e3, 1),
                  "first_render_ms": round((t4 - t3) * 1e3, 1),
                  "second_render_ms": round((t5 - t4) * 1e3, 1)}))
"""


def run(cache_dir: str | None) -> dict:
    sys.path.insert(0, str(ROOT))
    from bench.scenes import write_scenes

    scene = write_scenes(ROOT / "bench" / "scenes")["small_scene"]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    if cache_dir is not None:
        env["NUMBA_CACHE_DIR"] = cache_dir
    code = CHILD.replace("SCENE", repr(str(scene)))
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    with tempfile.TemporaryDirectory() as empty:
        cold = run(empty)
    warm = run(None)  # the cache make install filled
    print(json.dumps({"warm_cache": warm, "empty_cache": cold}, indent=1))


if __name__ == "__main__":
    main()

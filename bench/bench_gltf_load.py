"""Times loading ReciprocatingSaw.glb (139,594 triangles, 366 nodes) with renderer.scene.gltf.

Usage: python bench/bench_gltf_load.py [SAMPLES_DIR] [-n RUNS]
Prints one JSON line {"model", "runs", "median_ms", "min_ms", "triangles", "nodes"}; exits 0
with a message when the samples folder is absent. The target is a median of at most 500 ms.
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

from renderer.scene.gltf import load_gltf  # noqa: E402


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("samples", nargs="?", default=str(REPO / "../shared/gltf-samples"))
    parser.add_argument("-n", "--runs", type=int, default=10)
    parser.add_argument("--model", default="ReciprocatingSaw/glTF-Binary/ReciprocatingSaw.glb")
    args = parser.parse_args()
    path = Path(args.samples) / args.model
    if not path.exists():
        print(f"skipped: {path} is not here (pass the gltf-samples folder)")
        return 0
    data = path.read_bytes()
    load_gltf(data)  # warm-up (imports, caches)
    times = []
    for _ in range(args.runs):
        start = time.perf_counter()
        scene = load_gltf(data)
        times.append((time.perf_counter() - start) * 1000)
    print(
        json.dumps(
            {
                "model": path.name,
                "runs": args.runs,
                "median_ms": round(statistics.median(times), 2),
                "min_ms": round(min(times), 2),
                "triangles": scene.triangle_count,
                "nodes": len(scene.nodes),
            }
        )
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())

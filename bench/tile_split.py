"""The tile split (sort-first): one big frame on one worker vs split over two workers.

Library: worker processes (spawned, the scene loaded and the kernels compiled once in each)
render a SIZE² frame of bench/scenes' glTF files and give back its colour planes (8-bit RGBA,
what a tile task returns to the service); the parent measures the wall time from submitting to
having the frame's planes:

- ``whole_1t``: one worker, 1 numba thread, the whole frame;
- ``whole_2t``: one worker, 2 numba threads, the whole frame;
- ``split_2w``: two workers, 1 thread each, one tile of rows each (renderer.tiles.split_rows),
  the planes stitched in the parent (renderer.outputs.stitch_planes);
- ``split_2w_Nt``: the same two workers given ``--tiles`` N tiles (default: the service's
  default, renderer.tiles.TILES_PER_WORKER per worker), each worker taking the next tile when
  it is free, so that rows of unequal cost (a ground plane under an empty sky) balance.

The three are interleaved, repeated, and the minimum kept (the machine may be shared).
PNG compression, the same for all three, is timed once beside them (``png_ms``).

Service (``--service``): ``POST /v1/render`` of the same .glb at SIZE² (a raw body), end to end,
on a warm service with RENDER_WORKERS=1 (1 and 2 threads) and with RENDER_WORKERS=2,
RENDER_RENDER_THREADS=1 and the split (``RENDER_TILE_SPLIT_PIXELS`` under SIZE²).

Prints one JSON object. Usage:
    python bench/tile_split.py [--size 4096] [--repeats 3] [--scenes sphere_1m textured_plane]
                               [--tiles N] [--service]
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.scenes import write_scenes  # noqa: E402
from renderer.tiles import TILES_PER_WORKER  # noqa: E402

_SCENES: dict = {}


def _init(paths: dict[str, str], threads: int) -> None:
    """Worker initializer, as a service worker's (service.workers.tasks.setup_worker): the
    scenes loaded, the kernel threads set, freed memory kept, the kernels compiled."""
    from renderer.kernels import compile_kernels, retain_freed_memory, set_kernel_threads
    from renderer.loading import load_scene_bytes

    for name, path in paths.items():
        _SCENES[name] = load_scene_bytes(Path(path).read_bytes(), Path(path).name)
    set_kernel_threads(threads)
    retain_freed_memory()
    compile_kernels()


def _colour_planes(name: str, size: int, rows: tuple[int, int] | None) -> dict:
    """A worker's task: the frame's (or a tile's) colour.png planes."""
    from renderer.outputs import output_planes
    from renderer.render import render
    from renderer.settings import Limits, RenderSettings

    settings = RenderSettings(width=size, height=size)
    result = render(_SCENES[name], settings, Limits(max_pixels=size * size), rows=rows)
    return output_planes(result, "color.png", settings)


def library(paths: dict[str, str], size: int, repeats: int, tiles_many: int) -> dict:
    from renderer.outputs import pack_output, stitch_planes
    from renderer.tiles import split_rows

    spawn = multiprocessing.get_context("spawn")
    one_thread = ProcessPoolExecutor(2, spawn, initializer=_init, initargs=(paths, 1))
    two_threads = ProcessPoolExecutor(1, spawn, initializer=_init, initargs=(paths, 2))
    tiles = split_rows(size, 2)
    many = split_rows(size, tiles_many)
    many_key = f"split_2w_{len(many)}t"
    out: dict[str, dict] = {}
    with one_thread, two_threads:
        # start every process (and warm each scene once in each) before timing
        warm = [one_thread.submit(_colour_planes, n, 64, None) for n in paths for _ in range(4)]
        warm += [two_threads.submit(_colour_planes, n, 64, None) for n in paths]
        for f in warm:
            f.result()
        for name in paths:
            times: dict[str, list[float]] = {
                "whole_1t": [],
                "whole_2t": [],
                "split_2w": [],
                many_key: [],
            }
            for _ in range(repeats):
                t0 = time.perf_counter()
                whole = one_thread.submit(_colour_planes, name, size, None).result()
                times["whole_1t"].append(time.perf_counter() - t0)
                t0 = time.perf_counter()
                two_threads.submit(_colour_planes, name, size, None).result()
                times["whole_2t"].append(time.perf_counter() - t0)
                t0 = time.perf_counter()
                futures = [one_thread.submit(_colour_planes, name, size, r) for r in tiles]
                split = stitch_planes([f.result() for f in futures])
                times["split_2w"].append(time.perf_counter() - t0)
                assert split["png"].tobytes() == whole["png"].tobytes(), "tiles differ"
                t0 = time.perf_counter()
                futures = [one_thread.submit(_colour_planes, name, size, r) for r in many]
                split = stitch_planes([f.result() for f in futures])
                times[many_key].append(time.perf_counter() - t0)
                assert split["png"].tobytes() == whole["png"].tobytes(), "tiles differ"
            t0 = time.perf_counter()
            pack_output("color.png", whole)
            best = {k: round(min(v) * 1000, 1) for k, v in times.items()}
            out[name] = {
                **{f"{k}_ms": v for k, v in best.items()},
                "png_ms": round((time.perf_counter() - t0) * 1000, 1),
                "speedup_split_vs_1t": round(best["whole_1t"] / best["split_2w"], 2),
                "speedup_split_vs_2t": round(best["whole_2t"] / best["split_2w"], 2),
                f"speedup_{many_key}_vs_1t": round(best["whole_1t"] / best[many_key], 2),
                "speedup_2t_vs_1t": round(best["whole_1t"] / best["whole_2t"], 2),
                "repeats": repeats,
            }
    return out


def service(paths: dict[str, str], size: int, repeats: int) -> dict:
    import tempfile

    import httpx

    from tests.service.conftest import ServiceProcess

    limits = {
        "RENDER_MAX_WIDTH": str(size),
        "RENDER_MAX_HEIGHT": str(size),
        "RENDER_MAX_PIXELS": str(size * size),
        "RENDER_MAX_TRIANGLES": "2000000",
        "RENDER_MAX_TEXTURE_PIXELS": str(4096 * 4096),
        "RENDER_MAX_BODY_BYTES": str(256 * 1024 * 1024),
        "RENDER_RENDER_SECONDS": "600",
        "RENDER_TILE_SPLIT_PIXELS": str(size * size // 2),
    }
    configs = {
        "1_worker_1_thread": {"RENDER_WORKERS": "1", "RENDER_RENDER_THREADS": "1"},
        "1_worker_2_threads": {"RENDER_WORKERS": "1", "RENDER_RENDER_THREADS": "2"},
        "2_workers_1_thread_split": {"RENDER_WORKERS": "2", "RENDER_RENDER_THREADS": "1"},
    }
    bodies = {name: Path(p).read_bytes() for name, p in paths.items()}
    url = f"/v1/render?width={size}&height={size}"
    headers = {"content-type": "model/gltf-binary"}
    out: dict[str, dict] = {name: {} for name in paths}
    with tempfile.TemporaryDirectory() as tmp:
        for config, env in configs.items():
            workers = int(env["RENDER_WORKERS"])
            svc = ServiceProcess(
                Path(tmp) / config / "data", env={**limits, **env}, workers=workers
            )
            (Path(tmp) / config).mkdir()
            svc.start(timeout=120)
            try:
                with httpx.Client(base_url=svc.url, timeout=900) as c:
                    for name, body in bodies.items():
                        c.post(url, content=body, headers=headers).raise_for_status()  # warm
                        walls, tiles = [], ""
                        for _ in range(repeats):
                            t0 = time.perf_counter()
                            r = c.post(url, content=body, headers=headers)
                            walls.append(time.perf_counter() - t0)
                            r.raise_for_status()
                            tiles = r.headers["x-render-tiles"]
                        out[name][config] = {"min_ms": round(min(walls) * 1000, 1), "tiles": tiles}
            finally:
                svc.stop()
    for rows in out.values():
        base = rows["1_worker_1_thread"]["min_ms"]
        rows["speedup_split_vs_1t"] = round(base / rows["2_workers_1_thread_split"]["min_ms"], 2)
        rows["speedup_2t_vs_1t"] = round(base / rows["1_worker_2_threads"]["min_ms"], 2)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, default=4096)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--scenes", nargs="+", default=["sphere_1m", "textured_plane"])
    parser.add_argument(
        "--tiles",
        type=int,
        default=None,
        help="tiles of the many-tile split (default: 2 × TILES_PER_WORKER)",
    )
    parser.add_argument("--service", action="store_true", help="also end to end over HTTP")
    args = parser.parse_args()
    scenes = write_scenes(ROOT / "bench" / "scenes")
    paths = {name: str(scenes[name]) for name in args.scenes}
    report = {
        "size": args.size,
        "cores": os.cpu_count(),
        "load_before": os.getloadavg(),
        "library": library(paths, args.size, args.repeats, args.tiles or 2 * TILES_PER_WORKER),
    }
    if args.service:
        report["service"] = service(paths, args.size, args.repeats)
    report["load_after"] = os.getloadavg()
    print(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()

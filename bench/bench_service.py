"""Service benchmarks on a warm service (real uvicorn on loopback, real worker processes).

1. latency: a small scene at 256² through ``POST /v1/render``, median of sequential requests
   (a native cube as JSON, and bench/scenes' small_scene.glb as a raw body);
2. overhead at 1024²: the service's wall time per request (HTTP, queue, IPC, loading,
   encoding) beyond the render itself, measured two ways: against ``X-Render-Time-Ms`` (the
   worker's render() time) and against ``render()`` called in this process;
3. throughput: requests per second with 1 and with 2 workers under a closed-loop load of
   4 concurrent clients (a small load generator of threads over keep-alive connections),
   the sphere-and-plane scene at 512²;
4. compare: a ``POST /v1/compare`` sheet of the ``shading`` preset (6 variants of the
   sphere-and-plane scene at 256²) against the same 6 renders as sequential
   ``POST /v1/render`` requests, interleaved, on 2 workers.

Each service runs with its default limits (as deployed; not the tests' small ones), the
settings a part needs given. Prints one JSON object; ``--quick`` runs fewer requests,
``--compare-only`` only part 4, ``--small-only N`` only the small_scene.glb latency (N
requests, with 1 and with 2 workers).
Usage: python bench/bench_service.py [--quick] [--compare-only] [--small-only N]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.scenes import write_scenes  # noqa: E402
from tests.service.conftest import ServiceProcess  # noqa: E402

SMALL = {  # a lit cube: 12 triangles
    "meshes": [{"type": "cube", "material": 0}],
    "materials": [{"color": [0.8, 0.3, 0.2, 1.0]}],
    "camera": {"eye": [1.5, 1.2, 2.5], "target": [0, 0, 0]},
}
MEDIUM = {  # a 4 608-triangle sphere on a plane
    "meshes": [
        {"type": "sphere", "kind": "uv", "segments": 64, "rings": 36, "material": 0},
        {"type": "plane", "size": 6, "translation": [0, -1, 0], "material": 1},
    ],
    "materials": [
        {"color": [0.8, 0.3, 0.2, 1.0], "roughness": 0.3},
        {"color": [0.7, 0.7, 0.7, 1.0]},
    ],
    "camera": {"eye": [0, 1.0, 4.0], "target": [0, 0, 0]},
}


THROUGHPUT_SIZE = 512


def _median_ms(samples: list[float]) -> float:
    return round(statistics.median(samples) * 1000, 2)


def latency(client: httpx.Client, scene: dict, size: int, n: int) -> dict:
    """A JSON request: ``{"scene": scene, "settings": {width, height}}``."""
    body = {"scene": scene, "settings": {"width": size, "height": size}}
    return _timed_posts(client, "/v1/render", n, json=body)


def glb_latency(client: httpx.Client, glb: bytes, size: int, n: int) -> dict:
    """A .glb as a raw ``model/gltf-binary`` body, settings in the query string: the request
    form with the least parsing."""
    url = f"/v1/render?width={size}&height={size}&cull_backfaces=true"
    return _timed_posts(client, url, n, content=glb, headers={"content-type": "model/gltf-binary"})


def server_timing(header: str) -> dict[str, float]:
    """``load;dur=0.1;desc="cached", render;dur=5.2`` → {"load": 0.1, "render": 5.2} (ms)."""
    out = {}
    for entry in header.split(","):
        name, *params = (p.strip() for p in entry.split(";"))
        for param in params:
            if param.startswith("dur="):
                out[name] = float(param[4:])
    return out


def _timed_posts(client: httpx.Client, url: str, n: int, **request: object) -> dict:
    """Wall time of n sequential POSTs after 5 warm-ups (median, p99, min), and the medians
    of the stages ``Server-Timing`` names (the API's parse and pool: the wait for a worker and
    the hand-over to its process and back; the worker's load, render, encode), of the time
    outside the worker (wall − load − render − encode) and of ``http``: the rest (the
    client, the connection, uvicorn and FastAPI before and after the route)."""
    for _ in range(5):
        client.post(url, **request).raise_for_status()
    walls, renders, stages = [], [], []
    for _ in range(n):
        t0 = time.perf_counter()
        r = client.post(url, **request)
        walls.append(time.perf_counter() - t0)
        r.raise_for_status()
        renders.append(float(r.headers["x-render-time-ms"]) / 1000)
        stages.append(server_timing(r.headers["server-timing"]))
    ordered = sorted(walls)
    worker = [sum(s.get(k, 0.0) for k in ("load", "render", "encode")) / 1000 for s in stages]
    service = [sum(s.values()) / 1000 for s in stages]
    return {
        "median_ms": _median_ms(walls),
        "p99_ms": round(ordered[min(n - 1, math.ceil(0.99 * n) - 1)] * 1000, 2),
        "min_ms": round(ordered[0] * 1000, 2),
        "render_median_ms": _median_ms(renders),
        "stage_median_ms": {
            **{k: round(statistics.median(s[k] for s in stages), 3) for k in stages[0]},
            "outside_worker": _median_ms([w - k for w, k in zip(walls, worker, strict=True)]),
            "http": _median_ms([w - k for w, k in zip(walls, service, strict=True)]),
        },
        "requests": n,
    }


def in_process_render_ms(scene: dict, size: int, n: int) -> float:
    from renderer.loading import load_scene_document
    from renderer.render import render
    from renderer.settings import RenderSettings

    loaded = load_scene_document(scene)
    settings = RenderSettings(width=size, height=size)
    render(loaded, settings)
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        render(loaded, settings)
        times.append(time.perf_counter() - t0)
    return _median_ms(times)


def throughput(url: str, scene: dict, size: int, seconds: float, clients: int = 4) -> dict:
    """Completed renders per second; the body is serialized once (the generator shares the
    two cores with the service, so it must cost little)."""
    body = json.dumps({"scene": scene, "settings": {"width": size, "height": size}}).encode()
    headers = {"content-type": "application/json"}
    done: list[float] = []
    render_s: list[float] = []
    stop = time.perf_counter() + seconds

    def loop():
        with httpx.Client(base_url=url, timeout=60) as c:
            c.post("/v1/render", content=body, headers=headers).raise_for_status()  # warm
            while time.perf_counter() < stop:
                r = c.post("/v1/render", content=body, headers=headers)
                r.raise_for_status()
                done.append(time.perf_counter())
                render_s.append(float(r.headers["x-render-time-ms"]) / 1000)

    threads = [threading.Thread(target=loop) for _ in range(clients)]
    start = time.perf_counter()
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    return {
        "rps": round(len(done) / (time.perf_counter() - start), 2),
        "render_median_ms": _median_ms(render_s),
    }


def small_scene_latency(n: int) -> dict:
    """small_scene.glb at 256² as a raw body, n requests, on a service with one worker (both
    cores to its kernels) and on one with two (one thread each)."""
    glb = write_scenes(ROOT / "bench" / "scenes")["small_scene"].read_bytes()
    out: dict = {"cpus": os.cpu_count()}
    with tempfile.TemporaryDirectory() as tmp:
        for workers in (1, 2):
            env = {"RENDER_LOG_LEVEL": "WARNING"}
            svc = ServiceProcess(
                Path(tmp) / f"s{workers}", env=env, workers=workers, test_limits=False
            ).start()
            try:
                with svc.client() as c:
                    out[f"workers_{workers}"] = glb_latency(c, glb, 256, n)
            finally:
                svc.stop()
    return out


def compare_vs_sequential(client: httpx.Client, scene: dict, size: int, n: int) -> dict:
    """Wall time of one sheet of the shading preset vs its variants rendered one request
    after another (the sheet's renders spread over the workers), interleaved, after a
    warm-up; minimum and median of each."""
    from renderer.compare import preset_variants

    base = {"width": size, "height": size}
    variants = preset_variants("shading")
    sheet_body = {"scene": scene, "settings": base, "preset": "shading"}
    singles = [{"scene": scene, "settings": {**base, **v}} for v in variants]
    client.post("/v1/compare", json=sheet_body).raise_for_status()
    sheet_s, sequential_s = [], []
    for _ in range(n):
        t0 = time.perf_counter()
        client.post("/v1/compare", json=sheet_body).raise_for_status()
        sheet_s.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        for body in singles:
            client.post("/v1/render", json=body).raise_for_status()
        sequential_s.append(time.perf_counter() - t0)
    return {
        "variants": len(variants),
        "sheet_min_ms": round(min(sheet_s) * 1000, 2),
        "sheet_median_ms": _median_ms(sheet_s),
        "sequential_renders_min_ms": round(min(sequential_s) * 1000, 2),
        "sequential_renders_median_ms": _median_ms(sequential_s),
        "sheet_vs_sequential": round(min(sheet_s) / min(sequential_s), 2),
        "rounds": n,
    }


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--quick", action="store_true")
    parser.add_argument(
        "--small-only",
        type=int,
        metavar="N",
        help="only small_scene.glb at 256², N requests, with 1 and with 2 workers",
    )
    parser.add_argument("--compare-only", action="store_true")
    args = parser.parse_args()
    if args.small_only:
        print(json.dumps(small_scene_latency(args.small_only), indent=1))
        return
    n = 15 if args.quick else 50
    seconds = 5.0 if args.quick else 15.0
    results: dict = {"cpus": os.cpu_count()}
    with tempfile.TemporaryDirectory() as tmp:
        env = {
            "RENDER_LOG_LEVEL": "WARNING",
            "RENDER_MAX_PIXELS": str(2048 * 2048),
            "RENDER_QUEUE_LENGTH": "16",
        }
        svc = ServiceProcess(Path(tmp) / "w2", env=env, workers=2, test_limits=False).start()
        try:
            with svc.client() as c:
                results["compare_shading_256"] = compare_vs_sequential(
                    c, MEDIUM, 256, 5 if args.quick else 15
                )
                if args.compare_only:
                    print(json.dumps(results, indent=1))
                    return
                results["small_256"] = latency(c, SMALL, 256, n)
                glb = write_scenes(ROOT / "bench" / "scenes")["small_scene"].read_bytes()
                results["small_scene_glb_256"] = glb_latency(c, glb, 256, n)
                big = latency(c, MEDIUM, 1024, max(5, n // 5))
                library = in_process_render_ms(MEDIUM, 1024, max(3, n // 10))
                big["library_render_ms"] = library
                big["overhead_vs_worker_render_pct"] = round(
                    100 * (big["median_ms"] - big["render_median_ms"]) / big["render_median_ms"], 1
                )
                big["overhead_vs_library_render_pct"] = round(
                    100 * (big["median_ms"] - library) / library, 1
                )
                results["medium_1024"] = big
        finally:
            svc.stop()
        runs: dict[int, list[dict]] = {1: [], 2: []}
        for workers in (1, 2, 1, 2):  # interleaved: the machine's speed drifts
            service = ServiceProcess(
                Path(tmp) / f"t{workers}", env=env, workers=workers, test_limits=False
            ).start()
            try:
                runs[workers].append(throughput(service.url, MEDIUM, THROUGHPUT_SIZE, seconds / 2))
            finally:
                service.stop()
        one, two = (
            {
                "rps": round(sum(r["rps"] for r in rs) / len(rs), 2),
                "render_median_ms": statistics.median(r["render_median_ms"] for r in rs),
            }
            for rs in (runs[1], runs[2])
        )
    results["throughput"] = {
        "workers_1": one,
        "workers_2": two,
        "speedup": round(two["rps"] / one["rps"], 2),
    }
    print(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()

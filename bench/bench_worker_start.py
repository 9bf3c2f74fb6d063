"""The service's worker pool starting and replacing a worker: workers forked from the fork
server that loaded every kernel (the pool's default) against workers spawned afresh, each
loading the kernels itself.

For each start method: a ``RenderPool`` of 2 workers started (until both answer), then its
first worker SIGKILLed ``--kills`` times, each time timed from the pool seeing the death to
the replacement's first task; then a fresh replacement's first and second renders of
small_scene.glb at 256² (the time ``run_task`` takes in the worker: load from its bytes,
render, encode), against the same on the worker that had rendered it before; and each
worker's proportional set size (PSS: its private memory plus its share of pages shared with
other processes). Prints one JSON object.

Usage: python bench/bench_worker_start.py [--kills 3]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import signal
import statistics
import sys
import time
from functools import partial
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
# Nothing else imported here: a worker forked from the fork server imports this script again
# (as multiprocessing's __mp_main__), where the service's workers import nothing more (its
# ``python -m service`` main is not imported again).


def timed_render(task: object) -> float:
    """Runs the task (a RenderTask) in this worker; its wall time in ms."""
    from service.workers.tasks import run_task

    started = time.perf_counter()
    result = run_task(task)
    assert result.status == "ok", result.problem
    return (time.perf_counter() - started) * 1e3


def on_a_live_worker(pool: object, fn: object, *args: object) -> object:
    """``fn(*args)``'s result in a worker of the pool (a RenderPool), tried once more when the
    first try met the lane of a worker that had just died (BrokenProcessPool)."""
    from concurrent.futures.process import BrokenProcessPool

    try:
        return pool.executor.submit(fn, *args).result(timeout=120)
    except BrokenProcessPool:
        return pool.executor.submit(fn, *args).result(timeout=120)


def pss_mb(pid: int) -> float:
    """The process's proportional set size in MB (/proc/PID/smaps_rollup)."""
    for line in Path(f"/proc/{pid}/smaps_rollup").read_text().splitlines():
        if line.startswith("Pss:"):
            return int(line.split()[1]) / 1024
    raise ValueError(f"no Pss for {pid}")


async def measure(start_method: str, kills: int) -> dict:
    from bench.scenes import write_scenes
    from renderer.settings import Limits, RenderSettings
    from service.workers.pool import RenderPool, SupervisedProcessPool
    from service.workers.tasks import RenderTask, warm_up

    factory = partial(SupervisedProcessPool, start_method=start_method)
    started = time.perf_counter()
    pool = RenderPool(2, 2, executor_factory=factory)
    try:
        await pool.start()
        start_s = time.perf_counter() - started
        pss = [round(pss_mb(pid), 1) for pid in pool.executor.pids()]
        replacements = []
        for _ in range(kills):
            pid = pool.executor.pids()[0]
            os.kill(pid, signal.SIGKILL)
            while pid in pool.executor.pids():
                await asyncio.sleep(0.001)
            seen = time.perf_counter()
            on_a_live_worker(pool, warm_up)
            replacements.append(time.perf_counter() - seen)
        glb = write_scenes(ROOT / "bench" / "scenes")["small_scene"].read_bytes()
        task = RenderTask(
            settings=RenderSettings(width=256, height=256, cull_backfaces=True),
            limits=Limits(),
            scene_bytes=glb,
        )
        renders = [pool.executor.submit(timed_render, task).result(timeout=120) for _ in range(5)]
        pid = pool.executor.pids()[0]
        os.kill(pid, signal.SIGKILL)
        while pid in pool.executor.pids():
            await asyncio.sleep(0.001)
        fresh = [on_a_live_worker(pool, timed_render, task) for _ in range(2)]
        return {
            "start_2_workers_s": round(start_s, 2),
            "replacement_first_task_ms": round(statistics.median(replacements) * 1e3, 1),
            "worker_pss_mb": pss,
            "fresh_worker_first_second_render_ms": [round(t, 1) for t in fresh],
            "used_worker_renders_ms": [round(t, 1) for t in renders],
        }
    finally:
        pool.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--kills", type=int, default=3)
    args = parser.parse_args()
    result = {m: asyncio.run(measure(m, args.kills)) for m in ("spawn", "forkserver")}
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()

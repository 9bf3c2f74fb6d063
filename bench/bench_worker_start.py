"""The service's worker pool starting and replacing a worker: workers forked from the fork
server that loaded every kernel (the pool's default) against workers spawned afresh, each
loading the kernels itself.

For each start method: a ``RenderPool`` of 2 workers started (until both answer), then its
first worker SIGKILLed ``--kills`` times, each time timed from the pool seeing the death to
the replacement's first task; and each worker's proportional set size (PSS: its private
memory plus its share of pages shared with other processes). Prints one JSON object.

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

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from service.workers.pool import RenderPool, SupervisedProcessPool  # noqa: E402
from service.workers.tasks import warm_up  # noqa: E402


def pss_mb(pid: int) -> float:
    """The process's proportional set size in MB (/proc/PID/smaps_rollup)."""
    for line in Path(f"/proc/{pid}/smaps_rollup").read_text().splitlines():
        if line.startswith("Pss:"):
            return int(line.split()[1]) / 1024
    raise ValueError(f"no Pss for {pid}")


async def measure(start_method: str, kills: int) -> dict:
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
            for _ in range(3):  # the first submit may meet the dead lane
                try:
                    pool.executor.submit(warm_up).result(timeout=120)
                    break
                except Exception:
                    continue
            replacements.append(time.perf_counter() - seen)
        return {
            "start_2_workers_s": round(start_s, 2),
            "replacement_first_task_ms": round(statistics.median(replacements) * 1e3, 1),
            "worker_pss_mb": pss,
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

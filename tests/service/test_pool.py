"""The render pool behind the ``concurrent.futures.Executor`` interface: any executor can run
its tasks (here the standard library's thread pool, as a distributed executor would), with
the same results, limits and cooperative cancellation."""

from __future__ import annotations

import asyncio
import threading
from concurrent.futures import ThreadPoolExecutor

from renderer.settings import Limits, RenderSettings
from service.workers.pool import QueueFull, RenderPool
from service.workers.tasks import RenderTask
from tests.service.images import png
from tests.service.test_jobs import slow_body
from tests.service.test_render import CUBE, H, W, _masks


def thread_executor(workers, initializer=None, initargs=(), on_restart=None):
    return ThreadPoolExecutor(workers, initializer=initializer, initargs=initargs)


def _task(body: dict) -> RenderTask:
    return RenderTask(
        settings=RenderSettings.model_validate(body["settings"]),
        document=body["scene"],
        limits=Limits(),
    )


def test_any_executor_runs_the_tasks():
    async def main():
        pool = RenderPool(2, 0, executor_factory=thread_executor)
        await pool.start()
        try:
            slot = pool.acquire()
            try:
                result = await pool.run(
                    _task({"scene": CUBE, "settings": {"width": W, "height": H}}), slot
                )
            finally:
                pool.release(slot)
            other = pool.acquire(), pool.acquire()
            try:
                pool.acquire()
                raise AssertionError("a third render must not fit 2 workers and no queue")
            except QueueFull:
                pass
            for s in other:
                pool.release(s)
            return result
        finally:
            pool.close()

    result = asyncio.run(main())
    assert result.ok and result.media_type == "image/png"
    rgba = png(result.body)
    inside, outside = _masks()
    assert (rgba[inside] == [255, 0, 0, 255]).all() and (rgba[outside] == 0).all()
    assert result.stats["triangles"] == 12


def test_cancellation_through_the_shared_flags():
    async def main():
        pool = RenderPool(1, 0, executor_factory=thread_executor)
        await pool.start()
        try:
            slot = pool.acquire()
            task = _task(slow_body(1024))
            timer = threading.Timer(0.5, pool.cancel, args=(slot,))
            timer.start()
            try:
                return await asyncio.wait_for(pool.run(task, slot), timeout=30)
            finally:
                timer.cancel()
                pool.release(slot)
        finally:
            pool.close()

    result = asyncio.run(main())
    assert result.status == "cancelled" and not result.ok and result.problem is None


def test_the_boundary_is_typed_and_picklable():
    """A task and each kind of result survive pickling (processes and Dask alike) with their
    types: settings a RenderSettings, limits a Limits, the result a TaskResult."""
    import pickle

    from service.core.problems import ProblemError
    from service.workers.tasks import TaskResult, run_task

    task = _task({"scene": CUBE, "settings": {"width": W, "height": H}})
    again = pickle.loads(pickle.dumps(task))
    assert isinstance(again.settings, RenderSettings) and isinstance(again.limits, Limits)
    assert again.settings == task.settings and again.limits == task.limits
    result = pickle.loads(pickle.dumps(run_task(again)))
    assert isinstance(result, TaskResult) and result.ok and result.body
    bad = run_task(_task({"scene": {"meshes": [{"type": "teapot"}]}, "settings": {}}))
    assert bad.status == "problem" and not bad.ok and not bad.cancelled
    problem = pickle.loads(pickle.dumps(bad)).error()
    assert isinstance(problem, ProblemError) and problem.status == 422
    assert problem.body()["type"].endswith(":invalid-scene")


def test_free_workers_alternate_between_renders_and_jobs():
    """The fair policy: with synchronous renders and jobs both waiting, each freed worker goes
    to the line that did not get the previous one (each line FIFO)."""

    async def main():
        pool = RenderPool(1, 8, executor_factory=thread_executor)
        order: list[str] = []
        await pool._turn("render")  # the one worker is busy with a render

        async def wait(kind: str, name: str) -> None:
            await pool._turn(kind)
            order.append(name)

        names = [("render", "r0"), ("render", "r1"), ("render", "r2"), ("job", "j0")]
        names += [("job", "j1"), ("drake", "d0")]
        tasks = [asyncio.create_task(wait(kind, name)) for kind, name in names]
        await asyncio.sleep(0)
        assert pool.jobs_waiting == 2 and pool.renders_waiting == 4
        for _ in names:
            pool._end_turn()
            await asyncio.sleep(0)
        await asyncio.gather(*tasks)
        pool.close()
        return order

    assert asyncio.run(main()) == ["j0", "r0", "j1", "r1", "r2", "d0"]


def test_a_pipe_lane_runs_tasks_in_order_and_fails_them_when_its_worker_dies():
    """PipeLane, the worker process of each lane of the local pool: answers come back in
    order (one waiting while another runs), a big argument (over INLINE_SEND_BYTES, written
    by a thread) arrives whole, an exception is the future's, a cancelled waiting task never
    runs; a SIGKILLed worker fails the running and the waiting task with BrokenProcessPool,
    and the lane takes no more."""
    import multiprocessing
    import os
    import signal
    import time
    from concurrent.futures.process import BrokenProcessPool

    import pytest

    from service.workers.lane import INLINE_SEND_BYTES, PipeLane

    # the tasks are built-ins: the worker imports nothing of the tests
    lane = PipeLane(multiprocessing.get_context("spawn"))
    try:
        pid = lane.submit(os.getpid).result(timeout=60)
        assert list(lane._processes) == [pid] and pid != os.getpid()
        slow = lane.submit(time.sleep, 0.5)
        big = bytes(range(256)) * (INLINE_SEND_BYTES // 256 + 7)
        echoed = lane.submit(bytes, big)
        skipped = lane.submit(bytes, b"never")
        assert skipped.cancel()  # still waiting behind the others
        failing = lane.submit(int, "in the worker")
        later = lane.submit(os.getpid)
        assert slow.result(timeout=60) is None
        assert echoed.result(timeout=60) == big
        with pytest.raises(ValueError, match="in the worker"):
            failing.result(timeout=60)
        assert skipped.cancelled() and later.result(timeout=60) == pid

        running = lane.submit(time.sleep, 30.0)
        waiting = lane.submit(os.getpid)
        assert running.running()  # sent: the worker is sleeping in it
        os.kill(pid, signal.SIGKILL)
        for future in (running, waiting):
            with pytest.raises(BrokenProcessPool):
                future.result(timeout=60)
        with pytest.raises(BrokenProcessPool):
            lane.submit(os.getpid)
        assert lane._processes == {}
    finally:
        lane.shutdown(wait=True, cancel_futures=True)


def test_framed_messages_read_back_as_sent():
    """lane.send_framed writes multiprocessing's own frame (header and payload in one system
    call): recv_bytes and recv read each message back whole, across the 16 KB size at which
    send_bytes splits its writes, and a pickled answer as the worker sends it."""
    import multiprocessing
    import threading
    from multiprocessing.reduction import ForkingPickler

    from service.workers.lane import send_framed

    ours, theirs = multiprocessing.get_context("spawn").Pipe()
    sizes = [0, 1, 16384, 16385, 300_000]
    payloads = [bytes(range(256)) * (n // 256) + bytes(n % 256) for n in sizes]
    writer = threading.Thread(target=lambda: [send_framed(ours, p) for p in payloads])
    writer.start()  # 300 KB is more than a socket pair holds: read while it writes
    received = [theirs.recv_bytes() for _ in payloads]
    writer.join()
    assert [len(r) for r in received] == sizes and received == payloads
    answer = (True, {"body": b"\x89PNG" * 5000, "timings_ms": {"render": 1.5}})
    send_framed(ours, ForkingPickler.dumps(answer))
    assert theirs.recv() == answer


def _on_a_live_worker(pool: RenderPool, fn: object) -> object:
    """``fn()``'s result in a worker of the pool, tried once more when the first try met the
    lane of a worker that had just died (its pipe's end not yet read: BrokenProcessPool)."""
    from concurrent.futures.process import BrokenProcessPool

    try:
        return pool.executor.submit(fn).result(timeout=120)
    except BrokenProcessPool:
        return pool.executor.submit(fn).result(timeout=120)


def _worker_state() -> tuple[int, int, int, int]:
    """(pid, parent pid, the fork server's pid as the worker knows it, compiled signatures
    of the fused shading kernel and its twin in this process)."""
    import os

    from renderer.shading.fused_kernels import shade_kernel
    from service.workers import tasks

    loaded = len(shade_kernel.signatures) + len(shade_kernel.serial.signatures)
    return os.getpid(), os.getppid(), tasks._PRELOADED_IN, loaded


def test_workers_fork_from_a_server_that_loaded_the_kernels():
    """The local pool's workers are forked from a fork server that loaded every compiled
    kernel (service.workers.preload): a worker, and the one replacing it after a SIGKILL, has
    them before it renders anything, and its parent is that server, not this process."""
    import os
    import signal

    async def main() -> list[tuple[int, int, int, int]]:
        pool = RenderPool(1, 0)
        try:
            await pool.start()
            first = pool.executor.submit(_worker_state).result(timeout=60)
            os.kill(first[0], signal.SIGKILL)
            while pool.executor.pids() == [first[0]]:
                await asyncio.sleep(0.01)
            return [first, _on_a_live_worker(pool, _worker_state)]
        finally:
            pool.close()

    first, second = asyncio.run(main())
    for pid, parent, server, loaded in (first, second):
        assert parent == server and server not in (0, os.getpid(), pid)
        assert loaded >= 2  # the parallel kernel and its serial twin, loaded in the server
    assert second[0] != first[0] and second[1] == first[1]  # replaced, from the same server


def _running(pid: int) -> bool:
    """The process exists and is not a zombie (dead, not yet reaped)."""
    from pathlib import Path

    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def test_a_killed_fork_server_takes_its_workers_and_a_new_one_serves_their_replacements():
    """The fork server is the workers' parent: SIGKILLed, its workers die with it (their
    parent-death signal, the one that stops them when the service dies), and the pool's
    next worker forks from a new server that loaded the kernels again."""
    import os
    import signal
    import time

    async def main() -> tuple[tuple[int, int, int, int], tuple[int, int, int, int]]:
        pool = RenderPool(1, 0)
        try:
            await pool.start()
            first = pool.executor.submit(_worker_state).result(timeout=60)
            os.kill(first[1], signal.SIGKILL)  # the fork server
            deadline = time.monotonic() + 10
            while _running(first[0]) and time.monotonic() < deadline:
                await asyncio.sleep(0.01)
            assert not _running(first[0])
            return first, _on_a_live_worker(pool, _worker_state)
        finally:
            pool.close()

    first, second = asyncio.run(main())
    assert second[0] != first[0] and second[1] != first[1]  # a new worker, a new server
    assert second[1] == second[2] and second[3] >= 2  # forked from it, the kernels loaded

"""The worker pool: renders run in processes, never in the event loop.

:class:`SupervisedProcessPool` is a ``concurrent.futures.Executor`` over a
``ProcessPoolExecutor`` that it rebuilds when a worker dies (``BrokenProcessPool``), so a
SIGKILLed worker costs the tasks it was running, never the service. :class:`RenderPool` is
what the routes use: a bounded number of tasks in flight (running + waiting), slots in the
shared cancel/progress arrays, a watchdog that kills a worker stuck past its time limit, and
one retry of a task whose worker died. Any other Executor (a distributed one) can be passed in
place of the process pool; cancellation and the watchdog then degrade to best effort.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import multiprocessing
import os
import signal
import threading
import time
from collections.abc import Awaitable, Callable
from concurrent.futures import Executor, Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from service.workers.tasks import CANCELLED, TIMED_OUT, RenderTask, init_worker, run_task, warm_up

log = logging.getLogger("service.pool")


class QueueFull(Exception):
    """Every worker is busy and the waiting line is at its length."""


class WorkerDied(Exception):
    """The task's worker process died (killed, out of memory) more often than retries allow."""


class SupervisedProcessPool(Executor):
    """A process pool that replaces itself when one of its processes dies.

    Args:
        workers: processes.
        initializer, initargs: run once in each process.
        on_restart: called (with no arguments) after each rebuild, e.g. to count restarts.
    """

    def __init__(
        self,
        workers: int,
        initializer: Callable[..., Any] | None = None,
        initargs: tuple = (),
        on_restart: Callable[[], None] | None = None,
    ):
        self._workers = workers
        self._initializer = initializer
        self._initargs = initargs
        self._on_restart = on_restart
        self._context = multiprocessing.get_context("spawn")
        self._lock = threading.Lock()
        self._shutdown = False
        self.restarts = 0
        self._executor = self._new()

    def _new(self) -> ProcessPoolExecutor:
        # One render per process, with the process's share of the cores for its numba kernels
        # (init_worker): BLAS/OpenMP thread pools inside each worker would only fight the other
        # workers for the cores (children inherit the environment at spawn).
        for name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
            os.environ.setdefault(name, "1")
        return ProcessPoolExecutor(
            self._workers,
            mp_context=self._context,
            initializer=self._initializer,
            initargs=self._initargs,
        )

    def _rebuild(self, broken: ProcessPoolExecutor) -> None:
        with self._lock:
            if self._shutdown or broken is not self._executor:
                return
            log.warning("worker pool broken: a worker died; starting a new pool")
            self._executor = self._new()
            self.restarts += 1
        broken.shutdown(wait=False, cancel_futures=True)
        if self._on_restart is not None:
            self._on_restart()

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> Future:
        """Submits to the current pool, rebuilding it first if it is broken."""
        for _ in range(2):
            executor = self._executor
            try:
                future = executor.submit(fn, *args, **kwargs)
            except BrokenProcessPool:
                self._rebuild(executor)
                continue
            future.add_done_callback(lambda f, ex=executor: self._check(f, ex))
            return future
        raise BrokenProcessPool("the worker pool could not be restarted")

    def _check(self, future: Future, executor: ProcessPoolExecutor) -> None:
        if not future.cancelled() and isinstance(future.exception(), BrokenProcessPool):
            self._rebuild(executor)

    def pids(self) -> list[int]:
        """Process ids of the current pool's live workers."""
        processes = getattr(self._executor, "_processes", None) or {}
        return [pid for pid, proc in list(processes.items()) if proc.is_alive()]

    @property
    def broken(self) -> bool:
        return bool(getattr(self._executor, "_broken", False))

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        with self._lock:
            self._shutdown = True
            executor = self._executor
        executor.shutdown(wait=wait, cancel_futures=cancel_futures)


class RenderPool:
    """Runs :class:`RenderTask` s on an executor with bounded admission and a watchdog.

    Args:
        workers: worker processes.
        queue_length: tasks that may wait for a worker; beyond, :class:`QueueFull`.
        retries: reruns of a task whose worker died.
        executor_factory: builds the Executor from (workers, initializer, initargs,
            on_restart); the default is :class:`SupervisedProcessPool`.
        grace_s: how long past its time limit a render may take to stop by itself before
            its worker is killed.
        kernel_threads: numba threads of each worker process.
    """

    def __init__(
        self,
        workers: int,
        queue_length: int,
        *,
        retries: int = 1,
        executor_factory: Callable[..., Executor] | None = None,
        grace_s: float = 5.0,
        on_restart: Callable[[], None] | None = None,
        kernel_threads: int = 1,
    ):
        self.workers = workers
        self.queue_length = queue_length
        self.capacity = workers + queue_length
        self.retries = retries
        self.grace_s = grace_s
        ctx = multiprocessing.get_context("spawn")
        slots = self.capacity + 1
        self.cancel_flags = ctx.RawArray("b", slots)
        self.progress = ctx.RawArray("d", slots)
        self.pids = ctx.RawArray("q", slots)
        self._free_slots = list(range(slots))
        self._in_flight = 0
        self._on_restart = on_restart
        factory = executor_factory or SupervisedProcessPool
        self.executor: Executor = factory(
            workers,
            initializer=init_worker,
            initargs=(self.cancel_flags, self.progress, self.pids, os.getpid(), kernel_threads),
            on_restart=self._restarted,
        )
        self.restarts = 0
        self.ready = False

    def _restarted(self) -> None:
        self.restarts += 1
        if self._on_restart is not None:
            self._on_restart()

    async def start(self) -> None:
        """Starts every worker process and waits until each has loaded the compiled kernels."""
        loop = asyncio.get_running_loop()
        futures = [self.executor.submit(warm_up, 0.2) for _ in range(self.workers)]
        await asyncio.gather(*(asyncio.wrap_future(f, loop=loop) for f in futures))
        self.ready = True

    def close(self) -> None:
        self.ready = False
        self.executor.shutdown(wait=True, cancel_futures=True)

    @property
    def in_flight(self) -> int:
        """Tasks submitted and not finished (running + waiting)."""
        return self._in_flight

    @property
    def waiting(self) -> int:
        return max(0, self._in_flight - self.workers)

    @property
    def has_room(self) -> bool:
        return self._in_flight < self.capacity

    @property
    def has_idle_worker(self) -> bool:
        return self._in_flight < self.workers

    def worker_pids(self) -> list[int]:
        pids = getattr(self.executor, "pids", None)
        return pids() if callable(pids) else []

    def acquire(self) -> int:
        """Reserves a place in the pool and a slot; raises :class:`QueueFull`."""
        if not self.has_room or not self._free_slots:
            raise QueueFull()
        self._in_flight += 1
        slot = self._free_slots.pop()
        self.cancel_flags[slot] = 0
        self.progress[slot] = 0.0
        self.pids[slot] = 0
        return slot

    def release(self, slot: int) -> None:
        self._in_flight -= 1
        self.cancel_flags[slot] = 0
        self._free_slots.append(slot)

    def cancel(self, slot: int) -> None:
        """Asks the render in ``slot`` to stop at its next tile."""
        self.cancel_flags[slot] = CANCELLED

    def slot_progress(self, slot: int) -> float:
        return float(self.progress[slot])

    async def run(
        self,
        task: RenderTask,
        slot: int,
        abandoned: Callable[[], Awaitable[bool]] | None = None,
    ) -> dict[str, Any]:
        """Runs ``task`` in ``slot`` (from :meth:`acquire`; released by the caller).

        Returns the worker's result dict; raises :class:`WorkerDied` when its worker died on
        every try. A render past its time limit plus ``grace_s`` has its worker killed and
        comes back as a 504 problem. ``abandoned`` is polled while it runs (a client that
        hung up): a True answer cancels the render at its next band.
        """
        task.slot = slot
        tries = 0
        while True:
            tries += 1
            self.pids[slot] = 0
            try:
                future = self.executor.submit(run_task, task)
                return await self._wait(future, task, slot, abandoned)
            except BrokenProcessPool as exc:
                if self.cancel_flags[slot] == TIMED_OUT:
                    return _timeout_result(task)
                if self.cancel_flags[slot] == CANCELLED:
                    return {"ok": False, "cancelled": True, "problem": None}
                if tries > self.retries:
                    raise WorkerDied(
                        "the worker process running this render died (killed or out of "
                        f"memory) on each of {tries} tries"
                    ) from exc
                log.warning("worker died; retrying the render", extra={"slot": slot})

    async def _wait(
        self,
        future: Future,
        task: RenderTask,
        slot: int,
        abandoned: Callable[[], Awaitable[bool]] | None,
    ) -> dict[str, Any]:
        wrapped = asyncio.wrap_future(future)
        limit = task.time_limit_s + self.grace_s
        started = None
        while True:
            done, _ = await asyncio.wait({wrapped}, timeout=0.25)
            if done:
                return wrapped.result()
            if abandoned is not None and not self.cancel_flags[slot] and await abandoned():
                log.info("client went away; cancelling its render", extra={"slot": slot})
                self.cancel_flags[slot] = CANCELLED
            if self.pids[slot] and started is None:
                started = time.monotonic()  # queued time does not count against the limit
            if started is not None and time.monotonic() - started > limit:
                self.cancel_flags[slot] = TIMED_OUT
                self._kill(slot)
                with contextlib.suppress(BaseException):
                    await asyncio.wait_for(asyncio.shield(wrapped), timeout=10)
                return _timeout_result(task)

    def _kill(self, slot: int) -> None:
        pid = int(self.pids[slot])
        if pid > 0 and pid != os.getpid():
            log.warning("killing a worker stuck past its time limit", extra={"pid": pid})
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.kill(pid, signal.SIGKILL)

    def kill_slot(self, slot: int) -> None:
        """Kills the worker running ``slot`` now (a cancel that cannot wait for a tile)."""
        self.cancel_flags[slot] = CANCELLED
        self._kill(slot)


def _timeout_result(task: RenderTask) -> dict[str, Any]:
    from service.workers.tasks import _problem

    return {
        "ok": False,
        "cancelled": False,
        "problem": _problem(
            504, "Render time limit", f"the render passed its time limit of {task.time_limit_s:g} s"
        ),
    }

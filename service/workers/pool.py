"""The worker pool: renders run in processes, never in the event loop.

:class:`SupervisedProcessPool` is a ``concurrent.futures.Executor`` over one single-process
``ProcessPoolExecutor`` per worker, each replaced when its process dies, so a SIGKILLed worker
costs only the task it was running, never the other workers' tasks nor the service.
:class:`RenderPool` is what the routes use: a bounded number of tasks in flight (running +
waiting), slots in the shared cancel/progress arrays, a watchdog that kills a worker stuck past
its time limit, one retry of a task whose worker died, and the fair turn policy between
synchronous renders and jobs (below). Any other Executor (a distributed one) can be passed in
place of the process pool; cancellation and the watchdog then degrade to best effort.

Fairness: the executor is never given more tasks than there are workers; the waiting happens
here, in two FIFO lines, ``render`` (synchronous renders, Drake's too) and ``job``. When a
worker frees and both lines wait, the line that did not get the previous worker gets this one:
the two kinds alternate, so a job waits behind at most one synchronous render per free worker
(and at most one claimed job waits here; the other queued jobs wait in the store), and a burst
of jobs cannot starve the synchronous renders either.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import logging
import multiprocessing
import os
import signal
import threading
import time
import uuid
from collections.abc import Awaitable, Callable
from concurrent.futures import Executor, Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from service.workers.dask_backend import ExecutorLost
from service.workers.tasks import (
    CANCELLED,
    TIMED_OUT,
    RenderTask,
    TaskResult,
    init_worker,
    run_task,
    timeout_problem,
    warm_up,
)

log = logging.getLogger("service.pool")


class QueueFull(Exception):
    """Every worker is busy and the waiting line is at its length."""


class WorkerDied(Exception):
    """The task's worker process died (killed, out of memory) more often than retries allow."""


class SupervisedProcessPool(Executor):
    """Worker processes, each in a pool of its own (a *lane*) that is replaced when its process
    dies: a SIGKILLed worker costs only the task it was running, never the other workers'
    tasks (one ``ProcessPoolExecutor`` over every worker breaks them all, ``BrokenProcessPool``)
    nor the service.

    Args:
        workers: processes (lanes).
        initializer, initargs: run once in each process.
        on_restart: called (with no arguments) after each replaced process, e.g. to count.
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
        self._lanes = [self._new() for _ in range(workers)]
        self._load = [0] * workers  # tasks submitted to each lane and not done

    def _new(self) -> ProcessPoolExecutor:
        # One render per process, with the process's share of the cores for its numba kernels
        # (init_worker): BLAS/OpenMP thread pools inside each worker would only fight the other
        # workers for the cores (children inherit the environment at spawn).
        for name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
            os.environ.setdefault(name, "1")
        return ProcessPoolExecutor(
            1,
            mp_context=self._context,
            initializer=self._initializer,
            initargs=self._initargs,
        )

    def _rebuild(self, lane: int, broken: ProcessPoolExecutor) -> None:
        with self._lock:
            if self._shutdown or broken is not self._lanes[lane]:
                return
            log.warning("a worker died; replacing it", extra={"lane": lane})
            self._lanes[lane] = replacement = self._new()
            self.restarts += 1
            with contextlib.suppress(Exception):  # started now: kernels loaded before work
                replacement.submit(warm_up)
        broken.shutdown(wait=False, cancel_futures=True)
        if self._on_restart is not None:
            self._on_restart()

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> Future:
        """Submits to the least loaded lane, replacing its process first if it died."""
        for _ in range(2):
            with self._lock:
                if self._shutdown:
                    raise RuntimeError("the worker pool is shut down")
                lane = min(range(self._workers), key=self._load.__getitem__)
                executor = self._lanes[lane]
                try:
                    future = executor.submit(fn, *args, **kwargs)
                except BrokenProcessPool:
                    future = None
                else:
                    self._load[lane] += 1
            if future is None:
                self._rebuild(lane, executor)
                continue
            future.add_done_callback(lambda f, i=lane, ex=executor: self._done(f, i, ex))
            return future
        raise BrokenProcessPool("the worker process could not be restarted")

    def _done(self, future: Future, lane: int, executor: ProcessPoolExecutor) -> None:
        with self._lock:
            if self._lanes[lane] is executor:
                self._load[lane] -= 1
        if not future.cancelled() and isinstance(future.exception(), BrokenProcessPool):
            with self._lock:
                if self._lanes[lane] is executor:
                    self._load[lane] = 0
            self._rebuild(lane, executor)

    def pids(self) -> list[int]:
        """Process ids of the live workers."""
        pids = []
        for executor in list(self._lanes):
            processes = getattr(executor, "_processes", None) or {}
            pids += [pid for pid, proc in list(processes.items()) if proc.is_alive()]
        return pids

    @property
    def broken(self) -> bool:
        return any(getattr(executor, "_broken", False) for executor in self._lanes)

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        with self._lock:
            self._shutdown = True
            lanes = list(self._lanes)
        for executor in lanes:
            executor.shutdown(wait=False, cancel_futures=cancel_futures)
        if wait:
            for executor in lanes:
                executor.shutdown(wait=True, cancel_futures=cancel_futures)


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
        texture_cache_bytes: decoded textures each worker keeps (None: the renderer's default).
        on_wait: called with (kind, seconds) when a task gets its turn (the queue wait).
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
        texture_cache_bytes: int | None = None,
        on_wait: Callable[[str, float], None] | None = None,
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
            initargs=(
                self.cancel_flags,
                self.progress,
                self.pids,
                os.getpid(),
                kernel_threads,
                texture_cache_bytes,
            ),
            on_restart=self._restarted,
        )
        self.restarts = 0
        self.ready = False
        self._started = 0  # tasks given a worker's turn and not finished
        self._lines: dict[str, collections.deque[asyncio.Future]] = {
            "render": collections.deque(),
            "job": collections.deque(),
        }
        self._last_line = "job"
        self._on_wait = on_wait
        self.remote_cancel = bool(getattr(self.executor, "remote_cancel", False))
        self._events: dict[int, str] = {}  # slot -> cancel event of a render on a cluster
        if self.remote_cancel:  # progress comes back as the cluster's events
            self.executor.on_progress = self._remote_progress  # type: ignore[attr-defined]

    def _remote_progress(self, name: str, fraction: float) -> None:
        """A render's progress event from a Dask worker: its slot's progress (never back)."""
        for slot, event in list(self._events.items()):
            if event == name:
                self.progress[slot] = max(self.progress[slot], min(max(fraction, 0.0), 1.0))
                return

    def _restarted(self) -> None:
        self.restarts += 1
        if self._on_restart is not None:
            self._on_restart()

    # the fair turn policy (module docstring)
    async def _turn(self, kind: str) -> None:
        """Waits until this task may have a worker (its line's turn); counts it as started."""
        line = "job" if kind == "job" else "render"
        if self._started < self.workers and not any(self._lines.values()):
            self._grant_to(line)
            return
        turn = asyncio.get_running_loop().create_future()
        self._lines[line].append(turn)
        try:
            await turn
        except asyncio.CancelledError:
            if turn.done() and not turn.cancelled():  # granted as it was cancelled: give back
                self._end_turn()
            else:
                with contextlib.suppress(ValueError):
                    self._lines[line].remove(turn)
            raise

    def _grant_to(self, line: str) -> None:
        self._started += 1
        self._last_line = line

    def _end_turn(self) -> None:
        self._started -= 1
        while self._started < self.workers:
            order = ("job", "render") if self._last_line == "render" else ("render", "job")
            for line in order:
                waiting = self._lines[line]
                while waiting and waiting[0].done():  # cancelled while waiting
                    waiting.popleft()
                if waiting:
                    self._grant_to(line)
                    waiting.popleft().set_result(None)
                    break
            else:
                return

    @property
    def jobs_waiting(self) -> int:
        """Claimed jobs waiting here for a worker's turn."""
        return sum(1 for turn in self._lines["job"] if not turn.done())

    @property
    def renders_waiting(self) -> int:
        return sum(1 for turn in self._lines["render"] if not turn.done())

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
        self._flag(slot, CANCELLED)

    def _flag(self, slot: int, value: int) -> None:
        self.cancel_flags[slot] = value
        event = self._events.get(slot)
        if event is not None:  # a render on a cluster polls its event instead
            threading.Thread(
                target=self.executor.set_cancel, args=(event,), daemon=True, name="cancel"
            ).start()

    def slot_progress(self, slot: int) -> float:
        return float(self.progress[slot])

    async def run(
        self,
        task: RenderTask,
        slot: int,
        abandoned: Callable[[], Awaitable[bool]] | None = None,
        kind: str = "render",
        waiting_since: float | None = None,
        on_start: Callable[[], None] | None = None,
        patient: bool = False,
    ) -> TaskResult:
        """Runs ``task`` in ``slot`` (from :meth:`acquire`; released by the caller) once its
        line (``kind``: ``job`` or a synchronous kind) has a worker's turn.

        Returns the worker's result; raises :class:`WorkerDied` when its worker died on
        every try. A render past its time limit plus ``grace_s`` has its worker killed and
        comes back as a 504 problem. ``abandoned`` is polled while it runs (a client that
        hung up): a True answer cancels the render at its next band. ``waiting_since`` (a
        ``time.monotonic()`` value) is when the task began to wait (default: now);
        ``on_start`` is called when it gets its turn. A task lost with a distributed
        executor's scheduler is submitted again once it is back, without counting a try:
        ``patient`` (jobs) waits for that as long as it takes, else up to the time limit.
        """
        task.slot = slot
        queued = time.monotonic() if waiting_since is None else waiting_since
        await self._turn(kind)
        try:
            if on_start is not None:
                on_start()
            if self._on_wait is not None:
                self._on_wait(kind, max(0.0, time.monotonic() - queued))
            return await self._tries(task, slot, abandoned, patient)
        finally:
            self._end_turn()

    async def _tries(
        self,
        task: RenderTask,
        slot: int,
        abandoned: Callable[[], Awaitable[bool]] | None,
        patient: bool,
    ) -> TaskResult:
        tries = 0
        lost_since: float | None = None
        if self.remote_cancel:
            task.cancel_event = f"render-cancel-{uuid.uuid4().hex}"
            self._events[slot] = task.cancel_event
        try:
            while True:
                tries += 1
                self.pids[slot] = 0
                try:
                    future = self.executor.submit(run_task, task)
                    return await self._wait(future, task, slot, abandoned)
                except ExecutorLost as exc:  # the scheduler went away: not the task's fault
                    tries -= 1
                    lost_since = lost_since or time.monotonic()
                    if not patient and time.monotonic() - lost_since > task.time_limit_s:
                        raise WorkerDied(f"the render cluster is unreachable: {exc}") from exc
                    log.warning("render cluster lost; resubmitting", extra={"error": str(exc)})
                    await self._reconnected()
                    continue
                except BrokenProcessPool as exc:
                    result = self._after_death(task, slot, tries, exc)
                    if result is not None:
                        return result
        finally:
            event = self._events.pop(slot, None)
            if event is not None:
                await asyncio.to_thread(self.executor.clear_cancel, event)

    async def _reconnected(self) -> None:
        """Waits until the executor can take tasks again (a Dask client reconnected)."""
        wait = getattr(self.executor, "wait_connected", None)
        if wait is None:
            await asyncio.sleep(0.5)
            return
        while not await asyncio.to_thread(wait, 1.0):
            pass

    def _after_death(
        self, task: RenderTask, slot: int, tries: int, exc: BaseException
    ) -> TaskResult | None:
        """A dead worker: the task's end (timed out, cancelled), None to try again, or
        :class:`WorkerDied` when it died on every try."""
        if self.cancel_flags[slot] == TIMED_OUT:
            return TaskResult.failed(timeout_problem(task.time_limit_s))
        if self.cancel_flags[slot] == CANCELLED:
            return TaskResult.was_cancelled()
        if tries > self.retries:
            raise WorkerDied(
                "the worker process running this render died (killed or out of "
                f"memory) on each of {tries} tries"
            ) from exc
        log.warning("worker died; retrying the render", extra={"slot": slot})
        return None

    async def _wait(
        self,
        future: Future,
        task: RenderTask,
        slot: int,
        abandoned: Callable[[], Awaitable[bool]] | None,
    ) -> TaskResult:
        wrapped = asyncio.wrap_future(future)
        limit = task.time_limit_s + self.grace_s
        started = None
        while True:
            done, _ = await asyncio.wait({wrapped}, timeout=0.25)
            if done:
                return wrapped.result()
            if abandoned is not None and not self.cancel_flags[slot] and await abandoned():
                log.info("client went away; cancelling its render", extra={"slot": slot})
                self._flag(slot, CANCELLED)
            if started is None and (self.pids[slot] or self.remote_cancel):
                started = time.monotonic()  # queued time does not count against the limit
            if started is not None and time.monotonic() - started > limit:
                self._flag(slot, TIMED_OUT)
                self._kill(slot)
                abandon = getattr(self.executor, "abandon", None)
                if abandon is not None:  # no process to kill on a cluster: drop the task
                    abandon(future)
                with contextlib.suppress(BaseException):
                    await asyncio.wait_for(asyncio.shield(wrapped), timeout=10)
                return TaskResult.failed(timeout_problem(task.time_limit_s))

    def _kill(self, slot: int) -> None:
        pid = int(self.pids[slot])
        if pid > 0 and pid != os.getpid():
            log.warning("killing a worker stuck past its time limit", extra={"pid": pid})
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.kill(pid, signal.SIGKILL)

    def kill_slot(self, slot: int) -> None:
        """Kills the worker running ``slot`` now (a cancel that cannot wait for a tile)."""
        self._flag(slot, CANCELLED)
        self._kill(slot)

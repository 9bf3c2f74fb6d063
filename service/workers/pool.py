"""The worker pool: renders run in processes, never in the event loop.

The processes fork from a fork server (multiprocessing's ``forkserver``) that imported the
renderer and loaded every compiled kernel once (service.workers.preload): a worker starts, or
replaces a dead one, in milliseconds, and the kernels' pages are shared between workers.

:class:`SupervisedProcessPool` is a ``concurrent.futures.Executor`` over one worker process per
lane (:class:`PipeLane`: a process and a pipe of its own), each replaced when its process dies,
so a SIGKILLed worker costs only the task it was running, never the other workers' tasks nor
the service.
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

Big frames: a render of more than ``tile_split_pixels`` pixels (``RENDER_TILE_SPLIT_PIXELS``)
is split into ``tiles`` tiles of rows (renderer.tiles.split_rows), each a task of its own on the
executor, so the workers draw one frame side by side (sort-first: each tile sets up only the
triangles that overlap it). The render keeps its one slot and one turn; its tiles share its
cancel flag (a cancel, a client gone or a failed tile stops them all at their next band),
each has its own progress and pid entry (the render's progress is their mean), a tile whose
worker died is run again alone, and the watchdog kills the workers of every tile still running
past the time limit. Once every tile is in, the service stitches their planes and encodes the
outputs (tasks.finish_tiles, in a thread): the bytes are those of a one-task render.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import dataclasses
import logging
import multiprocessing
import os
import signal
import threading
import time
import uuid
from collections.abc import Awaitable, Callable
from concurrent.futures import Executor, Future
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from service.workers.lane import PipeLane
from service.workers.tasks import (
    CANCELLED,
    RENDER_SHARE,
    TIMED_OUT,
    ExecutorLost,
    RenderTask,
    TaskResult,
    finish_tiles,
    init_worker,
    run_task,
    timeout_problem,
    warm_up,
)

MAX_TILES = 16
TILES_PER_WORKER = 2
"""renderer.tiles.TILES_PER_WORKER (not imported here: the API process does not import the
renderer's pipeline until a frame is split); tests/service/test_tiles.py checks they agree."""
"""Tiles one frame is split into, at most (each has a progress and pid entry of its own)."""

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
        start_method: ``forkserver`` (workers fork from a server that loaded the kernels) or
            ``spawn`` (each loads them itself: bench/bench_worker_start.py's comparison).
    """

    def __init__(
        self,
        workers: int,
        initializer: Callable[..., Any] | None = None,
        initargs: tuple = (),
        on_restart: Callable[[], None] | None = None,
        start_method: str = "forkserver",
    ):
        self._workers = workers
        self._initializer = initializer
        self._initargs = initargs
        self._on_restart = on_restart
        # Workers fork from a fork server that loaded the renderer and its compiled kernels
        # once (service.workers.preload): a start or a restart takes milliseconds instead of
        # the seconds a spawned worker spends loading them. (numba's threading layer, TBB's or
        # workqueue, is fork-safe: a forked child starts its own threads; GNU OpenMP's is not.)
        self._context = multiprocessing.get_context(start_method)
        if start_method == "forkserver":
            self._context.set_forkserver_preload(["service.workers.preload"])
        self._lock = threading.Lock()
        self._shutdown = False
        self.restarts = 0
        self._lanes = [self._new() for _ in range(workers)]
        self._load = [0] * workers  # tasks submitted to each lane and not done

    def _new(self) -> PipeLane:
        # One render per process, with the process's share of the cores for its numba kernels
        # (init_worker): BLAS/OpenMP thread pools inside each worker would only fight the other
        # workers for the cores (children inherit the environment at spawn).
        for name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
            os.environ.setdefault(name, "1")
        return PipeLane(self._context, self._initializer, self._initargs)

    def _rebuild(self, lane: int, broken: PipeLane) -> None:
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

    def _done(self, future: Future, lane: int, executor: PipeLane) -> None:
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
        scene_cache_bytes: loaded scene files each worker keeps (None: the renderer's default).
        prepared_cache_bytes: prepared scenes each worker keeps (None: the renderer's
            default).
        on_wait: called with (kind, seconds) when a task gets its turn (the queue wait).
        tile_split_pixels: frames of more pixels (width × height) are split into tiles; 0
            never splits.
        tiles: tiles of a split frame (at most MAX_TILES; default: renderer.tiles'
            ``TILES_PER_WORKER`` per worker, so that rows of unequal cost even out).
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
        scene_cache_bytes: int | None = None,
        prepared_cache_bytes: int | None = None,
        on_wait: Callable[[str, float], None] | None = None,
        tile_split_pixels: int = 0,
        tiles: int | None = None,
    ):
        self.workers = workers
        self.tile_split_pixels = tile_split_pixels
        default_tiles = workers * TILES_PER_WORKER if workers > 1 else 1  # one worker: whole
        self.tiles = max(1, min(MAX_TILES, tiles or default_tiles))
        self.queue_length = queue_length
        self.capacity = workers + queue_length
        self.retries = retries
        self.grace_s = grace_s
        ctx = multiprocessing.get_context("spawn")
        slots = self.capacity + 1
        self.slots = slots
        self.cancel_flags = ctx.RawArray("b", slots)
        # progress and pids: one entry per slot, then MAX_TILES per slot for split frames
        self.progress = ctx.RawArray("d", slots * (1 + MAX_TILES))
        self.pids = ctx.RawArray("q", slots * (1 + MAX_TILES))
        self._tiled: dict[int, int] = {}  # slot -> tiles of the split frame it runs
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
                scene_cache_bytes,
                prepared_cache_bytes,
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
        tiles = self._tiled.get(slot)
        if tiles:
            entries = [self.progress[self.tile_entry(slot, i)] for i in range(tiles)]
            return float(sum(entries) / tiles)
        return float(self.progress[slot])

    def tile_entry(self, slot: int, tile: int) -> int:
        """The progress and pid entry of tile ``tile`` of the split frame in ``slot``."""
        return self.slots + slot * MAX_TILES + tile

    def tile_rows(self, task: RenderTask) -> list[tuple[int, int]] | None:
        """The tiles of rows a task's frame is split into, or None to render it whole
        (small frames, one tile, Drake's renders)."""
        settings = task.settings
        pixels = settings.width * settings.height
        if not self.tile_split_pixels or pixels <= self.tile_split_pixels or self.tiles < 2:
            return None
        if task.drake is not None:
            return None
        from renderer.tiles import split_rows

        rows = split_rows(settings.height, self.tiles)
        return rows if len(rows) > 1 else None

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
            tiles = self.tile_rows(task)
            if tiles is not None:
                return await self._split(task, slot, tiles, abandoned, patient)
            return await self._tries(task, slot, abandoned, patient)
        finally:
            self._end_turn()

    async def _split(
        self,
        task: RenderTask,
        slot: int,
        tiles: list[tuple[int, int]],
        abandoned: Callable[[], Awaitable[bool]] | None,
        patient: bool,
    ) -> TaskResult:
        """A frame as one task per tile of rows, then stitched (module docstring)."""
        if self.remote_cancel:
            task.cancel_event = f"render-cancel-{uuid.uuid4().hex}"
            self._events[slot] = task.cancel_event
        parts = [
            dataclasses.replace(task, rows=rows, progress_slot=self.tile_entry(slot, i))
            for i, rows in enumerate(tiles)
        ]
        for part in parts:
            self.progress[part.progress_slot] = 0.0
            self.pids[part.progress_slot] = 0
        self._tiled[slot] = len(parts)
        try:
            results = await self._run_tiles(parts, slot, abandoned, patient)
            failed = next((r for r in results if not r.ok), None)
            if failed is not None:
                return failed
            return await asyncio.to_thread(finish_tiles, task, results)
        finally:
            self._tiled.pop(slot, None)
            event = self._events.pop(slot, None)
            if event is not None:
                await asyncio.to_thread(self.executor.clear_cancel, event)

    async def _run_tiles(
        self,
        parts: list[RenderTask],
        slot: int,
        abandoned: Callable[[], Awaitable[bool]] | None,
        patient: bool,
    ) -> list[TaskResult]:
        """Every tile's result (in order). At most ``workers`` tiles are on the executor at
        once, the next one submitted as one finishes (to the worker that freed: tiles of
        uneven cost balance out when there are more tiles than workers). The first tile that
        fails (a problem, a cancel) stops the others and its result stands for the frame's; a
        tile whose worker died is submitted again alone (``retries`` times), one lost with a
        cluster's scheduler once it is back."""
        results: list[TaskResult | None] = [None] * len(parts)
        tries = [0] * len(parts)
        running: dict[asyncio.Future, tuple[int, Future]] = {}
        waiting = collections.deque(range(len(parts)))
        limit = parts[0].time_limit_s + self.grace_s
        started: float | None = None
        lost_since: float | None = None
        stopping: TaskResult | None = None

        def submit(i: int) -> None:
            tries[i] += 1
            self.pids[parts[i].progress_slot] = 0
            future = self.executor.submit(run_task, parts[i])
            running[asyncio.wrap_future(future)] = (i, future)

        def submit_waiting() -> None:
            while waiting and len(running) < self.workers and stopping is None:
                submit(waiting.popleft())

        submit_waiting()
        while running:
            done, _ = await asyncio.wait(
                set(running), timeout=0.25, return_when=asyncio.FIRST_COMPLETED
            )
            for wrapped in done:
                i, _future = running.pop(wrapped)
                try:
                    result = wrapped.result()
                except ExecutorLost as exc:
                    tries[i] -= 1
                    lost_since = lost_since or time.monotonic()
                    if not patient and time.monotonic() - lost_since > parts[i].time_limit_s:
                        self._flag(slot, CANCELLED)
                        raise WorkerDied(f"the render cluster is unreachable: {exc}") from exc
                    log.warning("render cluster lost; resubmitting a tile")
                    await self._reconnected()
                    submit(i)
                    continue
                except BrokenProcessPool as exc:
                    try:
                        result = self._after_death(parts[i], slot, tries[i], exc)
                    except WorkerDied:
                        self._flag(slot, CANCELLED)  # the other tiles stop
                        raise
                    if result is None:
                        submit(i)  # only the lost tile runs again
                        continue
                results[i] = result
                self.progress[parts[i].progress_slot] = RENDER_SHARE  # encoding is the rest
                if not result.ok and stopping is None:
                    stopping = result
                    self._flag(slot, CANCELLED)  # the other tiles stop at their next band
            submit_waiting()
            if stopping is not None or not running:
                continue
            if abandoned is not None and not self.cancel_flags[slot] and await abandoned():
                log.info("client went away; cancelling its tiles", extra={"slot": slot})
                self._flag(slot, CANCELLED)
            entries = [parts[i].progress_slot for i, _ in running.values()]
            if started is None and (self.remote_cancel or any(self.pids[e] for e in entries)):
                started = time.monotonic()  # queued time does not count against the limit
            if started is not None and time.monotonic() - started > limit:
                self._flag(slot, TIMED_OUT)
                for e in entries:
                    self._kill_entry(e)
                abandon = getattr(self.executor, "abandon", None)
                for _i, future in running.values():
                    if abandon is not None:
                        abandon(future)
                with contextlib.suppress(BaseException):
                    await asyncio.wait_for(asyncio.gather(*running), timeout=10)
                return [TaskResult.failed(timeout_problem(parts[0].time_limit_s))]
        if stopping is not None:
            return [stopping]
        return [r for r in results if r is not None]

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
        self._kill_entry(slot)
        for tile in range(self._tiled.get(slot, 0)):
            self._kill_entry(self.tile_entry(slot, tile))

    def _kill_entry(self, entry: int) -> None:
        pid = int(self.pids[entry])
        if pid > 0 and pid != os.getpid():
            log.warning("killing a worker stuck past its time limit", extra={"pid": pid})
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.kill(pid, signal.SIGKILL)

    def kill_slot(self, slot: int) -> None:
        """Kills the worker running ``slot`` now (a cancel that cannot wait for a tile)."""
        self._flag(slot, CANCELLED)
        self._kill(slot)

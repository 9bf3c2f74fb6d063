"""The service's runtime: the worker pool, the job store and the job dispatcher.

:class:`Runtime` is created by the app's lifespan and lives on ``app.state.runtime``. Jobs are
queued in the store (durable) and handed to the pool only when a worker is free, so a queued
job costs no memory and a cancel before it starts is immediate.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import json
import logging
import signal
import time
import uuid
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field, replace
from typing import Any

from renderer.settings import RenderSettings
from service.core.config import ServiceSettings
from service.core.keys import KeyConfigError, KeyRing, Principal
from service.core.logging import job_id_var, key_name_var
from service.core.metrics import Metrics
from service.core.problems import ProblemError
from service.core.quotas import Quotas
from service.core.store import Job, JobStore, is_disk_full
from service.workers.pool import QueueFull, RenderPool, WorkerDied
from service.workers.tasks import RenderTask, TaskResult

log = logging.getLogger("service.runtime")


def worker_died_problem(exc: Exception) -> ProblemError:
    return ProblemError(500, "Worker died", str(exc), slug="worker-died")


class Runtime:
    """Everything the routes share: settings, metrics, pool, store, dispatcher."""

    def __init__(self, settings: ServiceSettings):
        self.settings = settings
        self.metrics = Metrics()
        self.replica = uuid.uuid4().hex[:16]
        self.store = JobStore(
            settings.data_dir,
            settings.database_url or None,
            replica=self.replica,
            lease_seconds=settings.job_lease_seconds,
        )
        secret = settings.key_hash_secret or self.store.secret()
        self.keys = KeyRing(
            secret.encode(), settings.api_keys, settings.admin_keys, settings.api_keys_file
        )
        self.quotas = Quotas(settings, self.metrics)
        self._set_limit_gauges()
        self.pool = RenderPool(
            settings.workers,
            settings.queue_length,
            retries=settings.worker_retries,
            on_restart=self.metrics.worker_restarts.inc,
            kernel_threads=settings.kernel_threads,
            texture_cache_bytes=settings.texture_cache_bytes,
            scene_cache_bytes=settings.scene_cache_bytes,
            prepared_cache_bytes=settings.prepared_cache_bytes,
            on_wait=lambda kind, s: self.metrics.queue_wait.labels(kind).observe(s),
            executor_factory=self._dask_executor if settings.executor == "dask" else None,
            tile_split_pixels=settings.tile_split_pixels,
            tiles=settings.tiles or None,
        )
        self._unstarted: set[str] = set()  # jobs given to the pool and waiting for a turn
        # the dispatcher's last claim found no queued job, and nothing woke it since (a job
        # created here, one recovered): a slot freed by a synchronous render needs no claim
        # (another replica's new job waits for the next poll, within a second)
        self._queue_seen_empty = False
        self._wake = asyncio.Event()
        self._tasks: set[asyncio.Task] = set()
        self._running: dict[str, RunningJob] = {}  # job id -> its slots and frames
        self._background: list[asyncio.Task] = []
        self.started_at = time.time()

    async def start(self) -> None:
        requeued, failed = self.store.recover(max_attempts=1 + self.settings.worker_retries)
        if requeued or failed:
            log.warning(
                "recovered jobs left running by a stopped service",
                extra={"requeued": requeued, "failed": failed},
            )
        self.store.expire(self.settings.job_retention_seconds)
        self._sweep_orphans()
        await self.pool.start()
        self._background.append(asyncio.create_task(self._dispatch_loop()))
        self._background.append(asyncio.create_task(self._expire_loop()))
        self._background.append(asyncio.create_task(self._lease_loop()))
        with contextlib.suppress(NotImplementedError, RuntimeError, ValueError):
            asyncio.get_running_loop().add_signal_handler(signal.SIGHUP, self.reload_keys)
        self.wake()

    def _dask_executor(self, workers: int, **_: Any) -> Any:
        """The Dask backend (the local pool's initializer is its worker plugin there)."""
        from service.workers.dask_backend import DaskExecutor

        return DaskExecutor(self.settings.dask_scheduler)

    def reload_keys(self) -> None:
        """SIGHUP: re-reads RENDER_API_KEYS_FILE; a bad file keeps the keys in force."""
        try:
            count = self.keys.reload()
        except KeyConfigError as exc:
            log.error("key file not reloaded; the previous keys stay", extra={"error": str(exc)})
            return
        self._set_limit_gauges()
        log.info("keys reloaded", extra={"keys": count})

    def _set_limit_gauges(self) -> None:
        self.metrics.key_limit.clear()  # a key removed from the file leaves no stale series
        self.metrics.key_usage.clear()
        for principal in self.keys.principals():
            for limit, value in self.quotas.limits(principal.name).items():
                self.metrics.key_limit.labels(principal.name, limit).set(value)

    def names_by_owner(self) -> dict[str, str]:
        return {p.owner: p.name for p in self.keys.principals()}

    async def stop(self) -> None:
        with contextlib.suppress(NotImplementedError, RuntimeError, ValueError):
            asyncio.get_running_loop().remove_signal_handler(signal.SIGHUP)
        for task in self._background:
            task.cancel()
        interrupted = {job_id: list(job.slots) for job_id, job in self._running.items()}
        for task in list(self._tasks):
            task.cancel()
        with contextlib.suppress(Exception):
            await asyncio.gather(*self._background, *self._tasks, return_exceptions=True)
        for job_id, slots in interrupted.items():  # a clean stop re-queues, costing no attempt
            self.store.requeue(job_id)  # (a batch keeps its finished frames)
            for slot in slots:
                self.pool.cancel(slot)
        await asyncio.to_thread(self.pool.close)
        self.store.close()

    def wake(self) -> None:
        """Makes the dispatcher look for queued jobs now (one may be waiting, or a slot is
        free)."""
        self._queue_seen_empty = False
        self._wake.set()

    async def db(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> Any:
        """A store call from the event loop: direct with SQLite (microseconds, as always), in a
        thread with PostgreSQL (a network round trip must not hold the loop)."""
        if self.store.dialect.shared:
            return await asyncio.to_thread(fn, *args, **kwargs)
        return fn(*args, **kwargs)

    async def update_gauges(self) -> None:
        queued_jobs = await self.db(self.store.count, "queued")
        self.metrics.queue_depth.set(self.pool.waiting + queued_jobs)
        self.metrics.in_flight.set(self.pool.in_flight)
        self.metrics.jobs_queued.set(queued_jobs)
        if self.keys.enabled:
            running = await self.db(self.store.counts_by_owner, "running")
            queued = await self.db(self.store.counts_by_owner, "queued")
            for p in self.keys.principals():
                usage = self.metrics.key_usage
                busy = running.get(p.owner, 0) + self.quotas.sync_running[p.owner]
                usage.labels(p.name, "running_jobs").set(busy)
                usage.labels(p.name, "queued_jobs").set(queued.get(p.owner, 0))
                usage.labels(p.name, "pixels_per_hour").set(self.quotas.pixels_used(p.owner))
                tokens = self.quotas.tokens(p)
                if tokens is not None:
                    usage.labels(p.name, "request_burst").set(round(tokens, 3))

    # synchronous renders
    async def render_now(
        self,
        task: RenderTask,
        kind: str,
        abandoned: Callable[[], Awaitable[bool]] | None = None,
        who: Principal | None = None,
        pixels: int = 0,
    ) -> TaskResult:
        """Runs a task now; raises ProblemError 429 (queue full, the key's running_jobs),
        500 (worker died).

        ``abandoned`` (the request's ``is_disconnected``) cancels the render when it says so.
        ``who``: the caller, whose synchronous renders count against its running_jobs and
        whose ``pixels`` (width × height) count against its pixels_per_hour.
        """
        if who is not None:
            self.quotas.check_running(who, await self.db(self.store.count, "running", who.owner))
        try:
            slot = self.pool.acquire()
        except QueueFull:
            self.metrics.rejected.inc()
            raise self.queue_full() from None
        if who is not None:
            try:
                self.quotas.take_pixels(who, pixels)
            except ProblemError:
                self.pool.release(slot)
                raise
            self.quotas.sync_running[who.owner] += 1
        started = time.monotonic()
        try:
            result = await self.pool.run(task, slot, abandoned, kind=kind)
        except WorkerDied as exc:
            raise worker_died_problem(exc) from None
        finally:
            if who is not None:
                self.quotas.sync_running[who.owner] -= 1
            self.pool.release(slot)
            if not self._queue_seen_empty:
                self.wake()
        self.metrics.render_seconds.labels(kind).observe(time.monotonic() - started)
        if result.cancelled:  # only a client that hung up cancels a synchronous render
            self.metrics.client_disconnects.labels("render").inc()
            log.info("render cancelled: the client went away", extra={"stage": result.stage})
            raise ProblemError(
                499,
                "Client closed request",
                "the client went away; the render was cancelled",
                slug="client-closed",
            )
        return result

    def disk_full(self, exc: BaseException, what: str) -> ProblemError:
        """The 503 of a write the data disk refused (``what``: request, result), counted."""
        self.metrics.disk_full.labels(what).inc()
        log.error("the data disk refused a write", extra={"what": what, "error": str(exc)})
        return ProblemError(
            503,
            "Data disk full",
            f"the service's data disk refused the write ({exc}); retry once it has room",
            headers={"Retry-After": str(max(5, self.settings.retry_after_seconds))},
            slug="disk-full",
        )

    async def _finish(self, job_id: str, status: str, **fields: Any) -> bool:
        """Records a job's end; a disk too full for it is retried in the background until the
        record is written (the job never stays ``running`` for want of space)."""
        try:
            return await self.db(self.store.finish, job_id, status, mine=True, **fields)
        except Exception as exc:
            if not is_disk_full(exc):
                raise
            self.disk_full(exc, "result")
            task = asyncio.create_task(self._finish_later(job_id, status, fields))
            self._background.append(task)
            return False

    async def _finish_later(self, job_id: str, status: str, fields: dict[str, Any]) -> None:
        delay = 0.5
        while True:
            await asyncio.sleep(delay)
            delay = min(delay * 2, 5.0)
            if status == "succeeded" and any(
                not self.store.output_path(job_id, n).is_file() for n in fields.get("outputs", [])
            ):  # an output lost meanwhile: the job cannot claim success
                status, fields = "failed", {"error": self._lost_outputs().body()}
            try:
                await self.db(self.store.finish, job_id, status, mine=True, **fields)
            except Exception as exc:
                if is_disk_full(exc):
                    continue
                log.exception("recording a job's end failed", extra={"job": job_id})
            log.info("job end recorded once the disk had room", extra={"job": job_id})
            return

    @staticmethod
    def _lost_outputs() -> ProblemError:
        return ProblemError(500, "Outputs lost", "the job's outputs were lost", slug="disk-full")

    def queue_full(self) -> ProblemError:
        retry = str(self.settings.retry_after_seconds)
        return ProblemError(
            429,
            "Queue full",
            f"every worker is busy and {self.settings.queue_length} renders wait; retry later",
            headers={"Retry-After": retry},
        )

    # jobs
    def live_progress(self, job_id: str) -> float | None:
        """A running job's progress: its finished frames and the part of each frame that its
        workers report done, over its frames (None when this replica does not run it)."""
        job = self._running.get(job_id)
        if job is None:
            return None
        rendering = sum(self.pool.slot_progress(slot) for slot in job.active)
        return min(1.0, (job.frames_done + rendering) / max(job.frames_total, 1))

    def cancel_running(self, job_id: str) -> None:
        """Stops a running job: no further frame starts, the rendering ones stop at a tile."""
        job = self._running.get(job_id)
        if job is not None:
            job.cancelled = True
            for slot in job.slots:
                self.pool.cancel(slot)

    async def _dispatch_loop(self) -> None:
        while True:
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._wake.wait(), timeout=1.0)
            self._wake.clear()
            try:
                # one claimed job at a time waits for a worker's turn (pool.py: fairness)
                while self.pool.ready and self.pool.has_room and not self._unstarted:
                    job = await self._claim()
                    if job is None:
                        self._queue_seen_empty = not self._wake.is_set()
                        break
                    self._queue_seen_empty = False
                    try:
                        slot = self.pool.acquire()
                    except QueueFull:  # synchronous renders filled the pool during the claim
                        await self.db(self.store.requeue, job.id)
                        break
                    self._running[job.id] = RunningJob([slot], job.frames_total)
                    self._unstarted.add(job.id)
                    task = asyncio.create_task(self._run_job(job, slot))
                    self._tasks.add(task)
                    task.add_done_callback(self._tasks.discard)
            except Exception:
                log.exception("job dispatcher failed; retrying")
                await asyncio.sleep(1.0)

    def _started(self, job_id: str) -> None:
        self._unstarted.discard(job_id)
        self.wake()  # the next job may be claimed

    async def _claim(self) -> Job | None:
        """The next queued job for this replica, skipping keys at their running_jobs limit."""
        waiting: list[str] = []
        if self.keys.enabled:
            running = await self.db(self.store.counts_by_owner, "running")
            waiting = self.quotas.owners_at_running_limit(running, self.names_by_owner())
        return await self.db(self.store.next_queued, exclude_owners=waiting)

    async def _lease_loop(self) -> None:
        """Renews the leases of this replica's running jobs; stops renders whose job was
        cancelled or deleted through another replica; re-queues jobs whose replica died."""
        interval = min(1.0, self.settings.job_lease_seconds / 3)
        while True:
            await asyncio.sleep(interval)
            try:
                alive = await asyncio.to_thread(self.store.heartbeat, list(self._running))
                for job_id in list(self._running):
                    if job_id in alive:
                        continue
                    job = await asyncio.to_thread(self.store.get, job_id)
                    if job_id in self._running and (job is None or job.status == "cancelled"):
                        self.cancel_running(job_id)
                if self.store.dialect.shared:
                    requeued, failed = await asyncio.to_thread(
                        self.store.recover, 1 + self.settings.worker_retries, every=False
                    )
                    if requeued or failed:
                        log.warning(
                            "recovered jobs whose replica stopped renewing their lease",
                            extra={"requeued": requeued, "failed": failed},
                        )
                        self.wake()
            except Exception:
                log.exception("lease renewal failed")

    async def _expire_loop(self) -> None:
        while True:
            await asyncio.sleep(min(60.0, self.settings.job_retention_seconds))
            try:
                removed = await asyncio.to_thread(
                    self.store.expire, self.settings.job_retention_seconds
                )
                if removed:
                    log.info("expired old jobs", extra={"removed": removed})
                await asyncio.to_thread(self._sweep_orphans)
            except Exception:
                log.exception("job expiry failed")

    def _sweep_orphans(self) -> None:
        """Removes the files of jobs that have no row (store.sweep_orphans), logged."""
        removed = self.store.sweep_orphans()
        if removed:
            log.warning("removed job files that no job names", extra={"removed": removed})

    async def _run_job(self, job: Job, slot: int) -> None:
        token = job_id_var.set(job.id)
        key_token = key_name_var.set(job.owner_name or None)
        started = time.monotonic()
        try:
            document, scene_bytes, assets = await asyncio.to_thread(self.store.load_request, job)
            task = RenderTask(
                # the settings as given (unset fields unset): "given" survives the boundary
                settings=RenderSettings.model_validate(job.given_settings),
                document=json.loads(document) if document is not None else None,
                scene_bytes=scene_bytes,
                filename=job.filename,
                assets=assets,
                outputs=job.requested_outputs,
                output_dir=str(self.store.output_dir(job.id)),
                time_limit_s=self.settings.render_seconds,
                limits=self.settings.limits,
                threads=self.settings.kernel_threads,
            )
            log.info("job started", extra={"attempt": job.attempts})
            try:
                result = await self._run_frames(job, task)
            except WorkerDied as exc:
                await self._finish(job.id, "failed", error=worker_died_problem(exc).body())
                log.warning("job failed: its worker died", extra={"error": str(exc)})
                return
            if result.ok:
                finished = await self._finish(
                    job.id,
                    "succeeded",
                    outputs=result.written,
                    stats=result.stats,
                    timings=result.timings_ms,
                )
                log.info("job finished", extra={"status": "succeeded" if finished else "dropped"})
            elif result.cancelled:
                await self._finish(job.id, "cancelled")
                log.info("job cancelled", extra={"stage": result.stage})
            else:
                if (result.problem or {}).get("type", "").endswith(":disk-full"):
                    self.metrics.disk_full.labels("output").inc()
                await self._finish(job.id, "failed", error=result.problem)
                log.info("job failed", extra={"error": (result.problem or {}).get("detail")})
            self.metrics.render_seconds.labels("job").observe(time.monotonic() - started)
        except asyncio.CancelledError:
            raise
        except Exception as exc:
            log.exception("job crashed")
            if is_disk_full(exc):
                problem = self.disk_full(exc, "output")
            else:
                problem = ProblemError(500, "Internal error", f"{type(exc).__name__}: {exc}")
            await self._finish(job.id, "failed", error=problem.body())
        finally:
            if await self.db(self.store.get, job.id) is None:  # deleted while it ran:
                await self.db(self.store.delete, job.id)  # drop what it wrote
            running = self._running.pop(job.id, None)
            self._unstarted.discard(job.id)
            for held in running.slots if running is not None else [slot]:
                self.pool.release(held)
            key_name_var.reset(key_token)
            job_id_var.reset(token)
            self.wake()

    async def _run_frames(self, job: Job, task: RenderTask) -> TaskResult:
        """Runs a job's renders: one task, or a batch's frames side by side, each frame a task
        of its own on as many workers as are free (the job's slot and any the pool can spare),
        skipping the frames a previous run of the job finished. Returns the job's result (a
        batch's outputs and stats gathered over its frames); raises :class:`WorkerDied`.
        """
        running = self._running[job.id]
        waited = max(0.0, time.time() - job.created_at)  # queued in the store too
        waiting_since = time.monotonic() - waited

        def on_start() -> None:
            self._started(job.id)

        if not task.settings.is_batch:
            running.active.add(running.slots[0])
            return await self.pool.run(
                task,
                running.slots[0],
                kind="job",
                patient=True,
                waiting_since=waiting_since,
                on_start=on_start,
            )
        results: dict[str, Any] = dict(job.frame_results)
        pending = collections.deque(k for k in range(job.frames_total) if str(k) not in results)
        running.frames_done = len(results)
        while len(running.slots) < min(self.pool.workers, len(pending)):
            try:  # more workers for the batch while the pool has room, never waiting for one
                running.slots.append(self.pool.acquire())
            except QueueFull:
                break
        ended: list[TaskResult] = []

        async def lane(slot: int) -> None:
            while pending and not ended and not running.cancelled:
                frame = pending.popleft()
                self.pool.progress[slot] = 0.0
                running.active.add(slot)
                try:
                    result = await self.pool.run(
                        replace(task, frame=frame),
                        slot,
                        kind="job",
                        patient=True,
                        waiting_since=waiting_since,
                        on_start=on_start,
                    )
                except WorkerDied as exc:
                    result = TaskResult.failed(worker_died_problem(exc))
                finally:
                    running.active.discard(slot)
                if not result.ok:
                    ended.append(result)
                    for other in running.slots:  # the other frames stop too
                        if other != slot:
                            self.pool.cancel(other)
                    return
                results[str(frame)] = {
                    "outputs": result.written,
                    "stats": result.stats,
                    "timings_ms": result.timings_ms,
                }
                running.frames_done = len(results)
                await self.db(
                    self.store.set_frame_results,
                    job.id,
                    results,
                    running.frames_done / job.frames_total,
                )

        await asyncio.gather(*(lane(slot) for slot in list(running.slots)))
        if ended:
            return ended[0]
        if running.cancelled:
            return TaskResult.was_cancelled()
        return batch_result([results[str(k)] for k in range(job.frames_total)])


@dataclass
class RunningJob:
    """A job this replica runs: the pool slots it holds (the first is the one it was
    dispatched with), those rendering now, and its frames."""

    slots: list[int]
    frames_total: int = 1
    frames_done: int = 0
    active: set[int] = field(default_factory=set)
    cancelled: bool = False


def batch_result(frames: list[dict[str, Any]]) -> TaskResult:
    """A batch's result from its frames' (in frame order): every output, the triangles of
    the largest frame, the pixels of all, each warning once, the timings summed."""
    out = TaskResult("ok")
    warnings: list[str] = []
    timings: dict[str, float] = {}
    for frame in frames:
        out.written += frame["outputs"]
        stats = frame["stats"]
        out.stats["triangles"] = max(out.stats.get("triangles", 0), stats.get("triangles", 0))
        out.stats["pixels"] = out.stats.get("pixels", 0) + stats.get("pixels", 0)
        warnings += [w for w in stats.get("warnings", []) if w not in warnings]
        for name, ms in frame["timings_ms"].items():
            timings[name] = round(timings.get(name, 0.0) + ms, 3)
    out.stats["warnings"] = warnings
    out.stats["frames"] = len(frames)
    out.timings_ms = timings
    return out
